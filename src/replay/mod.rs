//! `whiskerd replay`: the pipeline offline, from a `.tlog`, as fast as the CPU allows.
//!
//! Every record goes through the same [`FramePipeline`] as in the live daemon, with its
//! recorded stamp: received frames and our own WHISKER_RAW readings as inputs, our own
//! HEARTBEATs as advances of the arrival timeline, our other outputs skipped. So a replay
//! of a live recording reproduces its AIRFLOW_ESTIMATE messages exactly. Estimates go to a `.tlog`
//! (the messages the daemon publishes) and to CSV. With WHISKER_SIM_TRUTH in the recording
//! the RMSE per quantity and axis is computed (whole run and per time window).

pub mod ablation;

use crate::config::Config;
use crate::dialect::{self as d, MavMessage};
use crate::link::timesync::ClockAligner;
use crate::pipeline::frontend::{FramePipeline, RecordedRole};
use crate::pipeline::publish::{airflow_message, Publisher};
use crate::pipeline::{pipeline_for, Output, PipelineError, Report};
use crate::progress::Progress;
use crate::record::{Record, RecordError, TlogReader, TlogWriter, WriterOptions};
use mavlink_core::MavHeader;
use nalgebra::Vector3;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Errors of a replay.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Reading or writing a recording.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The pipeline could not be built.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    /// Building the LSTM's inputs from the recording (Table I).
    #[error(transparent)]
    Dataset(Box<crate::lstm::dataset::DatasetError>),
    /// Writing the CSV.
    #[error("{path}")]
    Io {
        /// File.
        path: PathBuf,
        /// Error.
        source: std::io::Error,
    },
}

/// One truth sample on the pipeline timeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Time on the pipeline timeline [UNIX µs].
    pub t_us: u64,
    /// The simulator's own time of the sample (WHISKER_SIM_TRUTH.time_usec) [µs].
    pub sim_time_us: u64,
    /// Wind NED [m/s].
    pub v_wind_w: Vector3<f64>,
    /// Relative airflow FRD [m/s].
    pub v_air_b: Vector3<f64>,
    /// Drag NED [N].
    pub f_drag_w: Vector3<f64>,
    /// Interaction force NED [N].
    pub f_touch_w: Vector3<f64>,
}

/// Collects WHISKER_SIM_TRUTH records onto the pipeline timeline (the simulator's clock
/// aligned to the recorded arrival stamps, as the link aligns the autopilot's clock).
#[derive(Debug, Default)]
pub struct TruthCollector {
    clock: ClockAligner,
    samples: Vec<TruthSample>,
}

impl TruthCollector {
    /// Takes the record if it is a truth message.
    pub fn push(&mut self, r: &Record) {
        if let MavMessage::WHISKER_SIM_TRUTH(m) = &r.message {
            let rx = i64::try_from(r.timestamp_us).unwrap_or(i64::MAX);
            let t = self.clock.align(m.time_usec, rx).local_us;
            self.samples.push(TruthSample {
                t_us: t.max(0) as u64,
                sim_time_us: m.time_usec,
                v_wind_w: v3(m.wind_n, m.wind_e, m.wind_d),
                v_air_b: v3(m.v_air_x, m.v_air_y, m.v_air_z),
                f_drag_w: v3(m.f_drag_n, m.f_drag_e, m.f_drag_d),
                f_touch_w: v3(m.f_touch_n, m.f_touch_e, m.f_touch_d),
            });
        }
    }

    /// The samples in time order.
    pub fn finish(mut self) -> Vec<TruthSample> {
        self.samples.sort_by_key(|t| t.t_us);
        self.samples
    }
}

/// The truth bracketing `t_us` and the interpolation weight of the later one: `None`
/// outside the truth's span.
pub fn truth_around(truth: &[TruthSample], t_us: u64) -> Option<(&TruthSample, &TruthSample, f64)> {
    let i = truth.partition_point(|x| x.t_us <= t_us);
    if i == 0 || i == truth.len() {
        return None;
    }
    let (a, b) = (&truth[i - 1], &truth[i]);
    let w = if b.t_us > a.t_us {
        (t_us - a.t_us) as f64 / (b.t_us - a.t_us) as f64
    } else {
        0.0
    };
    Some((a, b, w))
}

/// The result of running the pipeline over records.
#[derive(Debug, Clone, Default)]
pub struct ReplayRun {
    /// Every pipeline output in order.
    pub outputs: Vec<Output>,
    /// Truth samples found (aligned to the pipeline timeline).
    pub truth: Vec<TruthSample>,
    /// Records read.
    pub records: u64,
    /// System id of the daemon in the recording (from its own frames), if any.
    pub own_system_id: Option<u8>,
    /// The AIRFLOW_ESTIMATE messages the recording itself holds (published live).
    pub recorded_estimates: Vec<d::AIRFLOW_ESTIMATE_DATA>,
}

impl ReplayRun {
    /// The estimates.
    pub fn reports(&self) -> Vec<Report> {
        self.outputs
            .iter()
            .filter_map(|o| match o {
                Output::Estimate(r) => Some(*r),
                _ => None,
            })
            .collect()
    }

    /// The AIRFLOW_ESTIMATE messages the replay produces.
    pub fn estimate_messages(&self) -> Vec<d::AIRFLOW_ESTIMATE_DATA> {
        self.reports()
            .iter()
            .filter_map(|r| match airflow_message(r) {
                MavMessage::AIRFLOW_ESTIMATE(m) => Some(m),
                _ => None,
            })
            .collect()
    }
}

fn v3(x: f32, y: f32, z: f32) -> Vector3<f64> {
    Vector3::new(f64::from(x), f64::from(y), f64::from(z))
}

/// Runs the pipeline over `records` (in file order) for configuration `cfg`.
pub fn run_records(
    cfg: &Config,
    offsets: &[[f64; 2]],
    records: &[Record],
) -> Result<ReplayRun, ReplayError> {
    run_records_progress(cfg, offsets, records, &mut Progress::hidden())
}

/// [`run_records`], counting the records done on `progress` (every [`PROGRESS_STEP`]).
pub fn run_records_progress(
    cfg: &Config,
    offsets: &[[f64; 2]],
    records: &[Record],
    progress: &mut Progress,
) -> Result<ReplayRun, ReplayError> {
    let own = cfg.daemon.component_id;
    let mut feed = FramePipeline::new(cfg, pipeline_for(cfg, offsets)?);
    let mut run = ReplayRun::default();
    let mut truth = TruthCollector::default();
    for r in records {
        run.records += 1;
        if run.records % PROGRESS_STEP == 0 {
            progress.set(run.records);
        }
        let sys = u8::try_from(r.header.system_id).unwrap_or(u8::MAX);
        let comp = r.header.component_id;
        if comp == own {
            run.own_system_id.get_or_insert(sys);
        }
        truth.push(r);
        if feed.recorded(r.timestamp_us, sys, comp, &r.message) == RecordedRole::Output {
            if let MavMessage::AIRFLOW_ESTIMATE(m) = &r.message {
                run.recorded_estimates.push(m.clone());
            }
        }
        run.outputs.extend(feed.drain_outputs());
    }
    feed.finish();
    run.outputs.extend(feed.drain_outputs());
    run.truth = truth.finish();
    progress.set(run.records);
    Ok(run)
}

/// Records between two progress updates of a replay.
pub const PROGRESS_STEP: u64 = 20_000;

/// Reads every record of the files (in order; rotated segments may be given together).
pub fn read_files(files: &[PathBuf]) -> Result<Vec<Record>, ReplayError> {
    let mut out = Vec::new();
    for f in files {
        let mut r = TlogReader::open(f)?;
        while let Some(rec) = r.next_record()? {
            out.push(rec);
        }
        let st = r.stats();
        if !st.is_clean() {
            tracing::warn!(file = %f.display(), stats = ?st, "recording had damaged or unknown records (skipped)");
        }
    }
    Ok(out)
}

/// The quantities compared with truth.
pub const QUANTITIES: [&str; 4] = ["v_air_b", "v_wind_w", "f_drag_w", "f_touch_w"];

/// Height above where the filter started from which an estimate counts as flight [m].
pub const AIRBORNE_HEIGHT_M: f64 = 0.5;

/// The down position of the first estimate with FILTER_OK (where the filter started,
/// normally on the ground before take-off).
pub fn start_down(reports: &[Report]) -> Option<f64> {
    reports.iter().find(|r| r.is_ok()).map(|r| r.estimate.p_w.z)
}

/// Whether an estimate counts in the error statistics: FILTER_OK and airborne, at least
/// [`AIRBORNE_HEIGHT_M`] above `start_down`. On the ground the ground's reaction is a real
/// contact force that the simulator's `f_touch` leaves out, so ground time would count as
/// touch error.
pub fn airborne_ok(r: &Report, start_down: f64) -> bool {
    r.is_ok() && start_down - r.estimate.p_w.z >= AIRBORNE_HEIGHT_M
}

/// RMSE per quantity ([`QUANTITIES`] order) and axis over the airborne estimates with
/// FILTER_OK ([`airborne_ok`]) in `[from_us, to_us)`; `None` without truth or estimates
/// there. Truth is interpolated
/// linearly to the estimate times.
pub fn rmse(run: &ReplayRun, from_us: u64, to_us: u64) -> Option<([[f64; 3]; 4], usize)> {
    let tr = &run.truth;
    if tr.len() < 2 {
        return None;
    }
    let mut sum = [[0.0; 3]; 4];
    let mut n = 0usize;
    let reports = run.reports();
    let start = start_down(&reports)?;
    for r in reports {
        if !airborne_ok(&r, start) || r.t_us < from_us || r.t_us >= to_us {
            continue;
        }
        let Some((a, b, w)) = truth_around(tr, r.t_us) else {
            continue;
        };
        let lerp = |x: &Vector3<f64>, y: &Vector3<f64>| x + (y - x) * w;
        let e = &r.estimate;
        let errs = [
            e.v_air_b.mean - lerp(&a.v_air_b, &b.v_air_b),
            e.v_wind_w.mean - lerp(&a.v_wind_w, &b.v_wind_w),
            e.f_drag_w.mean - lerp(&a.f_drag_w, &b.f_drag_w),
            e.f_touch_w.mean - lerp(&a.f_touch_w, &b.f_touch_w),
        ];
        for (q, err) in errs.iter().enumerate() {
            for k in 0..3 {
                sum[q][k] += err[k] * err[k];
            }
        }
        n += 1;
    }
    if n == 0 {
        return None;
    }
    Some((sum.map(|q| q.map(|s| (s / n as f64).sqrt())), n))
}

/// Writes the estimate CSV: one row per estimate (mean and variance per axis), and with
/// simulator truth in the recording its values interpolated to the estimate (`truth_…`).
pub fn write_csv(run: &ReplayRun, path: &Path) -> Result<(), ReplayError> {
    let io = |source| ReplayError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut w = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    let mut header = vec![
        "time_us".to_string(),
        "health".into(),
        "airflow_source".into(),
    ];
    let names = ["v_wind_w", "v_air_b", "f_drag_w", "f_touch_w", "f_ext_w"];
    let axes = |n: &str| -> [String; 3] {
        if n == "v_air_b" {
            [format!("{n}_x"), format!("{n}_y"), format!("{n}_z")]
        } else {
            [format!("{n}_n"), format!("{n}_e"), format!("{n}_d")]
        }
    };
    for n in names {
        header.extend(axes(n));
        header.extend(axes(n).map(|a| format!("{a}_var")));
    }
    // The scalar states beyond the paper (issue 7): mean and σ.
    for n in ["thrust_scale", "wind_falloff"] {
        header.push(n.to_string());
        header.push(format!("{n}_sigma"));
    }
    // Simulator truth (WHISKER_SIM_TRUTH) interpolated to the estimate time; the columns
    // exist only when the recording has truth, and are empty outside its span.
    let truth_names = ["v_wind_w", "v_air_b", "f_drag_w", "f_touch_w"];
    let with_truth = run.truth.len() >= 2;
    if with_truth {
        for n in truth_names {
            header.extend(axes(n).map(|a| format!("truth_{a}")));
        }
    }
    writeln!(w, "{}", header.join(",")).map_err(io)?;
    for r in run.reports() {
        let e = &r.estimate;
        let mut row = vec![
            r.t_us.to_string(),
            r.health.to_string(),
            (r.airflow_source as u8).to_string(),
        ];
        for q in [
            &e.v_wind_w,
            &e.v_air_b,
            &e.f_drag_w,
            &e.f_touch_w,
            &e.f_ext_w,
        ] {
            row.extend(q.mean.iter().map(|x| x.to_string()));
            row.extend(q.cov.diagonal().iter().map(|x| x.to_string()));
        }
        for (m, s) in [e.thrust_scale, e.wind_falloff] {
            row.push(m.to_string());
            row.push(s.to_string());
        }
        if with_truth {
            match truth_around(&run.truth, r.t_us) {
                Some((a, b, wt)) => {
                    let lerp = |x: &Vector3<f64>, y: &Vector3<f64>| x + (y - x) * wt;
                    for v in [
                        lerp(&a.v_wind_w, &b.v_wind_w),
                        lerp(&a.v_air_b, &b.v_air_b),
                        lerp(&a.f_drag_w, &b.f_drag_w),
                        lerp(&a.f_touch_w, &b.f_touch_w),
                    ] {
                        row.extend(v.iter().map(|x| x.to_string()));
                    }
                }
                None => row.extend(std::iter::repeat_n(String::new(), 12)),
            }
        }
        writeln!(w, "{}", row.join(",")).map_err(io)?;
    }
    w.flush().map_err(io)
}

/// Writes the messages the daemon would have published into a `.tlog`.
pub fn write_tlog(run: &ReplayRun, cfg: &Config, path: &Path) -> Result<(), ReplayError> {
    let mut w = TlogWriter::create(
        path,
        WriterOptions {
            overwrite: true,
            max_segment_bytes: None,
            ..WriterOptions::default()
        },
    )?;
    let mut p = Publisher::new();
    let mut seq = 0u8;
    let system_id = u32::from(cfg.daemon.system_id.or(run.own_system_id).unwrap_or(1));
    for o in &run.outputs {
        for m in p.messages(o) {
            let h = MavHeader {
                system_id,
                component_id: cfg.daemon.component_id,
                sequence: seq,
            };
            seq = seq.wrapping_add(1);
            w.write_message(o.t_us(), h, &m)?;
        }
    }
    w.finish()?;
    Ok(())
}

/// Latency from a whisker sample to the first estimate published that uses it, from a
/// recording of a live run: for every whisker sampling cycle (WHISKER_RAW readings sharing
/// a `time_usec`), the record time of the first of the daemon's own AIRFLOW_ESTIMATE
/// whose `time_usec` is at or after the sample time, minus the sample time. Cycles
/// sampled before the first estimate's time (start-up) are left out.
///
/// Sample times: our own readings (whisker source `i2c`) carry the daemon's clock
/// already; a bridge's readings carry the bridge's clock and are mapped to the record
/// timeline by a [`ClockAligner`] per source, as the link's decoder maps them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latency {
    /// Whisker cycles with a later estimate.
    pub n: usize,
    /// Percentiles (nearest rank) and extremes [µs].
    pub p50_us: u64,
    /// 99th percentile [µs].
    pub p99_us: u64,
    /// Smallest [µs].
    pub min_us: u64,
    /// Largest [µs].
    pub max_us: u64,
}

impl Latency {
    /// Percentile `p` in [0, 100] of sorted `v` by nearest rank.
    fn rank(v: &[u64], p: f64) -> u64 {
        let k = ((p / 100.0) * v.len() as f64).ceil() as usize;
        v[k.clamp(1, v.len()) - 1]
    }
}

/// The whisker → estimate latency of a live recording (see [`Latency`]); `None` when it
/// holds no whisker readings or no AIRFLOW_ESTIMATE of component `own_component`.
pub fn whisker_latency(records: &[Record], own_component: u8) -> Option<Latency> {
    let mut aligners: std::collections::HashMap<(u32, u8), ClockAligner> = Default::default();
    let mut samples: Vec<u64> = Vec::new();
    let mut last_cycle: Option<((u32, u8), u64)> = None;
    // (time_usec, record time) of every estimate we published.
    let mut estimates: Vec<(u64, u64)> = Vec::new();
    for r in records {
        let src = (r.header.system_id, r.header.component_id);
        match &r.message {
            MavMessage::WHISKER_RAW(m) => {
                let t = if src.1 == own_component {
                    m.time_usec
                } else {
                    let rx = i64::try_from(r.timestamp_us).unwrap_or(i64::MAX);
                    let a = aligners.entry(src).or_default();
                    a.align(m.time_usec, rx).local_us.max(0) as u64
                };
                // One sample per cycle: the sensors of a cycle share the time.
                if last_cycle != Some((src, m.time_usec)) {
                    samples.push(t);
                    last_cycle = Some((src, m.time_usec));
                }
            }
            MavMessage::AIRFLOW_ESTIMATE(m) if src.1 == own_component => {
                estimates.push((m.time_usec, r.timestamp_us));
            }
            _ => {}
        }
    }
    if samples.is_empty() || estimates.is_empty() {
        return None;
    }
    // The first publication covering time s: the earliest record time among estimates
    // with time_usec >= s (a suffix minimum over estimates sorted by time_usec).
    estimates.sort_unstable();
    let mut first_pub = vec![u64::MAX; estimates.len()];
    let mut m = u64::MAX;
    for i in (0..estimates.len()).rev() {
        m = m.min(estimates[i].1);
        first_pub[i] = m;
    }
    // Samples from before the first estimate (start-up: autopilot not detected yet,
    // filter initializing) wait for the start, not for the pipeline: left out.
    let first_t = estimates[0].0;
    let mut lat: Vec<u64> = samples
        .iter()
        .filter(|&&s| s >= first_t)
        .filter_map(|&s| {
            let i = estimates.partition_point(|e| e.0 < s);
            (i < estimates.len()).then(|| first_pub[i].saturating_sub(s))
        })
        .collect();
    if lat.is_empty() {
        return None;
    }
    lat.sort_unstable();
    Some(Latency {
        n: lat.len(),
        p50_us: Latency::rank(&lat, 50.0),
        p99_us: Latency::rank(&lat, 99.0),
        min_us: lat[0],
        max_us: lat[lat.len() - 1],
    })
}

/// One line about a [`Latency`].
pub fn format_latency(l: &Latency) -> String {
    format!(
        "whisker sample -> published estimate latency over {} cycles: p50 {:.1} ms, p99 {:.1} ms (min {:.1}, max {:.1})\n",
        l.n,
        l.p50_us as f64 * 1e-3,
        l.p99_us as f64 * 1e-3,
        l.min_us as f64 * 1e-3,
        l.max_us as f64 * 1e-3
    )
}

/// Formats an RMSE table.
pub fn format_rmse(table: &[[f64; 3]; 4], n: usize) -> String {
    let mut s = format!("RMSE over {n} airborne estimates with FILTER_OK:\n");
    s.push_str(&format!(
        "{:24}{:>8} {:>8} {:>8}\n",
        "", "x/n", "y/e", "z/d"
    ));
    for (q, row) in QUANTITIES.iter().zip(table) {
        let unit = if q.starts_with('f') { "N  " } else { "m/s" };
        s.push_str(&format!(
            "  {q:<10} [{unit}]      {:8.3} {:8.3} {:8.3}\n",
            row[0], row[1], row[2]
        ));
    }
    s
}

/// Options of `whiskerd replay`.
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// Estimates `.tlog` (default: `<input>.replay.tlog`).
    pub out: Option<PathBuf>,
    /// Estimates CSV (default: the `.tlog` path with `.csv`).
    pub csv: Option<PathBuf>,
    /// RMSE per window of this length [s], besides the whole run.
    pub window_s: Option<f64>,
}

/// The `whiskerd replay` command: replays `files`, writes the outputs, prints a summary.
pub fn command(
    cfg: &Config,
    offsets: &[[f64; 2]],
    files: &[PathBuf],
    opts: &ReplayOptions,
) -> Result<String, ReplayError> {
    let started = std::time::Instant::now();
    let records = read_files(files)?;
    let mut progress = Progress::new("replaying", records.len() as u64, "records");
    let run = run_records_progress(cfg, offsets, &records, &mut progress)?;
    progress.finish();
    let wall = started.elapsed().as_secs_f64();
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| files[0].with_extension("replay.tlog"));
    let csv = opts
        .csv
        .clone()
        .unwrap_or_else(|| out.with_extension("csv"));
    write_tlog(&run, cfg, &out)?;
    write_csv(&run, &csv)?;
    let reps = run.reports();
    let span_s = match (records.first(), records.last()) {
        (Some(a), Some(b)) => (b.timestamp_us.saturating_sub(a.timestamp_us)) as f64 * 1e-6,
        _ => 0.0,
    };
    let mut s = format!(
        "{} records, {} estimates ({} ok) over {:.1} s of flight in {:.2} s ({:.0}x real time)\nwrote {} and {}\n",
        run.records,
        reps.len(),
        reps.iter().filter(|r| r.is_ok()).count(),
        span_s,
        wall,
        if wall > 0.0 { span_s / wall } else { 0.0 },
        out.display(),
        csv.display()
    );
    if let Some(l) = whisker_latency(&records, cfg.daemon.component_id) {
        s.push_str(&format_latency(&l));
    }
    if let Some((t, n)) = rmse(&run, 0, u64::MAX) {
        s.push_str(&format_rmse(&t, n));
        if let (Some(w), Some(first)) = (opts.window_s, run.truth.first()) {
            let step = (w * 1e6) as u64;
            let last = run.truth.last().map_or(first.t_us, |x| x.t_us);
            let mut a = first.t_us;
            while a < last && step > 0 {
                if let Some((t, n)) = rmse(&run, a, a + step) {
                    s.push_str(&format!(
                        "window {:.1}-{:.1} s:\n",
                        (a - first.t_us) as f64 * 1e-6,
                        (a + step - first.t_us) as f64 * 1e-6
                    ));
                    s.push_str(&format_rmse(&t, n));
                }
                a += step;
            }
        }
    } else {
        s.push_str("no truth (WHISKER_SIM_TRUTH) in the recording: no RMSE\n");
    }
    Ok(s)
}

/// The paper's Table I (`tab:rmse_rel_vel`): RMSE of v_air_b per FRD axis [m/s] on a
/// test flight for the model-based filter (whisker model), for the filter fed by the
/// LSTM (`airflow = "lstm"` with `model`), and for the network's output alone.
#[derive(Debug, Clone, PartialEq)]
pub struct Table1 {
    /// Filter with the whisker model: RMSE per axis, estimates.
    pub ukf: ([f64; 3], usize),
    /// Filter with the LSTM: RMSE per axis, estimates.
    pub lstm: ([f64; 3], usize),
    /// The network alone at every complete 50 Hz window: RMSE per axis, windows.
    pub network: ([f64; 3], usize),
    /// Estimates of the LSTM-fed filter whose latest airflow update was the whisker model
    /// (the fallback while the LSTM's inputs are incomplete or its window fills).
    pub lstm_fallbacks: u64,
}

/// The paper's values (m/s): UKF, LSTM.
pub const PAPER_TABLE1: [[f64; 3]; 2] = [[0.44, 0.34, 0.53], [0.38, 0.31, 0.28]];

/// Computes [`Table1`] over the records of a flight with truth (WHISKER_SIM_TRUTH):
/// both filters over every FILTER_OK estimate, the network over every window.
pub fn table1(
    cfg: &Config,
    offsets: &[[f64; 2]],
    records: &[Record],
    model: &Path,
) -> Result<Table1, ReplayError> {
    Ok(table1_runs(cfg, offsets, records, model)?.0)
}

/// [`table1`] and the replays it was computed from: the model-based filter's, the
/// LSTM-fed filter's (for plotting their time series).
pub fn table1_runs(
    cfg: &Config,
    offsets: &[[f64; 2]],
    records: &[Record],
    model: &Path,
) -> Result<(Table1, ReplayRun, ReplayRun), ReplayError> {
    use crate::config::AirflowChoice;
    let mut c_ukf = cfg.clone();
    c_ukf.daemon.airflow = AirflowChoice::WhiskerModel;
    let mut c_lstm = cfg.clone();
    c_lstm.daemon.airflow = AirflowChoice::Lstm;
    c_lstm.daemon.lstm_model = Some(model.to_path_buf());
    let no_truth = || {
        ReplayError::Dataset(Box::new(crate::lstm::dataset::DatasetError::Empty {
            flight: "test flight".into(),
            cycles: 0,
            complete: 0,
        }))
    };
    let ukf_run = run_records(&c_ukf, offsets, records)?;
    let ukf = rmse(&ukf_run, 0, u64::MAX).ok_or_else(no_truth)?;
    let lstm_run = run_records(&c_lstm, offsets, records)?;
    let lstm = rmse(&lstm_run, 0, u64::MAX).ok_or_else(no_truth)?;
    let m = crate::lstm::LstmModel::load(model).map_err(PipelineError::from)?;
    let flight = crate::lstm::dataset::build_flight(cfg, offsets, records, "test")
        .map_err(|e| ReplayError::Dataset(Box::new(e)))?;
    let (mut se, mut n) = ([0.0; 3], 0usize);
    for end in flight.windows(m.seq_len) {
        if let Ok(v) = m.predict(&flight.x[end + 1 - m.seq_len..=end]) {
            let e = v - flight.y[end];
            for k in 0..3 {
                se[k] += e[k] * e[k];
            }
            n += 1;
        }
    }
    let network = (se.map(|s| (s / n.max(1) as f64).sqrt()), n);
    let lstm_fallbacks = lstm_run
        .reports()
        .iter()
        .filter(|r| r.airflow_source != crate::pipeline::AirflowSource::Lstm)
        .count() as u64;
    let t = Table1 {
        ukf: (ukf.0[0], ukf.1),
        lstm: (lstm.0[0], lstm.1),
        network,
        lstm_fallbacks,
    };
    Ok((t, ukf_run, lstm_run))
}

/// Formats [`Table1`] beside the paper's values.
pub fn format_table1(t: &Table1, flight: &str) -> String {
    let row = |name: &str, r: &[f64; 3], what: String| {
        format!(
            "  {name:<10} {:6.2} {:6.2} {:6.2}   {what}\n",
            r[0], r[1], r[2]
        )
    };
    let mut s = format!(
        "Table I: RMSE of v_air_b per body axis [m/s], {flight}\n  {:<10} {:>6} {:>6} {:>6}\n",
        "", "x", "y", "z"
    );
    s.push_str(&row(
        "UKF",
        &t.ukf.0,
        format!("filter, whisker model ({} estimates)", t.ukf.1),
    ));
    s.push_str(&row(
        "LSTM",
        &t.lstm.0,
        format!(
            "filter, airflow = lstm ({} estimates, {} on the whisker-model fallback)",
            t.lstm.1, t.lstm_fallbacks
        ),
    ));
    s.push_str(&row(
        "LSTM net",
        &t.network.0,
        format!("network alone ({} windows of 50 Hz samples)", t.network.1),
    ));
    s.push_str(&row(
        "paper UKF",
        &PAPER_TABLE1[0],
        "hardware flight, tab:rmse_rel_vel".into(),
    ));
    s.push_str(&row(
        "paper LSTM",
        &PAPER_TABLE1[1],
        "hardware flight, tab:rmse_rel_vel".into(),
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink_core::MavlinkVersion;

    fn rec(ts: u64, comp: u8, message: MavMessage) -> Record {
        Record {
            timestamp_us: ts,
            version: MavlinkVersion::V2,
            header: MavHeader {
                system_id: 1,
                component_id: comp,
                sequence: 0,
            },
            message,
            frame: Vec::new(),
        }
    }

    #[test]
    fn whisker_latency_pairs_each_cycle_with_the_first_estimate_covering_it() {
        let t0 = 1_000_000_000u64;
        let mut v = Vec::new();
        // Estimates every 100 ms from t0 + 100 ms, published 25 ms after their time.
        let est: Vec<u64> = (1..=10).map(|m| t0 + m * 100_000).collect();
        // Whisker cycles every 20 ms from t0 + 3 ms, four sensors each (one cycle each).
        let cycles: Vec<u64> = (0..50).map(|k| t0 + 3_000 + k * 20_000).collect();
        let mut events: Vec<(u64, u8, MavMessage)> = Vec::new();
        for &s in &cycles {
            for id in 0..4 {
                let m = d::WHISKER_RAW_DATA {
                    time_usec: s,
                    sensor_id: id,
                    ..Default::default()
                };
                events.push((s + 500, 191, MavMessage::WHISKER_RAW(m)));
            }
        }
        for &t in &est {
            let m = d::AIRFLOW_ESTIMATE_DATA {
                time_usec: t,
                ..Default::default()
            };
            events.push((t + 25_000, 191, MavMessage::AIRFLOW_ESTIMATE(m.clone())));
            // Another component's estimate is not ours.
            events.push((t + 1, 42, MavMessage::AIRFLOW_ESTIMATE(m)));
        }
        events.sort_by_key(|e| e.0);
        for (ts, comp, m) in events {
            v.push(rec(ts, comp, m));
        }
        let l = whisker_latency(&v, 191).unwrap();
        // By hand: cycles from the first estimate's time (t0 + 100 ms) to the last one's.
        let mut expect: Vec<u64> = cycles
            .iter()
            .filter(|&&s| s >= est[0] && s <= est[9])
            .map(|&s| {
                let t = est.iter().find(|&&t| t >= s).unwrap();
                t + 25_000 - s
            })
            .collect();
        expect.sort_unstable();
        assert_eq!(l.n, expect.len());
        assert_eq!(l.n, 45);
        assert_eq!(l.min_us, 25_000 + 17_000);
        assert_eq!(l.max_us, 25_000 + 97_000);
        assert_eq!(l.p50_us, expect[22]);
        assert_eq!(l.p99_us, expect[44]);
        // Nothing to pair: no result.
        assert_eq!(whisker_latency(&v[..3], 191), None);
        assert_eq!(whisker_latency(&v, 7), None);
    }
}
