//! The mock autopilot's test-harness API (what the daemon's integration tests use), on
//! loopback UDP in real time: [`MockBuilder`] on an OS-chosen `udpin` port, the exchange
//! request → COMMAND_ACK → stream at the requested rate (±10 %), stopping and resuming a
//! stream, a touch force and a wind applied on command (checked in the world's truth and
//! in the truth message), the reboot clock, and the record of what the daemon sent
//! (WIND_COV, AIRFLOW_ESTIMATE, DEBUG_VECT, STATUSTEXT reassembled from chunks).

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use hil::autopilot::profile::ids;
use hil::autopilot::{rate_of, Heard, MockAutopilot, MockBuilder, MockError, Peer, Profile};
use hil::scenario::Scenario;
use mavlink::{Message, MessageData};
use nalgebra::Vector3;
use whiskerd::config::Config;
use whiskerd::dialect::*;

fn vehicle() -> Config {
    Config::from_toml_str(
        include_str!("../../config/hexarotor.toml"),
        "config/hexarotor.toml",
    )
    .unwrap()
}

fn truth() -> hil::truth::TruthVehicle {
    hil::truth::TruthVehicle::hexa_guarded().unwrap()
}

fn hover() -> Scenario {
    Scenario::from_toml_str(include_str!("../scenarios/hover.toml"), "hover.toml").unwrap()
}

/// A peer that has introduced itself to a `udpin` mock with one HEARTBEAT (as the daemon
/// does), so that the mock sends to it.
fn connect(mock: &MockAutopilot) -> Peer {
    let mut peer = Peer::bind().unwrap();
    let url = mock.daemon_endpoint().expect("udpin mock");
    assert!(url.starts_with("udpout:127.0.0.1:"), "{url}");
    peer.set_remote(mock.local_addr().unwrap());
    peer.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    }))
    .unwrap();
    peer
}

fn ids_from_autopilot(heard: &[Heard]) -> BTreeSet<u32> {
    heard
        .iter()
        .filter(|h| h.header.component_id == 1)
        .map(|h| h.message.message_id())
        .collect()
}

/// Rate within ±10 % of `want`.
fn assert_rate(heard: &[Heard], id: u32, want: f64) {
    let r = rate_of(heard, id).unwrap_or(0.0);
    assert!(
        (r / want - 1.0).abs() <= 0.10,
        "message {id}: {r:.2} Hz, requested {want} Hz"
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

/// Sends `cmd`, returns the COMMAND_ACK (and everything heard until and after it).
fn command(peer: &mut Peer, cmd: &MavMessage) -> Heard {
    peer.send(cmd).unwrap();
    let (_, ack) = peer.listen_until(Duration::from_secs(2), |h| {
        matches!(h.message, MavMessage::COMMAND_ACK(_))
    });
    ack.expect("no COMMAND_ACK within 2 s")
}

/// The complete MAVLink 2 frame of a COMMAND_ACK from (1, 1) for SET_MESSAGE_INTERVAL
/// (511) with `result`, to (1, 191), except its sequence number and checksum.
fn assert_set_interval_ack(h: &Heard, result: MavResult) {
    let r = &h.raw;
    assert_eq!(r.len(), 22);
    // STX, payload 10, incompat, compat, (seq), sys 1, comp 1, msgid 77.
    assert_eq!(r[..4], [0xFD, 10, 0, 0]);
    assert_eq!(r[5..10], [1, 1, 77, 0, 0]);
    // command 511 LE, result, progress 0, result_param2 0, target (1, 191).
    assert_eq!(r[10..20], [0xFF, 0x01, result as u8, 0, 0, 0, 0, 0, 1, 191]);
}

#[test]
fn px4_quiet_request_ack_then_stream_at_the_requested_rate() {
    let mock = MockBuilder::new(hover(), truth(), vehicle())
        .profile(Profile::px4().quiet())
        .max_duration(12.0)
        .start()
        .unwrap();
    let mut peer = connect(&mock);
    // Nothing but HEARTBEAT until asked.
    let heard = peer.listen(Duration::from_millis(1200));
    assert_eq!(ids_from_autopilot(&heard), [ids::HEARTBEAT].into());

    // ODOMETRY at 50 Hz (20 000 µs), ACTUATOR_OUTPUT_STATUS at 100 Hz (10 000 µs).
    let ack = command(&mut peer, &set_interval(ids::ODOMETRY, 20_000.0));
    assert_set_interval_ack(&ack, MavResult::MAV_RESULT_ACCEPTED);
    let ack2 = command(
        &mut peer,
        &set_interval(ids::ACTUATOR_OUTPUT_STATUS, 10_000.0),
    );
    assert_set_interval_ack(&ack2, MavResult::MAV_RESULT_ACCEPTED);
    let heard = peer.listen(Duration::from_millis(2500));
    assert_eq!(
        ids_from_autopilot(&heard),
        [ids::HEARTBEAT, ids::ODOMETRY, ids::ACTUATOR_OUTPUT_STATUS].into()
    );
    assert_rate(&heard, ids::ODOMETRY, 50.0);
    assert_rate(&heard, ids::ACTUATOR_OUTPUT_STATUS, 100.0);
    // ODOMETRY stamps: the 100 Hz odometry samples, one every 20 ms on average.
    let t: Vec<u64> = heard
        .iter()
        .filter_map(|h| match &h.message {
            MavMessage::ODOMETRY(o) => Some(o.time_usec),
            _ => None,
        })
        .collect();
    assert!(t.windows(2).all(|w| w[1] > w[0]));
    let mean = (t[t.len() - 1] - t[0]) as f64 / (t.len() - 1) as f64;
    assert!((mean - 20_000.0).abs() < 500.0, "mean step {mean} µs");
    // ACTUATOR_OUTPUT_STATUS: six PWM outputs on channels 1–6 in the PWM range.
    for h in &heard {
        if let MavMessage::ACTUATOR_OUTPUT_STATUS(a) = &h.message {
            assert_eq!(a.active, 6);
            assert!(a.actuator[..6]
                .iter()
                .all(|&p| (1000.0..=2000.0).contains(&p)));
            assert!(a.actuator[6..].iter().all(|&p| p == 0.0));
        }
    }

    // Interval 0 is the default: off for a quiet profile. −1 is off.
    let ack = command(&mut peer, &set_interval(ids::ODOMETRY, 0.0));
    assert_set_interval_ack(&ack, MavResult::MAV_RESULT_ACCEPTED);
    let ack = command(&mut peer, &set_interval(ids::ACTUATOR_OUTPUT_STATUS, -1.0));
    assert_set_interval_ack(&ack, MavResult::MAV_RESULT_ACCEPTED);
    peer.listen(Duration::from_millis(50));
    let heard = peer.listen(Duration::from_millis(1000));
    assert_eq!(ids_from_autopilot(&heard), [ids::HEARTBEAT].into());

    // HEARTBEAT cannot be re-timed on PX4: FAILED.
    let ack = command(&mut peer, &set_interval(ids::HEARTBEAT, 100_000.0));
    assert_set_interval_ack(&ack, MavResult::MAV_RESULT_FAILED);
    // The record holds the daemon's four commands... and its HEARTBEAT first.
    let rec = mock.received();
    assert!(matches!(rec[0].message, MavMessage::HEARTBEAT(_)));
    assert_eq!(mock.received_of(76).len(), 5);
    mock.stop();
}

#[test]
fn stop_stream_silences_one_stream_until_resumed() {
    let mock = MockBuilder::new(hover(), truth(), vehicle())
        .bridge(true)
        .max_duration(12.0)
        .start()
        .unwrap();
    let mut peer = connect(&mock);
    let heard = peer.listen(Duration::from_millis(800));
    let before = ids_from_autopilot(&heard);
    assert!(before.contains(&ids::ODOMETRY), "{before:?}");
    assert!(heard
        .iter()
        .any(|h| h.message.message_id() == WHISKER_RAW_ID));

    let t_stop = mock.stop_stream(ids::ODOMETRY).unwrap();
    mock.stop_stream(WHISKER_RAW_ID).unwrap();
    assert_eq!(
        mock.stopped_streams(),
        [ids::ODOMETRY, WHISKER_RAW_ID].into()
    );
    assert!(t_stop > 0.5 && (t_stop - mock.sim_time()).abs() < 0.05);
    // Frames already in flight: let them pass.
    peer.listen(Duration::from_millis(30));
    // A request for the stopped stream is acknowledged as usual but brings nothing.
    let ack = command(&mut peer, &set_interval(ids::ODOMETRY, 10_000.0));
    assert_set_interval_ack(&ack, MavResult::MAV_RESULT_ACCEPTED);
    let heard = peer.listen(Duration::from_millis(1500));
    let during = ids_from_autopilot(&heard);
    assert!(!during.contains(&ids::ODOMETRY), "{during:?}");
    assert!(heard
        .iter()
        .all(|h| h.message.message_id() != WHISKER_RAW_ID));
    // Everything else goes on at its rate.
    assert_rate(&heard, ids::ATTITUDE_QUATERNION, 50.0);
    assert_rate(&heard, ids::HIGHRES_IMU, 50.0);
    assert!(mock.core_counters().muted_drops > 100);

    mock.resume_stream(ids::ODOMETRY).unwrap();
    mock.resume_stream(WHISKER_RAW_ID).unwrap();
    let heard = peer.listen(Duration::from_millis(1500));
    // At the interval requested while it was stopped.
    assert_rate(&heard, ids::ODOMETRY, 100.0);
    let n_raw = heard
        .iter()
        .filter(|h| h.message.message_id() == WHISKER_RAW_ID)
        .count();
    assert!(n_raw > 50, "{n_raw} WHISKER_RAW after resuming");

    // The link cut both ways: nothing heard, nothing recorded.
    mock.set_link_down(true).unwrap();
    peer.listen(Duration::from_millis(30));
    let n_rec = mock.received().len();
    peer.send(&set_interval(ids::ODOMETRY, 20_000.0)).unwrap();
    let heard = peer.listen(Duration::from_millis(500));
    assert!(heard.is_empty(), "{} frames on a dead link", heard.len());
    assert_eq!(mock.received().len(), n_rec);
    mock.set_link_down(false).unwrap();
    let heard = peer.listen(Duration::from_millis(500));
    assert!(ids_from_autopilot(&heard).contains(&ids::ODOMETRY));
    mock.stop();
}

#[test]
fn touch_and_wind_on_command_reach_the_truth() {
    let mock = MockBuilder::new(hover(), truth(), vehicle())
        .truth_stream(50.0)
        .seed(3)
        .max_duration(12.0)
        .start()
        .unwrap();
    let mut peer = connect(&mock);
    assert!(mock.wait_sim_time(2.0, Duration::from_secs(5)));
    assert!(matches!(
        mock.apply_touch(Vector3::zeros(), None),
        Err(MockError::Refused(_))
    ));

    // 3 N east for 1 s.
    let t0 = mock
        .apply_touch(Vector3::new(0.0, 3.0, 0.0), Some(1.0))
        .unwrap();
    let heard = peer.listen(Duration::from_millis(1600));
    assert!(mock.wait_sim_time(t0 + 1.5, Duration::from_secs(3)));
    let dt = 1e-3 + 1e-9;
    let on = mock.truth_between(t0 + dt, t0 + 1.0 - dt);
    assert!(on.len() > 150, "{}", on.len());
    for tr in &on {
        assert!(
            (tr.f_touch_w - Vector3::new(0.0, 3.0, 0.0)).norm() < 1e-12,
            "t {}: {}",
            tr.t,
            tr.f_touch_w
        );
    }
    for tr in mock
        .truth_between(t0 - 0.5, t0 - dt)
        .iter()
        .chain(mock.truth_between(t0 + 1.0 + dt, t0 + 1.4).iter())
    {
        assert_eq!(tr.f_touch_w, Vector3::zeros(), "t {}", tr.t);
    }
    // The truth message carries it (time_usec from boot = simulation time here).
    let mut seen = 0;
    for h in &heard {
        if let MavMessage::WHISKER_SIM_TRUTH(m) = &h.message {
            let t = m.time_usec as f64 * 1e-6;
            if t > t0 + 0.01 && t < t0 + 0.99 {
                assert_eq!((m.f_touch_n, m.f_touch_e, m.f_touch_d), (0.0, 3.0, 0.0));
                seen += 1;
            } else if t < t0 - 0.01 || t > t0 + 1.01 {
                assert_eq!((m.f_touch_n, m.f_touch_e, m.f_touch_d), (0.0, 0.0, 0.0));
            }
        }
    }
    assert!(
        (45..=52).contains(&seen),
        "{seen} truth messages during the touch"
    );

    // A 2 m/s wind (NED 2, −1, 0.5 m/s) from now on: the truth wind is exactly it (the
    // hover scenario is calm), and the drag it causes points along it.
    let v = Vector3::new(2.0, -1.0, 0.5);
    let tw = mock.apply_wind(v).unwrap();
    assert!(mock.wait_sim_time(tw + 1.0, Duration::from_secs(3)));
    let log = mock.truth_between(tw + dt, tw + 1.0);
    assert!(log.len() > 150);
    for tr in &log {
        assert!((tr.v_wind_w - v).norm() < 1e-12, "{}", tr.v_wind_w);
    }
    let last = mock.truth_at(tw + 1.0).unwrap();
    assert!((last.t - (tw + 1.0)).abs() <= 0.005 + 1e-9, "{}", last.t);
    assert!(last.f_drag_w.dot(&v) > 0.0, "drag {}", last.f_drag_w);
    assert!(mock.truth_at(tw - 0.1).unwrap().v_wind_w.norm() < 1e-12);

    // A reboot restarts the autopilot's clock: `boot_time` moves to the end of the
    // downtime (1 s) and time_boot_ms counts from there.
    let t_before = mock.sim_time();
    mock.reboot();
    assert!(mock.wait_sim_time(t_before + 1.3, Duration::from_secs(3)));
    let boot = mock.boot_time();
    assert!(
        boot > t_before + 1.0 - 1e-9 && boot < t_before + 1.1,
        "boot at {boot}, reboot asked at {t_before}"
    );
    // The socket still holds frames from before the reboot: take the last one heard.
    let heard = peer.listen(Duration::from_millis(1500));
    let a = heard
        .iter()
        .rev()
        .find_map(|h| match &h.message {
            MavMessage::ATTITUDE_QUATERNION(a) => Some(a.clone()),
            _ => None,
        })
        .expect("ATTITUDE_QUATERNION after the reboot");
    let sim_of_stamp = boot + f64::from(a.time_boot_ms) * 1e-3;
    assert!(
        (sim_of_stamp - mock.sim_time()).abs() < 0.2,
        "stamp {} ms ↔ sim {}",
        a.time_boot_ms,
        mock.sim_time()
    );
    mock.stop();
}

#[tokio::test]
async fn records_what_the_daemon_sends_field_exact() {
    let mock = MockBuilder::new(hover(), truth(), vehicle())
        .profile(Profile::ardupilot())
        .max_duration(10.0)
        .start()
        .unwrap();
    let mut peer = connect(&mock);
    let wind_cov = MavMessage::WIND_COV(WIND_COV_DATA {
        time_usec: 1_234_567,
        wind_x: 1.5,
        wind_y: -0.25,
        wind_z: 0.125,
        var_horiz: 0.3,
        var_vert: 0.2,
        wind_alt: 1.5,
        horiz_accuracy: 0.0,
        vert_accuracy: 0.0,
    });
    let est = MavMessage::AIRFLOW_ESTIMATE(AIRFLOW_ESTIMATE_DATA {
        time_usec: 1_234_567,
        wind_n: 1.5,
        wind_e: -0.25,
        wind_d: 0.125,
        f_touch_e: 3.0,
        f_touch_var_e: 0.04,
        airflow_source: AirflowSource::AIRFLOW_SOURCE_WHISKER_MODEL,
        health: AirflowHealth::AIRFLOW_HEALTH_FILTER_OK
            | AirflowHealth::AIRFLOW_HEALTH_CONTACT_DETECTED,
        ..Default::default()
    });
    let mut name = [0u8; 10];
    name[..7].copy_from_slice(b"F_TOUCH");
    let dv = MavMessage::DEBUG_VECT(DEBUG_VECT_DATA {
        time_usec: 1_234_567,
        x: 0.0,
        y: 3.0,
        z: 0.0,
        name: name.into(),
    });
    let text = |severity, t: &[u8], id, chunk_seq| {
        let mut data = [0u8; 50];
        data[..t.len()].copy_from_slice(t);
        MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity,
            text: data.into(),
            id,
            chunk_seq,
        })
    };
    let long = "contact detected: |f_touch| 3.0 N (threshold 1.5 N) along NED (0.00, 1.00, 0.00), confidence 0.99";
    assert!(long.len() > 50 && long.len() < 100);
    let frames = [
        peer.send(&wind_cov).unwrap(),
        peer.send(&est).unwrap(),
        peer.send(&dv).unwrap(),
        peer.send(&text(
            MavSeverity::MAV_SEVERITY_WARNING,
            b"odometry stale",
            0,
            0,
        ))
        .unwrap(),
        // A two-chunk text, chunks out of order.
        peer.send(&text(
            MavSeverity::MAV_SEVERITY_NOTICE,
            &long.as_bytes()[50..],
            9,
            1,
        ))
        .unwrap(),
        peer.send(&text(
            MavSeverity::MAV_SEVERITY_NOTICE,
            &long.as_bytes()[..50],
            9,
            0,
        ))
        .unwrap(),
    ];
    let got = mock
        .wait_for_received_async(
            Duration::from_secs(3),
            |r| matches!(&r.message, MavMessage::STATUSTEXT(s) if s.chunk_seq == 0 && s.id == 9),
        )
        .await;
    assert!(got.is_some(), "the last chunk never arrived");
    // Field-exact, and the very frames.
    for (id, msg, raw) in [
        (WIND_COV_DATA::ID, &wind_cov, &frames[0]),
        (AIRFLOW_ESTIMATE_DATA::ID, &est, &frames[1]),
        (DEBUG_VECT_DATA::ID, &dv, &frames[2]),
    ] {
        let r = mock.received_of(id);
        assert_eq!(r.len(), 1, "id {id}");
        assert_eq!(&r[0].message, msg);
        assert_eq!(&r[0].raw, raw);
        assert_eq!((r[0].header.system_id, r[0].header.component_id), (1, 191));
    }
    let texts = mock.received_texts();
    let summary: Vec<(MavSeverity, &str, u8, u8)> = texts
        .iter()
        .map(|t| (t.severity, t.text.as_str(), t.system_id, t.component_id))
        .collect();
    assert_eq!(
        summary,
        vec![
            (MavSeverity::MAV_SEVERITY_WARNING, "odometry stale", 1, 191),
            (MavSeverity::MAV_SEVERITY_NOTICE, long, 1, 191),
        ]
    );
    // The simulation time of a record follows the wall clock of its arrival.
    let r = &mock.received_of(WIND_COV_DATA::ID)[0];
    assert!(
        (mock.sim_time_at(r.at) - r.t).abs() < 0.05,
        "{} vs {}",
        r.t,
        mock.sim_time_at(r.at)
    );
    assert!(
        mock.wait_until_async(Duration::from_secs(2), |m| m.sim_time() > r.t + 0.5)
            .await
    );
    assert!(Instant::now() > r.at);
    mock.stop();
}
