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
        assert!(l.config_file.ends_with("config/hexarotor.toml"));
        assert_eq!(l.scenario.truth.thrust_scale, 0.9, "{}", f.display());
        let mut sim = Sim::new(&l.scenario, &l.truth, None).unwrap();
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
    let sim = Sim::new(&l.scenario, &l.truth, None).unwrap();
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
    let sim = Sim::new(&l.scenario, &l.truth, None).unwrap();
    let mid = Vector3::new(0.0, 0.0, -1.5);
    let v = sim.wind_field().velocity_w(&mid, 10.0);
    assert!((v.norm() - 3.6).abs() < 0.1, "{v:?}");
    // Perpendicular to the line, and gone 2 m along it.
    let dir = Vector3::new(10.0, 8.0, 0.0).normalize();
    assert!(v.normalize().dot(&dir).abs() < 0.01);
    assert!(sim.wind_field().velocity_w(&(mid + dir * 2.0), 10.0).norm() < 0.2);
}

/// Flies `scenario_text` (a scenario in `dir`) for 12 s: the truth and the whisker fields
/// at every whisker sample, as text (bit-exact floats through `{:?}`).
fn fly_truth(dir: &Path, scenario_text: &str) -> Vec<String> {
    let file = dir.join("s.toml");
    std::fs::write(&file, scenario_text).unwrap();
    let l = Scenario::load(&file).unwrap();
    let mut sim = Sim::new(&l.scenario, &l.truth, None).unwrap();
    let mut out = Vec::new();
    while sim.time() < 12.0 {
        let s = sim.step();
        if s.whiskers_due {
            out.push(format!("{:?} {:?}", s.truth, sim.whisker_readings()));
        }
    }
    out
}

#[test]
fn the_estimators_config_never_moves_the_truth() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::temp_dir().join(format!("hil-truth-apart-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let shipped = std::fs::read_to_string(root.join("config/hexarotor.toml")).unwrap();
    // Every airframe and whisker value the truth could be tempted to read, changed.
    let wrong = shipped
        .replace("mass = 1.31", "mass = 1.9")
        .replace("mu1 = 0.20", "mu1 = 0.45")
        .replace("thrust_max = 5.5", "thrust_max = 7.5")
        .replace("coeff = 0.020", "coeff = 0.031")
        .replace("coeff = 0.016", "coeff = 0.025");
    assert_ne!(wrong, shipped);
    std::fs::write(dir.join("wrong.toml"), &wrong).unwrap();
    let hover = std::fs::read_to_string(root.join("hil/scenarios/hover.toml")).unwrap();
    let truth_file = root
        .join("hil/vehicles/hexa_guarded.toml")
        .canonicalize()
        .unwrap();
    let with_config = |config: &Path| {
        hover
            .replace(
                "\"hil/vehicles/hexa_guarded.toml\"",
                &format!("{:?}", truth_file.display().to_string()),
            )
            .replace(
                "\"config/hexarotor.toml\"",
                &format!("{:?}", config.display().to_string()),
            )
    };
    let a = fly_truth(
        &dir,
        &with_config(&root.join("config/hexarotor.toml").canonicalize().unwrap()),
    );
    let b = fly_truth(&dir, &with_config(&dir.join("wrong.toml")));
    assert_eq!(a.len(), 600, "12 s of whisker samples at 50 Hz");
    assert!(
        a == b,
        "a wrong estimator config changed the simulated truth"
    );

    // The truth vehicle does move it: its whiskers' c_i scale the rods' deflection.
    let vehicle = std::fs::read_to_string(&truth_file)
        .unwrap()
        .replace("coeff = 0.016", "coeff = 0.020");
    std::fs::write(dir.join("stiffer.toml"), vehicle).unwrap();
    let c = fly_truth(
        &dir,
        &with_config(&root.join("config/hexarotor.toml").canonicalize().unwrap()).replace(
            &format!("{:?}", truth_file.display().to_string()),
            &format!("{:?}", dir.join("stiffer.toml").display().to_string()),
        ),
    );
    assert!(
        a != c,
        "the truth vehicle's c_i did not reach the simulated rods"
    );
    std::fs::remove_dir_all(&dir).ok();
}
