//! `whiskerd run`: the live daemon.
//!
//! ```text
//! autopilot link ──Received(frame)──┐
//! whisker sampler ─WHISKER_RAW──────┼─► stamp (UNIX µs) ─► .tlog ─► Frontend ─► Pipeline
//! own HEARTBEAT ───Sent(frame)──────┘                                             │
//!          autopilot link + extra outputs ◄── Publisher ◄── outputs ◄─────────────┘
//! ```
//!
//! Everything the pipeline sees is first written to the recording with the very stamp the
//! pipeline is given, in the order it is given, so `whiskerd replay` of the recording feeds
//! the pipeline the same `(arrival, input)` sequence and reproduces every AIRFLOW_ESTIMATE
//! bit for bit. The arrival timeline also advances, without an input, at each HEARTBEAT the
//! daemon sends (recorded as a sent frame), never on an unrecorded timer.
//!
//! Stamps never decrease in recording order (as in the `.tlog`s QGroundControl and
//! MAVProxy write): the link task stamps frames when it reads them and the sampler's
//! cycles are stamped when the loop takes them, so a frame handed over after a later
//! stamped cycle gets that cycle's stamp (a few µs later than its own).
//!
//! Time: the daemon clock ([`DaemonClock`]) is a monotonic `Instant` epoch plus the UNIX
//! time read once at that epoch; every stamp is `epoch_unix_us + (now − epoch)`, so stamps
//! never step back when NTP adjusts the wall clock.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use mavlink_core::MavHeader;
use tokio::sync::mpsc;

use crate::config::{Config, WhiskerSource};
use crate::daemon::notify::Notifier;
use crate::dialect::{self as d, MavMessage};
use crate::link::signing::{KeyError, SigningKey, SigningSetup};
use crate::link::streams::StreamRates;
use crate::link::{self, Endpoint, LinkConfig, LinkEvent, LinkHandle, LinkRole, SourceId};
use crate::pipeline::frontend::{decoder_config, FramePipeline, FrontendCounters};
use crate::pipeline::publish::Publisher;
use crate::pipeline::{Output, PipelineCounters, PipelineError, Report};
use crate::record::{RecordError, TlogWriter, WriterOptions};
use crate::sensor::message::whisker_raw;
use crate::sensor::sampler::{SamplerHandle, SystemTimebase, WhiskerEvent};

/// Why the daemon cannot start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// A connection string does not parse.
    #[error("{key}")]
    Endpoint {
        /// Configuration key.
        key: String,
        /// The parse error.
        source: link::EndpointError,
    },
    /// The pipeline cannot be built for this configuration.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    /// The recording cannot be written.
    #[error("recording")]
    Record(#[from] RecordError),
    /// A thread could not be started.
    #[error("cannot start a thread: {0}")]
    Thread(std::io::Error),
    /// The whisker source `i2c` needs a sampler and none was given.
    #[error("whisker source is `i2c` but no sampler is running")]
    NoSampler,
    /// The MAVLink signing key cannot be used.
    #[error("daemon.signing.key_file")]
    SigningKey(#[from] KeyError),
}

/// The daemon's clock: monotonic, expressed as UNIX µs.
#[derive(Debug, Clone, Copy)]
pub struct DaemonClock {
    epoch: Instant,
    epoch_unix_us: u64,
}

impl DaemonClock {
    /// Epoch = now.
    pub fn new() -> Self {
        Self {
            epoch: Instant::now(),
            epoch_unix_us: crate::record::now_us(),
        }
    }
    /// The monotonic epoch.
    pub fn epoch(&self) -> Instant {
        self.epoch
    }
    /// UNIX time of the epoch [µs].
    pub fn epoch_unix_us(&self) -> u64 {
        self.epoch_unix_us
    }
    /// Now [UNIX µs].
    pub fn now_us(&self) -> u64 {
        self.at(self.epoch.elapsed())
    }
    /// The time `since` after the epoch [UNIX µs].
    pub fn at(&self, since: Duration) -> u64 {
        self.epoch_unix_us
            .saturating_add(u64::try_from(since.as_micros()).unwrap_or(u64::MAX))
    }
    /// A link-clock time (µs since the epoch, possibly negative) [UNIX µs].
    pub fn at_link_us(&self, t_us: i64) -> u64 {
        (self.epoch_unix_us as i64).saturating_add(t_us).max(0) as u64
    }
    /// A sampler timebase on this clock's epoch (whisker sample times line up with it).
    pub fn timebase(&self) -> SystemTimebase {
        SystemTimebase::with_epoch(self.epoch)
    }
}

impl Default for DaemonClock {
    fn default() -> Self {
        Self::new()
    }
}

/// What the daemon is started with besides its configuration.
pub struct RunContext {
    /// The configuration file (recording directory and offsets are relative to it).
    pub config_path: Option<PathBuf>,
    /// The clock (the sampler, if any, must use [`DaemonClock::timebase`]).
    pub clock: DaemonClock,
    /// The running whisker sampler (whisker source `i2c`).
    pub sampler: Option<SamplerHandle>,
    /// Calibrated whisker offsets, one per `[[whiskers]]` (empty: none).
    pub offsets: Vec<[f64; 2]>,
    /// Receives every estimate (tests, the status display); `None`: not tapped.
    pub estimates: Option<mpsc::UnboundedSender<Report>>,
    /// Service notification.
    pub notifier: Notifier,
    /// Log a one-line status (estimate beside truth when the link carries it) this often.
    pub status_period: Option<Duration>,
}

impl RunContext {
    /// A context with a fresh clock and nothing attached.
    pub fn new(config_path: Option<PathBuf>) -> Self {
        Self {
            config_path,
            clock: DaemonClock::new(),
            sampler: None,
            offsets: Vec::new(),
            estimates: None,
            notifier: Notifier::disabled(),
            status_period: Some(Duration::from_secs(1)),
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    /// Frontend counters.
    pub frontend: FrontendCounters,
    /// Pipeline counters.
    pub pipeline: PipelineCounters,
    /// Autopilot link counters.
    pub link: link::CounterSnapshot,
    /// Counters of each output link, in the order of `outputs`.
    pub outputs: Vec<link::CounterSnapshot>,
    /// Messages published (to all outputs).
    pub published: u64,
    /// Whisker cycles received from the sampler.
    pub whisker_cycles: u64,
    /// Recording segments written.
    pub recording: Vec<PathBuf>,
    /// Records written.
    pub records: u64,
}

fn parse_endpoint(key: &str, s: &str) -> Result<Endpoint, DaemonError> {
    s.parse().map_err(|source| DaemonError::Endpoint {
        key: key.to_string(),
        source,
    })
}

/// The signing of the link on `endpoint` (link id `link_id`), if `[daemon.signing]` is
/// configured; `key` is its key, loaded once.
fn signing_setup(
    cfg: &Config,
    key: Option<&SigningKey>,
    endpoint: &str,
    link_id: u8,
) -> Option<SigningSetup> {
    key.map(|key| SigningSetup {
        key: key.clone(),
        link_id,
        signed_only: cfg.daemon.signed_only(endpoint),
    })
}

/// The signing key of `[daemon.signing]`, if configured.
pub fn signing_key(cfg: &Config) -> Result<Option<SigningKey>, DaemonError> {
    match &cfg.daemon.signing {
        Some(s) => Ok(Some(SigningKey::load(&s.key_file)?)),
        None => Ok(None),
    }
}

/// The autopilot link's configuration for `cfg` (signing link id 0; the outputs take
/// 1, 2, … in their order).
pub fn autopilot_link_config(
    cfg: &Config,
    clock: &DaemonClock,
    key: Option<&SigningKey>,
) -> Result<LinkConfig, DaemonError> {
    let dc = &cfg.daemon;
    let mut lc = LinkConfig::autopilot(parse_endpoint("daemon.autopilot", &dc.autopilot)?);
    let mut extra_sources = Vec::new();
    if dc.whisker_source == WhiskerSource::Mavlink {
        extra_sources.push(SourceId {
            system_id: None,
            component_id: dc.whisker_bridge_component,
        });
    }
    lc.role = LinkRole::Autopilot {
        system_id: dc.autopilot_system_id,
        component_id: dc.autopilot_component_id,
        extra_sources,
        request_streams: dc.request_streams,
        rates: StreamRates {
            odometry_hz: dc.odometry_rate_hz,
            imu_hz: dc.imu_rate_hz,
            motors_hz: dc.motors_rate_hz,
        },
    };
    if let Some(id) = dc.system_id {
        lc.identity = link::SharedIdentity::fixed(id);
    }
    lc.component_id = dc.component_id;
    lc.decoder = decoder_config(cfg);
    lc.forward_frames = true;
    lc.signing = signing_setup(cfg, key, &dc.autopilot, 0);
    lc.epoch = tokio::time::Instant::from_std(clock.epoch());
    Ok(lc)
}

/// Opens the recording `whiskerd-<UTC time>.tlog` in the configured directory, if any.
fn open_recording(cfg: &Config, ctx: &RunContext) -> Result<Option<TlogWriter>, DaemonError> {
    let dir = match &ctx.config_path {
        Some(p) => cfg.daemon.record_dir_for(p),
        None => cfg.daemon.record_dir.clone(),
    };
    let Some(dir) = dir else { return Ok(None) };
    std::fs::create_dir_all(&dir).map_err(|e| {
        DaemonError::Record(RecordError::Io {
            path: dir.clone(),
            source: e,
        })
    })?;
    let path = dir.join(format!(
        "whiskerd-{}.tlog",
        utc_stamp(ctx.clock.epoch_unix_us() / 1_000_000)
    ));
    let opts = WriterOptions {
        max_segment_bytes: Some((cfg.daemon.record_max_mb * 1e6) as u64),
        ..WriterOptions::default()
    };
    let w = TlogWriter::create(&path, opts)?;
    tracing::info!(path = %path.display(), "recording");
    Ok(Some(w))
}

/// `YYYYmmdd-HHMMSS` (UTC) of UNIX seconds `s`.
pub fn utc_stamp(s: u64) -> String {
    let days = (s / 86_400) as i64;
    let rem = s % 86_400;
    // Civil date from days since 1970-01-01 (proleptic Gregorian calendar).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}{month:02}{day:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

/// Silence after which the daemon advances its arrival timeline by itself
/// ([`Core::advance_if_silent`]): with the 0.5 s input timeouts, stale health is published
/// within about 0.9 s of the inputs stopping.
const SILENCE_ADVANCE: Duration = Duration::from_millis(200);

/// The running state of the loop.
struct Core {
    feed: FramePipeline,
    publisher: Publisher,
    recorder: Option<TlogWriter>,
    record_failed: bool,
    fanout: link::OutputFanout,
    estimates: Option<mpsc::UnboundedSender<Report>>,
    own_seq: u8,
    own_component: u8,
    published: u64,
    whisker_cycles: u64,
    last_report: Option<Report>,
    last_truth: Option<d::WHISKER_SIM_TRUTH_DATA>,
    last_stamp: u64,
    status_text: link::outputs::StatusTextBuilder,
}

impl Core {
    /// `ts`, or the last stamp handed out if that is later (stamps never decrease).
    fn stamp(&mut self, ts: u64) -> u64 {
        self.last_stamp = self.last_stamp.max(ts);
        self.last_stamp
    }

    fn record_raw(&mut self, ts: u64, raw: &[u8]) {
        if let Some(w) = self.recorder.as_mut() {
            if let Err(e) = w.write_raw(ts, raw) {
                self.recording_failed(e);
            }
        }
    }

    fn recording_failed(&mut self, e: RecordError) {
        if !self.record_failed {
            tracing::error!(error = %crate::cli::chain(&e), "recording failed: the daemon goes on without it");
        }
        self.record_failed = true;
        self.recorder = None;
    }

    /// One frame, stamped `ts`: recorded, then decoded into pipeline inputs.
    fn frame(&mut self, ts: u64, header: &MavHeader, msg: &MavMessage) {
        if let MavMessage::WHISKER_SIM_TRUTH(t) = msg {
            self.last_truth = Some(t.clone());
        }
        let sys = u8::try_from(header.system_id).unwrap_or(u8::MAX);
        self.feed.frame(ts, sys, header.component_id, msg);
        self.publish();
    }

    /// A whisker sampling cycle: one WHISKER_RAW per sensor from our own component.
    fn whisker_cycle(&mut self, clock: &DaemonClock, system_id: u8, ev: &WhiskerEvent) {
        self.whisker_cycles += 1;
        let ts = self.stamp(clock.now_us());
        let t_sample = clock.at(ev.t_mid);
        for s in &ev.sensors {
            let msg = MavMessage::WHISKER_RAW(whisker_raw(s, t_sample));
            let header = MavHeader {
                system_id: u32::from(system_id),
                component_id: self.own_component,
                sequence: self.own_seq,
            };
            self.own_seq = self.own_seq.wrapping_add(1);
            if let Some(w) = self.recorder.as_mut() {
                if let Err(e) = w.write_message(ts, header, &msg) {
                    self.recording_failed(e);
                }
            }
            self.frame(ts, &header, &msg);
        }
    }

    /// A frame the autopilot link received or sent: recorded; received ones are decoded
    /// into pipeline inputs, our own HEARTBEATs advance the arrival timeline.
    fn link_frame(&mut self, clock: &DaemonClock, ev: LinkEvent) {
        match ev {
            LinkEvent::Received(rec) => {
                let ts = self.stamp(clock.at_link_us(rec.t_us));
                self.record_raw(ts, &rec.raw);
                self.frame(ts, &rec.header, &rec.msg);
            }
            LinkEvent::Sent(rec) => {
                let ts = self.stamp(clock.at_link_us(rec.t_us));
                self.record_raw(ts, &rec.raw);
                if matches!(rec.msg, MavMessage::HEARTBEAT(_)) {
                    self.advance(ts);
                }
            }
            _ => {}
        }
    }

    fn advance(&mut self, ts: u64) {
        self.feed.advance(ts);
        self.publish();
    }

    /// While no input has moved the arrival timeline for [`SILENCE_ADVANCE`], it is
    /// advanced to now (the stale health goes out on the wall clock), recorded as a
    /// WHISKERD_TIMELINE marker of our own so that a replay advances at the same stamp.
    fn advance_if_silent(&mut self, clock: &DaemonClock, system_id: u8) {
        let now = clock.now_us();
        let moved = self.feed.pipeline().watermark_us();
        if now.saturating_sub(moved) < SILENCE_ADVANCE.as_micros() as u64 {
            return;
        }
        let ts = self.stamp(now);
        let header = MavHeader {
            system_id: u32::from(system_id),
            component_id: self.own_component,
            sequence: self.own_seq,
        };
        self.own_seq = self.own_seq.wrapping_add(1);
        let msg = MavMessage::WHISKERD_TIMELINE(d::WHISKERD_TIMELINE_DATA { time_usec: ts });
        if let Some(w) = self.recorder.as_mut() {
            if let Err(e) = w.write_message(ts, header, &msg) {
                self.recording_failed(e);
            }
        }
        self.advance(ts);
    }

    fn publish(&mut self) {
        let outputs: Vec<Output> = self.feed.drain_outputs().collect();
        for o in &outputs {
            if let Output::Estimate(r) = o {
                self.last_report = Some(*r);
                if let Some(tx) = &self.estimates {
                    let _ = tx.send(*r);
                }
            }
            match o {
                Output::Contact {
                    active, f_touch_w, ..
                } => tracing::warn!(
                    active,
                    f_touch_n = f_touch_w.x,
                    f_touch_e = f_touch_w.y,
                    f_touch_d = f_touch_w.z,
                    "contact"
                ),
                Output::Health { old, new, .. } => tracing::info!(
                    old = %crate::pipeline::health::describe(*old),
                    new = %crate::pipeline::health::describe(*new),
                    "health changed"
                ),
                Output::Estimate(_) => {}
            }
            for m in self.publisher.messages(o) {
                self.published += self.fanout.send(&m) as u64;
            }
        }
    }

    /// The start-up check of the vehicle configuration against the autopilot's own
    /// parameters: a warning per disagreement and one STATUSTEXT naming them.
    fn check_against_autopilot(&mut self, cfg: &Config, p: &link::AutopilotParams) {
        use crate::airframe::{check, Airframe, AirframeError};
        let af = match Airframe::from_params(p) {
            Ok(af) => af,
            // The link has said so already.
            Err(AirframeError::NoAnswer) => return,
            Err(e) => {
                tracing::warn!(error = %e, "vehicle configuration not checked against the autopilot");
                return;
            }
        };
        for n in &af.notes {
            tracing::info!(note = %n, "autopilot parameters");
        }
        let findings = check(cfg, &af);
        if findings.is_empty() {
            tracing::info!(frame = %af.frame, "vehicle configuration matches the autopilot's parameters");
            return;
        }
        for f in &findings {
            tracing::warn!("vehicle configuration disagrees with the autopilot: {f}");
        }
        let mut text = format!("whiskerd config {}", findings[0]);
        if findings.len() > 1 {
            text.push_str(&format!(
                " (+{} more config mismatches, see log)",
                findings.len() - 1
            ));
        }
        for m in self
            .status_text
            .build(d::MavSeverity::MAV_SEVERITY_WARNING, &text)
        {
            self.published += self.fanout.send(&m) as u64;
        }
    }

    fn status_line(&self) {
        let Some(r) = &self.last_report else {
            tracing::info!("no estimate yet");
            return;
        };
        let e = &r.estimate;
        let v3 = |v: &nalgebra::Vector3<f64>| format!("[{:6.2} {:6.2} {:6.2}]", v.x, v.y, v.z);
        let truth = self.last_truth.as_ref().map(|t| {
            format!(
                " | truth wind {} touch {}",
                v3(&nalgebra::Vector3::new(
                    f64::from(t.wind_n),
                    f64::from(t.wind_e),
                    f64::from(t.wind_d)
                )),
                v3(&nalgebra::Vector3::new(
                    f64::from(t.f_touch_n),
                    f64::from(t.f_touch_e),
                    f64::from(t.f_touch_d)
                ))
            )
        });
        tracing::info!(
            "wind {} m/s  drag {} N  touch {} N  [{}]{}",
            v3(&e.v_wind_w.mean),
            v3(&e.f_drag_w.mean),
            v3(&e.f_touch_w.mean),
            crate::pipeline::health::describe(r.health),
            truth.unwrap_or_default()
        );
    }
}

/// Runs the daemon until `shutdown` completes (or the autopilot link task ends).
///
/// Must be called inside a tokio runtime with the time and I/O drivers enabled.
pub async fn run(
    cfg: Config,
    mut ctx: RunContext,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<RunSummary, DaemonError> {
    let dc = cfg.daemon.clone();
    if dc.whisker_source == WhiskerSource::I2c && ctx.sampler.is_none() {
        return Err(DaemonError::NoSampler);
    }
    let clock = ctx.clock;
    let pipeline = crate::pipeline::pipeline_for(&cfg, &ctx.offsets)?;
    if dc.whisker_source == WhiskerSource::None {
        if dc.assume_no_touch {
            tracing::warn!(
                "no whiskers: assuming no interaction force, horizontal wind from the drag \
                 model alone, vertical wind held"
            );
        } else {
            tracing::warn!("no whiskers: wind and interaction force are not separable");
        }
    }
    let recorder = open_recording(&cfg, &ctx)?;
    // Outputs need parsed endpoints before anything starts.
    let mut output_cfgs = Vec::new();
    for (i, s) in dc.outputs.iter().enumerate() {
        output_cfgs.push(parse_endpoint(&format!("daemon.outputs[{i}]"), s)?);
    }
    let key = signing_key(&cfg)?;
    let ap_cfg = autopilot_link_config(&cfg, &clock, key.as_ref())?;
    let mut ap: LinkHandle = link::spawn(ap_cfg);
    let identity = ap.identity();
    let mut fanout = link::OutputFanout::new();
    fanout.add(ap.sender());
    let mut outputs = Vec::new();
    for (i, ep) in output_cfgs.into_iter().enumerate() {
        let mut lc = LinkConfig::output(ep, identity.clone());
        lc.component_id = dc.component_id;
        lc.signing = signing_setup(&cfg, key.as_ref(), &dc.outputs[i], (i + 1).min(255) as u8);
        lc.epoch = tokio::time::Instant::from_std(clock.epoch());
        let h = link::spawn(lc);
        fanout.add(h.sender());
        outputs.push(h);
    }

    // The sampler thread → the async loop. The bridge thread owns the sampler and stops it
    // when the loop drops its receiver.
    let (wh_tx, mut wh_rx) = mpsc::channel::<WhiskerEvent>(64);
    let have_sampler = ctx.sampler.is_some();
    let moving = ctx.sampler.as_ref().map(|s| s.moving.clone());
    let bridge = match ctx.sampler.take() {
        Some(handle) => Some(
            std::thread::Builder::new()
                .name("whisker-bridge".into())
                .spawn(move || bridge_sampler(handle, wh_tx))
                .map_err(DaemonError::Thread)?,
        ),
        None => None,
    };
    let mut sampler_running = have_sampler;

    let mut core = Core {
        feed: FramePipeline::new(&cfg, pipeline),
        publisher: Publisher::new(),
        recorder,
        record_failed: false,
        fanout,
        estimates: ctx.estimates.take(),
        own_seq: 0,
        own_component: dc.component_id,
        published: 0,
        whisker_cycles: 0,
        last_report: None,
        last_truth: None,
        last_stamp: 0,
        status_text: link::outputs::StatusTextBuilder::new(),
    };

    let _ = ctx.notifier.ready("estimating");
    let mut housekeeping = tokio::time::interval(Duration::from_millis(250));
    housekeeping.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let watchdog = ctx.notifier.watchdog_interval();
    let mut last_watchdog = Instant::now();
    let mut last_status = Instant::now();
    let mut clock_warn = crate::log_limit::RateLimit::new(5_000_000);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => {
                tracing::info!("shutting down");
                break;
            }
            ev = ap.events.recv() => {
                let Some(ev) = ev else {
                    tracing::error!("autopilot link ended");
                    break;
                };
                match ev {
                    LinkEvent::Received(_) | LinkEvent::Sent(_) => core.link_frame(&clock, ev),
                    LinkEvent::AutopilotDetected(info) => tracing::info!(
                        system = info.system_id,
                        component = info.component_id,
                        kind = ?info.kind,
                        "autopilot detected"
                    ),
                    LinkEvent::ClockReset { component_id, why } => {
                        if let Some(suppressed) = clock_warn.allow(clock.now_us()) {
                            tracing::warn!(
                                component = component_id,
                                why = ?why,
                                suppressed,
                                "remote clock reset (reboot?): time alignment restarted"
                            );
                        }
                    }
                    LinkEvent::Params(p) => core.check_against_autopilot(&cfg, &p),
                    LinkEvent::Connected => tracing::info!("autopilot link connected"),
                    LinkEvent::Disconnected => tracing::warn!("autopilot link lost: re-opening"),
                    // Inputs are decoded from the frames (so that replay sees the same).
                    LinkEvent::Input(_) => {}
                }
            }
            ev = wh_rx.recv(), if sampler_running => {
                match ev {
                    Some(ev) => {
                        let sys = identity.get().unwrap_or(0);
                        core.whisker_cycle(&clock, sys, &ev);
                    }
                    None => {
                        tracing::error!("whisker sampler stopped");
                        sampler_running = false;
                    }
                }
            }
            _ = housekeeping.tick() => {
                core.advance_if_silent(&clock, identity.get().unwrap_or(0));
                if let Some(w) = core.recorder.as_mut() {
                    if let Err(e) = w.flush_if_due() {
                        core.recording_failed(e);
                    }
                }
                if let (Some(m), Some(r)) = (&moving, &core.last_report) {
                    m.store(r.estimate.v_w.norm() > 0.5, Ordering::Relaxed);
                }
                if let Some(p) = watchdog {
                    if last_watchdog.elapsed() >= p {
                        let _ = ctx.notifier.watchdog();
                        last_watchdog = Instant::now();
                    }
                }
                if let Some(p) = ctx.status_period {
                    if last_status.elapsed() >= p {
                        core.status_line();
                        last_status = Instant::now();
                    }
                }
            }
        }
    }
    let _ = ctx.notifier.stopping();
    // Nothing the links and the sampler handed over is lost: the frames still queued are
    // recorded and fed as usual (their outputs have nowhere to go any more).
    let ap_counters = ap.counters_ref();
    let rest = ap.shutdown_and_drain().await;
    let mut output_counters = Vec::new();
    for o in outputs {
        output_counters.push(o.counters());
        o.shutdown().await;
    }
    core.fanout = link::OutputFanout::new();
    for ev in rest {
        core.link_frame(&clock, ev);
    }
    if sampler_running {
        while let Ok(ev) = wh_rx.try_recv() {
            let sys = identity.get().unwrap_or(0);
            core.whisker_cycle(&clock, sys, &ev);
        }
    }
    let link_counters = ap_counters.snapshot();
    drop(wh_rx);
    if let Some(t) = bridge {
        match tokio::task::spawn_blocking(move || t.join()).await {
            Ok(Ok(stats)) => tracing::info!(stats = ?stats, "whisker sampler stopped"),
            _ => tracing::error!("whisker sampler thread panicked"),
        }
    }
    let mut summary = RunSummary {
        frontend: *core.feed.frontend().counters(),
        pipeline: *core.feed.pipeline().counters(),
        link: link_counters,
        outputs: output_counters,
        published: core.published,
        whisker_cycles: core.whisker_cycles,
        ..RunSummary::default()
    };
    if let Some(w) = core.recorder.take() {
        let s = w.finish()?;
        summary.records = s.records;
        summary.recording = s.segments;
    }
    tracing::info!(summary = ?summary, "stopped");
    Ok(summary)
}

/// Forwards sampler events into the loop until either side ends; then stops the sampler.
fn bridge_sampler(
    handle: SamplerHandle,
    tx: mpsc::Sender<WhiskerEvent>,
) -> Option<crate::sensor::sampler::SamplerStats> {
    use std::sync::mpsc::RecvTimeoutError;
    loop {
        match handle.events.recv_timeout(Duration::from_millis(100)) {
            Ok(ev) => {
                if tx.blocking_send(ev).is_err() {
                    break;
                }
            }
            Err(RecvTimeoutError::Timeout) => {
                if tx.is_closed() {
                    break;
                }
            }
            Err(RecvTimeoutError::Disconnected) => break,
        }
    }
    handle.stop()
}
