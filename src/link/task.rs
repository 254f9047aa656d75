//! The link task: one per endpoint. It owns the transport, frames and decodes, learns the
//! identity, sends HEARTBEAT, requests streams and emits [`LinkEvent`]s; the daemon talks
//! to it through a [`LinkHandle`].

use super::backoff::Backoff;
use super::counters::{add, inc, CounterSnapshot, LinkCounters};
use super::endpoint::Endpoint;
use super::framing::{encode_v2, Decoded, DecodedFrame, FrameDecoder, FrameError};
use super::inputs::{
    is_input_stream, DecodeOutcome, Decoder, DecoderConfig, InputEvent, AUTOPILOT_RESELECT_AFTER_US,
};
use super::outputs;
use super::params::{self, AutopilotParams, ParamReader, ParamReaderConfig};
use super::signing::{LinkSigning, SigningSetup, Verdict};
use super::streams::{
    stream_set, Autopilot, RequesterConfig, StreamRates, StreamRequester, StreamState,
};
use super::timesync::ClockReset;
use super::transport::{self, AnyTransport, Transport};
use crate::dialect::{self as d, MavMessage};
use mavlink_core::{MavHeader, Message};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicI32, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch};
use tokio::time::{Instant, MissedTickBehavior};

/// MAV_COMP_ID_ONBOARD_COMPUTER.
pub const DEFAULT_COMPONENT_ID: u8 = 191;

/// The system id the daemon uses, shared between the autopilot link (which may learn it)
/// and output-only links.
#[derive(Debug, Clone, Default)]
pub struct SharedIdentity(Arc<AtomicI32>);

impl SharedIdentity {
    /// Unknown until learned or set.
    pub fn unknown() -> Self {
        Self(Arc::new(AtomicI32::new(-1)))
    }
    /// A fixed system id.
    pub fn fixed(system_id: u8) -> Self {
        Self(Arc::new(AtomicI32::new(i32::from(system_id))))
    }
    /// The system id, if known.
    pub fn get(&self) -> Option<u8> {
        u8::try_from(self.0.load(Ordering::Relaxed)).ok()
    }
    fn set(&self, v: u8) {
        self.0.store(i32::from(v), Ordering::Relaxed);
    }
}

/// An accepted input source besides the autopilot (e.g. a whisker bridge component).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SourceId {
    /// System id; `None` = the autopilot's.
    pub system_id: Option<u8>,
    /// Component id.
    pub component_id: u8,
}

/// What the link does.
#[derive(Debug, Clone)]
pub enum LinkRole {
    /// The autopilot link: learns the autopilot, requests streams, decodes inputs.
    Autopilot {
        /// Autopilot system id; `None` = any flight controller: the first one heard, until
        /// another one streams inputs while it sends none (see `reselect_if_silent`).
        system_id: Option<u8>,
        /// Autopilot component id; `None` = any, as for `system_id`.
        component_id: Option<u8>,
        /// Further accepted input sources (WHISKER_RAW from a bridge component).
        extra_sources: Vec<SourceId>,
        /// Request streams with SET_MESSAGE_INTERVAL.
        request_streams: bool,
        /// Requested rates.
        rates: StreamRates,
    },
    /// An extra output endpoint (a GCS): sends what it is given plus HEARTBEAT; what it
    /// receives is counted and dropped.
    Output,
}

/// Configuration of one link.
#[derive(Debug, Clone)]
pub struct LinkConfig {
    /// Where to connect.
    pub endpoint: Endpoint,
    /// Autopilot link or extra output.
    pub role: LinkRole,
    /// Our system id (fixed, or learned by the autopilot link).
    pub identity: SharedIdentity,
    /// Our component id (default 191).
    pub component_id: u8,
    /// HEARTBEAT period (default 1 s).
    pub heartbeat_period: Duration,
    /// Stream-request retry tuning.
    pub requester: RequesterConfig,
    /// Read the autopilot's parameters once it is detected (autopilot links; default
    /// true), reported as [`LinkEvent::Params`].
    pub read_params: bool,
    /// Parameter-read retry tuning.
    pub params: ParamReaderConfig,
    /// Input decoding tuning.
    pub decoder: DecoderConfig,
    /// Re-open back-off, first delay (default 100 ms).
    pub backoff_initial: Duration,
    /// Re-open back-off cap (default 5 s).
    pub backoff_max: Duration,
    /// Also emit every frame received and sent, with raw bytes (for the recorder).
    pub forward_frames: bool,
    /// Capacity of the event queue (default 4096).
    pub event_queue: usize,
    /// Capacity of the outgoing queue (default 256).
    pub out_queue: usize,
    /// MAVLink 2 signing: sign every frame sent and check every frame received (default:
    /// none, frames go out unsigned and signatures are not checked).
    pub signing: Option<SigningSetup>,
    /// The daemon's clock epoch: event times are µs since it.
    pub epoch: Instant,
}

impl LinkConfig {
    /// An autopilot link that learns everything from HEARTBEAT.
    pub fn autopilot(endpoint: Endpoint) -> Self {
        Self::base(
            endpoint,
            LinkRole::Autopilot {
                system_id: None,
                component_id: None,
                extra_sources: Vec::new(),
                request_streams: true,
                rates: StreamRates::default(),
            },
            SharedIdentity::unknown(),
        )
    }

    /// An extra output link sharing `identity` with the autopilot link.
    pub fn output(endpoint: Endpoint, identity: SharedIdentity) -> Self {
        Self::base(endpoint, LinkRole::Output, identity)
    }

    fn base(endpoint: Endpoint, role: LinkRole, identity: SharedIdentity) -> Self {
        Self {
            endpoint,
            role,
            identity,
            component_id: DEFAULT_COMPONENT_ID,
            heartbeat_period: Duration::from_secs(1),
            requester: RequesterConfig::default(),
            read_params: true,
            params: ParamReaderConfig::default(),
            decoder: DecoderConfig::default(),
            backoff_initial: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
            forward_frames: false,
            event_queue: 4096,
            out_queue: 256,
            signing: None,
            epoch: Instant::now(),
        }
    }
}

/// A frame as received or sent, for recording.
#[derive(Debug, Clone)]
pub struct FrameRecord {
    /// Daemon clock [µs].
    pub t_us: i64,
    /// Wall clock, µs since the UNIX epoch (the `.tlog` timestamp).
    pub wall_us: u64,
    /// Header.
    pub header: MavHeader,
    /// The message.
    pub msg: MavMessage,
    /// The exact frame bytes.
    pub raw: Vec<u8>,
}

/// The flight controller found on the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AutopilotInfo {
    /// Its system id.
    pub system_id: u8,
    /// Its component id.
    pub component_id: u8,
    /// Its flight stack.
    pub kind: Autopilot,
}

/// What a link reports.
#[derive(Debug, Clone)]
pub enum LinkEvent {
    /// An estimator input from an accepted source.
    Input(InputEvent),
    /// The autopilot was identified (its first HEARTBEAT), or another flight controller
    /// was re-selected as the autopilot.
    AutopilotDetected(AutopilotInfo),
    /// A source's clock restarted or jumped (autopilot reboot when `component_id` is the
    /// autopilot's); the time alignment was reset and streams are requested again.
    ClockReset {
        /// Component whose clock reset.
        component_id: u8,
        /// Why.
        why: ClockReset,
    },
    /// The autopilot's parameters were read (once per detection; names it never
    /// answered are listed as missing). Sent even if it answered nothing.
    Params(AutopilotParams),
    /// The transport is (re)connected.
    Connected,
    /// The transport was lost (TCP/serial); it is re-opened with back-off.
    Disconnected,
    /// A frame received (only with `forward_frames`).
    Received(FrameRecord),
    /// A frame sent (only with `forward_frames`).
    Sent(FrameRecord),
}

/// Slowly changing link state, for status displays and tests.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkStatus {
    /// Transport up.
    pub connected: bool,
    /// Local address (UDP socket or TCP listener), e.g. to learn a port chosen by the OS.
    pub local_addr: Option<SocketAddr>,
    /// Our system id, once known.
    pub system_id: Option<u8>,
    /// The autopilot, once detected.
    pub autopilot: Option<AutopilotInfo>,
    /// Stream requests: (message id, state, measured rate [Hz]).
    pub streams: Vec<(u32, StreamState, f64)>,
}

/// A cloneable sender of outgoing messages (non-blocking; drops are counted).
#[derive(Debug, Clone)]
pub struct LinkSender {
    tx: mpsc::Sender<MavMessage>,
    counters: Arc<LinkCounters>,
}

impl LinkSender {
    /// Queues `msg`; returns false (and counts it) if the queue is full or the link ended.
    pub fn send(&self, msg: MavMessage) -> bool {
        match self.tx.try_send(msg) {
            Ok(()) => true,
            Err(_) => {
                inc(&self.counters.tx_dropped_queue_full);
                false
            }
        }
    }
}

/// The daemon's side of a link.
pub struct LinkHandle {
    /// Events from the link (inputs, detection, frames).
    pub events: mpsc::Receiver<LinkEvent>,
    sender: LinkSender,
    counters: Arc<LinkCounters>,
    status: watch::Receiver<LinkStatus>,
    identity: SharedIdentity,
    shutdown: watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
}

impl LinkHandle {
    /// A sender for outgoing messages.
    pub fn sender(&self) -> LinkSender {
        self.sender.clone()
    }
    /// Queues one outgoing message (see [`LinkSender::send`]).
    pub fn send(&self, msg: MavMessage) -> bool {
        self.sender.send(msg)
    }
    /// The counters now.
    pub fn counters(&self) -> CounterSnapshot {
        self.counters.snapshot()
    }
    /// The live counters.
    pub fn counters_ref(&self) -> Arc<LinkCounters> {
        self.counters.clone()
    }
    /// The current status.
    pub fn status(&self) -> LinkStatus {
        self.status.borrow().clone()
    }
    /// A watch on the status (await changes).
    pub fn status_watch(&self) -> watch::Receiver<LinkStatus> {
        self.status.clone()
    }
    /// The shared identity (hand it to output links).
    pub fn identity(&self) -> SharedIdentity {
        self.identity.clone()
    }
    /// Stops the task and waits for it.
    pub async fn shutdown(self) {
        let _ = self.shutdown.send(true);
        let _ = self.task.await;
    }

    /// Stops the task and returns the events it queued that were not read yet (frames
    /// received or sent just before the stop), so that a recording loses none of them.
    pub async fn shutdown_and_drain(mut self) -> Vec<LinkEvent> {
        let _ = self.shutdown.send(true);
        let _ = (&mut self.task).await;
        let mut rest = Vec::new();
        while let Ok(ev) = self.events.try_recv() {
            rest.push(ev);
        }
        rest
    }
}

/// Starts a link task on the current tokio runtime.
pub fn spawn(cfg: LinkConfig) -> LinkHandle {
    let counters = Arc::new(LinkCounters::default());
    let (ev_tx, ev_rx) = mpsc::channel(cfg.event_queue.max(1));
    let (out_tx, out_rx) = mpsc::channel(cfg.out_queue.max(1));
    let (status_tx, status_rx) = watch::channel(LinkStatus::default());
    let (sd_tx, sd_rx) = watch::channel(false);
    let identity = cfg.identity.clone();
    let task = LinkTask::new(cfg, counters.clone(), ev_tx, out_rx, status_tx, sd_rx);
    let task = tokio::spawn(task.run());
    LinkHandle {
        events: ev_rx,
        sender: LinkSender {
            tx: out_tx,
            counters: counters.clone(),
        },
        counters,
        status: status_rx,
        identity,
        shutdown: sd_tx,
        task,
    }
}

/// Sends every message to several links (the autopilot link plus GCS outputs).
#[derive(Debug, Clone, Default)]
pub struct OutputFanout {
    senders: Vec<LinkSender>,
}

impl OutputFanout {
    /// An empty fan-out.
    pub fn new() -> Self {
        Self::default()
    }
    /// Adds a destination.
    pub fn add(&mut self, s: LinkSender) {
        self.senders.push(s);
    }
    /// Number of destinations.
    pub fn len(&self) -> usize {
        self.senders.len()
    }
    /// No destination.
    pub fn is_empty(&self) -> bool {
        self.senders.is_empty()
    }
    /// Queues `msg` on every destination; returns how many accepted it.
    pub fn send(&self, msg: &MavMessage) -> usize {
        self.senders.iter().filter(|s| s.send(msg.clone())).count()
    }
}

enum SessionEnd {
    Shutdown,
    Lost,
}

struct LinkTask {
    cfg: LinkConfig,
    counters: Arc<LinkCounters>,
    events: mpsc::Sender<LinkEvent>,
    out_rx: mpsc::Receiver<MavMessage>,
    status: watch::Sender<LinkStatus>,
    shutdown: watch::Receiver<bool>,
    framer: FrameDecoder,
    decoder: Decoder,
    autopilot: Option<AutopilotInfo>,
    /// Flight controllers heard (at most [`MAX_CANDIDATES`], the first ones kept).
    candidates: Vec<Candidate>,
    /// When the autopilot was selected [µs since the epoch].
    selected_at_us: i64,
    /// Our system id was learned from the autopilot (not configured): it follows a
    /// re-selection.
    identity_learned: bool,
    requester: Option<StreamRequester>,
    param_reader: Option<ParamReader>,
    sequence: u8,
    backoff: Backoff,
    signing: Option<LinkSigning>,
    /// Signing rejections logged at most every 5 s.
    reject_log: crate::log_limit::RateLimit,
    /// Frames claiming our own ids logged at most every 5 s.
    own_id_log: crate::log_limit::RateLimit,
}

/// Flight controllers the autopilot link keeps as candidates for the autopilot.
const MAX_CANDIDATES: usize = 8;

/// A flight controller heard on the autopilot link, and when it last sent an input stream.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    info: AutopilotInfo,
    last_input_us: Option<i64>,
}

impl Candidate {
    fn is(&self, sys: u8, comp: u8) -> bool {
        self.info.system_id == sys && self.info.component_id == comp
    }
}

/// A HEARTBEAT of a flight controller (not a ground station or another companion).
fn is_flight_controller(hb: &d::HEARTBEAT_DATA) -> bool {
    hb.autopilot != d::MavAutopilot::MAV_AUTOPILOT_INVALID
        && !matches!(
            hb.mavtype,
            d::MavType::MAV_TYPE_GCS | d::MavType::MAV_TYPE_ONBOARD_CONTROLLER
        )
}

fn wall_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

impl LinkTask {
    fn new(
        cfg: LinkConfig,
        counters: Arc<LinkCounters>,
        events: mpsc::Sender<LinkEvent>,
        out_rx: mpsc::Receiver<MavMessage>,
        status: watch::Sender<LinkStatus>,
        shutdown: watch::Receiver<bool>,
    ) -> Self {
        let decoder = Decoder::new(cfg.decoder.clone());
        let backoff = Backoff::new(cfg.backoff_initial, cfg.backoff_max, 2.0);
        let signing = cfg.signing.as_ref().map(LinkSigning::new);
        Self {
            cfg,
            counters,
            events,
            out_rx,
            status,
            shutdown,
            framer: FrameDecoder::new(),
            decoder,
            autopilot: None,
            candidates: Vec::new(),
            selected_at_us: 0,
            identity_learned: false,
            requester: None,
            param_reader: None,
            sequence: 0,
            backoff,
            signing,
            reject_log: crate::log_limit::RateLimit::new(5_000_000),
            own_id_log: crate::log_limit::RateLimit::new(5_000_000),
        }
    }

    fn now_us(&self) -> i64 {
        Instant::now()
            .saturating_duration_since(self.cfg.epoch)
            .as_micros() as i64
    }

    fn emit(&self, ev: LinkEvent) {
        if self.events.try_send(ev).is_err() {
            inc(&self.counters.events_dropped);
        }
    }

    fn update_status(&self, f: impl FnOnce(&mut LinkStatus)) {
        self.status.send_modify(f);
    }

    async fn run(mut self) {
        let endpoint = self.cfg.endpoint.clone();
        tracing::info!(%endpoint, "link starting");
        self.update_status(|s| s.system_id = self.cfg.identity.get());
        let mut listener: Option<TcpListener> = None;
        loop {
            if *self.shutdown.borrow() {
                return;
            }
            // tcpin: bind once, publish the address, then wait for a peer.
            if let (Endpoint::TcpIn(hp), None) = (&endpoint, &listener) {
                match TcpListener::bind(hp.to_socket_string()).await {
                    Ok(l) => {
                        let addr = l.local_addr().ok();
                        self.update_status(|s| s.local_addr = addr);
                        listener = Some(l);
                    }
                    Err(e) => {
                        if !self.failed_open(&endpoint, &e).await {
                            return;
                        }
                        continue;
                    }
                }
            }
            let opened = tokio::select! {
                r = transport::open(&endpoint, &mut listener) => r,
                _ = self.shutdown.changed() => return,
            };
            let t = match opened {
                Ok(t) => t,
                Err(e) => {
                    if !self.failed_open(&endpoint, &e).await {
                        return;
                    }
                    continue;
                }
            };
            let addr = transport::local_addr(Some(&t), listener.as_ref());
            self.update_status(|s| {
                s.connected = true;
                s.local_addr = addr;
            });
            self.emit(LinkEvent::Connected);
            tracing::info!(%endpoint, ?addr, "link connected");
            match self.session(t).await {
                SessionEnd::Shutdown => return,
                SessionEnd::Lost => {
                    if let Some(FrameError::Truncated { .. }) = self.framer.flush_partial() {
                        inc(&self.counters.rx_truncated);
                    }
                    self.update_status(|s| s.connected = false);
                    self.emit(LinkEvent::Disconnected);
                    inc(&self.counters.reconnects);
                    let delay = self.backoff.next_delay();
                    tracing::warn!(%endpoint, ?delay, "link lost, re-opening after back-off");
                    tokio::select! {
                        _ = tokio::time::sleep(delay) => {}
                        _ = self.shutdown.changed() => return,
                    }
                }
            }
        }
    }

    /// Counts a failed open and waits the back-off; false on shutdown.
    async fn failed_open(&mut self, endpoint: &Endpoint, e: &std::io::Error) -> bool {
        inc(&self.counters.connect_failures);
        let delay = self.backoff.next_delay();
        if self.backoff.attempts() <= 3 || self.backoff.attempts().is_multiple_of(20) {
            tracing::warn!(%endpoint, error = %e, ?delay, "cannot open link, retrying");
        }
        tokio::select! {
            _ = tokio::time::sleep(delay) => true,
            _ = self.shutdown.changed() => false,
        }
    }

    async fn session(&mut self, mut t: AnyTransport) -> SessionEnd {
        // A whole datagram for UDP; small reads for streams keep the decoder's buffer short.
        let cap = if t.is_datagram() { 65_536 } else { 4_096 };
        let mut buf = vec![0u8; cap];
        let mut hb = tokio::time::interval(self.cfg.heartbeat_period);
        hb.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut poll = tokio::time::interval(Duration::from_millis(100));
        poll.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut io_errors_logged = 0u32;
        loop {
            tokio::select! {
                _ = self.shutdown.changed() => return SessionEnd::Shutdown,
                r = t.recv(&mut buf[..cap]) => match r {
                    Ok(n) => {
                        add(&self.counters.rx_bytes, n as u64);
                        self.framer.push(&buf[..n]);
                        let datagram = t.is_datagram();
                        if self.drain_frames(&mut t, datagram).await.is_err() {
                            return SessionEnd::Lost;
                        }
                    }
                    Err(e) => {
                        inc(&self.counters.rx_io_errors);
                        if t.is_datagram() {
                            // UDP never reconnects (e.g. ICMP port unreachable on Linux).
                            io_errors_logged += 1;
                            if io_errors_logged <= 3 || io_errors_logged.is_multiple_of(100) {
                                tracing::warn!(error = %e, "UDP receive error (counted, ignored)");
                            }
                            continue;
                        }
                        tracing::warn!(error = %e, "link receive failed");
                        return SessionEnd::Lost;
                    }
                },
                _ = hb.tick() => {
                    if self.send(&mut t, &outputs::heartbeat()).await.is_err() {
                        return SessionEnd::Lost;
                    }
                }
                _ = poll.tick() => {
                    if self.poll_streams(&mut t).await.is_err()
                        || self.poll_params(&mut t).await.is_err()
                    {
                        return SessionEnd::Lost;
                    }
                }
                m = self.out_rx.recv() => match m {
                    Some(m) => {
                        if self.send(&mut t, &m).await.is_err() {
                            return SessionEnd::Lost;
                        }
                    }
                    None => return SessionEnd::Shutdown,
                },
            }
        }
    }

    async fn poll_streams(&mut self, t: &mut AnyTransport) -> Result<(), ()> {
        let now = self.now_us();
        let (Some(req), Some(ap)) = (self.requester.as_mut(), self.autopilot) else {
            return Ok(());
        };
        let cmd = req.poll(now);
        let w = req.watchdog_stats();
        let c = &self.counters;
        c.stream_stops
            .store(w.episodes, std::sync::atomic::Ordering::Relaxed);
        c.stream_rerequests
            .store(w.rerequests, std::sync::atomic::Ordering::Relaxed);
        let streams = req.states();
        self.update_status(|s| s.streams = streams);
        if let Some(cmd) = cmd {
            tracing::debug!(
                msg_id = cmd.msg_id,
                interval_us = cmd.interval_us,
                "SET_MESSAGE_INTERVAL"
            );
            let m = outputs::set_message_interval(ap.system_id, ap.component_id, &cmd);
            self.send(t, &m).await?;
        }
        Ok(())
    }

    /// Sends due PARAM_REQUEST_READs; reports the parameters once all are in or given up.
    async fn poll_params(&mut self, t: &mut AnyTransport) -> Result<(), ()> {
        let now = self.now_us();
        let (Some(reader), Some(ap)) = (self.param_reader.as_mut(), self.autopilot) else {
            return Ok(());
        };
        let names = reader.poll(now);
        let done = reader.is_done().then(|| reader.result().clone());
        add(&self.counters.param_requests, names.len() as u64);
        for n in names {
            let m = params::request_read(ap.system_id, ap.component_id, &n);
            self.send(t, &m).await?;
        }
        if let Some(p) = done {
            self.param_reader = None;
            self.counters
                .params_missing
                .store(p.missing.len() as u64, Ordering::Relaxed);
            if p.no_answer {
                tracing::warn!(
                    autopilot = %ap.kind,
                    "the autopilot answers no parameter request: the vehicle configuration \
                     is not checked against it (estimating regardless)"
                );
            } else {
                tracing::info!(
                    read = p.values.len(),
                    missing = p.missing.len(),
                    "autopilot parameters read"
                );
            }
            self.emit(LinkEvent::Params(p));
        }
        Ok(())
    }

    /// Sends one message; Err(()) when a stream transport failed (reconnect).
    async fn send(&mut self, t: &mut AnyTransport, msg: &MavMessage) -> Result<(), ()> {
        let Some(system_id) = self.cfg.identity.get() else {
            inc(&self.counters.tx_dropped_no_identity);
            return Ok(());
        };
        let header = MavHeader {
            system_id: u32::from(system_id),
            component_id: self.cfg.component_id,
            sequence: self.sequence,
        };
        let raw = match &mut self.signing {
            Some(s) => s.encode(header, msg),
            None => encode_v2(header, msg),
        };
        if raw.is_empty() {
            inc(&self.counters.tx_errors);
            return Ok(());
        }
        match t.send(&raw).await {
            Ok(true) => {
                self.sequence = self.sequence.wrapping_add(1);
                inc(&self.counters.tx_frames);
                add(&self.counters.tx_bytes, raw.len() as u64);
                if self.cfg.forward_frames {
                    self.emit(LinkEvent::Sent(FrameRecord {
                        t_us: self.now_us(),
                        wall_us: wall_us(),
                        header,
                        msg: msg.clone(),
                        raw,
                    }));
                }
                Ok(())
            }
            Ok(false) => {
                inc(&self.counters.tx_dropped_no_peer);
                Ok(())
            }
            Err(e) => {
                inc(&self.counters.tx_errors);
                if t.is_datagram() {
                    tracing::debug!(error = %e, "UDP send failed (counted)");
                    Ok(())
                } else {
                    tracing::warn!(error = %e, "link send failed");
                    Err(())
                }
            }
        }
    }

    /// Decodes everything buffered; `datagram`: this is the end of a datagram.
    async fn drain_frames(&mut self, t: &mut AnyTransport, datagram: bool) -> Result<(), ()> {
        let junk_before = self.framer.junk_bytes();
        loop {
            let d = if datagram {
                self.framer.next_frame_final::<MavMessage>()
            } else {
                self.framer.next_frame::<MavMessage>()
            };
            let Some(d) = d else {
                break;
            };
            match d {
                Decoded::Frame(f) => {
                    inc(&self.counters.rx_frames);
                    match self.signature_check(&f) {
                        Verdict::Accepted => {}
                        Verdict::Stale if self.learn_identity_from_stale(&f) => {
                            // Our signed HEARTBEAT at once, so that the autopilot's
                            // signing clock catches up with ours.
                            t.adopt_sender();
                            self.send(t, &outputs::heartbeat()).await?;
                            continue;
                        }
                        _ => continue,
                    }
                    if self.claims_own_id(&f) {
                        continue;
                    }
                    // udpin: replies go to the sender of an accepted frame only.
                    t.adopt_sender();
                    self.backoff.reset();
                    let rx_us = self.now_us();
                    let sys = f.header.system_id.min(255) as u8;
                    let comp = f.header.component_id;
                    if self.cfg.forward_frames {
                        self.emit(LinkEvent::Received(FrameRecord {
                            t_us: rx_us,
                            wall_us: wall_us(),
                            header: f.header,
                            msg: f.msg.clone(),
                            raw: f.raw,
                        }));
                    }
                    self.on_message(sys, comp, &f.msg, rx_us, t).await?;
                }
                Decoded::Error(e) => {
                    let c = &self.counters;
                    match &e {
                        FrameError::Crc { .. } => inc(&c.rx_crc_errors),
                        FrameError::UnknownId { .. } => inc(&c.rx_unknown_id),
                        FrameError::Truncated { .. } => inc(&c.rx_truncated),
                        FrameError::BadPayload { .. } => inc(&c.rx_bad_payload),
                        FrameError::Unsupported { .. } => inc(&c.rx_unsupported),
                    }
                    tracing::debug!(error = ?e, "frame discarded");
                }
            }
        }
        add(
            &self.counters.rx_junk_bytes,
            self.framer.junk_bytes() - junk_before,
        );
        Ok(())
    }

    /// The signing check of one received frame (always accepted without signing); a
    /// refused frame is counted, logged (rate-limited) and goes no further: not decoded,
    /// not recorded.
    fn signature_check(&mut self, f: &DecodedFrame<MavMessage>) -> Verdict {
        let Some(s) = &mut self.signing else {
            return Verdict::Accepted;
        };
        let verdict = s.check(&f.raw);
        let c = &self.counters;
        let (counter, what) = match verdict {
            Verdict::Accepted => return verdict,
            Verdict::Unsigned => (&c.rx_unsigned, "unsigned frame on a signed-only link"),
            Verdict::BadSignature => (&c.rx_bad_signature, "frame with a wrong signature"),
            Verdict::Replayed => (&c.rx_replayed, "replayed signed frame"),
            Verdict::Stale => (
                &c.rx_replayed,
                "signed frame more than a minute behind this link's clock (a replay, or the \
                 sender's signing clock is behind)",
            ),
        };
        inc(counter);
        if let Some(suppressed) = self.reject_log.allow(self.now_us().max(0) as u64) {
            tracing::warn!(
                endpoint = %self.cfg.endpoint,
                system = f.header.system_id,
                component = f.header.component_id,
                msg = f.msg.message_name(),
                suppressed,
                "dropped {what}"
            );
        }
        verdict
    }

    /// A flight controller's HEARTBEAT signed with the key but stale, while our system id
    /// is unknown: its signing clock is behind ours (an autopilot without GPS time starts
    /// from the clock it saved when last powered). It catches up from the first signed
    /// frame of ours it accepts, but we send nothing before we know our system id: take
    /// the id from this HEARTBEAT (the frame itself stays dropped). True if taken.
    fn learn_identity_from_stale(&mut self, f: &DecodedFrame<MavMessage>) -> bool {
        let LinkRole::Autopilot {
            system_id,
            component_id,
            ..
        } = &self.cfg.role
        else {
            return false;
        };
        let MavMessage::HEARTBEAT(hb) = &f.msg else {
            return false;
        };
        let sys = f.header.system_id.min(255) as u8;
        let comp = f.header.component_id;
        if self.cfg.identity.get().is_some()
            || !is_flight_controller(hb)
            || system_id.is_some_and(|s| s != sys)
            || component_id.is_some_and(|c| c != comp)
        {
            return false;
        }
        tracing::warn!(
            system_id = sys,
            component_id = comp,
            "the autopilot's signing clock is more than a minute behind ours: its frames \
             are dropped until it has had our signed HEARTBEAT (system id taken from its \
             signed HEARTBEAT)"
        );
        self.cfg.identity.set(sys);
        self.identity_learned = true;
        self.update_status(|s| s.system_id = Some(sys));
        true
    }

    /// A received frame with the daemon's own component id (from any system): dropped,
    /// counted, never recorded, so that nothing received can pass for the daemon's own
    /// output or its own whisker readings. Logged (rate-limited) when it also carries our
    /// system id (impersonation, or a routing loop).
    fn claims_own_id(&mut self, f: &DecodedFrame<MavMessage>) -> bool {
        if f.header.component_id != self.cfg.component_id {
            return false;
        }
        inc(&self.counters.rx_own_component);
        let sys = f.header.system_id.min(255) as u8;
        if self.cfg.identity.get().is_none_or(|s| s == sys) {
            if let Some(suppressed) = self.own_id_log.allow(self.now_us().max(0) as u64) {
                tracing::warn!(
                    endpoint = %self.cfg.endpoint,
                    system = f.header.system_id,
                    component = f.header.component_id,
                    msg = f.msg.message_name(),
                    suppressed,
                    "dropped a received frame that carries the daemon's own ids"
                );
            }
        }
        true
    }

    /// Takes `info` as the autopilot: our system id follows it unless configured, and its
    /// stream requests and parameter read start over.
    async fn select(
        &mut self,
        info: AutopilotInfo,
        rx_us: i64,
        request_streams: bool,
        rates: StreamRates,
        t: &mut AnyTransport,
    ) -> Result<(), ()> {
        self.autopilot = Some(info);
        self.selected_at_us = rx_us;
        if self.cfg.identity.get().is_none() || self.identity_learned {
            self.cfg.identity.set(info.system_id);
            self.identity_learned = true;
        }
        self.param_reader = (self.cfg.read_params && !matches!(info.kind, Autopilot::Other(_)))
            .then(|| ParamReader::new(info.kind, self.cfg.params));
        self.requester = request_streams
            .then(|| StreamRequester::new(stream_set(info.kind, &rates), self.cfg.requester));
        let our = self.cfg.identity.get();
        self.update_status(|s| {
            s.autopilot = Some(info);
            s.system_id = our;
        });
        self.emit(LinkEvent::AutopilotDetected(info));
        // Say hello at once so the autopilot knows our address (udpin peers).
        self.send(t, &outputs::heartbeat()).await
    }

    /// An input stream from the flight controller `(sys, comp)`: if it is not the selected
    /// autopilot and that one has sent no input stream for
    /// [`AUTOPILOT_RESELECT_AFTER_US`] (since it was selected, if it never did), it becomes
    /// the autopilot: a rogue or stale HEARTBEAT heard first cannot capture the link's
    /// identity, stream requests and parameter read (the frontend re-selects the source
    /// of its inputs by the same rule).
    async fn reselect_if_silent(
        &mut self,
        sys: u8,
        comp: u8,
        rx_us: i64,
        request_streams: bool,
        rates: StreamRates,
        t: &mut AnyTransport,
    ) -> Result<(), ()> {
        let Some(c) = self.candidates.iter_mut().find(|c| c.is(sys, comp)) else {
            return Ok(());
        };
        c.last_input_us = Some(rx_us);
        let new = c.info;
        let Some(cur) = self.autopilot else {
            return Ok(());
        };
        if (cur.system_id, cur.component_id) == (sys, comp) {
            return Ok(());
        }
        let cur_last = self
            .candidates
            .iter()
            .find(|c| c.is(cur.system_id, cur.component_id))
            .and_then(|c| c.last_input_us)
            .unwrap_or(self.selected_at_us);
        if rx_us.saturating_sub(cur_last) <= AUTOPILOT_RESELECT_AFTER_US as i64 {
            return Ok(());
        }
        tracing::warn!(
            old_system_id = cur.system_id,
            old_component_id = cur.component_id,
            system_id = sys,
            component_id = comp,
            kind = %new.kind,
            "autopilot re-selected: the one heard first sends no input streams"
        );
        inc(&self.counters.autopilot_reselections);
        self.select(new, rx_us, request_streams, rates, t).await
    }

    async fn on_message(
        &mut self,
        sys: u8,
        comp: u8,
        msg: &MavMessage,
        rx_us: i64,
        t: &mut AnyTransport,
    ) -> Result<(), ()> {
        let (cfg_sys, cfg_comp, request_streams, rates) = match &self.cfg.role {
            LinkRole::Autopilot {
                system_id,
                component_id,
                request_streams,
                rates,
                ..
            } => (*system_id, *component_id, *request_streams, *rates),
            LinkRole::Output => {
                // Output links only count what they receive.
                inc(&self.counters.rx_ignored_source);
                return Ok(());
            }
        };
        if let MavMessage::HEARTBEAT(hb) = msg {
            let matches = cfg_sys.is_none_or(|s| s == sys) && cfg_comp.is_none_or(|c| c == comp);
            let known = self.candidates.iter().any(|c| c.is(sys, comp));
            // A full table keeps the ones heard first (a flood of ids cannot push out the
            // autopilot).
            if is_flight_controller(hb)
                && matches
                && !known
                && self.candidates.len() < MAX_CANDIDATES
            {
                let info = AutopilotInfo {
                    system_id: sys,
                    component_id: comp,
                    kind: Autopilot::from_mav_autopilot(hb.autopilot as u8),
                };
                self.candidates.push(Candidate {
                    info,
                    last_input_us: None,
                });
                if self.autopilot.is_none() {
                    tracing::info!(system_id = sys, component_id = comp, kind = %info.kind, "autopilot detected");
                    self.select(info, rx_us, request_streams, rates, t).await?;
                }
            }
        } else if is_input_stream(msg) {
            self.reselect_if_silent(sys, comp, rx_us, request_streams, rates, t)
                .await?;
        }
        let ap = self.autopilot;
        let from_autopilot = ap.is_some_and(|a| a.system_id == sys && a.component_id == comp);
        let extra: &[SourceId] = match &self.cfg.role {
            LinkRole::Autopilot { extra_sources, .. } => extra_sources,
            LinkRole::Output => &[],
        };
        let from_extra = extra.iter().any(|s| {
            s.component_id == comp
                && match s.system_id {
                    Some(x) => x == sys,
                    None => ap.is_some_and(|a| a.system_id == sys),
                }
        });
        if !from_autopilot && !from_extra {
            inc(&self.counters.rx_ignored_source);
            return Ok(());
        }
        if from_autopilot {
            if let (MavMessage::PARAM_VALUE(p), Some(reader)) = (msg, self.param_reader.as_mut()) {
                if reader.on_param_value(p).is_some() {
                    inc(&self.counters.params_read);
                }
            }
            if let Some(req) = self.requester.as_mut() {
                req.on_message(msg.message_id(), rx_us);
                if let MavMessage::COMMAND_ACK(ack) = msg {
                    let ours = self
                        .cfg
                        .identity
                        .get()
                        .is_some_and(|s| s == ack.target_system)
                        && (ack.target_component == self.cfg.component_id
                            || ack.target_component == 0);
                    if ours {
                        req.on_ack(ack.command as u16, ack.result as u8, rx_us);
                    }
                }
            }
        }
        match self.decoder.decode(comp, msg, rx_us) {
            DecodeOutcome::Event(e) => {
                inc(&self.counters.inputs);
                self.emit(LinkEvent::Input(e));
            }
            DecodeOutcome::Rejected(r) => inc(&self.counters.input_rejects[r.index()]),
            DecodeOutcome::Superseded => inc(&self.counters.inputs_superseded),
            DecodeOutcome::Buffered | DecodeOutcome::NotInput => {}
        }
        for (component_id, why) in self.decoder.take_clock_resets() {
            inc(&self.counters.clock_resets);
            if ap.is_some_and(|a| a.component_id == component_id) {
                tracing::warn!(
                    component_id,
                    ?why,
                    "autopilot clock reset (reboot?): re-requesting streams"
                );
                if let Some(req) = self.requester.as_mut() {
                    req.restart();
                }
            }
            self.emit(LinkEvent::ClockReset { component_id, why });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::inputs::{Imu, RejectReason};
    use crate::link::streams::msg_id;
    use tokio::net::UdpSocket;
    use tokio::time::timeout;

    const T: Duration = Duration::from_secs(20);

    /// A tiny MAVLink peer on a UDP socket (an autopilot or a GCS).
    struct Peer {
        sock: UdpSocket,
        dec: FrameDecoder,
        seq: u8,
        to: Option<SocketAddr>,
    }

    impl Peer {
        async fn new() -> Self {
            Self {
                sock: UdpSocket::bind("127.0.0.1:0").await.unwrap(),
                dec: FrameDecoder::new(),
                seq: 0,
                to: None,
            }
        }
        fn endpoint(&self) -> Endpoint {
            format!("udpout:{}", self.sock.local_addr().unwrap())
                .parse()
                .unwrap()
        }
        fn frame(&mut self, sys: u8, comp: u8, msg: &MavMessage) -> Vec<u8> {
            let h = MavHeader {
                system_id: u32::from(sys),
                component_id: comp,
                sequence: self.seq,
            };
            self.seq = self.seq.wrapping_add(1);
            encode_v2(h, msg)
        }
        async fn send_raw(&self, bytes: &[u8]) {
            self.sock.send_to(bytes, self.to.unwrap()).await.unwrap();
        }
        async fn send(&mut self, sys: u8, comp: u8, msg: &MavMessage) {
            let f = self.frame(sys, comp, msg);
            self.send_raw(&f).await;
        }
        async fn recv(&mut self) -> (MavHeader, MavMessage) {
            let f = self.recv_frame().await;
            (f.header, f.msg)
        }
        async fn recv_frame(&mut self) -> DecodedFrame<MavMessage> {
            let mut buf = [0u8; 2048];
            loop {
                if let Some(Decoded::Frame(f)) = self.dec.next_frame::<MavMessage>() {
                    return f;
                }
                let (n, from) = self.sock.recv_from(&mut buf).await.unwrap();
                self.to.get_or_insert(from);
                self.dec.push(&buf[..n]);
            }
        }
        /// Next message for which `f` returns Some.
        async fn recv_map<R>(
            &mut self,
            mut f: impl FnMut(&MavHeader, &MavMessage) -> Option<R>,
        ) -> R {
            loop {
                let (h, m) = self.recv().await;
                if let Some(r) = f(&h, &m) {
                    return r;
                }
            }
        }
    }

    fn fc_heartbeat(autopilot: d::MavAutopilot) -> MavMessage {
        MavMessage::HEARTBEAT(d::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: d::MavType::MAV_TYPE_HEXAROTOR,
            autopilot,
            base_mode: d::MavModeFlag::empty(),
            system_status: d::MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn scaled_imu(t_ms: u32, zacc_mg: i16) -> MavMessage {
        MavMessage::SCALED_IMU(d::SCALED_IMU_DATA {
            time_boot_ms: t_ms,
            zacc: zacc_mg,
            ..Default::default()
        })
    }

    /// A link listening on `udpin:127.0.0.1:0` and a peer that knows its address.
    async fn udpin_link(cfg: impl FnOnce(&mut LinkConfig)) -> (LinkHandle, Peer) {
        let mut c = LinkConfig::autopilot("udpin:127.0.0.1:0".parse().unwrap());
        cfg(&mut c);
        let link = spawn(c);
        let mut st = link.status_watch();
        let addr = timeout(T, st.wait_for(|s| s.local_addr.is_some()))
            .await
            .unwrap()
            .unwrap()
            .local_addr
            .unwrap();
        let mut peer = Peer::new().await;
        peer.to = Some(addr);
        (link, peer)
    }

    async fn next_input(link: &mut LinkHandle) -> InputEvent {
        loop {
            match timeout(T, link.events.recv()).await.unwrap().unwrap() {
                LinkEvent::Input(e) => return e,
                _ => continue,
            }
        }
    }

    /// The next HEARTBEAT the peer receives.
    async fn next_heartbeat(peer: &mut Peer) -> DecodedFrame<MavMessage> {
        timeout(T, async {
            loop {
                let f = peer.recv_frame().await;
                if matches!(f.msg, MavMessage::HEARTBEAT(_)) {
                    return f;
                }
            }
        })
        .await
        .unwrap()
    }

    #[tokio::test(start_paused = true)]
    async fn learns_sysid_and_sends_heartbeat_at_1hz() {
        let (mut link, mut ap) = udpin_link(|c| {
            if let LinkRole::Autopilot {
                request_streams, ..
            } = &mut c.role
            {
                *request_streams = false;
            }
        })
        .await;
        // A GCS output sharing the identity.
        let mut gcs = Peer::new().await;
        let out = spawn(LinkConfig::output(gcs.endpoint(), link.identity()));
        tokio::time::sleep(Duration::from_millis(2500)).await;
        // No identity yet: nothing sent, heartbeats counted as dropped.
        assert_eq!(link.counters().tx_frames, 0);
        assert!(link.counters().tx_dropped_no_identity >= 2);
        assert!(out.counters().tx_dropped_no_identity >= 2);

        ap.send(42, 1, &fc_heartbeat(d::MavAutopilot::MAV_AUTOPILOT_PX4))
            .await;
        let info = loop {
            if let LinkEvent::AutopilotDetected(i) =
                timeout(T, link.events.recv()).await.unwrap().unwrap()
            {
                break i;
            }
        };
        assert_eq!(
            info,
            AutopilotInfo {
                system_id: 42,
                component_id: 1,
                kind: Autopilot::Px4
            }
        );
        assert_eq!(link.status().system_id, Some(42));
        // HEARTBEATs from (42, 191), onboard controller, invalid autopilot, 1 s apart.
        let mut times = Vec::new();
        while times.len() < 6 {
            let (h, m) = timeout(T, ap.recv()).await.unwrap();
            if let MavMessage::HEARTBEAT(hb) = m {
                assert_eq!((h.system_id, h.component_id), (42, 191));
                assert_eq!(hb.mavtype, d::MavType::MAV_TYPE_ONBOARD_CONTROLLER);
                assert_eq!(hb.autopilot, d::MavAutopilot::MAV_AUTOPILOT_INVALID);
                times.push(Instant::now());
            }
        }
        // The first is the immediate hello on detection; then the 1 Hz schedule.
        for w in times[1..].windows(2) {
            let dt = w[1] - w[0];
            assert!(
                (dt.as_secs_f64() - 1.0).abs() < 0.01,
                "heartbeat interval {dt:?}"
            );
        }
        // The GCS output follows the learned id.
        let (h, _) = timeout(
            T,
            gcs.recv_map(|h, m| matches!(m, MavMessage::HEARTBEAT(_)).then_some(*h)),
        )
        .await
        .map(|h| (h, ()))
        .unwrap();
        assert_eq!((h.system_id, h.component_id), (42, 191));
        // Fan-out: one message to both.
        let mut fan = OutputFanout::new();
        fan.add(link.sender());
        fan.add(out.sender());
        assert_eq!(
            fan.send(&outputs::wind(&nalgebra::Vector3::new(0.0, 2.0, 0.0))),
            2
        );
        for p in [&mut ap, &mut gcs] {
            let dir = timeout(
                T,
                p.recv_map(|_, m| match m {
                    MavMessage::WIND(w) => Some(w.direction),
                    _ => None,
                }),
            )
            .await
            .unwrap();
            assert!((dir - 270.0).abs() < 1e-3);
        }
        out.shutdown().await;
        link.shutdown().await;
    }

    #[tokio::test(start_paused = true)]
    async fn set_message_interval_retried_until_ack() {
        let (link, mut ap) = udpin_link(|c| {
            if let LinkRole::Autopilot { rates, .. } = &mut c.role {
                rates.odometry_hz = 25.0;
            }
        })
        .await;
        ap.send(
            7,
            1,
            &fc_heartbeat(d::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA),
        )
        .await;
        let cmd = |h: &MavHeader, m: &MavMessage| match m {
            MavMessage::COMMAND_LONG(c) => {
                assert_eq!((h.system_id, h.component_id), (7, 191));
                assert_eq!((c.target_system, c.target_component), (7, 1));
                assert_eq!(c.command, d::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
                Some((c.param1, c.param2, c.confirmation, Instant::now()))
            }
            _ => None,
        };
        // ArduPilot's first stream: ATTITUDE (30) at 25 Hz = 40 000 µs; ignored twice.
        let a = timeout(T, ap.recv_map(cmd)).await.unwrap();
        let b = timeout(T, ap.recv_map(cmd)).await.unwrap();
        let c = timeout(T, ap.recv_map(cmd)).await.unwrap();
        assert_eq!((a.0, a.1, a.2), (30.0, 40_000.0, 0));
        assert_eq!((b.0, b.2, c.0, c.2), (30.0, 1, 30.0, 2));
        let retry = (b.3 - a.3).as_secs_f64();
        assert!((retry - 1.5).abs() < 0.11, "retry period {retry}");
        let ack = MavMessage::COMMAND_ACK(d::COMMAND_ACK_DATA {
            command: d::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            result: d::MavResult::MAV_RESULT_ACCEPTED,
            target_system: 7,
            target_component: 191,
            ..Default::default()
        });
        ap.send(7, 1, &ack).await;
        // Next stream goes out right after the ACK: LOCAL_POSITION_NED (32), first try.
        let n = timeout(T, ap.recv_map(cmd)).await.unwrap();
        assert_eq!((n.0, n.1, n.2), (32.0, 40_000.0, 0));
        assert!((n.3 - c.3).as_secs_f64() < 0.25);
        let st = link.status();
        assert!(
            st.streams
                .contains(&(msg_id::ATTITUDE, StreamState::Accepted, 0.0)),
            "{st:?}"
        );
        link.shutdown().await;
    }

    #[tokio::test(start_paused = true)]
    async fn foreign_sources_ignored_extra_source_accepted() {
        let (mut link, mut ap) = udpin_link(|c| {
            if let LinkRole::Autopilot {
                extra_sources,
                request_streams,
                ..
            } = &mut c.role
            {
                *request_streams = false;
                extra_sources.push(SourceId {
                    system_id: None,
                    component_id: 158,
                });
            }
        })
        .await;
        // A GCS heartbeat first: not a flight controller, not adopted.
        let gcs_hb = MavMessage::HEARTBEAT(d::HEARTBEAT_DATA {
            mavtype: d::MavType::MAV_TYPE_GCS,
            autopilot: d::MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..Default::default()
        });
        ap.send(255, 190, &gcs_hb).await;
        ap.send(42, 1, &fc_heartbeat(d::MavAutopilot::MAV_AUTOPILOT_PX4))
            .await;
        ap.send(43, 1, &scaled_imu(10, 111)).await; // other system
        ap.send(42, 2, &scaled_imu(20, 222)).await; // other component
        ap.send(42, 1, &scaled_imu(30, -1000)).await; // the autopilot
        let whisker = MavMessage::WHISKER_RAW(d::WHISKER_RAW_DATA {
            time_usec: 5_000,
            bz: 1234.0,
            sensor_id: 1,
            status: d::WhiskerStatus::WHISKER_STATUS_OK,
            ..Default::default()
        });
        ap.send(42, 158, &whisker).await; // the configured bridge component
        ap.send(43, 158, &whisker).await; // same component, other system
        let InputEvent::Imu(Imu {
            accel_b,
            remote_time_us,
            ..
        }) = next_input(&mut link).await
        else {
            panic!("expected the autopilot's IMU first")
        };
        assert_eq!(remote_time_us, 30_000);
        assert!((accel_b.z + 9.80665).abs() < 1e-9);
        let InputEvent::Whisker(w) = next_input(&mut link).await else {
            panic!("expected the bridge's whisker reading")
        };
        assert_eq!(
            (w.sensor_id, w.component_id, w.b_chip_ut.z),
            (1, 158, 1234.0)
        );
        // Nothing else gets through.
        ap.send(42, 1, &scaled_imu(40, 0)).await;
        let InputEvent::Imu(i) = next_input(&mut link).await else {
            panic!()
        };
        assert_eq!(i.remote_time_us, 40_000);
        let c = link.counters();
        assert_eq!(c.inputs, 3);
        assert_eq!(c.rx_ignored_source, 4); // GCS heartbeat, (43,1), (42,2), (43,158)
        assert_eq!(c.rx_frames, 8);
        link.shutdown().await;
    }

    /// A rogue HEARTBEAT (system 42) heard first captures the link only until the real
    /// autopilot has streamed inputs for 2 s while the rogue sent none: then the link's
    /// system id, HEARTBEAT and stream requests follow the real one, and the rogue's
    /// streams afterwards do not take it back.
    #[tokio::test(start_paused = true)]
    async fn rogue_heartbeat_first_then_the_streaming_autopilot_is_selected() {
        let (mut link, mut ap) = udpin_link(|c| c.read_params = false).await;
        ap.send(42, 1, &fc_heartbeat(d::MavAutopilot::MAV_AUTOPILOT_PX4))
            .await;
        let first = timeout(T, async {
            loop {
                if let LinkEvent::AutopilotDetected(i) = link.events.recv().await.unwrap() {
                    return i;
                }
            }
        })
        .await
        .unwrap();
        assert_eq!((first.system_id, first.component_id), (42, 1));
        assert_eq!(link.identity().get(), Some(42));
        let t0 = Instant::now();
        ap.send(
            1,
            1,
            &fc_heartbeat(d::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA),
        )
        .await;
        // The real autopilot streams its IMU at 10 Hz; the rogue nothing.
        let mut k = 0u32;
        let second = timeout(T, async {
            loop {
                k += 1;
                ap.send(1, 1, &scaled_imu(k * 100, -1000)).await;
                tokio::time::sleep(Duration::from_millis(100)).await;
                while let Ok(ev) = link.events.try_recv() {
                    if let LinkEvent::AutopilotDetected(i) = ev {
                        return i;
                    }
                }
            }
        })
        .await
        .unwrap();
        let after = t0.elapsed();
        assert_eq!((second.system_id, second.component_id), (1, 1));
        assert_eq!(second.kind, Autopilot::ArduPilot);
        assert!(
            after > Duration::from_secs(2) && after < Duration::from_millis(2400),
            "{after:?}"
        );
        assert_eq!(link.identity().get(), Some(1));
        assert_eq!(link.status().autopilot, Some(second));
        // Our HEARTBEAT and the stream requests now go out as system 1 to system 1.
        let cmd = ap
            .recv_map(|h, m| match m {
                MavMessage::COMMAND_LONG(c) if h.system_id == 1 => Some(c.target_system),
                _ => None,
            })
            .await;
        assert_eq!(cmd, 1);
        // Its inputs are the link's; the rogue streaming now does not take the link back.
        for j in 0..30u32 {
            ap.send(42, 1, &scaled_imu(j * 100, 0)).await;
            ap.send(1, 1, &scaled_imu((k + j) * 100, -1000)).await;
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let c = link.counters();
        assert_eq!(c.autopilot_reselections, 1);
        assert_eq!(link.status().autopilot, Some(second));
        assert!(c.inputs >= 30, "{c:?}");
        link.shutdown().await;
    }

    /// WHISKER_RAW and HEARTBEAT claiming the daemon's component id (its own system, or
    /// another): dropped before anything else, counted, not handed to the recorder, even
    /// with the daemon's own component configured as an extra source.
    #[tokio::test(start_paused = true)]
    async fn frames_with_our_component_id_are_dropped_unrecorded() {
        let (mut link, mut ap) = udpin_link(|c| {
            if let LinkRole::Autopilot {
                extra_sources,
                request_streams,
                ..
            } = &mut c.role
            {
                *request_streams = false;
                extra_sources.push(SourceId {
                    system_id: None,
                    component_id: DEFAULT_COMPONENT_ID,
                });
            }
            c.forward_frames = true;
        })
        .await;
        let whisker = MavMessage::WHISKER_RAW(d::WHISKER_RAW_DATA {
            time_usec: 5_000,
            bz: 1234.0,
            sensor_id: 1,
            status: d::WhiskerStatus::WHISKER_STATUS_OK,
            ..Default::default()
        });
        let own_hb = MavMessage::HEARTBEAT(d::HEARTBEAT_DATA {
            mavtype: d::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: d::MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..Default::default()
        });
        ap.send(42, 1, &fc_heartbeat(d::MavAutopilot::MAV_AUTOPILOT_PX4))
            .await;
        for sys in [42, 7] {
            ap.send(sys, DEFAULT_COMPONENT_ID, &whisker).await;
            ap.send(sys, DEFAULT_COMPONENT_ID, &own_hb).await;
        }
        ap.send(42, 1, &scaled_imu(30, -1000)).await;
        let mut received = Vec::new();
        let imu = timeout(T, async {
            loop {
                match link.events.recv().await.unwrap() {
                    LinkEvent::Received(r) => {
                        received.push((r.header.system_id, r.header.component_id))
                    }
                    LinkEvent::Input(e) => return e,
                    _ => {}
                }
            }
        })
        .await
        .unwrap();
        assert!(matches!(imu, InputEvent::Imu(i) if i.remote_time_us == 30_000));
        assert_eq!(received, vec![(42, 1), (42, 1)]);
        let c = link.counters();
        assert_eq!(c.rx_own_component, 4);
        assert_eq!(c.rx_frames, 6);
        assert_eq!(c.inputs, 1);
        assert_eq!(c.rx_ignored_source, 0);
        link.shutdown().await;
    }

    #[tokio::test(start_paused = true)]
    async fn signed_only_link_drops_every_unsigned_wrong_key_and_replayed_frame() {
        use crate::link::signing::SigningKey;
        let key = SigningKey::from_bytes([0x5a; 32]);
        let setup = |key: &SigningKey, link_id| SigningSetup {
            key: key.clone(),
            link_id,
            signed_only: true,
        };
        let (mut link, mut ap) = udpin_link(|c| {
            if let LinkRole::Autopilot {
                request_streams, ..
            } = &mut c.role
            {
                *request_streams = false;
            }
            c.forward_frames = true;
            c.signing = Some(setup(&key, 0));
        })
        .await;
        // The autopilot signs with the same key; a spoofer with another one, from another
        // address.
        let mut autopilot = LinkSigning::new(&setup(&key, 2));
        let mut spoofer = LinkSigning::new(&setup(&SigningKey::from_bytes([0xa5; 32]), 2));
        let mut spoof = Peer::new().await;
        spoof.to = ap.to;
        let h = |seq: u32| MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq as u8,
        };
        let hb = autopilot.encode(h(0), &fc_heartbeat(d::MavAutopilot::MAV_AUTOPILOT_PX4));
        ap.send_raw(&hb).await;
        // What the link sends is signed with its link id and verifies under the key (and
        // not under another).
        let f = next_heartbeat(&mut ap).await;
        assert_eq!(f.raw[2] & 1, 1, "unsigned HEARTBEAT sent");
        assert_eq!(f.raw[f.raw.len() - 13], 0, "link id");
        assert_eq!(
            LinkSigning::new(&setup(&key, 9)).check(&f.raw),
            Verdict::Accepted
        );
        assert_eq!(spoofer.check(&f.raw), Verdict::BadSignature);
        // Rounds of one datagram each from the autopilot: its next IMU frame (t = i ms),
        // then an unsigned one, a MAVLink 1 one, one signed with another key, the previous
        // round's good frame again, one with the daemon's own ids signed with the key and
        // this round's good frame again (t ≥ 1000 s on every bad one). Between rounds,
        // the spoofer's datagram of the same bad frames from its own address.
        const N: u32 = 100;
        let mut prev: Option<Vec<u8>> = None;
        let mut sent_good = vec![hb];
        let mut recorded = Vec::new();
        // The next IMU input; the frames handed to the recorder meanwhile are kept.
        async fn next_imu(link: &mut LinkHandle, recorded: &mut Vec<Vec<u8>>) -> u64 {
            loop {
                match timeout(T, link.events.recv()).await.unwrap().unwrap() {
                    LinkEvent::Received(r) => recorded.push(r.raw),
                    LinkEvent::Input(InputEvent::Imu(i)) => return i.remote_time_us,
                    _ => {}
                }
            }
        }
        let own = MavHeader {
            system_id: 1,
            component_id: DEFAULT_COMPONENT_ID,
            sequence: 0,
        };
        for i in 1..=N {
            let good = autopilot.encode(h(i), &scaled_imu(i, -1000));
            let bad_t = 1_000_000 + i;
            let mut v1 = Vec::new();
            mavlink_core::write_v1_msg(&mut v1, h(i), &scaled_imu(bad_t, 0)).unwrap();
            let bad = [
                encode_v2(h(i), &scaled_imu(bad_t, 0)),
                v1,
                spoofer.encode(h(i), &scaled_imu(bad_t, 0)),
            ]
            .concat();
            spoof.send_raw(&bad).await;
            let mut datagram = [good.clone(), bad].concat();
            if let Some(p) = &prev {
                datagram.extend_from_slice(p);
            }
            datagram.extend_from_slice(&autopilot.encode(own, &scaled_imu(bad_t, 0)));
            datagram.extend_from_slice(&good);
            ap.send_raw(&datagram).await;
            assert_eq!(
                next_imu(&mut link, &mut recorded).await,
                u64::from(i) * 1000
            );
            sent_good.push(good.clone());
            prev = Some(good);
        }
        // A last good frame: nothing bad is queued before it.
        let last = autopilot.encode(h(0), &scaled_imu(N + 1, -1000));
        ap.send_raw(&last).await;
        assert_eq!(
            next_imu(&mut link, &mut recorded).await,
            u64::from(N + 1) * 1000
        );
        sent_good.push(last);
        let n = u64::from(N);
        let c = link.counters();
        assert_eq!(c.inputs, n + 1);
        // Each round: 2 + 2 unsigned, 1 + 1 wrong key, 1 (none in the first) + 1 replays.
        assert_eq!(c.rx_unsigned, 4 * n);
        assert_eq!(c.rx_bad_signature, 2 * n);
        assert_eq!(c.rx_replayed, 2 * n - 1);
        assert_eq!(c.rx_signing_rejects(), 8 * n - 1);
        assert_eq!(c.rx_own_component, n);
        assert_eq!(c.rx_frames, 10 * n + 1);
        assert_eq!(c.rx_ignored_source, 0);
        // Only the accepted frames reach the recorder, each once, byte for byte.
        assert_eq!(recorded, sent_good);
        // The spoofer's datagrams do not take the link's replies: after one more, read
        // by the link, they still go to the autopilot, and none went to the spoofer.
        let mut v1 = Vec::new();
        mavlink_core::write_v1_msg(&mut v1, h(0), &scaled_imu(0, 0)).unwrap();
        spoof.send_raw(&v1).await;
        timeout(T, async {
            while link.counters().rx_unsigned == 4 * n {
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        })
        .await
        .unwrap();
        next_heartbeat(&mut ap).await;
        let mut buf = [0u8; 512];
        assert!(spoof.sock.try_recv_from(&mut buf).is_err());
        link.shutdown().await;
    }

    /// An autopilot whose signing clock is far behind (no GPS time yet): its frames are
    /// stale to the daemon, but the daemon still learns its system id from the signed
    /// HEARTBEAT and sends its own; once the autopilot has caught up, it is detected.
    #[tokio::test(start_paused = true)]
    async fn autopilot_with_a_signing_clock_behind_catches_up() {
        use crate::link::signing::{encode_signed, ticks_now, SigningKey, NEW_STREAM_WINDOW};
        let key = SigningKey::from_bytes([0x33; 32]);
        let (mut link, mut ap) = udpin_link(|c| {
            if let LinkRole::Autopilot {
                request_streams, ..
            } = &mut c.role
            {
                *request_streams = false;
            }
            c.read_params = false;
            c.signing = Some(SigningSetup {
                key: key.clone(),
                link_id: 0,
                signed_only: true,
            });
        })
        .await;
        let h = MavHeader {
            system_id: 7,
            component_id: 1,
            sequence: 0,
        };
        let hb = fc_heartbeat(d::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        // A day behind; a ground station's stale HEARTBEAT does not give the id.
        let behind = ticks_now() - 24 * 60 * NEW_STREAM_WINDOW;
        let gcs = MavMessage::HEARTBEAT(d::HEARTBEAT_DATA {
            mavtype: d::MavType::MAV_TYPE_GCS,
            autopilot: d::MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..Default::default()
        });
        let gcs_h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        ap.send_raw(&encode_signed(&key, 1, behind, gcs_h, &gcs))
            .await;
        tokio::time::sleep(Duration::from_millis(1500)).await;
        assert_eq!(link.identity().get(), None);
        ap.send_raw(&encode_signed(&key, 1, behind + 1, h, &hb))
            .await;
        // Our signed HEARTBEAT, as system 7, at once; the autopilot is not detected yet.
        let f = timeout(T, ap.recv_frame()).await.unwrap();
        assert!(matches!(f.msg, MavMessage::HEARTBEAT(_)));
        assert_eq!(f.header.system_id, 7);
        assert_eq!(f.raw[2] & 1, 1);
        assert_eq!(link.status().autopilot, None);
        let c = link.counters();
        assert_eq!(c.rx_replayed, 2);
        // The autopilot takes our timestamp (as the MAVLink C library does): its next
        // frames are current and accepted.
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&f.raw[f.raw.len() - 12..f.raw.len() - 6]);
        let caught_up = u64::from_le_bytes(ts) + 1;
        ap.send_raw(&encode_signed(&key, 1, caught_up, h, &hb))
            .await;
        let info = timeout(T, async {
            loop {
                if let LinkEvent::AutopilotDetected(i) = link.events.recv().await.unwrap() {
                    return i;
                }
            }
        })
        .await
        .unwrap();
        assert_eq!((info.system_id, info.component_id), (7, 1));
        assert_eq!(link.counters().rx_replayed, 2);
        link.shutdown().await;
    }

    #[tokio::test(start_paused = true)]
    async fn corrupt_and_truncated_frames_counted_and_skipped() {
        let (mut link, mut ap) = udpin_link(|c| {
            if let LinkRole::Autopilot {
                request_streams, ..
            } = &mut c.role
            {
                *request_streams = false;
            }
        })
        .await;
        ap.send(1, 1, &fc_heartbeat(d::MavAutopilot::MAV_AUTOPILOT_PX4))
            .await;
        // One datagram: a corrupt IMU frame followed by a good one.
        let mut bad = ap.frame(1, 1, &scaled_imu(100, 500));
        bad[14] ^= 0xFF;
        let good = ap.frame(1, 1, &scaled_imu(110, -1000));
        ap.send_raw(&[bad, good].concat()).await;
        // A datagram cut short, then a good frame in the next one.
        let cut = ap.frame(1, 1, &scaled_imu(120, 0));
        ap.send_raw(&cut[..cut.len() - 5]).await;
        // An unknown message id between good frames.
        ap.send_raw(&[0xFD, 1, 0, 0, 0, 1, 1, 0x11, 0x22, 0x33, 0x00, 0xAB, 0xCD])
            .await;
        ap.send(1, 1, &scaled_imu(130, 1000)).await;
        let mut got = Vec::new();
        while got.len() < 2 {
            if let InputEvent::Imu(i) = next_input(&mut link).await {
                got.push((i.remote_time_us, i.accel_b.z));
            }
        }
        assert_eq!(got[0].0, 110_000);
        assert!((got[0].1 + 9.80665).abs() < 1e-9);
        assert_eq!(got[1].0, 130_000);
        let c = link.counters();
        assert_eq!(c.rx_crc_errors, 1);
        assert_eq!(c.rx_truncated, 1);
        assert_eq!(c.rx_unknown_id, 1);
        assert_eq!(c.reconnects, 0); // UDP never reconnects
        assert!(link.status().connected);
        link.shutdown().await;
    }

    #[tokio::test(start_paused = true)]
    async fn invalid_inputs_rejected_and_counted() {
        let (mut link, mut ap) = udpin_link(|c| {
            if let LinkRole::Autopilot {
                request_streams, ..
            } = &mut c.role
            {
                *request_streams = false;
            }
        })
        .await;
        ap.send(1, 1, &fc_heartbeat(d::MavAutopilot::MAV_AUTOPILOT_PX4))
            .await;
        let odo = MavMessage::ODOMETRY(d::ODOMETRY_DATA {
            time_usec: 1_000,
            q: [0.0; 4],
            frame_id: d::MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: d::MavFrame::MAV_FRAME_BODY_FRD,
            ..Default::default()
        });
        ap.send(1, 1, &odo).await;
        ap.send(1, 1, &scaled_imu(5, 0)).await;
        next_input(&mut link).await;
        let c = link.counters();
        assert_eq!(c.rejects(RejectReason::BadQuaternion), 1);
        assert_eq!(c.inputs, 1);
        link.shutdown().await;
    }

    #[tokio::test]
    async fn tcp_peer_drop_reconnects_with_backoff() {
        use tokio::io::AsyncWriteExt;
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let mut cfg = LinkConfig::autopilot(format!("tcpout:{addr}").parse().unwrap());
        cfg.backoff_initial = Duration::from_millis(200);
        cfg.backoff_max = Duration::from_secs(2);
        let mut link = spawn(cfg);
        let mut peer = Peer::new().await; // only for framing helpers
                                          // Session 1: a heartbeat (valid frame resets the back-off), then drop.
        let (mut s, _) = timeout(T, listener.accept()).await.unwrap().unwrap();
        let hb = peer.frame(3, 1, &fc_heartbeat(d::MavAutopilot::MAV_AUTOPILOT_PX4));
        s.write_all(&hb).await.unwrap();
        loop {
            if let LinkEvent::AutopilotDetected(_) =
                timeout(T, link.events.recv()).await.unwrap().unwrap()
            {
                break;
            }
        }
        drop(s);
        let t_drop1 = std::time::Instant::now();
        // Session 2: accepted after ≥ 200 ms; dropped at once without a frame.
        let (s, _) = timeout(T, listener.accept()).await.unwrap().unwrap();
        let gap1 = t_drop1.elapsed();
        drop(s);
        let t_drop2 = std::time::Instant::now();
        // Session 3: the back-off doubled (no valid frame in session 2): ≥ 400 ms.
        let (mut s, _) = timeout(T, listener.accept()).await.unwrap().unwrap();
        let gap2 = t_drop2.elapsed();
        assert!(gap1 >= Duration::from_millis(200), "{gap1:?}");
        assert!(gap2 >= Duration::from_millis(400), "{gap2:?}");
        assert!(gap2 > gap1);
        // The link works again: an IMU message gets through.
        let imu = peer.frame(3, 1, &scaled_imu(50, -1000));
        s.write_all(&imu).await.unwrap();
        let InputEvent::Imu(i) = next_input(&mut link).await else {
            panic!()
        };
        assert_eq!(i.remote_time_us, 50_000);
        let c = link.counters();
        assert_eq!(c.reconnects, 2);
        assert!(link.status().connected);
        link.shutdown().await;
    }

    #[tokio::test]
    async fn tcpin_accepts_a_peer() {
        use tokio::io::AsyncWriteExt;
        let link = spawn(LinkConfig::autopilot("tcpin:127.0.0.1:0".parse().unwrap()));
        let mut st = link.status_watch();
        let addr = timeout(T, st.wait_for(|s| s.local_addr.is_some()))
            .await
            .unwrap()
            .unwrap()
            .local_addr
            .unwrap();
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        let mut peer = Peer::new().await;
        s.write_all(&peer.frame(9, 1, &fc_heartbeat(d::MavAutopilot::MAV_AUTOPILOT_PX4)))
            .await
            .unwrap();
        let st = timeout(T, st.wait_for(|s| s.autopilot.is_some()))
            .await
            .unwrap()
            .unwrap()
            .clone();
        assert_eq!(st.system_id, Some(9));
        link.shutdown().await;
    }
}

#[cfg(all(test, target_os = "linux"))]
mod serial_tests {
    use super::*;
    use std::io::{Read, Write};
    use std::os::fd::FromRawFd;
    use tokio::time::timeout;

    /// A pseudo-terminal pair: the link opens the slave by path as a serial port, the
    /// test plays the autopilot on the master.
    fn openpty() -> (std::fs::File, std::fs::File, String) {
        let mut master: libc::c_int = -1;
        let mut slave: libc::c_int = -1;
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: openpty writes two fds and a NUL-terminated name into the buffers given.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                name.as_mut_ptr(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(rc, 0, "openpty failed");
        // SAFETY: the name buffer is NUL-terminated by openpty.
        let path = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
            .to_string_lossy()
            .into_owned();
        // SAFETY: both fds were just returned by openpty and are owned here.
        unsafe {
            (
                std::fs::File::from_raw_fd(master),
                std::fs::File::from_raw_fd(slave),
                path,
            )
        }
    }

    #[tokio::test]
    async fn serial_link_over_a_pty() {
        let (mut master, _slave, path) = openpty();
        let ep: Endpoint = format!("serial:{path}:921600").parse().unwrap();
        let link = spawn(LinkConfig::autopilot(ep));
        let hb = MavMessage::HEARTBEAT(d::HEARTBEAT_DATA {
            mavtype: d::MavType::MAV_TYPE_QUADROTOR,
            autopilot: d::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            ..Default::default()
        });
        let frame = encode_v2(
            MavHeader {
                system_id: 5,
                component_id: 1,
                sequence: 0,
            },
            &hb,
        );
        let mut st = link.status_watch();
        timeout(Duration::from_secs(10), st.wait_for(|s| s.connected))
            .await
            .unwrap()
            .unwrap();
        master.write_all(&frame).unwrap();
        let st = timeout(
            Duration::from_secs(10),
            st.wait_for(|s| s.autopilot.is_some()),
        )
        .await
        .unwrap()
        .unwrap()
        .clone();
        assert_eq!(st.autopilot.unwrap().kind, Autopilot::ArduPilot);
        assert_eq!(st.system_id, Some(5));
        // The link answers on the line: its HEARTBEAT from (5, 191) comes out of the master.
        let mut dec = FrameDecoder::new();
        let got = tokio::task::spawn_blocking(move || {
            let mut buf = [0u8; 512];
            loop {
                let n = master.read(&mut buf).unwrap();
                dec.push(&buf[..n]);
                while let Some(d) = dec.next_frame::<MavMessage>() {
                    if let Decoded::Frame(f) = d {
                        if matches!(f.msg, MavMessage::HEARTBEAT(_)) {
                            return f.header;
                        }
                    }
                }
            }
        });
        let h = timeout(Duration::from_secs(10), got)
            .await
            .unwrap()
            .unwrap();
        assert_eq!((h.system_id, h.component_id), (5, 191));
        link.shutdown().await;
    }
}
