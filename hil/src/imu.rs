//! The autopilot's IMU: specific force and angular rate in body FRD with white noise and
//! random-walk biases, sampled at a fixed rate.
//!
//! Specific force is what an accelerometer measures: `f_b = Rᵀ (a_w − g e3)` (NED), so a
//! vehicle resting level reads `(0, 0, −g)`. Per sample, the white noise has standard
//! deviation `density · √rate` and each bias takes a random-walk step of
//! `random_walk · √dt`; the biases start from a seeded draw of `initial_bias` σ.

use crate::rng::SimRng;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A scenario's `[sensors.imu]` table.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuConfig {
    /// Sample rate [Hz].
    pub rate_hz: f64,
    /// Accelerometer white-noise density [m/s²/√Hz].
    pub accel_noise_density: f64,
    /// Accelerometer bias random walk [m/s³/√Hz].
    pub accel_bias_random_walk: f64,
    /// Accelerometer initial bias σ [m/s²].
    pub accel_initial_bias: f64,
    /// Gyroscope white-noise density [rad/s/√Hz].
    pub gyro_noise_density: f64,
    /// Gyroscope bias random walk [rad/s²/√Hz].
    pub gyro_bias_random_walk: f64,
    /// Gyroscope initial bias σ [rad/s].
    pub gyro_initial_bias: f64,
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self {
            rate_hz: 200.0,
            accel_noise_density: 0.004,
            accel_bias_random_walk: 0.0006,
            accel_initial_bias: 0.03,
            gyro_noise_density: 0.0003,
            gyro_bias_random_walk: 0.00004,
            gyro_initial_bias: 0.003,
        }
    }
}

impl ImuConfig {
    /// Checks the values; the error names the key.
    pub fn validate(&self, key: &str) -> Result<(), (String, String)> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err((format!("{key}.rate_hz"), "must be > 0".into()));
        }
        for (k, x) in [
            ("accel_noise_density", self.accel_noise_density),
            ("accel_bias_random_walk", self.accel_bias_random_walk),
            ("accel_initial_bias", self.accel_initial_bias),
            ("gyro_noise_density", self.gyro_noise_density),
            ("gyro_bias_random_walk", self.gyro_bias_random_walk),
            ("gyro_initial_bias", self.gyro_initial_bias),
        ] {
            if !(x.is_finite() && x >= 0.0) {
                return Err((format!("{key}.{k}"), format!("must be ≥ 0, got {x}")));
            }
        }
        Ok(())
    }
}

/// One IMU sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Sample time [s since boot].
    pub t: f64,
    /// Measured specific force, body FRD [m/s²].
    pub accel_b: Vector3<f64>,
    /// Measured angular rate, body FRD [rad/s].
    pub gyro_b: Vector3<f64>,
    /// The true biases at this sample (accel [m/s²], gyro [rad/s]), for the truth record.
    pub accel_bias_b: Vector3<f64>,
    /// See `accel_bias_b`.
    pub gyro_bias_b: Vector3<f64>,
}

/// The IMU model.
#[derive(Debug, Clone)]
pub struct Imu {
    cfg: ImuConfig,
    rng: SimRng,
    bias_a: Vector3<f64>,
    bias_g: Vector3<f64>,
}

/// Specific force in body FRD for a world acceleration `a_w` (NED) [m/s²].
pub fn specific_force_b(a_w: &Vector3<f64>, q_bw: &UnitQuaternion<f64>, g: f64) -> Vector3<f64> {
    q_bw.inverse_transform_vector(&(a_w - Vector3::new(0.0, 0.0, g)))
}

impl Imu {
    /// An IMU with its own random stream.
    pub fn new(cfg: &ImuConfig, mut rng: SimRng) -> Self {
        let bias_a = rng.gaussian3() * cfg.accel_initial_bias;
        let bias_g = rng.gaussian3() * cfg.gyro_initial_bias;
        Self {
            cfg: cfg.clone(),
            rng,
            bias_a,
            bias_g,
        }
    }

    /// The sample period [s].
    pub fn period(&self) -> f64 {
        1.0 / self.cfg.rate_hz
    }

    /// Samples the true specific force and rate at time `t`.
    pub fn sample(&mut self, t: f64, f_b: &Vector3<f64>, omega_b: &Vector3<f64>) -> ImuSample {
        let dt = self.period();
        let sa = self.cfg.accel_noise_density / dt.sqrt();
        let sg = self.cfg.gyro_noise_density / dt.sqrt();
        self.bias_a += self.rng.gaussian3() * (self.cfg.accel_bias_random_walk * dt.sqrt());
        self.bias_g += self.rng.gaussian3() * (self.cfg.gyro_bias_random_walk * dt.sqrt());
        let na = self.rng.gaussian3() * sa;
        let ng = self.rng.gaussian3() * sg;
        ImuSample {
            t,
            accel_b: f_b + self.bias_a + na,
            gyro_b: omega_b + self.bias_g + ng,
            accel_bias_b: self.bias_a,
            gyro_bias_b: self.bias_g,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resting_level_reads_minus_g_and_noise_matches_density() {
        let cfg = ImuConfig {
            accel_initial_bias: 0.0,
            gyro_initial_bias: 0.0,
            accel_bias_random_walk: 0.0,
            gyro_bias_random_walk: 0.0,
            ..ImuConfig::default()
        };
        let mut imu = Imu::new(&cfg, SimRng::new(4));
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0);
        let f = specific_force_b(&Vector3::zeros(), &q, 9.80665);
        assert!((f - Vector3::new(0.0, 0.0, -9.80665)).norm() < 1e-12);
        let n = 50_000;
        let mut s = Vector3::zeros();
        let mut s2 = Vector3::zeros();
        for k in 0..n {
            let x = imu.sample(k as f64 / 200.0, &f, &Vector3::zeros());
            let e = x.accel_b - f;
            s += e;
            s2 += e.component_mul(&e);
        }
        let want = 0.004 * 200f64.sqrt();
        for k in 0..3 {
            let sd = (s2[k] / n as f64).sqrt();
            assert!((sd / want - 1.0).abs() < 0.03, "σ {sd} vs {want}");
            assert!((s[k] / n as f64).abs() < 4.0 * want / (n as f64).sqrt());
        }
    }

    #[test]
    fn bias_random_walk_grows_as_sqrt_time() {
        let cfg = ImuConfig {
            accel_initial_bias: 0.0,
            gyro_initial_bias: 0.0,
            ..ImuConfig::default()
        };
        // Over many independent IMUs, Var(b(T)) = rw² T.
        let t_end = 100.0;
        let m = 300;
        let mut var = 0.0;
        for i in 0..m {
            let mut imu = Imu::new(&cfg, SimRng::new(100 + i));
            let steps = (t_end * 200.0) as usize;
            let mut last = Vector3::zeros();
            for k in 0..steps {
                last = imu
                    .sample(k as f64 / 200.0, &Vector3::zeros(), &Vector3::zeros())
                    .gyro_bias_b;
            }
            var += last.x * last.x;
        }
        var /= m as f64;
        let want = cfg.gyro_bias_random_walk.powi(2) * t_end;
        assert!((var / want - 1.0).abs() < 0.25, "var {var} vs {want}");
    }
}
