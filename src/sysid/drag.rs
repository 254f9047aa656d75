//! Drag identification on constant-altitude circle flights (`subsec:sysid`, "Drag force"),
//! with the rotor (momentum) drag of issue 7.
//!
//! Per sample: the thrust from the vertical force balance,
//! `f_thrust = m (g − a_z) / (cos φ cos θ)` (NED, `a_z` the world vertical acceleration;
//! the paper's formula is the `a_z = 0` case of a flight at constant altitude), the body
//! aerodynamic force `f_aero_b = m a_b − f_thrust_b − m g_b` with
//! `f_thrust_b = [0, 0, −f_thrust]`, and the drag along the body-frame velocity direction
//! `f_drag = −f_aero_b · e_v` (the paper's `(f_thrust_b − m v̇_b) · e_v`; gravity has no
//! component along a horizontal velocity). Two models are fitted by least squares through
//! the origin:
//!
//! - isotropic (`eq:drag_force`): `f_drag = μ1 |v| + μ2 |v|²`;
//! - isotropic + rotor drag: the in-plane force `k · f_thrust · v_xy_b` (PX4's MCOEF is
//!   `k · f_thrust`) adds `k · f_thrust · |v_xy_b|² / |v|` along `e_v`.
//!
//! The report says which model the data prefers (AIC, adjusted R², partial F-test).

use super::{least_squares, segment_mask, Flight, LsFit, SysidError};
use crate::config::Config;
use nalgebra::{DMatrix, DVector, Vector3};
use std::fmt;

/// Options of the drag fit.
#[derive(Debug, Clone, Copy)]
pub struct DragOptions {
    /// Minimum speed of a sample used [m/s].
    pub min_speed: f64,
    /// Minimum duration of a steady level segment [s].
    pub min_segment: f64,
    /// Use one sample per this interval [s] (samples at 50–100 Hz are strongly correlated;
    /// decimating keeps the confidence intervals honest).
    pub decimate: f64,
    /// Include the measured vertical acceleration in the thrust (else the paper's a_z = 0).
    pub vertical_acceleration: bool,
}

impl Default for DragOptions {
    fn default() -> Self {
        Self {
            min_speed: 0.5,
            min_segment: 2.0,
            decimate: 0.1,
            vertical_acceleration: true,
        }
    }
}

/// A reason not to trust the fit.
#[derive(Debug, Clone, PartialEq)]
pub enum DragWarning {
    /// The speeds flown span too little to separate μ1 from μ2.
    NarrowSpeedRange {
        /// Lowest speed [m/s].
        min: f64,
        /// Highest speed [m/s].
        max: f64,
    },
    /// The altitude varied: the thrust formula assumes level flight.
    AltitudeNotHeld {
        /// Altitude spread (5th–95th percentile) [m].
        spread: f64,
    },
    /// The drag depends on the direction of travel: wind (the fit assumes still air).
    WindSuspected {
        /// Amplitude of the drag residual's once-per-revolution variation with course [N].
        amplitude: f64,
        /// The course angle (from north, clockwise) with the highest residual: the
        /// direction of travel facing into the wind [rad].
        course: f64,
    },
}

impl fmt::Display for DragWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NarrowSpeedRange { min, max } => write!(
                f,
                "speed range {min:.2}–{max:.2} m/s is too narrow to separate μ1 and μ2 (fly ≥ 2 m/s apart, e.g. 1–5 m/s)"
            ),
            Self::AltitudeNotHeld { spread } => write!(
                f,
                "altitude varied by {spread:.2} m: the thrust formula assumes constant altitude"
            ),
            Self::WindSuspected { amplitude, course } => write!(
                f,
                "drag varies with the direction of travel by ±{amplitude:.3} N (highest heading {:.0}°): wind present? the fit assumes still air",
                course.to_degrees()
            ),
        }
    }
}

/// Result of `sysid drag`.
#[derive(Debug, Clone)]
pub struct DragResult {
    /// Isotropic-only fit: β = [μ1, μ2].
    pub isotropic: LsFit,
    /// Isotropic + rotor drag: β = [μ1, μ2, k]; `None` if singular.
    pub with_rotor: Option<LsFit>,
    /// Partial F statistic of adding the rotor-drag term.
    pub f_statistic: f64,
    /// True when the data prefer the rotor-drag model (F above the 1 % critical value and
    /// lower AIC).
    pub prefers_rotor_drag: bool,
    /// Speed range covered [m/s].
    pub speed_range: (f64, f64),
    /// Mean thrust over the used samples [N] (PX4's MCOEF ≈ k × this).
    pub mean_thrust: f64,
    /// Warnings.
    pub warnings: Vec<DragWarning>,
}

impl DragResult {
    /// μ1, μ2 of the preferred model.
    pub fn mu(&self) -> (f64, f64) {
        let b = match (&self.with_rotor, self.prefers_rotor_drag) {
            (Some(f), true) => &f.beta,
            _ => &self.isotropic.beta,
        };
        (b[0], b[1])
    }
}

impl fmt::Display for DragResult {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let i = &self.isotropic;
        writeln!(
            f,
            "drag identification: {} samples, speed {:.2}–{:.2} m/s, mean thrust {:.2} N",
            i.n, self.speed_range.0, self.speed_range.1, self.mean_thrust
        )?;
        writeln!(
            f,
            "  isotropic           μ1 = {:.4} ± {:.4}  μ2 = {:.4} ± {:.4}            R² = {:.4}  R²adj = {:.4}  AIC = {:.1}",
            i.beta[0], i.ci95(0), i.beta[1], i.ci95(1), i.r2, i.r2_adj, i.aic
        )?;
        if let Some(r) = &self.with_rotor {
            writeln!(
                f,
                "  isotropic + rotor   μ1 = {:.4} ± {:.4}  μ2 = {:.4} ± {:.4}  k = {:.5} ± {:.5} s/m (MCOEF ≈ {:.3} /s)  R² = {:.4}  R²adj = {:.4}  AIC = {:.1}",
                r.beta[0], r.ci95(0), r.beta[1], r.ci95(1), r.beta[2], r.ci95(2),
                r.beta[2] * self.mean_thrust / 1.0, r.r2, r.r2_adj, r.aic
            )?;
        }
        writeln!(
            f,
            "  F(rotor drag) = {:.1}: the data prefer the {} model (95 % CIs; samples decimated)",
            self.f_statistic,
            if self.prefers_rotor_drag {
                "isotropic + rotor-drag"
            } else {
                "isotropic"
            }
        )?;
        for w in &self.warnings {
            writeln!(f, "  WARNING: {w}")?;
        }
        Ok(())
    }
}

/// One drag observation.
#[derive(Debug, Clone, Copy)]
struct Obs {
    speed: f64,
    drag: f64,
    rotor_reg: f64,
    thrust: f64,
    course: f64,
    alt: f64,
}

/// The observations; with `beta` (μ1, μ2[, k]) of a previous fit, the thrust includes the
/// vertical aerodynamic force that model predicts (the paper's formula neglects it; it
/// matters when the flight has vertical speed, and for the vertical part of rotor drag on a
/// tilted airframe).
fn observations(
    flights: &[Flight],
    cfg: &Config,
    opt: &DragOptions,
    beta: Option<&[f64]>,
) -> Vec<Obs> {
    let m = cfg.vehicle.mass;
    let g = cfg.vehicle.gravity;
    let mut out = Vec::new();
    for fl in flights {
        // With the vertical acceleration in the thrust, heaving flight is usable too (it
        // varies the thrust at constant speed, which separates rotor drag from μ1).
        let mask = segment_mask(fl, opt.min_segment, |s| {
            let cruise = if opt.vertical_acceleration {
                super::is_cruise(s)
            } else {
                super::is_level_cruise(s)
            };
            cruise && s.v_w.xy().norm() > opt.min_speed
        });
        let mut t_last = f64::NEG_INFINITY;
        for (s, keep) in fl.samples.iter().zip(mask) {
            if !keep || s.t - t_last < opt.decimate {
                continue;
            }
            t_last = s.t;
            let (roll, pitch) = super::roll_pitch(&s.q_wb);
            let az = if opt.vertical_acceleration {
                s.a_w.z
            } else {
                0.0
            };
            let tilt = roll.cos() * pitch.cos();
            let v_b = s.q_wb.inverse_transform_vector(&s.v_w);
            let speed = v_b.norm();
            let mut thrust = m * (g - az) / tilt;
            if let Some(b) = beta {
                // Still air: the relative airflow is −v. Two fixed-point passes (the rotor
                // drag depends on the thrust itself).
                for _ in 0..2 {
                    let f_iso_b = -v_b * (b[0] + b[1] * speed);
                    let k = b.get(2).copied().unwrap_or(0.0);
                    let f_rd_b = -Vector3::new(v_b.x, v_b.y, 0.0) * (k * thrust);
                    let f_aero_z_w = s.q_wb.transform_vector(&(f_iso_b + f_rd_b)).z;
                    thrust = (m * (g - az) + f_aero_z_w) / tilt;
                }
            }
            let a_b = s.q_wb.inverse_transform_vector(&s.a_w);
            let g_b = s.q_wb.inverse_transform_vector(&Vector3::new(0.0, 0.0, g));
            let f_aero_b = m * a_b - Vector3::new(0.0, 0.0, -thrust) - m * g_b;
            let e_v = v_b / speed;
            out.push(Obs {
                speed,
                drag: -f_aero_b.dot(&e_v),
                rotor_reg: thrust * (v_b.x * v_b.x + v_b.y * v_b.y) / speed,
                thrust,
                course: s.v_w.y.atan2(s.v_w.x),
                alt: -s.p_w.z,
            });
        }
    }
    out
}

/// The paper's drag identification (plus rotor drag) over the steady level segments of
/// `flights`.
pub fn identify(
    flights: &[Flight],
    cfg: &Config,
    opt: &DragOptions,
) -> Result<DragResult, SysidError> {
    // The paper's thrust formula first; then refits with the thrust corrected by the
    // vertical aerodynamic force of the previous fit (converges in a few passes: the
    // correction is second order in the drag).
    let mut obs = observations(flights, cfg, opt, None);
    let (mut iso, mut rot, mut f_statistic, mut prefers_rotor_drag);
    let mut pass = 0;
    loop {
        let n = obs.len();
        if n < 10 {
            return Err(SysidError::TooFewSamples {
                what: "drag",
                have: n,
                need: 10,
            });
        }
        let y = DVector::from_iterator(n, obs.iter().map(|o| o.drag));
        let x2 = DMatrix::from_fn(n, 2, |i, j| {
            if j == 0 {
                obs[i].speed
            } else {
                obs[i].speed.powi(2)
            }
        });
        iso = least_squares("drag (isotropic)", &x2, &y)?;
        let x3 = DMatrix::from_fn(n, 3, |i, j| match j {
            0 => obs[i].speed,
            1 => obs[i].speed.powi(2),
            _ => obs[i].rotor_reg,
        });
        rot = least_squares("drag (isotropic + rotor)", &x3, &y).ok();
        f_statistic = rot
            .as_ref()
            .map(|r| (iso.sse - r.sse) / (r.sse / (n - 3) as f64))
            .unwrap_or(0.0);
        // F(1, n−3) 1 % critical value ≈ 6.63 for large n.
        prefers_rotor_drag = rot
            .as_ref()
            .is_some_and(|r| f_statistic > 6.63 && r.aic < iso.aic);
        pass += 1;
        if pass > 4 {
            break;
        }
        let beta = match (&rot, prefers_rotor_drag) {
            (Some(r), true) => r.beta.clone(),
            _ => iso.beta.clone(),
        };
        obs = observations(flights, cfg, opt, Some(&beta));
    }
    let n = obs.len();

    let smin = obs.iter().map(|o| o.speed).fold(f64::INFINITY, f64::min);
    let smax = obs.iter().map(|o| o.speed).fold(0.0, f64::max);
    let mut warnings = Vec::new();
    if smax - smin < 2.0 {
        warnings.push(DragWarning::NarrowSpeedRange {
            min: smin,
            max: smax,
        });
    }
    let mut alts: Vec<f64> = obs.iter().map(|o| o.alt).collect();
    alts.sort_by(f64::total_cmp);
    let spread = alts[(0.95 * (n - 1) as f64) as usize] - alts[(0.05 * (n - 1) as f64) as usize];
    // With the vertical acceleration in the thrust formula a planned heave is fine; beyond
    // ±0.75 m, ground effect and altitude-dependent wind make the flight suspect.
    let max_spread = if opt.vertical_acceleration { 1.5 } else { 0.5 };
    if spread > max_spread {
        warnings.push(DragWarning::AltitudeNotHeld { spread });
    }
    // Wind: the residual of the best model varies once per revolution with the course.
    let best = if prefers_rotor_drag {
        rot.as_ref().unwrap_or(&iso)
    } else {
        &iso
    };
    let resid: Vec<f64> = obs
        .iter()
        .map(|o| {
            let mut p = best.beta[0] * o.speed + best.beta[1] * o.speed * o.speed;
            if best.beta.len() == 3 {
                p += best.beta[2] * o.rotor_reg;
            }
            o.drag - p
        })
        .collect();
    let xc = DMatrix::from_fn(n, 3, |i, j| match j {
        0 => 1.0,
        1 => obs[i].course.cos(),
        _ => obs[i].course.sin(),
    });
    if let Ok(h) = least_squares("drag residual vs course", &xc, &DVector::from_vec(resid)) {
        let amp = h.beta[1].hypot(h.beta[2]);
        let se = h.std_err[1].hypot(h.std_err[2]);
        let mean_drag = obs.iter().map(|o| o.drag.abs()).sum::<f64>() / n as f64;
        if amp > 3.0 * se && amp > 0.05 && amp > 0.05 * mean_drag {
            warnings.push(DragWarning::WindSuspected {
                amplitude: amp,
                course: h.beta[2].atan2(h.beta[1]),
            });
        }
    }
    Ok(DragResult {
        isotropic: iso,
        with_rotor: rot,
        f_statistic,
        prefers_rotor_drag,
        speed_range: (smin, smax),
        mean_thrust: obs.iter().map(|o| o.thrust).sum::<f64>() / n as f64,
        warnings,
    })
}
