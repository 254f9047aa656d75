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
use whiskerd::replay::ablation::{
    phase_errors, variant_config, without_whisker_model, AblationOptions,
};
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
    // The shipped filter (all-on, see `config/hexarotor.toml`), the same with every
    // whisker-model term on whatever the config says, without any (the ablation's own
    // switch), the paper, and the airflow at the fins with the Earth's field alone.
    let shipped = variant_config(&loaded.config, "all-on").unwrap();
    assert!(shipped.whiskers.iter().all(|w| w.rod_length > 0.0));
    let mut all = shipped.clone();
    all.filter.whisker_model.large_deflection = true;
    all.filter.whisker_model.earth_field_ned_ut = Some([19.6, -4.9, 47.6]);
    let mut none = shipped.clone();
    without_whisker_model(&mut none);
    let mut earth = none.clone();
    for (w, s) in earth.whiskers.iter_mut().zip(&shipped.whiskers) {
        w.rod_length = s.rod_length;
    }
    earth.filter.whisker_model.earth_field_ned_ut = Some([19.6, -4.9, 47.6]);
    let paper = variant_config(&loaded.config, "paper").unwrap();
    let mut rmse = Vec::new();
    for (name, cfg) in [
        ("all terms", &all),
        ("shipped", &shipped),
        ("no whisker model", &none),
        ("paper", &paper),
        ("fins + Earth's field", &earth),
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
    // Measured on these 30 s (18:10 UTC): all terms = shipped x/y 0.040/0.042 m/s, without
    // the terms 0.091/0.091, the fins with the Earth's field 0.089/0.073, paper 0.100/0.094.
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
    // The Earth's field term alone: the lateral axis (the rods' tilt against the Earth's
    // field).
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
    let truth = hil::truth::TruthVehicle::hexa_guarded().unwrap();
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
        let mut with = WhiskerArray::new(&truth, &quiet, 3).unwrap();
        let mut without = WhiskerArray::new(&truth, &no_earth, 3).unwrap();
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

/// The rods' mass-loading term against the simulator's rods (`whiskers[i].mass_coeff`,
/// `whiskerd::model::mass_loading`): at rest in still air (no wash, no Earth field, aligned
/// quiet chips) under several specific forces (tilted, accelerating, yaw acceleration), the
/// change of the daemon's θ from the level rest reading equals the model's
/// `λ_i J (f_s − f_s,rest)` with λ_i = m₁/k of the truth's rod (times the magnet's read-out
/// gain, 1 here) within 4 % of the change plus 2e-5 rad (the truth's tilted rod is not in
/// the small-angle term); the change itself is up to ~4 mrad. Under an angular acceleration
/// the truth's rod also lags by its own rotational inertia, `−(I/k) α_s,xy`, which the model
/// leaves out: with it the 4 % hold, without it the model is within 25 % (it is ~20 % at the
/// guard whiskers' 0.36 m lever).
#[test]
fn mass_term_predicts_the_simulated_rods_mass_loading() {
    use hil::whisker::{WhiskerArray, WhiskerInputs, WhiskerTruthParams};
    use nalgebra::{UnitQuaternion, Vector3};
    use whiskerd::model::{field_to_angles, mass_loading_deflection, specific_force_at_b};
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let cfg = whiskerd::config::Config::load(root.join("config/hexarotor.toml")).unwrap();
    let truth = hil::truth::TruthVehicle::hexa_guarded().unwrap();
    let quiet = WhiskerTruthParams {
        noise_ut: 0.0,
        corruption_probability: 0.0,
        chip_misalignment_sigma_rad: 0.0,
        earth_field_ned_ut: [0.0; 3],
        prop_wash_gain: 0.0,
        ..WhiskerTruthParams::default()
    };
    let g = 9.80665;
    let thrust = vec![0.0; cfg.rotors.len()];
    let wind = vec![Vector3::zeros(); cfg.whiskers.len()];
    let reading = |q: UnitQuaternion<f64>, a_w: Vector3<f64>, alpha_b: Vector3<f64>| {
        let inputs = WhiskerInputs {
            q_wb: q,
            v_w: Vector3::zeros(),
            omega_b: Vector3::zeros(),
            omega_dot_b: alpha_b,
            a_w,
            gravity_w: Vector3::new(0.0, 0.0, g),
            rotor_thrust: &thrust,
            wind_at_sensor_w: &wind,
        };
        let mut arr = WhiskerArray::new(&truth, &quiet, 3).unwrap();
        let out = arr.settle(&inputs).unwrap().to_vec();
        let lambda: Vec<(f64, f64)> = arr
            .sensors()
            .iter()
            .map(|s| {
                let gain = s.magnet.first_order_gain();
                (
                    s.mech.mass_moment / s.mech.stiffness * gain,
                    s.mech.inertia / s.mech.stiffness * gain,
                )
            })
            .collect();
        let theta: Vec<_> = cfg
            .whiskers
            .iter()
            .zip(&out)
            .map(|(w, o)| field_to_angles(&o.b_chip_clean_ut, w.magnet).unwrap())
            .collect();
        (theta, lambda)
    };
    let r_bs = |k: usize| {
        *cfg.whiskers[k]
            .rotation
            .to_rotation()
            .unwrap()
            .to_rotation_matrix()
            .matrix()
    };
    let pivot_f_s = |k: usize, f_b: Vector3<f64>, alpha_b: Vector3<f64>| {
        let r = cfg.whiskers[k].position_b.into();
        r_bs(k).tr_mul(&specific_force_at_b(&f_b, &Vector3::zeros(), &alpha_b, &r))
    };
    let (rest, lambda) = reading(
        UnitQuaternion::identity(),
        Vector3::zeros(),
        Vector3::zeros(),
    );
    // λ = m₁/k: fins 4e-5 kg at 0.08 m, rod 6e-5 kg to 0.08 m, magnet 8e-5 kg 1.5 mm below,
    // k = I (2π 20 Hz)²: 8.99e-4 rad/(m/s²).
    assert!(
        lambda.iter().all(|l| (l.0 - 8.99e-4).abs() < 1e-5),
        "{lambda:?}"
    );
    let f_rest = Vector3::new(0.0, 0.0, -g);
    let mut worst_change = 0.0f64;
    for (q, a_w, alpha_b) in [
        (
            UnitQuaternion::from_euler_angles(0.3, 0.0, 0.0),
            Vector3::zeros(),
            Vector3::zeros(),
        ),
        (
            UnitQuaternion::from_euler_angles(0.0, -0.25, 0.7),
            Vector3::new(2.0, -1.0, -3.0),
            Vector3::zeros(),
        ),
        (
            UnitQuaternion::identity(),
            Vector3::zeros(),
            Vector3::new(0.0, 0.0, 6.0),
        ),
    ] {
        let (th, _) = reading(q, a_w, alpha_b);
        let f_b = q.inverse_transform_vector(&(a_w - Vector3::new(0.0, 0.0, g)));
        for k in 0..cfg.whiskers.len() {
            let change = th[k] - rest[k];
            let model = mass_loading_deflection(
                &(pivot_f_s(k, f_b, alpha_b) - pivot_f_s(k, f_rest, Vector3::zeros())),
                lambda[k].0,
            );
            let alpha_s = r_bs(k).tr_mul(&alpha_b);
            let inertia = -alpha_s.xy() * lambda[k].1;
            let case = format!("sensor {k} at {q:?}, a {a_w:?}, α {alpha_b:?}");
            assert!(
                (change - model - inertia).norm() < 0.04 * change.norm() + 2e-5,
                "{case}: truth {change:?} vs model {model:?} + inertia {inertia:?}"
            );
            assert!(
                (change - model).norm() < 0.25 * change.norm() + 2e-5,
                "{case}: truth {change:?} vs model {model:?}"
            );
            worst_change = worst_change.max(change.norm());
        }
    }
    assert!(worst_change > 3e-3, "{worst_change}");
}

/// The rods' mass-loading term on a recorded flight: the four-phase scenario's string pull
/// (`hil/scenarios/four_phase.toml`: 0 → 4 N towards the east and 20° down) without the
/// blowers, ramped from 8 s to 18 s and held to 32 s. The vehicle rolls ~17° into the pull;
/// the pull's specific force (3 m/s² in the body's y–z plane) loads the rods, which the
/// massless rod of `eq:whisker_measurement` reads as airflow. The shipped filter (the mass
/// term and the Earth's field on) against the same without the mass term (the Earth's field
/// alone), without either, and with the simulator's own λ: the lateral airflow error must
/// drop with the term on (by 70 %, identified or the truth's λ), and the x/y airflow error
/// must beat that without either term (whose errors partly cancel), the touch error no
/// worse.
#[test]
fn mass_term_cuts_the_airflow_error_under_a_pull() {
    use hil::recording::{record_to_records, RecordingOptions};
    use hil::scenario::Scenario;
    use hil::sim::Sim;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let file = root.join("hil/scenarios/four_phase.toml");
    let text = std::fs::read_to_string(&file)
        .unwrap()
        .replace("on = [[20.0, 60.0]]", "on = [[100.0, 101.0]]")
        .replace("start = 40.0", "start = 8.0")
        .replace("release = 80.0", "release = 60.0");
    let sc = Scenario::from_toml_str(&text, &file).unwrap();
    let shipped_cfg = whiskerd::config::Config::load(root.join("config/hexarotor.toml")).unwrap();
    assert!(shipped_cfg.whiskers.iter().all(|w| w.mass_coeff > 0.0));
    let mut sim = Sim::new(
        &sc,
        &hil::truth::TruthVehicle::hexa_guarded().unwrap(),
        None,
    )
    .unwrap();
    let records =
        record_to_records(&mut sim, RecordingOptions::for_scenario(&sc), Some(32.0)).unwrap();
    let o = AblationOptions::default();
    let shipped = variant_config(&shipped_cfg, "all-on").unwrap();
    assert!(shipped.filter.whisker_model.earth_field_ned_ut.is_some());
    let mut no_mass = shipped.clone();
    for w in &mut no_mass.whiskers {
        w.mass_coeff = 0.0;
    }
    let mut neither = no_mass.clone();
    neither.filter.whisker_model.earth_field_ned_ut = None;
    // The simulator's own λ = m₁/k (the identified, shipped values read ~45 % low).
    let mut truth = shipped.clone();
    for (w, t) in truth
        .whiskers
        .iter_mut()
        .zip(sim.whisker_array().unwrap().sensors())
    {
        w.mass_coeff = t.mech.mass_moment / t.mech.stiffness * t.magnet.first_order_gain();
    }
    let mut out = Vec::new();
    for (name, cfg) in [
        ("shipped", &shipped),
        ("no mass term", &no_mass),
        ("neither", &neither),
        ("truth's λ", &truth),
    ] {
        let run = run_records(cfg, &[], &records).unwrap();
        let e = phase_errors(&run, &o);
        let pull = e.touch[3];
        eprintln!(
            "{name}: airflow RMSE {:?} over {}, pull touch error {:?} over {}",
            e.airflow.axes(),
            e.airflow.n,
            pull.axes(),
            pull.n
        );
        assert!(e.airflow.n > 250 && pull.n > 180, "{name}: {e:?}");
        out.push((e.airflow.axes(), pull.axes()));
    }
    let ((air, touch), (air_nm, touch_nm)) = (out[0], out[1]);
    let ((air_0, _), (air_t, touch_t)) = (out[2], out[3]);
    // Measured: airflow x/y 0.021/0.029 m/s shipped, 0.018/0.184 without the mass term (the
    // Earth's field alone), 0.065/0.016 without either (the uncorrected Earth field happens to
    // offset the mass loading in y, not in x), 0.018/0.016 with the truth's λ; pull touch east
    // 0.182 / 0.164 / 0.187 / 0.186 N (the filter's lag behind the 0.4 N/s ramp dominates it).
    assert!(air[1] < 0.3 * air_nm[1], "y: {air:?} vs {air_nm:?}");
    assert!(air[0] <= air_nm[0] + 0.01, "x: {air:?} vs {air_nm:?}");
    assert!(
        air_t[1] < 0.3 * air_nm[1],
        "y: truth's λ {air_t:?} vs {air_nm:?}"
    );
    let xy = |a: [f64; 3]| a[0].hypot(a[1]);
    for (name, a) in [("shipped", air), ("truth's λ", air_t)] {
        assert!(
            xy(a) < 0.85 * xy(air_0),
            "x/y: {name} {a:?} vs neither {air_0:?}"
        );
    }
    for t in [touch, touch_t] {
        assert!(
            t[1] <= touch_nm[1] + 0.03 && t.iter().all(|x| *x <= 0.4),
            "touch: {t:?} vs {touch_nm:?}"
        );
    }
}
