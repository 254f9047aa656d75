//! The shipped scenario files: all parse and validate, name their vehicle, and set up the
//! paper's flights with the numbers they claim.

use hil::scenario::{Scenario, ScenarioError};
use hil::sim::Sim;
use nalgebra::Vector3;
use std::path::{Path, PathBuf};

fn scenario_files() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

fn load(name: &str) -> hil::scenario::LoadedScenario {
    Scenario::load(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenarios")
            .join(name),
    )
    .unwrap()
}

/// The scenario with its jets' turbulence switched off: the mean field.
fn mean_field(mut l: hil::scenario::LoadedScenario) -> hil::scenario::LoadedScenario {
    for w in &mut l.scenario.wind {
        if let hil::wind::WindSource::Blower(b) = w {
            assert!(
                b.turbulence_intensity > 0.0,
                "the shipped jets are turbulent"
            );
            b.turbulence_intensity = 0.0;
        }
    }
    l
}

#[test]
fn every_scenario_parses_validates_and_starts() {
    let files = scenario_files();
    let names: Vec<String> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for want in [
        "drag_id_circles.toml",
        "four_phase.toml",
        "gust_line.toml",
        "hover.toml",
        "joystick_test.toml",
        "lstm_train_circles.toml",
        "lstm_train_joystick.toml",
    ] {
        assert!(names.iter().any(|n| n == want), "missing scenario {want}");
    }
    for f in &files {
        let l = Scenario::load(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert!(l.vehicle_file.ends_with("config/hexarotor.toml"));
        assert_eq!(l.scenario.truth.thrust_scale, 0.9, "{}", f.display());
        let mut sim = Sim::new(&l.scenario, &l.vehicle, None).unwrap();
        // A second of flight is enough to show the set-up is consistent.
        sim.run_until(1.5, |_| {});
        assert!(sim.truth().p_w.iter().all(|x| x.is_finite()));
    }
}

#[test]
fn a_typo_in_a_shipped_scenario_names_the_key() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/four_phase.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let bad = text.replacen("exit_speed = 40.2", "exit_sped = 40.2", 1);
    match Scenario::from_toml_str(&bad, &path) {
        Err(e @ ScenarioError::Parse { .. }) => {
            let m = e.to_string();
            assert!(
                m.contains("exit_sped") && m.contains("four_phase.toml"),
                "{m}"
            );
        }
        other => panic!("{other:?}"),
    }
    let bad = text.replacen("magnitude = 4.0", "magnitude = \"4 N\"", 1);
    assert!(matches!(
        Scenario::from_toml_str(&bad, &path),
        Err(ScenarioError::Parse { .. })
    ));
    let bad = text.replacen("nozzle_diameter = 0.03", "nozzle_diameter = 0.0", 1);
    match Scenario::from_toml_str(&bad, &path) {
        Err(ScenarioError::Invalid { key, .. }) => assert_eq!(key, "wind[0].nozzle_diameter"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn four_phase_has_the_papers_wind_and_pull() {
    let l = mean_field(load("four_phase.toml"));
    let sim = Sim::new(&l.scenario, &l.vehicle, None).unwrap();
    let w = sim.wind_field();
    let at = Vector3::new(0.0, 0.0, -1.5);
    assert!(w.velocity_w(&at, 10.0).norm() < 1e-9, "phase 1 is calm");
    let v = w.velocity_w(&at, 30.0);
    assert!((v.norm() - 3.6).abs() < 0.05, "phase 2 wind {v:?}");
    assert!(v.x > 3.5 && v.y.abs() < 0.05 && v.z.abs() < 1e-9);
    assert!(w.velocity_w(&at, 65.0).norm() < 1e-3, "phase 4 blowers off");
    let touch = hil::touch::TouchField::new(&l.scenario.touch);
    assert_eq!(touch.force_w(39.0).norm(), 0.0);
    assert!((touch.force_w(45.0).norm() - 2.0).abs() < 1e-9);
    assert!((touch.force_w(55.0).norm() - 4.0).abs() < 1e-9);
    assert!((touch.force_w(70.0).norm() - 4.0).abs() < 1e-9);
    assert_eq!(touch.force_w(81.0).norm(), 0.0);
}

#[test]
fn gust_line_blower_hits_the_middle_of_the_line() {
    let l = mean_field(load("gust_line.toml"));
    let sim = Sim::new(&l.scenario, &l.vehicle, None).unwrap();
    let mid = Vector3::new(0.0, 0.0, -1.5);
    let v = sim.wind_field().velocity_w(&mid, 10.0);
    assert!((v.norm() - 3.6).abs() < 0.1, "{v:?}");
    // Perpendicular to the line, and gone 2 m along it.
    let dir = Vector3::new(10.0, 8.0, 0.0).normalize();
    assert!(v.normalize().dot(&dir).abs() < 0.01);
    assert!(sim.wind_field().velocity_w(&(mid + dir * 2.0), 10.0).norm() < 0.2);
}
