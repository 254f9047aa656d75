//! [`AutopilotCore`]: the mock autopilot without any I/O. It is fed the world's samples
//! ([`AutopilotCore::observe`]), asked for the messages due at a time
//! ([`AutopilotCore::poll`]) and handed every received message
//! ([`AutopilotCore::handle`]); it answers commands and time-sync requests. Tests can
//! drive it on the simulation clock directly; [`super::MockAutopilot`] runs it on
//! sockets in real time.
//!
//! # Clock
//! `time_boot_ms` / `time_usec` count from the autopilot's own boot: `boot_offset_s`
//! before the simulation started (default 0), or the end of the last simulated reboot.
//! During a reboot ([`AutopilotCore::reboot`], or MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
//! with param1 = 1) the autopilot is silent and deaf; it comes back with its clock
//! restarted at 0 and every stream at its default rate (requested rates are lost, as on
//! a real reboot).
//!
//! # Commands
//! Answered with COMMAND_ACK (to the sender's system and component), the results as the
//! real stacks give them:
//! - MAV_CMD_SET_MESSAGE_INTERVAL (COMMAND_LONG or COMMAND_INT): param1 message id,
//!   param2 interval µs. ACCEPTED; FAILED for a message the profile cannot stream (PX4
//!   also for HEARTBEAT and a non-zero param3/param4/param7; ArduPilot also sends the
//!   STATUSTEXT "No ap_message for mavlink id (N)"). See
//!   `AutopilotCore::set_message_interval` for each stack's reading of param2
//!   (ArduPilot keeps whole milliseconds).
//! - MAV_CMD_REQUEST_MESSAGE: param1 message id; ACCEPTED and the message sent once.
//!   PX4: DENIED if nothing could be sent; ArduPilot: FAILED for an unknown message.
//! - MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN with param1 = 1: ACCEPTED, then a reboot.
//! - Any other command: UNSUPPORTED.
//! - REQUEST_DATA_STREAM (ArduPilot only, no ACK): sets a stream group's rate.
//!
//! # Parameters
//! PARAM_REQUEST_READ (by name, or by index) and PARAM_REQUEST_LIST are answered with
//! PARAM_VALUE from the core's [`ParamTable`] (empty unless set; the socket mock sets the
//! simulated vehicle's), each stack's integer encoding; unknown names get no answer.
//!
//! PX4 takes a command only when `target_system` is its own system id (not 0) and
//! `target_component` its component id or 0; ArduPilot also takes `target_system` 0.
//! Other commands are ignored without an ACK.
//!
//! # Test controls
//! [`AutopilotCore::mute`] silences one stream (the daemon's staleness tests);
//! [`AutopilotCore::reboot`] simulates a reboot.
//!
//! Messages from the autopilot's own system and component (its own echo) are ignored.
//!
//! # TIMESYNC
//! A request (`tc1 = 0`) is answered at once with `tc1` = the autopilot's time since
//! boot in ns and `ts1` copied from the request, addressed to the requester (PX4's
//! time-sync v2 behaviour; ArduPilot answers the same way). The PX4 profile's TIMESYNC
//! stream sends the autopilot's own requests (`tc1 = 0`, `ts1` = its time in ns).

use std::collections::{BTreeSet, HashMap};

use whiskerd::dialect::*;

use super::messages::{self, OdometrySigmas, OdometryVelocityFrame};
use super::params::ParamTable;
use super::profile::{ardupilot_stream_group, ids, Profile, ProfileKind};
use super::streams::StreamTable;
use crate::imu::ImuSample;
use crate::odometry::OdometrySample;
use crate::sim::{MotorOutputs, StepOutput, Truth};
use mavlink::{MavHeader, Message};

/// MAV_COMP_ID_AUTOPILOT1.
pub const AUTOPILOT_COMPONENT_ID: u8 = 1;

/// Settings of the mock beyond its profile.
#[derive(Debug, Clone, PartialEq)]
pub struct AutopilotOptions {
    /// System id (default 1).
    pub system_id: u8,
    /// Component id (default 1, MAV_COMP_ID_AUTOPILOT1).
    pub component_id: u8,
    /// Send the simulator's truth message (WHISKER_SIM_TRUTH) at this rate [Hz]. `None`
    /// (the default): never, and requests for it are DENIED.
    pub truth_rate_hz: Option<f64>,
    /// ODOMETRY's velocity frame (PX4 profile).
    pub odometry_velocity_frame: OdometryVelocityFrame,
    /// The autopilot booted this long before the simulation started [s].
    pub boot_offset_s: f64,
    /// How long a simulated reboot keeps the autopilot silent [s].
    pub reboot_downtime_s: f64,
    /// Covariances reported in ODOMETRY (the odometry noise of the scenario).
    pub odometry_sigmas: OdometrySigmas,
}

impl Default for AutopilotOptions {
    fn default() -> Self {
        AutopilotOptions {
            system_id: 1,
            component_id: AUTOPILOT_COMPONENT_ID,
            truth_rate_hz: None,
            odometry_velocity_frame: OdometryVelocityFrame::default(),
            boot_offset_s: 0.0,
            reboot_downtime_s: 1.0,
            odometry_sigmas: OdometrySigmas {
                position: 0.003,
                attitude: 0.003,
                velocity: 0.01,
            },
        }
    }
}

/// Counters of what the core did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CoreCounters {
    /// Messages produced, by id.
    pub sent: HashMap<u32, u64>,
    /// Commands answered, by result (MavResult as u32).
    pub acks: HashMap<u32, u64>,
    /// TIMESYNC requests answered.
    pub timesync_replies: u64,
    /// Reboots.
    pub reboots: u64,
    /// Messages ignored while rebooting.
    pub ignored_while_down: u64,
    /// Stream messages not sent because the stream was muted.
    pub muted_drops: u64,
}

/// The mock autopilot's state machine.
#[derive(Debug, Clone)]
pub struct AutopilotCore {
    profile: Profile,
    opts: AutopilotOptions,
    streams: StreamTable,
    boot_t: f64,
    down_until: Option<f64>,
    imu: Option<ImuSample>,
    imu_seq: u64,
    odo: Option<OdometrySample>,
    odo_seq: u64,
    motors: Option<MotorOutputs>,
    truth: Option<Truth>,
    /// Data-driven streams (PX4 ODOMETRY, HIGHRES_IMU) send only new samples.
    last_sent_seq: HashMap<u32, u64>,
    counters: CoreCounters,
    due: Vec<u32>,
    /// Streams silenced by the test harness ([`AutopilotCore::mute`]).
    muted: BTreeSet<u32>,
    /// The parameters it answers PARAM_REQUEST_READ / _LIST with.
    params: ParamTable,
}

impl AutopilotCore {
    /// A core booted at simulation time 0 (minus `boot_offset_s`).
    pub fn new(mut profile: Profile, opts: AutopilotOptions) -> Self {
        if let Some(hz) = opts.truth_rate_hz {
            profile = profile.with_truth(hz);
        }
        let streams = StreamTable::new(&profile, 0.0);
        let kind = profile.kind;
        AutopilotCore {
            boot_t: -opts.boot_offset_s,
            profile,
            opts,
            streams,
            down_until: None,
            imu: None,
            imu_seq: 0,
            odo: None,
            odo_seq: 0,
            motors: None,
            truth: None,
            last_sent_seq: HashMap::new(),
            counters: CoreCounters::default(),
            due: Vec::new(),
            muted: BTreeSet::new(),
            params: ParamTable::empty(kind),
        }
    }

    /// Sets the parameters it answers with (see [`ParamTable::for_vehicle`]).
    pub fn set_params(&mut self, params: ParamTable) {
        self.params = params;
    }

    /// Its parameters.
    pub fn params(&self) -> &ParamTable {
        &self.params
    }

    /// The profile (with the truth stream if enabled).
    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    /// The options.
    pub fn options(&self) -> &AutopilotOptions {
        &self.opts
    }

    /// Counters.
    pub fn counters(&self) -> &CoreCounters {
        &self.counters
    }

    /// The stream table (current intervals).
    pub fn streams(&self) -> &StreamTable {
        &self.streams
    }

    /// Simulation time of the current boot [s].
    pub fn boot_time(&self) -> f64 {
        self.boot_t
    }

    /// Whether the autopilot is down (rebooting) at `t`.
    pub fn is_down(&self, t: f64) -> bool {
        self.down_until.is_some_and(|u| t < u)
    }

    /// Time since boot at simulation time `t` [µs].
    pub fn time_boot_us(&self, t: f64) -> u64 {
        messages::boot_us(t, self.boot_t)
    }

    /// Takes in one step of the world.
    pub fn observe(&mut self, out: &StepOutput) {
        if let Some(i) = out.imu {
            self.imu = Some(i);
            self.imu_seq += 1;
        }
        if let Some(o) = out.odometry {
            self.odo = Some(o);
            self.odo_seq += 1;
        }
        self.motors = Some(out.motors);
        self.truth = Some(out.truth);
    }

    /// Silences stream `id` (test control: a sensor or estimator output that stops
    /// while the link stays up). Its schedule keeps running, requests for it are still
    /// acknowledged as usual, but nothing of it is sent, not even on
    /// MAV_CMD_REQUEST_MESSAGE, until [`AutopilotCore::unmute`]. Survives a reboot.
    pub fn mute(&mut self, id: u32) {
        self.muted.insert(id);
    }

    /// Lets stream `id` flow again (at whatever interval it has now).
    pub fn unmute(&mut self, id: u32) {
        self.muted.remove(&id);
    }

    /// The muted streams.
    pub fn muted(&self) -> &BTreeSet<u32> {
        &self.muted
    }

    /// Every stream back to the profile's default interval at `t`, with no reboot: the
    /// clock, the HEARTBEAT and everything else go on (PX4 restarting a MAVLink instance,
    /// another client resetting the streams). A daemon that requested intervals only
    /// notices from the streams themselves.
    pub fn forget_intervals(&mut self, t: f64) {
        self.streams.reset(t);
        tracing::info!(t, "mock autopilot forgot the requested stream intervals");
    }

    /// Starts a reboot at `t`: silent for `reboot_downtime_s`, then the clock restarts.
    pub fn reboot(&mut self, t: f64) {
        let up = t + self.opts.reboot_downtime_s;
        self.down_until = Some(up);
        self.boot_t = up;
        self.streams.reset(up);
        self.last_sent_seq.clear();
        self.counters.reboots += 1;
        tracing::info!(t, up, "mock autopilot rebooting");
    }

    fn check_up(&mut self, t: f64) -> bool {
        match self.down_until {
            Some(u) if t < u => false,
            Some(_) => {
                self.down_until = None;
                true
            }
            None => true,
        }
    }

    /// Appends the stream messages due at `t` (component, message).
    pub fn poll(&mut self, t: f64, out: &mut Vec<(u8, MavMessage)>) {
        if !self.check_up(t) {
            return;
        }
        let mut due = std::mem::take(&mut self.due);
        due.clear();
        self.streams.take_due(t, &mut due);
        for &id in &due {
            if self.muted.contains(&id) {
                self.counters.muted_drops += 1;
                continue;
            }
            if let Some(m) = self.build(id, t, true) {
                *self.counters.sent.entry(id).or_default() += 1;
                out.push((self.opts.component_id, m));
            }
        }
        self.due = due;
    }

    /// Builds message `id` from the latest data; `stream`: a periodic send (data-driven
    /// PX4 streams skip when nothing new arrived).
    fn build(&mut self, id: u32, t: f64, stream: bool) -> Option<MavMessage> {
        let px4 = self.profile.kind == ProfileKind::Px4;
        let boot = self.boot_t;
        let ms = (self.time_boot_us(t) / 1000) as u32;
        let us = self.time_boot_us(t);
        let fresh = |seq: u64, last: &mut HashMap<u32, u64>| -> bool {
            if !stream || !px4 {
                return true;
            }
            let prev = last.get(&id).copied().unwrap_or(0);
            if seq > prev {
                last.insert(id, seq);
                true
            } else {
                false
            }
        };
        match id {
            ids::HEARTBEAT => {
                let (armed, in_air) = self
                    .truth
                    .map(|tr| (tr.phase.armed(), !tr.on_ground))
                    .unwrap_or((false, false));
                Some(messages::heartbeat(px4, armed, in_air))
            }
            ids::TIMESYNC => Some(messages::timesync(0, (us * 1000) as i64, 0, 0)),
            ids::ATTITUDE_QUATERNION => self.odo.map(|o| messages::attitude_quaternion(&o, boot)),
            ids::ATTITUDE => self.odo.map(|o| {
                let ms = if px4 {
                    (messages::boot_us(o.t, boot) / 1000) as u32
                } else {
                    ms
                };
                messages::attitude(&o, ms)
            }),
            ids::LOCAL_POSITION_NED => self.odo.map(|o| {
                let ms = if px4 {
                    (messages::boot_us(o.t, boot) / 1000) as u32
                } else {
                    ms
                };
                messages::local_position_ned(&o, ms)
            }),
            ids::ODOMETRY => {
                let o = self.odo?;
                if !fresh(self.odo_seq, &mut self.last_sent_seq) {
                    return None;
                }
                Some(messages::odometry(
                    &o,
                    boot,
                    self.opts.odometry_velocity_frame,
                    &self.opts.odometry_sigmas,
                ))
            }
            ids::HIGHRES_IMU => {
                let i = self.imu?;
                let q = self.odo.map(|o| o.state.q_bw)?;
                let alt = -self.odo.map(|o| o.state.p_w.z)?;
                if !fresh(self.imu_seq, &mut self.last_sent_seq) {
                    return None;
                }
                Some(messages::highres_imu(&i, &q, alt, boot))
            }
            ids::SCALED_IMU => {
                let i = self.imu?;
                let q = self.odo.map(|o| o.state.q_bw)?;
                Some(messages::scaled_imu(&i, &q, ms))
            }
            ids::RAW_IMU => {
                let i = self.imu?;
                let q = self.odo.map(|o| o.state.q_bw)?;
                Some(messages::raw_imu(&i, &q, us))
            }
            ids::SERVO_OUTPUT_RAW => self.motors.map(|m| messages::servo_output_raw(&m, us)),
            ids::ACTUATOR_OUTPUT_STATUS => self
                .motors
                .map(|m| messages::actuator_output_status(&m, us)),
            WHISKER_SIM_TRUTH_ID => self
                .truth
                .map(|tr| messages::sim_truth(&tr, messages::boot_us(tr.t, boot))),
            _ => None,
        }
    }

    /// Whether a command addressed to (`target_system`, `target_component`) is for this
    /// autopilot. PX4 (`evaluate_target_ok`) wants its own system id exactly and its
    /// component id or 0; ArduPilot's router also takes system 0 (broadcast).
    fn command_for_us(&self, target_system: u8, target_component: u8) -> bool {
        let sys_ok = target_system == self.opts.system_id
            || (target_system == 0 && self.profile.kind == ProfileKind::ArduPilot);
        sys_ok && (target_component == 0 || target_component == self.opts.component_id)
    }

    /// Whether a non-command message addressed to (`target_system`, `target_component`)
    /// is for this autopilot (0 = broadcast, both profiles).
    fn addressed_to_us(&self, target_system: u8, target_component: u8) -> bool {
        (target_system == 0 || target_system == self.opts.system_id)
            && (target_component == 0 || target_component == self.opts.component_id)
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL as each stack reads it.
    ///
    /// PX4 (`MavlinkReceiver::set_message_interval`): message id `(int)(param1 + 0.5)`;
    /// HEARTBEAT, an unknown stream, or a non-zero param3 / param4 / param7 (response
    /// target) → FAILED; interval < 0 stops the stream, 0 restores the default, > 0 sets
    /// it [µs].
    ///
    /// ArduPilot (`GCS_MAVLINK::set_message_interval`): message id `(uint32_t)param1`;
    /// interval −1 stops, 0 restores the default, any other value is cut to whole
    /// milliseconds (below 1 ms → 1 ms, above 60 s → 60 s). An unknown message →
    /// FAILED and a STATUSTEXT (INFO) "No ap_message for mavlink id (N)".
    fn set_message_interval(
        &mut self,
        t: f64,
        p: &[f32; 7],
        out: &mut Vec<(u8, MavMessage)>,
    ) -> MavResult {
        let failed = MavResult::MAV_RESULT_FAILED;
        if !p[0].is_finite() || !p[1].is_finite() {
            return failed;
        }
        match self.profile.kind {
            ProfileKind::Px4 => {
                let id = (p[0] + 0.5) as i64;
                let nonzero = |x: f32| x.is_finite() && (x + 0.5) as i64 != 0;
                if id <= 0 || id > i64::from(u32::MAX) || nonzero(p[2]) || nonzero(p[3]) {
                    return failed;
                }
                if nonzero(p[6]) {
                    return failed;
                }
                let id = id as u32;
                let interval = p[1];
                let r = if interval < -0.00001 {
                    self.streams.set_interval(id, None, t)
                } else if interval > 0.00001 {
                    self.streams
                        .set_interval(id, Some(f64::from(interval) * 1e-6), t)
                } else {
                    self.streams.restore_default(id, t)
                };
                if r.is_ok() {
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    failed
                }
            }
            ProfileKind::ArduPilot => {
                let id = p[0].max(0.0) as u32;
                if !self.streams.has(id) {
                    out.push((
                        self.opts.component_id,
                        messages::statustext(
                            MavSeverity::MAV_SEVERITY_INFO,
                            &format!("No ap_message for mavlink id ({id})"),
                        ),
                    ));
                    return failed;
                }
                let interval_us = p[1] as i32;
                let r = match interval_us {
                    0 => self.streams.restore_default(id, t),
                    -1 => self.streams.set_interval(id, None, t),
                    us => {
                        let ms = if us < 1000 {
                            1
                        } else if us > 60_000_000 {
                            60_000
                        } else {
                            us / 1000
                        };
                        self.streams.set_interval(id, Some(f64::from(ms) * 1e-3), t)
                    }
                };
                if r.is_ok() {
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    failed
                }
            }
        }
    }

    fn command(
        &mut self,
        t: f64,
        header: &MavHeader,
        command: MavCmd,
        params: [f32; 7],
        out: &mut Vec<(u8, MavMessage)>,
    ) {
        let px4 = self.profile.kind == ProfileKind::Px4;
        let mut after: Option<MavMessage> = None;
        let mut reboot = false;
        let mut notes: Vec<(u8, MavMessage)> = Vec::new();
        let result = match command {
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let r = self.set_message_interval(t, &params, &mut notes);
                if r != MavResult::MAV_RESULT_ACCEPTED {
                    tracing::debug!(
                        id = params[0],
                        interval_us = params[1],
                        "SET_MESSAGE_INTERVAL refused"
                    );
                }
                r
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                // PX4: (uint16_t)roundf(param1); DENIED when nothing could be sent.
                // ArduPilot: (uint32_t)param1; FAILED for an unknown message, otherwise
                // ACCEPTED (and sent when it has data).
                let id = if px4 {
                    params[0].round().max(0.0) as u32
                } else {
                    params[0].max(0.0) as u32
                };
                let known = params[0].is_finite() && self.profile.stream(id).is_some();
                after = if known && !self.muted.contains(&id) {
                    self.build(id, t, false)
                } else {
                    None
                };
                match (px4, known, after.is_some()) {
                    (_, _, true) => MavResult::MAV_RESULT_ACCEPTED,
                    (true, _, false) => MavResult::MAV_RESULT_DENIED,
                    (false, true, false) => MavResult::MAV_RESULT_ACCEPTED,
                    (false, false, false) => MavResult::MAV_RESULT_FAILED,
                }
            }
            MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN if params[0] == 1.0 => {
                reboot = true;
                MavResult::MAV_RESULT_ACCEPTED
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        *self.counters.acks.entry(result as u32).or_default() += 1;
        out.push((
            self.opts.component_id,
            messages::command_ack(command, result, header.system_id as u8, header.component_id),
        ));
        for (c, m) in notes {
            *self.counters.sent.entry(m.message_id()).or_default() += 1;
            out.push((c, m));
        }
        if let Some(m) = after {
            *self.counters.sent.entry(m.message_id()).or_default() += 1;
            out.push((self.opts.component_id, m));
        }
        if reboot {
            self.reboot(t);
        }
    }

    /// Handles one received message at `t`, appending any replies.
    // REQUEST_DATA_STREAM is deprecated in MAVLink but ArduPilot still honours it.
    #[allow(deprecated)]
    pub fn handle(
        &mut self,
        t: f64,
        header: &MavHeader,
        msg: &MavMessage,
        out: &mut Vec<(u8, MavMessage)>,
    ) {
        if !self.check_up(t) {
            self.counters.ignored_while_down += 1;
            return;
        }
        if header.system_id == u32::from(self.opts.system_id)
            && header.component_id == self.opts.component_id
        {
            return;
        }
        match msg {
            MavMessage::COMMAND_LONG(c)
                if self.command_for_us(c.target_system, c.target_component) =>
            {
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                self.command(t, header, c.command, p, out)
            }
            MavMessage::COMMAND_INT(c)
                if self.command_for_us(c.target_system, c.target_component) =>
            {
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                self.command(t, header, c.command, p, out)
            }
            MavMessage::TIMESYNC(ts) if ts.tc1 == 0 => {
                self.counters.timesync_replies += 1;
                let now_ns = (self.time_boot_us(t) * 1000) as i64;
                out.push((
                    self.opts.component_id,
                    messages::timesync(now_ns, ts.ts1, header.system_id as u8, header.component_id),
                ));
            }
            MavMessage::PARAM_REQUEST_READ(r)
                if self.addressed_to_us(r.target_system, r.target_component) =>
            {
                if let Some(m) = self.params.read(r) {
                    *self.counters.sent.entry(m.message_id()).or_default() += 1;
                    out.push((self.opts.component_id, m));
                }
            }
            MavMessage::PARAM_REQUEST_LIST(r)
                if self.addressed_to_us(r.target_system, r.target_component) =>
            {
                for i in 0..self.params.len() {
                    if let Some(m) = self.params.value_message(i) {
                        *self.counters.sent.entry(m.message_id()).or_default() += 1;
                        out.push((self.opts.component_id, m));
                    }
                }
            }
            MavMessage::REQUEST_DATA_STREAM(r)
                if self.profile.kind == ProfileKind::ArduPilot
                    && self.addressed_to_us(r.target_system, r.target_component) =>
            {
                let hz = if r.start_stop == 0 {
                    0.0
                } else {
                    f64::from(r.req_message_rate)
                };
                for &id in ardupilot_stream_group(r.req_stream_id as u32 as u8) {
                    // Every id of the groups is an ArduPilot stream.
                    let _ = self.streams.set_rate_hz(id, hz, t);
                }
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hdr() -> MavHeader {
        MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: 0,
        }
    }

    fn set_interval(id: f32, us: f32) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: id,
            param2: us,
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    }

    #[test]
    fn commands_are_acked_to_the_sender() {
        let mut c = AutopilotCore::new(Profile::px4(), AutopilotOptions::default());
        let mut out = Vec::new();
        c.handle(0.5, &hdr(), &set_interval(331.0, 5000.0), &mut out);
        c.handle(0.5, &hdr(), &set_interval(27.0, 5000.0), &mut out);
        let acks: Vec<_> = out
            .iter()
            .map(|(_, m)| match m {
                MavMessage::COMMAND_ACK(a) => {
                    (a.command, a.result, a.target_system, a.target_component)
                }
                _ => panic!("{m:?}"),
            })
            .collect();
        assert_eq!(
            acks,
            vec![
                (
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    MavResult::MAV_RESULT_ACCEPTED,
                    1,
                    191
                ),
                (
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    MavResult::MAV_RESULT_FAILED,
                    1,
                    191
                ),
            ]
        );
        assert_eq!(c.streams().interval(331), Some(Some(0.005)));
        // Addressed to another component: ignored.
        out.clear();
        let MavMessage::COMMAND_LONG(mut cl) = set_interval(331.0, -1.0) else {
            unreachable!()
        };
        cl.target_component = 100;
        c.handle(0.6, &hdr(), &MavMessage::COMMAND_LONG(cl), &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn timesync_reply_and_reboot_clock() {
        let mut c = AutopilotCore::new(Profile::ardupilot(), AutopilotOptions::default());
        let mut out = Vec::new();
        let req = MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: 0,
            ts1: 123_456_789,
            target_system: 0,
            target_component: 0,
        });
        c.handle(2.5, &hdr(), &req, &mut out);
        let MavMessage::TIMESYNC(r) = &out[0].1 else {
            panic!()
        };
        assert_eq!(
            (r.tc1, r.ts1, r.target_system, r.target_component),
            (2_500_000_000, 123_456_789, 1, 191)
        );
        c.reboot(3.0);
        out.clear();
        c.poll(3.5, &mut out);
        c.handle(3.5, &hdr(), &req, &mut out);
        assert!(out.is_empty(), "silent while down");
        c.poll(4.25, &mut out);
        assert!(matches!(out[0].1, MavMessage::HEARTBEAT(_)));
        assert_eq!(c.time_boot_us(4.25), 250_000);
    }

    fn cmd(command: MavCmd, p: [f32; 7], target_system: u8) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system,
            target_component: 1,
            confirmation: 0,
        })
    }

    fn ack_results(out: &[(u8, MavMessage)]) -> Vec<MavResult> {
        out.iter()
            .filter_map(|(_, m)| match m {
                MavMessage::COMMAND_ACK(a) => Some(a.result),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn px4_set_message_interval_results_and_targeting() {
        use MavResult::*;
        let mut c = AutopilotCore::new(Profile::px4(), AutopilotOptions::default());
        let sim = MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL;
        // (params, result, ODOMETRY's interval afterwards; None: not checked).
        type Case = ([f32; 7], MavResult, Option<Option<f64>>);
        let cases: &[Case] = &[
            // Rounded id (330.6 → 331), interval in µs.
            (
                [330.6, 20_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                MAV_RESULT_ACCEPTED,
                Some(Some(0.02)),
            ),
            // Any negative interval stops the stream.
            (
                [331.0, -7.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                MAV_RESULT_ACCEPTED,
                Some(None),
            ),
            // 0: the default (30 Hz).
            (
                [331.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                MAV_RESULT_ACCEPTED,
                Some(Some(1.0 / 30.0)),
            ),
            // A response target (param7) is not supported: FAILED, nothing changes.
            (
                [331.0, 5000.0, 0.0, 0.0, 0.0, 0.0, 1.0],
                MAV_RESULT_FAILED,
                Some(Some(1.0 / 30.0)),
            ),
            (
                [331.0, 5000.0, 2.0, 0.0, 0.0, 0.0, 0.0],
                MAV_RESULT_FAILED,
                Some(Some(1.0 / 30.0)),
            ),
            (
                [f32::NAN, 5000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                MAV_RESULT_FAILED,
                None,
            ),
        ];
        for (p, want, interval) in cases {
            let mut out = Vec::new();
            c.handle(1.0, &hdr(), &cmd(sim, *p, 1), &mut out);
            assert_eq!(ack_results(&out), vec![*want], "{p:?}");
            if let Some(iv) = interval {
                let got = c.streams().interval(ids::ODOMETRY).unwrap();
                match (got, iv) {
                    (Some(a), Some(b)) => assert!((a - b).abs() < 1e-9, "{p:?}: {a}"),
                    (a, b) => assert_eq!(a, *b, "{p:?}"),
                }
            }
        }
        // HEARTBEAT, a stream PX4 lacks, and an unknown id: FAILED, no STATUSTEXT.
        for id in [0.0, 27.0, 9999.0] {
            let mut out = Vec::new();
            c.handle(
                1.0,
                &hdr(),
                &cmd(sim, [id, 1e5, 0.0, 0.0, 0.0, 0.0, 0.0], 1),
                &mut out,
            );
            assert_eq!(ack_results(&out), vec![MAV_RESULT_FAILED]);
            assert_eq!(out.len(), 1);
        }
        // PX4 takes commands only for its own system id: broadcast (0) is ignored.
        let mut out = Vec::new();
        c.handle(
            1.0,
            &hdr(),
            &cmd(sim, [331.0, 1e4, 0.0, 0.0, 0.0, 0.0, 0.0], 0),
            &mut out,
        );
        assert!(out.is_empty());
        c.handle(
            1.0,
            &hdr(),
            &cmd(sim, [331.0, 1e4, 0.0, 0.0, 0.0, 0.0, 0.0], 2),
            &mut out,
        );
        assert!(out.is_empty());
        // Unknown commands: UNSUPPORTED; REQUEST_MESSAGE of nothing: DENIED.
        c.handle(
            1.0,
            &hdr(),
            &cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7], 1),
            &mut out,
        );
        c.handle(
            1.0,
            &hdr(),
            &cmd(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [27.0, 0., 0., 0., 0., 0., 0.],
                1,
            ),
            &mut out,
        );
        assert_eq!(
            ack_results(&out),
            vec![MAV_RESULT_UNSUPPORTED, MAV_RESULT_DENIED]
        );
    }

    #[test]
    fn ardupilot_set_message_interval_results_and_milliseconds() {
        use MavResult::*;
        let mut c = AutopilotCore::new(Profile::ardupilot(), AutopilotOptions::default());
        let sim = MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL;
        // (param2 µs, interval ArduPilot keeps [s]).
        for (us, want) in [
            (33_333.0f32, Some(0.033)),
            (5_000.0, Some(0.005)),
            (999.0, Some(0.001)),
            (-5.0, Some(0.001)),
            (9e7, Some(60.0)),
            (-1.0, None),
            (0.0, None), // the SR default: 0 Hz
        ] {
            let mut out = Vec::new();
            c.handle(
                1.0,
                &hdr(),
                &cmd(sim, [30.0, us, 0., 0., 0., 0., 0.], 0),
                &mut out,
            );
            assert_eq!(ack_results(&out), vec![MAV_RESULT_ACCEPTED], "{us}");
            let got = c.streams().interval(ids::ATTITUDE).unwrap();
            match (got, want) {
                (Some(a), Some(b)) => assert!((a - b).abs() < 1e-12, "{us}: {a}"),
                (a, b) => assert_eq!(a, b, "{us}"),
            }
        }
        // Unknown to ArduPilot (ODOMETRY): FAILED, then its STATUSTEXT.
        let mut out = Vec::new();
        c.handle(
            1.0,
            &hdr(),
            &cmd(sim, [331.0, 1e4, 0., 0., 0., 0., 0.], 1),
            &mut out,
        );
        assert_eq!(ack_results(&out), vec![MAV_RESULT_FAILED]);
        let MavMessage::STATUSTEXT(st) = &out[1].1 else {
            panic!("{:?}", out[1])
        };
        assert_eq!(st.severity, MavSeverity::MAV_SEVERITY_INFO);
        assert_eq!(
            st.text.to_str().unwrap(),
            "No ap_message for mavlink id (331)"
        );
        assert_eq!((st.id, st.chunk_seq), (0, 0));
        // REQUEST_MESSAGE: FAILED when unknown, ACCEPTED otherwise (even with no data).
        let mut out = Vec::new();
        let rm = MavCmd::MAV_CMD_REQUEST_MESSAGE;
        c.handle(
            1.0,
            &hdr(),
            &cmd(rm, [331.0, 0., 0., 0., 0., 0., 0.], 1),
            &mut out,
        );
        c.handle(
            1.0,
            &hdr(),
            &cmd(rm, [30.0, 0., 0., 0., 0., 0., 0.], 1),
            &mut out,
        );
        assert_eq!(
            ack_results(&out),
            vec![MAV_RESULT_FAILED, MAV_RESULT_ACCEPTED]
        );
    }

    #[test]
    fn muted_streams_are_scheduled_but_not_sent() {
        let mut c = AutopilotCore::new(Profile::px4(), AutopilotOptions::default());
        let mut out = Vec::new();
        c.mute(ids::HEARTBEAT);
        for k in 0..3000 {
            c.poll(k as f64 * 1e-3, &mut out);
        }
        assert!(out.iter().all(|(_, m)| m.message_id() != ids::HEARTBEAT));
        assert_eq!(c.counters().muted_drops, 3);
        c.unmute(ids::HEARTBEAT);
        out.clear();
        for k in 3000..5000 {
            c.poll(k as f64 * 1e-3, &mut out);
        }
        let n = out
            .iter()
            .filter(|(_, m)| m.message_id() == ids::HEARTBEAT)
            .count();
        assert_eq!(n, 2);
    }
}
