//! The LSTM's 20 input features (`sec:learning_based`, "Output and inputs"), all in the body
//! frame FRD. One function assembles them for both training ([`crate::lstm`] dataset
//! building) and live inference, so the two cannot drift apart.
//!
//! Order (see [`FEATURE_NAMES`]): the eight whisker angles θ (sensor `k` in configuration
//! order contributes θ_x, θ_y [rad]), ω_b (3) [rad/s], the raw IMU specific force a_b (3)
//! [m/s²], and the six normalized throttles u_i ∈ [0, 1] in configuration rotor order, with
//! the sign flipped for counter-clockwise rotors (u_i for CW, −u_i for CCW).

use nalgebra::{SVector, Vector3};

use super::INPUT_SIZE;
use crate::config::{Config, Spin};
use crate::model::rotor::{RotorError, RotorModel};

/// Number of whisker sensors the network expects.
pub const N_WHISKERS: usize = 4;
/// Number of rotors the network expects.
pub const N_ROTORS: usize = 6;

/// Feature names in input order (stored in the model file's metadata as `inputs`).
pub const FEATURE_NAMES: [&str; INPUT_SIZE] = [
    "theta_x_0",
    "theta_y_0",
    "theta_x_1",
    "theta_y_1",
    "theta_x_2",
    "theta_y_2",
    "theta_x_3",
    "theta_y_3",
    "omega_x_b",
    "omega_y_b",
    "omega_z_b",
    "accel_x_b",
    "accel_y_b",
    "accel_z_b",
    "throttle_0",
    "throttle_1",
    "throttle_2",
    "throttle_3",
    "throttle_4",
    "throttle_5",
];

/// Errors assembling features.
#[derive(Debug, thiserror::Error)]
pub enum FeatureError {
    /// The vehicle does not have the 4 whiskers and 6 rotors the network is built for.
    #[error("the LSTM needs {N_WHISKERS} whiskers and {N_ROTORS} rotors, config has {whiskers} and {rotors}")]
    Layout {
        /// Whiskers in the config.
        whiskers: usize,
        /// Rotors in the config.
        rotors: usize,
    },
    /// PWM → throttle conversion failed (non-finite PWM).
    #[error(transparent)]
    Rotor(#[from] RotorError),
}

/// Assembles feature vectors for one vehicle configuration.
#[derive(Debug, Clone)]
pub struct FeatureAssembler {
    rotors: RotorModel,
    /// +1 for CW rotors, −1 for CCW rotors (configuration order).
    spin_sign: [f64; N_ROTORS],
}

impl FeatureAssembler {
    /// For a validated configuration with 4 whiskers and 6 rotors.
    pub fn from_config(cfg: &Config) -> Result<Self, FeatureError> {
        if cfg.whiskers.len() != N_WHISKERS || cfg.rotors.len() != N_ROTORS {
            return Err(FeatureError::Layout {
                whiskers: cfg.whiskers.len(),
                rotors: cfg.rotors.len(),
            });
        }
        let mut spin_sign = [1.0; N_ROTORS];
        for (s, r) in spin_sign.iter_mut().zip(&cfg.rotors) {
            *s = match r.spin {
                Spin::Cw => 1.0,
                Spin::Ccw => -1.0,
            };
        }
        Ok(FeatureAssembler {
            rotors: RotorModel::from_config(cfg)?,
            spin_sign,
        })
    }

    /// Sign applied to rotor `i`'s throttle (+1 CW, −1 CCW).
    pub fn spin_sign(&self, i: usize) -> f64 {
        self.spin_sign[i]
    }

    /// Features from θ [rad] per sensor (configuration order), ω_b [rad/s], raw IMU specific
    /// force a_b [m/s²] and normalized throttles u ∈ [0, 1] (configuration rotor order).
    pub fn assemble(
        &self,
        theta: &[[f64; 2]; N_WHISKERS],
        omega_b: &Vector3<f64>,
        accel_b: &Vector3<f64>,
        throttle: &[f64; N_ROTORS],
    ) -> SVector<f64, INPUT_SIZE> {
        let mut x = SVector::<f64, INPUT_SIZE>::zeros();
        for (k, t) in theta.iter().enumerate() {
            x[2 * k] = t[0];
            x[2 * k + 1] = t[1];
        }
        for a in 0..3 {
            x[8 + a] = omega_b[a];
            x[11 + a] = accel_b[a];
        }
        for (i, u) in throttle.iter().enumerate() {
            x[14 + i] = self.spin_sign[i] * u;
        }
        x
    }

    /// Normalized throttles (configuration rotor order) from PWM pulse widths [µs] per
    /// autopilot channel (channel k + 1 at index k), through the config's rotor model.
    pub fn throttles_from_channels(&self, ch_us: &[f64]) -> Result<[f64; N_ROTORS], FeatureError> {
        let mut u = [0.0; N_ROTORS];
        for (i, ui) in u.iter_mut().enumerate() {
            let k = usize::from(self.rotors.output_channel(i)).saturating_sub(1);
            let p = ch_us.get(k).copied().unwrap_or(f64::NAN);
            *ui = self.rotors.throttle_from_pwm(i, p)?.0;
        }
        Ok(u)
    }

    /// Like [`Self::assemble`] with throttles from PWM pulse widths [µs] (configuration
    /// rotor order) through the config's rotor model (`throttle_from_pwm`, clamped to [0, 1]).
    pub fn assemble_pwm(
        &self,
        theta: &[[f64; 2]; N_WHISKERS],
        omega_b: &Vector3<f64>,
        accel_b: &Vector3<f64>,
        pwm_us: &[f64; N_ROTORS],
    ) -> Result<SVector<f64, INPUT_SIZE>, FeatureError> {
        let mut u = [0.0; N_ROTORS];
        for (i, p) in pwm_us.iter().enumerate() {
            u[i] = self.rotors.throttle_from_pwm(i, *p)?.0;
        }
        Ok(self.assemble(theta, omega_b, accel_b, &u))
    }
}
