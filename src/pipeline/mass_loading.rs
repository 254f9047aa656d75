//! The rods' mass-loading correction of the whisker angles (issue 7, beyond the paper;
//! `whiskers[i].mass_coeff`, [`crate::model::mass_loading`]).
//!
//! # Where the specific force comes from: the IMU
//! The term needs the specific force at each rod's pivot. Two sources were possible: the
//! autopilot's accelerometer (HIGHRES_IMU / SCALED_IMU at 200 Hz), or the filter's own
//! dynamics per sigma point (`eq:mav_dynamic_model`: thrust, drag and f_touch over the mass).
//! The accelerometer is used:
//!
//! - **Observability of f_touch.** The specific force of the dynamics contains f_touch / m.
//!   A whisker model driven by it would turn every whisker into a (weak, λ-scaled) touch
//!   sensor and every whisker-model error into a touch-force error; the paper's separation
//!   (the whiskers see the airflow, the dynamics see drag + touch) would be lost. The
//!   measured specific force is a known input: θ still depends on the state only through
//!   the airflow, so the correction is a function of measured inputs and is taken off the
//!   reading (exactly equivalent to adding it to the measurement function), at no cost per
//!   sigma point.
//! - **Noise.** The accelerometer's white noise (~0.06 m/s² per sample) gives ~5e-5 rad, a
//!   tenth of the chip noise; its bias (~0.03 m/s²) ~3e-5 rad. The dynamics' specific force
//!   would carry the thrust-curve error (10 % of the weight: 1 m/s², 0.9 mrad).
//! - **Latency and vibration.** The rod is a ~20 Hz oscillator: it follows the specific force
//!   with a few ms of lag and filters the rotor vibration (≥ 80 Hz) that the (already
//!   low-passed) IMU stream still holds. The correction uses the mean over the IMU samples of
//!   the last [`WINDOW_US`] before the whisker sample, the same band, with half the window
//!   as delay.
//! - **Lever arm.** The IMU is taken at the body origin (the centre of mass); the pivot's
//!   specific force adds `α × r + ω × (ω × r)` ([`crate::model::specific_force_at_b`]), with ω
//!   the window's mean gyro reading and α its least-squares slope. At the guard whiskers
//!   (0.36 m) this is of the order of the linear term in a yaw manoeuvre.
//!
//! # Relative to the ground zero
//! The correction is taken off the raw angles *before* the on-ground zero
//! ([`super::GroundZero`]) in the pipeline, the LSTM dataset and sysid's recordings alike, so
//! the zero holds the mounting offset only and the term is counted once: at rest the reading
//! is `θ₀ + λ J f_rest`, the correction takes `λ J f_rest` off, the zero is `θ₀`. Without a
//! fresh IMU sample in the window the correction uses the level rest value
//! `f = (0, 0, −g)`, ω = α = 0 (what the zero absorbs on level ground without the term), so
//! a missing IMU degrades the estimate to the paper's massless rod, never to a double count.

use nalgebra::{Matrix3, Vector2, Vector3};

use super::types::ImuSample;
use crate::config::Config;
use crate::estimator::MAX_WHISKERS;
use crate::model::{mass_loading_deflection, specific_force_at_b};

/// The IMU samples averaged for one whisker cycle: those of the last 20 ms (one cycle at
/// 50 Hz; four samples at 200 Hz) \[µs\].
pub const WINDOW_US: u64 = 20_000;

/// IMU samples kept (covers [`WINDOW_US`] up to 800 Hz; older ones drop out).
const CAPACITY: usize = 16;

/// The IMU over one window: specific force, angular rate and angular acceleration, body FRD.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuWindow {
    /// Mean specific force \[m/s²\].
    pub f_b: Vector3<f64>,
    /// Mean angular rate \[rad/s\].
    pub omega_b: Vector3<f64>,
    /// Least-squares slope of the angular rate \[rad/s²\] (0 with one sample).
    pub alpha_b: Vector3<f64>,
    /// Samples in the window.
    pub n: usize,
}

/// The mass-loading correction of every configured whisker (config order), fed the IMU
/// samples in time order.
#[derive(Debug, Clone)]
pub struct MassCorrection {
    lambda: [f64; MAX_WHISKERS],
    r_bs: [Matrix3<f64>; MAX_WHISKERS],
    r_pivot_b: [Vector3<f64>; MAX_WHISKERS],
    gravity: f64,
    buf: [(u64, ImuSample); CAPACITY],
    len: usize,
    head: usize,
    rejected: u64,
    fallbacks: u64,
}

impl MassCorrection {
    /// For the whiskers of `cfg` (config order), with their `mass_coeff`.
    pub fn new(cfg: &Config) -> Self {
        let mut lambda = [0.0; MAX_WHISKERS];
        let mut r_bs = [Matrix3::identity(); MAX_WHISKERS];
        let mut r_pivot_b = [Vector3::zeros(); MAX_WHISKERS];
        for (i, w) in cfg.whiskers.iter().take(MAX_WHISKERS).enumerate() {
            lambda[i] = w.mass_coeff;
            if let Ok(q) = w.rotation.to_rotation() {
                r_bs[i] = *q.to_rotation_matrix().matrix();
            }
            r_pivot_b[i] = Vector3::from(w.position_b);
        }
        let zero = ImuSample {
            accel_b: Vector3::zeros(),
            gyro_b: Vector3::zeros(),
        };
        Self {
            lambda,
            r_bs,
            r_pivot_b,
            gravity: cfg.vehicle.gravity,
            buf: [(0, zero); CAPACITY],
            len: 0,
            head: 0,
            rejected: 0,
            fallbacks: 0,
        }
    }

    /// Whether any whisker has a mass coefficient (else [`Self::theta`] is the identity).
    pub fn enabled(&self) -> bool {
        self.lambda.iter().any(|l| *l != 0.0)
    }

    /// The mass coefficient λ of whisker `slot`.
    pub fn lambda(&self, slot: usize) -> f64 {
        self.lambda.get(slot).copied().unwrap_or(0.0)
    }

    /// IMU samples refused (non-finite, or older than the newest kept).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Corrections made with the rest value for want of a fresh IMU sample.
    pub fn fallbacks(&self) -> u64 {
        self.fallbacks
    }

    /// An IMU sample at `t_us` (time order; a non-finite or out-of-order one is counted and
    /// dropped).
    pub fn on_imu(&mut self, t_us: u64, s: &ImuSample) {
        let finite = s
            .accel_b
            .iter()
            .chain(s.gyro_b.iter())
            .all(|x| x.is_finite());
        let newest = (self.len > 0).then(|| self.buf[(self.head + CAPACITY - 1) % CAPACITY].0);
        if !finite || newest.is_some_and(|t| t_us < t) {
            self.rejected += 1;
            return;
        }
        self.buf[self.head] = (t_us, *s);
        self.head = (self.head + 1) % CAPACITY;
        self.len = (self.len + 1).min(CAPACITY);
    }

    /// The IMU over `(t_us − WINDOW_US, t_us]`, or `None` without a sample there.
    pub fn window(&self, t_us: u64) -> Option<ImuWindow> {
        let lo = t_us.saturating_sub(WINDOW_US);
        let mut n = 0usize;
        let (mut f, mut w, mut tm) = (Vector3::zeros(), Vector3::zeros(), 0.0);
        let t_ref = t_us as f64;
        let each = |k: usize| self.buf[(self.head + CAPACITY - 1 - k) % CAPACITY];
        let inside = |t: u64| t > lo && t <= t_us;
        for k in 0..self.len {
            let (t, s) = each(k);
            if inside(t) {
                f += s.accel_b;
                w += s.gyro_b;
                tm += (t as f64 - t_ref) * 1e-6;
                n += 1;
            }
        }
        if n == 0 {
            return None;
        }
        let m = n as f64;
        let (f, w, tm) = (f / m, w / m, tm / m);
        let (mut num, mut den) = (Vector3::zeros(), 0.0);
        for k in 0..self.len {
            let (t, s) = each(k);
            if inside(t) {
                let dt = (t as f64 - t_ref) * 1e-6 - tm;
                num += (s.gyro_b - w) * dt;
                den += dt * dt;
            }
        }
        let alpha = if den > 0.0 {
            num / den
        } else {
            Vector3::zeros()
        };
        Some(ImuWindow {
            f_b: f,
            omega_b: w,
            alpha_b: alpha,
            n,
        })
    }

    /// The level rest value the correction falls back to: `f = (0, 0, −g)`, no rotation.
    pub fn rest(&self) -> ImuWindow {
        ImuWindow {
            f_b: Vector3::new(0.0, 0.0, -self.gravity),
            omega_b: Vector3::zeros(),
            alpha_b: Vector3::zeros(),
            n: 0,
        }
    }

    /// The specific force at the pivot of whisker `slot` in S for the IMU window `w`.
    pub fn pivot_specific_force_s(&self, slot: usize, w: &ImuWindow) -> Vector3<f64> {
        let f_b = specific_force_at_b(&w.f_b, &w.omega_b, &w.alpha_b, &self.r_pivot_b[slot]);
        self.r_bs[slot].tr_mul(&f_b)
    }

    /// The deflection per unit mass coefficient of whisker `slot` at `t_us`,
    /// `J f_s = (f_s.y, −f_s.x)` \[m/s²\] (the rest value without a fresh IMU sample): the
    /// regressor of `sysid whiskers`.
    pub fn unit_deflection(&self, slot: usize, t_us: u64) -> Vector2<f64> {
        let w = self.window(t_us).unwrap_or_else(|| self.rest());
        mass_loading_deflection(&self.pivot_specific_force_s(slot, &w), 1.0)
    }

    /// The raw angles of whisker `slot` sampled at `t_us` with the mass loading
    /// `λ_i J f_s` taken off (unchanged for λ_i = 0).
    pub fn theta(&mut self, slot: usize, t_us: u64, theta: &Vector2<f64>) -> Vector2<f64> {
        let l = self.lambda(slot);
        if l == 0.0 {
            return *theta;
        }
        let w = match self.window(t_us) {
            Some(w) => w,
            None => {
                self.fallbacks += 1;
                self.rest()
            }
        };
        theta - mass_loading_deflection(&self.pivot_specific_force_s(slot, &w), l)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg_with(lambda: f64) -> Config {
        let toml = include_str!("../../config/hexarotor.toml");
        let mut cfg = Config::from_toml_str(toml, "h.toml").unwrap();
        for w in &mut cfg.whiskers {
            w.mass_coeff = lambda;
        }
        cfg
    }

    fn imu(f: [f64; 3], w: [f64; 3]) -> ImuSample {
        ImuSample {
            accel_b: Vector3::from(f),
            gyro_b: Vector3::from(w),
        }
    }

    #[test]
    fn window_means_the_last_20_ms_and_fits_the_angular_acceleration() {
        let mut m = MassCorrection::new(&cfg_with(9e-4));
        // 200 Hz, yaw rate ramping at 4 rad/s², specific force stepping at t = 100 ms.
        for k in 0..30u64 {
            let t = k * 5_000;
            let fx = if t >= 100_000 { 2.0 } else { 0.0 };
            m.on_imu(t, &imu([fx, 0.0, -9.8], [0.0, 0.0, 4.0 * t as f64 * 1e-6]));
        }
        let w = m.window(112_000).unwrap();
        // Samples at 95, 100, 105, 110 ms.
        assert_eq!(w.n, 4);
        assert!(
            (w.f_b - Vector3::new(1.5, 0.0, -9.8)).norm() < 1e-12,
            "{}",
            w.f_b
        );
        assert!((w.omega_b.z - 4.0 * 0.1025).abs() < 1e-12);
        assert!((w.alpha_b - Vector3::new(0.0, 0.0, 4.0)).norm() < 1e-9);
        // Nothing in the window: none; the correction then uses the rest value.
        assert_eq!(m.window(400_000), None);
        // Non-finite and out-of-order samples are counted, not kept.
        m.on_imu(150_000, &imu([f64::NAN, 0.0, 0.0], [0.0; 3]));
        m.on_imu(10_000, &imu([0.0; 3], [0.0; 3]));
        assert_eq!(m.rejected(), 2);
        assert_eq!(m.window(146_000).unwrap().n, 4);
    }

    #[test]
    fn the_correction_is_zero_at_the_ground_zero_condition_and_counts_once() {
        // A level vehicle at rest: the raw reading holds the mounting offset θ₀ and the sag
        // λ J f_rest; corrected, the ground zero is θ₀ alone, and in flight (zeroed, then
        // corrected) the angles are those of the airflow: the sag is not counted twice.
        let cfg = cfg_with(9e-4);
        let mut m = MassCorrection::new(&cfg);
        let g = cfg.vehicle.gravity;
        let theta0 = Vector2::new(0.004, -0.007);
        for k in 0..10u64 {
            m.on_imu(k * 5_000, &imu([0.0, 0.0, -g], [0.0; 3]));
        }
        for slot in 0..cfg.whiskers.len() {
            let sag = mass_loading_deflection(&m.pivot_specific_force_s(slot, &m.rest()), 9e-4);
            let zero = m.theta(slot, 45_000, &(theta0 + sag));
            assert!((zero - theta0).norm() < 1e-15, "slot {slot}: {zero}");
            // The same without an IMU sample (the rest value) gives the same zero.
            let mut no_imu = MassCorrection::new(&cfg);
            assert!((no_imu.theta(slot, 45_000, &(theta0 + sag)) - theta0).norm() < 1e-15);
            assert_eq!(no_imu.fallbacks(), 1);
        }
        // The guard whiskers sag by λ g ≈ 8.8 mrad (their x_S is −z_B), the top one not.
        let sags: Vec<f64> = (0..cfg.whiskers.len())
            .map(|s| m.unit_deflection(s, 45_000).norm() * 9e-4)
            .collect();
        assert!(sags[0] < 1e-12, "{sags:?}");
        assert!(
            sags[1..].iter().all(|s| (s - 9e-4 * g).abs() < 1e-9),
            "{sags:?}"
        );
        // In flight: 3 m/s² of extra thrust over the mass and a 2 rad/s yaw; a reading of
        // airflow deflection a plus the loading is corrected back to θ₀ + a.
        for k in 10..20u64 {
            m.on_imu(k * 5_000, &imu([0.0, 0.0, -g - 3.0], [0.0, 0.0, 2.0]));
        }
        let a = Vector2::new(0.02, 0.01);
        for slot in 0..cfg.whiskers.len() {
            let w = m.window(95_000).unwrap();
            let load = mass_loading_deflection(&m.pivot_specific_force_s(slot, &w), 9e-4);
            let th = m.theta(slot, 95_000, &(theta0 + a + load));
            assert!((th - theta0 - a).norm() < 1e-15);
        }
        // λ = 0: the identity.
        let mut off = MassCorrection::new(&cfg_with(0.0));
        assert!(!off.enabled());
        assert_eq!(off.theta(1, 95_000, &a), a);
    }
}
