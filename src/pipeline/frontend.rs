//! From received MAVLink frames to pipeline inputs: the one decoding path of the live
//! daemon and of the replay, so that a replay of the daemon's recording feeds the pipeline
//! the very same `(arrival, input)` sequence.
//!
//! Times: one timeline for everything, microseconds since the UNIX epoch. The live daemon
//! stamps each frame it receives with that time (derived from its monotonic clock, see
//! `daemon::run`), writes the frame with exactly that stamp into its `.tlog` and hands both
//! to [`Frontend::push_frame`]; the replay hands over the recorded stamps. The link's
//! [`Decoder`] (clock alignment of the autopilot's clock, unit and frame conversion, source
//! preference) is fed these receive times, so the pipeline's inputs are on the same
//! timeline in both cases.
//!
//! Sources: the autopilot is a flight controller (by its HEARTBEAT, matching the configured
//! ids) chosen by what it streams: the first one heard until another one sends input
//! streams while it has sent none for [`RESELECT_AFTER_US`] (a rogue or stale HEARTBEAT
//! heard first cannot capture the daemon; a rebooted autopilot with another id is taken
//! over). Inputs only from the autopilot, from
//! the whisker bridge (whisker source `mavlink`: WHISKER_RAW from
//! `(autopilot system, daemon.whisker_bridge_component)`), and WHISKER_RAW of the daemon's
//! own component (whisker source `i2c`: the sampler's readings as the daemon records
//! them; their `time_usec` is already on the pipeline timeline and is used as is).
//!
//! WHISKER_RAW comes one message per sensor; readings of one sampling cycle (same
//! `time_usec`) are grouped into one [`WhiskerCycle`], emitted when every configured sensor
//! is present, when a reading of another cycle arrives, or when the arrival timeline has
//! moved [`WHISKER_GROUP_TIMEOUT_US`] past the cycle's first reading.

use super::types::*;
use crate::config::{Config, WhiskerSource};
use crate::dialect::{self as d, MavMessage};
use crate::estimator::Odometry;
use crate::link::inputs::{is_input_stream, DecodeOutcome, Decoder, DecoderConfig, InputEvent};

/// A partial whisker cycle is emitted this long after its first reading arrived [µs].
pub const WHISKER_GROUP_TIMEOUT_US: u64 = 10_000;

/// The autopilot is re-selected when it has sent no input stream for this long while
/// another flight controller does [µs].
pub const RESELECT_AFTER_US: u64 = crate::link::inputs::AUTOPILOT_RESELECT_AFTER_US;

/// Flight controllers heard (HEARTBEAT) that could be the autopilot.
const MAX_CANDIDATES: usize = 8;

/// A flight controller heard, and when it last sent an input stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Candidate {
    id: (u8, u8),
    last_input_us: Option<u64>,
}

/// Counters of the frontend.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrontendCounters {
    /// Frames seen.
    pub frames: u64,
    /// Frames from a source that is not an input source.
    pub ignored_source: u64,
    /// Messages rejected by the decoder (counted per reason there).
    pub rejected: u64,
    /// Inputs produced.
    pub inputs: u64,
    /// WHISKER_RAW readings not grouped (duplicate sensor in a cycle, unknown sensor).
    pub whisker_dropped: u64,
    /// Times the autopilot was re-selected (another flight controller streams, the
    /// selected one does not).
    pub reselections: u64,
}

#[derive(Debug, Clone, Copy)]
struct PendingCycle {
    remote_us: u64,
    t_us: u64,
    first_arrival_us: u64,
    from_own: bool,
    cycle: WhiskerCycle,
}

/// The frontend: source filter, decoder and whisker grouping.
#[derive(Debug, Clone)]
pub struct Frontend {
    decoder: Decoder,
    autopilot: Option<(u8, u8)>,
    candidates: [Option<Candidate>; MAX_CANDIDATES],
    cfg_system: Option<u8>,
    cfg_component: Option<u8>,
    own_component: u8,
    bridge_component: u8,
    whisker_source: WhiskerSource,
    whisker_ids: Vec<u8>,
    pending: Option<PendingCycle>,
    counters: FrontendCounters,
}

/// The decoder settings the daemon uses for a configuration (the link task gets the same).
pub fn decoder_config(_cfg: &Config) -> DecoderConfig {
    DecoderConfig {
        raw_imu: crate::link::inputs::RawImuScale::ARDUPILOT,
        ..DecoderConfig::default()
    }
}

impl Frontend {
    /// A frontend for `cfg`.
    pub fn new(cfg: &Config) -> Self {
        let dc = &cfg.daemon;
        Self {
            decoder: Decoder::new(decoder_config(cfg)),
            autopilot: None,
            candidates: [None; MAX_CANDIDATES],
            cfg_system: dc.autopilot_system_id,
            cfg_component: dc.autopilot_component_id,
            own_component: dc.component_id,
            bridge_component: dc.whisker_bridge_component,
            whisker_source: dc.whisker_source,
            whisker_ids: cfg.whiskers.iter().map(|w| w.id).collect(),
            pending: None,
            counters: FrontendCounters::default(),
        }
    }

    /// The autopilot (system, component), once detected.
    pub fn autopilot(&self) -> Option<(u8, u8)> {
        self.autopilot
    }

    /// Counters.
    pub fn counters(&self) -> &FrontendCounters {
        &self.counters
    }

    /// The decoder (for its reject counters).
    pub fn decoder(&self) -> &Decoder {
        &self.decoder
    }

    fn to_pipeline(t_us: i64) -> u64 {
        t_us.max(0) as u64
    }

    /// One frame received at `rx_unix_us` (the `.tlog` timestamp) from `(sys, comp)`;
    /// every input it completes goes to `out(arrival_unix_us, input)`.
    pub fn push_frame(
        &mut self,
        rx_unix_us: u64,
        sys: u8,
        comp: u8,
        msg: &MavMessage,
        out: &mut impl FnMut(u64, Input),
    ) {
        self.counters.frames += 1;
        self.expire(rx_unix_us, out);
        self.select_autopilot(rx_unix_us, sys, comp, msg);
        let is_whisker = matches!(msg, MavMessage::WHISKER_RAW(_));
        let from_autopilot = self.autopilot == Some((sys, comp));
        let from_bridge = is_whisker
            && self.whisker_source == WhiskerSource::Mavlink
            && comp == self.bridge_component
            && self.autopilot.is_some_and(|(s, _)| s == sys);
        let from_own =
            is_whisker && self.whisker_source == WhiskerSource::I2c && comp == self.own_component;
        if from_own {
            if let MavMessage::WHISKER_RAW(m) = msg {
                self.whisker(
                    rx_unix_us,
                    m.time_usec,
                    m.time_usec,
                    true,
                    m.sensor_id,
                    m.status.bits(),
                    [m.bx, m.by, m.bz],
                    out,
                );
            }
            return;
        }
        let accepted = from_bridge || (from_autopilot && !is_whisker);
        if !accepted {
            self.counters.ignored_source += 1;
            return;
        }
        let rx_us = i64::try_from(rx_unix_us).unwrap_or(i64::MAX);
        let ev = match self.decoder.decode(comp, msg, rx_us) {
            DecodeOutcome::Event(e) => e,
            DecodeOutcome::Rejected(_) => {
                self.counters.rejected += 1;
                return;
            }
            _ => return,
        };
        let _ = self.decoder.take_clock_resets();
        let t = Self::to_pipeline(ev.t_us());
        let kind = match ev {
            InputEvent::Odometry(o) => InputKind::Odometry(Odometry {
                p_w: o.p_w,
                q_wb: o.q_wb,
                v_w: o.v_w,
                omega_b: o.omega_b,
            }),
            InputEvent::Imu(i) => InputKind::Imu(ImuSample {
                accel_b: i.accel_b,
                gyro_b: i.gyro_b,
            }),
            InputEvent::Motors(m) => {
                let mut pwm_us = [f32::NAN; MAX_CHANNELS];
                pwm_us.copy_from_slice(&m.pwm_us[..MAX_CHANNELS]);
                InputKind::Motors(MotorPwm { pwm_us })
            }
            InputEvent::Whisker(w) => {
                let b = [
                    w.b_chip_ut.x as f32,
                    w.b_chip_ut.y as f32,
                    w.b_chip_ut.z as f32,
                ];
                self.whisker(
                    rx_unix_us,
                    w.remote_time_us,
                    t,
                    false,
                    w.sensor_id,
                    w.status,
                    b,
                    out,
                );
                return;
            }
        };
        self.counters.inputs += 1;
        out(rx_unix_us, Input { t_us: t, kind });
    }

    /// Keeps the candidates and the selected autopilot up to date with one frame.
    fn select_autopilot(&mut self, rx_us: u64, sys: u8, comp: u8, msg: &MavMessage) {
        let id = (sys, comp);
        let known = self.candidates.iter().flatten().any(|c| c.id == id);
        if !known {
            let MavMessage::HEARTBEAT(hb) = msg else {
                return;
            };
            let is_fc = hb.autopilot != d::MavAutopilot::MAV_AUTOPILOT_INVALID
                && !matches!(
                    hb.mavtype,
                    d::MavType::MAV_TYPE_GCS | d::MavType::MAV_TYPE_ONBOARD_CONTROLLER
                );
            if !(is_fc
                && self.cfg_system.is_none_or(|s| s == sys)
                && self.cfg_component.is_none_or(|c| c == comp))
            {
                return;
            }
            // A full table keeps the ones heard first (a flood of ids cannot push out the
            // autopilot).
            if let Some(slot) = self.candidates.iter_mut().find(|c| c.is_none()) {
                *slot = Some(Candidate {
                    id,
                    last_input_us: None,
                });
            }
            if self.autopilot.is_none() {
                self.autopilot = Some(id);
            }
            return;
        }
        if !is_input_stream(msg) {
            return;
        }
        for c in self.candidates.iter_mut().flatten() {
            if c.id == id {
                c.last_input_us = Some(rx_us);
            }
        }
        if self.autopilot == Some(id) {
            return;
        }
        let current_silent = self
            .candidates
            .iter()
            .flatten()
            .find(|c| Some(c.id) == self.autopilot)
            .is_none_or(|c| {
                c.last_input_us
                    .is_none_or(|t| rx_us.saturating_sub(t) > RESELECT_AFTER_US)
            });
        if current_silent {
            tracing::warn!(
                old = ?self.autopilot,
                new = ?id,
                "autopilot re-selected: the one heard first sends no input streams"
            );
            self.autopilot = Some(id);
            self.counters.reselections += 1;
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn whisker(
        &mut self,
        rx_unix_us: u64,
        remote_us: u64,
        t_us: u64,
        from_own: bool,
        sensor_id: u8,
        status: u8,
        b_ut: [f32; 3],
        out: &mut impl FnMut(u64, Input),
    ) {
        if !self.whisker_ids.contains(&sensor_id) {
            self.counters.whisker_dropped += 1;
            return;
        }
        let same_cycle = self.pending.as_ref().is_some_and(|p| {
            p.remote_us == remote_us && p.from_own == from_own && !p.cycle.contains(sensor_id)
        });
        if !same_cycle {
            self.emit_pending(out);
            self.pending = Some(PendingCycle {
                remote_us,
                t_us,
                first_arrival_us: rx_unix_us,
                from_own,
                cycle: WhiskerCycle::default(),
            });
        }
        if let Some(p) = self.pending.as_mut() {
            p.cycle.push(WhiskerReading {
                sensor_id,
                status,
                b_ut,
            });
            if p.cycle.len() == self.whisker_ids.len() {
                self.emit_pending_at(rx_unix_us, out);
            }
        }
    }

    /// Moves the arrival timeline to `rx_unix_us` without a frame: emits a partial whisker
    /// cycle that has waited [`WHISKER_GROUP_TIMEOUT_US`].
    pub fn expire(&mut self, rx_unix_us: u64, out: &mut impl FnMut(u64, Input)) {
        if self
            .pending
            .as_ref()
            .is_some_and(|p| rx_unix_us >= p.first_arrival_us + WHISKER_GROUP_TIMEOUT_US)
        {
            self.emit_pending_at(rx_unix_us, out);
        }
    }

    fn emit_pending(&mut self, out: &mut impl FnMut(u64, Input)) {
        if let Some(p) = &self.pending {
            let a = p.first_arrival_us;
            self.emit_pending_at(a, out);
        }
    }

    fn emit_pending_at(&mut self, arrival_us: u64, out: &mut impl FnMut(u64, Input)) {
        if let Some(p) = self.pending.take() {
            self.counters.inputs += 1;
            out(
                arrival_us,
                Input {
                    t_us: p.t_us,
                    kind: InputKind::Whiskers(p.cycle),
                },
            );
        }
    }

    /// End of stream: emits a partial whisker cycle.
    pub fn flush(&mut self, out: &mut impl FnMut(u64, Input)) {
        self.emit_pending(out);
    }
}

/// The frontend and the pipeline together: what the live daemon and the replay both drive,
/// frame by frame, so that they cannot differ in how frames become estimates.
#[derive(Debug, Clone)]
pub struct FramePipeline {
    frontend: Frontend,
    pipeline: super::Pipeline,
}

/// What the daemon did with a frame it recorded (see [`FramePipeline::recorded`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordedRole {
    /// Received (or read from our own sampler): fed to the frontend.
    Input,
    /// Our own HEARTBEAT or WHISKERD_TIMELINE marker: advanced the arrival timeline.
    Heartbeat,
    /// Another message we sent (estimates, commands): not an input.
    Output,
}

impl FramePipeline {
    /// For `cfg` around an existing pipeline.
    pub fn new(cfg: &Config, pipeline: super::Pipeline) -> Self {
        Self {
            frontend: Frontend::new(cfg),
            pipeline,
        }
    }

    /// The frontend.
    pub fn frontend(&self) -> &Frontend {
        &self.frontend
    }

    /// The pipeline.
    pub fn pipeline(&self) -> &super::Pipeline {
        &self.pipeline
    }

    /// A frame from `(sys, comp)` stamped `ts` [UNIX µs] (received, or our own WHISKER_RAW).
    pub fn frame(&mut self, ts: u64, sys: u8, comp: u8, msg: &MavMessage) {
        let p = &mut self.pipeline;
        self.frontend
            .push_frame(ts, sys, comp, msg, &mut |a, i| p.push(a, i));
    }

    /// The arrival timeline reached `ts` without an input (our HEARTBEAT went out).
    pub fn advance(&mut self, ts: u64) {
        let p = &mut self.pipeline;
        self.frontend.expire(ts, &mut |a, i| p.push(a, i));
        self.pipeline.advance(ts);
    }

    /// How the live daemon treated a recorded frame from `(sys, comp)`: frames of our own
    /// component are our outputs, except WHISKER_RAW (the sampler's readings) and HEARTBEAT.
    pub fn role(&self, comp: u8, msg: &MavMessage) -> RecordedRole {
        if comp != self.frontend.own_component {
            return RecordedRole::Input;
        }
        match msg {
            MavMessage::WHISKER_RAW(_) => RecordedRole::Input,
            MavMessage::HEARTBEAT(_) | MavMessage::WHISKERD_TIMELINE(_) => RecordedRole::Heartbeat,
            _ => RecordedRole::Output,
        }
    }

    /// A recorded frame, treated as the live daemon treated it; returns its role.
    pub fn recorded(&mut self, ts: u64, sys: u8, comp: u8, msg: &MavMessage) -> RecordedRole {
        let role = self.role(comp, msg);
        match role {
            RecordedRole::Input => self.frame(ts, sys, comp, msg),
            RecordedRole::Heartbeat => self.advance(ts),
            RecordedRole::Output => {}
        }
        role
    }

    /// End of input: processes everything pending.
    pub fn finish(&mut self) {
        let p = &mut self.pipeline;
        self.frontend.flush(&mut |a, i| p.push(a, i));
        self.pipeline.flush();
    }

    /// The outputs so far, oldest first.
    pub fn drain_outputs(&mut self) -> std::vec::Drain<'_, super::Output> {
        self.pipeline.drain_outputs()
    }
}
