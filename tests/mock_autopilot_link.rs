//! whiskerd's autopilot link (`whiskerd::link`) against the `hil` mock autopilot in both
//! profiles, over UDP loopback in real time: the autopilot is detected from its
//! HEARTBEAT, every stream the estimator needs is requested and acknowledged, the
//! decoded inputs arrive at the requested rates (≥ 80 %) and agree with the world's
//! truth within the odometry noise (5 σ), the daemon's HEARTBEAT and STATUSTEXT reach
//! the mock as sent, and (PX4, default streams) a reboot of the autopilot is seen as a
//! clock reset after which the streams are requested again.
//!
//! This is also the reference use of the mock's test API (`hil::autopilot::MockBuilder`)
//! for the daemon's integration tests.

use std::collections::BTreeMap;
use std::time::Duration;

use hil::autopilot::{ids, MockAutopilot, MockBuilder, Profile};
use hil::scenario::Scenario;
use whiskerd::config::Config;
use whiskerd::dialect::*;
use whiskerd::link::inputs::{Odometry, OdometrySource};
use whiskerd::link::outputs::StatusTextBuilder;
use whiskerd::link::streams::{Autopilot, StreamState};
use whiskerd::link::task::{spawn, LinkConfig, LinkEvent, LinkHandle};
use whiskerd::link::InputEvent;

fn truth() -> hil::truth::TruthVehicle {
    hil::truth::TruthVehicle::hexa_guarded().unwrap()
}

/// The daemon's link on `udpin:127.0.0.1:0` and a mock autopilot sending to it (as PX4
/// SITL sends to an offboard computer): the daemon learns its system id from the
/// autopilot's HEARTBEAT.
async fn start(profile: Profile) -> (LinkHandle, MockAutopilot, Scenario) {
    let link = spawn(LinkConfig::autopilot("udpin:127.0.0.1:0".parse().unwrap()));
    let mut addr = None;
    for _ in 0..200 {
        addr = link.status().local_addr.filter(|a| a.port() != 0);
        if addr.is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let addr = addr.expect("the link did not bind");
    let vehicle = Config::from_toml_str(
        include_str!("../config/hexarotor.toml"),
        "config/hexarotor.toml",
    )
    .unwrap();
    let scenario =
        Scenario::from_toml_str(include_str!("../hil/scenarios/hover.toml"), "hover.toml").unwrap();
    let m = MockBuilder::new(scenario.clone(), truth(), vehicle)
        .profile(profile)
        .seed(11)
        .max_duration(20.0)
        .send_to(addr)
        .start()
        .unwrap();
    (link, m, scenario)
}

/// Events of one kind per second, and the odometry events, over `d`.
#[derive(Debug, Default)]
struct Heard {
    counts: BTreeMap<&'static str, usize>,
    odometry: Vec<Odometry>,
    clock_resets: Vec<u8>,
}

async fn drain(link: &mut LinkHandle, d: Duration) -> Heard {
    let mut h = Heard::default();
    let end = tokio::time::Instant::now() + d;
    while let Ok(Some(ev)) = tokio::time::timeout_at(end, link.events.recv()).await {
        let k = match ev {
            LinkEvent::Input(InputEvent::Odometry(o)) => {
                h.odometry.push(o);
                "odometry"
            }
            LinkEvent::Input(InputEvent::Imu(_)) => "imu",
            LinkEvent::Input(InputEvent::Motors(_)) => "motors",
            LinkEvent::Input(InputEvent::Whisker(_)) => "whisker",
            LinkEvent::ClockReset { component_id, .. } => {
                h.clock_resets.push(component_id);
                "clock_reset"
            }
            _ => "other",
        };
        *h.counts.entry(k).or_default() += 1;
    }
    h
}

/// Waits until the autopilot is detected and every stream request is settled as
/// accepted or flowing; returns the stream table.
async fn wait_streams(link: &mut LinkHandle, kind: Autopilot) -> Vec<(u32, StreamState, f64)> {
    for _ in 0..100 {
        drain(link, Duration::from_millis(100)).await;
        let st = link.status();
        let ok = st
            .autopilot
            .is_some_and(|a| a.kind == kind && (a.system_id, a.component_id) == (1, 1))
            && !st.streams.is_empty()
            && st
                .streams
                .iter()
                .all(|s| matches!(s.1, StreamState::Accepted | StreamState::Flowing));
        if ok {
            return st.streams;
        }
    }
    panic!("streams not settled: {:?}", link.status());
}

/// SET_MESSAGE_INTERVAL (message id, interval µs) the mock received, in order.
fn interval_requests(mock: &MockAutopilot) -> Vec<(u32, f32)> {
    mock.received_of(76)
        .iter()
        .filter_map(|r| match &r.message {
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                assert_eq!((c.target_system, c.target_component), (1, 1));
                Some((c.param1 as u32, c.param2))
            }
            _ => None,
        })
        .collect()
}

/// Odometry against the world's truth at the sample's instant (the autopilot's stamp
/// is time since its boot).
fn check_odometry(mock: &MockAutopilot, scenario: &Scenario, odo: &[Odometry]) {
    let o = &scenario.sensors.odometry;
    let boot = mock.boot_time();
    let mut n = 0;
    for e in odo {
        let t = boot + e.remote_time_us as f64 * 1e-6;
        let Some(tr) = mock.truth_at(t) else { continue };
        if (tr.t - t).abs() > 1e-3 {
            // The truth log holds a sample every 5 ms: compare only on its instants.
            continue;
        }
        n += 1;
        let dp = (e.p_w - tr.p_w).amax();
        assert!(dp < 5.0 * o.position_noise + 1e-3, "p {dp} at {t}");
        let dv = (e.v_w - tr.v_w).amax();
        assert!(dv < 5.0 * o.velocity_noise + 0.01, "v {dv} at {t}");
        let da = e.q_wb.angle_to(&tr.q_bw);
        assert!(da < 5.0 * o.attitude_noise + 1e-3, "q {da} at {t}");
    }
    assert!(n >= 20, "only {n} odometry samples on truth instants");
}

#[tokio::test]
async fn px4_link_requests_streams_and_decodes_inputs() {
    let (mut link, mock, scenario) = start(Profile::px4().quiet()).await;
    let streams = wait_streams(&mut link, Autopilot::Px4).await;
    let ids_requested: Vec<u32> = streams.iter().map(|s| s.0).collect();
    assert_eq!(
        ids_requested,
        vec![
            ids::ODOMETRY,
            ids::ATTITUDE_QUATERNION,
            ids::LOCAL_POSITION_NED,
            ids::HIGHRES_IMU,
            ids::ACTUATOR_OUTPUT_STATUS,
            ids::SERVO_OUTPUT_RAW
        ]
    );
    // Exactly one acknowledged request per stream, at the link's default rates.
    let req = interval_requests(&mock);
    assert_eq!(
        req,
        vec![
            (ids::ODOMETRY, 20_000.0),
            (ids::ATTITUDE_QUATERNION, 20_000.0),
            (ids::LOCAL_POSITION_NED, 20_000.0),
            (ids::HIGHRES_IMU, 5_000.0),
            (ids::ACTUATOR_OUTPUT_STATUS, 20_000.0),
            (ids::SERVO_OUTPUT_RAW, 20_000.0),
        ]
    );
    // The daemon's HEARTBEAT as docs/design.md §2.2 has it.
    let hb = &mock.received_of(0)[0];
    assert_eq!((hb.header.system_id, hb.header.component_id), (1, 191));
    let MavMessage::HEARTBEAT(h) = &hb.message else {
        unreachable!()
    };
    assert_eq!(
        (h.mavtype, h.autopilot),
        (
            MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            MavAutopilot::MAV_AUTOPILOT_INVALID
        )
    );

    let heard = drain(&mut link, Duration::from_secs(2)).await;
    // ODOMETRY at 50 Hz, HIGHRES_IMU at 200 Hz (the IMU's rate), motors at 50 Hz
    // (both motor messages are requested; the decoder keeps one).
    for (k, hz) in [("odometry", 50.0), ("imu", 200.0), ("motors", 50.0)] {
        let n = heard.counts.get(k).copied().unwrap_or(0) as f64;
        assert!(n >= 0.8 * hz * 2.0, "{k}: {n} in 2 s, {:?}", heard.counts);
    }
    assert!(heard
        .odometry
        .iter()
        .all(|o| o.source == OdometrySource::Odometry));
    check_odometry(&mock, &scenario, &heard.odometry);

    // A multi-chunk STATUSTEXT from the daemon's builder arrives as one text.
    let text =
        "contact detected: interaction force 3.1 N above the 1.5 N threshold, NED (0.0, 1.0, 0.0)";
    for m in StatusTextBuilder::new().build(MavSeverity::MAV_SEVERITY_NOTICE, text) {
        assert!(link.send(m));
    }
    assert!(
        mock.wait_until_async(Duration::from_secs(2), |m| m
            .received_texts()
            .iter()
            .any(|t| t.text == text && t.severity == MavSeverity::MAV_SEVERITY_NOTICE))
            .await,
        "{:?}",
        mock.received_texts()
    );

    link.shutdown().await;
    mock.stop();
}

/// PX4 with its default (onboard-mode) streams: after a reboot ODOMETRY comes back at
/// the default 30 Hz with its clock restarted, the link sees the reset and asks for its
/// rates again. (With `Profile::px4().quiet()` nothing timestamped flows after a reboot
/// until the link asks again; see the crate's report.)
#[tokio::test]
async fn px4_reboot_is_a_clock_reset_and_streams_are_requested_again() {
    let (mut link, mock, scenario) = start(Profile::px4()).await;
    wait_streams(&mut link, Autopilot::Px4).await;
    drain(&mut link, Duration::from_millis(500)).await;
    // A reboot: requested rates are lost; the link sees the clock restart and asks again.
    let n_before = interval_requests(&mock).len();
    mock.reboot();
    let mut resets = Vec::new();
    for _ in 0..40 {
        let h = drain(&mut link, Duration::from_millis(100)).await;
        resets.extend(h.clock_resets);
        if !resets.is_empty() && interval_requests(&mock).len() >= n_before + 6 {
            break;
        }
    }
    assert!(resets.contains(&1), "no clock reset of the autopilot");
    assert!(interval_requests(&mock).len() >= n_before + 6);
    drain(&mut link, Duration::from_millis(500)).await;
    // 2 s: about half the samples fall on a truth instant, and a loaded machine runs the
    // mock's world in bursts (1 s once gave 19 of the 20 checked below).
    let heard = drain(&mut link, Duration::from_secs(2)).await;
    let n = heard.counts.get("odometry").copied().unwrap_or(0);
    assert!(n >= 80, "odometry after the reboot: {n} in 2 s");
    check_odometry(&mock, &scenario, &heard.odometry);
    link.shutdown().await;
    mock.stop();
}

#[tokio::test]
async fn ardupilot_link_requests_streams_and_decodes_inputs() {
    let (mut link, mock, scenario) = start(Profile::ardupilot()).await;
    let streams = wait_streams(&mut link, Autopilot::ArduPilot).await;
    let ids_requested: Vec<u32> = streams.iter().map(|s| s.0).collect();
    assert_eq!(
        ids_requested,
        vec![
            ids::ATTITUDE,
            ids::LOCAL_POSITION_NED,
            ids::SCALED_IMU,
            ids::SERVO_OUTPUT_RAW
        ]
    );
    assert_eq!(interval_requests(&mock).len(), 4);
    let heard = drain(&mut link, Duration::from_secs(2)).await;
    for (k, hz) in [("odometry", 50.0), ("imu", 200.0), ("motors", 50.0)] {
        let n = heard.counts.get(k).copied().unwrap_or(0) as f64;
        assert!(n >= 0.8 * hz * 2.0, "{k}: {n} in 2 s, {:?}", heard.counts);
    }
    assert!(heard
        .odometry
        .iter()
        .all(|o| o.source == OdometrySource::AttitudeEuler));
    // ATTITUDE + LOCAL_POSITION_NED carry the time of sending (ArduPilot), not of the
    // estimate: compare only the slowly varying position and attitude near hover.
    let boot = mock.boot_time();
    let o = &scenario.sensors.odometry;
    for e in &heard.odometry {
        let t = boot + e.remote_time_us as f64 * 1e-6;
        let tr = mock.truth_at(t - o.latency).unwrap();
        assert!((e.p_w - tr.p_w).amax() < 5.0 * o.position_noise + 0.02);
        assert!(e.q_wb.angle_to(&tr.q_bw) < 5.0 * o.attitude_noise + 0.01);
    }
    link.shutdown().await;
    mock.stop();
}
