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
//!   `k · f_thrust`) adds `k · f_thrust · |v_xy_b|² / |v|` along `e_v`;
//! - the same two with the quadratic term per body axis (the ballistic-coefficient form of
//!   ArduPilot's EKF3 and PX4's ekf2, [`crate::model::aero::drag_force_body_axes_w`]):
//!   `μ2 (v_x|v_x|, v_y|v_y|, v_z|v_z|)` adds `μ2 Σ|v_i|³ / |v|` along `e_v`. Circles flown
//!   at a constant heading sweep the airflow through every body direction, which tells the
//!   two forms apart (at 45° between the axes the per-axis form is 1/√2 of the isotropic).
//!
//! The report says which model the data prefers: the rotor term by a partial F-test and
//! AIC within each form, the form by AIC (both forms have the same number of parameters;
//! the isotropic one unless the other's AIC is lower by more than 2).

use super::{least_squares, segment_mask, Flight, LsFit, SysidError};
use crate::config::{Config, QuadraticDrag};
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

/// The fits of one form of the quadratic term.
#[derive(Debug, Clone)]
pub struct FormFits {
    /// Without rotor drag: β = [μ1, μ2].
    pub without_rotor: LsFit,
    /// With rotor drag: β = [μ1, μ2, k]; `None` if singular.
    pub with_rotor: Option<LsFit>,
    /// Partial F statistic of adding the rotor-drag term.
    pub f_statistic: f64,
    /// True when the data prefer the rotor-drag model (F above the 1 % critical value and
    /// lower AIC).
    pub prefers_rotor_drag: bool,
}

impl FormFits {
    /// The preferred fit of this form.
    pub fn best(&self) -> &LsFit {
        match (&self.with_rotor, self.prefers_rotor_drag) {
            (Some(r), true) => r,
            _ => &self.without_rotor,
        }
    }

    fn fit(
        obs: &[Obs],
        quad: impl Fn(&Obs) -> f64,
        name: [&'static str; 2],
    ) -> Result<Self, SysidError> {
        let n = obs.len();
        let y = DVector::from_iterator(n, obs.iter().map(|o| o.drag));
        let x2 = DMatrix::from_fn(
            n,
            2,
            |i, j| if j == 0 { obs[i].speed } else { quad(&obs[i]) },
        );
        let without_rotor = least_squares(name[0], &x2, &y)?;
        let x3 = DMatrix::from_fn(n, 3, |i, j| match j {
            0 => obs[i].speed,
            1 => quad(&obs[i]),
            _ => obs[i].rotor_reg,
        });
        let with_rotor = least_squares(name[1], &x3, &y).ok();
        let f_statistic = with_rotor
            .as_ref()
            .map(|r| (without_rotor.sse - r.sse) / (r.sse / (n - 3) as f64))
            .unwrap_or(0.0);
        // F(1, n−3) 1 % critical value ≈ 6.63 for large n.
        let prefers_rotor_drag = with_rotor
            .as_ref()
            .is_some_and(|r| f_statistic > 6.63 && r.aic < without_rotor.aic);
        Ok(Self {
            without_rotor,
            with_rotor,
            f_statistic,
            prefers_rotor_drag,
        })
    }
}

/// Result of `sysid drag`.
#[derive(Debug, Clone)]
pub struct DragResult {
    /// The fits with the isotropic quadratic term (`eq:drag_force`).
    pub isotropic: FormFits,
    /// The fits with the quadratic term per body axis.
    pub body_axes: FormFits,
    /// The form the data prefer: body axes where its preferred fit's AIC is lower than the
    /// isotropic one's by more than 2, else isotropic.
    pub quadratic: QuadraticDrag,
    /// Speed range covered [m/s].
    pub speed_range: (f64, f64),
    /// Mean thrust over the used samples [N] (PX4's MCOEF ≈ k × this).
    pub mean_thrust: f64,
    /// Warnings.
    pub warnings: Vec<DragWarning>,
    /// The samples of the final fit: (speed [m/s], drag along the velocity [N]).
    pub samples: Vec<(f64, f64)>,
}

impl DragResult {
    /// The fits of the preferred form.
    pub fn preferred(&self) -> &FormFits {
        match self.quadratic {
            QuadraticDrag::Isotropic => &self.isotropic,
            QuadraticDrag::BodyAxes => &self.body_axes,
        }
    }

    /// μ1, μ2 of the preferred model.
    pub fn mu(&self) -> (f64, f64) {
        let b = &self.preferred().best().beta;
        (b[0], b[1])
    }

    /// The rotor-drag coefficient k of the preferred model (0 without rotor drag; a
    /// negative estimate, which is not physical, is written as 0).
    pub fn rotor_drag(&self) -> f64 {
        let b = &self.preferred().best().beta;
        b.get(2).map_or(0.0, |k| k.max(0.0))
    }

    /// Whether the preferred model has rotor drag.
    pub fn prefers_rotor_drag(&self) -> bool {
        self.preferred().prefers_rotor_drag
    }
}

impl fmt::Display for DragResult {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let i = &self.isotropic.without_rotor;
        writeln!(
            f,
            "drag identification: {} samples, speed {:.2}–{:.2} m/s, mean thrust {:.2} N",
            i.n, self.speed_range.0, self.speed_range.1, self.mean_thrust
        )?;
        for (label, form) in [
            ("isotropic", &self.isotropic),
            ("body axes", &self.body_axes),
        ] {
            let i = &form.without_rotor;
            writeln!(
                f,
                "  {label:<9}           μ1 = {:.4} ± {:.4}  μ2 = {:.4} ± {:.4}            R² = {:.4}  R²adj = {:.4}  AIC = {:.1}",
                i.beta[0], i.ci95(0), i.beta[1], i.ci95(1), i.r2, i.r2_adj, i.aic
            )?;
            if let Some(r) = &form.with_rotor {
                writeln!(
                    f,
                    "  {label:<9} + rotor   μ1 = {:.4} ± {:.4}  μ2 = {:.4} ± {:.4}  k = {:.5} ± {:.5} s/m (MCOEF ≈ {:.3} /s)  R² = {:.4}  R²adj = {:.4}  AIC = {:.1}",
                    r.beta[0], r.ci95(0), r.beta[1], r.ci95(1), r.beta[2], r.ci95(2),
                    r.beta[2] * self.mean_thrust / 1.0, r.r2, r.r2_adj, r.aic
                )?;
            }
        }
        let form = match self.quadratic {
            QuadraticDrag::Isotropic => "isotropic",
            QuadraticDrag::BodyAxes => "body-axes",
        };
        let p = self.preferred();
        writeln!(
            f,
            "  F(rotor drag) = {:.1}: the data prefer the {form}{} model (95 % CIs; samples decimated)",
            p.f_statistic,
            if p.prefers_rotor_drag { " + rotor-drag" } else { "" }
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
    /// `Σ|v_b,i|³ / |v|`: the body-axes quadratic term along `e_v` per unit μ2.
    axes_reg: f64,
    rotor_reg: f64,
    thrust: f64,
    course: f64,
    alt: f64,
}

/// The observations; with `beta` (μ1, μ2[, k]) of a previous fit in the form `form`, the
/// thrust includes the
/// vertical aerodynamic force that model predicts (the paper's formula neglects it; it
/// matters when the flight has vertical speed, and for the vertical part of rotor drag on a
/// tilted airframe).
fn observations(
    flights: &[Flight],
    cfg: &Config,
    opt: &DragOptions,
    beta: Option<(&[f64], QuadraticDrag)>,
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
            if let Some((b, form)) = beta {
                // Still air: the relative airflow is −v. Two fixed-point passes (the rotor
                // drag depends on the thrust itself).
                for _ in 0..2 {
                    let f_iso_b = match form {
                        QuadraticDrag::Isotropic => -v_b * (b[0] + b[1] * speed),
                        QuadraticDrag::BodyAxes => {
                            -(v_b * b[0] + v_b.component_mul(&v_b.abs()) * b[1])
                        }
                    };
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
                axes_reg: v_b.abs().map(|c| c * c * c).sum() / speed,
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
    let (mut iso, mut axes, mut quadratic);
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
        iso = FormFits::fit(
            &obs,
            |o| o.speed * o.speed,
            ["drag (isotropic)", "drag (isotropic + rotor)"],
        )?;
        axes = FormFits::fit(
            &obs,
            |o| o.axes_reg,
            ["drag (body axes)", "drag (body axes + rotor)"],
        )?;
        // The paper's isotropic form unless the data clearly prefer the other (an AIC lower
        // by more than 2: where the airflow stayed along one body axis the two are the
        // same model).
        quadratic = if axes.best().aic < iso.best().aic - 2.0 {
            QuadraticDrag::BodyAxes
        } else {
            QuadraticDrag::Isotropic
        };
        pass += 1;
        if pass > 4 {
            break;
        }
        let best = match quadratic {
            QuadraticDrag::Isotropic => iso.best(),
            QuadraticDrag::BodyAxes => axes.best(),
        };
        obs = observations(flights, cfg, opt, Some((&best.beta, quadratic)));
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
    let (best, quad): (&LsFit, fn(&Obs) -> f64) = match quadratic {
        QuadraticDrag::Isotropic => (iso.best(), |o| o.speed * o.speed),
        QuadraticDrag::BodyAxes => (axes.best(), |o| o.axes_reg),
    };
    let resid: Vec<f64> = obs
        .iter()
        .map(|o| {
            let mut p = best.beta[0] * o.speed + best.beta[1] * quad(o);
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
        body_axes: axes,
        quadratic,
        speed_range: (smin, smax),
        mean_thrust: obs.iter().map(|o| o.thrust).sum::<f64>() / n as f64,
        warnings,
        samples: obs.iter().map(|o| (o.speed, o.drag)).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::MAX_ROTORS;
    use crate::sysid::Sample;
    use nalgebra::UnitQuaternion;

    /// Circles at 1–5 m/s in still air at a constant heading (north), 20 s per speed, with
    /// a ±0.5 m heave of period 4 s (it varies the thrust, which tells rotor drag from μ1),
    /// the vehicle level (the fit uses only the force balance: the horizontal acceleration
    /// is the drag's), with the aerodynamic force of `truth` and noise of 0.05 m/s² on the
    /// acceleration.
    fn circles(truth: &crate::model::DragModel, mass: f64, g: f64) -> Flight {
        let (dt, radius) = (0.02, 8.0);
        let q = UnitQuaternion::identity();
        let mut samples = Vec::new();
        let mut seed: u64 = 7;
        let mut noise = || {
            // Sum of uniforms (Irwin–Hall, n = 12): close to a unit normal.
            let mut s = 0.0;
            for _ in 0..12 {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                s += (seed >> 11) as f64 / (1u64 << 53) as f64;
            }
            (s - 6.0) * 0.05
        };
        let mut angle: f64 = 0.0;
        for (seg, speed) in [1.0, 2.0, 3.0, 4.0, 5.0].into_iter().enumerate() {
            for i in 0..1000 {
                let t = (seg * 1000 + i) as f64 * dt;
                angle += speed * dt / radius;
                let w = std::f64::consts::TAU / 4.0;
                let (z, vz, az) = (
                    -5.0 + 0.5 * (w * t).sin(),
                    0.5 * w * (w * t).cos(),
                    -0.5 * w * w * (w * t).sin(),
                );
                let mut v_w = Vector3::new(-angle.sin(), angle.cos(), 0.0) * speed;
                v_w.z = vz;
                // m a_z = m g − T + f_z; level, so the rotor drag has no vertical part.
                let f0 = truth.total_force_w(&Vector3::zeros(), &v_w, &q, &Vector3::z(), 0.0);
                let thrust = mass * (g - az) + f0.z;
                let f = truth.total_force_w(&Vector3::zeros(), &v_w, &q, &Vector3::z(), thrust);
                let a_w = Vector3::new(f.x / mass + noise(), f.y / mass + noise(), az + noise());
                samples.push(Sample {
                    t,
                    p_w: Vector3::new(radius * angle.cos(), radius * angle.sin(), z),
                    v_w,
                    a_w,
                    q_wb: q,
                    omega_b: Vector3::zeros(),
                    throttle: [0.4; MAX_ROTORS],
                    n_rotors: 6,
                    theta: Vec::new(),
                    mass_unit: Vec::new(),
                });
            }
        }
        Flight::new("circles", samples).unwrap()
    }

    fn config(mass: f64) -> Config {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/config/hexarotor.toml");
        let mut cfg = Config::load(path).unwrap();
        cfg.vehicle.mass = mass;
        cfg
    }

    #[test]
    fn the_fit_picks_the_form_of_the_quadratic_term() {
        let cfg = config(3.0);
        let g = cfg.vehicle.gravity;
        for (form, mu1, mu2, k) in [
            (QuadraticDrag::BodyAxes, 0.10, 0.09, 0.013),
            (QuadraticDrag::Isotropic, 0.10, 0.09, 0.013),
            (QuadraticDrag::BodyAxes, 0.30, 0.05, 0.0),
        ] {
            let truth = crate::model::DragModel {
                mu1,
                mu2,
                k_rd: k,
                quadratic: form,
            };
            let r = identify(&[circles(&truth, 3.0, g)], &cfg, &DragOptions::default()).unwrap();
            let (m1, m2) = r.mu();
            assert_eq!(r.quadratic, form, "{r}");
            // Within 6 % (the 95 % CI of the weakest case, 0.05 N/(m/s)², is ±6 %).
            assert!((m2 - mu2).abs() < 0.06 * mu2, "μ2 {m2} vs {mu2}\n{r}");
            assert!((m1 - mu1).abs() < 0.02, "μ1 {m1} vs {mu1}\n{r}");
            assert!(
                (r.rotor_drag() - k).abs() < 0.1 * k + 5e-4,
                "k {} vs {k}\n{r}",
                r.rotor_drag()
            );
            assert_eq!(r.prefers_rotor_drag(), k > 0.0, "{r}");
        }
    }
}
