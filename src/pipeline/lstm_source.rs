//! The LSTM airflow source of the pipeline (`sec:learning_based`, "Interface with the
//! model-based approach"): the learned v_air_b replaces the whisker model and is fused via
//! `eq:rel_airflow_in_body`. When its inputs are incomplete (a sensor without θ this cycle,
//! IMU or motor outputs stale) the pipeline falls back to the whisker model for that cycle
//! and the window restarts.

use nalgebra::{SVector, Vector2, Vector3};

use crate::config::{AirflowChoice, Config, MagnetPolarity};
use crate::estimator::{AirflowMeasurement, WhiskerAngles};
use crate::lstm::features::{FeatureAssembler, FeatureError, N_ROTORS, N_WHISKERS};
use crate::lstm::{LstmAirflow, LstmModel, INPUT_SIZE};
use crate::model::field_to_angles;

use super::types::{whisker_status, ImuSample, WhiskerReading};
use super::{Pipeline, PipelineError};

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

/// The Earth's-field correction of the whisker readings (issue 7, beyond the paper;
/// `filter.whisker_model.earth_field_ned_ut`): the Earth's field in each chip's axes
/// ([`crate::model::earth_field_chip_ut`]) at the attitude of the latest odometry sample,
/// subtracted from the reading before `eq:from_b_to_theta`. The pipeline, the LSTM dataset
/// builder and the sysid recordings each feed one in time order, so they see the same θ.
/// Without a configured field (or before the first odometry sample) readings pass unchanged.
#[derive(Debug, Clone, Copy)]
pub struct EarthCorrection {
    earth_w: Option<Vector3<f64>>,
    r_bs: [nalgebra::Matrix3<f64>; crate::estimator::MAX_WHISKERS],
    q_wb: Option<nalgebra::UnitQuaternion<f64>>,
}

impl EarthCorrection {
    /// For the whiskers of `cfg` (config order).
    pub fn new(cfg: &Config) -> Self {
        let mut r_bs = [nalgebra::Matrix3::identity(); crate::estimator::MAX_WHISKERS];
        for (r, w) in r_bs.iter_mut().zip(&cfg.whiskers) {
            if let Ok(q) = w.rotation.to_rotation() {
                *r = *q.to_rotation_matrix().matrix();
            }
        }
        Self {
            earth_w: cfg
                .filter
                .whisker_model
                .earth_field_ned_ut
                .map(Vector3::from),
            r_bs,
            q_wb: None,
        }
    }

    /// The attitude of an odometry sample (body → world).
    pub fn on_odometry(&mut self, q_wb: &nalgebra::UnitQuaternion<f64>) {
        self.q_wb = Some(*q_wb);
    }

    /// The reading of whisker `slot` (config order) with the Earth's field taken off.
    pub fn reading(&self, slot: usize, r: &WhiskerReading) -> WhiskerReading {
        let (Some(e), Some(q), Some(r_bs)) = (self.earth_w, self.q_wb, self.r_bs.get(slot)) else {
            return *r;
        };
        let e_c = crate::model::earth_field_chip_ut(&q, r_bs, &e);
        let mut out = *r;
        for k in 0..3 {
            out.b_ut[k] = (f64::from(r.b_ut[k]) - e_c[k]) as f32;
        }
        out
    }
}

/// θ of one reading (`eq:from_b_to_theta` with the sensor's magnet polarity, minus its
/// calibrated offset), `None` for a reading flagged not OK or unusable or with a field the
/// angles are undefined for. The pipeline's whisker path and the LSTM dataset builder
/// ([`crate::lstm::dataset`]) both use this.
pub fn reading_theta(
    r: &WhiskerReading,
    polarity: MagnetPolarity,
    offset: &Vector2<f64>,
) -> Option<Vector2<f64>> {
    if r.status & whisker_status::OK == 0 || r.status & whisker_status::UNUSABLE != 0 {
        return None;
    }
    let b = Vector3::new(
        f64::from(r.b_ut[0]),
        f64::from(r.b_ut[1]),
        f64::from(r.b_ut[2]),
    );
    field_to_angles(&b, polarity).ok().map(|th| th - offset)
}

/// The LSTM's inputs between whisker cycles: the latest IMU sample and throttles
/// (sample-and-hold, i.e. resampled onto the whisker cycles) and the feature assembly.
/// Shared by the live source ([`LstmSource`]) and the dataset builder
/// ([`crate::lstm::dataset`]), so training and inference see the same features.
#[derive(Debug, Clone)]
pub struct LstmInputs {
    features: FeatureAssembler,
    imu: Option<(u64, ImuSample)>,
    throttle: Option<(u64, [f64; N_ROTORS])>,
}

impl LstmInputs {
    /// For a config with 4 whiskers and 6 rotors.
    pub fn new(cfg: &Config) -> Result<Self, FeatureError> {
        Ok(LstmInputs {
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

    /// The feature vector of the whisker cycle at `t_us`, if every sensor has θ and the
    /// IMU sample and throttles are younger than their timeouts.
    pub fn features(
        &self,
        t_us: u64,
        angles: &WhiskerAngles,
        imu_timeout_us: u64,
        motors_timeout_us: u64,
    ) -> Option<SVector<f64, INPUT_SIZE>> {
        let fresh = |at: u64, timeout: u64| t_us.saturating_sub(at) <= timeout;
        let mut theta = [[0.0; 2]; N_WHISKERS];
        for (k, th) in theta.iter_mut().enumerate() {
            let v = angles.theta[k]?;
            *th = [v[0], v[1]];
        }
        let (_, imu) = self.imu.filter(|(ti, _)| fresh(*ti, imu_timeout_us))?;
        let (_, u) = self
            .throttle
            .filter(|(tm, _)| fresh(*tm, motors_timeout_us))?;
        Some(
            self.features
                .assemble(&theta, &imu.gyro_b, &imu.accel_b, &u),
        )
    }
}

/// LSTM window plus its inputs.
#[derive(Debug, Clone)]
pub struct LstmSource {
    airflow: LstmAirflow,
    inputs: LstmInputs,
}

impl LstmSource {
    /// For a config with 4 whiskers and 6 rotors.
    pub fn new(cfg: &Config, model: LstmModel) -> Result<Self, FeatureError> {
        Ok(LstmSource {
            airflow: LstmAirflow::new(model),
            inputs: LstmInputs::new(cfg)?,
        })
    }

    /// The model.
    pub fn model(&self) -> &LstmModel {
        self.airflow.model()
    }

    /// Records an IMU sample.
    pub fn on_imu(&mut self, t_us: u64, imu: &ImuSample) {
        self.inputs.on_imu(t_us, imu);
    }

    /// Records motor outputs (PWM per channel); a bad set clears the throttles.
    pub fn on_motors(&mut self, t_us: u64, ch_us: &[f64]) {
        self.inputs.on_motors(t_us, ch_us);
    }

    /// One whisker cycle at `t_us`: the LSTM measurement (with the model's σ, from its
    /// validation residuals) if every input is present and younger than its timeout.
    pub fn step(
        &mut self,
        t_us: u64,
        angles: &WhiskerAngles,
        imu_timeout_us: u64,
        motors_timeout_us: u64,
    ) -> LstmStep {
        let Some(x) = self
            .inputs
            .features(t_us, angles, imu_timeout_us, motors_timeout_us)
        else {
            self.airflow.reset();
            return LstmStep::Incomplete;
        };
        match self.airflow.push(&x) {
            Ok(Some(m)) => LstmStep::Measurement(m),
            Ok(None) => LstmStep::Filling,
            Err(_) => LstmStep::Incomplete,
        }
    }
}

/// The pipeline for a configuration, with the airflow source `[daemon] airflow` selects
/// (`lstm`: the model `[daemon] lstm_model` is loaded and fused instead of the whisker
/// model). The live daemon and the replay both build their pipeline here.
pub fn pipeline_for(cfg: &Config, offsets: &[[f64; 2]]) -> Result<Pipeline, PipelineError> {
    let mut p = Pipeline::new(cfg, offsets)?;
    if cfg.daemon.airflow == AirflowChoice::Lstm {
        let path = cfg
            .daemon
            .lstm_model
            .as_ref()
            .ok_or(PipelineError::NoLstmModel)?;
        let model = LstmModel::load(path)?;
        let sigma = model.sigma_v_air_b;
        p.set_lstm(cfg, model)?;
        tracing::info!(
            model = %path.display(),
            sigma_x = sigma[0],
            sigma_y = sigma[1],
            sigma_z = sigma[2],
            "airflow measurement: LSTM (whisker model while its inputs are incomplete)"
        );
    }
    Ok(p)
}
