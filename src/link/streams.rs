//! Autopilot detection and the stream-request state machine
//! (MAV_CMD_SET_MESSAGE_INTERVAL, retried until acknowledged or flowing).
//!
//! COMMAND_ACK does not say which message id it acknowledges, only the command, so the
//! requester keeps **one request in flight**: it sends SET_MESSAGE_INTERVAL for one stream,
//! retries it every `retry_us` (bumping COMMAND_LONG.confirmation) up to `max_attempts`,
//! and moves on when the ACK arrives, when the stream is seen flowing at roughly the
//! requested rate (an autopilot that ignores commands but already streams), or when it
//! gives up (logged, the stream is marked [`StreamState::GaveUp`]).
//!
//! **Watchdog.** A stream that has flowed and then stays silent for longer than its
//! timeout (`max(stale_min_us, stale_periods` requested intervals`)`) while the autopilot
//! is demonstrably alive (a HEARTBEAT heard after the stream's last message, and recently)
//! is re-requested: the autopilot forgot the interval (PX4 restarted its MAVLink instance
//! or rebooted without the clock reset being seen, another client turned the stream off).
//! Re-requests go out at once, then with exponential back-off (`retry_us`, doubling, capped
//! at `rerequest_max_us`) for as long as the stream stays silent and the HEARTBEAT is heard;
//! they do not occupy the one in-flight slot (the stream coming back is the success, the ACK
//! is not needed). Each silent episode is logged once when it starts and once when the
//! stream is back, and counted ([`StreamRequester::watchdog_stats`]). While the HEARTBEAT is
//! not heard either, nothing is sent: the link is down or the autopilot is rebooting, and
//! the clock-reset path ([`StreamRequester::restart`]) asks for everything again.
//!
//! Pure logic over integer microseconds on the daemon's clock.

use std::fmt;

/// MAVLink message ids used by the link (common.xml).
pub mod msg_id {
    /// HEARTBEAT.
    pub const HEARTBEAT: u32 = 0;
    /// SCALED_IMU.
    pub const SCALED_IMU: u32 = 26;
    /// RAW_IMU.
    pub const RAW_IMU: u32 = 27;
    /// ATTITUDE.
    pub const ATTITUDE: u32 = 30;
    /// ATTITUDE_QUATERNION.
    pub const ATTITUDE_QUATERNION: u32 = 31;
    /// LOCAL_POSITION_NED.
    pub const LOCAL_POSITION_NED: u32 = 32;
    /// SERVO_OUTPUT_RAW.
    pub const SERVO_OUTPUT_RAW: u32 = 36;
    /// HIGHRES_IMU.
    pub const HIGHRES_IMU: u32 = 105;
    /// TIMESYNC.
    pub const TIMESYNC: u32 = 111;
    /// ODOMETRY.
    pub const ODOMETRY: u32 = 331;
    /// ACTUATOR_OUTPUT_STATUS.
    pub const ACTUATOR_OUTPUT_STATUS: u32 = 375;
}

/// MAV_CMD_SET_MESSAGE_INTERVAL.
pub const MAV_CMD_SET_MESSAGE_INTERVAL: u16 = 511;

/// The flight stack on the other end, from HEARTBEAT.autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Autopilot {
    /// MAV_AUTOPILOT_PX4 (12).
    Px4,
    /// MAV_AUTOPILOT_ARDUPILOTMEGA (3).
    ArduPilot,
    /// Anything else: the raw MAV_AUTOPILOT value.
    Other(u8),
}

impl Autopilot {
    /// From the raw HEARTBEAT.autopilot value.
    pub fn from_mav_autopilot(v: u8) -> Self {
        match v {
            12 => Autopilot::Px4,
            3 => Autopilot::ArduPilot,
            x => Autopilot::Other(x),
        }
    }

    /// Whether a HEARTBEAT with this MAV_AUTOPILOT value can be a flight controller
    /// (0 = generic is accepted, 8 = MAV_AUTOPILOT_INVALID, used by GCSs and companions, is
    /// not).
    pub fn is_flight_controller(v: u8) -> bool {
        v != 8
    }
}

impl fmt::Display for Autopilot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Autopilot::Px4 => f.write_str("PX4"),
            Autopilot::ArduPilot => f.write_str("ArduPilot"),
            Autopilot::Other(v) => write!(f, "MAV_AUTOPILOT {v}"),
        }
    }
}

/// Requested stream rates [Hz] by input kind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamRates {
    /// Odometry / attitude / local position.
    pub odometry_hz: f64,
    /// IMU.
    pub imu_hz: f64,
    /// Motor outputs.
    pub motors_hz: f64,
}

impl Default for StreamRates {
    fn default() -> Self {
        Self {
            odometry_hz: 50.0,
            imu_hz: 200.0,
            motors_hz: 50.0,
        }
    }
}

/// One stream to request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamRequest {
    /// Message id.
    pub msg_id: u32,
    /// Rate [Hz].
    pub rate_hz: f64,
}

impl StreamRequest {
    /// SET_MESSAGE_INTERVAL param2: the interval [µs].
    pub fn interval_us(&self) -> f32 {
        (1e6 / self.rate_hz) as f32
    }
}

/// The streams the estimator needs from this autopilot.
///
/// - PX4: ODOMETRY, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, HIGHRES_IMU,
///   ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW.
/// - ArduPilot (and others): ATTITUDE, LOCAL_POSITION_NED, SCALED_IMU, SERVO_OUTPUT_RAW.
///   (ArduPilot's RAW_IMU is decoded only with a configured scale, so it is not asked for.)
///
/// Where two streams carry the same input the decoder prefers one (see
/// `inputs::Decoder`), so asking for both costs bandwidth but not correctness.
pub fn stream_set(autopilot: Autopilot, rates: &StreamRates) -> Vec<StreamRequest> {
    use msg_id::*;
    let r = |msg_id, rate_hz| StreamRequest { msg_id, rate_hz };
    match autopilot {
        Autopilot::Px4 => vec![
            r(ODOMETRY, rates.odometry_hz),
            r(ATTITUDE_QUATERNION, rates.odometry_hz),
            r(LOCAL_POSITION_NED, rates.odometry_hz),
            r(HIGHRES_IMU, rates.imu_hz),
            r(ACTUATOR_OUTPUT_STATUS, rates.motors_hz),
            r(SERVO_OUTPUT_RAW, rates.motors_hz),
        ],
        Autopilot::ArduPilot | Autopilot::Other(_) => vec![
            r(ATTITUDE, rates.odometry_hz),
            r(LOCAL_POSITION_NED, rates.odometry_hz),
            r(SCALED_IMU, rates.imu_hz),
            r(SERVO_OUTPUT_RAW, rates.motors_hz),
        ],
    }
}

/// Tuning of the [`StreamRequester`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RequesterConfig {
    /// Retry period while no ACK arrives [µs].
    pub retry_us: i64,
    /// Sends per stream before giving up.
    pub max_attempts: u32,
    /// A stream observed at ≥ this fraction of the requested rate counts as flowing.
    pub flowing_fraction: f64,
    /// Rate-measurement window [µs].
    pub rate_window_us: i64,
    /// Watchdog: a flowing stream silent for longer than the larger of this [µs] and
    /// `stale_periods` requested intervals has stopped.
    pub stale_min_us: i64,
    /// Watchdog: the stopped-stream timeout in requested intervals.
    pub stale_periods: f64,
    /// Watchdog: the autopilot counts as alive while its last HEARTBEAT is this recent
    /// [µs] (and newer than the silent stream's last message).
    pub heartbeat_timeout_us: i64,
    /// Watchdog: longest wait between re-requests of a silent stream [µs] (the first
    /// wait is `retry_us`, doubling up to this).
    pub rerequest_max_us: i64,
}

impl Default for RequesterConfig {
    fn default() -> Self {
        Self {
            retry_us: 1_500_000,
            max_attempts: 5,
            flowing_fraction: 0.7,
            rate_window_us: 1_000_000,
            stale_min_us: 1_000_000,
            stale_periods: 10.0,
            heartbeat_timeout_us: 3_000_000,
            rerequest_max_us: 30_000_000,
        }
    }
}

/// State of one stream request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamState {
    /// Not sent yet.
    Pending,
    /// Sent, waiting for COMMAND_ACK.
    AwaitingAck,
    /// COMMAND_ACK with MAV_RESULT_ACCEPTED.
    Accepted,
    /// Seen at roughly the requested rate (with or without an ACK).
    Flowing,
    /// COMMAND_ACK with a final refusal (MAV_RESULT value).
    Rejected(u8),
    /// No ACK after `max_attempts` sends and not flowing.
    GaveUp,
}

/// What to send: one COMMAND_LONG(MAV_CMD_SET_MESSAGE_INTERVAL).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalCommand {
    /// param1: the message id.
    pub msg_id: u32,
    /// param2: the interval [µs].
    pub interval_us: f32,
    /// COMMAND_LONG.confirmation: 0 on the first send, +1 on each retransmission.
    pub confirmation: u8,
}

/// One silent episode of a stream that had been flowing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Silence {
    /// When the watchdog noticed it [µs].
    since_us: i64,
    /// Re-requests sent in this episode.
    sends: u32,
    /// Next re-request due [µs].
    next_us: i64,
    /// Wait after the next re-request [µs].
    delay_us: i64,
}

#[derive(Debug, Clone)]
struct Entry {
    req: StreamRequest,
    state: StreamState,
    attempts: u32,
    last_sent: i64,
    window_start: Option<i64>,
    window_count: u32,
    rate_hz: f64,
    last_seen: Option<i64>,
    silence: Option<Silence>,
}

/// Counters of the watchdog (see the module documentation).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WatchdogStats {
    /// Silent episodes started (a flowing stream stopped while the HEARTBEAT was heard).
    pub episodes: u64,
    /// Episodes that ended with the stream flowing again.
    pub recovered: u64,
    /// SET_MESSAGE_INTERVAL re-requests sent.
    pub rerequests: u64,
}

/// One-in-flight SET_MESSAGE_INTERVAL requester.
#[derive(Debug, Clone)]
pub struct StreamRequester {
    cfg: RequesterConfig,
    entries: Vec<Entry>,
    in_flight: Option<usize>,
    last_heartbeat: Option<i64>,
    watchdog: WatchdogStats,
}

impl StreamRequester {
    /// A requester for `streams`.
    pub fn new(streams: Vec<StreamRequest>, cfg: RequesterConfig) -> Self {
        let entries = streams
            .into_iter()
            .map(|req| Entry {
                req,
                state: StreamState::Pending,
                attempts: 0,
                last_sent: 0,
                window_start: None,
                window_count: 0,
                rate_hz: 0.0,
                last_seen: None,
                silence: None,
            })
            .collect();
        Self {
            cfg,
            entries,
            in_flight: None,
            last_heartbeat: None,
            watchdog: WatchdogStats::default(),
        }
    }

    /// Starts over (e.g. after an autopilot reboot): every stream back to pending (a
    /// silent episode in progress ends; the regular requests take over).
    pub fn restart(&mut self) {
        for e in &mut self.entries {
            e.state = StreamState::Pending;
            e.attempts = 0;
            e.silence = None;
        }
        self.in_flight = None;
    }

    /// The watchdog's counters.
    pub fn watchdog_stats(&self) -> WatchdogStats {
        self.watchdog
    }

    /// Whether stream `msg_id` is in a silent episode (being re-requested).
    pub fn is_silent(&self, msg_id: u32) -> bool {
        self.entries
            .iter()
            .any(|e| e.req.msg_id == msg_id && e.silence.is_some())
    }

    /// (message id, state, measured rate [Hz]) of every stream.
    pub fn states(&self) -> Vec<(u32, StreamState, f64)> {
        self.entries
            .iter()
            .map(|e| (e.req.msg_id, e.state, e.rate_hz))
            .collect()
    }

    /// The state of stream `msg_id`.
    pub fn state(&self, msg_id: u32) -> Option<StreamState> {
        self.entries
            .iter()
            .find(|e| e.req.msg_id == msg_id)
            .map(|e| e.state)
    }

    /// Whether no stream is pending or awaiting an ACK.
    pub fn is_settled(&self) -> bool {
        self.entries
            .iter()
            .all(|e| !matches!(e.state, StreamState::Pending | StreamState::AwaitingAck))
    }

    /// The measured rate of `msg_id` over the last complete window [Hz].
    pub fn rate_hz(&self, msg_id: u32) -> Option<f64> {
        self.entries
            .iter()
            .find(|e| e.req.msg_id == msg_id)
            .map(|e| e.rate_hz)
    }

    /// Called for every message received from the autopilot.
    pub fn on_message(&mut self, msg_id: u32, now_us: i64) {
        if msg_id == msg_id::HEARTBEAT {
            self.last_heartbeat = Some(now_us);
        }
        let Some(i) = self.entries.iter().position(|e| e.req.msg_id == msg_id) else {
            return;
        };
        let frac = self.cfg.flowing_fraction;
        let win = self.cfg.rate_window_us;
        let e = &mut self.entries[i];
        e.last_seen = Some(now_us);
        if let Some(s) = e.silence.take() {
            self.watchdog.recovered += 1;
            tracing::info!(
                msg_id,
                silent_s = (now_us - s.since_us) as f64 * 1e-6,
                rerequests = s.sends,
                "stream flowing again"
            );
        }
        match e.window_start {
            None => {
                e.window_start = Some(now_us);
                e.window_count = 0;
            }
            Some(start) if now_us - start >= win => {
                e.rate_hz = e.window_count as f64 * 1e6 / (now_us - start) as f64;
                e.window_start = Some(now_us);
                e.window_count = 0;
            }
            Some(_) => {}
        }
        e.window_count += 1;
        let flowing = e.rate_hz >= frac * e.req.rate_hz;
        if flowing
            && matches!(
                e.state,
                StreamState::Pending
                    | StreamState::AwaitingAck
                    | StreamState::Rejected(_)
                    | StreamState::GaveUp
            )
        {
            tracing::debug!(msg_id, rate_hz = e.rate_hz, "stream flowing");
            e.state = StreamState::Flowing;
            if self.in_flight == Some(i) {
                self.in_flight = None;
            }
        }
    }

    /// Called for every COMMAND_ACK from the autopilot addressed to us.
    pub fn on_ack(&mut self, command: u16, result: u8, now_us: i64) {
        if command != MAV_CMD_SET_MESSAGE_INTERVAL {
            return;
        }
        let Some(i) = self.in_flight else {
            return;
        };
        let e = &mut self.entries[i];
        match result {
            0 => {
                tracing::debug!(msg_id = e.req.msg_id, "SET_MESSAGE_INTERVAL accepted");
                e.state = StreamState::Accepted;
                self.in_flight = None;
            }
            // TEMPORARILY_REJECTED: retried on the normal schedule.
            1 => {}
            // IN_PROGRESS: the autopilot is working on it; restart the retry timer.
            5 => e.last_sent = now_us,
            r => {
                tracing::warn!(
                    msg_id = e.req.msg_id,
                    mav_result = r,
                    "SET_MESSAGE_INTERVAL refused by the autopilot"
                );
                e.state = StreamState::Rejected(r);
                self.in_flight = None;
            }
        }
    }

    /// The next command to send at `now_us`, if any.
    pub fn poll(&mut self, now_us: i64) -> Option<IntervalCommand> {
        if let Some(i) = self.in_flight {
            let e = &mut self.entries[i];
            if now_us - e.last_sent < self.cfg.retry_us {
                return None;
            }
            if e.attempts >= self.cfg.max_attempts {
                tracing::warn!(
                    msg_id = e.req.msg_id,
                    attempts = e.attempts,
                    "SET_MESSAGE_INTERVAL: no ACK and stream not flowing, giving up"
                );
                e.state = StreamState::GaveUp;
                self.in_flight = None;
            } else {
                return Some(Self::send(e, now_us));
            }
        }
        if let Some(i) = self
            .entries
            .iter()
            .position(|e| e.state == StreamState::Pending)
        {
            self.in_flight = Some(i);
            let e = &mut self.entries[i];
            e.state = StreamState::AwaitingAck;
            return Some(Self::send(e, now_us));
        }
        self.watchdog_poll(now_us)
    }

    /// The stopped-stream timeout of an entry [µs].
    fn stale_us(&self, e: &Entry) -> i64 {
        let periods = self.cfg.stale_periods * 1e6 / e.req.rate_hz.max(1e-3);
        self.cfg
            .stale_min_us
            .max(periods.min(i64::MAX as f64) as i64)
    }

    /// The watchdog: starts silent episodes and sends their due re-requests (one per
    /// call). Only called with nothing in flight and nothing pending.
    fn watchdog_poll(&mut self, now_us: i64) -> Option<IntervalCommand> {
        let hb = self.last_heartbeat?;
        if now_us - hb > self.cfg.heartbeat_timeout_us {
            return None;
        }
        let mut due: Option<usize> = None;
        for i in 0..self.entries.len() {
            let stale = self.stale_us(&self.entries[i]);
            let e = &mut self.entries[i];
            let Some(seen) = e.last_seen else { continue };
            if e.silence.is_none() {
                // Silent past its timeout, with a HEARTBEAT heard since.
                if now_us - seen <= stale || hb <= seen {
                    continue;
                }
                self.watchdog.episodes += 1;
                tracing::warn!(
                    msg_id = e.req.msg_id,
                    silent_s = (now_us - seen) as f64 * 1e-6,
                    "stream stopped while the autopilot's HEARTBEAT is heard: re-requesting it (with back-off)"
                );
                e.silence = Some(Silence {
                    since_us: now_us,
                    sends: 0,
                    next_us: now_us,
                    delay_us: self.cfg.retry_us.max(1),
                });
            }
            if due.is_none() && e.silence.is_some_and(|s| now_us >= s.next_us) {
                due = Some(i);
            }
        }
        let i = due?;
        let max = self.cfg.rerequest_max_us.max(1);
        let e = &mut self.entries[i];
        let s = e.silence.as_mut()?;
        s.sends += 1;
        s.next_us = now_us + s.delay_us;
        s.delay_us = (s.delay_us.saturating_mul(2)).min(max);
        self.watchdog.rerequests += 1;
        tracing::debug!(
            msg_id = e.req.msg_id,
            sends = s.sends,
            "SET_MESSAGE_INTERVAL re-request"
        );
        Some(IntervalCommand {
            msg_id: e.req.msg_id,
            interval_us: e.req.interval_us(),
            confirmation: 0,
        })
    }

    fn send(e: &mut Entry, now_us: i64) -> IntervalCommand {
        let confirmation = e.attempts.min(255) as u8;
        e.attempts += 1;
        e.last_sent = now_us;
        IntervalCommand {
            msg_id: e.req.msg_id,
            interval_us: e.req.interval_us(),
            confirmation,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two() -> StreamRequester {
        StreamRequester::new(
            vec![
                StreamRequest {
                    msg_id: msg_id::ATTITUDE,
                    rate_hz: 50.0,
                },
                StreamRequest {
                    msg_id: msg_id::SCALED_IMU,
                    rate_hz: 200.0,
                },
            ],
            RequesterConfig::default(),
        )
    }

    #[test]
    fn autopilot_detection() {
        assert_eq!(Autopilot::from_mav_autopilot(12), Autopilot::Px4);
        assert_eq!(Autopilot::from_mav_autopilot(3), Autopilot::ArduPilot);
        assert_eq!(Autopilot::from_mav_autopilot(0), Autopilot::Other(0));
        assert!(!Autopilot::is_flight_controller(8));
        assert!(Autopilot::is_flight_controller(12));
        let px4 = stream_set(Autopilot::Px4, &StreamRates::default());
        let ids: Vec<u32> = px4.iter().map(|s| s.msg_id).collect();
        assert_eq!(ids, vec![331, 31, 32, 105, 375, 36]);
        assert_eq!(px4[3].interval_us(), 5_000.0); // HIGHRES_IMU at 200 Hz
        let ap = stream_set(Autopilot::ArduPilot, &StreamRates::default());
        let ids: Vec<u32> = ap.iter().map(|s| s.msg_id).collect();
        assert_eq!(ids, vec![30, 32, 26, 36]);
        assert_eq!(ap[0].interval_us(), 20_000.0);
    }

    #[test]
    fn one_in_flight_retried_until_ack() {
        let mut r = two();
        let c = r.poll(0).unwrap();
        assert_eq!((c.msg_id, c.interval_us, c.confirmation), (30, 20_000.0, 0));
        // Nothing else while the first is in flight and the retry period has not passed.
        assert_eq!(r.poll(1_000_000), None);
        let c = r.poll(1_500_000).unwrap();
        assert_eq!((c.msg_id, c.confirmation), (30, 1));
        // An ACK for another command is ignored.
        r.on_ack(400, 0, 1_600_000);
        assert_eq!(r.state(30), Some(StreamState::AwaitingAck));
        r.on_ack(MAV_CMD_SET_MESSAGE_INTERVAL, 0, 1_700_000);
        assert_eq!(r.state(30), Some(StreamState::Accepted));
        // The next stream goes out immediately.
        let c = r.poll(1_700_000).unwrap();
        assert_eq!((c.msg_id, c.interval_us, c.confirmation), (26, 5_000.0, 0));
        r.on_ack(MAV_CMD_SET_MESSAGE_INTERVAL, 0, 1_800_000);
        assert!(r.is_settled());
        assert_eq!(r.poll(10_000_000), None);
    }

    #[test]
    fn gives_up_after_max_attempts_and_refusals_are_final() {
        let mut r = two();
        let mut sends = 0;
        let mut t = 0;
        while t < 20_000_000 {
            if let Some(c) = r.poll(t) {
                if c.msg_id == 30 {
                    sends += 1;
                } else {
                    // Second stream: refused for good.
                    r.on_ack(MAV_CMD_SET_MESSAGE_INTERVAL, 3, t);
                }
            }
            t += 100_000;
        }
        assert_eq!(sends, 5);
        assert_eq!(r.state(30), Some(StreamState::GaveUp));
        assert_eq!(r.state(26), Some(StreamState::Rejected(3)));
        assert!(r.is_settled());
        // Restart (autopilot reboot) asks again.
        r.restart();
        assert_eq!(r.poll(t).unwrap().msg_id, 30);
    }

    #[test]
    fn flowing_stream_needs_no_ack() {
        let mut r = two();
        assert_eq!(r.poll(0).unwrap().msg_id, 30);
        // ATTITUDE arrives at 45 Hz (≥ 0.7 · 50) without any ACK.
        let mut t = 0;
        for _ in 0..60 {
            t += 22_222;
            r.on_message(msg_id::ATTITUDE, t);
        }
        assert_eq!(r.state(30), Some(StreamState::Flowing));
        assert!((r.rate_hz(30).unwrap() - 45.0).abs() < 1.5);
        // In-flight slot freed: the next request goes out at once.
        assert_eq!(r.poll(t).unwrap().msg_id, 26);
        // IMU at only 50 Hz of the 200 requested: not flowing, still awaiting.
        for _ in 0..100 {
            t += 20_000;
            r.on_message(msg_id::SCALED_IMU, t);
        }
        assert_eq!(r.state(26), Some(StreamState::AwaitingAck));
    }

    /// Feeds `r` from `from` to `to` [µs] in 5 ms steps: ATTITUDE at 50 Hz while `att`,
    /// HEARTBEAT at 1 Hz while `hb`, polling every 100 ms; returns the commands sent.
    fn fly(
        r: &mut StreamRequester,
        from: i64,
        to: i64,
        att: bool,
        hb: bool,
    ) -> Vec<(i64, IntervalCommand)> {
        let mut out = Vec::new();
        let mut t = from;
        while t < to {
            if att && t % 20_000 == 0 {
                r.on_message(msg_id::ATTITUDE, t);
            }
            if hb && t % 1_000_000 == 0 {
                r.on_message(msg_id::HEARTBEAT, t);
            }
            if t % 100_000 == 0 {
                if let Some(c) = r.poll(t) {
                    out.push((t, c));
                }
            }
            t += 5_000;
        }
        out
    }

    #[test]
    fn watchdog_rerequests_a_stream_that_stopped_with_back_off() {
        let mut r = two();
        assert_eq!(r.poll(0).unwrap().msg_id, 30);
        r.on_ack(MAV_CMD_SET_MESSAGE_INTERVAL, 0, 1_000);
        assert_eq!(r.poll(1_000).unwrap().msg_id, 26);
        r.on_ack(MAV_CMD_SET_MESSAGE_INTERVAL, 0, 2_000);
        assert!(r.is_settled());
        // ATTITUDE flows; SCALED_IMU was accepted but never comes (never seen: the
        // watchdog leaves it alone).
        assert!(fly(&mut r, 5_000, 2_000_000, true, true).is_empty());
        // ATTITUDE stops at 2 s (last seen at 1.98 s) while the HEARTBEAT goes on.
        let sent = fly(&mut r, 2_000_000, 40_000_000, false, true);
        let times: Vec<i64> = sent.iter().map(|(t, _)| *t).collect();
        assert!(sent
            .iter()
            .all(|(_, c)| c.msg_id == 30 && c.confirmation == 0));
        assert_eq!(sent[0].1.interval_us, 20_000.0);
        // Timeout max(1 s, 10 × 20 ms) = 1 s, and a HEARTBEAT after the last message:
        // the one at 3 s. Then 1.5, 3, 6, 12 s apart (back-off), the next at 25.5 s + 24 s
        // would be after 40 s.
        assert_eq!(
            times,
            vec![3_000_000, 4_500_000, 7_500_000, 13_500_000, 25_500_000]
        );
        assert!(r.is_silent(30) && !r.is_silent(26));
        assert_eq!(
            r.watchdog_stats(),
            WatchdogStats {
                episodes: 1,
                recovered: 0,
                rerequests: 5
            }
        );
        // Back: the episode ends, nothing more is sent.
        assert!(fly(&mut r, 40_000_000, 45_000_000, true, true).is_empty());
        assert!(!r.is_silent(30));
        assert_eq!(r.watchdog_stats().recovered, 1);
        // Stream and HEARTBEAT both silent (link down, autopilot rebooting): nothing.
        assert!(fly(&mut r, 45_000_000, 60_000_000, false, false).is_empty());
        // HEARTBEAT back, stream not: a new episode, re-requested at once.
        let sent = fly(&mut r, 60_000_000, 62_000_000, false, true);
        assert_eq!(sent.len(), 2, "{sent:?}");
        assert_eq!(sent[0].0, 60_000_000);
        assert_eq!(r.watchdog_stats().episodes, 2);
        // A restart (reboot seen by the time alignment) ends the episode: the regular
        // requests take over.
        r.restart();
        assert!(!r.is_silent(30));
        assert_eq!(r.poll(62_000_000).unwrap().confirmation, 0);
        assert_eq!(r.state(30), Some(StreamState::AwaitingAck));
    }
}
