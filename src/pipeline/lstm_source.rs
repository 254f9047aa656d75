//! The LSTM airflow source of the pipeline (`sec:learning_based`, "Interface with the
//! model-based approach"): the learned v_air_b replaces the whisker model and is fused via
//! `eq:rel_airflow_in_body`. When its inputs are incomplete (a sensor without θ this cycle,
//! IMU or motor outputs stale) the pipeline falls back to the whisker model for that cycle
//! and the window restarts.

use nalgebra::Vector3;

use crate::config::Config;
use crate::estimator::{AirflowMeasurement, WhiskerAngles};
use crate::lstm::features::{FeatureAssembler, FeatureError, N_ROTORS, N_WHISKERS};
use crate::lstm::{LstmAirflow, LstmModel};

use super::types::ImuSample;

/// What the LSTM source produced for one whisker cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LstmStep {
    /// A measurement to fuse.
    Measurement(AirflowMeasurement),
    /// Inputs complete, window still filling (the first `seq_len − 1` cycles).
    Filling,
    /// Inputs incomplete: use the whisker model.
    Incomplete,
}

/// LSTM window plus the latest IMU sample and throttles it needs.
#[derive(Debug, Clone)]
pub struct LstmSource {
    airflow: LstmAirflow,
    features: FeatureAssembler,
    imu: Option<(u64, ImuSample)>,
    throttle: Option<(u64, [f64; N_ROTORS])>,
}

impl LstmSource {
    /// For a config with 4 whiskers and 6 rotors.
    pub fn new(cfg: &Config, model: LstmModel) -> Result<Self, FeatureError> {
        Ok(LstmSource {
            airflow: LstmAirflow::new(model),
            features: FeatureAssembler::from_config(cfg)?,
            imu: None,
            throttle: None,
        })
    }

    /// Records an IMU sample.
    pub fn on_imu(&mut self, t_us: u64, imu: &ImuSample) {
        self.imu = Some((t_us, *imu));
    }

    /// Records motor outputs (PWM per channel); a bad set clears the throttles.
    pub fn on_motors(&mut self, t_us: u64, ch_us: &[f64]) {
        self.throttle = self
            .features
            .throttles_from_channels(ch_us)
            .ok()
            .map(|u| (t_us, u));
    }

    /// One whisker cycle at `t_us`: the LSTM measurement if every input is present and
    /// younger than its timeout.
    pub fn step(
        &mut self,
        t_us: u64,
        angles: &WhiskerAngles,
        imu_timeout_us: u64,
        motors_timeout_us: u64,
    ) -> LstmStep {
        let fresh = |at: u64, timeout: u64| t_us.saturating_sub(at) <= timeout;
        let mut theta = [[0.0; 2]; N_WHISKERS];
        for (k, th) in theta.iter_mut().enumerate() {
            match angles.theta[k] {
                Some(v) => *th = [v[0], v[1]],
                None => return self.incomplete(),
            }
        }
        let Some((_, imu)) = self.imu.filter(|(ti, _)| fresh(*ti, imu_timeout_us)) else {
            return self.incomplete();
        };
        let Some((_, u)) = self
            .throttle
            .filter(|(tm, _)| fresh(*tm, motors_timeout_us))
        else {
            return self.incomplete();
        };
        let omega: Vector3<f64> = imu.gyro_b;
        let x = self.features.assemble(&theta, &omega, &imu.accel_b, &u);
        match self.airflow.push(&x) {
            Ok(Some(m)) => LstmStep::Measurement(m),
            Ok(None) => LstmStep::Filling,
            Err(_) => LstmStep::Incomplete,
        }
    }

    fn incomplete(&mut self) -> LstmStep {
        self.airflow.reset();
        LstmStep::Incomplete
    }
}
