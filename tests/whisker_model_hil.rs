//! The whisker measurement-model terms beyond the paper (`filter.whisker_model`, issue 7) on
//! 30 s of the joystick test flight (`hil/scenarios/joystick_test.toml`, aggressive flight up
//! to 5.5 m/s, no wind; `hil::recording::record_to_records`): the simulator's rods are
//! deflected up to ~0.45 rad and the guard whiskers see the airflow along their rods, so
//! the large-deflection equilibrium must cut the relative-airflow error in the body x/y
//! axes against the same filter with the paper's small-angle `eq:whisker_measurement`.

use hil::recording::{record_to_records, RecordingOptions};
use hil::scenario::Scenario;
use hil::sim::Sim;
use std::path::PathBuf;
use whiskerd::config::WhiskerModelConfig;
use whiskerd::replay::ablation::{phase_errors, variant_config, AblationOptions};
use whiskerd::replay::run_records;

#[test]
fn large_deflection_cuts_the_joystick_airflow_error() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let loaded = Scenario::load(root.join("hil/scenarios/joystick_test.toml")).unwrap();
    let mut sim = Sim::new(&loaded.scenario, &loaded.vehicle, None).unwrap();
    let records = record_to_records(
        &mut sim,
        RecordingOptions::for_scenario(&loaded.scenario),
        Some(30.0),
    )
    .unwrap();
    let o = AblationOptions::default();
    // No calibration file: the pipeline zeroes the whiskers on the ground before take-off
    // (`daemon.ground_zero_s`, the paper's calibration).
    let offsets: Vec<[f64; 2]> = Vec::new();
    assert!(loaded.vehicle.filter.whisker_model.large_deflection);
    // The shipped filter (all-on), the same without the whisker-model terms, and the paper.
    let all = variant_config(&loaded.vehicle, "all-on").unwrap();
    let mut small_angle = all.clone();
    small_angle.filter.whisker_model = WhiskerModelConfig::default();
    let paper = variant_config(&loaded.vehicle, "paper").unwrap();
    let mut rmse = Vec::new();
    for (name, cfg) in [
        ("all-on", &all),
        ("small-angle", &small_angle),
        ("paper", &paper),
    ] {
        let run = run_records(cfg, &offsets, &records).unwrap();
        let e = phase_errors(&run, &o);
        eprintln!(
            "{name}: airflow RMSE {:?} over {}",
            e.airflow.axes(),
            e.airflow.n
        );
        assert!(e.airflow.n > 200, "{name}: {}", e.airflow.n);
        rmse.push(e.airflow.axes());
    }
    let (all, small, paper) = (rmse[0], rmse[1], rmse[2]);
    // Measured on these 30 s: x/y 0.055/0.063 m/s (small angle 0.093/0.093, paper
    // 0.100/0.094): ratios 0.59/0.68.
    for k in 0..2 {
        assert!(
            all[k] < 0.8 * small[k] && all[k] < 0.8 * paper[k],
            "axis {k}: all-on {all:?}, small-angle {small:?}, paper {paper:?}"
        );
        assert!(all[k] < 0.08, "axis {k}: all-on {all:?}");
    }
    // And the vertical axis no worse than without the term.
    assert!(all[2] <= small[2] + 0.01, "z: {all:?} vs {small:?}");
}
