//! The on-ground whisker zero: while the vehicle stands still with its motors off, the rods
//! see still air and no propeller wash, so each sensor's mean deflection is its rest offset
//! (mounting, the rod's gravity sag at that attitude, the Earth field at that heading). The
//! paper calibrates the whiskers this way before each flight; `whiskerd calibrate` does it by
//! hand. Here it is automatic, as an autopilot zeroes its airspeed sensor at boot: the
//! daemon, the replay tool (same pipeline) and the LSTM's dataset builder feed this one state
//! machine the same inputs in time order, so training, replay and flight see the same θ.
//!
//! Rule: a *ground segment* runs while the newest motor output is fresh and commands less
//! than [`MOTORS_OFF_WEIGHT_FRACTION`] of the vehicle's weight, and the newest odometry
//! speed (if any) is below [`AT_REST_SPEED`]. Once a segment has lasted
//! `daemon.ground_zero_s` with at least [`MIN_CYCLES`] valid readings of a sensor, that
//! sensor's offset becomes the segment's mean θ and keeps following the running mean until
//! the segment ends (motors spin up, the vehicle moves, motor outputs go stale). Offsets
//! persist across segments; a later ground segment (after a landing) re-zeroes. Sensors
//! without enough readings keep their previous (calibrated) offset.
//!
//! Caveat (documented for integrators): wind on the ground during the segment is zeroed
//! away too. Shield the whiskers while the vehicle boots outdoors, or set
//! `daemon.ground_zero_s = 0` and use a calibration file.

use crate::config::Config;
use crate::estimator::MAX_WHISKERS;
use nalgebra::{Vector2, Vector3};

/// Motors count as off below this fraction of the weight in commanded thrust (≈ 4 %
/// throttle on the shipped rotor curve; PX4's idle spin is about 14 % of the weight).
pub const MOTORS_OFF_WEIGHT_FRACTION: f64 = 0.05;

/// At rest: odometry speed below this [m/s].
pub const AT_REST_SPEED: f64 = 0.3;

/// A sensor is zeroed only from at least this many valid readings in the segment.
pub const MIN_CYCLES: u32 = 5;

/// The on-ground zero state machine (no allocation, fixed size).
#[derive(Debug, Clone)]
pub struct GroundZero {
    min_span_us: u64,
    motors_timeout_us: u64,
    thrust_off_n: f64,
    motors_off: bool,
    last_motors_us: Option<u64>,
    moving: bool,
    segment_start_us: Option<u64>,
    sum: [Vector2<f64>; MAX_WHISKERS],
    n: [u32; MAX_WHISKERS],
    applied_in_segment: bool,
    offsets: [Vector2<f64>; MAX_WHISKERS],
    segments: u64,
}

impl GroundZero {
    /// For the vehicle of `cfg` (`daemon.ground_zero_s`, 0 disables; `daemon.motors_timeout_s`),
    /// starting from the calibrated offsets `initial[i]` of `cfg.whiskers[i]` (empty: zero).
    pub fn new(cfg: &Config, initial: &[[f64; 2]]) -> Self {
        let mut offsets = [Vector2::zeros(); MAX_WHISKERS];
        for (o, i) in offsets.iter_mut().zip(initial) {
            *o = Vector2::from(*i);
        }
        let d = &cfg.daemon;
        Self {
            min_span_us: (d.ground_zero_s * 1e6).round() as u64,
            motors_timeout_us: (d.motors_timeout_s * 1e6).round() as u64,
            thrust_off_n: MOTORS_OFF_WEIGHT_FRACTION * cfg.vehicle.mass * cfg.vehicle.gravity,
            motors_off: false,
            last_motors_us: None,
            moving: false,
            segment_start_us: None,
            sum: [Vector2::zeros(); MAX_WHISKERS],
            n: [0; MAX_WHISKERS],
            applied_in_segment: false,
            offsets,
            segments: 0,
        }
    }

    /// Whether zeroing is on (`daemon.ground_zero_s > 0`).
    pub fn enabled(&self) -> bool {
        self.min_span_us > 0
    }

    /// The current offset of whisker slot `i` (configuration order).
    pub fn offset(&self, i: usize) -> Vector2<f64> {
        self.offsets.get(i).copied().unwrap_or_else(Vector2::zeros)
    }

    /// Ground segments whose zero was applied.
    pub fn segments(&self) -> u64 {
        self.segments
    }

    /// Whether the newest motor output commanded the motors off.
    pub fn motors_off(&self) -> bool {
        self.motors_off
    }

    /// Valid readings of the best-covered sensor in the running segment (0 outside one).
    pub fn segment_cycles(&self) -> u32 {
        self.n.iter().copied().max().unwrap_or(0)
    }

    fn end_segment(&mut self) {
        self.segment_start_us = None;
        self.sum = [Vector2::zeros(); MAX_WHISKERS];
        self.n = [0; MAX_WHISKERS];
        self.applied_in_segment = false;
    }

    /// A mixed motor output at `t_us`: the commanded collective thrust `f_cmd` [N].
    pub fn on_control(&mut self, t_us: u64, f_cmd: f64) {
        self.last_motors_us = Some(t_us);
        self.motors_off = f_cmd.is_finite() && f_cmd < self.thrust_off_n;
        if !self.motors_off {
            self.end_segment();
        }
    }

    /// An odometry sample (world velocity).
    pub fn on_odometry(&mut self, v_w: &Vector3<f64>) {
        let speed = v_w.norm();
        self.moving = speed.is_nan() || speed >= AT_REST_SPEED;
        if self.moving {
            self.end_segment();
        }
    }

    /// A whisker cycle at `t_us` with the *raw* angles of each slot (`eq:from_b_to_theta`
    /// with polarity, no offset subtracted; `None` for a missing or rejected reading).
    /// Returns whether any offset changed.
    pub fn on_cycle(&mut self, t_us: u64, raw: &[Option<Vector2<f64>>; MAX_WHISKERS]) -> bool {
        let fresh = self
            .last_motors_us
            .is_some_and(|m| t_us.saturating_sub(m) <= self.motors_timeout_us);
        if !self.enabled() || !fresh || !self.motors_off || self.moving {
            self.end_segment();
            return false;
        }
        let start = *self.segment_start_us.get_or_insert(t_us);
        for ((s, n), th) in self.sum.iter_mut().zip(self.n.iter_mut()).zip(raw) {
            if let Some(th) = th.filter(|v| v.iter().all(|x| x.is_finite())) {
                *s += th;
                *n += 1;
            }
        }
        if t_us.saturating_sub(start) < self.min_span_us {
            return false;
        }
        let mut changed = false;
        for ((o, s), n) in self.offsets.iter_mut().zip(&self.sum).zip(&self.n) {
            if *n >= MIN_CYCLES {
                *o = s / f64::from(*n);
                changed = true;
            }
        }
        if changed && !self.applied_in_segment {
            self.applied_in_segment = true;
            self.segments += 1;
        }
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(seconds: f64) -> Config {
        let mut c =
            Config::from_toml_str(include_str!("../../config/hexarotor.toml"), "h.toml").unwrap();
        c.daemon.ground_zero_s = seconds;
        c
    }

    fn cycle(th: [f64; 2], missing: usize) -> [Option<Vector2<f64>>; MAX_WHISKERS] {
        let mut c = [None; MAX_WHISKERS];
        for (i, x) in c.iter_mut().enumerate().take(4) {
            if i != missing {
                *x = Some(Vector2::new(th[0] + i as f64 * 0.01, th[1]));
            }
        }
        c
    }

    #[test]
    fn zeroes_after_the_span_with_motors_off_and_freezes_at_spin_up() {
        let c = cfg(0.5);
        let mut g = GroundZero::new(&c, &[[0.1, 0.1]; 4]);
        let weight = c.vehicle.mass * c.vehicle.gravity;
        g.on_control(0, 0.0);
        g.on_odometry(&Vector3::zeros());
        // 50 Hz, alternating ±0.002 rad of noise around (0.02, -0.03); sensor 3 missing.
        let mut t = 0;
        let mut first_change = None;
        for k in 0..40 {
            let e = if k % 2 == 0 { 0.002 } else { -0.002 };
            if g.on_cycle(t, &cycle([0.02 + e, -0.03 - e], 3)) && first_change.is_none() {
                first_change = Some(t);
            }
            t += 20_000;
            g.on_control(t, 0.01 * weight);
        }
        assert_eq!(first_change, Some(500_000), "after 0.5 s of segment");
        for i in 0..3 {
            let o = g.offset(i);
            assert!((o.x - (0.02 + i as f64 * 0.01)).abs() < 1e-12, "{i}: {o}");
            assert!((o.y + 0.03).abs() < 1e-12, "{i}: {o}");
        }
        assert_eq!(
            g.offset(3),
            Vector2::new(0.1, 0.1),
            "no readings: calibration kept"
        );
        assert_eq!(g.segments(), 1);
        // Spin-up: the offsets freeze, whatever the rods read now (wash).
        g.on_control(t, 0.8 * weight);
        assert!(!g.on_cycle(t + 1, &cycle([0.5, 0.5], 9)));
        assert!((g.offset(0).x - 0.02).abs() < 1e-12);
        // Landed, motors off again: a new segment re-zeroes after its own 0.5 s.
        g.on_control(t + 2, 0.0);
        let t1 = t + 20_000;
        for k in 0..30 {
            g.on_control(t1 + k * 20_000, 0.0);
            g.on_cycle(t1 + k * 20_000, &cycle([0.04, 0.0], 9));
        }
        assert!((g.offset(0).x - 0.04).abs() < 1e-12);
        assert_eq!(g.segments(), 2);
    }

    #[test]
    fn no_zero_while_moving_stale_disabled_or_with_nan() {
        let c = cfg(0.2);
        let zero = |g: &GroundZero| (0..4).all(|i| g.offset(i) == Vector2::zeros());
        // Moving (carried to the field): no zero.
        let mut g = GroundZero::new(&c, &[]);
        g.on_control(0, 0.0);
        g.on_odometry(&Vector3::new(0.5, 0.0, 0.0));
        for k in 0..30 {
            g.on_cycle(k * 20_000, &cycle([0.02, 0.0], 9));
        }
        assert!(zero(&g));
        // NaN velocity counts as moving.
        g.on_odometry(&Vector3::new(f64::NAN, 0.0, 0.0));
        g.on_cycle(700_000, &cycle([0.02, 0.0], 9));
        assert!(zero(&g));
        // Motor outputs stale (no motor message for longer than the timeout).
        let mut g = GroundZero::new(&c, &[]);
        g.on_control(0, 0.0);
        for k in 0..30 {
            g.on_cycle(600_000 + k * 20_000, &cycle([0.02, 0.0], 9));
        }
        assert!(zero(&g));
        // No motor message at all.
        let mut g = GroundZero::new(&c, &[]);
        for k in 0..30 {
            g.on_cycle(k * 20_000, &cycle([0.02, 0.0], 9));
        }
        assert!(zero(&g));
        // Disabled.
        let mut g = GroundZero::new(&cfg(0.0), &[]);
        g.on_control(0, 0.0);
        for k in 0..30 {
            g.on_cycle(k * 20_000, &cycle([0.02, 0.0], 9));
        }
        assert!(zero(&g) && !g.enabled());
        // NaN readings are skipped, not averaged in.
        let mut g = GroundZero::new(&c, &[]);
        g.on_control(0, 0.0);
        for k in 0..30 {
            let mut cy = cycle([0.02, 0.0], 9);
            if k % 3 == 0 {
                cy[0] = Some(Vector2::new(f64::NAN, 0.0));
            }
            g.on_cycle(k * 20_000, &cy);
        }
        assert!((g.offset(0).x - 0.02).abs() < 1e-12, "{}", g.offset(0));
    }
}
