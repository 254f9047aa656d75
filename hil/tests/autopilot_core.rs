//! The mock autopilot's core driven on the simulation clock (no sockets, no wall time):
//! stream counts per simulated second are exact, SET_MESSAGE_INTERVAL takes effect at
//! once, time stamps count from the autopilot's boot (with a boot offset), the truth
//! message appears only when enabled, and a reboot restarts the clock.

use std::collections::BTreeMap;

use hil::autopilot::profile::ids;
use hil::autopilot::{AutopilotCore, AutopilotOptions, Profile, World};
use hil::scenario::Scenario;
use mavlink::{MavHeader, Message};
use whiskerd::dialect::*;

fn world(max_duration: f64) -> World {
    let v = hil::truth::TruthVehicle::hexa_guarded().unwrap();
    let text = format!(
        "{}\n[sim]\nmax_duration = {max_duration}\n",
        include_str!("../scenarios/hover.toml")
    );
    World::new(
        &Scenario::from_toml_str(&text, "hover.toml").unwrap(),
        &v,
        None,
    )
    .unwrap()
}

/// Steps `seconds` of simulation, returning (t, message) of everything the core sent.
fn run(w: &mut World, core: &mut AutopilotCore, seconds: f64) -> Vec<(f64, MavMessage)> {
    let mut all = Vec::new();
    let mut out = Vec::new();
    let t_end = w.sim().time() + seconds;
    while w.sim().time() < t_end - 1e-9 {
        let step = *w.step();
        core.observe(&step);
        out.clear();
        core.poll(step.truth.t, &mut out);
        all.extend(out.drain(..).map(|(_, m)| (step.truth.t, m)));
    }
    all
}

fn counts(msgs: &[(f64, MavMessage)]) -> BTreeMap<u32, usize> {
    let mut c = BTreeMap::new();
    for (_, m) in msgs {
        *c.entry(m.message_id()).or_default() += 1;
    }
    c
}

#[test]
fn exact_stream_counts_on_the_sim_clock() {
    let mut w = world(20.0);
    let mut core = AutopilotCore::new(Profile::px4(), AutopilotOptions::default());
    run(&mut w, &mut core, 1.0);
    let msgs = run(&mut w, &mut core, 4.0);
    let c = counts(&msgs);
    let want: BTreeMap<u32, usize> = [
        (ids::HEARTBEAT, 4),
        (ids::ATTITUDE_QUATERNION, 200),
        (ids::HIGHRES_IMU, 200),
        (ids::LOCAL_POSITION_NED, 120),
        (ids::ODOMETRY, 120),
        (ids::SERVO_OUTPUT_RAW, 40),
        (ids::TIMESYNC, 40),
    ]
    .into();
    assert_eq!(
        c.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>()
    );
    for (id, n) in want {
        assert!(c[&id].abs_diff(n) <= 1, "{id}: {} in 4 s, want {n}", c[&id]);
    }
    // 200 Hz HIGHRES_IMU: the IMU runs at 200 Hz, so every sample is sent once.
    let hdr = MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 0,
    };
    let mut out = Vec::new();
    let t = w.sim().time();
    let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: ids::HIGHRES_IMU as f32,
        param2: 5000.0,
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    core.handle(t, &hdr, &cmd, &mut out);
    let msgs = run(&mut w, &mut core, 2.0);
    let n = counts(&msgs)[&ids::HIGHRES_IMU];
    assert!(n.abs_diff(400) <= 1, "{n}");
    // Asking for more than the IMU delivers gives the IMU's rate (data-driven stream).
    let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param2: 1000.0,
        ..match cmd {
            MavMessage::COMMAND_LONG(c) => c,
            _ => unreachable!(),
        }
    });
    core.handle(w.sim().time(), &hdr, &cmd, &mut out);
    let msgs = run(&mut w, &mut core, 1.0);
    let n = counts(&msgs)[&ids::HIGHRES_IMU];
    assert!(n.abs_diff(200) <= 1, "{n}");
    // HIGHRES_IMU time stamps are the IMU samples' times: strictly increasing, 5 ms.
    let t: Vec<u64> = msgs
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::HIGHRES_IMU(i) => Some(i.time_usec),
            _ => None,
        })
        .collect();
    assert!(t.windows(2).all(|p| p[1] - p[0] == 5000), "{:?}", &t[..5]);
}

#[test]
fn boot_offset_truth_stream_and_reboot() {
    let mut w = world(20.0);
    let opts = AutopilotOptions {
        boot_offset_s: 42.0,
        truth_rate_hz: Some(50.0),
        ..AutopilotOptions::default()
    };
    let mut core = AutopilotCore::new(Profile::ardupilot(), opts);
    let msgs = run(&mut w, &mut core, 2.0);
    let c = counts(&msgs);
    assert_eq!(
        c.keys().copied().collect::<Vec<_>>(),
        vec![ids::HEARTBEAT, WHISKER_SIM_TRUTH_ID]
    );
    assert!(c[&WHISKER_SIM_TRUTH_ID].abs_diff(100) <= 1);
    for (t, m) in &msgs {
        if let MavMessage::WHISKER_SIM_TRUTH(tr) = m {
            // Boot 42 s before the simulation started; the truth is of this instant.
            assert_eq!(tr.time_usec, ((t + 42.0) * 1e6).round() as u64);
        }
    }
    core.reboot(w.sim().time());
    let t_reboot = w.sim().time();
    let msgs = run(&mut w, &mut core, 2.0);
    let first = msgs.first().unwrap();
    assert!(
        (first.0 - t_reboot - 1.0).abs() < 2e-3,
        "back after {}",
        first.0 - t_reboot
    );
    let MavMessage::HEARTBEAT(_) = first.1 else {
        panic!("{:?}", first.1)
    };
    assert!(core.time_boot_us(w.sim().time()).abs_diff(1_000_000) <= 2_000);
}
