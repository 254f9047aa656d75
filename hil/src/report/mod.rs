//! `hil report`: the paper's experiments flown in the simulated world and written up as one
//! Markdown page (`report.md`) with PNG figures, each table beside the paper's numbers and
//! written as CSV beside the figures, the figures' data too.
//!
//! Every number comes from the same library functions as the commands a user would chain
//! by hand: the flights from [`crate::recording::record_flight`] (as `hil fly --out`), the
//! identifications from [`whiskerd::sysid::command::run`] (`whiskerd sysid`), the LSTM from
//! [`whiskerd::train::train`] with the paper's set-up (`whiskerd train`), Table I from
//! [`whiskerd::replay::table1_runs`] (`whiskerd replay --compare-lstm`), the replays from
//! [`whiskerd::replay::run_records`] and the ablation from
//! [`whiskerd::replay::ablation::ablate_records`] (`whiskerd ablate`).
//!
//! `quick` flies shorter versions of the flights (one lap per circle speed, one pass of the
//! gust line, shorter joystick flights; the four-phase flight is timed by its wind and pull
//! and stays whole) and trains for a few epochs: every figure and table, in a fraction of
//! the time, for CI.

pub mod check;
pub mod table;

use crate::recording::{record_flight, RecordingOptions};
use crate::scenario::{LoadedScenario, Scenario, ScenarioError};
use crate::sim::{Sim, SimError};
use crate::trajectory::Execution;
use crate::wind::WindSource;
use nalgebra::Vector3;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;
use table::{num, Table};
use whiskerd::config::{Config, QuadraticDrag};
use whiskerd::plot::{colors, Figure, Panel, PlotError, Series};
use whiskerd::progress::Progress;
use whiskerd::replay::ablation::{self, AblationOptions, FileAblation, PHASES, VARIANTS};
use whiskerd::replay::{self, ReplayRun};
use whiskerd::sysid::command::{SysidKind, SysidOptions, SysidOutcome};

/// Options of `hil report`.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// Output directory (created; its previous report files are overwritten).
    pub out: PathBuf,
    /// Shorter flights and training: every figure in a fraction of the time.
    pub quick: bool,
}

/// Errors of the report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A scenario file.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The simulated world.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Writing or reading a recording.
    #[error(transparent)]
    Record(#[from] whiskerd::record::RecordError),
    /// A replay.
    #[error(transparent)]
    Replay(#[from] whiskerd::replay::ReplayError),
    /// An identification.
    #[error(transparent)]
    Sysid(#[from] whiskerd::sysid::SysidError),
    /// The LSTM's data.
    #[error(transparent)]
    Dataset(#[from] whiskerd::lstm::dataset::DatasetError),
    /// Training.
    #[error(transparent)]
    Train(#[from] whiskerd::train::TrainError),
    /// Saving the model.
    #[error(transparent)]
    Lstm(#[from] whiskerd::lstm::LstmError),
    /// A figure.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// A file of the report.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The written report disagrees with its own files.
    #[error(transparent)]
    Check(#[from] check::CheckError),
    /// A flight without what its experiment needs.
    #[error("{0}")]
    Missing(String),
}

/// What the report wrote.
#[derive(Debug, Clone)]
pub struct ReportSummary {
    /// The Markdown page.
    pub report: PathBuf,
    /// The figures.
    pub figures: Vec<PathBuf>,
    /// The tables' CSV files.
    pub tables: Vec<PathBuf>,
    /// Wall time [s].
    pub wall_s: f64,
    /// What the check of the written report ([`check::check`]) compared.
    pub checked: check::CheckSummary,
}

/// The paper's identified drag (`subsec:sysid`): μ1, μ2.
pub const PAPER_DRAG: (f64, f64) = (0.20, 0.07);

/// The steps, for the progress bar.
const STEPS: u64 = 8;

struct Ctx {
    out: PathBuf,
    quick: bool,
    md: String,
    figures: Vec<PathBuf>,
    tables: Vec<PathBuf>,
    timings: Vec<(String, f64)>,
    progress: Progress,
    step_started: Instant,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl Ctx {
    fn step(&mut self, what: &str) {
        self.progress.set_message(what.to_string());
        self.progress.inc(0);
        self.step_started = Instant::now();
    }

    fn done(&mut self, what: &str) {
        self.timings
            .push((what.to_string(), self.step_started.elapsed().as_secs_f64()));
        self.progress.inc(1);
    }

    fn figure(&mut self, file: &str, fig: &Figure, caption: &str) -> Result<(), ReportError> {
        let path = self.out.join(file);
        fig.save(&path)?;
        let _ = write!(self.md, "![{caption}]({file})\n\n*{caption}*\n\n");
        self.figures.push(path);
        Ok(())
    }

    fn table(&mut self, t: &Table) -> Result<(), ReportError> {
        let path = t.write(&self.out).map_err(io(&self.out))?;
        self.md.push_str(&t.markdown());
        self.md.push('\n');
        self.tables.push(path);
        Ok(())
    }

    fn text(&mut self, s: &str) {
        self.md.push_str(s);
        self.md.push_str("\n\n");
    }

    /// A command's own printout, folded.
    fn printout(&mut self, summary: &str, text: &str) {
        let _ = write!(
            self.md,
            "<details><summary>{summary}</summary>\n\n```text\n{}\n```\n\n</details>\n\n",
            text.trim_end()
        );
    }

    /// Flies `scenario` (shortened in quick mode when `shorten`) into `flights/NAME.tlog`.
    fn fly(
        &mut self,
        scenario: &str,
        seed: Option<u64>,
        name: &str,
        shorten: bool,
    ) -> Result<(LoadedScenario, PathBuf), ReportError> {
        let mut loaded = Scenario::load(crate::demo::workspace_path(scenario))?;
        if self.quick && shorten {
            shorten_flight(&mut loaded.scenario);
        }
        let dir = self.out.join("flights");
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let path = dir.join(format!("{name}.tlog"));
        let mut sim = Sim::new(&loaded.scenario, &loaded.truth, seed)?;
        let writer = whiskerd::record::TlogWriter::create(
            &path,
            whiskerd::record::WriterOptions {
                overwrite: true,
                max_segment_bytes: None,
                ..Default::default()
            },
        )?;
        record_flight(
            &mut sim,
            writer,
            RecordingOptions::for_scenario(&loaded.scenario),
            None,
        )?;
        Ok((loaded, path))
    }
}

/// The quick version of a flight: one lap (or 6 s) per circle speed, joystick flights of
/// at most 40 s, the first pass of a line flight only, hovers of at most 6 s.
pub fn shorten_flight(s: &mut Scenario) {
    let mut lines = 0;
    s.trajectory.execute.retain_mut(|e| match e {
        Execution::Circle(c) => {
            c.laps = c.laps.map(|l| l.min(1.0));
            c.duration = c.duration.map(|d| d.min(6.0));
            true
        }
        Execution::Joystick(j) => {
            j.duration = j.duration.min(40.0);
            true
        }
        Execution::Line(_) => {
            lines += 1;
            lines == 1
        }
        Execution::Hover(h) => {
            h.duration = h.duration.min(6.0);
            true
        }
    });
}

/// Zero offsets: the simulated chips are zeroed on the ground by the pipeline
/// (`daemon.ground_zero_s`), as on a vehicle without a calibration file.
fn offsets(cfg: &Config) -> Vec<[f64; 2]> {
    vec![[0.0; 2]; cfg.whiskers.len()]
}

/// Runs the report.
pub fn run(opts: &ReportOptions) -> Result<ReportSummary, ReportError> {
    let started = Instant::now();
    std::fs::create_dir_all(&opts.out).map_err(io(&opts.out))?;
    let mut c = Ctx {
        out: opts.out.clone(),
        quick: opts.quick,
        md: String::new(),
        figures: Vec::new(),
        tables: Vec::new(),
        timings: Vec::new(),
        progress: Progress::new("report", STEPS, "steps"),
        step_started: Instant::now(),
    };
    let _ = write!(
        c.md,
        "# Touch the Wind, reproduced in the simulated world\n\n\
         Generated by `hil report{}` (whiskerd {}){}. Every flight is one of `hil/scenarios/`, flown \
         by the simulator (its truth: 10 % less thrust than configured, μ1 0.20, μ2 0.07, rotor \
         drag 0.01 s/m, propeller wash at the whiskers, leaf-blower jets narrower than the \
         frame) and recorded as the daemon would have (`flights/`); the estimates are the \
         daemon's pipeline replayed on those recordings with `config/hexarotor.toml`. \
         The paper's numbers are from its hardware flights. Each table is also a CSV file \
         beside this page, and so are the data of the figures.\n\n",
        if opts.quick { " --quick" } else { "" },
        env!("CARGO_PKG_VERSION"),
        if opts.quick {
            ": shortened flights and training, to check that every step runs; its numbers \
             are not the paper's experiments"
        } else {
            ""
        },
    );
    let heave = drag_section(&mut c)?;
    whisker_section(&mut c, &heave)?;
    let (model, test) = lstm_section(&mut c)?;
    table1_section(&mut c, &model, &test)?;
    gust_section(&mut c)?;
    four_phase_section(&mut c, &test)?;
    let mut t = Table::new("timings", &["step", "wall time [s]"]);
    for (what, s) in &c.timings {
        t.row(vec![what.clone(), num(*s, 1)]);
    }
    let wall_s = started.elapsed().as_secs_f64();
    t.row(vec!["total".into(), num(wall_s, 1)]);
    c.text("## Run time");
    c.table(&t)?;
    let report = c.out.join("report.md");
    std::fs::write(&report, &c.md).map_err(io(&report))?;
    c.progress.finish();
    let checked = check::check(&c.out)?;
    Ok(ReportSummary {
        report,
        figures: c.figures,
        tables: c.tables,
        wall_s,
        checked,
    })
}

fn sysid(
    kind: SysidKind,
    loaded: &LoadedScenario,
    file: &Path,
) -> Result<(SysidOutcome, String), ReportError> {
    let cfg = &loaded.config;
    Ok(whiskerd::sysid::command::run(
        kind,
        cfg,
        &loaded.config_file,
        &offsets(cfg),
        &[file.to_path_buf()],
        &SysidOptions::default(),
    )?)
}

/// Drag identification on circles at 1–5 m/s (`subsec:sysid`), and on the heaving circles.
fn drag_section(c: &mut Ctx) -> Result<(LoadedScenario, PathBuf), ReportError> {
    c.step("drag identification flights");
    let (circles, f_circles) = c.fly(
        "hil/scenarios/drag_id_circles.toml",
        None,
        "drag_id_circles",
        true,
    )?;
    let (heave, f_heave) = c.fly(
        "hil/scenarios/drag_id_heave.toml",
        None,
        "drag_id_heave",
        true,
    )?;
    c.text("## 1. Drag identification (paper, subsec:sysid)");
    c.text(
        "Circles at 1–5 m/s at constant altitude without wind (`drag_id_circles.toml`, the \
         paper's flight), and the same circles with a gentle heave (`drag_id_heave.toml`), which \
         varies the thrust at constant speed and so separates rotor drag (∝ thrust × speed) from \
         μ1. `whiskerd sysid drag` per flight: the drag along the velocity against the speed, \
         fitted with the paper's isotropic model μ1 v + μ2 v² and with rotor drag added.",
    );
    let mut t = Table::new(
        "drag",
        &[
            "flight",
            "model",
            "mu1",
            "mu1 ±95%",
            "mu2",
            "mu2 ±95%",
            "k [s/m]",
            "k ±95%",
            "R²",
        ],
    );
    let mut samples = Table::new("drag_samples", &["flight", "speed [m/s]", "drag [N]"]);
    let mut panels = Vec::new();
    let mut printouts = Vec::new();
    for (name, loaded, file) in [
        ("circles", &circles, &f_circles),
        ("heave", &heave, &f_heave),
    ] {
        let (out, text) = sysid(SysidKind::Drag, loaded, file)?;
        let SysidOutcome::Drag(d) = out else {
            return Err(ReportError::Missing("drag: unexpected outcome".into()));
        };
        printouts.push((name, text));
        // The paper's isotropic form (the body-axes form is in the printout below).
        let i = &d.isotropic.without_rotor;
        let rotor = d.isotropic.with_rotor.as_ref();
        let preferred = |with_rotor: bool| {
            if d.quadratic == QuadraticDrag::Isotropic
                && d.isotropic.prefers_rotor_drag == with_rotor
            {
                " (preferred)"
            } else {
                ""
            }
        };
        t.row(vec![
            name.into(),
            format!("isotropic{}", preferred(false)),
            num(i.beta[0], 4),
            num(i.ci95(0), 4),
            num(i.beta[1], 4),
            num(i.ci95(1), 4),
            "-".into(),
            "-".into(),
            num(i.r2, 4),
        ]);
        if let Some(r) = rotor {
            t.row(vec![
                name.into(),
                format!("isotropic + rotor{}", preferred(true)),
                num(r.beta[0], 4),
                num(r.ci95(0), 4),
                num(r.beta[1], 4),
                num(r.ci95(1), 4),
                num(r.beta[2], 4),
                num(r.ci95(2), 4),
                num(r.r2, 4),
            ]);
        }
        for (v, f) in &d.samples {
            samples.row(vec![name.into(), num(*v, 6), num(*f, 6)]);
        }
        let vmax = d.speed_range.1.max(5.0);
        let curve = |f: &dyn Fn(f64) -> f64| -> Vec<(f64, f64)> {
            (0..=50)
                .map(|k| k as f64 * vmax / 50.0)
                .map(|v| (v, f(v)))
                .collect()
        };
        let mut p = Panel::new(
            format!(
                "{name}: drag along the velocity ({} samples)",
                d.samples.len()
            ),
            "speed [m/s]",
            "drag [N]",
        )
        .with(Series::points(
            "measured (sysid drag)",
            d.samples.clone(),
            colors::ESTIMATE,
        ))
        .with(Series::line(
            format!("isotropic fit μ1 {:.3}, μ2 {:.3}", i.beta[0], i.beta[1]),
            curve(&|v| i.beta[0] * v + i.beta[1] * v * v),
            colors::SECOND,
        ));
        if let Some(r) = rotor {
            let tm = d.mean_thrust;
            p = p.with(Series::line(
                format!("+ rotor drag k {:.4} (at mean thrust {tm:.1} N)", r.beta[2]),
                curve(&|v| r.beta[0] * v + r.beta[1] * v * v + r.beta[2] * tm * v),
                colors::THIRD,
            ));
        }
        p = p.with(Series::line(
            "paper: μ1 0.20, μ2 0.07",
            curve(&|v| PAPER_DRAG.0 * v + PAPER_DRAG.1 * v * v),
            colors::TRUTH,
        ));
        panels.push(p);
    }
    // The simulated airframe: the truth vehicle's drag with the scenario's deviations.
    let (tv, dev) = (&circles.truth, &circles.scenario.truth);
    t.row(vec![
        "paper (hardware)".into(),
        "isotropic".into(),
        num(PAPER_DRAG.0, 4),
        "-".into(),
        num(PAPER_DRAG.1, 4),
        "-".into(),
        "-".into(),
        "-".into(),
        "-".into(),
    ]);
    t.row(vec![
        "simulated truth".into(),
        "isotropic + rotor".into(),
        num(dev.mu1.unwrap_or(tv.drag.mu1), 4),
        "-".into(),
        num(dev.mu2.unwrap_or(tv.drag.mu2), 4),
        "-".into(),
        num(dev.rotor_drag.unwrap_or(tv.drag.rotor_drag_coeff), 4),
        "-".into(),
        "-".into(),
    ]);
    c.table(&t)?;
    samples.write(&c.out).map_err(io(&c.out))?;
    let mut fig = Figure::stacked(
        "Drag identification: drag against speed (data: drag_samples.csv)",
        panels,
    );
    fig.columns = 2;
    fig.panel_size = (700, 480);
    c.figure(
        "drag.png",
        &fig,
        "Measured drag against speed with the fitted curves and the paper's",
    )?;
    for (name, text) in printouts {
        c.printout(
            &format!("`whiskerd sysid drag` on the {name} flight"),
            &text,
        );
    }
    c.done("drag identification");
    Ok((heave, f_heave))
}

/// Whisker coefficients from the heaving circles (hover first: the wash).
fn whisker_section(
    c: &mut Ctx,
    (heave, file): &(LoadedScenario, PathBuf),
) -> Result<(), ReportError> {
    c.step("whisker identification");
    let (out, text) = sysid(SysidKind::Whiskers, heave, file)?;
    let SysidOutcome::Whiskers(w, scale) = out else {
        return Err(ReportError::Missing("whiskers: unexpected outcome".into()));
    };
    c.text("## 2. Whisker coefficients (paper, subsec:sysid, eq:whisker_measurement)");
    c.text(&format!(
        "`whiskerd sysid whiskers` on the heaving circles without wind (v_air = −v), thrust scale \
         {scale:.3} identified from the same flight's hover. In the coordinates of the figure the \
         paper's model is |θ| = c_i x², x = √(|v_s| |v_s,xy|) (the airflow at the fins with the \
         identified propeller wash, sensor frame). The paper publishes no value of c_i; \
         `configured` is `config/hexarotor.toml`'s."
    ));
    let mut t = Table::new(
        "whiskers",
        &[
            "whisker",
            "samples",
            "c_i configured",
            "c_i paper's model",
            "c_i (with wash)",
            "c_i ±95%",
            "wash κ_i",
            "rms residual [mrad]",
        ],
    );
    let mut samples = Table::new("whisker_samples", &["whisker", "x [m/s]", "|theta| [rad]"]);
    let mut panels = Vec::new();
    for s in &w.sensors {
        t.row(vec![
            s.id.to_string(),
            s.n.to_string(),
            num(s.coeff_config, 5),
            num(s.coeff_paper, 5),
            num(s.coeff, 5),
            num(s.coeff_ci95, 5),
            if s.wash_observable {
                num(s.wash, 4)
            } else {
                "unobservable".into()
            },
            num(1e3 * s.rms_residual, 2),
        ]);
        for (x, th) in &s.samples {
            samples.row(vec![s.id.to_string(), num(*x, 4), num(*th, 6)]);
        }
        let xmax = s.samples.iter().map(|p| p.0).fold(0.0, f64::max);
        let curve = |cc: f64| -> Vec<(f64, f64)> {
            (0..=50)
                .map(|k| k as f64 * xmax / 50.0)
                .map(|x| (x, cc * x * x))
                .collect()
        };
        panels.push(
            Panel::new(
                format!("whisker {}", s.id),
                "x = √(|v_s| |v_s,xy|) [m/s]",
                "|θ| [rad]",
            )
            .with(Series::points(
                "measured",
                s.samples.clone(),
                colors::ESTIMATE,
            ))
            .with(Series::line(
                format!("fit c_i x², c_i {:.4}", s.coeff),
                curve(s.coeff),
                colors::SECOND,
            ))
            .with(Series::line(
                format!("paper's model, c_i {:.4}", s.coeff_paper),
                curve(s.coeff_paper),
                colors::THIRD,
            ))
            .with(Series::line(
                format!("configured, c_i {:.4}", s.coeff_config),
                curve(s.coeff_config),
                colors::TRUTH,
            )),
        );
    }
    c.table(&t)?;
    samples.write(&c.out).map_err(io(&c.out))?;
    let mut fig = Figure::stacked(
        "Whisker deflection against airflow (data: whisker_samples.csv)",
        panels,
    );
    fig.columns = 2;
    fig.panel_size = (700, 420);
    c.figure(
        "whiskers.png",
        &fig,
        "Deflection against airflow per whisker, with the fits",
    )?;
    c.printout("`whiskerd sysid whiskers` on the heave flight", &text);
    c.done("whisker identification");
    Ok(())
}

/// Trains the LSTM with the paper's set-up; returns the model file and the test flight.
fn lstm_section(c: &mut Ctx) -> Result<(PathBuf, (LoadedScenario, PathBuf)), ReportError> {
    use whiskerd::train::{train, Progress as TP, TrainOptions};
    c.step("LSTM training flights");
    let (circles, f_circles) = c.fly(
        "hil/scenarios/lstm_train_circles.toml",
        None,
        "lstm_train_circles",
        true,
    )?;
    let (_, f_joy) = c.fly(
        "hil/scenarios/lstm_train_joystick.toml",
        None,
        "lstm_train_joystick",
        true,
    )?;
    let (_, f_val) = c.fly(
        "hil/scenarios/joystick_test.toml",
        Some(32),
        "joystick_validation",
        true,
    )?;
    let test = c.fly(
        "hil/scenarios/joystick_test.toml",
        None,
        "joystick_test",
        true,
    )?;
    c.done("LSTM training and test flights");
    c.step("LSTM training");
    let cfg = &circles.config;
    let off = offsets(cfg);
    let train_f = whiskerd::lstm::dataset::load_flights(cfg, &off, &[f_circles, f_joy])?;
    let val_f = whiskerd::lstm::dataset::load_flights(cfg, &off, &[f_val])?;
    let mut opts = TrainOptions::default();
    if c.quick {
        opts.epochs = 15;
    }
    let epochs = opts.epochs;
    let progress = &mut c.progress;
    let trained = train(&train_f, &val_f, &opts, |p| {
        if let TP::Epoch(s) = p {
            progress.set_message(format!(
                "LSTM training: epoch {}/{epochs}, train loss {:.4}",
                s.epoch, s.train_loss
            ));
            progress.inc(0);
        }
    })?;
    let model = c.out.join("lstm.safetensors");
    trained.model.save(&model)?;
    c.text("## 3. LSTM training (paper, LSTM training)");
    c.text(&format!(
        "Trained with `whiskerd::train` on the circles at 1–5 m/s both ways round and the \
         aggressive joystick flight, validated on another joystick flight (seed 32), with the \
         paper's set-up; the epoch with the lowest validation loss is kept (`lstm.safetensors`). \
         Losses are the MSE of the normalised outputs.{}",
        if c.quick {
            " Quick run: 15 epochs, not the paper's 400."
        } else {
            ""
        }
    ));
    let last = trained.history.last().copied();
    let best = trained
        .history
        .get(trained.best_epoch.saturating_sub(1))
        .copied();
    let mut t = Table::new("lstm", &["", "ours", "paper"]);
    let d = whiskerd::train::net::Dims::PAPER;
    for (k, ours, paper) in [
        ("layers", format!("2 × {}", d.hidden), "2 × 16".to_string()),
        ("sequence length", opts.seq_len.to_string(), "5".into()),
        (
            "optimiser, learning rate",
            format!("Adam, {}", opts.lr),
            "Adam, 0.0001".into(),
        ),
        ("epochs", epochs.to_string(), "400".into()),
        ("batch size", opts.batch_size.to_string(), "-".into()),
        (
            "training windows",
            trained.train_windows.to_string(),
            "-".into(),
        ),
        (
            "validation windows",
            trained.val_windows.to_string(),
            "-".into(),
        ),
        ("kept epoch", trained.best_epoch.to_string(), "-".into()),
        (
            "final train loss",
            num(last.map_or(f64::NAN, |s| s.train_loss), 4),
            "-".into(),
        ),
        (
            "kept epoch's validation loss",
            num(best.and_then(|s| s.val_loss).unwrap_or(f64::NAN), 4),
            "-".into(),
        ),
        (
            "validation RMSE x [m/s]",
            num(trained.residual_rmse[0], 3),
            "-".into(),
        ),
        (
            "validation RMSE y [m/s]",
            num(trained.residual_rmse[1], 3),
            "-".into(),
        ),
        (
            "validation RMSE z [m/s]",
            num(trained.residual_rmse[2], 3),
            "-".into(),
        ),
        (
            "training time [s]",
            num(trained.train_time_s, 1),
            "-".into(),
        ),
    ] {
        t.row(vec![k.into(), ours, paper]);
    }
    c.table(&t)?;
    let mut loss = Table::new(
        "lstm_loss",
        &[
            "epoch",
            "train loss",
            "validation loss",
            "val RMSE x",
            "val RMSE y",
            "val RMSE z",
        ],
    );
    for s in &trained.history {
        let r = s.val_rmse.unwrap_or([f64::NAN; 3]);
        loss.row(vec![
            s.epoch.to_string(),
            num(s.train_loss, 6),
            num(s.val_loss.unwrap_or(f64::NAN), 6),
            num(r[0], 4),
            num(r[1], 4),
            num(r[2], 4),
        ]);
    }
    loss.write(&c.out).map_err(io(&c.out))?;
    let h = &trained.history;
    let mut p = Panel::new("MSE loss (normalised outputs)", "epoch", "loss")
        .with(Series::line(
            "train",
            h.iter().map(|s| (s.epoch as f64, s.train_loss)).collect(),
            colors::ESTIMATE,
        ))
        .with(Series::line(
            "validation",
            h.iter()
                .map(|s| (s.epoch as f64, s.val_loss.unwrap_or(f64::NAN)))
                .collect(),
            colors::SECOND,
        ));
    p.log_y = true;
    let mut fig = Figure::stacked("LSTM training (data: lstm_loss.csv)", vec![p]);
    fig.panel_size = (1100, 420);
    c.figure(
        "lstm_loss.png",
        &fig,
        "LSTM loss per epoch, training and validation",
    )?;
    c.done("LSTM training");
    Ok((model, test))
}

/// The v_air_b series of a replay: (t [s], x, y, z) at FILTER_OK estimates.
fn airflow_series(run: &ReplayRun, t0: u64) -> Vec<(f64, Vector3<f64>)> {
    run.reports()
        .iter()
        .filter(|r| r.is_ok())
        .map(|r| {
            (
                r.t_us.saturating_sub(t0) as f64 * 1e-6,
                r.estimate.v_air_b.mean,
            )
        })
        .collect()
}

/// Table I on the joystick test flight, with its time series.
fn table1_section(
    c: &mut Ctx,
    model: &Path,
    test: &(LoadedScenario, PathBuf),
) -> Result<(), ReportError> {
    c.step("Table I");
    let cfg = &test.0.config;
    let records = replay::read_files(std::slice::from_ref(&test.1))?;
    let (t1, ukf, lstm) = replay::table1_runs(cfg, &offsets(cfg), &records, model)?;
    c.text("## 4. Table I: relative airflow on the joystick test flight (paper, tab:rmse_rel_vel)");
    c.text(
        "RMSE of v_air_b per body axis over the FILTER_OK airborne estimates of a joystick flight \
         (`joystick_test.toml`, a seed the network never saw), as `whiskerd replay --compare-lstm`.",
    );
    let p = replay::PAPER_TABLE1;
    let mut t = Table::new(
        "table1",
        &[
            "method",
            "x [m/s]",
            "y [m/s]",
            "z [m/s]",
            "estimates",
            "paper x",
            "paper y",
            "paper z",
        ],
    );
    let row = |name: &str, r: &[f64; 3], n: usize, paper: Option<&[f64; 3]>| {
        let mut v = vec![
            name.to_string(),
            num(r[0], 3),
            num(r[1], 3),
            num(r[2], 3),
            n.to_string(),
        ];
        v.extend((0..3).map(|k| paper.map_or("-".into(), |p| num(p[k], 2))));
        v
    };
    t.row(row("UKF, whisker model", &t1.ukf.0, t1.ukf.1, Some(&p[0])));
    t.row(row(
        "UKF fed by the LSTM",
        &t1.lstm.0,
        t1.lstm.1,
        Some(&p[1]),
    ));
    t.row(row("LSTM network alone", &t1.network.0, t1.network.1, None));
    c.table(&t)?;
    replay::write_csv(&ukf, &c.out.join("table1_ukf.csv"))?;
    replay::write_csv(&lstm, &c.out.join("table1_lstm.csv"))?;
    let t0 = records.first().map_or(0, |r| r.timestamp_us);
    let (su, sl) = (airflow_series(&ukf, t0), airflow_series(&lstm, t0));
    let axes = ["x (forward)", "y (right)", "z (down)"];
    let panels = (0..3)
        .map(|k| {
            Panel::new(format!("v_air_b {}", axes[k]), "time [s]", "m/s")
                .with(Series::line(
                    "truth",
                    ukf.truth
                        .iter()
                        .map(|x| (x.t_us.saturating_sub(t0) as f64 * 1e-6, x.v_air_b[k]))
                        .collect(),
                    colors::TRUTH,
                ))
                .with(Series::line(
                    "UKF, whisker model",
                    su.iter().map(|(t, v)| (*t, v[k])).collect(),
                    colors::ESTIMATE,
                ))
                .with(Series::line(
                    "UKF fed by the LSTM",
                    sl.iter().map(|(t, v)| (*t, v[k])).collect(),
                    colors::SECOND,
                ))
        })
        .collect();
    c.figure(
        "table1.png",
        &Figure::stacked(
            "Relative airflow on the joystick test flight (data: table1_ukf.csv, table1_lstm.csv)",
            panels,
        ),
        "Relative airflow, body frame: truth, the model-based filter and the LSTM-fed filter",
    )?;
    c.done("Table I");
    Ok(())
}

/// An estimate on the gust line.
struct GustPoint {
    /// Position along the line [m].
    s: f64,
    /// Position north, east [m].
    p: nalgebra::Vector2<f64>,
    /// Estimated wind NED [m/s].
    wind: Vector3<f64>,
    /// Its horizontal speed [m/s].
    wh: f64,
    /// True wind NED [m/s].
    truth: Vector3<f64>,
}

/// The gust map: estimated wind along the line past the blower.
fn gust_section(c: &mut Ctx) -> Result<(), ReportError> {
    c.step("gust line");
    let (gust, file) = c.fly("hil/scenarios/gust_line.toml", None, "gust_line", true)?;
    let cfg = &gust.config;
    let records = replay::read_files(std::slice::from_ref(&file))?;
    let run = replay::run_records(cfg, &offsets(cfg), &records)?;
    let line = gust
        .scenario
        .trajectory
        .execute
        .iter()
        .find_map(|e| match e {
            Execution::Line(l) => Some((l.from, l.to)),
            _ => None,
        })
        .ok_or_else(|| ReportError::Missing("gust_line.toml has no line".into()))?;
    let blower = gust.scenario.wind.iter().find_map(|w| match w {
        WindSource::Blower(b) => Some(b.position_ned),
        _ => None,
    });
    let a = nalgebra::Vector2::new(line.0[0], line.0[1]);
    let b = nalgebra::Vector2::new(line.1[0], line.1[1]);
    let len = (b - a).norm();
    let u = (b - a) / len;
    let reports = run.reports();
    let start = replay::start_down(&reports).unwrap_or(0.0);
    let mut t = Table::new(
        "gust_samples",
        &[
            "time [s]",
            "north [m]",
            "east [m]",
            "along the line [m]",
            "wind n [m/s]",
            "wind e [m/s]",
            "|wind_h| [m/s]",
            "sigma |wind_h| [m/s]",
            "truth wind n [m/s]",
            "truth wind e [m/s]",
            "truth |wind_h| [m/s]",
        ],
    );
    let t0 = records.first().map_or(0, |r| r.timestamp_us);
    let mut pts = Vec::new();
    for r in &reports {
        if !replay::airborne_ok(r, start) {
            continue;
        }
        let p = nalgebra::Vector2::new(r.estimate.p_w.x, r.estimate.p_w.y);
        let s = (p - a).dot(&u);
        let off = ((p - a) - u * s).norm();
        if !(0.0..=len).contains(&s) || off > 1.0 {
            continue;
        }
        let Some((ta, tb, w)) = replay::truth_around(&run.truth, r.t_us) else {
            continue;
        };
        let tw = ta.v_wind_w + (tb.v_wind_w - ta.v_wind_w) * w;
        let e = &r.estimate.v_wind_w;
        let wh = e.mean.xy().norm();
        let var = e.cov[(0, 0)] * e.mean.x.powi(2) + e.cov[(1, 1)] * e.mean.y.powi(2);
        let sd = if wh > 1e-6 {
            var.max(0.0).sqrt() / wh
        } else {
            e.cov[(0, 0)].max(0.0).sqrt()
        };
        pts.push(GustPoint {
            s,
            p,
            wind: e.mean,
            wh,
            truth: tw,
        });
        t.row(vec![
            num(r.t_us.saturating_sub(t0) as f64 * 1e-6, 3),
            num(p.x, 6),
            num(p.y, 6),
            num(s, 6),
            num(e.mean.x, 6),
            num(e.mean.y, 6),
            num(wh, 6),
            num(sd, 6),
            num(tw.x, 6),
            num(tw.y, 6),
            num(tw.xy().norm(), 6),
        ]);
    }
    if pts.is_empty() {
        return Err(ReportError::Missing(
            "gust line: no estimate on the line".into(),
        ));
    }
    t.write(&c.out).map_err(io(&c.out))?;
    let peak = |f: &dyn Fn(&GustPoint) -> f64| {
        pts.iter()
            .map(|p| (f(p), p.s))
            .fold(
                (f64::NEG_INFINITY, f64::NAN),
                |m, x| if x.0 > m.0 { x } else { m },
            )
    };
    let (pe, se) = peak(&|p| p.wh);
    let (pt, st) = peak(&|p| p.truth.xy().norm());
    let rmse = (pts
        .iter()
        .map(|p| (p.wind.xy() - p.truth.xy()).norm_squared())
        .sum::<f64>()
        / pts.len() as f64)
        .sqrt();
    let outside: Vec<_> = pts.iter().filter(|p| (p.s - st).abs() > 3.0).collect();
    let mean_out = |f: &dyn Fn(&&GustPoint) -> f64| {
        outside.iter().map(f).sum::<f64>() / outside.len().max(1) as f64
    };
    c.text("## 5. Wind gust map (paper, fig:wind_gust_detection)");
    c.text(&format!(
        "Straight passes at 4 m/s along the diagonal of the flight space (`gust_line.toml`{}) \
         past a leaf blower aimed at the line's middle from {} m. The paper shows this flight \
         as a figure only (the estimated wind drawn where it was estimated, higher where the \
         blower acts); the table gives the same comparison in numbers.",
        if c.quick {
            ", one pass in the quick run"
        } else {
            ", three passes"
        },
        blower.map_or("-".into(), |bp| {
            let d = (nalgebra::Vector2::new(bp[0], bp[1]) - (a + b) * 0.5).norm();
            format!("{d:.1}")
        })
    ));
    let mut tt = Table::new("gust", &["", "estimate", "truth"]);
    tt.row(vec!["peak |wind_h| [m/s]".into(), num(pe, 2), num(pt, 2)]);
    tt.row(vec![
        "peak position along the line [m]".into(),
        num(se, 2),
        num(st, 2),
    ]);
    tt.row(vec![
        "mean |wind_h| more than 3 m from the true peak [m/s]".into(),
        num(mean_out(&|p| p.wh), 2),
        num(mean_out(&|p| p.truth.xy().norm()), 2),
    ]);
    tt.row(vec![
        "RMSE of the horizontal wind over the passes [m/s]".into(),
        num(rmse, 3),
        "-".into(),
    ]);
    tt.row(vec![
        "estimates on the line".into(),
        pts.len().to_string(),
        "-".into(),
    ]);
    c.table(&tt)?;
    let p1 = Panel::new(
        "horizontal wind speed along the line",
        "position along the line [m]",
        "m/s",
    )
    .with(Series::points(
        "estimate",
        pts.iter().map(|p| (p.s, p.wh)).collect(),
        colors::ESTIMATE,
    ))
    .with(Series::points(
        "truth",
        pts.iter().map(|p| (p.s, p.truth.xy().norm())).collect(),
        colors::TRUTH,
    ));
    // Top view: east to the right, north up; wind vectors drawn from where they were
    // estimated (0.4 m per m/s), every second estimate.
    let arrows = |f: &dyn Fn(&GustPoint) -> Vector3<f64>| {
        let mut xy = Vec::new();
        for p in pts.iter().step_by(2) {
            let w = f(p);
            xy.push((p.p.y, p.p.x));
            xy.push((p.p.y + 0.4 * w.y, p.p.x + 0.4 * w.x));
            xy.push((f64::NAN, f64::NAN));
        }
        xy
    };
    // The path first (dots where estimated), then the true wind, the estimate on top.
    let mut p2 = Panel::new(
        "top view: wind vectors where estimated (0.4 m per m/s)",
        "east [m]",
        "north [m]",
    )
    .with(Series::points(
        "estimates on the line",
        pts.iter().map(|p| (p.p.y, p.p.x)).collect(),
        colors::ESTIMATE,
    ))
    .with(Series::line(
        "true wind",
        arrows(&|p| p.truth),
        colors::TRUTH,
    ))
    .with(Series::line(
        "estimated wind",
        arrows(&|p| p.wind),
        colors::SECOND,
    ));
    if let Some(bp) = blower {
        // A cross of 0.6 m at the blower.
        let (e, n) = (bp[1], bp[0]);
        p2 = p2.with(Series::line(
            "leaf blower",
            vec![
                (e - 0.3, n - 0.3),
                (e + 0.3, n + 0.3),
                (f64::NAN, f64::NAN),
                (e - 0.3, n + 0.3),
                (e + 0.3, n - 0.3),
            ],
            colors::FOURTH,
        ));
    }
    let mut fig = Figure::stacked("Wind gust map (data: gust_samples.csv)", vec![p1, p2]);
    fig.panel_size = (1100, 460);
    c.figure(
        "gust.png",
        &fig,
        "Estimated wind along the line past the leaf blower, truth beside it",
    )?;
    c.done("gust line");
    Ok(())
}

/// The four-phase experiment with its phase table and the ablation.
fn four_phase_section(c: &mut Ctx, test: &(LoadedScenario, PathBuf)) -> Result<(), ReportError> {
    c.step("four-phase experiment");
    let (fp, file) = c.fly("hil/scenarios/four_phase.toml", None, "four_phase", false)?;
    let cfg = &fp.config;
    let off = offsets(cfg);
    let records = replay::read_files(std::slice::from_ref(&file))?;
    let run = replay::run_records(cfg, &off, &records)?;
    replay::write_csv(&run, &c.out.join("four_phase_estimates.csv"))?;
    let o = AblationOptions::default();
    let e = ablation::phase_errors(&run, &o);
    c.text("## 6. Simultaneous estimation of drag and interaction force (paper, fig:simultaneous_drag_interaction)");
    c.text(
        "`four_phase.toml`: hover; three leaf blowers on (~3.6 m/s at the vehicle); a string \
         pull ramping 0 → 4 N while the blowers run; blowers off, still pulling. Phases from the \
         recording's truth; estimates counted from 3 s into each phase (as `whiskerd ablate`). \
         The paper's filter read about 6 N for the 4 N pull, and about 1.2 N of drag in the \
         3.6 m/s jets.",
    );
    let paper = [
        "-",
        "drag ≈ 1.2 N; wind 3.6 m/s",
        "touch ≈ 6 N for 4 N",
        "touch ≈ 6 N for 4 N; drag ≈ 0",
    ];
    let mut t = Table::new(
        "four_phase",
        &[
            "phase",
            "estimates",
            "|touch| mean",
            "|touch| max",
            "true |touch| mean",
            "true |touch| max",
            "|drag| mean",
            "true |drag| mean",
            "|wind| mean",
            "true |wind| mean",
            "paper",
        ],
    );
    for (k, name) in PHASES.iter().enumerate() {
        let m = &e.magnitudes[k];
        let (tq, dq, wq) = (m.summary(&m.touch), m.summary(&m.drag), m.summary(&m.wind));
        t.row(vec![
            name.to_string(),
            m.n.to_string(),
            num(tq[0], 2),
            num(tq[1], 2),
            num(tq[2], 2),
            num(tq[3], 2),
            num(dq[0], 2),
            num(dq[2], 2),
            num(wq[0], 2),
            num(wq[2], 2),
            paper[k].into(),
        ]);
    }
    c.table(&t)?;
    let series = whiskerd::plot::flight::FlightSeries::from_run("four_phase", &run, &records);
    let truth = series
        .truth
        .as_ref()
        .ok_or_else(|| ReportError::Missing("four_phase: no truth".into()))?;
    let ok: Vec<bool> = series
        .health
        .iter()
        .map(|h| h & whiskerd::pipeline::health::FILTER_OK != 0)
        .collect();
    let mut panels = Vec::new();
    for (what, q, tq, unit) in [
        ("touch", &series.touch, &truth.touch, "N"),
        ("drag", &series.drag, &truth.drag, "N"),
        ("wind", &series.wind, &truth.wind, "m/s"),
    ] {
        for (k, axis) in ["north", "east", "down"].iter().enumerate() {
            let xy: Vec<(f64, f64)> = series
                .t_s
                .iter()
                .zip(&q.mean[k])
                .zip(&ok)
                .map(|((&t, &y), &ok)| (t, if ok { y } else { f64::NAN }))
                .collect();
            panels.push(
                Panel::new(format!("{what} {axis}"), "time [s]", unit)
                    .with(Series::line("estimate ± 1σ", xy, colors::ESTIMATE).with_sd(&q.sd[k]))
                    .with(Series::line(
                        "truth",
                        truth
                            .t_s
                            .iter()
                            .copied()
                            .zip(tq[k].iter().copied())
                            .collect(),
                        colors::TRUTH,
                    )),
            );
        }
    }
    let mut fig = Figure::stacked(
        "Four-phase experiment: touch, drag and wind, NED (data: four_phase_estimates.csv)",
        panels,
    );
    fig.columns = 3;
    fig.panel_size = (560, 300);
    c.figure(
        "four_phase.png",
        &fig,
        "Interaction force, drag and wind against time: estimate with its 1-σ band and truth",
    )?;
    c.done("four-phase experiment");

    c.step("ablation");
    c.text("### Ablation: the paper's filter, each option alone, all on (`whiskerd ablate`)");
    c.text(
        "Columns: `paper` is the paper's model (no rotor drag, thrust scale fixed at 1, no \
         propeller wash, the small-angle whisker model of a massless rod); each further column \
         switches one option on over it; `all-on` is `config/hexarotor.toml`. Errors against \
         the simulator's truth.",
    );
    let test_records = replay::read_files(std::slice::from_ref(&test.1))?;
    for (name, recs) in [("four_phase", &records), ("joystick_test", &test_records)] {
        let errors = ablation::ablate_records(cfg, &off, recs, &o)?;
        let fa = FileAblation {
            file: name.into(),
            errors,
        };
        let mut header = vec!["row"];
        header.extend(VARIANTS);
        let mut t = Table::new(&format!("ablation_{name}"), &header);
        for (label, values) in ablation::table_rows(&fa) {
            let mut row = vec![label];
            row.extend(values.iter().map(|v| num(*v, 3)));
            t.row(row);
        }
        c.text(&format!("`{name}`:"));
        c.table(&t)?;
    }
    c.done("ablation");
    Ok(())
}
