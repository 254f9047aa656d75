//! System identification (the paper's `subsec:sysid`, extended by issue 7): drag
//! coefficients μ1, μ2 and the rotor-drag coefficient from circle flights ([`drag`]),
//! the whisker coefficients c_i and the propeller-wash coefficients κ_i ([`whiskers`]),
//! and the thrust-curve scale ([`thrust`]).
//!
//! Every estimator works on a [`Flight`]: aligned samples (attitude, velocity, world
//! acceleration, throttles, whisker angles) in the project's frames (world NED, body FRD,
//! quaternions body → world). A flight can be built from any source — a simulation stepped
//! in-process, or a recording once decoded — so a real and a simulated flight are handled
//! the same way.

pub mod command;
pub mod drag;
pub mod recording;
pub mod thrust;
pub mod whiskers;

use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector2, Vector3};
use std::path::{Path, PathBuf};

pub use crate::model::MAX_ROTORS;

/// Why an identification could not be done.
#[derive(Debug, thiserror::Error)]
pub enum SysidError {
    /// Too few usable samples (after segmenting) for the fit.
    #[error("{what}: only {have} usable samples, need at least {need}")]
    TooFewSamples {
        /// Which fit.
        what: &'static str,
        /// Samples found.
        have: usize,
        /// Samples needed.
        need: usize,
    },
    /// The regressors are (numerically) collinear: the data cannot separate the parameters.
    #[error("{what}: the least-squares problem is singular (data cannot separate the parameters)")]
    Singular {
        /// Which fit.
        what: &'static str,
    },
    /// A sample has a non-finite value.
    #[error("sample {index} (t = {t} s): non-finite {field}")]
    NonFinite {
        /// Sample index.
        index: usize,
        /// Its time.
        t: f64,
        /// The offending field.
        field: &'static str,
    },
    /// Samples are not strictly increasing in time.
    #[error("sample {index}: time {t} s does not increase")]
    TimeOrder {
        /// Sample index.
        index: usize,
        /// Its time.
        t: f64,
    },
    /// A recording could not be read.
    #[error("{file}: {message}")]
    Recording {
        /// The file.
        file: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The config file could not be read or written.
    #[error("{file}: {message}")]
    Config {
        /// The file.
        file: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// One aligned sample of a flight.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Time [s].
    pub t: f64,
    /// Position, world NED [m].
    pub p_w: Vector3<f64>,
    /// Velocity, world NED [m/s].
    pub v_w: Vector3<f64>,
    /// Acceleration, world NED [m/s²]; NaN when not measured ([`Flight::new`] then
    /// differentiates the velocity).
    pub a_w: Vector3<f64>,
    /// Attitude, body → world.
    pub q_wb: UnitQuaternion<f64>,
    /// Angular velocity, body FRD [rad/s].
    pub omega_b: Vector3<f64>,
    /// Normalized throttle per rotor, config order; only the first `n_rotors` are used.
    pub throttle: [f64; MAX_ROTORS],
    /// Number of rotors.
    pub n_rotors: usize,
    /// Whisker deflection angles θ [rad], config whisker order; NaN = no reading. Raw as the
    /// chips give them apart from the zero: the rods' mass loading is left in (it is
    /// identified, [`whiskers`]).
    pub theta: Vec<Vector2<f64>>,
    /// Per whisker (config order), the mass-loading deflection per unit mass coefficient
    /// `J (f_s − f_s,zero)` \[m/s²\] ([`crate::pipeline::MassCorrection::unit_deflection`])
    /// relative to its value when θ was zeroed, so that `θ ≈ drag + wash + λ_i · mass_unit`;
    /// NaN where θ has no reading; empty when not measured.
    pub mass_unit: Vec<Vector2<f64>>,
}

/// A flight: samples in time order, accelerations filled in.
#[derive(Debug, Clone)]
pub struct Flight {
    /// Where it came from (a file name or a scenario name), for reports.
    pub name: String,
    /// The samples.
    pub samples: Vec<Sample>,
}

impl Flight {
    /// Checks the samples (finite, time increasing) and fills missing accelerations by
    /// differentiating the velocity (central differences smoothed over ±`smooth_s`
    /// seconds, a moving average that removes odometry noise).
    pub fn new(name: impl Into<String>, samples: Vec<Sample>) -> Result<Self, SysidError> {
        for (i, s) in samples.iter().enumerate() {
            let nf = |f: &'static str| SysidError::NonFinite {
                index: i,
                t: s.t,
                field: f,
            };
            if !s.t.is_finite() {
                return Err(nf("t"));
            }
            if !s.v_w.iter().all(|x| x.is_finite()) {
                return Err(nf("v_w"));
            }
            if !s.p_w.iter().all(|x| x.is_finite()) {
                return Err(nf("p_w"));
            }
            if !s.q_wb.coords.iter().all(|x| x.is_finite()) {
                return Err(nf("q_wb"));
            }
            if !s.throttle[..s.n_rotors].iter().all(|x| x.is_finite()) {
                return Err(nf("throttle"));
            }
            if i > 0 && s.t <= samples[i - 1].t {
                return Err(SysidError::TimeOrder { index: i, t: s.t });
            }
        }
        let mut f = Flight {
            name: name.into(),
            samples,
        };
        f.fill_acceleration(0.1);
        Ok(f)
    }

    /// Replaces non-finite accelerations by the smoothed derivative of the velocity:
    /// the slope of the velocity over the window `[t − w, t + w]`.
    fn fill_acceleration(&mut self, w: f64) {
        let n = self.samples.len();
        if n < 3 {
            return;
        }
        let (mut lo, mut hi) = (0usize, 0usize);
        let mut a = Vec::with_capacity(n);
        for i in 0..n {
            let t = self.samples[i].t;
            while self.samples[lo].t < t - w {
                lo += 1;
            }
            while hi + 1 < n && self.samples[hi + 1].t <= t + w {
                hi += 1;
            }
            let (l, h) = if hi > lo {
                (lo, hi)
            } else {
                (i.saturating_sub(1), (i + 1).min(n - 1))
            };
            // Least-squares slope over the window.
            let m = (h - l + 1) as f64;
            let tm = self.samples[l..=h].iter().map(|s| s.t).sum::<f64>() / m;
            let vm = self.samples[l..=h]
                .iter()
                .map(|s| s.v_w)
                .sum::<Vector3<f64>>()
                / m;
            let mut num = Vector3::zeros();
            let mut den = 0.0;
            for s in &self.samples[l..=h] {
                num += (s.v_w - vm) * (s.t - tm);
                den += (s.t - tm) * (s.t - tm);
            }
            a.push(if den > 0.0 {
                num / den
            } else {
                Vector3::zeros()
            });
        }
        for (s, a) in self.samples.iter_mut().zip(a) {
            if !s.a_w.iter().all(|x| x.is_finite()) {
                s.a_w = a;
            }
        }
    }

    /// Duration [s].
    pub fn duration(&self) -> f64 {
        match (self.samples.first(), self.samples.last()) {
            (Some(a), Some(b)) => b.t - a.t,
            _ => 0.0,
        }
    }
}

/// Roll and pitch (Z-Y-X Euler) of a body → world attitude [rad].
pub fn roll_pitch(q_wb: &UnitQuaternion<f64>) -> (f64, f64) {
    let (r, p, _) = q_wb.euler_angles();
    (r, p)
}

/// Which samples belong to steady segments of a kind; contiguous runs shorter than
/// `min_duration` are dropped.
pub fn segment_mask(
    flight: &Flight,
    min_duration: f64,
    pred: impl Fn(&Sample) -> bool,
) -> Vec<bool> {
    let s = &flight.samples;
    let mut mask: Vec<bool> = s.iter().map(&pred).collect();
    let mut i = 0;
    while i < s.len() {
        if !mask[i] {
            i += 1;
            continue;
        }
        let mut j = i;
        while j + 1 < s.len() && mask[j + 1] {
            j += 1;
        }
        if s[j].t - s[i].t < min_duration {
            mask[i..=j].iter_mut().for_each(|m| *m = false);
        }
        i = j + 1;
    }
    mask
}

/// Hover: slow, not accelerating, airborne (throttle up).
pub fn is_hover(s: &Sample) -> bool {
    let airborne = s.throttle[..s.n_rotors].iter().sum::<f64>() / s.n_rotors.max(1) as f64 > 0.1;
    airborne && s.v_w.norm() < 0.15 && s.a_w.norm() < 0.3 && s.omega_b.norm() < 0.2
}

/// Level flight at speed (a circle segment at constant altitude).
pub fn is_level_cruise(s: &Sample) -> bool {
    let airborne = s.throttle[..s.n_rotors].iter().sum::<f64>() / s.n_rotors.max(1) as f64 > 0.1;
    airborne && s.v_w.xy().norm() > 0.5 && s.v_w.z.abs() < 0.2 && s.a_w.z.abs() < 0.5
}

/// Flight at speed, level or heaving (vertical speed and acceleration bounded, so that
/// take-off, landing and climbs between segments are excluded).
pub fn is_cruise(s: &Sample) -> bool {
    let airborne = s.throttle[..s.n_rotors].iter().sum::<f64>() / s.n_rotors.max(1) as f64 > 0.1;
    airborne && s.v_w.xy().norm() > 0.5 && s.v_w.z.abs() < 1.0 && s.a_w.z.abs() < 3.0
}

/// An ordinary least-squares fit `y ≈ X β` with its statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct LsFit {
    /// Parameters.
    pub beta: Vec<f64>,
    /// Their standard errors (from `σ² (XᵀX)⁻¹`).
    pub std_err: Vec<f64>,
    /// Sum of squared residuals.
    pub sse: f64,
    /// Number of observations.
    pub n: usize,
    /// Coefficient of determination (centred): `1 − SSE / Σ(y − ȳ)²`.
    pub r2: f64,
    /// Adjusted R²: `1 − (1 − R²)(n − 1)/(n − p)`.
    pub r2_adj: f64,
    /// Akaike information criterion `n ln(SSE/n) + 2p`.
    pub aic: f64,
}

impl LsFit {
    /// Half-width of the 95 % confidence interval of parameter `i` (normal approximation,
    /// valid for the large sample counts of a flight; samples are correlated in time, so
    /// treat it as optimistic).
    pub fn ci95(&self, i: usize) -> f64 {
        1.96 * self.std_err[i]
    }
}

/// Solves `y ≈ X β` (rows of `x` are observations) by SVD.
pub fn least_squares(
    what: &'static str,
    x: &DMatrix<f64>,
    y: &DVector<f64>,
) -> Result<LsFit, SysidError> {
    let (n, p) = x.shape();
    if n < p + 2 {
        return Err(SysidError::TooFewSamples {
            what,
            have: n,
            need: p + 2,
        });
    }
    let xtx = x.tr_mul(x);
    let svd = xtx.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if smin.is_nan() || smin <= 1e-12 * smax {
        return Err(SysidError::Singular { what });
    }
    let inv = svd
        .pseudo_inverse(0.0)
        .map_err(|_| SysidError::Singular { what })?;
    let beta = &inv * x.tr_mul(y);
    let r = y - x * &beta;
    let sse = r.norm_squared();
    let ym = y.mean();
    let sst = y.iter().map(|v| (v - ym) * (v - ym)).sum::<f64>();
    let s2 = sse / (n - p) as f64;
    let r2 = if sst > 0.0 { 1.0 - sse / sst } else { f64::NAN };
    Ok(LsFit {
        beta: beta.iter().copied().collect(),
        std_err: (0..p).map(|i| (s2 * inv[(i, i)]).max(0.0).sqrt()).collect(),
        sse,
        n,
        r2,
        r2_adj: 1.0 - (1.0 - r2) * (n - 1) as f64 / (n - p) as f64,
        aic: n as f64 * (sse / n as f64).max(1e-300).ln() + 2.0 * p as f64,
    })
}

/// Identified values to write into a vehicle config ([`write_config`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ConfigUpdate {
    /// `[drag] mu1, mu2`.
    pub drag: Option<(f64, f64)>,
    /// `[drag] rotor_drag_coeff` (0 when the data prefer a model without rotor drag).
    pub rotor_drag: Option<f64>,
    /// `[drag] quadratic`: the form of the μ2 term the data prefer.
    pub quadratic_drag: Option<crate::config::QuadraticDrag>,
    /// `coeff` of the `[[whiskers]]` with that `id`.
    pub whisker_coeffs: Vec<(u8, f64)>,
    /// `wash_coeff` (propeller wash κ_i) of the `[[whiskers]]` with that `id`.
    pub whisker_wash: Vec<(u8, f64)>,
    /// `mass_coeff` (the rod's mass loading λ_i) of the `[[whiskers]]` with that `id`.
    pub whisker_mass: Vec<(u8, f64)>,
    /// Multiplies every `[[rotors]] thrust_max` (real thrust = scale × configured curve).
    pub thrust_scale: Option<f64>,
}

/// Writes identified values into a vehicle config, keeping its comments and layout
/// (`toml_edit`), then checks that the result still parses and validates.
/// Returns the new text (also written to `out`).
pub fn write_config(input: &Path, out: &Path, update: &ConfigUpdate) -> Result<String, SysidError> {
    let cfg_err = |file: &Path, message: String| SysidError::Config {
        file: file.to_path_buf(),
        message,
    };
    let text = crate::input_file::read_to_string(input, crate::input_file::MAX_TEXT_BYTES)
        .map_err(|e| cfg_err(input, e.to_string()))?;
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .map_err(|e: toml_edit::TomlError| cfg_err(input, e.to_string()))?;
    if update.drag.is_some() || update.rotor_drag.is_some() || update.quadratic_drag.is_some() {
        let d = doc["drag"]
            .as_table_like_mut()
            .ok_or_else(|| cfg_err(input, "no [drag] table".into()))?;
        if let Some((mu1, mu2)) = update.drag {
            set_keep_decor(d, "mu1", mu1);
            set_keep_decor(d, "mu2", mu2);
        }
        if let Some(k) = update.rotor_drag {
            set_keep_decor(d, "rotor_drag_coeff", k);
        }
        if let Some(q) = update.quadratic_drag {
            let name = match q {
                crate::config::QuadraticDrag::Isotropic => "isotropic",
                crate::config::QuadraticDrag::BodyAxes => "body_axes",
            };
            let decor = d
                .get("quadratic")
                .and_then(|i| i.as_value())
                .map(|v| v.decor().clone());
            let mut v = toml_edit::Value::from(name);
            if let Some(dc) = decor {
                *v.decor_mut() = dc;
            }
            d.insert("quadratic", toml_edit::Item::Value(v));
        }
    }
    let whisker_keys = update
        .whisker_coeffs
        .iter()
        .map(|&(id, c)| (id, "coeff", c))
        .chain(
            update
                .whisker_wash
                .iter()
                .map(|&(id, k)| (id, "wash_coeff", k)),
        )
        .chain(
            update
                .whisker_mass
                .iter()
                .map(|&(id, l)| (id, "mass_coeff", l)),
        );
    for (id, key, x) in whisker_keys {
        let arr = doc["whiskers"]
            .as_array_of_tables_mut()
            .ok_or_else(|| cfg_err(input, "no [[whiskers]]".into()))?;
        let w = arr
            .iter_mut()
            .find(|t| t.get("id").and_then(|v| v.as_integer()) == Some(id as i64))
            .ok_or_else(|| cfg_err(input, format!("no [[whiskers]] with id = {id}")))?;
        set_keep_decor(w, key, x);
    }
    if let Some(scale) = update.thrust_scale {
        let arr = doc["rotors"]
            .as_array_of_tables_mut()
            .ok_or_else(|| cfg_err(input, "no [[rotors]]".into()))?;
        for (i, r) in arr.iter_mut().enumerate() {
            let t = r
                .get("thrust_max")
                .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
                .ok_or_else(|| cfg_err(input, format!("rotors[{i}]: no thrust_max")))?;
            set_keep_decor(r, "thrust_max", t * scale);
        }
    }
    let new = doc.to_string();
    crate::config::Config::from_toml_str(&new, out).map_err(|e| cfg_err(out, e.to_string()))?;
    std::fs::write(out, &new).map_err(|e| cfg_err(out, e.to_string()))?;
    Ok(new)
}

fn set_keep_decor(t: &mut dyn toml_edit::TableLike, key: &str, x: f64) {
    let x = (x * 1e6).round() / 1e6;
    let decor = t
        .get(key)
        .and_then(|i| i.as_value())
        .map(|v| v.decor().clone());
    let mut v = toml_edit::Value::from(x);
    if let Some(d) = decor {
        *v.decor_mut() = d;
    }
    t.insert(key, toml_edit::Item::Value(v));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_config_round_trips_and_keeps_comments() {
        let dir = std::env::temp_dir().join(format!("whiskerd-sysid-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hexarotor.toml");
        let out = dir.join("identified.toml");
        let update = ConfigUpdate {
            drag: Some((0.2634, 0.0512)),
            rotor_drag: Some(0.0123),
            quadratic_drag: Some(crate::config::QuadraticDrag::BodyAxes),
            whisker_coeffs: vec![(1, 0.01843)],
            whisker_wash: vec![(1, 0.3)],
            whisker_mass: vec![(1, 0.000912)],
            thrust_scale: Some(0.9),
        };
        let text = write_config(&src, &out, &update).unwrap();
        let cfg = crate::config::Config::load(&out).unwrap();
        assert_eq!(cfg.drag.mu1, 0.2634);
        assert_eq!(cfg.drag.mu2, 0.0512);
        assert_eq!(cfg.drag.rotor_drag_coeff, 0.0123);
        assert_eq!(cfg.drag.quadratic, crate::config::QuadraticDrag::BodyAxes);
        let w1 = cfg.whiskers.iter().find(|w| w.id == 1).unwrap();
        assert_eq!(w1.coeff, 0.01843);
        assert_eq!(w1.wash_coeff, 0.3);
        assert_eq!(w1.mass_coeff, 0.000912);
        let orig = crate::config::Config::load(&src).unwrap();
        for (r, o) in cfg.rotors.iter().zip(&orig.rotors) {
            assert!((r.thrust_max - 0.9 * o.thrust_max).abs() < 1e-6);
        }
        let w0 = cfg.whiskers.iter().find(|w| w.id == 0).unwrap();
        assert_eq!(w0.coeff, orig.whiskers[0].coeff);
        // Comments survive, including the one trailing the edited value.
        assert!(text.contains("# whiskerd vehicle configuration"));
        assert!(
            text.contains("mu1 = 0.2634                       # [N/(m/s)]"),
            "{text}"
        );
        // An unknown whisker id is an error naming it.
        let bad = ConfigUpdate {
            whisker_coeffs: vec![(42, 0.1)],
            ..ConfigUpdate::default()
        };
        let e = write_config(&src, &out, &bad).unwrap_err();
        assert!(e.to_string().contains("id = 42"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn least_squares_recovers_a_line_and_flags_collinearity() {
        let x = DMatrix::from_fn(50, 2, |i, j| if j == 0 { i as f64 } else { (i * i) as f64 });
        let y = DVector::from_fn(50, |i, _| {
            0.3 * i as f64 + 0.01 * (i * i) as f64 + if i % 2 == 0 { 0.01 } else { -0.01 }
        });
        let f = least_squares("t", &x, &y).unwrap();
        assert!(
            (f.beta[0] - 0.3).abs() < 1e-3 && (f.beta[1] - 0.01).abs() < 1e-4,
            "{:?}",
            f.beta
        );
        assert!(f.r2 > 0.999);
        let x = DMatrix::from_fn(50, 2, |i, _| i as f64);
        assert!(matches!(
            least_squares("t", &x, &y),
            Err(SysidError::Singular { .. })
        ));
    }

    #[test]
    fn flight_rejects_bad_samples_and_differentiates_velocity() {
        let mk = |t: f64| Sample {
            t,
            p_w: Vector3::zeros(),
            v_w: Vector3::new(2.0 * t, 0.0, 0.0),
            a_w: Vector3::repeat(f64::NAN),
            q_wb: UnitQuaternion::identity(),
            omega_b: Vector3::zeros(),
            throttle: [0.5; MAX_ROTORS],
            n_rotors: 6,
            theta: vec![],
            mass_unit: vec![],
        };
        let f = Flight::new("t", (0..100).map(|i| mk(i as f64 * 0.02)).collect()).unwrap();
        assert!(f
            .samples
            .iter()
            .all(|s| (s.a_w - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-9));
        let mut bad: Vec<Sample> = (0..5).map(|i| mk(i as f64)).collect();
        bad[3].v_w.y = f64::NAN;
        assert!(matches!(
            Flight::new("t", bad),
            Err(SysidError::NonFinite {
                index: 3,
                field: "v_w",
                ..
            })
        ));
        let mut bad: Vec<Sample> = (0..5).map(|i| mk(i as f64)).collect();
        bad[2].t = 0.5;
        assert!(matches!(
            Flight::new("t", bad),
            Err(SysidError::TimeOrder { index: 2, .. })
        ));
        let _ = Vector2::<f64>::zeros();
    }
}
