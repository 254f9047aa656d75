//! Estimator input events decoded from autopilot (and sensor-bridge) messages.
//!
//! Every event is a plain struct in SI units with the frame in each field's name
//! (`_w`: world NED, `_b`: body FRD) and two times: `t_us`, the sample time on the
//! daemon's monotonic clock (µs since the daemon's epoch, from [`ClockAligner`]), and
//! `remote_time_us`, the sender's own timestamp as received (µs).
//!
//! Accepted messages (whichever the autopilot sends):
//! - Odometry: ODOMETRY (frame_id MAV_FRAME_LOCAL_NED; velocity in child_frame_id
//!   MAV_FRAME_BODY_FRD — PX4's choice, rotated to NED here — or MAV_FRAME_LOCAL_NED), or
//!   ATTITUDE_QUATERNION / ATTITUDE (Euler ZYX) combined with the latest LOCAL_POSITION_NED.
//! - IMU: HIGHRES_IMU (m/s², rad/s), SCALED_IMU (mG, mrad/s), RAW_IMU (raw sensor units:
//!   decoded only with a configured [`RawImuScale`]; ArduPilot in fact fills it in mG and
//!   mrad/s, see [`RawImuScale::ARDUPILOT`]).
//! - Motors: SERVO_OUTPUT_RAW (servoN_raw PWM µs) or ACTUATOR_OUTPUT_STATUS (`actuator[]`;
//!   PX4 fills it with the values of its `actuator_outputs` topic, PWM µs for PWM outputs
//!   and normalized values for others, depending on output driver and version, so the
//!   unit is configured: [`ActuatorUnits`], default PWM µs).
//! - WHISKER_RAW from a sensor bridge.
//!
//! When two messages carry the same input, the preferred one (ODOMETRY, HIGHRES_IMU,
//! SERVO_OUTPUT_RAW) supersedes the fallback while it has been seen within
//! `supersede_us`, so the estimator never gets the same input twice.
//!
//! Invalid values (non-finite numbers, a zero quaternion, ODOMETRY quality −1, an
//! unsupported frame) are rejected, counted per [`RejectReason`] and logged (rate-limited
//! to the first occurrence and then every 100th).

use super::timesync::{ClockAligner, ClockAlignerConfig, ClockReset};
use crate::dialect::{self as d, MavMessage};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Standard gravity [m/s²] (SCALED_IMU's milli-g unit).
pub const G0: f64 = 9.80665;
/// Number of motor output channels an event can carry (ACTUATOR_OUTPUT_STATUS has 32).
pub const MAX_CHANNELS: usize = 32;
/// Timestamps above this many µs are UNIX epoch time (after 2001-09-09), below it time
/// since boot (as the MAVLink spec suggests, by magnitude).
pub const UNIX_EPOCH_THRESHOLD_US: u64 = 1_000_000_000_000_000;

/// Which message an odometry event came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OdometrySource {
    /// ODOMETRY.
    Odometry,
    /// ATTITUDE_QUATERNION + LOCAL_POSITION_NED.
    AttitudeQuaternion,
    /// ATTITUDE (Euler) + LOCAL_POSITION_NED.
    AttitudeEuler,
}

/// Vehicle pose and twist.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry {
    /// Sample time, daemon clock [µs].
    pub t_us: i64,
    /// Sender's timestamp [µs].
    pub remote_time_us: u64,
    /// Position of the body origin in world NED [m].
    pub p_w: Vector3<f64>,
    /// Velocity in world NED [m/s].
    pub v_w: Vector3<f64>,
    /// Attitude, Hamilton, rotating body FRD vectors into world NED.
    pub q_wb: UnitQuaternion<f64>,
    /// Angular velocity in body FRD [rad/s].
    pub omega_b: Vector3<f64>,
    /// ODOMETRY.reset_counter (None for the combined sources).
    pub reset_counter: Option<u8>,
    /// The message(s) it came from.
    pub source: OdometrySource,
}

/// Which message an IMU event came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImuSource {
    /// HIGHRES_IMU.
    HighresImu,
    /// SCALED_IMU.
    ScaledImu,
    /// RAW_IMU with a configured scale.
    RawImu,
}

/// IMU sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Imu {
    /// Sample time, daemon clock [µs].
    pub t_us: i64,
    /// Sender's timestamp [µs].
    pub remote_time_us: u64,
    /// Specific force (accelerometer reading, gravity included) in body FRD [m/s²]:
    /// ≈ (0, 0, −9.81) at rest, level.
    pub accel_b: Vector3<f64>,
    /// Angular rate in body FRD [rad/s].
    pub gyro_b: Vector3<f64>,
    /// The message it came from.
    pub source: ImuSource,
}

/// Which message a motor event came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotorSource {
    /// SERVO_OUTPUT_RAW.
    ServoOutputRaw,
    /// ACTUATOR_OUTPUT_STATUS.
    ActuatorOutputStatus,
}

/// Autopilot output channels as PWM pulse widths. The daemon maps channels to rotors with
/// `RotorConfig::output_channel` and normalizes by the rotor's PWM range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorOutputs {
    /// Sample time, daemon clock [µs].
    pub t_us: i64,
    /// Sender's timestamp [µs] (SERVO_OUTPUT_RAW's u32 is unwrapped against boot time).
    pub remote_time_us: u64,
    /// Output port (SERVO_OUTPUT_RAW.port: 0 = MAIN, 1 = AUX on Pixhawk; 0 for
    /// ACTUATOR_OUTPUT_STATUS).
    pub port: u8,
    /// Pulse width per channel [µs], index = channel − 1; NaN where not reported.
    pub pwm_us: [f32; MAX_CHANNELS],
    /// The message it came from.
    pub source: MotorSource,
}

impl MotorOutputs {
    /// Pulse width of 1-based `channel` [µs], if reported.
    pub fn pwm(&self, channel: u8) -> Option<f32> {
        let i = usize::from(channel).checked_sub(1)?;
        self.pwm_us.get(i).copied().filter(|v| v.is_finite())
    }
}

/// One whisker magnetometer reading received as WHISKER_RAW.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WhiskerRaw {
    /// Sample time, daemon clock [µs].
    pub t_us: i64,
    /// Sender's timestamp [µs].
    pub remote_time_us: u64,
    /// Sensor index (as in the vehicle configuration).
    pub sensor_id: u8,
    /// WHISKER_STATUS bits.
    pub status: u8,
    /// Magnetic field in the chip's axes [µT].
    pub b_chip_ut: Vector3<f64>,
    /// Chip temperature [°C] (NaN if not measured).
    pub temperature_c: f64,
    /// MAVLink component that sent it.
    pub component_id: u8,
}

/// A decoded estimator input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InputEvent {
    /// Pose and twist.
    Odometry(Odometry),
    /// IMU sample.
    Imu(Imu),
    /// Motor outputs.
    Motors(MotorOutputs),
    /// Whisker reading.
    Whisker(WhiskerRaw),
}

impl InputEvent {
    /// Sample time on the daemon's clock [µs].
    pub fn t_us(&self) -> i64 {
        match self {
            InputEvent::Odometry(e) => e.t_us,
            InputEvent::Imu(e) => e.t_us,
            InputEvent::Motors(e) => e.t_us,
            InputEvent::Whisker(e) => e.t_us,
        }
    }
}

/// How to scale RAW_IMU's integer fields.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RawImuScale {
    /// RAW_IMU is in raw sensor units of unknown scale: rejected (counted, logged).
    Skip,
    /// Scale factors.
    Scaled {
        /// Acceleration per LSB [m/s²].
        accel: f64,
        /// Angular rate per LSB [rad/s].
        gyro: f64,
    },
}

impl RawImuScale {
    /// ArduPilot fills RAW_IMU with mG and mrad/s (like SCALED_IMU).
    pub const ARDUPILOT: RawImuScale = RawImuScale::Scaled {
        accel: G0 * 1e-3,
        gyro: 1e-3,
    };
}

/// Unit of ACTUATOR_OUTPUT_STATUS.actuator[].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActuatorUnits {
    /// PWM pulse widths [µs] (PX4 with PWM outputs).
    PwmUs,
    /// Normalized u ∈ [0, 1] mapped to `pwm_min + u·(pwm_max − pwm_min)`.
    Normalized {
        /// PWM at u = 0 [µs].
        pwm_min: f32,
        /// PWM at u = 1 [µs].
        pwm_max: f32,
    },
}

/// Decoder tuning.
#[derive(Debug, Clone, PartialEq)]
pub struct DecoderConfig {
    /// RAW_IMU scale.
    pub raw_imu: RawImuScale,
    /// ACTUATOR_OUTPUT_STATUS unit.
    pub actuator_units: ActuatorUnits,
    /// A preferred message seen within this time suppresses its fallback [µs].
    pub supersede_us: i64,
    /// LOCAL_POSITION_NED older than this (remote time) is not combined with attitude [µs].
    pub max_position_age_us: i64,
    /// Clock alignment tuning.
    pub clock: ClockAlignerConfig,
}

impl Default for DecoderConfig {
    fn default() -> Self {
        Self {
            raw_imu: RawImuScale::Skip,
            actuator_units: ActuatorUnits::PwmUs,
            supersede_us: 500_000,
            max_position_age_us: 100_000,
            clock: ClockAlignerConfig::default(),
        }
    }
}

/// Why a message was not turned into an event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RejectReason {
    /// A NaN or infinite value.
    NonFinite,
    /// Quaternion of (near) zero or otherwise non-unit norm.
    BadQuaternion,
    /// ODOMETRY.quality = −1 (odometry failed).
    OdometryFailed,
    /// ODOMETRY frame_id / child_frame_id not supported.
    UnsupportedFrame,
    /// RAW_IMU without a configured scale.
    RawImuUnscaled,
    /// HIGHRES_IMU whose fields_updated does not include accel and gyro.
    ImuFieldsNotUpdated,
    /// No motor channel carried a value.
    NoMotorChannels,
}

impl RejectReason {
    /// All reasons, for counters.
    pub const ALL: [RejectReason; 7] = [
        RejectReason::NonFinite,
        RejectReason::BadQuaternion,
        RejectReason::OdometryFailed,
        RejectReason::UnsupportedFrame,
        RejectReason::RawImuUnscaled,
        RejectReason::ImuFieldsNotUpdated,
        RejectReason::NoMotorChannels,
    ];

    /// Index into counter arrays.
    pub fn index(self) -> usize {
        Self::ALL.iter().position(|r| *r == self).unwrap_or(0)
    }
}

/// The autopilot is re-selected when it has sent no input stream for this long while
/// another flight controller does [µs] (the link and the frontend apply the same rule).
pub const AUTOPILOT_RESELECT_AFTER_US: u64 = 2_000_000;

/// Messages that carry the estimator's inputs (what an autopilot streams).
pub fn is_input_stream(msg: &MavMessage) -> bool {
    matches!(
        msg,
        MavMessage::ATTITUDE_QUATERNION(_)
            | MavMessage::LOCAL_POSITION_NED(_)
            | MavMessage::ODOMETRY(_)
            | MavMessage::HIGHRES_IMU(_)
            | MavMessage::SCALED_IMU(_)
            | MavMessage::RAW_IMU(_)
            | MavMessage::SERVO_OUTPUT_RAW(_)
            | MavMessage::ACTUATOR_OUTPUT_STATUS(_)
    )
}

/// The result of [`Decoder::decode`].
#[derive(Debug, Clone, PartialEq)]
pub enum DecodeOutcome {
    /// An estimator input.
    Event(InputEvent),
    /// Rejected (and counted).
    Rejected(RejectReason),
    /// A fallback message while the preferred one is flowing.
    Superseded,
    /// Stored for combination (LOCAL_POSITION_NED), no event yet.
    Buffered,
    /// Not an input message.
    NotInput,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TimeBase {
    Boot,
    Unix,
}

#[derive(Debug, Clone)]
struct ClockSlot {
    component_id: u8,
    base: TimeBase,
    aligner: ClockAligner,
}

#[derive(Debug, Clone, Copy)]
struct Position {
    remote_us: u64,
    p_w: Vector3<f64>,
    v_w: Vector3<f64>,
}

/// Turns messages into [`InputEvent`]s: unit and frame conversion, validation, source
/// preference and time alignment. Pure (no I/O), so replay uses it too.
#[derive(Debug, Clone)]
pub struct Decoder {
    cfg: DecoderConfig,
    clocks: Vec<ClockSlot>,
    position: Option<Position>,
    last_odometry_msg: Option<i64>,
    last_highres: Option<i64>,
    last_servo: Option<i64>,
    newest_boot_us: Option<u64>,
    rejects: [u64; RejectReason::ALL.len()],
    clock_resets: Vec<(u8, ClockReset)>,
}

impl Decoder {
    /// A decoder.
    pub fn new(cfg: DecoderConfig) -> Self {
        Self {
            cfg,
            clocks: Vec::with_capacity(4),
            position: None,
            last_odometry_msg: None,
            last_highres: None,
            last_servo: None,
            newest_boot_us: None,
            rejects: [0; RejectReason::ALL.len()],
            clock_resets: Vec::new(),
        }
    }

    /// Rejections per reason so far.
    pub fn rejects(&self, reason: RejectReason) -> u64 {
        self.rejects[reason.index()]
    }

    /// Clock resets seen since the last call (component id, why), e.g. an autopilot reboot.
    pub fn take_clock_resets(&mut self) -> Vec<(u8, ClockReset)> {
        std::mem::take(&mut self.clock_resets)
    }

    /// Maps a sender timestamp to the daemon clock.
    fn align(&mut self, component_id: u8, remote_us: u64, rx_us: i64) -> i64 {
        let base = if remote_us >= UNIX_EPOCH_THRESHOLD_US {
            TimeBase::Unix
        } else {
            TimeBase::Boot
        };
        if base == TimeBase::Boot && component_id != 0 {
            self.newest_boot_us = Some(self.newest_boot_us.map_or(remote_us, |n| {
                if remote_us + 500_000 < n {
                    remote_us // went back: reboot, follow it
                } else {
                    n.max(remote_us)
                }
            }));
        }
        let slot = match self
            .clocks
            .iter()
            .position(|c| c.component_id == component_id && c.base == base)
        {
            Some(i) => i,
            None => {
                self.clocks.push(ClockSlot {
                    component_id,
                    base,
                    aligner: ClockAligner::new(self.cfg.clock.clone()),
                });
                self.clocks.len() - 1
            }
        };
        let a = self.clocks[slot].aligner.align(remote_us, rx_us);
        if let Some(r) = a.reset {
            self.clock_resets.push((component_id, r));
            if base == TimeBase::Boot {
                self.position = None;
            }
        }
        a.local_us
    }

    fn reject(&mut self, reason: RejectReason, msg: &'static str) -> DecodeOutcome {
        let n = &mut self.rejects[reason.index()];
        *n += 1;
        if *n == 1 || n.is_multiple_of(100) {
            tracing::warn!(?reason, count = *n, msg, "input message rejected");
        }
        DecodeOutcome::Rejected(reason)
    }

    fn recent(last: Option<i64>, now: i64, window: i64) -> bool {
        last.is_some_and(|t| now - t <= window)
    }

    /// Decodes one message from component `component_id`, received at `rx_us` on the
    /// daemon clock. The caller has already checked the sender is an accepted source.
    pub fn decode(&mut self, component_id: u8, msg: &MavMessage, rx_us: i64) -> DecodeOutcome {
        let sup = self.cfg.supersede_us;
        match msg {
            MavMessage::ODOMETRY(m) => {
                self.last_odometry_msg = Some(rx_us);
                self.odometry(component_id, m, rx_us)
            }
            MavMessage::LOCAL_POSITION_NED(m) => {
                let p_w = v3(m.x, m.y, m.z);
                let v_w = v3(m.vx, m.vy, m.vz);
                if !finite(&p_w) || !finite(&v_w) {
                    return self.reject(RejectReason::NonFinite, "LOCAL_POSITION_NED");
                }
                let remote_us = u64::from(m.time_boot_ms) * 1000;
                self.align(component_id, remote_us, rx_us);
                self.position = Some(Position {
                    remote_us,
                    p_w,
                    v_w,
                });
                DecodeOutcome::Buffered
            }
            MavMessage::ATTITUDE_QUATERNION(m) => {
                if Self::recent(self.last_odometry_msg, rx_us, sup) {
                    return DecodeOutcome::Superseded;
                }
                let q = [m.q1, m.q2, m.q3, m.q4];
                let omega_b = v3(m.rollspeed, m.pitchspeed, m.yawspeed);
                let q_wb = match quaternion(q) {
                    Ok(q) => q,
                    Err(r) => return self.reject(r, "ATTITUDE_QUATERNION"),
                };
                self.combine(
                    component_id,
                    u64::from(m.time_boot_ms) * 1000,
                    q_wb,
                    omega_b,
                    OdometrySource::AttitudeQuaternion,
                    rx_us,
                )
            }
            MavMessage::ATTITUDE(m) => {
                if Self::recent(self.last_odometry_msg, rx_us, sup) {
                    return DecodeOutcome::Superseded;
                }
                let e = [m.roll, m.pitch, m.yaw];
                if e.iter().any(|x| !x.is_finite()) {
                    return self.reject(RejectReason::NonFinite, "ATTITUDE");
                }
                let q_wb = euler_zyx_to_quaternion(
                    f64::from(m.roll),
                    f64::from(m.pitch),
                    f64::from(m.yaw),
                );
                let omega_b = v3(m.rollspeed, m.pitchspeed, m.yawspeed);
                self.combine(
                    component_id,
                    u64::from(m.time_boot_ms) * 1000,
                    q_wb,
                    omega_b,
                    OdometrySource::AttitudeEuler,
                    rx_us,
                )
            }
            MavMessage::HIGHRES_IMU(m) => {
                self.last_highres = Some(rx_us);
                let need = d::HighresImuUpdatedFlags::from_bits_truncate(0b11_1111);
                if !m.fields_updated.is_empty() && !m.fields_updated.contains(need) {
                    return self.reject(RejectReason::ImuFieldsNotUpdated, "HIGHRES_IMU");
                }
                let accel_b = v3(m.xacc, m.yacc, m.zacc);
                let gyro_b = v3(m.xgyro, m.ygyro, m.zgyro);
                self.imu(
                    component_id,
                    m.time_usec,
                    accel_b,
                    gyro_b,
                    ImuSource::HighresImu,
                    rx_us,
                )
            }
            MavMessage::SCALED_IMU(m) => {
                if Self::recent(self.last_highres, rx_us, sup) {
                    return DecodeOutcome::Superseded;
                }
                let a = G0 * 1e-3;
                let accel_b =
                    Vector3::new(f64::from(m.xacc), f64::from(m.yacc), f64::from(m.zacc)) * a;
                let gyro_b =
                    Vector3::new(f64::from(m.xgyro), f64::from(m.ygyro), f64::from(m.zgyro)) * 1e-3;
                let t = u64::from(m.time_boot_ms) * 1000;
                self.imu(
                    component_id,
                    t,
                    accel_b,
                    gyro_b,
                    ImuSource::ScaledImu,
                    rx_us,
                )
            }
            MavMessage::RAW_IMU(m) => {
                if Self::recent(self.last_highres, rx_us, sup) {
                    return DecodeOutcome::Superseded;
                }
                let RawImuScale::Scaled { accel, gyro } = self.cfg.raw_imu else {
                    return self.reject(
                        RejectReason::RawImuUnscaled,
                        "RAW_IMU is in raw sensor units; configure its scale to use it",
                    );
                };
                let accel_b =
                    Vector3::new(f64::from(m.xacc), f64::from(m.yacc), f64::from(m.zacc)) * accel;
                let gyro_b =
                    Vector3::new(f64::from(m.xgyro), f64::from(m.ygyro), f64::from(m.zgyro)) * gyro;
                self.imu(
                    component_id,
                    m.time_usec,
                    accel_b,
                    gyro_b,
                    ImuSource::RawImu,
                    rx_us,
                )
            }
            MavMessage::SERVO_OUTPUT_RAW(m) => {
                self.last_servo = Some(rx_us);
                let raw = [
                    m.servo1_raw,
                    m.servo2_raw,
                    m.servo3_raw,
                    m.servo4_raw,
                    m.servo5_raw,
                    m.servo6_raw,
                    m.servo7_raw,
                    m.servo8_raw,
                    m.servo9_raw,
                    m.servo10_raw,
                    m.servo11_raw,
                    m.servo12_raw,
                    m.servo13_raw,
                    m.servo14_raw,
                    m.servo15_raw,
                    m.servo16_raw,
                ];
                let mut pwm_us = [f32::NAN; MAX_CHANNELS];
                let mut any = false;
                for (o, &r) in pwm_us.iter_mut().zip(raw.iter()) {
                    // 0 and UINT16_MAX mean "not used".
                    if r != 0 && r != u16::MAX {
                        *o = f32::from(r);
                        any = true;
                    }
                }
                if !any {
                    return self.reject(RejectReason::NoMotorChannels, "SERVO_OUTPUT_RAW");
                }
                let remote = unwrap_u32_us(m.time_usec, self.newest_boot_us);
                let t_us = self.align(component_id, remote, rx_us);
                DecodeOutcome::Event(InputEvent::Motors(MotorOutputs {
                    t_us,
                    remote_time_us: remote,
                    port: m.port,
                    pwm_us,
                    source: MotorSource::ServoOutputRaw,
                }))
            }
            MavMessage::ACTUATOR_OUTPUT_STATUS(m) => {
                if Self::recent(self.last_servo, rx_us, sup) {
                    return DecodeOutcome::Superseded;
                }
                let n = (m.active as usize).min(MAX_CHANNELS);
                let mut pwm_us = [f32::NAN; MAX_CHANNELS];
                let mut any = false;
                for (o, &v) in pwm_us.iter_mut().zip(m.actuator.iter()).take(n) {
                    if !v.is_finite() {
                        continue;
                    }
                    *o = match self.cfg.actuator_units {
                        ActuatorUnits::PwmUs => v,
                        ActuatorUnits::Normalized { pwm_min, pwm_max } => {
                            pwm_min + v * (pwm_max - pwm_min)
                        }
                    };
                    any = true;
                }
                if !any {
                    return self.reject(RejectReason::NoMotorChannels, "ACTUATOR_OUTPUT_STATUS");
                }
                let t_us = self.align(component_id, m.time_usec, rx_us);
                DecodeOutcome::Event(InputEvent::Motors(MotorOutputs {
                    t_us,
                    remote_time_us: m.time_usec,
                    port: 0,
                    pwm_us,
                    source: MotorSource::ActuatorOutputStatus,
                }))
            }
            MavMessage::WHISKER_RAW(m) => {
                let b = v3(m.bx, m.by, m.bz);
                let ok = m.status.contains(d::WhiskerStatus::WHISKER_STATUS_OK);
                if ok && !finite(&b) {
                    return self.reject(RejectReason::NonFinite, "WHISKER_RAW");
                }
                let t_us = self.align(component_id, m.time_usec, rx_us);
                DecodeOutcome::Event(InputEvent::Whisker(WhiskerRaw {
                    t_us,
                    remote_time_us: m.time_usec,
                    sensor_id: m.sensor_id,
                    status: m.status.bits(),
                    b_chip_ut: b,
                    temperature_c: f64::from(m.temperature),
                    component_id,
                }))
            }
            _ => DecodeOutcome::NotInput,
        }
    }

    fn odometry(&mut self, comp: u8, m: &d::ODOMETRY_DATA, rx_us: i64) -> DecodeOutcome {
        if m.quality == -1 {
            return self.reject(RejectReason::OdometryFailed, "ODOMETRY quality -1");
        }
        if m.frame_id != d::MavFrame::MAV_FRAME_LOCAL_NED {
            return self.reject(RejectReason::UnsupportedFrame, "ODOMETRY frame_id");
        }
        let q_wb = match quaternion(m.q) {
            Ok(q) => q,
            Err(r) => return self.reject(r, "ODOMETRY"),
        };
        let p_w = v3(m.x, m.y, m.z);
        let v = v3(m.vx, m.vy, m.vz);
        let omega_b = v3(m.rollspeed, m.pitchspeed, m.yawspeed);
        if !finite(&p_w) || !finite(&v) || !finite(&omega_b) {
            return self.reject(RejectReason::NonFinite, "ODOMETRY");
        }
        let v_w = match m.child_frame_id {
            d::MavFrame::MAV_FRAME_BODY_FRD => q_wb * v,
            d::MavFrame::MAV_FRAME_LOCAL_NED => v,
            _ => return self.reject(RejectReason::UnsupportedFrame, "ODOMETRY child_frame_id"),
        };
        let t_us = self.align(comp, m.time_usec, rx_us);
        DecodeOutcome::Event(InputEvent::Odometry(Odometry {
            t_us,
            remote_time_us: m.time_usec,
            p_w,
            v_w,
            q_wb,
            omega_b,
            reset_counter: Some(m.reset_counter),
            source: OdometrySource::Odometry,
        }))
    }

    fn combine(
        &mut self,
        comp: u8,
        remote_us: u64,
        q_wb: UnitQuaternion<f64>,
        omega_b: Vector3<f64>,
        source: OdometrySource,
        rx_us: i64,
    ) -> DecodeOutcome {
        if !finite(&omega_b) {
            return self.reject(RejectReason::NonFinite, "attitude rates");
        }
        let t_us = self.align(comp, remote_us, rx_us);
        let Some(pos) = self.position else {
            return DecodeOutcome::Buffered;
        };
        let age = remote_us as i64 - pos.remote_us as i64;
        if age.abs() > self.cfg.max_position_age_us {
            return DecodeOutcome::Buffered;
        }
        // First-order prediction of the position to the attitude's time.
        let p_w = pos.p_w + pos.v_w * (age as f64 * 1e-6);
        DecodeOutcome::Event(InputEvent::Odometry(Odometry {
            t_us,
            remote_time_us: remote_us,
            p_w,
            v_w: pos.v_w,
            q_wb,
            omega_b,
            reset_counter: None,
            source,
        }))
    }

    fn imu(
        &mut self,
        comp: u8,
        remote_us: u64,
        accel_b: Vector3<f64>,
        gyro_b: Vector3<f64>,
        source: ImuSource,
        rx_us: i64,
    ) -> DecodeOutcome {
        if !finite(&accel_b) || !finite(&gyro_b) {
            return self.reject(RejectReason::NonFinite, "IMU");
        }
        let t_us = self.align(comp, remote_us, rx_us);
        DecodeOutcome::Event(InputEvent::Imu(Imu {
            t_us,
            remote_time_us: remote_us,
            accel_b,
            gyro_b,
            source,
        }))
    }
}

fn v3(x: f32, y: f32, z: f32) -> Vector3<f64> {
    Vector3::new(f64::from(x), f64::from(y), f64::from(z))
}

fn finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// A MAVLink quaternion (w, x, y, z) as a unit quaternion; rejects non-finite values and
/// norms outside [0.9, 1.1] (a zero quaternion is PX4's "invalid").
pub fn quaternion(q: [f32; 4]) -> Result<UnitQuaternion<f64>, RejectReason> {
    if q.iter().any(|x| !x.is_finite()) {
        return Err(RejectReason::NonFinite);
    }
    let q = Quaternion::new(
        f64::from(q[0]),
        f64::from(q[1]),
        f64::from(q[2]),
        f64::from(q[3]),
    );
    let n = q.norm();
    if !(0.9..=1.1).contains(&n) {
        return Err(RejectReason::BadQuaternion);
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// Euler angles (roll φ, pitch θ, yaw ψ; aerospace ZYX: R = Rz(ψ)·Ry(θ)·Rx(φ)) to the
/// body→world quaternion, as in MAVLink ATTITUDE.
pub fn euler_zyx_to_quaternion(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    let (sr, cr) = (0.5 * roll).sin_cos();
    let (sp, cp) = (0.5 * pitch).sin_cos();
    let (sy, cy) = (0.5 * yaw).sin_cos();
    UnitQuaternion::from_quaternion(Quaternion::new(
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ))
}

/// Extends a wrapping u32 µs timestamp (SERVO_OUTPUT_RAW.time_usec wraps after 71.6 min)
/// to the 64-bit value closest to `reference` (the newest boot time seen in other
/// messages). Without a reference the value is taken as is.
pub fn unwrap_u32_us(v: u32, reference: Option<u64>) -> u64 {
    let Some(r) = reference else {
        return u64::from(v);
    };
    const WRAP: i128 = 1 << 32;
    let base = (i128::from(r) / WRAP) * WRAP + i128::from(v);
    let best = [base - WRAP, base, base + WRAP]
        .into_iter()
        .filter(|c| *c >= 0)
        .min_by_key(|c| (c - i128::from(r)).abs())
        .unwrap_or(i128::from(v));
    best as u64
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn dec() -> Decoder {
        Decoder::new(DecoderConfig::default())
    }

    fn event(o: DecodeOutcome) -> InputEvent {
        match o {
            DecodeOutcome::Event(e) => e,
            other => panic!("expected an event, got {other:?}"),
        }
    }

    fn close(a: &Vector3<f64>, b: &Vector3<f64>, tol: f64) {
        assert!((a - b).norm() < tol, "{a:?} vs {b:?}");
    }

    fn odometry(q: [f32; 4], v: [f32; 3], child: d::MavFrame) -> MavMessage {
        MavMessage::ODOMETRY(d::ODOMETRY_DATA {
            time_usec: 5_000_000,
            x: 1.0,
            y: 2.0,
            z: -3.0,
            q,
            vx: v[0],
            vy: v[1],
            vz: v[2],
            rollspeed: 0.1,
            pitchspeed: -0.2,
            yawspeed: 0.3,
            frame_id: d::MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: child,
            quality: 100,
            ..Default::default()
        })
    }

    #[test]
    fn scaled_imu_units() {
        let mut dc = dec();
        let m = MavMessage::SCALED_IMU(d::SCALED_IMU_DATA {
            time_boot_ms: 1000,
            xacc: 1000,
            yacc: -500,
            zacc: -1000,
            xgyro: 1000,
            ygyro: -250,
            zgyro: 0,
            ..Default::default()
        });
        let InputEvent::Imu(imu) = event(dc.decode(1, &m, 2_000_000)) else {
            panic!()
        };
        // 1000 mG = 9.80665 m/s², 1000 mrad/s = 1 rad/s.
        close(
            &imu.accel_b,
            &Vector3::new(9.80665, -4.903325, -9.80665),
            1e-12,
        );
        close(&imu.gyro_b, &Vector3::new(1.0, -0.25, 0.0), 1e-12);
        assert_eq!(imu.remote_time_us, 1_000_000);
        assert_eq!(imu.t_us, 2_000_000); // first sample: aligned to its arrival
        assert_eq!(imu.source, ImuSource::ScaledImu);
    }

    #[test]
    fn raw_imu_needs_a_scale() {
        let m = MavMessage::RAW_IMU(d::RAW_IMU_DATA {
            time_usec: 1_000,
            zacc: -1000,
            xgyro: 500,
            ..Default::default()
        });
        let mut dc = dec();
        assert_eq!(
            dc.decode(1, &m, 0),
            DecodeOutcome::Rejected(RejectReason::RawImuUnscaled)
        );
        assert_eq!(dc.rejects(RejectReason::RawImuUnscaled), 1);
        let mut dc = Decoder::new(DecoderConfig {
            raw_imu: RawImuScale::ARDUPILOT,
            ..Default::default()
        });
        let InputEvent::Imu(imu) = event(dc.decode(1, &m, 0)) else {
            panic!()
        };
        close(&imu.accel_b, &Vector3::new(0.0, 0.0, -G0), 1e-12);
        close(&imu.gyro_b, &Vector3::new(0.5, 0.0, 0.0), 1e-12);
    }

    #[test]
    fn highres_imu_preferred_over_scaled() {
        let mut dc = dec();
        let h = MavMessage::HIGHRES_IMU(d::HIGHRES_IMU_DATA {
            time_usec: 10_000,
            zacc: -9.81,
            xgyro: 0.5,
            fields_updated: d::HighresImuUpdatedFlags::from_bits_truncate(0x3f),
            ..Default::default()
        });
        let InputEvent::Imu(imu) = event(dc.decode(1, &h, 0)) else {
            panic!()
        };
        close(&imu.accel_b, &Vector3::new(0.0, 0.0, -9.81), 1e-6);
        let s = MavMessage::SCALED_IMU(d::SCALED_IMU_DATA::default());
        assert_eq!(dc.decode(1, &s, 100_000), DecodeOutcome::Superseded);
        // After the supersede window, the fallback is used again.
        assert!(matches!(dc.decode(1, &s, 700_000), DecodeOutcome::Event(_)));
        // NaN rejected and counted.
        let bad = MavMessage::HIGHRES_IMU(d::HIGHRES_IMU_DATA {
            xacc: f32::NAN,
            fields_updated: d::HighresImuUpdatedFlags::from_bits_truncate(0x3f),
            ..Default::default()
        });
        assert_eq!(
            dc.decode(1, &bad, 800_000),
            DecodeOutcome::Rejected(RejectReason::NonFinite)
        );
        assert_eq!(dc.rejects(RejectReason::NonFinite), 1);
        // Gyro not updated in this sample: rejected with its own reason.
        let partial = MavMessage::HIGHRES_IMU(d::HIGHRES_IMU_DATA {
            fields_updated: d::HighresImuUpdatedFlags::from_bits_truncate(0x07),
            ..Default::default()
        });
        assert_eq!(
            dc.decode(1, &partial, 900_000),
            DecodeOutcome::Rejected(RejectReason::ImuFieldsNotUpdated)
        );
    }

    #[test]
    fn euler_to_quaternion_matches_rotation_axes() {
        // Yaw 90°: body x (nose) points East.
        let q = euler_zyx_to_quaternion(0.0, 0.0, FRAC_PI_2);
        close(&(q * Vector3::x()), &Vector3::y(), 1e-12);
        // Pitch +30° (nose up): nose has a negative down component.
        let p = 30f64.to_radians();
        let q = euler_zyx_to_quaternion(0.0, p, 0.0);
        close(
            &(q * Vector3::x()),
            &Vector3::new(p.cos(), 0.0, -p.sin()),
            1e-12,
        );
        // Roll +20° (right wing down): body y gets a positive down component.
        let r = 20f64.to_radians();
        let q = euler_zyx_to_quaternion(r, 0.0, 0.0);
        close(
            &(q * Vector3::y()),
            &Vector3::new(0.0, r.cos(), r.sin()),
            1e-12,
        );
        // A general attitude equals the product of elementary rotations Rz·Ry·Rx, and
        // going back gives the same angles.
        let (r, p, y) = (0.3, -0.4, 2.5);
        let q = euler_zyx_to_quaternion(r, p, y);
        let prod = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), y)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), p)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), r);
        assert!(q.angle_to(&prod) < 1e-12);
        let (r2, p2, y2) = q.euler_angles();
        assert!((r - r2).abs() < 1e-12 && (p - p2).abs() < 1e-12 && (y - y2).abs() < 1e-12);
    }

    #[test]
    fn attitude_combined_with_local_position() {
        let mut dc = dec();
        let att = MavMessage::ATTITUDE(d::ATTITUDE_DATA {
            time_boot_ms: 1_020,
            roll: 0.0,
            pitch: 0.0,
            yaw: FRAC_PI_2 as f32,
            rollspeed: 0.01,
            pitchspeed: 0.02,
            yawspeed: 0.03,
        });
        // No position yet: buffered.
        assert_eq!(dc.decode(1, &att, 0), DecodeOutcome::Buffered);
        let lpn = MavMessage::LOCAL_POSITION_NED(d::LOCAL_POSITION_NED_DATA {
            time_boot_ms: 1_000,
            x: 10.0,
            y: -5.0,
            z: -2.0,
            vx: 1.0,
            vy: 0.0,
            vz: -0.5,
        });
        assert_eq!(dc.decode(1, &lpn, 10_000), DecodeOutcome::Buffered);
        let InputEvent::Odometry(o) = event(dc.decode(1, &att, 30_000)) else {
            panic!()
        };
        // Position predicted 20 ms ahead with the velocity.
        close(&o.p_w, &Vector3::new(10.02, -5.0, -2.01), 1e-6);
        close(&o.v_w, &Vector3::new(1.0, 0.0, -0.5), 1e-6);
        close(&o.omega_b, &Vector3::new(0.01, 0.02, 0.03), 1e-6);
        close(&(o.q_wb * Vector3::x()), &Vector3::y(), 1e-6);
        assert_eq!(o.source, OdometrySource::AttitudeEuler);
        // ATTITUDE_QUATERNION (w, x, y, z) for the same yaw gives the same attitude.
        let h = (FRAC_PI_2 / 2.0) as f32;
        let aq = MavMessage::ATTITUDE_QUATERNION(d::ATTITUDE_QUATERNION_DATA {
            time_boot_ms: 1_030,
            q1: h.cos(),
            q4: h.sin(),
            ..Default::default()
        });
        let InputEvent::Odometry(o2) = event(dc.decode(1, &aq, 40_000)) else {
            panic!()
        };
        assert!(o2.q_wb.angle_to(&o.q_wb) < 1e-6);
        // Too old a position (> 100 ms): not combined.
        let late = MavMessage::ATTITUDE(d::ATTITUDE_DATA {
            time_boot_ms: 1_200,
            ..Default::default()
        });
        assert_eq!(dc.decode(1, &late, 200_000), DecodeOutcome::Buffered);
    }

    #[test]
    fn odometry_body_velocity_rotated_to_ned() {
        let mut dc = dec();
        // Yaw 90° (nose East), pitch 0: body forward velocity 2 m/s is 2 m/s East.
        let h = (FRAC_PI_2 / 2.0) as f32;
        let q = [h.cos(), 0.0, 0.0, h.sin()];
        let m = odometry(q, [2.0, 0.5, 0.1], d::MavFrame::MAV_FRAME_BODY_FRD);
        let InputEvent::Odometry(o) = event(dc.decode(1, &m, 100)) else {
            panic!()
        };
        // body (2, 0.5, 0.1) → NED: forward→East, right→South (−North), down→down.
        close(&o.v_w, &Vector3::new(-0.5, 2.0, 0.1), 1e-6);
        close(&o.p_w, &Vector3::new(1.0, 2.0, -3.0), 1e-6);
        assert_eq!(o.reset_counter, Some(0));
        // Velocity already in NED: unchanged.
        let m = odometry(q, [2.0, 0.5, 0.1], d::MavFrame::MAV_FRAME_LOCAL_NED);
        let InputEvent::Odometry(o) = event(dc.decode(1, &m, 200)) else {
            panic!()
        };
        close(&o.v_w, &Vector3::new(2.0, 0.5, 0.1), 1e-6);
        // The fallback attitude is superseded while ODOMETRY flows.
        let att = MavMessage::ATTITUDE(d::ATTITUDE_DATA::default());
        assert_eq!(dc.decode(1, &att, 300), DecodeOutcome::Superseded);
    }

    #[test]
    fn odometry_rejections() {
        let mut dc = dec();
        let zero_q = odometry([0.0; 4], [0.0; 3], d::MavFrame::MAV_FRAME_BODY_FRD);
        assert_eq!(
            dc.decode(1, &zero_q, 0),
            DecodeOutcome::Rejected(RejectReason::BadQuaternion)
        );
        let mut failed = odometry(
            [1.0, 0.0, 0.0, 0.0],
            [0.0; 3],
            d::MavFrame::MAV_FRAME_BODY_FRD,
        );
        if let MavMessage::ODOMETRY(m) = &mut failed {
            m.quality = -1;
        }
        assert_eq!(
            dc.decode(1, &failed, 0),
            DecodeOutcome::Rejected(RejectReason::OdometryFailed)
        );
        let mut frd = odometry(
            [1.0, 0.0, 0.0, 0.0],
            [0.0; 3],
            d::MavFrame::MAV_FRAME_BODY_FRD,
        );
        if let MavMessage::ODOMETRY(m) = &mut frd {
            m.frame_id = d::MavFrame::MAV_FRAME_LOCAL_FRD;
        }
        assert_eq!(
            dc.decode(1, &frd, 0),
            DecodeOutcome::Rejected(RejectReason::UnsupportedFrame)
        );
        let nan = odometry(
            [1.0, 0.0, 0.0, 0.0],
            [f32::NAN, 0.0, 0.0],
            d::MavFrame::MAV_FRAME_BODY_FRD,
        );
        assert_eq!(
            dc.decode(1, &nan, 0),
            DecodeOutcome::Rejected(RejectReason::NonFinite)
        );
        assert_eq!(dc.rejects(RejectReason::BadQuaternion), 1);
        assert_eq!(dc.rejects(RejectReason::OdometryFailed), 1);
        assert_eq!(dc.rejects(RejectReason::UnsupportedFrame), 1);
    }

    #[test]
    fn motor_outputs() {
        let mut dc = dec();
        let m = MavMessage::SERVO_OUTPUT_RAW(d::SERVO_OUTPUT_RAW_DATA {
            time_usec: 123_456,
            servo1_raw: 1100,
            servo2_raw: 1500,
            servo6_raw: 1900,
            servo9_raw: 1200,
            port: 1,
            ..Default::default()
        });
        let InputEvent::Motors(mo) = event(dc.decode(1, &m, 0)) else {
            panic!()
        };
        assert_eq!(mo.port, 1);
        assert_eq!(mo.pwm(1), Some(1100.0));
        assert_eq!(mo.pwm(2), Some(1500.0));
        assert_eq!(mo.pwm(3), None); // 0 = unused
        assert_eq!(mo.pwm(6), Some(1900.0));
        assert_eq!(mo.pwm(9), Some(1200.0));
        assert_eq!(mo.pwm(0), None);
        assert_eq!(mo.pwm(33), None);
        let mut act = [0f32; 32];
        act[..4].copy_from_slice(&[0.0, 0.5, 1.0, f32::NAN]);
        let a = MavMessage::ACTUATOR_OUTPUT_STATUS(d::ACTUATOR_OUTPUT_STATUS_DATA {
            time_usec: 1_000,
            active: 4,
            actuator: act,
        });
        assert_eq!(dc.decode(1, &a, 1_000), DecodeOutcome::Superseded);
        let mut dc = Decoder::new(DecoderConfig {
            actuator_units: ActuatorUnits::Normalized {
                pwm_min: 1000.0,
                pwm_max: 2000.0,
            },
            ..Default::default()
        });
        let InputEvent::Motors(mo) = event(dc.decode(1, &a, 0)) else {
            panic!()
        };
        assert_eq!(
            [mo.pwm(1), mo.pwm(2), mo.pwm(3), mo.pwm(4), mo.pwm(5)],
            [Some(1000.0), Some(1500.0), Some(2000.0), None, None]
        );
        let empty = MavMessage::SERVO_OUTPUT_RAW(d::SERVO_OUTPUT_RAW_DATA::default());
        assert_eq!(
            dc.decode(1, &empty, 0),
            DecodeOutcome::Rejected(RejectReason::NoMotorChannels)
        );
    }

    #[test]
    fn whisker_raw() {
        let mut dc = dec();
        let m = MavMessage::WHISKER_RAW(d::WHISKER_RAW_DATA {
            time_usec: 77,
            bx: 10.0,
            by: -20.0,
            bz: 3000.0,
            temperature: 31.5,
            sensor_id: 2,
            status: d::WhiskerStatus::WHISKER_STATUS_OK,
        });
        let InputEvent::Whisker(w) = event(dc.decode(42, &m, 5)) else {
            panic!()
        };
        assert_eq!((w.sensor_id, w.status, w.component_id), (2, 1, 42));
        close(&w.b_chip_ut, &Vector3::new(10.0, -20.0, 3000.0), 1e-9);
        let bad = MavMessage::WHISKER_RAW(d::WHISKER_RAW_DATA {
            bx: f32::NAN,
            status: d::WhiskerStatus::WHISKER_STATUS_OK,
            ..Default::default()
        });
        assert_eq!(
            dc.decode(42, &bad, 6),
            DecodeOutcome::Rejected(RejectReason::NonFinite)
        );
        // A read error with NaN fields is passed on with its status (the estimator's
        // health logic wants to see it).
        let err = MavMessage::WHISKER_RAW(d::WHISKER_RAW_DATA {
            bx: f32::NAN,
            status: d::WhiskerStatus::WHISKER_STATUS_READ_ERROR,
            ..Default::default()
        });
        assert!(matches!(dc.decode(42, &err, 7), DecodeOutcome::Event(_)));
    }

    #[test]
    fn u32_time_unwrap() {
        let w = 1u64 << 32;
        assert_eq!(unwrap_u32_us(5, None), 5);
        assert_eq!(unwrap_u32_us(100, Some(w + 50)), w + 100);
        // Just before a wrap, reference just after it.
        assert_eq!(unwrap_u32_us(u32::MAX - 10, Some(w + 5)), w - 11);
        assert_eq!(unwrap_u32_us(1000, Some(900)), 1000);
    }

    #[test]
    fn autopilot_reboot_is_reported() {
        let mut dc = dec();
        let imu = |t: u32| {
            MavMessage::SCALED_IMU(d::SCALED_IMU_DATA {
                time_boot_ms: t,
                ..Default::default()
            })
        };
        for k in 0..100 {
            dc.decode(1, &imu(60_000 + k * 10), i64::from(k) * 10_000);
        }
        assert!(dc.take_clock_resets().is_empty());
        dc.decode(1, &imu(1_500), 1_100_000);
        assert_eq!(
            dc.take_clock_resets(),
            vec![(1, ClockReset::RemoteWentBack)]
        );
    }
}
