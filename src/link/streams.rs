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
}

impl Default for RequesterConfig {
    fn default() -> Self {
        Self {
            retry_us: 1_500_000,
            max_attempts: 5,
            flowing_fraction: 0.7,
            rate_window_us: 1_000_000,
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

#[derive(Debug, Clone)]
struct Entry {
    req: StreamRequest,
    state: StreamState,
    attempts: u32,
    last_sent: i64,
    window_start: Option<i64>,
    window_count: u32,
    rate_hz: f64,
}

/// One-in-flight SET_MESSAGE_INTERVAL requester.
#[derive(Debug, Clone)]
pub struct StreamRequester {
    cfg: RequesterConfig,
    entries: Vec<Entry>,
    in_flight: Option<usize>,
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
            })
            .collect();
        Self {
            cfg,
            entries,
            in_flight: None,
        }
    }

    /// Starts over (e.g. after an autopilot reboot): every stream back to pending.
    pub fn restart(&mut self) {
        for e in &mut self.entries {
            e.state = StreamState::Pending;
            e.attempts = 0;
        }
        self.in_flight = None;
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
        let Some(i) = self.entries.iter().position(|e| e.req.msg_id == msg_id) else {
            return;
        };
        let frac = self.cfg.flowing_fraction;
        let win = self.cfg.rate_window_us;
        let e = &mut self.entries[i];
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
        let i = self
            .entries
            .iter()
            .position(|e| e.state == StreamState::Pending)?;
        self.in_flight = Some(i);
        let e = &mut self.entries[i];
        e.state = StreamState::AwaitingAck;
        Some(Self::send(e, now_us))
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
}
