//! `whiskerd sysid` on recordings (issue 6, "System identification"; issue 7 items 1–2): a
//! fast-mode `.tlog` of the simulated drag-identification flight (hover, then heaving circles
//! at 1–5 m/s, no wind) goes through the same command the CLI runs. The simulator's truth
//! is set to differ from the shipped config (μ1 +30 %, μ2 −29 %, rotor drag +20 %, thrust
//! −10 %, whisker coefficients +15 %) so that nothing passes by staying at the config.

use hil::recording::{record_flight, RecordingOptions};
use hil::scenario::Scenario;
use hil::sim::Sim;
use std::path::{Path, PathBuf};
use whiskerd::config::Config;
use whiskerd::record::{TlogWriter, WriterOptions};
use whiskerd::sysid::command::{run, SysidKind, SysidOptions, SysidOutcome};

const MU1: f64 = 0.26;
const MU2: f64 = 0.05;
const K_RD: f64 = 0.012;
const SCALE: f64 = 0.9;
const C_FACTOR: f64 = 1.15;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// The shipped heave scenario with the truth tables replaced.
fn scenario(root: &Path) -> Scenario {
    let text = std::fs::read_to_string(root.join("hil/scenarios/drag_id_heave.toml")).unwrap();
    let head = &text[..text.find("[truth]").unwrap()];
    let tail = &text[text.find("[sensors]").unwrap()..];
    let mut truth = format!(
        "[truth]\nthrust_scale = {SCALE}\nmu1 = {MU1}\nmu2 = {MU2}\nrotor_drag = {K_RD}\nmotor_time_constant = 0.02\n\n[whiskers]\n"
    );
    for w in &hil::truth::TruthVehicle::hexa_guarded().unwrap().whiskers {
        truth += &format!(
            "[[whiskers.sensors]]\nid = {}\ncoeff = {}\n",
            w.id,
            w.coeff * C_FACTOR
        );
    }
    let text = format!("{head}{tail}{truth}");
    Scenario::from_toml_str(&text, root.join("hil/scenarios/drag_id_heave.toml")).unwrap()
}

/// Flies `sc` (until `t_end`, or to its end) into `name` in a fresh temporary directory
/// `whiskerd-{tag}-{pid}`: the simulator (for its truth), the directory and the recording.
fn record(tag: &str, name: &str, sc: &Scenario, t_end: Option<f64>) -> (Sim, PathBuf, PathBuf) {
    let mut sim = Sim::new(sc, &hil::truth::TruthVehicle::hexa_guarded().unwrap(), None).unwrap();
    let dir = std::env::temp_dir().join(format!("whiskerd-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tlog = dir.join(name);
    let w = TlogWriter::create(
        &tlog,
        WriterOptions {
            overwrite: true,
            ..WriterOptions::default()
        },
    )
    .unwrap();
    record_flight(&mut sim, w, RecordingOptions::for_scenario(sc), t_end).unwrap();
    (sim, dir, tlog)
}

#[test]
fn sysid_commands_recover_the_simulated_truth_from_a_recording() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let cfg_path = root.join("config/hexarotor.toml");
    let cfg = Config::load(&cfg_path).unwrap();
    assert!(rel(cfg.drag.mu1, MU1) > 0.2 && rel(cfg.drag.mu2, MU2) > 0.2);
    let sc = scenario(&root);
    let (sim, dir, tlog) = record("sysid-rec", "drag_id_heave.tlog", &sc, None);
    let files = [tlog.clone()];

    // Thrust scale from the hover and the heave.
    let (out, text) = run(
        SysidKind::Thrust,
        &cfg,
        &cfg_path,
        &[],
        &files,
        &SysidOptions::default(),
    )
    .unwrap();
    eprintln!("{text}");
    let SysidOutcome::Thrust(th) = out else {
        panic!("wrong outcome")
    };
    assert!(
        rel(th.scale(), SCALE) < 0.02,
        "thrust scale {} vs {SCALE}",
        th.scale()
    );
    assert!(text.contains("on-ground reading"), "{text}");

    // Drag: μ1, μ2 within 5 % (the target), k within 15 %, the rotor-drag model
    // preferred, no warnings; the identified values written into a config copy.
    let written = dir.join("identified.toml");
    let (out, text) = run(
        SysidKind::Drag,
        &cfg,
        &cfg_path,
        &[],
        &files,
        &SysidOptions {
            write_config: Some(written.clone()),
            ..Default::default()
        },
    )
    .unwrap();
    eprintln!("{text}");
    let SysidOutcome::Drag(d) = out else {
        panic!("wrong outcome")
    };
    assert!(
        d.quadratic == whiskerd::config::QuadraticDrag::Isotropic && d.prefers_rotor_drag(),
        "the truth has rotor drag"
    );
    let r = d.isotropic.with_rotor.as_ref().unwrap();
    assert!(rel(r.beta[0], MU1) < 0.05, "mu1 {} vs {MU1}", r.beta[0]);
    assert!(rel(r.beta[1], MU2) < 0.05, "mu2 {} vs {MU2}", r.beta[1]);
    assert!(rel(r.beta[2], K_RD) < 0.15, "k {} vs {K_RD}", r.beta[2]);
    assert!(d.warnings.is_empty(), "{:?}", d.warnings);
    let id = Config::load(&written).unwrap();
    assert!((id.drag.mu1 - r.beta[0]).abs() < 1e-6);
    assert!((id.drag.mu2 - r.beta[1]).abs() < 1e-6);
    assert!((id.drag.rotor_drag_coeff - r.beta[2]).abs() < 1e-6);

    // Whiskers: c_i of the fit with the propeller-wash term within 5 % of the simulator's
    // effective coefficient, and the quadratic law (n ≈ 2). The paper's model (no wash)
    // absorbs the wash of the guard-mounted sensors into c_i (measured: +4 to +8 %): it is
    // printed, and checked to lie above the wash fit on the guards, as the physics says.
    let (out, text) = run(
        SysidKind::Whiskers,
        &cfg,
        &cfg_path,
        &[],
        &files,
        &SysidOptions {
            write_config: Some(written.clone()),
            ..Default::default()
        },
    )
    .unwrap();
    eprintln!("{text}");
    let SysidOutcome::Whiskers(w, scale) = out else {
        panic!("wrong outcome")
    };
    assert!(rel(scale, SCALE) < 0.02);
    let arr = sim.whisker_array().unwrap();
    for (k, s) in w.sensors.iter().enumerate() {
        let c_true = arr.sensors()[k].coeff;
        eprintln!(
            "sensor {}: c {:.5} (paper model {:.5}), truth {c_true:.5}",
            s.id, s.coeff, s.coeff_paper
        );
        assert!(
            rel(s.coeff, c_true) < 0.05,
            "sensor {}: c {} vs {c_true}",
            s.id,
            s.coeff
        );
        assert!(rel(s.coeff, s.coeff_config) > 0.08, "moved off the config");
        assert!(s.coeff_paper > s.coeff, "wash adds deflection");
        assert!(
            (s.exponent - 2.0).abs() < 0.2,
            "sensor {}: n {}",
            s.id,
            s.exponent
        );
        // The truth's wash is k_w Σ_j w_j √(T_j / (2ρA)) along z_B: with every rotor at
        // 1 N it is the filter's κ_i (κ_i √T for equal thrusts T).
        let kappa_true = arr.prop_wash_b(k, &vec![1.0; cfg.rotors.len()]).z;
        eprintln!(
            "sensor {}: wash κ {:.4} ± {:.4} from {} hover samples (observable: {}; joint fit {:.4}), truth {kappa_true:.4}",
            s.id, s.wash, s.wash_ci95, s.n_hover, s.wash_observable, s.wash_joint
        );
        // The guard whiskers (rods across the rotor axis): κ_i from the 8 s hover within
        // 7 % of the truth's (the joint fit over the circles read 33–40 % high on
        // drag_id_circles, see `sysid::whiskers`). A hover sees κ_i² c_i, so c_i's error
        // comes back halved and reversed in κ_i: measured 17:05 UTC with the shipped
        // large-deflection model c_i +2.7 … +3.7 % and κ_i −4.7 … −5.8 % (3 % with the
        // small-angle model).
        if k > 0 {
            assert!(
                s.wash_observable && s.n_hover >= whiskerd::sysid::whiskers::MIN_HOVER_SAMPLES,
                "sensor {}: hover κ not fitted ({} samples)",
                s.id,
                s.n_hover
            );
            assert!(
                rel(s.wash, kappa_true) < 0.07,
                "sensor {}: κ {} vs truth {kappa_true}",
                s.id,
                s.wash
            );
        }
    }
    // The written config holds what the filter's model needs: (c_i, κ_i) where the wash is
    // observable, the configured model's c_i (large deflection) and κ_i = 0 elsewhere.
    let id = Config::load(&written).unwrap();
    for (s, wc) in w.sensors.iter().zip(&id.whiskers) {
        let (c, k) = if s.wash_observable {
            (s.coeff, s.wash)
        } else {
            (s.coeff_no_wash, 0.0)
        };
        assert!((wc.coeff - c).abs() < 1e-6 && (wc.wash_coeff - k).abs() < 1e-6);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sysid_reports_unusable_input_clearly() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let cfg_path = root.join("config/hexarotor.toml");
    let cfg = Config::load(&cfg_path).unwrap();
    let dir = std::env::temp_dir().join(format!("whiskerd-sysid-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A missing file names the file.
    let missing = dir.join("nope.tlog");
    let e = run(
        SysidKind::Drag,
        &cfg,
        &cfg_path,
        &[],
        std::slice::from_ref(&missing),
        &SysidOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("nope.tlog"), "{e}");
    // A recording of garbage holds no flight: too few samples, not a panic.
    let junk = dir.join("junk.tlog");
    std::fs::write(&junk, vec![0x55u8; 4096]).unwrap();
    let e = run(
        SysidKind::Drag,
        &cfg,
        &cfg_path,
        &[],
        std::slice::from_ref(&junk),
        &SysidOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("usable samples"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `sysid whiskers` identifies the rods' mass loading λ_i (`whiskers[i].mass_coeff`, issue 7)
/// from a recording of manoeuvring flight without wind: 60 s of the simulated LSTM training
/// joystick flight (`hil/scenarios/lstm_train_joystick.toml`, up to 5 m/s, accelerations up
/// to 5 m/s²). The truth is the simulator's rod, λ = m₁/k times the magnet's read-out gain,
/// computed from its parameters. The shipped config has λ_i = 0 here (the paper's massless
/// rod), so nothing passes by staying at the config.
///
/// The loading is a few mrad against tens of mrad of drag-model error at speed (the rods'
/// large deflection, the fins' anisotropy, the wash's shape), which correlates with the
/// specific force: the fit weighs the slow samples (`mass_rel_error`) and reads low
/// (measured here: pooled over the guard rods 0.79e-3 ± 0.15e-3 against the truth's
/// 0.90e-3, 12 % low; the rear guards 0.81e-3 and 0.82e-3; on the whole 190 s flight
/// 0.80e-3). Tolerances: the pooled λ (the rods are one build) within 25 % of the truth and
/// observable (95 % half-width below half of it); every configured λ positive (the top rod,
/// along the thrust axis, gets the pooled one), and the
/// written config holds `WhiskerResult::mass_coeff` for each sensor.
#[test]
fn sysid_whiskers_identifies_the_rods_mass_loading() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let cfg_path = root.join("config/hexarotor.toml");
    let mut cfg = Config::load(&cfg_path).unwrap();
    for w in &mut cfg.whiskers {
        w.mass_coeff = 0.0;
    }
    let loaded =
        hil::scenario::Scenario::load(root.join("hil/scenarios/lstm_train_joystick.toml")).unwrap();
    let (sim, dir, tlog) = record("sysid-mass", "joystick.tlog", &loaded.scenario, Some(60.0));
    let written = dir.join("identified.toml");
    let cfg_file = dir.join("config.toml");
    let text = std::fs::read_to_string(&cfg_path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with("mass_coeff"))
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(&cfg_file, text).unwrap();
    let (out, text) = run(
        SysidKind::Whiskers,
        &cfg,
        &cfg_file,
        &[],
        std::slice::from_ref(&tlog),
        &SysidOptions {
            write_config: Some(written.clone()),
            ..Default::default()
        },
    )
    .unwrap();
    eprintln!("{text}");
    let SysidOutcome::Whiskers(w, _) = out else {
        panic!("wrong outcome")
    };
    let arr = sim.whisker_array().unwrap();
    let truth: Vec<f64> = arr
        .sensors()
        .iter()
        .map(|t| t.mech.mass_moment / t.mech.stiffness * t.magnet.first_order_gain())
        .collect();
    eprintln!("truth λ {truth:?}");
    let (pooled, pooled_ci) = w.mass_pooled.unwrap();
    assert!(
        rel(pooled, truth[1]) < 0.25 && pooled_ci < 0.5 * pooled,
        "pooled λ {pooled} ± {pooled_ci} vs {}",
        truth[1]
    );
    let id = Config::load(&written).unwrap();
    for (k, wc) in id.whiskers.iter().enumerate() {
        let l = w.mass_coeff(k, w.sensors[k].wash_observable).unwrap();
        assert!(l > 0.0, "sensor {k}: λ {l}");
        assert!(
            (wc.mass_coeff - l).abs() < 1e-6,
            "sensor {k}: {} vs {l}",
            wc.mass_coeff
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
