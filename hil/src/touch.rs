//! Interaction forces: world-frame force profiles applied at the CoM (the paper's
//! `f_touch` of `eq:mav_dynamic_model`). Several profiles superpose.
//!
//! Each `[[touch]]` has a direction (NED, normalized) and a magnitude profile:
//! - `step`: 0 before `start`, `magnitude` from then on (until `release`, if given);
//! - `ramp`: 0 → `magnitude` linearly from `start` to `start + duration` (the paper's
//!   string pull, 0 → 4 N), held, then optionally released at `release`;
//! - `profile`: piecewise-linear through `points = [[t, f], …]`, 0 outside.
//!
//! A release drops the force to zero over `release_time` seconds (0: instantly, as a
//! string let go).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// The magnitude profile of a touch.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TouchSpec {
    /// A step.
    Step(StepTouch),
    /// A linear ramp then a hold.
    Ramp(RampTouch),
    /// Piecewise-linear magnitude.
    Profile(ProfileTouch),
}

/// `kind = "step"`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StepTouch {
    /// Direction of the force, NED.
    pub direction_ned: [f64; 3],
    /// Step time [s].
    pub start: f64,
    /// Force [N].
    pub magnitude: f64,
    /// Release time [s] (none: held to the end).
    pub release: Option<f64>,
    /// Duration of the release [s].
    #[serde(default)]
    pub release_time: f64,
}

/// `kind = "ramp"`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RampTouch {
    /// Direction of the force, NED.
    pub direction_ned: [f64; 3],
    /// Ramp start [s].
    pub start: f64,
    /// Ramp duration [s].
    pub duration: f64,
    /// Final (held) force [N].
    pub magnitude: f64,
    /// Release time [s] (none: held to the end).
    pub release: Option<f64>,
    /// Duration of the release [s].
    #[serde(default)]
    pub release_time: f64,
}

/// `kind = "profile"`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileTouch {
    /// Direction of the force, NED.
    pub direction_ned: [f64; 3],
    /// `[t, force]` points with increasing t [s, N].
    pub points: Vec<[f64; 2]>,
}

fn release_factor(release: Option<f64>, release_time: f64, t: f64) -> f64 {
    match release {
        None => 1.0,
        Some(r) if t < r => 1.0,
        Some(r) => {
            if release_time <= 0.0 {
                0.0
            } else {
                (1.0 - (t - r) / release_time).max(0.0)
            }
        }
    }
}

impl TouchSpec {
    fn direction(&self) -> Vector3<f64> {
        let d = match self {
            TouchSpec::Step(s) => s.direction_ned,
            TouchSpec::Ramp(r) => r.direction_ned,
            TouchSpec::Profile(p) => p.direction_ned,
        };
        let d = Vector3::from(d);
        d / d.norm()
    }

    /// Magnitude at time `t` [N].
    pub fn magnitude(&self, t: f64) -> f64 {
        match self {
            TouchSpec::Step(s) => {
                if t < s.start {
                    0.0
                } else {
                    s.magnitude * release_factor(s.release, s.release_time, t)
                }
            }
            TouchSpec::Ramp(r) => {
                if t < r.start {
                    0.0
                } else {
                    let x = ((t - r.start) / r.duration).min(1.0);
                    r.magnitude * x * release_factor(r.release, r.release_time, t)
                }
            }
            TouchSpec::Profile(p) => {
                let pts = &p.points;
                if pts.is_empty() || t < pts[0][0] || t > pts[pts.len() - 1][0] {
                    return 0.0;
                }
                for w in pts.windows(2) {
                    let (a, b) = (w[0], w[1]);
                    if t <= b[0] {
                        if b[0] - a[0] <= 0.0 {
                            return b[1];
                        }
                        return a[1] + (b[1] - a[1]) * (t - a[0]) / (b[0] - a[0]);
                    }
                }
                pts[pts.len() - 1][1]
            }
        }
    }

    /// The force at time `t`, NED [N].
    pub fn force_w(&self, t: f64) -> Vector3<f64> {
        self.direction() * self.magnitude(t)
    }

    /// Checks the spec; `key` is e.g. `touch[0]`.
    pub fn validate(&self, key: &str) -> Result<(), (String, String)> {
        let err = |f: &str, m: &str| Err((format!("{key}.{f}"), m.to_string()));
        let d = Vector3::from(match self {
            TouchSpec::Step(s) => s.direction_ned,
            TouchSpec::Ramp(r) => r.direction_ned,
            TouchSpec::Profile(p) => p.direction_ned,
        });
        if !d.iter().all(|x| x.is_finite()) || d.norm() < 1e-9 {
            return err("direction_ned", "must be a finite non-zero vector");
        }
        let t_ok = |t: f64| t.is_finite() && t >= 0.0;
        match self {
            TouchSpec::Step(s) => {
                if !t_ok(s.start) {
                    return err("start", "must be ≥ 0");
                }
                if !s.magnitude.is_finite() {
                    return err("magnitude", "must be finite");
                }
                if let Some(r) = s.release {
                    if !(r.is_finite() && r > s.start) {
                        return err("release", "must be after start");
                    }
                }
                if !t_ok(s.release_time) {
                    return err("release_time", "must be ≥ 0");
                }
            }
            TouchSpec::Ramp(r) => {
                if !t_ok(r.start) {
                    return err("start", "must be ≥ 0");
                }
                if !(r.duration.is_finite() && r.duration > 0.0) {
                    return err("duration", "must be > 0");
                }
                if !r.magnitude.is_finite() {
                    return err("magnitude", "must be finite");
                }
                if let Some(x) = r.release {
                    if !(x.is_finite() && x > r.start) {
                        return err("release", "must be after start");
                    }
                }
                if !t_ok(r.release_time) {
                    return err("release_time", "must be ≥ 0");
                }
            }
            TouchSpec::Profile(p) => {
                if p.points.is_empty() {
                    return err("points", "at least one point is required");
                }
                for (i, w) in p.points.iter().enumerate() {
                    if !(w[0].is_finite() && w[1].is_finite()) {
                        return Err((format!("{key}.points[{i}]"), "must be finite".into()));
                    }
                    if i > 0 && w[0] < p.points[i - 1][0] {
                        return Err((
                            format!("{key}.points[{i}]"),
                            "times must not decrease".into(),
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

/// The total interaction force of a scenario.
#[derive(Debug, Clone, Default)]
pub struct TouchField {
    specs: Vec<TouchSpec>,
}

impl TouchField {
    /// The superposition of `specs`.
    pub fn new(specs: &[TouchSpec]) -> Self {
        Self {
            specs: specs.to_vec(),
        }
    }

    /// The force at time `t`, NED [N].
    pub fn force_w(&self, t: f64) -> Vector3<f64> {
        self.specs.iter().map(|s| s.force_w(t)).sum()
    }

    /// Adds one more profile (superposed on the others), e.g. a touch applied on
    /// command during a live run. Validated as a scenario's `touch` entry would be.
    pub fn push(&mut self, spec: TouchSpec) -> Result<(), (String, String)> {
        spec.validate(&format!("touch[{}]", self.specs.len()))?;
        self.specs.push(spec);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn string_pull_ramp_hold_release_and_composition() {
        let pull = TouchSpec::Ramp(RampTouch {
            direction_ned: [0.0, 2.0, 0.0],
            start: 10.0,
            duration: 8.0,
            magnitude: 4.0,
            release: Some(30.0),
            release_time: 0.0,
        });
        pull.validate("touch[0]").unwrap();
        assert_eq!(pull.magnitude(9.0), 0.0);
        assert!((pull.magnitude(14.0) - 2.0).abs() < 1e-12);
        assert_eq!(pull.magnitude(25.0), 4.0);
        assert_eq!(pull.magnitude(30.5), 0.0);
        assert_eq!(pull.force_w(20.0), Vector3::new(0.0, 4.0, 0.0));
        let poke = TouchSpec::Step(StepTouch {
            direction_ned: [1.0, 0.0, 0.0],
            start: 12.0,
            magnitude: 1.5,
            release: Some(13.0),
            release_time: 1.0,
        });
        let field = TouchField::new(&[pull, poke]);
        assert!((field.force_w(12.5) - Vector3::new(1.5, 1.25, 0.0)).norm() < 1e-12);
        assert!((field.force_w(13.5) - Vector3::new(0.75, 1.75, 0.0)).norm() < 1e-12);
        let prof = TouchSpec::Profile(ProfileTouch {
            direction_ned: [0.0, 0.0, 1.0],
            points: vec![[1.0, 0.0], [2.0, 2.0], [3.0, 2.0]],
        });
        assert!((prof.magnitude(1.5) - 1.0).abs() < 1e-12);
        assert_eq!(prof.magnitude(3.5), 0.0);
        let bad = TouchSpec::Step(StepTouch {
            direction_ned: [0.0, 0.0, 0.0],
            start: 1.0,
            magnitude: 1.0,
            release: None,
            release_time: 0.0,
        });
        assert_eq!(
            bad.validate("touch[3]").unwrap_err().0,
            "touch[3].direction_ned"
        );
    }
}
