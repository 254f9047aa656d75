//! `whiskerd ablate`: the issue-7 ablation table from one command.
//!
//! Every recording is replayed ([`super::run_records`]) once per filter variant: the
//! paper's model (`paper`: no rotor drag, thrust scale fixed at 1, no propeller wash, the
//! small-angle whisker model),
//! each beyond-the-paper option alone on top of it, and all of them (the configuration as
//! given). The options are
//!
//! - `rotor-drag`: `drag.rotor_drag_coeff` as configured (paper: 0);
//! - `thrust-scale`: `filter.thrust_scale` as configured, adaptation included (paper: s = 1,
//!   not adapted);
//! - `wash`: `whiskers[i].wash_coeff` as configured (paper: 0);
//! - `whisker-model`: `filter.whisker_model`, `whiskers[i].rod_length` and
//!   `whiskers[i].mass_coeff` as configured (the large-deflection equilibrium of the whisker
//!   measurement, the Earth's field taken off the chip readings, the airflow at the fins, the
//!   rods' mass loading by the specific force; paper: off, none, 0 and 0,
//!   `eq:whisker_measurement` of a massless rod at the pivot).
//!
//! Every variant but `all-on` also uses the paper's constant whisker noise
//! (`filter.r_theta_rel = 0`).
//!
//! The phases of the four-phase experiment come from the recording's own truth
//! (WHISKER_SIM_TRUTH, i.e. the scenario's blowers and string): `hover` (no wind, no
//! touch), `wind` (|wind| ≥ 1 m/s, no touch), `wind+pull`, `pull` (touch, no wind). An
//! estimate counts for a phase when the vehicle is airborne (0.5 m above where the
//! filter started), its health has FILTER_OK, and the phase has lasted
//! [`AblationOptions::settle_s`] already (the filter's transient after a step of wind is
//! not a steady-state error). Rows per phase: RMSE of the touch force per NED axis; in the
//! wind-only phase the RMS of |f_touch| (spurious touch); in the wind phases the RMS of
//! |f_drag error|; in the hover the RMSE of the vertical wind. For every recording the
//! RMSE of the relative airflow `v_air_b` per body axis over the airborne part (the
//! joystick flight's row).

use super::{run_records, ReplayError, ReplayRun, TruthSample};
use crate::config::Config;
use crate::record::Record;
use nalgebra::Vector3;
use std::fmt::Write as _;
use std::path::PathBuf;

/// The filter variants, in table order.
pub const VARIANTS: [&str; 6] = [
    "paper",
    "rotor-drag",
    "thrust-scale",
    "wash",
    "whisker-model",
    "all-on",
];

/// The phases of the four-phase experiment, in table order.
pub const PHASES: [&str; 4] = ["hover", "wind", "wind+pull", "pull"];

/// The configuration of a variant (one of [`VARIANTS`]) derived from the full one: the
/// paper's model with the named option as in `cfg` (`all-on`: `cfg` itself).
pub fn variant_config(cfg: &Config, variant: &str) -> Option<Config> {
    let mut c = cfg.clone();
    let keep = |name: &str| variant == name || variant == "all-on";
    if !VARIANTS.contains(&variant) {
        return None;
    }
    if !keep("rotor-drag") {
        c.drag.rotor_drag_coeff = 0.0;
    }
    if !keep("thrust-scale") {
        c.filter.thrust_scale.adapt = false;
        c.filter.thrust_scale.initial = 1.0;
    }
    if !keep("wash") {
        for w in &mut c.whiskers {
            w.wash_coeff = 0.0;
        }
    }
    if !keep("whisker-model") {
        without_whisker_model(&mut c);
    }
    if variant != "all-on" {
        c.filter.r_theta_rel = 0.0;
        c.filter.wind_gradient = 0.0;
        c.filter.wind_falloff.estimate = false;
    }
    Some(c)
}

/// Switches off every whisker-model term beyond `eq:whisker_measurement` (the ablation's
/// `whisker-model` column): `filter.whisker_model`, the airflow at the fins
/// (`rod_length`) and the rods' mass loading (`mass_coeff`).
pub fn without_whisker_model(c: &mut Config) {
    c.filter.whisker_model = crate::config::WhiskerModelConfig::default();
    for w in &mut c.whiskers {
        w.rod_length = 0.0;
        w.mass_coeff = 0.0;
    }
}

/// Options of the table.
#[derive(Debug, Clone, Copy)]
pub struct AblationOptions {
    /// Time a phase must have lasted before its estimates count \[s\].
    pub settle_s: f64,
    /// Wind speed above which a phase is windy \[m/s\].
    pub wind_on: f64,
    /// Touch force above which a phase has contact \[N\].
    pub touch_on: f64,
}

impl Default for AblationOptions {
    fn default() -> Self {
        Self {
            settle_s: 3.0,
            wind_on: 1.0,
            touch_on: 0.05,
        }
    }
}

/// Sums for a root mean square.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Rms {
    sum: [f64; 3],
    /// Samples.
    pub n: usize,
}

impl Rms {
    fn add(&mut self, e: &Vector3<f64>) {
        for k in 0..3 {
            self.sum[k] += e[k] * e[k];
        }
        self.n += 1;
    }

    /// Per-axis RMS (NaN without samples).
    pub fn axes(&self) -> [f64; 3] {
        self.sum.map(|s| (s / self.n as f64).sqrt())
    }

    /// RMS of the vector's norm (NaN without samples).
    pub fn norm(&self) -> f64 {
        ((self.sum[0] + self.sum[1] + self.sum[2]) / self.n as f64).sqrt()
    }
}

/// The errors of one replay, per phase.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PhaseErrors {
    /// Touch error (estimate − truth), NED, per phase ([`PHASES`] order).
    pub touch: [Rms; 4],
    /// Touch estimate (the truth is zero there) in the wind-only phase.
    pub spurious_touch: Rms,
    /// Drag error per phase.
    pub drag: [Rms; 4],
    /// Wind error per phase.
    pub wind: [Rms; 4],
    /// Relative airflow error (body axes) over the whole airborne part.
    pub airflow: Rms,
    /// Estimated and true magnitudes per phase (the paper's "6 N for 4 N").
    pub magnitudes: [PhaseMagnitudes; 4],
}

/// Mean and largest magnitudes of one phase's settled estimates and of the truth at them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseMagnitudes {
    /// Estimates counted.
    pub n: usize,
    /// |f_touch|: estimate sum, estimate max, truth sum, truth max [N].
    pub touch: [f64; 4],
    /// |f_drag|: estimate sum, estimate max, truth sum, truth max [N].
    pub drag: [f64; 4],
    /// |v_wind|: estimate sum, estimate max, truth sum, truth max [m/s].
    pub wind: [f64; 4],
}

impl PhaseMagnitudes {
    fn add(q: &mut [f64; 4], est: f64, truth: f64) {
        q[0] += est;
        q[1] = q[1].max(est);
        q[2] += truth;
        q[3] = q[3].max(truth);
    }

    /// (estimate mean, estimate max, truth mean, truth max) of one of the quantities
    /// (NaN means without estimates).
    pub fn summary(&self, q: &[f64; 4]) -> [f64; 4] {
        let n = self.n as f64;
        [q[0] / n, q[1], q[2] / n, q[3]]
    }
}

fn classify(tr: &TruthSample, o: &AblationOptions) -> Option<usize> {
    let windy = tr.v_wind_w.norm() >= o.wind_on;
    let calm = tr.v_wind_w.norm() < 0.3 * o.wind_on;
    let touch = tr.f_touch_w.norm() >= o.touch_on;
    match (windy, calm, touch) {
        (false, true, false) => Some(0),
        (true, _, false) => Some(1),
        (true, _, true) => Some(2),
        (false, true, true) => Some(3),
        _ => None,
    }
}

/// The per-phase errors of one replay (see the module docs).
pub fn phase_errors(run: &ReplayRun, o: &AblationOptions) -> PhaseErrors {
    let mut out = PhaseErrors::default();
    let tr = &run.truth;
    if tr.len() < 2 {
        return out;
    }
    // Phase of every truth sample and since when it holds.
    let mut since = Vec::with_capacity(tr.len());
    let mut cur: (Option<usize>, u64) = (None, 0);
    for t in tr {
        let c = classify(t, o);
        if c != cur.0 {
            cur = (c, t.t_us);
        }
        since.push(cur);
    }
    let settle_us = (o.settle_s * 1e6) as u64;
    let reports = run.reports();
    let Some(start_down) = super::start_down(&reports) else {
        return out;
    };
    for r in &reports {
        if !super::airborne_ok(r, start_down) {
            continue;
        }
        let i = tr.partition_point(|x| x.t_us <= r.t_us);
        if i == 0 || i == tr.len() {
            continue;
        }
        let (a, b) = (&tr[i - 1], &tr[i]);
        let w = if b.t_us > a.t_us {
            (r.t_us - a.t_us) as f64 / (b.t_us - a.t_us) as f64
        } else {
            0.0
        };
        let lerp = |x: &Vector3<f64>, y: &Vector3<f64>| x + (y - x) * w;
        let e = &r.estimate;
        out.airflow
            .add(&(e.v_air_b.mean - lerp(&a.v_air_b, &b.v_air_b)));
        let (phase, t0) = since[i - 1];
        let Some(ph) = phase else { continue };
        if r.t_us < t0 + settle_us || since[i].0 != phase {
            continue;
        }
        out.touch[ph].add(&(e.f_touch_w.mean - lerp(&a.f_touch_w, &b.f_touch_w)));
        out.drag[ph].add(&(e.f_drag_w.mean - lerp(&a.f_drag_w, &b.f_drag_w)));
        out.wind[ph].add(&(e.v_wind_w.mean - lerp(&a.v_wind_w, &b.v_wind_w)));
        if ph == 1 {
            out.spurious_touch.add(&e.f_touch_w.mean);
        }
        let m = &mut out.magnitudes[ph];
        m.n += 1;
        let norm = |x: &Vector3<f64>, y: &Vector3<f64>| lerp(x, y).norm();
        PhaseMagnitudes::add(
            &mut m.touch,
            e.f_touch_w.mean.norm(),
            norm(&a.f_touch_w, &b.f_touch_w),
        );
        PhaseMagnitudes::add(
            &mut m.drag,
            e.f_drag_w.mean.norm(),
            norm(&a.f_drag_w, &b.f_drag_w),
        );
        PhaseMagnitudes::add(
            &mut m.wind,
            e.v_wind_w.mean.norm(),
            norm(&a.v_wind_w, &b.v_wind_w),
        );
    }
    out
}

/// One recording's results for every variant ([`VARIANTS`] order).
#[derive(Debug, Clone)]
pub struct FileAblation {
    /// The recording.
    pub file: String,
    /// Per variant.
    pub errors: Vec<PhaseErrors>,
}

/// Replays `records` once per variant of `cfg`, with the calibrated `offsets` re-zeroed on
/// the ground before take-off by the pipeline (`daemon.ground_zero_s`, the paper's "initial
/// calibration of offset angles", in every variant).
pub fn ablate_records(
    cfg: &Config,
    offsets: &[[f64; 2]],
    records: &[Record],
    o: &AblationOptions,
) -> Result<Vec<PhaseErrors>, ReplayError> {
    ablate_records_progress(
        cfg,
        offsets,
        records,
        o,
        &mut crate::progress::Progress::hidden(),
    )
}

/// [`ablate_records`], one unit of `progress` per variant replayed.
pub fn ablate_records_progress(
    cfg: &Config,
    offsets: &[[f64; 2]],
    records: &[Record],
    o: &AblationOptions,
    progress: &mut crate::progress::Progress,
) -> Result<Vec<PhaseErrors>, ReplayError> {
    let mut out = Vec::with_capacity(VARIANTS.len());
    for v in VARIANTS {
        let c = variant_config(cfg, v).expect("a listed variant");
        let run = run_records(&c, offsets, records)?;
        out.push(phase_errors(&run, o));
        progress.inc(1);
    }
    Ok(out)
}

/// The rows of one recording's table: (label, a value per variant in [`VARIANTS`] order;
/// NaN where the variant has no estimate for the row).
pub fn table_rows(f: &FileAblation) -> Vec<(String, Vec<f64>)> {
    let mut rows = Vec::new();
    let mut row = |label: String, values: Vec<f64>| rows.push((label, values));
    let e = &f.errors;
    for (ph, name) in PHASES.iter().enumerate() {
        if e.iter().all(|x| x.touch[ph].n == 0) {
            continue;
        }
        for (k, axis) in ["n", "e", "d"].iter().enumerate() {
            row(
                format!("{name}: touch err {axis} [N]"),
                e.iter().map(|x| x.touch[ph].axes()[k]).collect(),
            );
        }
        if ph == 0 {
            row(
                "hover: vertical wind err [m/s]".into(),
                e.iter().map(|x| x.wind[0].axes()[2]).collect(),
            );
        }
        if ph == 1 {
            row(
                "wind: spurious |touch| [N]".into(),
                e.iter().map(|x| x.spurious_touch.norm()).collect(),
            );
        }
        if ph == 1 || ph == 2 {
            row(
                format!("{name}: |drag err| [N]"),
                e.iter().map(|x| x.drag[ph].norm()).collect(),
            );
        }
    }
    for (k, axis) in ["x", "y", "z"].iter().enumerate() {
        row(
            format!("airflow RMSE {axis} [m/s]"),
            e.iter().map(|x| x.airflow.axes()[k]).collect(),
        );
    }
    rows
}

/// Formats the table of one recording: a column per variant.
pub fn format_table(f: &FileAblation) -> String {
    let mut s = format!("{}\n{:<34}", f.file, "");
    for v in VARIANTS {
        let _ = write!(s, " {v:>12}");
    }
    s.push('\n');
    for (label, values) in table_rows(f) {
        let _ = write!(s, "{label:<34}");
        for v in values {
            if v.is_finite() {
                let _ = write!(s, " {v:>12.3}");
            } else {
                let _ = write!(s, " {:>12}", "-");
            }
        }
        s.push('\n');
    }
    s
}

/// The `whiskerd ablate FILES… [--config F]` command: one table per recording.
pub fn command(
    cfg: &Config,
    offsets: &[[f64; 2]],
    files: &[PathBuf],
    o: &AblationOptions,
) -> Result<String, ReplayError> {
    let mut s = String::new();
    let mut progress = crate::progress::Progress::new(
        "ablation",
        (files.len() * VARIANTS.len()) as u64,
        "replays",
    );
    for f in files {
        progress.set_message(f.display().to_string());
        let records = super::read_files(std::slice::from_ref(f))?;
        let errors = ablate_records_progress(cfg, offsets, &records, o, &mut progress)?;
        s.push_str(&format_table(&FileAblation {
            file: f.display().to_string(),
            errors,
        }));
        s.push('\n');
    }
    progress.finish();
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> Config {
        Config::from_toml_str(include_str!("../../config/hexarotor.toml"), "h.toml").unwrap()
    }

    #[test]
    fn variants_switch_exactly_their_option() {
        let full = cfg();
        assert!(variant_config(&full, "nope").is_none());
        let paper = variant_config(&full, "paper").unwrap();
        assert_eq!(paper.drag.rotor_drag_coeff, 0.0);
        assert!(!paper.filter.thrust_scale.adapt);
        assert_eq!(paper.filter.thrust_scale.initial, 1.0);
        assert!(paper.whiskers.iter().all(|w| w.wash_coeff == 0.0));
        assert_eq!(paper.filter.r_theta_rel, 0.0);
        assert_eq!(paper.filter.wind_gradient, 0.0);
        assert!(!paper.filter.wind_falloff.estimate);
        assert!(full.filter.wind_falloff.estimate);
        assert!(full.filter.wind_gradient > 0.0);
        assert_eq!(
            variant_config(&full, "all-on")
                .unwrap()
                .filter
                .wind_gradient,
            full.filter.wind_gradient
        );
        let rd = variant_config(&full, "rotor-drag").unwrap();
        assert_eq!(rd.drag.rotor_drag_coeff, full.drag.rotor_drag_coeff);
        assert!(!rd.filter.thrust_scale.adapt);
        let ts = variant_config(&full, "thrust-scale").unwrap();
        assert_eq!(ts.filter.thrust_scale.adapt, full.filter.thrust_scale.adapt);
        assert_eq!(ts.drag.rotor_drag_coeff, 0.0);
        let wash = variant_config(&full, "wash").unwrap();
        for (a, b) in wash.whiskers.iter().zip(&full.whiskers) {
            assert_eq!(a.wash_coeff, b.wash_coeff);
        }
        assert_eq!(wash.filter.r_theta_rel, 0.0);
        let mut noisy = full.clone();
        noisy.filter.r_theta_rel = 0.05;
        assert_eq!(
            variant_config(&noisy, "wash").unwrap().filter.r_theta_rel,
            0.0
        );
        assert_eq!(
            variant_config(&noisy, "all-on").unwrap().filter.r_theta_rel,
            0.05
        );
        let mut full = full;
        full.filter.whisker_model.large_deflection = true;
        full.filter.whisker_model.earth_field_ned_ut = Some([19.6, -4.9, 47.6]);
        assert!(full.filter.whisker_model.earth_field_ned_ut.is_some());
        assert!(full.whiskers.iter().all(|w| w.rod_length > 0.0));
        for (i, w) in full.whiskers.iter_mut().enumerate() {
            w.mass_coeff = 1e-4 * (i + 1) as f64;
        }
        for v in ["paper", "rotor-drag", "thrust-scale", "wash"] {
            let c = variant_config(&full, v).unwrap();
            assert!(!c.filter.whisker_model.large_deflection, "{v}");
            assert!(c.filter.whisker_model.earth_field_ned_ut.is_none(), "{v}");
            assert!(c.whiskers.iter().all(|w| w.rod_length == 0.0), "{v}");
            assert!(c.whiskers.iter().all(|w| w.mass_coeff == 0.0), "{v}");
        }
        let wm = variant_config(&full, "whisker-model").unwrap();
        assert_eq!(wm.filter.whisker_model, full.filter.whisker_model);
        for (a, b) in wm.whiskers.iter().zip(&full.whiskers) {
            assert_eq!(a.rod_length, b.rod_length);
            assert_eq!(a.mass_coeff, b.mass_coeff);
        }
        for (a, b) in variant_config(&full, "all-on")
            .unwrap()
            .whiskers
            .iter()
            .zip(&full.whiskers)
        {
            assert_eq!(a.mass_coeff, b.mass_coeff);
        }
        assert_eq!(wm.drag.rotor_drag_coeff, 0.0);
        assert!(wm.whiskers.iter().all(|w| w.wash_coeff == 0.0));
        let all = variant_config(&full, "all-on").unwrap();
        assert_eq!(all.filter.whisker_model, full.filter.whisker_model);
        assert_eq!(all.drag.rotor_drag_coeff, full.drag.rotor_drag_coeff);
        assert_eq!(all.filter.r_theta_rel, full.filter.r_theta_rel);
    }

    #[test]
    fn phases_from_truth() {
        let o = AblationOptions::default();
        let t = |wind: f64, touch: f64| TruthSample {
            t_us: 0,
            sim_time_us: 0,
            v_wind_w: Vector3::new(wind, 0.0, 0.0),
            v_air_b: Vector3::zeros(),
            f_drag_w: Vector3::zeros(),
            f_touch_w: Vector3::new(0.0, touch, 0.0),
        };
        assert_eq!(classify(&t(0.0, 0.0), &o), Some(0));
        assert_eq!(classify(&t(3.6, 0.0), &o), Some(1));
        assert_eq!(classify(&t(3.6, 2.0), &o), Some(2));
        assert_eq!(classify(&t(0.1, 2.0), &o), Some(3));
        // Between calm and windy (blowers spinning up): no phase.
        assert_eq!(classify(&t(0.6, 0.0), &o), None);
        let mut r = Rms::default();
        r.add(&Vector3::new(3.0, 0.0, 4.0));
        r.add(&Vector3::new(-3.0, 0.0, 0.0));
        assert_eq!(r.axes()[0], 3.0);
        assert!((r.norm() - (34.0f64 / 2.0).sqrt()).abs() < 1e-12);
    }
}
