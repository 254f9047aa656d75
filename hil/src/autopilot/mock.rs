//! [`MockAutopilot`]: the core, the world and the sockets in a thread, in real time.
//!
//! The thread steps the [`World`] to keep simulation time equal to the elapsed wall
//! time (times `speed`), feeds every step to the [`AutopilotCore`], sends the messages
//! due at each step, runs the optional whisker bridge, and hands every received message
//! to the core (after recording it). It stops when the scenario ends (the vehicle
//! landed, or `sim.max_duration`) or on [`MockAutopilot::stop`].

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mavlink::{MavHeader, Message};
use whiskerd::config::Config;
use whiskerd::dialect::MavMessage;

use super::bridge::{
    BridgeCounters, BridgeError, WhiskerBridge, BRIDGE_COMPONENT_ID, BRIDGE_RATE_HZ,
};
use super::core::{AutopilotCore, AutopilotOptions, CoreCounters};
use super::profile::Profile;
use super::transport::{Endpoint, Incoming, Transport};
use super::world::World;
use crate::sim::Truth;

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
    #[error("endpoint {endpoint}: {source}")]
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
}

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
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A running mock autopilot.
pub struct MockAutopilot {
    shared: Arc<Shared>,
    local_addr: Option<SocketAddr>,
    system_id: u8,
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
}

impl Runner {
    fn send(&mut self, component: u8, msg: &MavMessage) {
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

    fn run(mut self) {
        let start = Instant::now();
        let mut out: Vec<(u8, MavMessage)> = Vec::new();
        let mut raw_out: Vec<MavMessage> = Vec::new();
        let dt = self.world.sim().dt();
        loop {
            if self.shared.stop.load(Ordering::Relaxed) {
                break;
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
            while let Ok(inc) = self.rx.try_recv() {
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
    pub fn start(cfg: MockConfig, mut world: World, vehicle: &Config) -> Result<Self, MockError> {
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
        let rate = 1.0 / world.sim().dt();
        let truth_every = (rate / cfg.truth_log_hz.clamp(1.0, rate)).round().max(1.0) as u64;
        let system_id = cfg.options.system_id;
        let runner = Runner {
            core: AutopilotCore::new(cfg.profile, cfg.options),
            world,
            bridge,
            transport,
            rx,
            shared: shared.clone(),
            speed: cfg.speed,
            truth_every,
            system_id,
            seq: HashMap::new(),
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
            system_id,
            thread: Some(thread),
        })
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
