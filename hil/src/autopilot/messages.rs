//! Builders of the autopilot's messages from the simulated world's samples. Pure
//! functions: every unit conversion of the mock lives here.
//!
//! - Attitude, position and velocity come from the odometry sample (the autopilot's
//!   estimator output: noisy and late, [`crate::odometry`]), angular rates too.
//! - IMU messages carry the IMU sample (specific force and rate in body FRD, with noise
//!   and bias), the Earth field rotated into the body and ISA pressure at the altitude.
//! - Motor outputs carry the PWM of each rotor on its configured output channel.
//!
//! Euler angles are the ZYX (yaw-pitch-roll) angles of the body FRD → NED rotation, as
//! both autopilots report them.

use nalgebra::{UnitQuaternion, Vector3};
use whiskerd::dialect::*;

use crate::imu::ImuSample;
use crate::odometry::OdometrySample;
use crate::sim::{MotorOutputs, Truth};

/// Standard gravity [m/s²] (the mG unit of SCALED_IMU / RAW_IMU).
pub const G0: f64 = 9.80665;

/// The Earth field the mock's magnetometer sees, NED [gauss] (mid-latitude Europe).
pub const EARTH_FIELD_NED_GAUSS: [f64; 3] = [0.21, 0.0, 0.43];

/// Board temperature reported by the IMU messages [°C].
pub const IMU_TEMPERATURE_C: f64 = 35.0;

/// Which frame ODOMETRY's velocity is expressed in.
///
/// PX4 up to v1.13 rotated the estimator's NED velocity into the body and sent
/// `child_frame_id = MAV_FRAME_BODY_FRD`; PX4 v1.14 and later send the EKF2 velocity as
/// it is, NED, with `child_frame_id = MAV_FRAME_LOCAL_NED`. Either way the pose is
/// `frame_id = MAV_FRAME_LOCAL_NED` and the angular rates are body FRD.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OdometryVelocityFrame {
    /// Body FRD (PX4 ≤ 1.13; the default).
    #[default]
    BodyFrd,
    /// Local NED (PX4 ≥ 1.14).
    LocalNed,
}

/// µs since boot of a simulation instant, given the sim time of the boot.
pub fn boot_us(t: f64, boot_t: f64) -> u64 {
    ((t - boot_t).max(0.0) * 1e6).round() as u64
}

fn boot_ms(t: f64, boot_t: f64) -> u32 {
    (boot_us(t, boot_t) / 1000) as u32
}

/// ISA static pressure at `altitude_m` above mean sea level [Pa].
pub fn isa_pressure_pa(altitude_m: f64) -> f64 {
    101_325.0 * (1.0 - 2.255_77e-5 * altitude_m).powf(5.255_88)
}

fn earth_field_b_gauss(q_bw: &UnitQuaternion<f64>) -> Vector3<f64> {
    let [n, e, d] = EARTH_FIELD_NED_GAUSS;
    q_bw.inverse() * Vector3::new(n, e, d)
}

/// HEARTBEAT of the autopilot.
pub fn heartbeat(px4: bool, armed: bool, in_air: bool) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED;
    if armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    let (autopilot, custom_mode) = if px4 {
        // PX4 custom mode: main mode AUTO (4) in bits 16–23, sub mode MISSION (4) in 24–31.
        (MavAutopilot::MAV_AUTOPILOT_PX4, (4u32 << 16) | (4u32 << 24))
    } else {
        // ArduCopter flight mode GUIDED = 4.
        (MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 4)
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_HEXAROTOR,
        autopilot,
        base_mode: base,
        system_status: if in_air {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        },
        mavlink_version: 3,
    })
}

/// ATTITUDE_QUATERNION (PX4): the estimate's attitude and body rates.
pub fn attitude_quaternion(o: &OdometrySample, boot_t: f64) -> MavMessage {
    let q = o.state.q_bw.quaternion();
    let w = o.state.omega_b;
    MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
        time_boot_ms: boot_ms(o.t, boot_t),
        q1: q.w as f32,
        q2: q.i as f32,
        q3: q.j as f32,
        q4: q.k as f32,
        rollspeed: w.x as f32,
        pitchspeed: w.y as f32,
        yawspeed: w.z as f32,
        repr_offset_q: [0.0; 4],
    })
}

/// ATTITUDE: ZYX Euler angles of the estimate and body rates.
pub fn attitude(o: &OdometrySample, time_boot_ms: u32) -> MavMessage {
    let (roll, pitch, yaw) = o.state.q_bw.euler_angles();
    let w = o.state.omega_b;
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms,
        roll: roll as f32,
        pitch: pitch as f32,
        yaw: yaw as f32,
        rollspeed: w.x as f32,
        pitchspeed: w.y as f32,
        yawspeed: w.z as f32,
    })
}

/// LOCAL_POSITION_NED: the estimate's position and NED velocity.
pub fn local_position_ned(o: &OdometrySample, time_boot_ms: u32) -> MavMessage {
    let p = o.state.p_w;
    let v = o.state.v_w;
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms,
        x: p.x as f32,
        y: p.y as f32,
        z: p.z as f32,
        vx: v.x as f32,
        vy: v.y as f32,
        vz: v.z as f32,
    })
}

/// Odometry noise standard deviations, for the covariance fields of ODOMETRY.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometrySigmas {
    /// Position [m].
    pub position: f64,
    /// Attitude [rad].
    pub attitude: f64,
    /// Velocity [m/s].
    pub velocity: f64,
}

/// ODOMETRY as PX4 fills it: `frame_id` LOCAL_NED; the velocity in `frame` (see
/// [`OdometryVelocityFrame`]); `time_usec` the time the estimate describes
/// (`timestamp_sample`); covariances NaN except the diagonal variances (pose: x, y, z,
/// roll, pitch, yaw at indices 0, 6, 11, 15, 18, 20; velocity: vx, vy, vz at 0, 6, 11,
/// the rate variances left NaN as PX4 does); `estimator_type` AUTOPILOT.
pub fn odometry(
    o: &OdometrySample,
    boot_t: f64,
    frame: OdometryVelocityFrame,
    sigma: &OdometrySigmas,
) -> MavMessage {
    let s = &o.state;
    let q = s.q_bw.quaternion();
    let (v, child) = match frame {
        OdometryVelocityFrame::BodyFrd => (s.q_bw.inverse() * s.v_w, MavFrame::MAV_FRAME_BODY_FRD),
        OdometryVelocityFrame::LocalNed => (s.v_w, MavFrame::MAV_FRAME_LOCAL_NED),
    };
    let mut pose = [f32::NAN; 21];
    let pv = (sigma.position * sigma.position) as f32;
    let av = (sigma.attitude * sigma.attitude) as f32;
    for (i, var) in [(0, pv), (6, pv), (11, pv), (15, av), (18, av), (20, av)] {
        pose[i] = var;
    }
    let mut vel = [f32::NAN; 21];
    let vv = (sigma.velocity * sigma.velocity) as f32;
    for i in [0, 6, 11] {
        vel[i] = vv;
    }
    MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec: boot_us(s.t, boot_t),
        x: s.p_w.x as f32,
        y: s.p_w.y as f32,
        z: s.p_w.z as f32,
        q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        vx: v.x as f32,
        vy: v.y as f32,
        vz: v.z as f32,
        rollspeed: s.omega_b.x as f32,
        pitchspeed: s.omega_b.y as f32,
        yawspeed: s.omega_b.z as f32,
        pose_covariance: pose,
        velocity_covariance: vel,
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: child,
        reset_counter: 0,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_AUTOPILOT,
        quality: 100,
    })
}

/// HIGHRES_IMU (PX4): SI units, gauss, hPa; every field updated.
pub fn highres_imu(
    imu: &ImuSample,
    q_bw: &UnitQuaternion<f64>,
    altitude_m: f64,
    boot_t: f64,
) -> MavMessage {
    let m = earth_field_b_gauss(q_bw);
    let p_hpa = isa_pressure_pa(altitude_m) / 100.0;
    MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
        time_usec: boot_us(imu.t, boot_t),
        xacc: imu.accel_b.x as f32,
        yacc: imu.accel_b.y as f32,
        zacc: imu.accel_b.z as f32,
        xgyro: imu.gyro_b.x as f32,
        ygyro: imu.gyro_b.y as f32,
        zgyro: imu.gyro_b.z as f32,
        xmag: m.x as f32,
        ymag: m.y as f32,
        zmag: m.z as f32,
        abs_pressure: p_hpa as f32,
        diff_pressure: 0.0,
        pressure_alt: altitude_m as f32,
        temperature: IMU_TEMPERATURE_C as f32,
        fields_updated: HighresImuUpdatedFlags::from_bits_truncate(0x1FFF),
        id: 0,
    })
}

fn clamp_i16(x: f64) -> i16 {
    x.round().clamp(i16::MIN as f64, i16::MAX as f64) as i16
}

/// The ArduPilot IMU fields: acceleration [mG], rate [mrad/s], field [mgauss].
fn ardupilot_imu_fields(imu: &ImuSample, q_bw: &UnitQuaternion<f64>) -> [i16; 9] {
    let a = imu.accel_b * (1000.0 / G0);
    let w = imu.gyro_b * 1000.0;
    let m = earth_field_b_gauss(q_bw) * 1000.0;
    [a.x, a.y, a.z, w.x, w.y, w.z, m.x, m.y, m.z].map(clamp_i16)
}

/// SCALED_IMU (ArduPilot): mG, mrad/s, mgauss, temperature [c°C].
pub fn scaled_imu(imu: &ImuSample, q_bw: &UnitQuaternion<f64>, time_boot_ms: u32) -> MavMessage {
    let f = ardupilot_imu_fields(imu, q_bw);
    MavMessage::SCALED_IMU(SCALED_IMU_DATA {
        time_boot_ms,
        xacc: f[0],
        yacc: f[1],
        zacc: f[2],
        xgyro: f[3],
        ygyro: f[4],
        zgyro: f[5],
        xmag: f[6],
        ymag: f[7],
        zmag: f[8],
        temperature: (IMU_TEMPERATURE_C * 100.0) as i16,
    })
}

/// RAW_IMU as ArduPilot sends it: despite the name, scaled like SCALED_IMU (mG,
/// mrad/s, mgauss), `time_usec` since boot.
pub fn raw_imu(imu: &ImuSample, q_bw: &UnitQuaternion<f64>, time_usec: u64) -> MavMessage {
    let f = ardupilot_imu_fields(imu, q_bw);
    MavMessage::RAW_IMU(RAW_IMU_DATA {
        time_usec,
        xacc: f[0],
        yacc: f[1],
        zacc: f[2],
        xgyro: f[3],
        ygyro: f[4],
        zgyro: f[5],
        xmag: f[6],
        ymag: f[7],
        zmag: f[8],
        id: 0,
        temperature: (IMU_TEMPERATURE_C * 100.0) as i16,
    })
}

/// PWM per output channel 1..=16 (0 where no rotor is wired).
pub fn pwm_by_channel(m: &MotorOutputs) -> [u16; 16] {
    let mut out = [0u16; 16];
    for i in 0..m.n_rotors {
        let ch = usize::from(m.channel[i]);
        if (1..=16).contains(&ch) {
            out[ch - 1] = m.pwm[i];
        }
    }
    out
}

/// SERVO_OUTPUT_RAW (port 0): each rotor's PWM on its output channel; `time_usec` is
/// 32-bit µs since boot as the message defines it (wraps after 71 min).
pub fn servo_output_raw(m: &MotorOutputs, time_usec: u64) -> MavMessage {
    let p = pwm_by_channel(m);
    MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
        time_usec: time_usec as u32,
        servo1_raw: p[0],
        servo2_raw: p[1],
        servo3_raw: p[2],
        servo4_raw: p[3],
        servo5_raw: p[4],
        servo6_raw: p[5],
        servo7_raw: p[6],
        servo8_raw: p[7],
        port: 0,
        servo9_raw: p[8],
        servo10_raw: p[9],
        servo11_raw: p[10],
        servo12_raw: p[11],
        servo13_raw: p[12],
        servo14_raw: p[13],
        servo15_raw: p[14],
        servo16_raw: p[15],
    })
}

/// ACTUATOR_OUTPUT_STATUS as PX4 fills it: `actuator[k]` the output value of channel
/// k + 1 (the PWM in µs for PWM outputs), `active` the number of outputs in use (the
/// highest wired channel).
pub fn actuator_output_status(m: &MotorOutputs, time_usec: u64) -> MavMessage {
    let mut actuator = [0f32; 32];
    let mut active = 0u32;
    for i in 0..m.n_rotors {
        let ch = usize::from(m.channel[i]);
        if (1..=32).contains(&ch) {
            actuator[ch - 1] = f32::from(m.pwm[i]);
            active = active.max(ch as u32);
        }
    }
    MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
        time_usec,
        active,
        actuator,
    })
}

/// WHISKER_SIM_TRUTH: the world's ground truth at one instant.
pub fn sim_truth(tr: &Truth, time_usec: u64) -> MavMessage {
    let q = tr.q_bw.quaternion();
    MavMessage::WHISKER_SIM_TRUTH(WHISKER_SIM_TRUTH_DATA {
        time_usec,
        wind_n: tr.v_wind_w.x as f32,
        wind_e: tr.v_wind_w.y as f32,
        wind_d: tr.v_wind_w.z as f32,
        v_air_x: tr.v_air_b.x as f32,
        v_air_y: tr.v_air_b.y as f32,
        v_air_z: tr.v_air_b.z as f32,
        f_drag_n: tr.f_drag_w.x as f32,
        f_drag_e: tr.f_drag_w.y as f32,
        f_drag_d: tr.f_drag_w.z as f32,
        f_touch_n: tr.f_touch_w.x as f32,
        f_touch_e: tr.f_touch_w.y as f32,
        f_touch_d: tr.f_touch_w.z as f32,
        x: tr.p_w.x as f32,
        y: tr.p_w.y as f32,
        z: tr.p_w.z as f32,
        vx: tr.v_w.x as f32,
        vy: tr.v_w.y as f32,
        vz: tr.v_w.z as f32,
        q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        rollspeed: tr.omega_b.x as f32,
        pitchspeed: tr.omega_b.y as f32,
        yawspeed: tr.omega_b.z as f32,
        thrust_total: tr.thrust_total as f32,
    })
}

/// TIMESYNC: a request (`tc1 = 0`) or a reply, times in ns.
pub fn timesync(tc1: i64, ts1: i64, target_system: u8, target_component: u8) -> MavMessage {
    MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1,
        ts1,
        target_system,
        target_component,
    })
}

/// STATUSTEXT of one chunk (`id` 0): `text` cut to its first 50 bytes, NUL-padded.
pub fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    let mut data = [0u8; 50];
    let b = text.as_bytes();
    let n = b.len().min(50);
    data[..n].copy_from_slice(&b[..n]);
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: data.into(),
        id: 0,
        chunk_seq: 0,
    })
}

/// COMMAND_ACK addressed to the command's sender.
pub fn command_ack(
    command: MavCmd,
    result: MavResult,
    target_system: u8,
    target_component: u8,
) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system,
        target_component,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::odometry::Kinematics;

    fn sample() -> OdometrySample {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 1.3);
        OdometrySample {
            t: 2.0,
            state: Kinematics {
                t: 1.98,
                p_w: Vector3::new(1.0, -2.0, -3.0),
                q_bw: q,
                v_w: Vector3::new(0.5, 1.5, -0.25),
                omega_b: Vector3::new(0.01, 0.02, 0.03),
            },
        }
    }

    #[test]
    fn odometry_body_velocity_rotates_back_to_ned() {
        let o = sample();
        let sig = OdometrySigmas {
            position: 0.003,
            attitude: 0.002,
            velocity: 0.01,
        };
        let MavMessage::ODOMETRY(m) = odometry(&o, 0.5, OdometryVelocityFrame::BodyFrd, &sig)
        else {
            panic!()
        };
        assert_eq!(m.time_usec, 1_480_000);
        assert_eq!(m.frame_id, MavFrame::MAV_FRAME_LOCAL_NED);
        assert_eq!(m.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
        let v_b = Vector3::new(m.vx as f64, m.vy as f64, m.vz as f64);
        let v_w = o.state.q_bw * v_b;
        assert!((v_w - o.state.v_w).norm() < 1e-6, "{v_w}");
        assert!((m.pose_covariance[0] - 9e-6).abs() < 1e-9);
        assert!((m.pose_covariance[20] - 4e-6).abs() < 1e-9);
        assert!(m.pose_covariance[1].is_nan());
        assert!(m.velocity_covariance[15].is_nan());
        let MavMessage::ODOMETRY(n) = odometry(&o, 0.5, OdometryVelocityFrame::LocalNed, &sig)
        else {
            panic!()
        };
        assert_eq!(n.child_frame_id, MavFrame::MAV_FRAME_LOCAL_NED);
        assert_eq!(n.vy, 1.5);
    }

    #[test]
    fn attitude_euler_angles_are_zyx() {
        let MavMessage::ATTITUDE(a) = attitude(&sample(), 7) else {
            panic!()
        };
        assert!((a.roll - 0.1).abs() < 1e-6 && (a.pitch + 0.2).abs() < 1e-6);
        assert!((a.yaw - 1.3).abs() < 1e-6);
    }

    #[test]
    fn ardupilot_imu_units() {
        let imu = ImuSample {
            t: 1.0,
            accel_b: Vector3::new(0.0, 0.0, -G0),
            gyro_b: Vector3::new(0.1, 0.0, 0.0),
            accel_bias_b: Vector3::zeros(),
            gyro_bias_b: Vector3::zeros(),
        };
        let MavMessage::SCALED_IMU(s) = scaled_imu(&imu, &UnitQuaternion::identity(), 3) else {
            panic!()
        };
        assert_eq!((s.xacc, s.zacc, s.xgyro), (0, -1000, 100));
        assert_eq!((s.xmag, s.zmag), (210, 430));
        assert!((isa_pressure_pa(0.0) - 101_325.0).abs() < 1e-6);
        assert!((isa_pressure_pa(1000.0) - 89_874.6).abs() < 1.0);
    }
}
