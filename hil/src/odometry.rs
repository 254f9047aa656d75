//! Odometry as a motion-capture system fused with an onboard estimator delivers it: pose,
//! velocity and angular rate, noisy and late, at a fixed rate (the paper's
//! `z_odometry` of the measurement model).
//!
//! A sample published at time t describes the truth at `t − latency` (the history of
//! truth states is kept for that), with white Gaussian noise on position, velocity and
//! angular rate and a small random rotation (σ per axis) on the attitude.

use crate::rng::SimRng;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// A scenario's `[sensors.odometry]` table.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct OdometryConfig {
    /// Publication rate [Hz].
    pub rate_hz: f64,
    /// Age of the published state [s].
    pub latency: f64,
    /// Position noise σ [m].
    pub position_noise: f64,
    /// Attitude noise σ per axis [rad].
    pub attitude_noise: f64,
    /// Velocity noise σ [m/s].
    pub velocity_noise: f64,
    /// Angular-rate noise σ [rad/s].
    pub rate_noise: f64,
}

impl Default for OdometryConfig {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            latency: 0.01,
            position_noise: 0.003,
            attitude_noise: 0.003,
            velocity_noise: 0.02,
            rate_noise: 0.005,
        }
    }
}

impl OdometryConfig {
    /// Checks the values; the error names the key.
    pub fn validate(&self, key: &str) -> Result<(), (String, String)> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err((format!("{key}.rate_hz"), "must be > 0".into()));
        }
        if !(self.latency.is_finite() && (0.0..=1.0).contains(&self.latency)) {
            return Err((format!("{key}.latency"), "must be within [0, 1] s".into()));
        }
        for (k, x) in [
            ("position_noise", self.position_noise),
            ("attitude_noise", self.attitude_noise),
            ("velocity_noise", self.velocity_noise),
            ("rate_noise", self.rate_noise),
        ] {
            if !(x.is_finite() && x >= 0.0) {
                return Err((format!("{key}.{k}"), format!("must be ≥ 0, got {x}")));
            }
        }
        Ok(())
    }
}

/// A kinematic state (truth or measured).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Time the state describes [s since boot].
    pub t: f64,
    /// Position NED [m].
    pub p_w: Vector3<f64>,
    /// Attitude body → world.
    pub q_bw: UnitQuaternion<f64>,
    /// Velocity NED [m/s].
    pub v_w: Vector3<f64>,
    /// Angular rate body FRD [rad/s].
    pub omega_b: Vector3<f64>,
}

/// One odometry sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometrySample {
    /// Publication time [s since boot].
    pub t: f64,
    /// The measured state (its `t` is the time it describes: `t − latency`).
    pub state: Kinematics,
}

/// The odometry source.
#[derive(Debug, Clone)]
pub struct Odometry {
    cfg: OdometryConfig,
    rng: SimRng,
    history: VecDeque<Kinematics>,
}

impl Odometry {
    /// A source with its own random stream; `dt` is the sim step (sizes the history).
    pub fn new(cfg: &OdometryConfig, rng: SimRng, dt: f64) -> Self {
        let cap = (cfg.latency / dt).ceil() as usize + 4;
        Self {
            cfg: cfg.clone(),
            rng,
            history: VecDeque::with_capacity(cap),
        }
    }

    /// The publication period [s].
    pub fn period(&self) -> f64 {
        1.0 / self.cfg.rate_hz
    }

    /// Records the truth of one sim step (call every step, in time order).
    pub fn record(&mut self, k: Kinematics) {
        let oldest = k.t - self.cfg.latency - 1e-9;
        // Keep the newest entry at or before `oldest` (the one a sample will use).
        while self.history.len() >= 2 && self.history[1].t <= oldest {
            self.history.pop_front();
        }
        self.history.push_back(k);
    }

    /// Publishes a sample at time `t` (after [`record`](Self::record) of time t); None only
    /// if nothing was ever recorded.
    pub fn sample(&mut self, t: f64) -> Option<OdometrySample> {
        let target = t - self.cfg.latency + 1e-9;
        // Before `latency` has elapsed since boot, the oldest state (at rest) is reported.
        let truth = self
            .history
            .iter()
            .rev()
            .find(|k| k.t <= target)
            .or(self.history.front())
            .copied()?;
        let c = &self.cfg;
        let dtheta = self.rng.gaussian3() * c.attitude_noise;
        let state = Kinematics {
            t: truth.t,
            p_w: truth.p_w + self.rng.gaussian3() * c.position_noise,
            q_bw: truth.q_bw * UnitQuaternion::from_scaled_axis(dtheta),
            v_w: truth.v_w + self.rng.gaussian3() * c.velocity_noise,
            omega_b: truth.omega_b + self.rng.gaussian3() * c.rate_noise,
        };
        Some(OdometrySample { t, state })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_and_noise() {
        let cfg = OdometryConfig {
            latency: 0.02,
            ..OdometryConfig::default()
        };
        let dt = 0.001;
        let mut o = Odometry::new(&cfg, SimRng::new(9), dt);
        let truth_at = |t: f64| Kinematics {
            t,
            p_w: Vector3::new(t, 0.0, -1.0),
            q_bw: UnitQuaternion::from_euler_angles(0.0, 0.0, t),
            v_w: Vector3::new(1.0, 0.0, 0.0),
            omega_b: Vector3::new(0.0, 0.0, 1.0),
        };
        let mut errs = Vec::new();
        for k in 0..=5000 {
            let t = k as f64 * dt;
            o.record(truth_at(t));
            if k % 10 == 0 && k >= 20 {
                let s = o.sample(t).unwrap();
                assert!(
                    (s.state.t - (t - 0.02)).abs() < 1e-9,
                    "describes {} at {t}",
                    s.state.t
                );
                errs.push(s.state.p_w.x - (t - 0.02));
                let att = s.state.q_bw.angle_to(&truth_at(t - 0.02).q_bw);
                assert!(att < 6.0 * 0.003 * 3f64.sqrt());
            }
        }
        assert!(o.history.len() <= 25, "history {}", o.history.len());
        let n = errs.len() as f64;
        let sd = (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
        assert!((sd / 0.003 - 1.0).abs() < 0.15, "σ {sd}");
    }
}
