//! The mock autopilot on loopback sockets (OS-chosen ports), in real time: message sets
//! and default rates per profile, SET_MESSAGE_INTERVAL with byte-exact COMMAND_ACKs,
//! the boot clock and a simulated reboot, what it records, TIMESYNC, the whisker
//! bridge, TCP, and the values against the world's truth. Each test runs a few wall
//! seconds of a short hover.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use hil::autopilot::profile::ids;
use hil::autopilot::{
    rate_of, Heard, MockAutopilot, MockConfig, Peer, Profile, SrRates, World, BRIDGE_COMPONENT_ID,
};
use hil::scenario::Scenario;
use hil::sim::Truth;
use mavlink::{MavConnection, Message};
use nalgebra::{UnitQuaternion, Vector3};
use whiskerd::dialect::*;

fn truth() -> hil::truth::TruthVehicle {
    hil::truth::TruthVehicle::hexa_guarded().unwrap()
}

/// The repository's hover scenario, cut to `max_duration` seconds.
fn scenario(max_duration: f64) -> Scenario {
    let text = format!(
        "{}\n[sim]\nmax_duration = {max_duration}\n",
        include_str!("../scenarios/hover.toml")
    );
    Scenario::from_toml_str(&text, "hover.toml").unwrap()
}

fn start_with(cfg: impl FnOnce(&mut MockConfig), peer: &Peer, dur: f64) -> MockAutopilot {
    let v = truth();
    let world = World::new(&scenario(dur), &v, None).unwrap();
    let mut c = MockConfig::new(peer.endpoint(), Profile::px4());
    cfg(&mut c);
    MockAutopilot::start(c, world, &v).unwrap()
}

fn ids_from(heard: &[Heard], component: u8) -> BTreeSet<u32> {
    heard
        .iter()
        .filter(|h| h.header.component_id == component)
        .map(|h| h.message.message_id())
        .collect()
}

fn assert_rate(heard: &[Heard], id: u32, want: f64) {
    let r = rate_of(heard, id).unwrap_or(0.0);
    assert!(
        (r / want - 1.0).abs() <= 0.15,
        "message {id}: {r:.2} Hz, configured {want} Hz"
    );
}

fn set_interval(id: u32, interval_us: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: id as f32,
        param2: interval_us,
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

/// Sends `cmd` and returns the COMMAND_ACK frame that answers it (and what came before).
fn command(peer: &mut Peer, cmd: &MavMessage) -> (Vec<Heard>, Heard) {
    peer.send(cmd).unwrap();
    let (before, ack) = peer.listen_until(Duration::from_secs(2), |h| {
        matches!(h.message, MavMessage::COMMAND_ACK(_))
    });
    (before, ack.expect("no COMMAND_ACK within 2 s"))
}

/// The MAVLink 2 frame header and payload of a COMMAND_ACK from (1, 1) answering
/// command `cmd` with `result` to (1, 191).
fn assert_ack_bytes(h: &Heard, cmd: u16, result: u8) {
    let r = &h.raw;
    // STX, len 10, incompat 0, compat 0, seq, sys 1, comp 1, msgid 77 (24-bit LE).
    assert_eq!(r[0], 0xFD);
    assert_eq!(&r[1..3], &[10, 0, 0][..2]);
    assert_eq!(r[2..4], [0, 0]);
    assert_eq!(r[5..10], [1, 1, 77, 0, 0]);
    // command u16 LE, result, progress 0, result_param2 0 (i32 LE), target 1 / 191.
    let c = cmd.to_le_bytes();
    assert_eq!(r[10..20], [c[0], c[1], result, 0, 0, 0, 0, 0, 1, 191]);
    assert_eq!(r.len(), 10 + 10 + 2);
    let MavMessage::COMMAND_ACK(a) = &h.message else {
        panic!()
    };
    assert_eq!(a.result as u8, result);
    assert_eq!(a.command as u32, u32::from(cmd));
    assert_eq!(
        (
            a.progress,
            a.result_param2,
            a.target_system,
            a.target_component
        ),
        (0, 0, 1, 191)
    );
}

#[test]
fn px4_message_set_and_default_rates() {
    let mut peer = Peer::bind().unwrap();
    let mock = start_with(|_| {}, &peer, 10.0);
    peer.listen(Duration::from_millis(400));
    let heard = peer.listen(Duration::from_millis(3200));
    let expect: BTreeSet<u32> = [
        ids::HEARTBEAT,
        ids::ATTITUDE_QUATERNION,
        ids::HIGHRES_IMU,
        ids::LOCAL_POSITION_NED,
        ids::ODOMETRY,
        ids::SERVO_OUTPUT_RAW,
        ids::TIMESYNC,
    ]
    .into();
    assert_eq!(ids_from(&heard, 1), expect);
    assert!(ids_from(&heard, BRIDGE_COMPONENT_ID).is_empty());
    for (id, hz) in [
        (ids::HEARTBEAT, 1.0),
        (ids::ATTITUDE_QUATERNION, 50.0),
        (ids::HIGHRES_IMU, 50.0),
        (ids::LOCAL_POSITION_NED, 30.0),
        (ids::ODOMETRY, 30.0),
        (ids::SERVO_OUTPUT_RAW, 10.0),
        (ids::TIMESYNC, 10.0),
    ] {
        assert_rate(&heard, id, hz);
    }
    let hb = heard
        .iter()
        .find_map(|h| match &h.message {
            MavMessage::HEARTBEAT(hb) => Some(hb.clone()),
            _ => None,
        })
        .unwrap();
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_HEXAROTOR);
    assert_eq!(hb.mavlink_version, 3);
    // Own TIMESYNC requests: tc1 = 0, ts1 = its clock in ns.
    for h in &heard {
        if let MavMessage::TIMESYNC(t) = &h.message {
            assert_eq!(t.tc1, 0);
            assert!(t.ts1 > 0);
        }
    }
    mock.stop();
}

#[test]
fn ardupilot_message_set_and_sr_rates() {
    // ArduCopter's defaults: HEARTBEAT only.
    let mut peer = Peer::bind().unwrap();
    let mock = start_with(|c| c.profile = Profile::ardupilot(), &peer, 6.0);
    let heard = peer.listen(Duration::from_millis(2500));
    assert_eq!(ids_from(&heard, 1), [ids::HEARTBEAT].into());
    let MavMessage::HEARTBEAT(hb) = &heard[0].message else {
        panic!()
    };
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_HEXAROTOR);
    mock.stop();

    // SRx_* = 10 Hz.
    let mut peer = Peer::bind().unwrap();
    let mock = start_with(
        |c| c.profile = Profile::ardupilot_with(SrRates::uniform(10.0)),
        &peer,
        8.0,
    );
    peer.listen(Duration::from_millis(300));
    let heard = peer.listen(Duration::from_millis(3000));
    let expect: BTreeSet<u32> = [
        ids::HEARTBEAT,
        ids::ATTITUDE,
        ids::LOCAL_POSITION_NED,
        ids::RAW_IMU,
        ids::SERVO_OUTPUT_RAW,
    ]
    .into();
    assert_eq!(ids_from(&heard, 1), expect);
    for id in [
        ids::ATTITUDE,
        ids::LOCAL_POSITION_NED,
        ids::RAW_IMU,
        ids::SERVO_OUTPUT_RAW,
    ] {
        assert_rate(&heard, id, 10.0);
    }
    // SCALED_IMU on request; ODOMETRY is not an ArduPilot stream.
    let (_, ack) = command(&mut peer, &set_interval(ids::SCALED_IMU, 40_000.0));
    assert_ack_bytes(&ack, 511, 0);
    // FAILED for ODOMETRY, with ArduPilot's STATUSTEXT right after the ACK.
    let (_, ack) = command(&mut peer, &set_interval(ids::ODOMETRY, 10_000.0));
    assert_ack_bytes(&ack, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL as u16, 4);
    let heard = peer.listen(Duration::from_millis(2000));
    let texts: Vec<String> = heard
        .iter()
        .filter_map(|h| match &h.message {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap().to_string()),
            _ => None,
        })
        .collect();
    assert_eq!(
        texts,
        vec!["No ap_message for mavlink id (331)".to_string()]
    );
    assert_rate(&heard, ids::SCALED_IMU, 25.0);
    assert!(!ids_from(&heard, 1).contains(&ids::ODOMETRY));
    mock.stop();
}

#[test]
fn set_message_interval_changes_rates_and_is_acked() {
    let mut peer = Peer::bind().unwrap();
    let mock = start_with(|_| {}, &peer, 14.0);
    peer.listen(Duration::from_millis(300));

    // ODOMETRY 30 → 100 Hz (10 000 µs).
    let (_, ack) = command(&mut peer, &set_interval(ids::ODOMETRY, 10_000.0));
    assert_ack_bytes(&ack, 511, MavResult::MAV_RESULT_ACCEPTED as u8);
    let heard = peer.listen(Duration::from_millis(2000));
    assert_rate(&heard, ids::ODOMETRY, 100.0);

    // −1 disables.
    let (_, ack) = command(&mut peer, &set_interval(ids::ODOMETRY, -1.0));
    assert_ack_bytes(&ack, 511, 0);
    peer.listen(Duration::from_millis(50));
    let heard = peer.listen(Duration::from_millis(1000));
    assert!(rate_of(&heard, ids::ODOMETRY).is_none());
    assert_rate(&heard, ids::ATTITUDE_QUATERNION, 50.0);

    // 0 restores the default.
    let (_, ack) = command(&mut peer, &set_interval(ids::ODOMETRY, 0.0));
    assert_ack_bytes(&ack, 511, 0);
    let heard = peer.listen(Duration::from_millis(2000));
    assert_rate(&heard, ids::ODOMETRY, 30.0);

    // ACTUATOR_OUTPUT_STATUS is off until requested; COMMAND_INT works too.
    assert!(!ids_from(&heard, 1).contains(&ids::ACTUATOR_OUTPUT_STATUS));
    let cmd_int = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        param1: ids::ACTUATOR_OUTPUT_STATUS as f32,
        param2: 50_000.0,
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        target_system: 1,
        target_component: 0,
        ..Default::default()
    });
    let (_, ack) = command(&mut peer, &cmd_int);
    assert_ack_bytes(&ack, 511, 0);
    let heard = peer.listen(Duration::from_millis(2000));
    assert_rate(&heard, ids::ACTUATOR_OUTPUT_STATUS, 20.0);

    // FAILED (as PX4's receiver answers) for what PX4 does not stream, and for the
    // truth message when truth is off.
    for id in [ids::RAW_IMU, WHISKER_SIM_TRUTH_ID] {
        let (_, ack) = command(&mut peer, &set_interval(id, 20_000.0));
        assert_ack_bytes(&ack, 511, MavResult::MAV_RESULT_FAILED as u8);
    }
    // Another command: UNSUPPORTED.
    let other = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_NAV_TAKEOFF,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let (_, ack) = command(&mut peer, &other);
    assert_ack_bytes(&ack, 22, MavResult::MAV_RESULT_UNSUPPORTED as u8);
    let c = mock.core_counters();
    assert_eq!(
        c.acks.get(&(MavResult::MAV_RESULT_ACCEPTED as u32)),
        Some(&4)
    );
    assert_eq!(c.acks.get(&(MavResult::MAV_RESULT_FAILED as u32)), Some(&2));
    mock.stop();
}

fn boot_ms_of(h: &Heard) -> Option<u32> {
    match &h.message {
        MavMessage::ATTITUDE_QUATERNION(a) => Some(a.time_boot_ms),
        _ => None,
    }
}

#[test]
fn boot_clock_is_monotonic_and_restarts_on_reboot() {
    let mut peer = Peer::bind().unwrap();
    let t0 = Instant::now();
    let mock = start_with(|_| {}, &peer, 12.0);
    let heard = peer.listen(Duration::from_millis(1500));
    let ms: Vec<(Instant, u32)> = heard
        .iter()
        .filter_map(|h| boot_ms_of(h).map(|m| (h.at, m)))
        .collect();
    assert!(ms.len() > 50);
    assert!(ms.windows(2).all(|w| w[1].1 > w[0].1), "not increasing");
    // From its own boot (the simulation start): the clock follows wall time.
    for (at, m) in &ms {
        let wall = (*at - t0).as_secs_f64() * 1000.0;
        assert!(
            wall - f64::from(*m) > -5.0 && wall - f64::from(*m) < 150.0,
            "{m} ms at wall {wall:.0} ms"
        );
    }
    // Ask for 100 Hz odometry, then reboot by command.
    command(&mut peer, &set_interval(ids::ODOMETRY, 10_000.0));
    let reboot = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        command: MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let (_, ack) = command(&mut peer, &reboot);
    assert_ack_bytes(&ack, 246, 0);
    let t_reboot = ack.at;
    let heard = peer.listen(Duration::from_millis(2500));
    let first = heard.first().expect("it came back").at;
    let gap = (first - t_reboot).as_secs_f64();
    assert!(
        (0.9..1.2).contains(&gap),
        "silent for {gap:.3} s (1 s downtime)"
    );
    let ms: Vec<u32> = heard.iter().filter_map(boot_ms_of).collect();
    assert!(ms[0] < 60, "clock restarted: first time_boot_ms {}", ms[0]);
    assert!(ms.windows(2).all(|w| w[1] > w[0]));
    // Requested rates are lost on reboot: ODOMETRY back at 30 Hz.
    let late: Vec<Heard> = heard
        .into_iter()
        .filter(|h| (h.at - first).as_secs_f64() > 0.2)
        .collect();
    assert_rate(&late, ids::ODOMETRY, 30.0);
    assert_eq!(mock.core_counters().reboots, 1);
    mock.stop();
}

#[test]
fn records_what_it_receives_and_answers_timesync() {
    let mut peer = Peer::bind().unwrap();
    let mock = start_with(|_| {}, &peer, 8.0);
    peer.listen(Duration::from_millis(300));
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    let f1 = peer.send(&hb).unwrap();
    let ts = MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1: 987_654_321_000,
        target_system: 0,
        target_component: 0,
    });
    let f2 = peer.send(&ts).unwrap();
    let (_, reply) = peer.listen_until(
        Duration::from_secs(1),
        |h| matches!(&h.message, MavMessage::TIMESYNC(t) if t.tc1 != 0),
    );
    let reply = reply.expect("TIMESYNC reply");
    let MavMessage::TIMESYNC(r) = &reply.message else {
        unreachable!()
    };
    assert_eq!(r.ts1, 987_654_321_000);
    assert_eq!((r.target_system, r.target_component), (1, 191));
    let boot_ns = mock.time_boot_us() as i64 * 1000;
    assert!(
        r.tc1 > 0 && (boot_ns - r.tc1).abs() < 200_000_000,
        "tc1 {} vs {}",
        r.tc1,
        boot_ns
    );
    let got = mock.wait_for_received(Duration::from_secs(1), |r| {
        matches!(r.message, MavMessage::TIMESYNC(_))
    });
    assert!(got.is_some());
    let rec = mock.received();
    assert_eq!(rec.len(), 2);
    assert_eq!(rec[0].message, hb);
    assert_eq!(rec[0].raw, f1);
    assert_eq!(
        (
            rec[0].header.system_id,
            rec[0].header.component_id,
            rec[0].header.sequence
        ),
        (1, 191, 0)
    );
    assert_eq!(rec[1].message, ts);
    assert_eq!(rec[1].raw, f2);
    assert!(rec[1].t >= rec[0].t && rec[0].t > 0.2);
    assert_eq!(mock.received_count(ids::TIMESYNC), 1);
    assert_eq!(mock.core_counters().timesync_replies, 1);
    mock.stop();
}

#[test]
fn whisker_bridge_publishes_quantised_plausible_readings() {
    let v = truth();
    let sc = scenario(6.0);
    let world = World::new(&sc, &v, None).unwrap();
    let rest: Vec<f64> = world
        .whisker_readings()
        .iter()
        .map(|r| r.b_chip_ut.norm())
        .collect();
    let n = v.whiskers.len();
    assert!(n >= 2 && rest.iter().all(|b| *b > 100.0), "{rest:?}");
    let mut peer = Peer::bind().unwrap();
    let mut c = MockConfig::new(peer.endpoint(), Profile::px4());
    c.bridge = true;
    let mock = MockAutopilot::start(c, world, &v).unwrap();
    peer.listen(Duration::from_millis(200));
    let heard = peer.listen(Duration::from_millis(2500));
    let raws: Vec<(Instant, WHISKER_RAW_DATA)> = heard
        .iter()
        .filter(|h| h.header.component_id == BRIDGE_COMPONENT_ID)
        .filter_map(|h| match &h.message {
            MavMessage::WHISKER_RAW(w) => Some((h.at, w.clone())),
            _ => None,
        })
        .collect();
    assert_eq!(
        ids_from(&heard, BRIDGE_COMPONENT_ID),
        [WHISKER_RAW_ID].into()
    );
    let sensors: BTreeSet<u8> = raws.iter().map(|(_, w)| w.sensor_id).collect();
    assert_eq!(sensors, (0..n as u8).collect());
    for id in 0..n as u8 {
        let t: Vec<Instant> = raws
            .iter()
            .filter(|(_, w)| w.sensor_id == id)
            .map(|(a, _)| *a)
            .collect();
        let hz = (t.len() - 1) as f64 / (t[t.len() - 1] - t[0]).as_secs_f64();
        assert!((hz / 50.0 - 1.0).abs() < 0.15, "sensor {id}: {hz:.1} Hz");
    }
    let truth = mock.bridge_truth_log();
    for (_, w) in &raws {
        assert_eq!(w.status, WhiskerStatus::WHISKER_STATUS_OK, "{w:?}");
        // RES 2, GAIN_SEL 7, HALLCONF 0xC: 0.600 µT/LSB (x, y), 0.968 µT/LSB (z).
        for (b, lsb) in [(w.bx, 0.600), (w.by, 0.600), (w.bz, 0.968)] {
            let k = f64::from(b) / lsb;
            assert!(
                (k - k.round()).abs() < 1e-3,
                "{b} µT is not a multiple of {lsb}"
            );
        }
        // Plausible: within a factor 1.5 of the field the physics gives at rest (the
        // rods swing with take-off and propeller wash; the magnet dominates).
        let m = Vector3::new(w.bx, w.by, w.bz).cast::<f64>().norm();
        let r = rest[usize::from(w.sensor_id)];
        assert!(
            m > r / 1.5 && m < r * 1.5,
            "sensor {}: |b| {m:.1} µT, at rest {r:.1}",
            w.sensor_id
        );
        // Exactly the chip's quantisation of the field the physics put into the chip.
        let tr = truth
            .iter()
            .find(|t| t.time_usec == w.time_usec && t.sensor_id == w.sensor_id)
            .expect("bridge truth of this cycle");
        for (i, (b, lsb)) in [(w.bx, 0.600), (w.by, 0.600), (w.bz, 0.968)]
            .into_iter()
            .enumerate()
        {
            let err = f64::from(b) - tr.b_chip_ut[i];
            assert!(
                err.abs() <= lsb / 2.0 + 1e-3,
                "sensor {} axis {i}: {b} vs {}",
                w.sensor_id,
                tr.b_chip_ut[i]
            );
        }
        assert!((w.temperature - 30.0).abs() < 0.1);
    }
    // Per sensor, time_usec strictly increasing at 20 ms steps.
    for id in 0..n as u8 {
        let t: Vec<u64> = raws
            .iter()
            .filter(|(_, w)| w.sensor_id == id)
            .map(|(_, w)| w.time_usec)
            .collect();
        assert!(
            t.windows(2)
                .all(|p| p[1] > p[0] && (p[1] - p[0]).abs_diff(20_000) <= 1_000),
            "{t:?}"
        );
    }
    assert!(mock.bridge_counters().ok as usize >= raws.len());
    mock.stop();
}

fn truth_at(log: &[Truth], t: f64) -> Truth {
    *log.iter()
        .min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()))
        .unwrap()
}

#[test]
fn px4_values_match_the_truth_within_odometry_noise() {
    let mut peer = Peer::bind().unwrap();
    let mock = start_with(|_| {}, &peer, 8.0);
    // Through arming and take-off.
    let heard = peer.listen(Duration::from_millis(3500));
    let log = mock.truth_log();
    let sc = scenario(8.0);
    let o = &sc.sensors.odometry;
    let lat = o.latency;
    let (mut n_lpn, mut n_att, mut n_odo, mut n_imu) = (0, 0, 0, 0);
    for h in &heard {
        match &h.message {
            MavMessage::LOCAL_POSITION_NED(p) => {
                let tr = truth_at(&log, f64::from(p.time_boot_ms) * 1e-3 - lat);
                let d = Vector3::new(p.x, p.y, p.z).cast::<f64>() - tr.p_w;
                assert!(
                    d.amax() < 5.0 * o.position_noise + 0.004,
                    "LPN {d} at {}",
                    tr.t
                );
                let dv = Vector3::new(p.vx, p.vy, p.vz).cast::<f64>() - tr.v_w;
                assert!(dv.amax() < 5.0 * o.velocity_noise + 0.01, "LPN v {dv}");
                n_lpn += 1;
            }
            MavMessage::ATTITUDE_QUATERNION(a) => {
                let tr = truth_at(&log, f64::from(a.time_boot_ms) * 1e-3 - lat);
                let q = UnitQuaternion::from_quaternion(
                    nalgebra::Quaternion::new(a.q1, a.q2, a.q3, a.q4).cast::<f64>(),
                );
                let ang = q.angle_to(&tr.q_bw);
                assert!(
                    ang < 5.0 * o.attitude_noise * 3f64.sqrt() + 0.003,
                    "attitude off by {ang}"
                );
                n_att += 1;
            }
            MavMessage::ODOMETRY(m) => {
                assert_eq!(m.frame_id, MavFrame::MAV_FRAME_LOCAL_NED);
                assert_eq!(m.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
                let tr = truth_at(&log, m.time_usec as f64 * 1e-6);
                let q = UnitQuaternion::from_quaternion(
                    nalgebra::Quaternion::new(m.q[0], m.q[1], m.q[2], m.q[3]).cast::<f64>(),
                );
                let v_w = q * Vector3::new(m.vx, m.vy, m.vz).cast::<f64>();
                assert!(
                    (v_w - tr.v_w).amax() < 5.0 * o.velocity_noise + 0.01,
                    "ODOMETRY v {v_w} vs {}",
                    tr.v_w
                );
                assert!((m.pose_covariance[0] as f64 - o.position_noise.powi(2)).abs() < 1e-9);
                n_odo += 1;
            }
            MavMessage::HIGHRES_IMU(i) => {
                // Specific force: −g along body z on the ground and in hover, ± manoeuvre.
                assert!((f64::from(i.zacc) + 9.80665).abs() < 1.5, "zacc {}", i.zacc);
                assert!(i.xacc.abs() < 1.5 && i.yacc.abs() < 1.5);
                n_imu += 1;
            }
            _ => {}
        }
    }
    assert!(
        n_lpn > 80 && n_att > 150 && n_odo > 80 && n_imu > 150,
        "{n_lpn} {n_att} {n_odo} {n_imu}"
    );
    // The vehicle took off: the last position is above ground.
    let last_z = heard
        .iter()
        .rev()
        .find_map(|h| match &h.message {
            MavMessage::LOCAL_POSITION_NED(p) => Some(p.z),
            _ => None,
        })
        .unwrap();
    assert!(last_z < -0.3, "z {last_z}");
    // Motors: the six rotors' channels carry PWM within the configured range.
    let servo = heard
        .iter()
        .rev()
        .find_map(|h| match &h.message {
            MavMessage::SERVO_OUTPUT_RAW(s) => Some(s.clone()),
            _ => None,
        })
        .unwrap();
    let v = truth();
    for r in &v.rotors {
        let pwm = [
            servo.servo1_raw,
            servo.servo2_raw,
            servo.servo3_raw,
            servo.servo4_raw,
            servo.servo5_raw,
            servo.servo6_raw,
            servo.servo7_raw,
            servo.servo8_raw,
        ][usize::from(r.output_channel) - 1];
        assert!(
            pwm > r.pwm_min && pwm < r.pwm_max,
            "channel {}: {pwm}",
            r.output_channel
        );
    }
    mock.stop();
}

#[test]
fn ardupilot_attitude_euler_matches_truth_quaternion() {
    let mut peer = Peer::bind().unwrap();
    let mock = start_with(
        |c| c.profile = Profile::ardupilot_with(SrRates::uniform(20.0)),
        &peer,
        8.0,
    );
    let heard = peer.listen(Duration::from_millis(3000));
    let log = mock.truth_log();
    let o = scenario(8.0).sensors.odometry;
    let mut n = 0;
    for h in &heard {
        if let MavMessage::ATTITUDE(a) = &h.message {
            // ArduPilot stamps the send time; the estimate is ≤ one odometry period
            // plus the latency old.
            let t = f64::from(a.time_boot_ms) * 1e-3;
            let best = (0..=20)
                .map(|k| {
                    let tr = truth_at(&log, t - k as f64 * 1e-3);
                    let (r, p, y) = tr.q_bw.euler_angles();
                    let d = [a.roll as f64 - r, a.pitch as f64 - p, a.yaw as f64 - y];
                    d.iter().map(|x| x.abs()).fold(0.0, f64::max)
                })
                .fold(f64::INFINITY, f64::min);
            assert!(
                best < 5.0 * o.attitude_noise + 0.002,
                "ATTITUDE off by {best} rad"
            );
            n += 1;
        }
        if let MavMessage::RAW_IMU(r) = &h.message {
            // mG: about −1000 on z.
            assert!(
                (f64::from(r.zacc) + 1000.0).abs() < 150.0,
                "zacc {} mG",
                r.zacc
            );
        }
    }
    assert!(n > 45, "{n} ATTITUDE");
    mock.stop();
}

#[test]
fn tcp_server_streams_and_acks() {
    let v = truth();
    let world = World::new(&scenario(6.0), &v, None).unwrap();
    let mut c = MockConfig::new("tcpin:127.0.0.1:0".parse().unwrap(), Profile::px4());
    c.options.system_id = 7;
    let mock = MockAutopilot::start(c, world, &v).unwrap();
    let addr = mock.local_addr().unwrap();
    let conn = mavlink::connect::<MavMessage>(&format!("tcpout:{addr}")).unwrap();
    let header = mavlink::MavHeader {
        system_id: 7,
        component_id: 191,
        sequence: 0,
    };
    let t_end = Instant::now() + Duration::from_secs(3);
    let (mut hb, mut ack) = (0, None);
    let mut sent = false;
    while Instant::now() < t_end && ack.is_none() {
        if let Ok((h, m)) = conn.recv() {
            assert_eq!(h.system_id, 7);
            match m {
                MavMessage::HEARTBEAT(_) => {
                    hb += 1;
                    if !sent {
                        let MavMessage::COMMAND_LONG(mut cl) =
                            set_interval(ids::ODOMETRY, 20_000.0)
                        else {
                            unreachable!()
                        };
                        cl.target_system = 7;
                        conn.send(&header, &MavMessage::COMMAND_LONG(cl)).unwrap();
                        sent = true;
                    }
                }
                MavMessage::COMMAND_ACK(a) => ack = Some(a),
                _ => {}
            }
        }
    }
    let ack = ack.expect("ACK over TCP");
    assert!(hb >= 1);
    assert_eq!(
        (
            ack.command,
            ack.result,
            ack.target_system,
            ack.target_component
        ),
        (
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            MavResult::MAV_RESULT_ACCEPTED,
            7,
            191
        )
    );
    mock.stop();
}
