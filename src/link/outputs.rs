//! Builders for the messages the daemon sends, from plain vectors and covariances.
//!
//! The daemon fills the inputs from the estimator's output; these functions only do the
//! MAVLink conventions (`docs/design.md` §2.2, §2.5):
//! - HEARTBEAT: MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE.
//! - COMMAND_LONG(MAV_CMD_SET_MESSAGE_INTERVAL): param1 message id, param2 interval [µs].
//! - STATUSTEXT: ≤ 50 bytes in one message with id 0; longer texts in 50-byte chunks
//!   sharing a non-zero id, chunk_seq from 0, the last chunk null-terminated (an empty
//!   terminating chunk when the length is a multiple of 50), as common.xml specifies.
//! - WIND_COV: wind in NED [m/s] with the real vertical component; despite their names
//!   `var_horiz`/`var_vert` are 1-σ *variability* of the 1 Hz low-passed wind [m/s]
//!   (see [`WindVariability`]) and `horiz_accuracy`/`vert_accuracy` the 1-σ accuracy of
//!   the estimate [m/s] (from its covariance).
//! - WIND (#168, ardupilotmega): `direction` the wind comes FROM, degrees clockwise from
//!   north in [0, 360) (a wind blowing toward the east comes from 270°); `speed` the
//!   horizontal speed [m/s]; `speed_z` the NED down component [m/s] (positive = air moving
//!   down; the spec gives no sign, this is ArduPilot's convention). ArduPilot's own WIND
//!   (`GCS_MAVLINK::send_wind`) is `degrees(atan2(-wind_e, -wind_n))`, the same bearing
//!   but in (−180, 180], and `speed` = |wind| in 3-D, equal to ours whenever its wind has
//!   no vertical component (EKF3 estimates none); we follow the spec's "speed in ground
//!   plane" because our wind is 3-D. MAVProxy's console and Mission Planner show the
//!   bearing and speed as sent. `tests/gcs/test_live.py` checks these against WIND_COV
//!   as pymavlink decodes them from a live daemon.
//! - DEBUG_VECT named `F_TOUCH`, `F_DRAG` (world NED [N]) and `V_AIR` (body FRD [m/s]).
//! - AIRFLOW_ESTIMATE (project dialect): everything with variances.

use super::streams::{IntervalCommand, MAV_CMD_SET_MESSAGE_INTERVAL};
use crate::dialect::{self as d, MavMessage};
use nalgebra::{Matrix3, Vector3};

/// HEARTBEAT of an onboard controller.
pub fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(d::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: d::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: d::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: d::MavModeFlag::empty(),
        system_status: d::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// COMMAND_LONG(MAV_CMD_SET_MESSAGE_INTERVAL) to (`target_system`, `target_component`).
pub fn set_message_interval(
    target_system: u8,
    target_component: u8,
    cmd: &IntervalCommand,
) -> MavMessage {
    debug_assert_eq!(
        d::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL as u32,
        u32::from(MAV_CMD_SET_MESSAGE_INTERVAL)
    );
    let command = d::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL;
    MavMessage::COMMAND_LONG(d::COMMAND_LONG_DATA {
        param1: cmd.msg_id as f32,
        param2: cmd.interval_us,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        // param7: response target, 0 = the requesting address (the default).
        param7: 0.0,
        command,
        target_system,
        target_component,
        confirmation: cmd.confirmation,
    })
}

/// STATUSTEXT chunking with an id counter for multi-chunk texts.
#[derive(Debug, Clone, Default)]
pub struct StatusTextBuilder {
    last_id: u16,
}

/// Longest text sent (255 chunks of 50 bytes); longer texts are cut.
pub const MAX_STATUSTEXT_BYTES: usize = 255 * 50;

impl StatusTextBuilder {
    /// A builder; ids start at 1.
    pub fn new() -> Self {
        Self::default()
    }

    /// The STATUSTEXT message(s) for `text` (UTF-8; chunk boundaries fall on bytes, the
    /// receiver reassembles the bytes).
    pub fn build(&mut self, severity: d::MavSeverity, text: &str) -> Vec<MavMessage> {
        let bytes = &text.as_bytes()[..text.len().min(MAX_STATUSTEXT_BYTES)];
        let one = |chunk: &[u8], id: u16, seq: u8| {
            let mut data = [0u8; 50];
            data[..chunk.len()].copy_from_slice(chunk);
            MavMessage::STATUSTEXT(d::STATUSTEXT_DATA {
                severity,
                text: data.into(),
                id,
                chunk_seq: seq,
            })
        };
        if bytes.len() <= 50 {
            return vec![one(bytes, 0, 0)];
        }
        self.last_id = self.last_id.wrapping_add(1).max(1);
        let id = self.last_id;
        let mut out: Vec<MavMessage> = bytes
            .chunks(50)
            .enumerate()
            .map(|(i, c)| one(c, id, i as u8))
            .collect();
        if bytes.len().is_multiple_of(50) && out.len() < 256 {
            // Every chunk is full (no null): an empty chunk marks the end.
            let seq = out.len() as u8;
            out.push(one(&[], id, seq));
        }
        out
    }
}

/// The wind estimate to publish.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindReport {
    /// Timestamp [µs] (boot time or UNIX epoch).
    pub time_usec: u64,
    /// Wind velocity in world NED [m/s] (where the air moves to).
    pub v_wind_w: Vector3<f64>,
    /// Covariance of `v_wind_w` [m²/s²].
    pub cov_wind_w: Matrix3<f64>,
    /// 1-σ variability of the 1 Hz low-passed wind, horizontal and vertical [m/s]
    /// (NaN if unknown).
    pub variability: (f64, f64),
    /// Altitude AMSL of the estimate [m] (NaN if unknown).
    pub wind_alt_m: f64,
}

/// Horizontal and vertical 1-σ accuracy from a NED covariance: σ_h = √(P_nn + P_ee) (the
/// RMS of the horizontal error vector's length), σ_v = √P_dd.
pub fn wind_accuracy(cov: &Matrix3<f64>) -> (f64, f64) {
    (
        (cov[(0, 0)] + cov[(1, 1)]).max(0.0).sqrt(),
        cov[(2, 2)].max(0.0).sqrt(),
    )
}

/// WIND_COV (#231).
pub fn wind_cov(r: &WindReport) -> MavMessage {
    let (acc_h, acc_v) = wind_accuracy(&r.cov_wind_w);
    MavMessage::WIND_COV(d::WIND_COV_DATA {
        time_usec: r.time_usec,
        wind_x: r.v_wind_w.x as f32,
        wind_y: r.v_wind_w.y as f32,
        wind_z: r.v_wind_w.z as f32,
        var_horiz: r.variability.0 as f32,
        var_vert: r.variability.1 as f32,
        wind_alt: r.wind_alt_m as f32,
        horiz_accuracy: acc_h as f32,
        vert_accuracy: acc_v as f32,
    })
}

/// (direction the wind comes from [deg, 0..360), horizontal speed [m/s], NED down
/// component [m/s]) of a wind velocity in NED.
pub fn wind_direction_speed(v_wind_w: &Vector3<f64>) -> (f64, f64, f64) {
    let speed = v_wind_w.x.hypot(v_wind_w.y);
    // Coming FROM is the opposite of where the air goes.
    let mut dir = (-v_wind_w.y).atan2(-v_wind_w.x).to_degrees();
    if dir < 0.0 {
        dir += 360.0;
    }
    if dir >= 360.0 {
        dir -= 360.0;
    }
    (dir, speed, v_wind_w.z)
}

/// WIND (#168, ardupilotmega).
pub fn wind(v_wind_w: &Vector3<f64>) -> MavMessage {
    let (direction, speed, speed_z) = wind_direction_speed(v_wind_w);
    MavMessage::WIND(d::WIND_DATA {
        direction: direction as f32,
        speed: speed as f32,
        speed_z: speed_z as f32,
    })
}

/// The named vectors sent as DEBUG_VECT.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DebugVector {
    /// Interaction force, world NED [N].
    FTouch,
    /// Aerodynamic drag, world NED [N].
    FDrag,
    /// Relative airflow, body FRD [m/s].
    VAir,
}

impl DebugVector {
    /// The DEBUG_VECT name (≤ 10 characters).
    pub fn name(self) -> &'static str {
        match self {
            DebugVector::FTouch => "F_TOUCH",
            DebugVector::FDrag => "F_DRAG",
            DebugVector::VAir => "V_AIR",
        }
    }
}

/// DEBUG_VECT with one of the project's names.
pub fn debug_vect(which: DebugVector, time_usec: u64, v: &Vector3<f64>) -> MavMessage {
    MavMessage::DEBUG_VECT(d::DEBUG_VECT_DATA {
        time_usec,
        x: v.x as f32,
        y: v.y as f32,
        z: v.z as f32,
        name: which.name().into(),
    })
}

/// The full estimate, as AIRFLOW_ESTIMATE carries it (variances per axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirflowReport {
    /// Timestamp [µs].
    pub time_usec: u64,
    /// Wind, world NED [m/s].
    pub v_wind_w: Vector3<f64>,
    /// Variance of `v_wind_w` per axis [m²/s²].
    pub var_wind_w: Vector3<f64>,
    /// Relative airflow, body FRD [m/s].
    pub v_air_b: Vector3<f64>,
    /// Variance of `v_air_b` per axis [m²/s²].
    pub var_air_b: Vector3<f64>,
    /// Drag force, world NED [N].
    pub f_drag_w: Vector3<f64>,
    /// Variance of `f_drag_w` per axis [N²].
    pub var_drag_w: Vector3<f64>,
    /// Interaction force, world NED [N].
    pub f_touch_w: Vector3<f64>,
    /// Variance of `f_touch_w` per axis [N²].
    pub var_touch_w: Vector3<f64>,
    /// Airflow source.
    pub source: d::AirflowSource,
    /// Health bits.
    pub health: d::AirflowHealth,
}

/// AIRFLOW_ESTIMATE (project dialect); f_ext = f_drag + f_touch.
pub fn airflow_estimate(r: &AirflowReport) -> MavMessage {
    let f = |x: f64| x as f32;
    let ext = r.f_drag_w + r.f_touch_w;
    MavMessage::AIRFLOW_ESTIMATE(d::AIRFLOW_ESTIMATE_DATA {
        time_usec: r.time_usec,
        wind_n: f(r.v_wind_w.x),
        wind_e: f(r.v_wind_w.y),
        wind_d: f(r.v_wind_w.z),
        wind_var_n: f(r.var_wind_w.x),
        wind_var_e: f(r.var_wind_w.y),
        wind_var_d: f(r.var_wind_w.z),
        v_air_x: f(r.v_air_b.x),
        v_air_y: f(r.v_air_b.y),
        v_air_z: f(r.v_air_b.z),
        v_air_var_x: f(r.var_air_b.x),
        v_air_var_y: f(r.var_air_b.y),
        v_air_var_z: f(r.var_air_b.z),
        f_drag_n: f(r.f_drag_w.x),
        f_drag_e: f(r.f_drag_w.y),
        f_drag_d: f(r.f_drag_w.z),
        f_drag_var_n: f(r.var_drag_w.x),
        f_drag_var_e: f(r.var_drag_w.y),
        f_drag_var_d: f(r.var_drag_w.z),
        f_touch_n: f(r.f_touch_w.x),
        f_touch_e: f(r.f_touch_w.y),
        f_touch_d: f(r.f_touch_w.z),
        f_touch_var_n: f(r.var_touch_w.x),
        f_touch_var_e: f(r.var_touch_w.y),
        f_touch_var_d: f(r.var_touch_w.z),
        f_ext_n: f(ext.x),
        f_ext_e: f(ext.y),
        f_ext_d: f(ext.z),
        airflow_source: r.source,
        health: r.health,
    })
}

/// Wind variability for WIND_COV.var_horiz/var_vert: the wind estimate is low-passed at
/// 1 Hz (first order), and the 1-σ of that signal about its slow mean is tracked with an
/// exponential window of `window_s` (default 10 s). σ_h combines north and east as
/// √(σ_n² + σ_e²).
#[derive(Debug, Clone)]
pub struct WindVariability {
    window_s: f64,
    lp: Option<Vector3<f64>>,
    mean: Vector3<f64>,
    var: Vector3<f64>,
}

impl Default for WindVariability {
    fn default() -> Self {
        Self::new(10.0)
    }
}

impl WindVariability {
    /// A tracker with an averaging window of `window_s` seconds.
    pub fn new(window_s: f64) -> Self {
        Self {
            window_s: window_s.max(1.0),
            lp: None,
            mean: Vector3::zeros(),
            var: Vector3::zeros(),
        }
    }

    /// Feeds one wind estimate `dt` seconds after the previous one; returns (σ_h, σ_v)
    /// [m/s]. Non-finite inputs are ignored.
    pub fn update(&mut self, v_wind_w: &Vector3<f64>, dt: f64) -> (f64, f64) {
        if v_wind_w.iter().all(|x| x.is_finite()) && dt.is_finite() && dt >= 0.0 {
            match self.lp {
                None => {
                    self.lp = Some(*v_wind_w);
                    self.mean = *v_wind_w;
                }
                Some(lp) => {
                    let tau = 1.0 / (2.0 * std::f64::consts::PI); // 1 Hz cut-off
                    let a = dt / (tau + dt);
                    let lp = lp + (v_wind_w - lp) * a;
                    self.lp = Some(lp);
                    let b = dt / (self.window_s + dt);
                    let dev = lp - self.mean;
                    self.mean += dev * b;
                    self.var = self.var * (1.0 - b) + dev.component_mul(&dev) * b;
                }
            }
        }
        ((self.var.x + self.var.y).sqrt(), self.var.z.sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::framing::encode_v2;
    use mavlink_core::MavHeader;

    #[test]
    fn heartbeat_identity() {
        let MavMessage::HEARTBEAT(h) = heartbeat() else {
            panic!()
        };
        assert_eq!(h.mavtype, d::MavType::MAV_TYPE_ONBOARD_CONTROLLER);
        assert_eq!(h.autopilot, d::MavAutopilot::MAV_AUTOPILOT_INVALID);
        // On the wire: type 18, autopilot 8, from component 191.
        let f = encode_v2(
            MavHeader {
                system_id: 7,
                component_id: 191,
                sequence: 0,
            },
            &heartbeat(),
        );
        assert_eq!((f[5], f[6]), (7, 191));
        assert_eq!((f[14], f[15]), (18, 8));
    }

    #[test]
    fn set_message_interval_fields() {
        let c = IntervalCommand {
            msg_id: 331,
            interval_us: 20_000.0,
            confirmation: 2,
        };
        let MavMessage::COMMAND_LONG(m) = set_message_interval(1, 1, &c) else {
            panic!()
        };
        assert_eq!(m.command, d::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
        assert_eq!((m.param1, m.param2, m.confirmation), (331.0, 20_000.0, 2));
        assert_eq!((m.target_system, m.target_component), (1, 1));
    }

    fn text_of(m: &MavMessage) -> (Vec<u8>, u16, u8) {
        let MavMessage::STATUSTEXT(s) = m else {
            panic!()
        };
        let end = s.text.iter().position(|&b| b == 0).unwrap_or(50);
        (s.text[..end].to_vec(), s.id, s.chunk_seq)
    }

    #[test]
    fn statustext_chunking() {
        let mut b = StatusTextBuilder::new();
        let sev = d::MavSeverity::MAV_SEVERITY_WARNING;
        // Short: one message, id 0.
        let m = b.build(sev, "contact detected");
        assert_eq!(m.len(), 1);
        assert_eq!(text_of(&m[0]), (b"contact detected".to_vec(), 0, 0));
        // Exactly 50 bytes: still one message (no terminator needed, id 0).
        let fifty = "x".repeat(50);
        assert_eq!(b.build(sev, &fifty).len(), 1);
        // 120 bytes: 50 + 50 + 20, id 1, chunk_seq 0..=2, reassembles to the input.
        let long: String = (0..120).map(|i| (b'a' + (i % 26) as u8) as char).collect();
        let m = b.build(sev, &long);
        let parts: Vec<_> = m.iter().map(text_of).collect();
        assert_eq!(
            parts.iter().map(|p| (p.1, p.2)).collect::<Vec<_>>(),
            vec![(1, 0), (1, 1), (1, 2)]
        );
        assert_eq!(
            parts.iter().map(|p| p.0.len()).collect::<Vec<_>>(),
            vec![50, 50, 20]
        );
        let joined: Vec<u8> = parts.iter().flat_map(|p| p.0.clone()).collect();
        assert_eq!(joined, long.as_bytes());
        // 100 bytes: two full chunks plus an empty terminator, next id 2.
        let m = b.build(sev, &"y".repeat(100));
        let parts: Vec<_> = m.iter().map(text_of).collect();
        assert_eq!(parts.len(), 3);
        assert_eq!((parts[2].0.len(), parts[2].1, parts[2].2), (0, 2, 2));
    }

    #[test]
    fn wind_direction_conventions() {
        // (wind velocity NED, expected FROM direction [deg], horizontal speed)
        let table = [
            (Vector3::new(-5.0, 0.0, 0.0), 0.0, 5.0), // blowing south: from north
            (Vector3::new(0.0, -3.0, 0.0), 90.0, 3.0), // blowing west: from east
            (Vector3::new(4.0, 0.0, 0.0), 180.0, 4.0), // blowing north: from south
            (Vector3::new(0.0, 2.0, 1.0), 270.0, 2.0), // blowing east: from west
            (Vector3::new(-1.0, -1.0, 0.0), 45.0, 2f64.sqrt()), // from north-east
            (Vector3::new(3.0, -4.0, -0.5), 126.869_897_645_844, 5.0),
        ];
        for (v, dir, speed) in table {
            let (d_, s, z) = wind_direction_speed(&v);
            assert!((d_ - dir).abs() < 1e-9, "{v:?}: {d_} vs {dir}");
            assert!((0.0..360.0).contains(&d_));
            assert!((s - speed).abs() < 1e-12);
            assert_eq!(z, v.z);
            let MavMessage::WIND(w) = wind(&v) else {
                panic!()
            };
            assert!((f64::from(w.direction) - dir).abs() < 1e-4);
            assert_eq!(w.speed_z, v.z as f32);
        }
    }

    #[test]
    fn wind_cov_fields() {
        let cov = Matrix3::from_diagonal(&Vector3::new(0.09, 0.16, 0.04));
        let r = WindReport {
            time_usec: 9,
            v_wind_w: Vector3::new(1.0, 2.0, -0.7),
            cov_wind_w: cov,
            variability: (0.8, 0.3),
            wind_alt_m: f64::NAN,
        };
        let MavMessage::WIND_COV(m) = wind_cov(&r) else {
            panic!()
        };
        assert_eq!((m.wind_x, m.wind_y, m.wind_z), (1.0, 2.0, -0.7)); // real vertical wind
        assert_eq!((m.var_horiz, m.var_vert), (0.8, 0.3));
        assert!((m.horiz_accuracy - 0.5).abs() < 1e-6); // √(0.09 + 0.16)
        assert!((m.vert_accuracy - 0.2).abs() < 1e-6);
        assert!(m.wind_alt.is_nan());
    }

    #[test]
    fn wind_variability_of_a_gust() {
        // Steady wind: no variability.
        let mut w = WindVariability::default();
        let mut s = (0.0, 0.0);
        for _ in 0..500 {
            s = w.update(&Vector3::new(3.0, 0.0, 0.0), 0.1);
        }
        assert!(s.0 < 1e-9 && s.1 < 1e-9);
        // 0.1 Hz sinusoid of 1 m/s amplitude north (passes the 1 Hz low-pass almost
        // unattenuated): σ ≈ 1/√2 after a few periods, vertical still 0.
        for k in 0..3000 {
            let t = k as f64 * 0.1;
            s = w.update(
                &Vector3::new(3.0 + (2.0 * std::f64::consts::PI * 0.1 * t).sin(), 0.0, 0.0),
                0.1,
            );
        }
        assert!((s.0 - 0.707).abs() < 0.15, "{s:?}");
        assert!(s.1 < 1e-9);
    }

    #[test]
    fn debug_vect_names_and_airflow_estimate() {
        let MavMessage::DEBUG_VECT(m) =
            debug_vect(DebugVector::FTouch, 5, &Vector3::new(1.0, -2.0, 3.0))
        else {
            panic!()
        };
        assert_eq!(m.name.to_str().unwrap(), "F_TOUCH");
        assert_eq!((m.x, m.y, m.z, m.time_usec), (1.0, -2.0, 3.0, 5));
        assert_eq!(DebugVector::FDrag.name(), "F_DRAG");
        assert_eq!(DebugVector::VAir.name(), "V_AIR");
        let r = AirflowReport {
            time_usec: 1,
            v_wind_w: Vector3::new(1.0, 2.0, 3.0),
            var_wind_w: Vector3::new(0.1, 0.2, 0.3),
            v_air_b: Vector3::new(-1.0, 0.0, 0.5),
            var_air_b: Vector3::new(0.01, 0.02, 0.03),
            f_drag_w: Vector3::new(0.5, 0.0, -0.1),
            var_drag_w: Vector3::repeat(0.001),
            f_touch_w: Vector3::new(2.0, 1.0, 0.0),
            var_touch_w: Vector3::repeat(0.04),
            source: d::AirflowSource::AIRFLOW_SOURCE_WHISKER_MODEL,
            health: d::AirflowHealth::AIRFLOW_HEALTH_FILTER_OK
                | d::AirflowHealth::AIRFLOW_HEALTH_CONTACT_DETECTED,
        };
        let MavMessage::AIRFLOW_ESTIMATE(m) = airflow_estimate(&r) else {
            panic!()
        };
        assert_eq!((m.wind_n, m.wind_e, m.wind_d), (1.0, 2.0, 3.0));
        assert_eq!((m.f_ext_n, m.f_ext_e, m.f_ext_d), (2.5, 1.0, -0.1));
        assert_eq!(m.health.bits(), 33);
        assert_eq!(m.v_air_z, 0.5);
        assert_eq!(m.f_touch_var_e, 0.04);
    }
}
