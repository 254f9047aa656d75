//! Whisker coefficient identification (`subsec:sysid`, "Sensor parameters
//! identification") with the propeller wash of issue 7.
//!
//! From flights without wind (`v_wind = 0`, so `v_inf_w = −v_w`), per sensor `i` the model
//!
//! `θ_i = c_i |v_s| [−v_s.y, v_s.x]` (`eq:whisker_measurement`),
//! `v_s = R_B^Sᵀ (−R_W^Bᵀ v_w − ω_b × r + v_wash_b)` (r: the fins, `r_s_b + rod_length z_S`)
//! (`eq:rel_airflow_whisker_in_whisker_frame` plus [`crate::model::prop_wash_b`] with
//! coefficient κ_i), is fitted in the least-squares sense over the whole flight: the
//! paper's per-sample formula `c = |θ| / (|v_s| |[−v_s.y, v_s.x]|)` becomes the linear LS
//! fit of θ on `|v_s| [−v_s.y, v_s.x]` when κ_i = 0 (reported as `coeff_paper`), and a
//! Gauss–Newton fit of (c_i, κ_i) otherwise. Hover segments carry the wash information
//! (there the only airflow is the wash); circle segments carry c_i.
//!
//! With `filter.whisker_model.large_deflection` the fitted model is the filter's
//! large-deflection equilibrium ([`crate::model::whisker_deflection_tilted`]) instead of
//! `eq:whisker_measurement` (`coeff`, `coeff_no_wash`; `coeff_paper` stays the paper's
//! small-angle LS): the same c_i, without the bias the paper's model gets from the
//! shortened lever at large angles and from the airflow along the rod.
//!
//! A sensor whose rod points along the rotor axis (the top whisker) sees the wash along its
//! rod: no deflection, κ unobservable — reported as such.
//!
//! **κ_i from the hover segments** (issue 7: "identified … from hover segments"). The
//! joint fit takes κ_i mostly from the manoeuvres, where the vertical deflection is
//! `≈ c |v| (κ √T + v_z)`, linear in κ and large. There everything the model lacks that
//! grows with the speed (and so with the thrust, which a turn or a climb raises) lands in
//! κ. Measured on the simulated drag-identification circles (guard whiskers, truth κ 0.21):
//! the joint fit gives 0.28–0.29 with the small-angle model; 0.26–0.28 when the simulated
//! rods are massless (their mass loading by the specific force is ~7 % of κ); 0.22–0.24
//! with `filter.whisker_model.large_deflection` (the small-angle model's error on the
//! deflected rod, with airflow along the rod, is the bulk); 0.21–0.22 with both. In a steady
//! hover the specific force is the ground's g (zeroed away with the offsets), the
//! deflections are small and the only airflow is the wash, `v_s = R_B^Sᵀ κ_i √T e3_B`, so
//! there `θ ∝ c_i κ_i² T`: with c_i from the joint fit, the hover samples give κ_i alone
//! (0.200–0.213 in all four cases). When the flights have at least [`MIN_HOVER_SAMPLES`]
//! hover samples (speed below [`HOVER_SPEED`], rate below [`HOVER_RATE`]) and κ_i is
//! observable there, that is the identified κ_i (`wash`); the joint fit's is kept as
//! `wash_joint`. A rod along the rotor axis (the top whisker) sees no hover deflection from
//! the wash: its κ_i stays the joint fit's.
//!
//! **The rods' mass loading** (issue 7, beyond the paper, [`crate::model::mass_loading`]):
//! with `fit_mass` the model has the term `λ_i J (f_s − f_s,zero)` (the IMU's specific force
//! at the pivot, relative to its value when θ was zeroed, [`super::Sample::mass_unit`]).
//! λ_i comes from a weighted linear least-squares fit on the residual of the (c_i, κ_i)
//! model, alternated with its Gauss–Newton (`mass_fit`, `fit_with_mass`); the hover κ_i
//! refinement then uses that λ_i. The loading is a few mrad against tens of mrad of model
//! error at speed that correlates with the specific force, so the weights favour the slow,
//! manoeuvring samples; the fit is pooled over the rods too, for rods whose own λ_i is not
//! observable (the top rod: in free flight its load is the drag over the mass, collinear
//! with its airflow).

use super::{Flight, SysidError};
use crate::config::Config;
use crate::model::{
    airflow_at_whisker_s, prop_wash_b, whisker_deflection, RotorModel, WhiskerGeometry,
};
use nalgebra::{Matrix3, Vector2, Vector3};
use std::fmt;

/// Options of the whisker fit.
#[derive(Debug, Clone, Copy)]
pub struct WhiskerOptions {
    /// Real thrust = `thrust_scale` × the config's curve (from `sysid thrust`), used for
    /// the wash's √T.
    pub thrust_scale: f64,
    /// One sample per this interval [s].
    pub decimate: f64,
    /// Fit the propeller wash (else the paper's model, κ = 0).
    pub fit_wash: bool,
    /// Fit the rods' mass coefficient λ_i (else the paper's massless rod, λ = 0).
    pub fit_mass: bool,
    /// The drag model's relative error ε for the weights of the λ fit (see `mass_fit`).
    /// Default 1: a sample's weight halves at |θ̂| = σ₀ = 2 mrad, so λ comes from the slow
    /// flight. On the simulated flights (truth 0.90e-3) the guards' λ read 0.62–0.92e-3 with
    /// it (joystick, heaving and level circles), 0.11–7.3e-3 unweighted.
    pub mass_rel_error: f64,
}

impl Default for WhiskerOptions {
    fn default() -> Self {
        Self {
            thrust_scale: 1.0,
            decimate: 0.04,
            fit_wash: true,
            fit_mass: true,
            mass_rel_error: 1.0,
        }
    }
}

/// Identification result of one sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorFit {
    /// Whisker id.
    pub id: u8,
    /// Samples used.
    pub n: usize,
    /// The configured coefficient [rad/(m/s)²].
    pub coeff_config: f64,
    /// The paper's model (no wash) LS coefficient.
    pub coeff_paper: f64,
    /// c_i of the configured model (large deflection when
    /// `filter.whisker_model.large_deflection`) without the wash term, κ_i = 0: what the
    /// filter needs where the wash is unobservable. The paper's c_i without that option.
    pub coeff_no_wash: f64,
    /// Identified c_i (with the wash term when fitted).
    pub coeff: f64,
    /// 95 % half-width of c_i.
    pub coeff_ci95: f64,
    /// Identified wash coefficient κ_i [(m/s)/√N] (0 when not fitted): from the hover
    /// samples when [`Self::n_hover`] > 0, else the joint fit's.
    pub wash: f64,
    /// 95 % half-width of κ_i (infinite when unobservable).
    pub wash_ci95: f64,
    /// κ_i of the joint (c_i, κ_i) fit over all samples [(m/s)/√N].
    pub wash_joint: f64,
    /// Hover samples κ_i was refined on (0: not refined, κ_i is the joint fit's).
    pub n_hover: usize,
    /// Whether κ_i is observable from these data.
    pub wash_observable: bool,
    /// Identified mass coefficient λ_i [rad/(m/s²)] of the fit with the wash (0 when not
    /// fitted).
    pub mass: f64,
    /// 95 % half-width of λ_i (infinite when not fitted).
    pub mass_ci95: f64,
    /// λ_i of the fit without the wash (κ_i = 0), with [`Self::coeff_no_wash`].
    pub mass_no_wash: f64,
    /// Whether [`Self::mass_no_wash`] is observable (same rule as [`Self::mass_observable`]).
    pub mass_no_wash_observable: bool,
    /// Whether λ_i is observable from these data (its 95 % half-width below half its size,
    /// or below 1e-4 rad/(m/s²)), and the rod is not along the thrust axis
    /// ([`Self::along_thrust`]).
    pub mass_observable: bool,
    /// The rod points along the rotor axis z_B (|z_S · z_B| > [`ALONG_THRUST_COS`]): its load
    /// in free flight is the drag (and touch) over the mass, collinear with its airflow, so
    /// its own λ_i is left out of the pooled fit and not used.
    pub along_thrust: bool,

    /// RMS residual of θ [rad] (both axes).
    pub rms_residual: f64,
    /// RMS residual of the paper's model [rad].
    pub rms_residual_paper: f64,
    /// Exponent n of `|θ| ∝ |v_s|^n` (quadratic law: 2); NaN if too few fast samples.
    pub exponent: f64,
    /// The samples used, for plotting `eq:whisker_measurement`: (`√(|v_s| |v_s,xy|)` [m/s]
    /// with the identified wash, `|θ − λ_i J f_s|` [rad]); the paper's model is
    /// `|θ| = c_i x²` in these coordinates.
    pub samples: Vec<(f64, f64)>,
}

/// Result of `sysid whiskers`.
#[derive(Debug, Clone)]
pub struct WhiskerResult {
    /// Per sensor, config order.
    pub sensors: Vec<SensorFit>,
    /// λ and its 95 % half-width pooled over the sensors not along the thrust axis (the rods
    /// of one build), from the fits with the wash; `None` when λ was not fitted.
    pub mass_pooled: Option<(f64, f64)>,
}

impl WhiskerResult {
    /// The mass coefficient the data give sensor `k` with the fit with (`with_wash`) or
    /// without the wash: its own λ where observable, else the pooled λ where that is
    /// observable (a rod along the thrust axis, like the top whisker, has in free flight a
    /// load that is the drag over the mass, collinear with its airflow: λ is not observable
    /// from its own readings, but the rods are one build), else `None`. May be negative
    /// (the data's optimum, not yet held to physics: see [`Self::config_values`]).
    pub fn mass_coeff(&self, k: usize, with_wash: bool) -> Option<f64> {
        let s = self.sensors.get(k)?;
        let own = if with_wash {
            s.mass_observable.then_some(s.mass)
        } else {
            s.mass_no_wash_observable.then_some(s.mass_no_wash)
        };
        own.or_else(|| {
            self.mass_pooled
                .filter(|(l, ci)| *ci < 0.5 * l.abs().max(2e-4))
                .map(|(l, _)| l)
        })
    }

    /// What `--write-config` writes for sensor `k`: only physical values the data support.
    ///
    /// - κ_i observable and ≥ 0: the joint fit (c_i, κ_i); observable but < 0 (an upward
    ///   wash) the constrained optimum, κ_i = 0 with the c_i of the fit without the wash;
    ///   not observable: c_i of the fit without the wash, κ_i kept (the prior).
    /// - c_i not a finite number > 0: kept.
    /// - λ_i (own, else pooled) observable and ≥ 0: written; < 0: 0 (the constrained
    ///   optimum); not observable: kept.
    ///
    /// `None` keeps the config's value; every kept or corrected value has a note.
    pub fn config_values(&self, k: usize) -> Option<ConfigValues> {
        let s = self.sensors.get(k)?;
        let mut v = ConfigValues::default();
        let with_wash = s.wash_observable && s.wash.is_finite() && s.wash >= 0.0;
        let c = if with_wash {
            v.wash = Some(s.wash);
            s.coeff
        } else if s.wash_observable {
            v.notes.push(format!(
                "κ {:.4} < 0 (an upward wash) is not physical: κ = 0 and the c of the fit without the wash",
                s.wash
            ));
            v.wash = Some(0.0);
            s.coeff_no_wash
        } else {
            v.notes
                .push("κ not observable from these flights: kept the configured value".into());
            s.coeff_no_wash
        };
        if c.is_finite() && c > 0.0 {
            v.coeff = Some(c);
        } else {
            v.notes.push(format!(
                "c {c:.5} is not a positive coefficient: kept the configured value"
            ));
        }
        match self.mass_coeff(k, with_wash || !s.wash_observable) {
            Some(l) if l.is_finite() && l >= 0.0 => v.mass = Some(l),
            Some(l) => {
                v.notes.push(format!(
                    "λ {:.4} mrad/(m/s²) < 0 is not physical: λ = 0",
                    l * 1e3
                ));
                v.mass = Some(0.0);
            }
            None => v
                .notes
                .push("λ not observable from these flights: kept the configured value".into()),
        }
        Some(v)
    }
}

/// The values [`WhiskerResult::config_values`] writes for one sensor (`None`: keep the
/// config's), with notes on what was kept or held to physics.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ConfigValues {
    /// `coeff` c_i.
    pub coeff: Option<f64>,
    /// `wash_coeff` κ_i.
    pub wash: Option<f64>,
    /// `mass_coeff` λ_i.
    pub mass: Option<f64>,
    /// What was kept or corrected, and why.
    pub notes: Vec<String>,
}

impl fmt::Display for WhiskerResult {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "whisker identification (no-wind flights, v_air = −v):")?;
        writeln!(
            f,
            "  id      n   c_config   c_paper        c_i ± 95%           κ_wash ± 95% [(m/s)/√N]   λ_mass ± 95% [mrad/(m/s²)]   rms θ [mrad] (paper)   n (θ∝|v|^n)"
        )?;
        for s in &self.sensors {
            let wash = if s.wash_observable {
                format!("{:8.4} ± {:.4}", s.wash, s.wash_ci95)
            } else {
                "  unobservable     ".to_string()
            };
            let mass = if s.mass_ci95.is_finite() {
                format!(
                    "{:7.4} ± {:.4}{}",
                    1e3 * s.mass,
                    1e3 * s.mass_ci95,
                    if s.mass_observable { " " } else { "?" }
                )
            } else {
                "  not fitted      ".to_string()
            };
            writeln!(
                f,
                "  {:2} {:6}   {:.5}   {:.5}   {:.5} ± {:.5}   {}        {}          {:6.2} ({:6.2})        {:.2}",
                s.id,
                s.n,
                s.coeff_config,
                s.coeff_paper,
                s.coeff,
                s.coeff_ci95,
                wash,
                mass,
                1e3 * s.rms_residual,
                1e3 * s.rms_residual_paper,
                s.exponent
            )?;
            if s.n_hover > 0 {
                writeln!(
                    f,
                    "     κ_wash from {} hover samples, c_i fixed (joint fit over all samples: {:.4})",
                    s.n_hover, s.wash_joint
                )?;
            }
            if (s.exponent - 2.0).abs() > 0.3 {
                writeln!(f, "  WARNING: sensor {}: deflection does not follow the quadratic law (n = {:.2})", s.id, s.exponent)?;
            }
        }
        if let Some((l, ci)) = self.mass_pooled {
            writeln!(
                f,
                "  mass loading λ pooled over the rods: {:.4} ± {:.4} mrad/(m/s²) (? = not observable; a rod without its own λ gets the pooled one if observable)",
                1e3 * l,
                1e3 * ci
            )?;
        }
        Ok(())
    }
}

struct Obs {
    theta: Vector2<f64>,
    v_b: Vector3<f64>,
    wash_unit: f64,
    /// A steady-hover sample (speed < [`HOVER_SPEED`], rate < [`HOVER_RATE`]).
    hover: bool,
    /// Mass-loading deflection per unit λ (zero when not measured).
    mass_unit: Vector2<f64>,
}

/// Largest speed of a hover sample for the κ refinement \[m/s\].
pub const HOVER_SPEED: f64 = 0.3;
/// Largest angular rate of a hover sample \[rad/s\].
pub const HOVER_RATE: f64 = 0.2;
/// Fewest hover samples (after decimation) for the hover κ refinement.
pub const MIN_HOVER_SAMPLES: usize = 100;
/// Hover samples whose residual exceeds this multiple of the median residual are left out
/// of the hover κ refinement's second pass (a 2-D Gaussian residual exceeds 5 × its median,
/// ≈ 6 σ, with probability ~1e-8).
pub const HOVER_OUTLIER_FACTOR: f64 = 5.0;

/// κ of the configured model from the hover samples alone with c fixed (1-D Gauss–Newton
/// from `kappa0`, then once more without the samples whose residual exceeds
/// [`HOVER_OUTLIER_FACTOR`] × the median residual: the chips' rare corrupted readings would
/// otherwise dominate a signal of ~1 mrad); returns `(κ, Σ (∂θ/∂κ)², residual sum of
/// squares, samples used)`, or `None` with fewer than [`MIN_HOVER_SAMPLES`] hover samples.
fn hover_kappa(
    g: &WhiskerGeometry,
    obs: &[Obs],
    c: f64,
    kappa0: f64,
    lambda: f64,
) -> Option<(f64, f64, f64, usize)> {
    let mut used: Vec<&Obs> = obs.iter().filter(|o| o.hover).collect();
    if used.len() < MIN_HOVER_SAMPLES {
        return None;
    }
    // Start on the positive branch (θ depends on κ through κ|κ| in hover).
    let mut kappa = kappa0.abs().max(0.05);
    let h = 1e-4;
    let mut info = 0.0;
    for pass in 0..2 {
        if pass == 1 {
            let mut r: Vec<f64> = used
                .iter()
                .map(|o| (o.theta - predict(g, o, c, kappa, lambda)).norm())
                .collect();
            r.sort_by(f64::total_cmp);
            let limit = HOVER_OUTLIER_FACTOR * r[r.len() / 2];
            used.retain(|o| (o.theta - predict(g, o, c, kappa, lambda)).norm() <= limit);
            if used.len() < MIN_HOVER_SAMPLES {
                return None;
            }
        }
        for _ in 0..30 {
            let (mut jtj, mut jtr) = (0.0, 0.0);
            for o in &used {
                let r = o.theta - predict(g, o, c, kappa, lambda);
                let d = (predict(g, o, c, kappa + h, lambda) - predict(g, o, c, kappa - h, lambda))
                    / (2.0 * h);
                jtj += d.norm_squared();
                jtr += d.dot(&r);
            }
            info = jtj;
            if jtj <= 1e-18 {
                return Some((kappa, 0.0, f64::NAN, used.len()));
            }
            let step = (jtr / jtj).clamp(-0.5 * kappa, 0.5 * kappa);
            kappa += step;
            if step.abs() < 1e-7 {
                break;
            }
        }
    }
    let sse = used
        .iter()
        .map(|o| (o.theta - predict(g, o, c, kappa, lambda)).norm_squared())
        .sum();
    Some((kappa, info, sse, used.len()))
}

/// The airflow at the sensor in S for the observation with the wash coefficient κ.
fn airflow_s(g: &WhiskerGeometry, o: &Obs, kappa: f64) -> Vector3<f64> {
    let v_inf_b = o.v_b + Vector3::new(0.0, 0.0, kappa * o.wash_unit);
    airflow_at_whisker_s(&v_inf_b, &Vector3::zeros(), &Vector3::zeros(), &g.r_bs)
}

/// The paper's deflection `eq:whisker_measurement` (linear in c).
fn predict_paper(g: &WhiskerGeometry, o: &Obs, c: f64) -> Vector2<f64> {
    whisker_deflection(&airflow_s(g, o, 0.0), c)
}

/// The configured model's deflection (the filter's: wash, and the large-deflection
/// equilibrium when `filter.whisker_model.large_deflection` is set), plus the rods' mass
/// loading λ · `mass_unit` ([`crate::model::mass_loading_deflection`]).
fn predict(g: &WhiskerGeometry, o: &Obs, c: f64, kappa: f64, lambda: f64) -> Vector2<f64> {
    WhiskerGeometry { coeff: c, ..*g }.deflection_s(&airflow_s(g, o, kappa)) + o.mass_unit * lambda
}

/// A Gauss–Newton fit of the configured model's parameters `p = (c, κ, λ)`.
#[derive(Clone)]
struct Fit {
    p: Vector3<f64>,
    /// JᵀJ, with identity rows/columns for the parameters not fitted.
    info: Matrix3<f64>,
}

/// Gauss–Newton fit of c and, with `fit_wash`, κ (else 0) of the configured model, from
/// `c0`, with the mass coefficient held at `lambda` (the parameter vector is `(c, κ, λ)`).
fn gauss_newton(g: &WhiskerGeometry, obs: &[Obs], c0: f64, fit_wash: bool, lambda: f64) -> Fit {
    let fit_mass = false;
    let active = [true, fit_wash, fit_mass];
    let mut p = Vector3::new(c0, 0.0, lambda);
    let mut info = Matrix3::identity();
    for _ in 0..30 {
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        let (hc, hk) = (1e-6 * p.x.abs().max(1e-6), 1e-4);
        for o in obs {
            let pr = predict(g, o, p.x, p.y, p.z);
            let r = o.theta - pr;
            // The paper's model is linear in c; the large-deflection one is not.
            let dc = if g.large_deflection {
                (predict(g, o, p.x + hc, p.y, p.z) - predict(g, o, p.x - hc, p.y, p.z)) / (2.0 * hc)
            } else {
                (pr - o.mass_unit * p.z) / p.x
            };
            let dk = if fit_wash {
                (predict(g, o, p.x, p.y + hk, p.z) - predict(g, o, p.x, p.y - hk, p.z)) / (2.0 * hk)
            } else {
                Vector2::zeros()
            };
            // Linear in λ.
            let dl = if fit_mass {
                o.mass_unit
            } else {
                Vector2::zeros()
            };
            for k in 0..2 {
                let j = Vector3::new(dc[k], dk[k], dl[k]);
                jtj += j * j.transpose();
                jtr += j * r[k];
            }
        }
        for (k, on) in active.iter().enumerate() {
            if !on {
                jtj.row_mut(k).fill(0.0);
                jtj.column_mut(k).fill(0.0);
                jtj[(k, k)] = 1.0;
                jtr[k] = 0.0;
            }
        }
        info = jtj;
        let Some(step) = jtj.try_inverse().map(|i| i * jtr) else {
            break;
        };
        p += step;
        if step.x.abs() < 1e-9 * p.x.abs() && step.y.abs() < 1e-7 && step.z.abs() < 1e-9 {
            break;
        }
    }
    Fit { p, info }
}

/// Sums of the weighted linear least-squares fit of λ on the residual of the drag and wash
/// model ([`mass_fit`]); they add up over sensors for the pooled λ.
#[derive(Debug, Clone, Copy, Default)]
struct MassSums {
    /// Σ w u·r.
    ur: f64,
    /// Σ w |u|².
    uu: f64,
    /// Σ w |r|².
    rr: f64,
    /// Residual components.
    m: usize,
}

impl MassSums {
    fn add(&mut self, o: &Self) {
        self.ur += o.ur;
        self.uu += o.uu;
        self.rr += o.rr;
        self.m += o.m;
    }

    /// λ and its 95 % half-width (infinite without information).
    fn lambda(&self) -> (f64, f64) {
        if self.uu <= 0.0 || self.m < 2 {
            return (0.0, f64::INFINITY);
        }
        let l = self.ur / self.uu;
        let chi2 = (self.rr - l * self.ur).max(0.0);
        (l, 1.96 * (chi2 / (self.m - 1) as f64 / self.uu).sqrt())
    }
}

/// A rod with |z_S · z_B| above this is along the thrust axis ([`SensorFit::along_thrust`]).
pub const ALONG_THRUST_COS: f64 = 0.9;

/// The noise floor σ₀ of the weighted λ fit \[rad\] (chip noise and turbulence in hover).
const MASS_FIT_SIGMA0: f64 = 2e-3;

/// The weighted least-squares sums of λ for the model `(c, κ)`: residual
/// `r = θ − θ̂(c, κ)` on the regressor `u` (the mass-loading deflection per unit λ), each
/// sample weighted by `1 / (σ₀² + (ε |θ̂|)²)` with ε = `rel_error`, the relative error of the
/// drag model (the filter's own `r_theta`/`r_theta_rel` noise model). The mass loading is a
/// few mrad; the drag model's error at speed is tens (the rods' large deflection, the fins'
/// anisotropy), and it correlates with the specific force, which grows with the drag: the
/// weights take λ from the slow, manoeuvring samples, where the mass loading is not buried.
fn mass_fit(
    g: &WhiskerGeometry,
    obs: &[Obs],
    c: f64,
    kappa: f64,
    fit_wash: bool,
    rel_error: f64,
) -> MassSums {
    let mut s = MassSums::default();
    // With the wash, κ is refitted in the same weighted fit (the wash also grows with the
    // thrust, like the guard rods' load): its direction is projected out of u and r.
    let (mut kk, mut ku, mut kr) = (0.0, 0.0, 0.0);
    let hk = 1e-4;
    for o in obs {
        let th = predict(g, o, c, kappa, 0.0);
        let w = 1.0 / (MASS_FIT_SIGMA0 * MASS_FIT_SIGMA0 + (rel_error * th.norm()).powi(2));
        let r = o.theta - th;
        s.ur += w * o.mass_unit.dot(&r);
        s.uu += w * o.mass_unit.norm_squared();
        s.rr += w * r.norm_squared();
        s.m += 2;
        if fit_wash {
            let dk = (predict(g, o, c, kappa + hk, 0.0) - predict(g, o, c, kappa - hk, 0.0))
                / (2.0 * hk);
            kk += w * dk.norm_squared();
            ku += w * dk.dot(&o.mass_unit);
            kr += w * dk.dot(&r);
        }
    }
    if fit_wash && kk > 0.0 {
        s.ur -= ku * kr / kk;
        s.uu -= ku * ku / kk;
        s.rr -= kr * kr / kk;
        s.m -= 1;
    }
    s
}

/// The drag-and-wash fit `(c, κ)` (GN, `fit_wash`) alternated with the weighted λ fit
/// ([`mass_fit`]) twice from λ = 0 (λ only with `fit_mass`); returns the final fit and the λ
/// sums.
fn fit_with_mass(
    g: &WhiskerGeometry,
    obs: &[Obs],
    c0: f64,
    fit_wash: bool,
    fit_mass: bool,
    rel_error: f64,
) -> (Fit, MassSums) {
    let mut fit = gauss_newton(g, obs, c0, fit_wash, 0.0);
    let mut sums = MassSums::default();
    if fit_mass {
        for _ in 0..2 {
            sums = mass_fit(g, obs, fit.p.x, fit.p.y, fit_wash, rel_error);
            fit = gauss_newton(g, obs, fit.p.x, fit_wash, sums.lambda().0);
        }
        sums = mass_fit(g, obs, fit.p.x, fit.p.y, fit_wash, rel_error);
    }
    (fit, sums)
}

/// Identifies c_i (and κ_i) of every configured whisker.
pub fn identify(
    flights: &[Flight],
    cfg: &Config,
    opt: &WhiskerOptions,
) -> Result<WhiskerResult, SysidError> {
    let rotors = RotorModel::from_config(cfg).map_err(|e| SysidError::Config {
        file: "config".into(),
        message: e.to_string(),
    })?;
    let mut sensors = Vec::new();
    let mut pooled = MassSums::default();
    for (k, wc) in cfg.whiskers.iter().enumerate() {
        let geo = WhiskerGeometry::from_configs(wc, &cfg.filter.whisker_model).ok_or(
            SysidError::Config {
                file: "config".into(),
                message: format!("whisker {}: invalid rotation", wc.id),
            },
        )?;
        let mut obs = Vec::new();
        for fl in flights {
            let mut t_last = f64::NEG_INFINITY;
            for s in &fl.samples {
                let Some(th) = s.theta.get(k) else { continue };
                let airborne =
                    s.throttle[..s.n_rotors].iter().sum::<f64>() / s.n_rotors.max(1) as f64 > 0.1;
                if !airborne || !th.iter().all(|x| x.is_finite()) || s.t - t_last < opt.decimate {
                    continue;
                }
                t_last = s.t;
                let thrust: Vec<f64> = (0..s.n_rotors.min(rotors.len()))
                    .map(|i| opt.thrust_scale * rotors.thrust(i, s.throttle[i].clamp(0.0, 1.0)))
                    .collect();
                // Airflow at the sensor without wash, body frame (rotation lever arm included).
                let v_inf_b =
                    -s.q_wb.inverse_transform_vector(&s.v_w) - s.omega_b.cross(&geo.r_air_b);
                let mass_unit = s
                    .mass_unit
                    .get(k)
                    .copied()
                    .filter(|u| u.iter().all(|x| x.is_finite()))
                    .unwrap_or_else(Vector2::zeros);
                obs.push(Obs {
                    theta: *th,
                    v_b: v_inf_b,
                    wash_unit: prop_wash_b(1.0, &thrust).z,
                    hover: s.v_w.norm() < HOVER_SPEED && s.omega_b.norm() < HOVER_RATE,
                    mass_unit,
                });
            }
        }
        let n = obs.len();
        if n < 20 {
            return Err(SysidError::TooFewSamples {
                what: "whiskers",
                have: n,
                need: 20,
            });
        }
        // Paper model: linear LS θ ≈ c φ, φ = |v_s| [−v_s.y, v_s.x].
        let (mut num, mut den) = (0.0, 0.0);
        for o in &obs {
            let phi = predict_paper(&geo, o, 1.0);
            num += phi.dot(&o.theta);
            den += phi.norm_squared();
        }
        if den <= 0.0 {
            return Err(SysidError::Singular { what: "whiskers" });
        }
        let c_paper = num / den;
        let sse = |p: &Vector3<f64>| {
            obs.iter()
                .map(|o| (o.theta - predict(&geo, o, p.x, p.y, p.z)).norm_squared())
                .sum::<f64>()
        };
        // λ needs a regressor that varies: none without IMU data.
        let fit_mass = opt.fit_mass
            && obs.iter().map(|o| o.mass_unit.norm_squared()).sum::<f64>() > 1e-6 * n as f64;
        let rms_paper = (obs
            .iter()
            .map(|o| (o.theta - predict_paper(&geo, o, c_paper)).norm_squared())
            .sum::<f64>()
            / (2 * n) as f64)
            .sqrt();
        // Gauss–Newton on (c, κ) of the configured model, and on c alone (κ = 0), each with
        // the weighted λ fit alternated.
        let rel = opt.mass_rel_error;
        let (no_wash, no_wash_sums) = fit_with_mass(&geo, &obs, c_paper, false, fit_mass, rel);
        let c_no_wash = no_wash.p.x;
        let (fit, sums) = if opt.fit_wash {
            fit_with_mass(&geo, &obs, c_no_wash, true, fit_mass, rel)
        } else {
            (no_wash.clone(), no_wash_sums)
        };
        let (c, kappa) = (fit.p.x, fit.p.y);
        let (lambda, mass_ci95) = if fit_mass {
            sums.lambda()
        } else {
            (0.0, f64::INFINITY)
        };
        let along_thrust = geo.r_bs.column(2).z.abs() > ALONG_THRUST_COS;
        if fit_mass && !along_thrust {
            pooled.add(&sums);
        }
        let s_final = sse(&fit.p);
        let n_par = 1 + usize::from(opt.fit_wash);
        let s2 = s_final / (2 * n - n_par) as f64;
        let ci = |k: usize| match fit.info.try_inverse() {
            Some(cov) => 1.96 * (s2 * cov[(k, k)]).sqrt(),
            None => f64::INFINITY,
        };
        let coeff_ci95 = if n_par > 1 {
            ci(0)
        } else {
            1.96 * (s_final / (2 * n - 1) as f64 / den).sqrt()
        };
        let wash_ci95 = if opt.fit_wash { ci(1) } else { f64::INFINITY };
        let mut wash_observable =
            opt.fit_wash && wash_ci95.is_finite() && wash_ci95 < 0.5 * kappa.abs().max(0.05);
        let (wash_joint, mut wash_ci95, mut n_hover) = (kappa, wash_ci95, 0);
        let mut kappa = kappa;
        if wash_observable {
            if let Some((kh, info, sse, nh)) = hover_kappa(&geo, &obs, c, kappa, lambda) {
                let ci = 1.96 * (sse / (2 * nh - 1) as f64 / info).sqrt();
                if info > 0.0 && ci.is_finite() && ci < 0.2 * kh {
                    (kappa, wash_ci95, n_hover) = (kh, ci, nh);
                }
            }
            wash_observable = true;
        }
        let mass_observable = fit_mass
            && !along_thrust
            && mass_ci95.is_finite()
            && mass_ci95 < 0.5 * lambda.abs().max(2e-4);
        // Quadratic law: |θ| |v_s| / |v_s,xy| = c |v_s|^n.
        let (mut sx, mut sy, mut sxx, mut sxy, mut m) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for o in &obs {
            let v_s = geo
                .r_bs
                .tr_mul(&(o.v_b + Vector3::new(0.0, 0.0, kappa * o.wash_unit)));
            let (sp, xy) = (v_s.norm(), v_s.xy().norm());
            let th = (o.theta - o.mass_unit * lambda).norm();
            if sp > 1.0 && xy > 0.5 * sp && th > 0.0 {
                let (x, y) = (sp.ln(), (th * sp / xy).ln());
                sx += x;
                sy += y;
                sxx += x * x;
                sxy += x * y;
                m += 1.0;
            }
        }
        let samples = obs
            .iter()
            .map(|o| {
                let v_s = geo
                    .r_bs
                    .tr_mul(&(o.v_b + Vector3::new(0.0, 0.0, kappa * o.wash_unit)));
                (
                    (v_s.norm() * v_s.xy().norm()).sqrt(),
                    (o.theta - o.mass_unit * lambda).norm(),
                )
            })
            .collect();
        let exponent = if m >= 20.0 && (m * sxx - sx * sx) > 1e-6 * m * m {
            (m * sxy - sx * sy) / (m * sxx - sx * sx)
        } else {
            f64::NAN
        };
        sensors.push(SensorFit {
            id: wc.id,
            n,
            coeff_config: wc.coeff,
            coeff_paper: c_paper,
            coeff_no_wash: c_no_wash,
            coeff: c,
            coeff_ci95,
            wash: kappa,
            wash_ci95,
            wash_joint,
            n_hover,
            wash_observable,
            mass: lambda,
            mass_ci95,
            mass_no_wash: no_wash_sums.lambda().0,
            along_thrust,
            mass_no_wash_observable: fit_mass && !along_thrust && {
                let (l, ci) = no_wash_sums.lambda();
                ci < 0.5 * l.abs().max(2e-4)
            },
            mass_observable,
            rms_residual: (s_final / (2 * n) as f64).sqrt(),
            rms_residual_paper: rms_paper,
            exponent,
            samples,
        });
    }
    let (l, ci) = pooled.lambda();
    let mass_pooled = (pooled.m > 0).then_some((l, ci));
    Ok(WhiskerResult {
        sensors,
        mass_pooled,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sysid::{Sample, MAX_ROTORS};
    use nalgebra::UnitQuaternion;

    /// A synthetic no-wind flight of the shipped airframe: a 15 s hover at the hover
    /// thrust, then level circles (3.5 m radius) at 1–4 m/s whose thrust grows as
    /// `m g √(1 + (v²/(r g))²)`. θ is the configured model with (c, κ) = the config's,
    /// plus, on the guard whiskers, a deflection that grows with the specific force as the
    /// rods' mass loading does: `Δθ = −λ (T / T_hover − 1)` on the axis the wash pushes.
    fn flight(cfg: &Config, lambda: f64) -> Flight {
        let rotors = RotorModel::from_config(cfg).unwrap();
        let n = rotors.len();
        let weight = cfg.vehicle.mass * cfg.vehicle.gravity;
        let geo: Vec<WhiskerGeometry> = cfg
            .whiskers
            .iter()
            .map(|w| WhiskerGeometry::from_configs(w, &cfg.filter.whisker_model).unwrap())
            .collect();
        let mut samples = Vec::new();
        for k in 0..1500 {
            let t = 0.05 * k as f64;
            let (v_w, total) = if k < 300 {
                (Vector3::zeros(), weight)
            } else {
                let v = 1.0 + 3.0 * ((k - 300) % 300) as f64 / 300.0;
                let psi = 0.07 * k as f64;
                let a = v * v / 3.5;
                (
                    Vector3::new(v * psi.cos(), v * psi.sin(), 0.0),
                    weight * (1.0 + (a / cfg.vehicle.gravity).powi(2)).sqrt(),
                )
            };
            let u = rotors.throttle_for_thrust(0, total / n as f64);
            let mut throttle = [0.0; MAX_ROTORS];
            throttle[..n].fill(u);
            let per_rotor = rotors.thrust(0, u);
            let theta = cfg
                .whiskers
                .iter()
                .zip(&geo)
                .enumerate()
                .map(|(i, (w, g))| {
                    let v_b = -v_w + Vector3::new(0.0, 0.0, w.wash_coeff * per_rotor.sqrt());
                    let mut th = g.deflection_s(&g.r_bs.tr_mul(&v_b));
                    if i > 0 {
                        th.y -= lambda * (per_rotor * n as f64 / weight - 1.0);
                    }
                    th
                })
                .collect();
            samples.push(Sample {
                t,
                p_w: Vector3::zeros(),
                v_w,
                a_w: Vector3::zeros(),
                q_wb: UnitQuaternion::identity(),
                omega_b: Vector3::zeros(),
                throttle,
                n_rotors: n,
                theta,
                mass_unit: vec![],
            });
        }
        Flight::new("synthetic", samples).unwrap()
    }

    fn shipped() -> Config {
        Config::from_toml_str(include_str!("../../config/hexarotor.toml"), "h.toml").unwrap()
    }

    #[test]
    fn hover_samples_give_kappa_where_the_joint_fit_absorbs_thrust_correlated_errors() {
        let cfg = shipped();
        // Exact model: the joint fit and the hover refinement both recover (c, κ).
        let r = identify(&[flight(&cfg, 0.0)], &cfg, &WhiskerOptions::default()).unwrap();
        for (s, w) in r.sensors.iter().zip(&cfg.whiskers).skip(1) {
            assert_eq!(s.n_hover, 300, "sensor {}", s.id);
            assert!((s.coeff - w.coeff).abs() < 1e-6 * w.coeff, "{s:?}");
            assert!((s.wash - w.wash_coeff).abs() < 1e-4 * w.wash_coeff, "{s:?}");
            assert!(
                (s.wash_joint - w.wash_coeff).abs() < 1e-4 * w.wash_coeff,
                "{s:?}"
            );
        }
        // 5 mrad at 1.10 × the hover thrust (the 4 m/s circles): the joint fit books it as
        // wash (κ high), the hover (where it is zero) does not.
        let r = identify(&[flight(&cfg, 0.05)], &cfg, &WhiskerOptions::default()).unwrap();
        for (s, w) in r.sensors.iter().zip(&cfg.whiskers).skip(1) {
            assert!(s.wash_observable && s.n_hover == 300, "{s:?}");
            eprintln!(
                "sensor {}: joint κ {:.4}, hover κ {:.4}, true {:.4}",
                s.id, s.wash_joint, s.wash, w.wash_coeff
            );
            assert!(
                s.wash_joint > 1.1 * w.wash_coeff,
                "sensor {}: joint κ {} vs {}",
                s.id,
                s.wash_joint,
                w.wash_coeff
            );
            assert!(
                (s.wash - w.wash_coeff).abs() < 0.005 * w.wash_coeff,
                "sensor {}: hover κ {} vs {}",
                s.id,
                s.wash,
                w.wash_coeff
            );
        }
        // The top whisker (rod along the rotor axis): the hover has no information on κ,
        // so it keeps the joint fit's result.
        assert_eq!(r.sensors[0].n_hover, 0);
        assert_eq!(r.sensors[0].wash, r.sensors[0].wash_joint);
    }

    #[test]
    fn too_short_a_hover_keeps_the_joint_fit() {
        let cfg = shipped();
        let mut f = flight(&cfg, 0.05);
        f.samples.drain(..300 - MIN_HOVER_SAMPLES / 2);
        let r = identify(&[f], &cfg, &WhiskerOptions::default()).unwrap();
        assert!(r
            .sensors
            .iter()
            .all(|s| s.n_hover == 0 && s.wash == s.wash_joint));
    }

    #[test]
    fn the_mass_coefficient_is_recovered_from_model_consistent_readings() {
        // The synthetic flight of the configured model (no mass loading of its own) with a
        // regressor of a few m/s² per rod (as a manoeuvre's specific force gives) and the
        // readings loaded by λ = 9e-4 rad/(m/s²) through it: the weighted fit recovers λ on
        // every guard rod and pooled; the top rod (along the thrust axis) is not used on its
        // own and gets the pooled λ; without the regressor, or with `fit_mass` off, λ = 0.
        let cfg = shipped();
        let lambda = 9e-4;
        let mut f = flight(&cfg, 0.0);
        for s in &mut f.samples {
            let u: Vec<Vector2<f64>> = (0..cfg.whiskers.len())
                .map(|i| {
                    let w = 0.9 + 0.3 * i as f64;
                    Vector2::new(2.0 * (w * s.t).sin(), 1.5 * (0.7 * w * s.t).cos() - 0.3)
                })
                .collect();
            for (th, u) in s.theta.iter_mut().zip(&u) {
                *th += u * lambda;
            }
            s.mass_unit = u;
        }
        let r = identify(std::slice::from_ref(&f), &cfg, &WhiskerOptions::default()).unwrap();
        assert!(r.sensors[0].along_thrust && !r.sensors[0].mass_observable);
        for s in &r.sensors[1..] {
            assert!(!s.along_thrust && s.mass_observable, "{s:?}");
            assert!(
                (s.mass - lambda).abs() < 1e-3 * lambda,
                "sensor {}: {}",
                s.id,
                s.mass
            );
            assert!(
                (s.coeff - cfg.whiskers[s.id as usize].coeff).abs() < 1e-6,
                "{s:?}"
            );
        }
        let (pooled, ci) = r.mass_pooled.unwrap();
        assert!((pooled - lambda).abs() < 1e-3 * lambda && ci < 0.01 * lambda);
        for k in 0..cfg.whiskers.len() {
            assert!(
                (r.mass_coeff(k, true).unwrap() - lambda).abs() < 1e-3 * lambda,
                "{k}"
            );
        }
        // Off, or nothing to fit: the massless rod.
        let off = WhiskerOptions {
            fit_mass: false,
            ..WhiskerOptions::default()
        };
        let r = identify(std::slice::from_ref(&f), &cfg, &off).unwrap();
        assert!(r.mass_pooled.is_none() && (0..4).all(|k| r.mass_coeff(k, true).is_none()));
        // Not observable: the configured λ is kept, and said so.
        let v = r.config_values(1).unwrap();
        assert_eq!(v.mass, None);
        assert!(
            v.notes.iter().any(|n| n.starts_with("λ not observable")),
            "{v:?}"
        );
        let r = identify(&[flight(&cfg, 0.0)], &cfg, &WhiskerOptions::default()).unwrap();
        assert!(r
            .sensors
            .iter()
            .all(|s| s.mass == 0.0 && !s.mass_observable));
        assert!((0..4).all(|k| r.mass_coeff(k, true).is_none()));
    }

    #[test]
    fn nonphysical_fits_are_never_written() {
        let fit = |wash: f64, obs: bool, coeff: f64, mass: f64, mass_obs: bool| SensorFit {
            id: 0,
            n: 100,
            coeff_config: 0.016,
            coeff_paper: 0.015,
            coeff_no_wash: 0.0155,
            coeff,
            coeff_ci95: 0.0005,
            wash,
            wash_ci95: 0.02,
            wash_joint: wash,
            n_hover: 50,
            wash_observable: obs,
            mass,
            mass_ci95: 1e-5,
            mass_no_wash: mass,
            mass_no_wash_observable: mass_obs,
            mass_observable: mass_obs,
            along_thrust: false,
            rms_residual: 1e-3,
            rms_residual_paper: 2e-3,
            exponent: 2.0,
            samples: Vec::new(),
        };
        let one = |s: SensorFit| {
            WhiskerResult {
                sensors: vec![s],
                mass_pooled: None,
            }
            .config_values(0)
            .unwrap()
        };
        // Physical and observable: the joint fit.
        let v = one(fit(0.2, true, 0.0161, 8e-4, true));
        assert_eq!(
            (v.coeff, v.wash, v.mass),
            (Some(0.0161), Some(0.2), Some(8e-4))
        );
        assert!(v.notes.is_empty(), "{v:?}");
        // An upward wash: κ = 0 with the no-wash c; a negative λ: 0.
        let v = one(fit(-0.32, true, 0.0170, -3e-4, true));
        assert_eq!(
            (v.coeff, v.wash, v.mass),
            (Some(0.0155), Some(0.0), Some(0.0))
        );
        assert_eq!(v.notes.len(), 2, "{v:?}");
        // Unobservable κ and λ: both kept, c of the fit without the wash.
        let v = one(fit(0.0, false, 0.0161, 0.0, false));
        assert_eq!((v.coeff, v.wash, v.mass), (Some(0.0155), None, None));
        assert_eq!(v.notes.len(), 2, "{v:?}");
        // A nonpositive or NaN c is kept.
        for c in [-0.01, 0.0, f64::NAN] {
            let v = one(fit(0.2, true, c, 8e-4, true));
            assert_eq!(v.coeff, None, "{c}");
        }
    }
}
