//! A HEARTBEAT from another flight controller heard before the real autopilot's (a second
//! vehicle on the radio, a spoofer) must not capture the daemon: the autopilot is the flight
//! controller that streams. The same recording with and without the rogue HEARTBEAT, and
//! with the rogue repeating it every second, gives the same estimates.

use hil::recording::record_scenario;
use mavlink_core::{MavHeader, MavlinkVersion};
use std::path::PathBuf;
use whiskerd::dialect::{self as d, MavMessage};
use whiskerd::record::Record;
use whiskerd::replay::run_records;

fn rogue(t_us: u64, seq: u8) -> Record {
    let msg = MavMessage::HEARTBEAT(d::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: d::MavType::MAV_TYPE_QUADROTOR,
        autopilot: d::MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: d::MavModeFlag::empty(),
        system_status: d::MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    });
    let header = MavHeader {
        system_id: 42,
        component_id: 1,
        sequence: seq,
    };
    Record {
        timestamp_us: t_us,
        version: MavlinkVersion::V2,
        header,
        message: msg,
        frame: Vec::new(),
    }
}

#[test]
fn a_rogue_heartbeat_heard_first_does_not_capture_the_daemon() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let (loaded, records) =
        record_scenario(root.join("hil/scenarios/hover.toml"), None, Some(15.0)).unwrap();
    let clean = run_records(&loaded.config, &[], &records).unwrap();
    let t0 = records[0].timestamp_us;
    let mut first = vec![rogue(t0, 0)];
    first.extend(records.iter().cloned());
    let mut repeated = Vec::new();
    let mut next = t0;
    for r in &records {
        if r.timestamp_us >= next {
            repeated.push(rogue(r.timestamp_us, (next / 1_000_000) as u8));
            next += 1_000_000;
        }
        repeated.push(r.clone());
    }
    let ok = |run: &whiskerd::replay::ReplayRun| run.reports().iter().filter(|r| r.is_ok()).count();
    assert!(
        ok(&clean) > 60,
        "{} OK estimates without the rogue",
        ok(&clean)
    );
    for (name, recs) in [("first", &first), ("every second", &repeated)] {
        let run = run_records(&loaded.config, &[], recs).unwrap();
        assert_eq!(ok(&run), ok(&clean), "rogue HEARTBEAT {name}");
        assert!(
            run.reports() == clean.reports(),
            "rogue HEARTBEAT {name}: estimates differ"
        );
    }
}
