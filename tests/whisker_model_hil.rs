//! The whisker measurement-model terms beyond the paper (`filter.whisker_model`, issue 7) on
//! 30 s of the joystick test flight (`hil/scenarios/joystick_test.toml`, aggressive flight up
//! to 5.5 m/s, no wind; `hil::recording::record_to_records`): the simulator's rods are
//! deflected up to ~0.45 rad and the guard whiskers see the airflow along their rods, so
//! the whisker-model terms (large-deflection equilibrium, the Earth's field off the chip
//! readings, the airflow at the fins) must cut the relative-airflow error in the body x/y
//! axes against the same filter with the paper's `eq:whisker_measurement` (the large
//! deflection is off in the shipped configuration, see `config/hexarotor.toml`).

use hil::recording::record_scenario;
use std::path::PathBuf;
use whiskerd::config::WhiskerModelConfig;
use whiskerd::replay::ablation::{phase_errors, variant_config, AblationOptions};
use whiskerd::replay::run_records;

#[test]
fn whisker_model_terms_cut_the_joystick_airflow_error() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let (loaded, records) = record_scenario(
        root.join("hil/scenarios/joystick_test.toml"),
        None,
        Some(30.0),
    )
    .unwrap();
    let o = AblationOptions::default();
    // No calibration file: the pipeline zeroes the whiskers on the ground before take-off
    // (`daemon.ground_zero_s`, the paper's calibration).
    let offsets: Vec<[f64; 2]> = Vec::new();
    // The shipped filter (all-on: the airflow at the fins; the large deflection and the
    // Earth's field off, see `config/hexarotor.toml`), the same with every whisker-model term
    // on, without any, and the paper.
    let shipped = variant_config(&loaded.vehicle, "all-on").unwrap();
    assert!(shipped.whiskers.iter().all(|w| w.rod_length > 0.0));
    let mut all = shipped.clone();
    all.filter.whisker_model.large_deflection = true;
    all.filter.whisker_model.earth_field_ned_ut = Some([19.6, -4.9, 47.6]);
    let mut earth = shipped.clone();
    earth.filter.whisker_model.earth_field_ned_ut = Some([19.6, -4.9, 47.6]);
    let mut none = shipped.clone();
    none.filter.whisker_model = WhiskerModelConfig::default();
    for w in &mut none.whiskers {
        w.rod_length = 0.0;
    }
    let paper = variant_config(&loaded.vehicle, "paper").unwrap();
    let mut rmse = Vec::new();
    for (name, cfg) in [
        ("all terms", &all),
        ("shipped", &shipped),
        ("no whisker model", &none),
        ("paper", &paper),
        ("shipped + Earth's field", &earth),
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
    let (all, shipped, none, paper, earth) = (rmse[0], rmse[1], rmse[2], rmse[3], rmse[4]);
    // Measured on these 30 s: all terms x/y 0.048/0.048 m/s, shipped ≈ without the terms
    // 0.091/0.093, with the Earth's field 0.089/0.073, paper 0.100/0.094.
    for k in 0..2 {
        assert!(
            all[k] < 0.7 * none[k] && all[k] < 0.7 * paper[k],
            "axis {k}: all terms {all:?}, none {none:?}, paper {paper:?}"
        );
        assert!(all[k] < 0.065, "axis {k}: all terms {all:?}");
        assert!(
            shipped[k] <= none[k] + 0.005,
            "axis {k}: {shipped:?} vs {none:?}"
        );
    }
    // The Earth's field term: the lateral axis (the rods' tilt against the Earth's field).
    assert!(earth[1] < none[1] - 0.01, "y: {earth:?} vs {none:?}");
    // And the vertical axis no worse than without the terms.
    assert!(all[2] <= none[2] + 0.01, "z: {all:?} vs {none:?}");
}

/// The Earth's-field term against the simulator's chips: at rest in still air (no wash) at
/// several attitudes, the daemon's θ of a reading with the Earth's field subtracted
/// (`earth_field_chip_ut`, then `eq:from_b_to_theta`) equals the θ of the same (aligned) chip
/// without any Earth field, to 2e-5 rad; left in, the field moves θ by up to ~5e-3 rad.
#[test]
fn earth_field_term_removes_the_earth_field_from_simulated_chip_readings() {
    use hil::whisker::{WhiskerArray, WhiskerInputs, WhiskerTruthParams};
    use nalgebra::{UnitQuaternion, Vector3};
    use whiskerd::model::{earth_field_chip_ut, field_to_angles};
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let cfg = whiskerd::config::Config::load(root.join("config/hexarotor.toml")).unwrap();
    let earth = WhiskerTruthParams::default().earth_field_ned_ut;
    let quiet = WhiskerTruthParams {
        noise_ut: 0.0,
        corruption_probability: 0.0,
        // A misaligned chip turns the Earth's field by its misalignment (1 % of the term,
        // not modelled); aligned here to check the frame and sign exactly.
        chip_misalignment_sigma_rad: 0.0,
        earth_field_ned_ut: earth,
        ..WhiskerTruthParams::default()
    };
    let no_earth = WhiskerTruthParams {
        earth_field_ned_ut: [0.0; 3],
        ..quiet.clone()
    };
    let thrust = vec![0.0; cfg.rotors.len()];
    let wind = vec![Vector3::zeros(); cfg.whiskers.len()];
    let mut worst_left_in = 0.0f64;
    for (roll, pitch, yaw) in [(0.0, 0.0, 0.0), (0.35, -0.25, 0.5), (-0.3, 0.4, 2.5)] {
        let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
        let inputs = WhiskerInputs {
            q_wb: q,
            v_w: Vector3::zeros(),
            omega_b: Vector3::zeros(),
            omega_dot_b: Vector3::zeros(),
            a_w: Vector3::zeros(),
            gravity_w: Vector3::new(0.0, 0.0, 9.80665),
            rotor_thrust: &thrust,
            wind_at_sensor_w: &wind,
        };
        let mut with = WhiskerArray::new(&cfg, &quiet, 3).unwrap();
        let mut without = WhiskerArray::new(&cfg, &no_earth, 3).unwrap();
        let a = with.settle(&inputs).unwrap().to_vec();
        let b = without.settle(&inputs).unwrap().to_vec();
        for (k, w) in cfg.whiskers.iter().enumerate() {
            let r_bs = *w
                .rotation
                .to_rotation()
                .unwrap()
                .to_rotation_matrix()
                .matrix();
            let e_c = earth_field_chip_ut(&q, &r_bs, &Vector3::from(earth));
            let th_corr = field_to_angles(&(a[k].b_chip_clean_ut - e_c), w.magnet).unwrap();
            let th_raw = field_to_angles(&a[k].b_chip_clean_ut, w.magnet).unwrap();
            let th_ref = field_to_angles(&b[k].b_chip_clean_ut, w.magnet).unwrap();
            assert!(
                (th_corr - th_ref).norm() < 2e-5,
                "sensor {k} at {roll}/{pitch}/{yaw}: corrected {th_corr} vs {th_ref}"
            );
            worst_left_in = worst_left_in.max((th_raw - th_ref).norm());
        }
    }
    assert!(
        worst_left_in > 3e-3,
        "the Earth's field moves θ by {worst_left_in}"
    );
}
