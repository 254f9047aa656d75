//! The estimate's lifecycle on a simulated flight from the ground (`hil/scenarios/hover.toml`:
//! motors off on the ground, take-off, hover, landing): on the ground the support force is
//! not drag, so no estimate there is flagged valid and no contact is raised for it; every
//! estimate flagged valid has the wind right.

use hil::recording::record_scenario;
use std::path::PathBuf;
use whiskerd::pipeline::{health, Output};
use whiskerd::replay::run_records;

#[test]
fn on_the_ground_nothing_is_flagged_valid_and_the_ground_is_no_contact() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let (loaded, records) =
        record_scenario(root.join("hil/scenarios/hover.toml"), None, None).unwrap();
    let run = run_records(&loaded.config, &[], &records).unwrap();
    let reports = run.reports();
    let truth_wind = |t: u64| {
        let k = run.truth.partition_point(|s| s.t_us < t);
        run.truth[k.min(run.truth.len() - 1)].v_wind_w
    };
    // The ground phases from the odometry: below 5 cm and still.
    let on_ground =
        |r: &whiskerd::pipeline::Report| r.estimate.p_w.z > -0.05 && r.estimate.v_w.norm() < 0.05;
    let take_off = reports
        .iter()
        .find(|r| r.estimate.p_w.z < -0.5)
        .expect("the vehicle takes off")
        .t_us;
    let before: Vec<_> = reports
        .iter()
        .filter(|r| r.t_us < take_off && on_ground(r))
        .collect();
    assert!(
        before.len() >= 10,
        "{} estimates on the ground before take-off",
        before.len()
    );
    for r in &before {
        assert!(
            !r.is_ok(),
            "valid on the ground: {}",
            health::describe(r.health)
        );
        assert!(
            r.health & health::ON_GROUND != 0,
            "{}",
            health::describe(r.health)
        );
    }
    // No contact on the ground (its support force), at boot or at take-off.
    let contacts: Vec<u64> = run
        .outputs
        .iter()
        .filter_map(|o| match o {
            Output::Contact {
                t_us, active: true, ..
            } => Some(*t_us),
            _ => None,
        })
        .collect();
    assert!(
        contacts.iter().all(|t| *t > take_off + 5_000_000),
        "contact raised around the take-off: {contacts:?} (take-off {take_off})"
    );
    // Every estimate flagged valid has the wind within 1 m/s (still air).
    let mut valid = 0;
    let mut worst: f64 = 0.0;
    for r in reports.iter().filter(|r| r.is_ok()) {
        let e = (r.estimate.v_wind_w.mean - truth_wind(r.t_us)).norm();
        worst = worst.max(e);
        valid += 1;
    }
    eprintln!("{valid} valid estimates, worst wind error {worst:.3} m/s");
    assert!(valid > 150);
    assert!(
        worst < 1.0,
        "a valid estimate with the wind {worst} m/s off"
    );
    // In the hover (3 s after take-off to the end of the hover): valid, the thrust scale
    // near the simulated airframe's 0.9.
    let hover: Vec<_> = reports
        .iter()
        .filter(|r| r.t_us > take_off + 5_000_000 && r.estimate.p_w.z < -1.0)
        .collect();
    assert!(hover.len() > 100);
    assert!(hover.iter().all(|r| r.is_ok()));
    let s = hover.last().unwrap().estimate.thrust_scale.0;
    assert!((s - 0.9).abs() < 0.05, "thrust scale {s}");
}
