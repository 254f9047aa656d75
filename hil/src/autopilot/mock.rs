//! [`MockAutopilot`]: the core, the world and the sockets in a thread, in real time.
//!
//! The thread steps the [`World`] to keep simulation time equal to the elapsed wall
//! time (times `speed`), feeds every step to the [`AutopilotCore`], sends the messages
//! due at each step, runs the optional whisker bridge, and hands every received message
//! to the core (after recording it). It stops when the scenario ends (the vehicle
//! landed, or `sim.max_duration`) or on [`MockAutopilot::stop`].

use std::collections::{BTreeSet, HashMap};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::truth::TruthVehicle;
use mavlink::{MavHeader, Message};
use nalgebra::Vector3;
use whiskerd::dialect::{MavMessage, MavSeverity, WHISKER_RAW_ID};

use super::bridge::{
    BridgeCounters, BridgeError, WhiskerBridge, BRIDGE_COMPONENT_ID, BRIDGE_RATE_HZ,
};
use super::core::{AutopilotCore, AutopilotOptions, CoreCounters};
use super::params::ParamTable;
use super::profile::Profile;
use super::transport::{Endpoint, Incoming, Transport};
use super::world::World;
use crate::i2c::EmulatedBus;
use crate::scenario::Scenario;
use crate::sim::Truth;
use crate::touch::{StepTouch, TouchSpec};
use crate::wind::{ConstantWind, WindSource};

/// How a mock autopilot is set up.
#[derive(Debug, Clone)]
pub struct MockConfig {
    /// Where it talks.
    pub endpoint: Endpoint,
    /// What it imitates.
    pub profile: Profile,
    /// Identity, truth, clock options.
    pub options: AutopilotOptions,
    /// Run the whisker bridge (WHISKER_RAW from the world's chips, component 158).
    pub bridge: bool,
    /// Bridge rate [Hz].
    pub bridge_rate_hz: f64,
    /// Simulation seconds per wall second (1 = real time).
    pub speed: f64,
    /// Rate at which the world's truth is kept for [`MockAutopilot::truth_log`] [Hz].
    pub truth_log_hz: f64,
}

impl MockConfig {
    /// Real time, default options, no bridge.
    pub fn new(endpoint: Endpoint, profile: Profile) -> Self {
        MockConfig {
            endpoint,
            profile,
            options: AutopilotOptions::default(),
            bridge: false,
            bridge_rate_hz: BRIDGE_RATE_HZ,
            speed: 1.0,
            truth_log_hz: 200.0,
        }
    }
}

/// Why the mock could not start.
#[derive(Debug, thiserror::Error)]
pub enum MockError {
    /// The endpoint could not be opened.
    #[error("endpoint {endpoint}")]
    Io {
        /// The endpoint.
        endpoint: String,
        /// The error.
        source: std::io::Error,
    },
    /// The bridge could not start.
    #[error(transparent)]
    Bridge(#[from] BridgeError),
    /// Bad settings.
    #[error("mock autopilot: {0}")]
    Config(String),
    /// The scenario could not be loaded or the world not built.
    #[error("mock autopilot world: {0}")]
    World(String),
    /// The mock is no longer running (the scenario ended or it was stopped).
    #[error("mock autopilot is not running")]
    NotRunning,
    /// A control was refused (e.g. an invalid wind or touch).
    #[error("mock autopilot control refused: {0}")]
    Refused(String),
}

/// One STATUSTEXT the mock received, reassembled from its chunks.
#[derive(Debug, Clone, PartialEq)]
pub struct ReceivedText {
    /// Simulation time when its last chunk was handled [s].
    pub t: f64,
    /// Wall time when its last chunk was read.
    pub at: Instant,
    /// Sender system id.
    pub system_id: u8,
    /// Sender component id.
    pub component_id: u8,
    /// Severity.
    pub severity: MavSeverity,
    /// The text (bytes up to the first NUL, as UTF-8, lossy).
    pub text: String,
}

/// Reassembles the STATUSTEXTs among `received`: a message with `id` 0 stands alone;
/// chunks with the same sender and non-zero `id` are joined in `chunk_seq` order, the
/// text complete once the chunks 0..=k are all there and chunk k holds a NUL (in any
/// arrival order). Texts still incomplete at the end are returned with what arrived.
/// Implemented here from the MAVLink definition, independently of the daemon's builder.
pub fn statustexts(received: &[Received]) -> Vec<ReceivedText> {
    type Chunks = std::collections::BTreeMap<u8, (Vec<u8>, bool)>;
    let mut out = Vec::new();
    let mut open: HashMap<(u8, u8, u16), (Chunks, ReceivedText)> = HashMap::new();
    let join = |chunks: &Chunks| -> String {
        let all: Vec<u8> = chunks.values().flat_map(|c| c.0.iter().copied()).collect();
        String::from_utf8_lossy(&all).into_owned()
    };
    for r in received {
        let MavMessage::STATUSTEXT(st) = &r.message else {
            continue;
        };
        let raw = &st.text[..];
        let (bytes, ended) = match raw.iter().position(|&b| b == 0) {
            Some(n) => (raw[..n].to_vec(), true),
            None => (raw.to_vec(), false),
        };
        let meta = ReceivedText {
            t: r.t,
            at: r.at,
            system_id: r.header.system_id as u8,
            component_id: r.header.component_id,
            severity: st.severity,
            text: String::new(),
        };
        if st.id == 0 {
            out.push(ReceivedText {
                text: String::from_utf8_lossy(&bytes).into_owned(),
                ..meta
            });
            continue;
        }
        let key = (meta.system_id, meta.component_id, st.id);
        let e = open
            .entry(key)
            .or_insert_with(|| (Chunks::new(), meta.clone()));
        e.0.insert(st.chunk_seq, (bytes, ended));
        e.1.t = meta.t;
        e.1.at = meta.at;
        let complete =
            e.0.iter()
                .find(|(_, c)| c.1)
                .is_some_and(|(&k, _)| (0..=k).all(|i| e.0.contains_key(&i)));
        if complete {
            let (mut chunks, mut m) = open.remove(&key).expect("present");
            let end = *chunks.iter().find(|(_, c)| c.1).expect("terminated").0;
            chunks.retain(|&k, _| k <= end);
            m.text = join(&chunks);
            out.push(m);
        }
    }
    for (chunks, mut m) in open.into_values() {
        m.text = join(&chunks);
        out.push(m);
    }
    out.sort_by(|a, b| a.t.total_cmp(&b.t));
    out
}

/// A change applied to a running mock, between two simulation steps.
#[derive(Debug, Clone)]
enum Control {
    Mute(u32),
    Unmute(u32),
    ForgetIntervals,
    LinkDown(bool),
    Touch(TouchSpec),
    TouchNow {
        force_w: Vector3<f64>,
        hold_s: Option<f64>,
    },
    Wind(WindSource),
    WindNow(Vector3<f64>),
}

/// What the runner answers to a control: the simulation time it took effect at.
type Reply = Sender<Result<f64, String>>;

/// One received message.
#[derive(Debug, Clone)]
pub struct Received {
    /// Simulation time when it was handled [s].
    pub t: f64,
    /// Wall time when it was read.
    pub at: Instant,
    /// Header.
    pub header: MavHeader,
    /// Message.
    pub message: MavMessage,
    /// The raw MAVLink frame.
    pub raw: Vec<u8>,
}

/// The field the world put into a chip when the bridge read it (for tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BridgeTruth {
    /// The bridge's `time_usec` of the cycle.
    pub time_usec: u64,
    /// Sensor id.
    pub sensor_id: u8,
    /// Field at the chip, chip frame [µT] (what the chip converts).
    pub b_chip_ut: nalgebra::Vector3<f64>,
}

#[derive(Default)]
struct Shared {
    stop: AtomicBool,
    finished: AtomicBool,
    reboot: AtomicBool,
    t_us: AtomicU64,
    boot_us: AtomicU64,
    received: Mutex<Vec<Received>>,
    truth: Mutex<Vec<Truth>>,
    bridge_truth: Mutex<Vec<BridgeTruth>>,
    sent: Mutex<HashMap<(u8, u32), u64>>,
    core: Mutex<CoreCounters>,
    bridge: Mutex<BridgeCounters>,
    muted: Mutex<BTreeSet<u32>>,
    link_down: AtomicBool,
    /// `f64::to_bits` of the simulation time of the current boot.
    boot_t_bits: AtomicU64,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A running mock autopilot.
pub struct MockAutopilot {
    shared: Arc<Shared>,
    local_addr: Option<SocketAddr>,
    endpoint: Endpoint,
    system_id: u8,
    component_id: u8,
    start: Instant,
    speed: f64,
    controls: Mutex<Sender<(Control, Reply)>>,
    thread: Option<JoinHandle<()>>,
}

struct Runner {
    core: AutopilotCore,
    world: World,
    bridge: Option<WhiskerBridge>,
    transport: Transport,
    rx: Receiver<Incoming>,
    shared: Arc<Shared>,
    speed: f64,
    truth_every: u64,
    system_id: u8,
    seq: HashMap<u8, u8>,
    start: Instant,
    controls: Receiver<(Control, Reply)>,
    bridge_muted: bool,
    link_down: bool,
}

impl Runner {
    fn send(&mut self, component: u8, msg: &MavMessage) {
        if self.link_down {
            return;
        }
        let seq = self.seq.entry(component).or_insert(0);
        let header = MavHeader {
            system_id: u32::from(self.system_id),
            component_id: component,
            sequence: *seq,
        };
        *seq = seq.wrapping_add(1);
        self.transport.send(header, msg);
        *lock(&self.shared.sent)
            .entry((component, msg.message_id()))
            .or_default() += 1;
    }

    fn apply(&mut self, c: Control) -> Result<f64, String> {
        // Takes effect from the next step.
        let t = self.world.sim().time();
        match c {
            Control::Mute(id) => {
                self.core.mute(id);
                if id == WHISKER_RAW_ID {
                    self.bridge_muted = true;
                }
            }
            Control::Unmute(id) => {
                self.core.unmute(id);
                if id == WHISKER_RAW_ID {
                    self.bridge_muted = false;
                }
            }
            Control::ForgetIntervals => self.core.forget_intervals(t),
            Control::LinkDown(down) => {
                self.link_down = down;
                self.shared.link_down.store(down, Ordering::Relaxed);
            }
            Control::Touch(spec) => self
                .world
                .sim_mut()
                .add_touch(spec)
                .map_err(|e| e.to_string())?,
            Control::TouchNow { force_w, hold_s } => {
                let magnitude = force_w.norm();
                if !(magnitude.is_finite() && magnitude > 0.0) {
                    return Err(format!(
                        "touch force must be finite and non-zero, got {force_w}"
                    ));
                }
                if hold_s.is_some_and(|h| !(h.is_finite() && h > 0.0)) {
                    return Err("touch duration must be > 0".into());
                }
                let d = force_w / magnitude;
                self.world
                    .sim_mut()
                    .add_touch(TouchSpec::Step(StepTouch {
                        direction_ned: [d.x, d.y, d.z],
                        start: t,
                        magnitude,
                        release: hold_s.map(|h| t + h),
                        release_time: 0.0,
                    }))
                    .map_err(|e| e.to_string())?
            }
            Control::Wind(w) => self
                .world
                .sim_mut()
                .add_wind(w)
                .map_err(|e| e.to_string())?,
            Control::WindNow(v) => self
                .world
                .sim_mut()
                .add_wind(WindSource::Constant(ConstantWind {
                    velocity_ned: [v.x, v.y, v.z],
                    on: vec![[t, f64::MAX]],
                }))
                .map_err(|e| e.to_string())?,
        }
        *lock(&self.shared.muted) = self.core.muted().clone();
        Ok(t)
    }

    fn run(mut self) {
        let start = self.start;
        let mut out: Vec<(u8, MavMessage)> = Vec::new();
        let mut raw_out: Vec<MavMessage> = Vec::new();
        let dt = self.world.sim().dt();
        loop {
            if self.shared.stop.load(Ordering::Relaxed) {
                break;
            }
            while let Ok((c, reply)) = self.controls.try_recv() {
                let r = self.apply(c);
                let _ = reply.send(r);
            }
            let target = start.elapsed().as_secs_f64() * self.speed;
            let mut stepped = false;
            while self.world.sim().time() + dt <= target + 1e-12 {
                if self.world.sim().finished() {
                    self.shared.finished.store(true, Ordering::Relaxed);
                    break;
                }
                let step = *self.world.step();
                stepped = true;
                let t = step.truth.t;
                self.core.observe(&step);
                if self.world.sim().steps().is_multiple_of(self.truth_every) {
                    lock(&self.shared.truth).push(step.truth);
                }
                if self.shared.reboot.swap(false, Ordering::Relaxed) {
                    self.core.reboot(t);
                }
                out.clear();
                self.core.poll(t, &mut out);
                for (c, m) in std::mem::take(&mut out) {
                    self.send(c, &m);
                }
                if let Some(b) = self.bridge.as_mut() {
                    raw_out.clear();
                    b.poll(t, &mut raw_out);
                    if self.bridge_muted {
                        raw_out.clear();
                    }
                    if !raw_out.is_empty() {
                        let time_usec = (t.max(0.0) * 1e6).round() as u64;
                        lock(&self.shared.bridge_truth).extend(
                            self.world.whisker_readings().iter().map(|r| BridgeTruth {
                                time_usec,
                                sensor_id: r.id,
                                b_chip_ut: r.b_chip_ut,
                            }),
                        );
                    }
                    for m in std::mem::take(&mut raw_out) {
                        self.send(BRIDGE_COMPONENT_ID, &m);
                    }
                }
            }
            let t = self.world.sim().time();
            self.shared.t_us.store((t * 1e6) as u64, Ordering::Relaxed);
            self.shared
                .boot_us
                .store(self.core.time_boot_us(t), Ordering::Relaxed);
            self.shared
                .boot_t_bits
                .store(self.core.boot_time().to_bits(), Ordering::Relaxed);
            while let Ok(inc) = self.rx.try_recv() {
                if self.link_down {
                    // A dead link: nothing arrives.
                    continue;
                }
                out.clear();
                self.core.handle(t, &inc.header, &inc.message, &mut out);
                lock(&self.shared.received).push(Received {
                    t,
                    at: inc.at,
                    header: inc.header,
                    message: inc.message,
                    raw: inc.raw,
                });
                // Counters first, so that whoever reads them after the reply sees it.
                *lock(&self.shared.core) = self.core.counters().clone();
                for (c, m) in std::mem::take(&mut out) {
                    self.send(c, &m);
                }
            }
            if stepped {
                *lock(&self.shared.core) = self.core.counters().clone();
                if let Some(b) = &self.bridge {
                    *lock(&self.shared.bridge) = b.counters().clone();
                }
            }
            if self.shared.finished.load(Ordering::Relaxed) {
                break;
            }
            std::thread::sleep(Duration::from_micros(500));
        }
        self.shared.finished.store(true, Ordering::Relaxed);
        self.transport.close();
    }
}

impl MockAutopilot {
    /// Opens the endpoint and starts the world and the autopilot in a thread. `vehicle`
    /// is the config the world was built from (the bridge needs the chips' addresses).
    pub fn start(
        cfg: MockConfig,
        mut world: World,
        vehicle: &TruthVehicle,
    ) -> Result<Self, MockError> {
        if !(cfg.speed.is_finite() && cfg.speed > 0.0) {
            return Err(MockError::Config(format!(
                "speed must be > 0, got {}",
                cfg.speed
            )));
        }
        if !(cfg.bridge_rate_hz.is_finite() && cfg.bridge_rate_hz > 0.0) {
            return Err(MockError::Config("bridge rate must be > 0".into()));
        }
        let bridge = if cfg.bridge {
            Some(WhiskerBridge::new(&mut world, vehicle, cfg.bridge_rate_hz)?)
        } else {
            None
        };
        let (tx, rx) = mpsc::channel();
        let transport = Transport::open(&cfg.endpoint, tx).map_err(|source| MockError::Io {
            endpoint: cfg.endpoint.to_string(),
            source,
        })?;
        let local_addr = transport.local_addr();
        let shared = Arc::new(Shared::default());
        shared
            .boot_t_bits
            .store((-cfg.options.boot_offset_s).to_bits(), Ordering::Relaxed);
        let rate = 1.0 / world.sim().dt();
        let truth_every = (rate / cfg.truth_log_hz.clamp(1.0, rate)).round().max(1.0) as u64;
        let system_id = cfg.options.system_id;
        let component_id = cfg.options.component_id;
        let (ctl_tx, ctl_rx) = mpsc::channel();
        let start = Instant::now();
        let kind = cfg.profile.kind;
        let mut core = AutopilotCore::new(cfg.profile, cfg.options);
        core.set_params(ParamTable::for_vehicle(kind, vehicle, world.sim().params()));
        let runner = Runner {
            core,
            world,
            bridge,
            transport,
            rx,
            shared: shared.clone(),
            speed: cfg.speed,
            truth_every,
            system_id,
            seq: HashMap::new(),
            start,
            controls: ctl_rx,
            bridge_muted: false,
            link_down: false,
        };
        let thread = std::thread::Builder::new()
            .name("mock-autopilot".into())
            .spawn(move || runner.run())
            .map_err(|source| MockError::Io {
                endpoint: cfg.endpoint.to_string(),
                source,
            })?;
        Ok(MockAutopilot {
            shared,
            local_addr,
            endpoint: cfg.endpoint,
            system_id,
            component_id,
            start,
            speed: cfg.speed,
            controls: Mutex::new(ctl_tx),
            thread: Some(thread),
        })
    }

    /// The endpoint string a daemon on this machine should use to reach the mock:
    /// `udpout:127.0.0.1:PORT` for a mock on `udpin:` (the mock answers whoever sent
    /// last), `tcpout:127.0.0.1:PORT` for `tcpin:`; `None` for the mock's `udpout:` /
    /// `tcpout:` endpoints (there the daemon must listen where the mock sends).
    pub fn daemon_endpoint(&self) -> Option<String> {
        let port = self.local_addr?.port();
        match self.endpoint {
            Endpoint::UdpIn(_) => Some(format!("udpout:127.0.0.1:{port}")),
            Endpoint::TcpIn(_) => Some(format!("tcpout:127.0.0.1:{port}")),
            _ => None,
        }
    }

    /// The component id.
    pub fn component_id(&self) -> u8 {
        self.component_id
    }

    /// The wall-clock instant the simulation started (simulation time 0).
    pub fn started_at(&self) -> Instant {
        self.start
    }

    /// The simulation time the mock aims for at wall instant `at` [s]
    /// (`(at − start) · speed`). The running simulation trails it by at most one
    /// physics step plus the runner's 0.5 ms nap, unless the CPU cannot keep up.
    pub fn sim_time_at(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.start).as_secs_f64() * self.speed
    }

    /// Simulation time of the autopilot's current boot [s] (0, or minus the boot offset,
    /// until a reboot): a `time_boot_ms` / `time_usec` stamp `x` of the current boot is
    /// simulation time `boot_time() + x`.
    pub fn boot_time(&self) -> f64 {
        f64::from_bits(self.shared.boot_t_bits.load(Ordering::Relaxed))
    }

    fn control(&self, c: Control) -> Result<f64, MockError> {
        if self.finished() {
            return Err(MockError::NotRunning);
        }
        let (tx, rx) = mpsc::channel();
        lock(&self.controls)
            .send((c, tx))
            .map_err(|_| MockError::NotRunning)?;
        match rx.recv_timeout(Duration::from_secs(2)) {
            Ok(Ok(t)) => Ok(t),
            Ok(Err(e)) => Err(MockError::Refused(e)),
            Err(_) => Err(MockError::NotRunning),
        }
    }

    /// Stops sending stream `id` (e.g. [`super::ids::ODOMETRY`], or `WHISKER_RAW_ID`
    /// for the bridge) while everything else goes on, as when one data source of the
    /// autopilot dies. The daemon's SET_MESSAGE_INTERVAL for it is still ACKed as usual
    /// but brings nothing. Returns the simulation time from which nothing more of it is
    /// sent. Blocks until the mock applied it (well under a millisecond).
    pub fn stop_stream(&self, id: u32) -> Result<f64, MockError> {
        self.control(Control::Mute(id))
    }

    /// Lets a stream stopped by [`MockAutopilot::stop_stream`] flow again, at the
    /// interval it has now. Returns the simulation time it resumes at.
    pub fn resume_stream(&self, id: u32) -> Result<f64, MockError> {
        self.control(Control::Unmute(id))
    }

    /// Every stream back to the profile's default interval without a reboot (see
    /// [`AutopilotCore::forget_intervals`]): with ArduPilot's `SRx = 0` everything the
    /// daemon requested stops while the HEARTBEAT goes on. Returns the simulation time.
    pub fn forget_intervals(&self) -> Result<f64, MockError> {
        self.control(Control::ForgetIntervals)
    }

    /// The streams stopped by [`MockAutopilot::stop_stream`].
    pub fn stopped_streams(&self) -> BTreeSet<u32> {
        lock(&self.shared.muted).clone()
    }

    /// Cuts the link both ways (`true`: nothing is sent, everything that arrives is
    /// dropped unrecorded) or restores it, while the world and the autopilot run on.
    pub fn set_link_down(&self, down: bool) -> Result<f64, MockError> {
        self.control(Control::LinkDown(down))
    }

    /// Whether the link is cut ([`MockAutopilot::set_link_down`]).
    pub fn link_down(&self) -> bool {
        self.shared.link_down.load(Ordering::Relaxed)
    }

    /// Applies an interaction force `force_w` (NED [N], at the centre of mass) from the
    /// next physics step on, for `hold_s` seconds (`None`: until the scenario ends),
    /// released at once. Superposed on the scenario's own touches. Returns the
    /// simulation time it starts at; the world's truth (`Truth::f_touch_w`) carries it
    /// from there.
    pub fn apply_touch(
        &self,
        force_w: Vector3<f64>,
        hold_s: Option<f64>,
    ) -> Result<f64, MockError> {
        self.control(Control::TouchNow { force_w, hold_s })
    }

    /// Adds a touch profile in simulation time (validated as a scenario's `[[touch]]`).
    pub fn add_touch(&self, spec: TouchSpec) -> Result<f64, MockError> {
        self.control(Control::Touch(spec))
    }

    /// Adds a uniform constant wind `v_wind_w` (NED [m/s], where the air moves to) from
    /// the next physics step on, superposed on the scenario's wind. Returns the
    /// simulation time it starts at.
    pub fn apply_wind(&self, v_wind_w: Vector3<f64>) -> Result<f64, MockError> {
        self.control(Control::WindNow(v_wind_w))
    }

    /// Adds a wind source in simulation time (validated as a scenario's `[[wind]]`).
    pub fn add_wind(&self, source: WindSource) -> Result<f64, MockError> {
        self.control(Control::Wind(source))
    }

    /// The bound local address (UDP endpoints and `tcpin`).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.local_addr
    }

    /// The system id.
    pub fn system_id(&self) -> u8 {
        self.system_id
    }

    /// Simulation time [s].
    pub fn sim_time(&self) -> f64 {
        self.shared.t_us.load(Ordering::Relaxed) as f64 * 1e-6
    }

    /// The autopilot's time since boot [µs].
    pub fn time_boot_us(&self) -> u64 {
        self.shared.boot_us.load(Ordering::Relaxed)
    }

    /// True once the scenario ended (or the mock stopped).
    pub fn finished(&self) -> bool {
        self.shared.finished.load(Ordering::Relaxed)
    }

    /// Simulates a reboot at the next step (see [`AutopilotCore::reboot`]).
    pub fn reboot(&self) {
        self.shared.reboot.store(true, Ordering::Relaxed);
    }

    /// Everything received so far, in order.
    pub fn received(&self) -> Vec<Received> {
        lock(&self.shared.received).clone()
    }

    /// Number of messages received with id `id`.
    pub fn received_count(&self, id: u32) -> usize {
        lock(&self.shared.received)
            .iter()
            .filter(|r| r.message.message_id() == id)
            .count()
    }

    /// Waits up to `timeout` for a received message matching `pred`.
    pub fn wait_for_received(
        &self,
        timeout: Duration,
        pred: impl Fn(&Received) -> bool,
    ) -> Option<Received> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(r) = lock(&self.shared.received).iter().find(|r| pred(r)) {
                return Some(r.clone());
            }
            if Instant::now() >= end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The world's truth, decimated to `truth_log_hz`.
    pub fn truth_log(&self) -> Vec<Truth> {
        lock(&self.shared.truth).clone()
    }

    /// The latest logged truth.
    pub fn truth_now(&self) -> Option<Truth> {
        lock(&self.shared.truth).last().copied()
    }

    /// The logged truth sample nearest to simulation time `t` (within one log
    /// interval of it when `t` is inside the logged span).
    pub fn truth_at(&self, t: f64) -> Option<Truth> {
        let log = lock(&self.shared.truth);
        let i = log.partition_point(|x| x.t < t);
        let before = i.checked_sub(1).and_then(|j| log.get(j));
        match (before, log.get(i)) {
            (Some(a), Some(b)) => Some(if t - a.t <= b.t - t { *a } else { *b }),
            (Some(a), None) => Some(*a),
            (None, Some(b)) => Some(*b),
            (None, None) => None,
        }
    }

    /// The logged truth over simulation times `[t0, t1]`.
    pub fn truth_between(&self, t0: f64, t1: f64) -> Vec<Truth> {
        lock(&self.shared.truth)
            .iter()
            .filter(|x| x.t >= t0 && x.t <= t1)
            .copied()
            .collect()
    }

    /// Every received message with id `id`, in order.
    pub fn received_of(&self, id: u32) -> Vec<Received> {
        lock(&self.shared.received)
            .iter()
            .filter(|r| r.message.message_id() == id)
            .cloned()
            .collect()
    }

    /// Every STATUSTEXT received so far, reassembled ([`statustexts`]).
    pub fn received_texts(&self) -> Vec<ReceivedText> {
        statustexts(&lock(&self.shared.received))
    }

    /// [`MockAutopilot::wait_for_received`] for async tests: polls every 5 ms with
    /// `tokio::time::sleep`, the deadline on the wall clock (so it also works, if
    /// wastefully, under tokio's paused test time).
    pub async fn wait_for_received_async(
        &self,
        timeout: Duration,
        pred: impl Fn(&Received) -> bool,
    ) -> Option<Received> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(r) = lock(&self.shared.received).iter().find(|r| pred(r)) {
                return Some(r.clone());
            }
            if Instant::now() >= end {
                return None;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }

    /// Waits (async, wall-clock deadline) until `cond(self)` holds; true if it did.
    pub async fn wait_until_async(&self, timeout: Duration, cond: impl Fn(&Self) -> bool) -> bool {
        let end = Instant::now() + timeout;
        loop {
            if cond(self) {
                return true;
            }
            if Instant::now() >= end {
                return false;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }

    /// Waits (async) until the simulation reached time `t`; false on timeout or if the
    /// scenario ended first.
    pub async fn wait_sim_time_async(&self, t: f64, timeout: Duration) -> bool {
        self.wait_until_async(timeout, |m| m.sim_time() >= t || m.finished())
            .await
            && self.sim_time() >= t
    }

    /// Blocks until the simulation reached time `t`; false on timeout or if the
    /// scenario ended first.
    pub fn wait_sim_time(&self, t: f64, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        while self.sim_time() < t {
            if self.finished() || Instant::now() >= end {
                return false;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        true
    }

    /// The chips' fields at every bridge cycle (empty without the bridge).
    pub fn bridge_truth_log(&self) -> Vec<BridgeTruth> {
        lock(&self.shared.bridge_truth).clone()
    }

    /// Messages sent so far, by (component, message id).
    pub fn sent_counts(&self) -> HashMap<(u8, u32), u64> {
        lock(&self.shared.sent).clone()
    }

    /// The core's counters (acks by result, timesync replies, reboots).
    pub fn core_counters(&self) -> CoreCounters {
        lock(&self.shared.core).clone()
    }

    /// The bridge's counters.
    pub fn bridge_counters(&self) -> BridgeCounters {
        lock(&self.shared.bridge).clone()
    }

    /// Blocks until the scenario ends or `timeout` passes; true if it ended.
    pub fn wait_finished(&self, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        while !self.finished() {
            if Instant::now() >= end {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        true
    }

    /// Stops the mock and joins its thread.
    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.thread.take() {
            if h.join().is_err() {
                tracing::error!("mock autopilot thread panicked");
            }
        }
    }
}

impl Drop for MockAutopilot {
    fn drop(&mut self) {
        self.halt();
    }
}

/// Sets up a [`MockAutopilot`] for a test in a few lines: a scenario and its vehicle, a
/// profile, a seed, and an endpoint: by default `udpin:127.0.0.1:0` (an OS-chosen port;
/// point the daemon at [`MockAutopilot::daemon_endpoint`]; the daemon must speak first),
/// or [`MockBuilder::send_to`] the daemon's `udpin` port (the mock speaks first, as PX4
/// SITL does), or `tcpin:127.0.0.1:0` (ArduPilot SITL's way).
///
/// ```no_run
/// use hil::autopilot::{MockBuilder, Profile};
/// let mock = MockBuilder::load("hil/scenarios/hover.toml")
///     .unwrap()
///     .profile(Profile::ardupilot())
///     .seed(7)
///     .max_duration(25.0)
///     .start()
///     .unwrap();
/// let daemon_url = mock.daemon_endpoint().unwrap(); // "udpout:127.0.0.1:PORT"
/// # let _ = daemon_url;
/// ```
#[derive(Debug, Clone)]
pub struct MockBuilder {
    scenario: Scenario,
    truth: TruthVehicle,
    estimator: whiskerd::config::Config,
    seed: Option<u64>,
    config: MockConfig,
}

impl MockBuilder {
    /// A PX4 mock on `udpin:127.0.0.1:0` flying `scenario` with the truth vehicle `truth`,
    /// in real time, with the scenario's seed; `estimator` is the config an in-process
    /// daemon is given ([`MockBuilder::vehicle`]), never read by the world.
    pub fn new(
        scenario: Scenario,
        truth: TruthVehicle,
        estimator: whiskerd::config::Config,
    ) -> Self {
        MockBuilder {
            scenario,
            truth,
            estimator,
            seed: None,
            config: MockConfig::new(Endpoint::UdpIn("127.0.0.1:0".into()), Profile::px4()),
        }
    }

    /// [`MockBuilder::new`] from a scenario file (its truth vehicle and estimator config
    /// resolved as [`Scenario::load`] does).
    pub fn load(path: impl AsRef<Path>) -> Result<Self, MockError> {
        let l = Scenario::load(path).map_err(|e| MockError::World(e.to_string()))?;
        Ok(Self::new(l.scenario, l.truth, l.config))
    }

    /// The autopilot profile (default PX4).
    pub fn profile(mut self, profile: Profile) -> Self {
        self.config.profile = profile;
        self
    }

    /// The world's seed (default: the scenario's).
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = Some(seed);
        self
    }

    /// Where the mock talks (default `udpin:127.0.0.1:0`).
    pub fn endpoint(mut self, endpoint: Endpoint) -> Self {
        self.config.endpoint = endpoint;
        self
    }

    /// Sends to a daemon listening on `addr` (`udpout:`; the way PX4 SITL talks to an
    /// offboard computer): the mock speaks first, so a daemon that learns its system id
    /// from the autopilot's HEARTBEAT (and stays silent until then) finds it. With the
    /// default `udpin:` the daemon must speak first (a configured system id).
    pub fn send_to(mut self, addr: SocketAddr) -> Self {
        let ip = if addr.ip().is_unspecified() {
            std::net::IpAddr::from([127, 0, 0, 1])
        } else {
            addr.ip()
        };
        self.config.endpoint = Endpoint::UdpOut(SocketAddr::new(ip, addr.port()).to_string());
        self
    }

    /// Ends the scenario after `seconds` of simulation at the latest.
    pub fn max_duration(mut self, seconds: f64) -> Self {
        self.scenario.sim.max_duration = seconds;
        self
    }

    /// Streams the simulator's truth message (WHISKER_SIM_TRUTH) at `hz`.
    pub fn truth_stream(mut self, hz: f64) -> Self {
        self.config.options.truth_rate_hz = Some(hz);
        self
    }

    /// Runs the whisker bridge (WHISKER_RAW, component 158) on the world's chips.
    pub fn bridge(mut self, on: bool) -> Self {
        self.config.bridge = on;
        self
    }

    /// Any other setting of the [`MockConfig`] (speed, identity, boot offset, …).
    pub fn configure(mut self, f: impl FnOnce(&mut MockConfig)) -> Self {
        f(&mut self.config);
        self
    }

    /// The scenario, to adjust before starting.
    pub fn scenario_mut(&mut self) -> &mut Scenario {
        &mut self.scenario
    }

    /// The estimator's config (what an in-process daemon should be configured with).
    pub fn vehicle(&self) -> &whiskerd::config::Config {
        &self.estimator
    }

    /// The truth vehicle the world flies.
    pub fn truth(&self) -> &TruthVehicle {
        &self.truth
    }

    fn world(&self) -> Result<World, MockError> {
        World::new(&self.scenario, &self.truth, self.seed)
            .map_err(|e| MockError::World(e.to_string()))
    }

    /// Builds the world and starts the mock (its own thread; works with or without a
    /// tokio runtime).
    pub fn start(self) -> Result<MockAutopilot, MockError> {
        let world = self.world()?;
        MockAutopilot::start(self.config, world, &self.truth)
    }

    /// Starts the mock and hands out the world's emulated I2C bus, for a daemon that
    /// reads the whiskers in process (the bridge must be off: it would need the bus).
    pub fn start_with_bus(self) -> Result<(MockAutopilot, EmulatedBus), MockError> {
        if self.config.bridge {
            return Err(MockError::Config(
                "the whisker bridge and an in-process bus reader cannot share the bus".into(),
            ));
        }
        let mut world = self.world()?;
        let bus = world
            .take_bus()
            .ok_or_else(|| MockError::Config("the world's bus is already taken".into()))?;
        let mock = MockAutopilot::start(self.config, world, &self.truth)?;
        Ok((mock, bus))
    }
}
