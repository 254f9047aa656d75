//! The LSTM path end to end on simulated recordings (hil fast mode): the dataset builder's
//! samples, features and labels against the simulator's truth, a few epochs of training,
//! and the trained model selected by the config switch (`[daemon] airflow = "lstm"`) in
//! the replay — the same pipeline construction as the live daemon — and Table I.

use hil::recording::record_scenario;
use std::path::{Path, PathBuf};
use whiskerd::config::{Config, Spin};
use whiskerd::dialect::MavMessage;
use whiskerd::lstm::dataset::{build_flight, LabelSource};
use whiskerd::pipeline::AirflowSource;
use whiskerd::record::Record;
use whiskerd::replay::{rmse, run_records, table1};
use whiskerd::train::{train, Progress, TrainOptions};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `seconds` of the joystick test scenario flown with `seed` (fast-mode recording).
fn fly(seed: u64, seconds: f64) -> (Config, Vec<Record>) {
    let (loaded, records) = record_scenario(
        root().join("hil/scenarios/joystick_test.toml"),
        Some(seed),
        Some(seconds),
    )
    .unwrap();
    (loaded.config, records)
}

#[test]
fn dataset_features_and_labels_follow_the_flight() {
    let (cfg, records) = fly(41, 24.0);
    let f = build_flight(&cfg, &[], &records, "joystick-41").unwrap();
    assert_eq!(f.label, LabelSource::Truth);
    // 50 Hz whisker cycles for 24 s; every one complete once the streams run.
    assert!(f.cycles >= 1180, "{} cycles", f.cycles);
    assert!(f.incomplete <= 5, "{} incomplete", f.incomplete);
    assert!(f.len() >= 1170, "{} samples", f.len());
    let dt: Vec<u64> = f.t_us.windows(2).map(|w| w[1] - w[0]).collect();
    let on_grid = dt.iter().filter(|d| d.abs_diff(20_000) <= 1_000).count();
    assert!(
        on_grid as f64 >= 0.99 * dt.len() as f64,
        "{on_grid} of {}",
        dt.len()
    );
    assert!(f.windows(5).len() >= f.len() - 10);
    // Throttles carry the spin sign: CW positive, CCW negative, magnitude ≤ 1.
    let sp = |i: usize| match cfg.rotors[i].spin {
        Spin::Cw => 1.0,
        Spin::Ccw => -1.0,
    };
    let airborne: Vec<usize> = (0..f.len()).filter(|&i| f.x[i][14].abs() > 0.2).collect();
    assert!(airborne.len() > 800, "{} airborne samples", airborne.len());
    for &i in &airborne {
        for r in 0..6 {
            let u = f.x[i][14 + r];
            assert!(
                u * sp(r) > 0.0 && u.abs() <= 1.0,
                "rotor {r} sample {i}: {u}"
            );
        }
    }
    // IMU specific force FRD: about −g along z on average in flight.
    let az: f64 = airborne.iter().map(|&i| f.x[i][13]).sum::<f64>() / airborne.len() as f64;
    assert!((az + 9.81).abs() < 1.0, "mean a_z {az}");
    // The flight moves: labels reach several m/s.
    let vmax = f.y.iter().map(|v| v.norm()).fold(0.0, f64::max);
    assert!(vmax > 2.5, "max |v_air_b| {vmax}");
    // Without truth the label is −v_b from odometry: indoors (no wind) it equals the
    // truth's v_air_b up to odometry noise and interpolation.
    let no_truth: Vec<Record> = records
        .iter()
        .filter(|r| !matches!(r.message, MavMessage::WHISKER_SIM_TRUTH(_)))
        .cloned()
        .collect();
    let g = build_flight(&cfg, &[], &no_truth, "joystick-41-odometry").unwrap();
    assert_eq!(g.label, LabelSource::Odometry);
    let mut se = [0.0; 3];
    let mut n = 0;
    for (i, t) in g.t_us.iter().enumerate() {
        if let Ok(j) = f.t_us.binary_search(t) {
            assert_eq!(g.x[i], f.x[j], "features do not depend on the label source");
            let e = g.y[i] - f.y[j];
            for k in 0..3 {
                se[k] += e[k] * e[k];
            }
            n += 1;
        }
    }
    assert!(n > 1100);
    let r = se.map(|s| (s / n as f64).sqrt());
    assert!(
        r.iter().all(|x| *x < 0.15),
        "odometry vs truth label RMSE {r:?}"
    );
}

fn config_with_lstm(model: &Path) -> Config {
    let base = std::fs::read_to_string(root().join("config/hexarotor.toml")).unwrap();
    let text = format!(
        "{base}\n[daemon]\nairflow = \"lstm\"\nlstm_model = \"{}\"\n",
        model.display()
    );
    Config::from_toml_str(&text, root().join("config/t.toml")).unwrap()
}

#[test]
fn a_few_epochs_train_and_the_config_switch_fuses_the_model() {
    let (cfg, rec_train) = fly(43, 30.0);
    let (_, rec_val) = fly(44, 16.0);
    let tr = build_flight(&cfg, &[], &rec_train, "train").unwrap();
    let va = build_flight(&cfg, &[], &rec_val, "val").unwrap();
    let opts = TrainOptions {
        epochs: 3,
        lr: 2e-3,
        ..TrainOptions::default()
    };
    let mut lines = 0;
    let t = train(&[tr], &[va], &opts, |p| {
        if matches!(p, Progress::Epoch(_)) {
            lines += 1;
        }
    })
    .unwrap();
    assert_eq!(lines, 3);
    let v: Vec<f64> = t.history.iter().map(|s| s.val_loss.unwrap()).collect();
    assert!(v[2] < 0.7 * v[0], "validation loss {v:?}");
    let rm = t.residual_rmse;
    assert!(rm.iter().all(|r| *r < 1.5), "validation RMSE {rm:?}");
    let path = std::env::temp_dir().join(format!(
        "whiskerd-lstm-training-{}.safetensors",
        std::process::id()
    ));
    t.model.save(&path).unwrap();
    let lstm_cfg = config_with_lstm(&path);
    // The replay builds its pipeline as the daemon does: the LSTM is fused.
    let run = run_records(&lstm_cfg, &[], &rec_val).unwrap();
    let reps = run.reports();
    let from_lstm = reps
        .iter()
        .filter(|r| r.airflow_source == AirflowSource::Lstm)
        .count();
    assert!(
        from_lstm as f64 > 0.9 * reps.len() as f64,
        "{from_lstm} of {} estimates from the LSTM",
        reps.len()
    );
    let (e, n) = rmse(&run, 0, u64::MAX).unwrap();
    assert!(n > 100);
    assert!(
        e[0].iter().all(|x| x.is_finite() && *x < 2.0),
        "v_air_b RMSE {:?}",
        e[0]
    );
    // Table I from the same pieces.
    let t1 = table1(&cfg, &[], &rec_val, &path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(t1.lstm.0, e[0]);
    assert!(t1.network.1 > 700);
    assert!(
        t1.ukf.0.iter().all(|x| x.is_finite() && *x < 2.0),
        "{:?}",
        t1.ukf
    );
}

#[test]
fn the_config_switch_is_validated() {
    let base = std::fs::read_to_string(root().join("config/hexarotor.toml")).unwrap();
    let err = |daemon: &str| {
        Config::from_toml_str(&format!("{base}\n[daemon]\n{daemon}\n"), "t.toml")
            .unwrap_err()
            .to_string()
    };
    let e = err("airflow = \"lstm\"");
    assert!(e.contains("daemon.lstm_model"), "{e}");
    let e = err("airflow = \"lstm\"\nlstm_model = \"/nonexistent/model.safetensors\"");
    assert!(
        e.contains("daemon.lstm_model") && e.contains("/nonexistent"),
        "{e}"
    );
    let e = err("airflow = \"lsmt\"");
    assert!(e.contains("whisker_model") && e.contains("lstm"), "{e}");
    // A file that is not a model.
    let bad = std::env::temp_dir().join(format!("whiskerd-notamodel-{}.bin", std::process::id()));
    std::fs::write(&bad, b"not a model").unwrap();
    let e = err(&format!(
        "airflow = \"lstm\"\nlstm_model = \"{}\"",
        bad.display()
    ));
    let _ = std::fs::remove_file(&bad);
    assert!(e.contains("malformed safetensors"), "{e}");
    // A relative model path is relative to the configuration file.
    let dir = std::env::temp_dir().join(format!("whiskerd-cfgdir-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = whiskerd::train::net::Params::init(whiskerd::train::net::Dims::PAPER, 3);
    let model = p
        .to_model(
            whiskerd::lstm::Normalisation::identity(),
            nalgebra::Vector3::repeat(0.3),
            5,
            Default::default(),
        )
        .unwrap();
    model.save(dir.join("m.safetensors")).unwrap();
    std::fs::write(
        dir.join("v.toml"),
        format!("{base}\n[daemon]\nairflow = \"lstm\"\nlstm_model = \"m.safetensors\"\n"),
    )
    .unwrap();
    let c = Config::load(dir.join("v.toml")).unwrap();
    assert_eq!(c.daemon.lstm_model, Some(dir.join("m.safetensors")));
    let _ = std::fs::remove_dir_all(&dir);
    // The default is the whisker model and needs no file.
    let c = Config::from_toml_str(&base, "t.toml").unwrap();
    assert_eq!(
        c.daemon.airflow,
        whiskerd::config::AirflowChoice::WhiskerModel
    );
}
