//! Training-side checks: BPTT against finite differences, learning a synthetic problem,
//! and the saved `f32` model against the `f64` training forward pass.

// Per-axis index loops read like the equations here.
#![allow(clippy::needless_range_loop)]

use super::net::{self, Dims, Params, SplitMix64, PARAM_NAMES};
use super::*;
use crate::lstm::dataset::LabelSource;

fn random_inputs(
    rng: &mut SplitMix64,
    n_in: usize,
    batch: usize,
    steps: usize,
) -> Vec<DMatrix<f64>> {
    (0..steps)
        .map(|_| DMatrix::from_fn(n_in, batch, |_, _| 2.0 * rng.uniform() - 1.0))
        .collect()
}

fn loss(p: &Params, xs: &[DMatrix<f64>], target: &DMatrix<f64>) -> f64 {
    net::mse(&net::forward(p, xs).0, target).0
}

/// Central differences (h = 1e-5) against the analytic gradient for the parameters
/// `which`; returns the worst relative error `|a − n| / max(|a|, |n|)` over entries with a
/// gradient above 1e-7 and the worst absolute error elsewhere.
fn grad_check(
    p: &Params,
    xs: &[DMatrix<f64>],
    target: &DMatrix<f64>,
    which: &[usize],
) -> (f64, f64) {
    let (y, cache) = net::forward(p, xs);
    let (_, dy) = net::mse(&y, target);
    let g = net::backward(p, &cache, &dy);
    let h = 1e-5;
    let (mut worst_rel, mut worst_abs) = (0.0f64, 0.0f64);
    for &k in which {
        let mut q = p.clone();
        let v = p.get(k);
        q.set(k, v + h);
        let lp = loss(&q, xs, target);
        q.set(k, v - h);
        let lm = loss(&q, xs, target);
        let num = (lp - lm) / (2.0 * h);
        let ana = g.get(k);
        let scale = ana.abs().max(num.abs());
        if scale > 1e-7 {
            worst_rel = worst_rel.max((ana - num).abs() / scale);
        } else {
            worst_abs = worst_abs.max((ana - num).abs());
        }
    }
    (worst_rel, worst_abs)
}

#[test]
fn bptt_matches_finite_differences_for_every_parameter() {
    // Small sizes so that every one of the 314 parameters is checked; 4 steps so that the
    // recurrence of both layers is exercised; targets away from the outputs.
    let d = Dims {
        input: 3,
        hidden: 4,
        output: 2,
    };
    let mut p = Params::init(d, 7);
    // Larger weights than the initialisation: saturating gates test the derivatives too.
    for m in &mut p.t {
        *m *= 2.5;
    }
    let mut rng = SplitMix64::new(3);
    let xs = random_inputs(&mut rng, 3, 5, 4);
    let target = DMatrix::from_fn(2, 5, |_, _| 2.0 * rng.uniform() - 1.0);
    let all: Vec<usize> = (0..p.len()).collect();
    assert_eq!(p.len(), 314);
    let (rel, abs) = grad_check(&p, &xs, &target, &all);
    assert!(rel < 1e-4, "worst relative gradient error {rel:e}");
    assert!(abs < 1e-9, "worst absolute error of tiny gradients {abs:e}");
    // Every tensor has a non-zero gradient (nothing silently disconnected).
    let (y, cache) = net::forward(&p, &xs);
    let g = net::backward(&p, &cache, &net::mse(&y, &target).1);
    for (name, t) in PARAM_NAMES.iter().zip(&g.t) {
        assert!(t.norm() > 1e-6, "{name} has a zero gradient");
    }
}

#[test]
fn bptt_matches_finite_differences_at_the_paper_size() {
    let p = Params::init(Dims::PAPER, 11);
    let mut rng = SplitMix64::new(5);
    let xs = random_inputs(&mut rng, INPUT_SIZE, 4, 5);
    let target = DMatrix::from_fn(3, 4, |_, _| 2.0 * rng.uniform() - 1.0);
    // Every 7th parameter (about 530 of 3 715), so every tensor is sampled.
    assert_eq!(p.len(), 64 * 20 + 64 * 16 * 3 + 64 * 4 + 3 * 16 + 3);
    let some: Vec<usize> = (0..p.len()).step_by(7).collect();
    let (rel, abs) = grad_check(&p, &xs, &target, &some);
    assert!(rel < 1e-4, "worst relative gradient error {rel:e}");
    assert!(abs < 1e-9, "worst absolute error of tiny gradients {abs:e}");
}

/// A synthetic flight: independent uniform inputs (different scales and offsets per
/// feature); the label depends nonlinearly on a few inputs of the last two samples (so the
/// recurrence must be used) and not at all on the others.
fn synthetic_flight(seed: u64, n: usize) -> FlightSamples {
    let mut rng = SplitMix64::new(seed);
    let x: Vec<SVector<f64, INPUT_SIZE>> = (0..n)
        .map(|_| SVector::from_fn(|k, _| 3.0 * (2.0 * rng.uniform() - 1.0) + k as f64))
        .collect();
    let y = (0..n)
        .map(|i| {
            let a = &x[i];
            let b = &x[i.saturating_sub(1)];
            Vector3::new(
                2.0 * (0.5 * (a[0] - a[1] + 1.0)).tanh() + 0.5 * (b[2] - 2.0),
                (a[3] - 3.0) * 0.4 - 0.3 * (b[4] - 4.0),
                1.0 + 0.8 * (0.3 * (a[5] - 5.0)).sin() * (a[6] - 6.0) / 3.0,
            )
        })
        .collect();
    FlightSamples {
        name: format!("synthetic-{seed}"),
        t_us: (0..n as u64).map(|i| i * 20_000).collect(),
        x,
        y,
        label: LabelSource::Truth,
        cycles: n,
        incomplete: 0,
        unlabelled: 0,
    }
}

#[test]
fn training_a_synthetic_problem_cuts_the_validation_loss_twentyfold() {
    let train_f = [synthetic_flight(1, 1200), synthetic_flight(2, 1200)];
    let val_f = [synthetic_flight(3, 400)];
    let opts = TrainOptions {
        epochs: 15,
        lr: 3e-3,
        seq_len: 5,
        batch_size: 32,
        seed: 4,
    };
    let mut epochs_seen = 0;
    let t = train(&train_f, &val_f, &opts, |p| {
        if let Progress::Epoch(_) = p {
            epochs_seen += 1;
        }
    })
    .unwrap();
    assert_eq!(epochs_seen, 15);
    assert_eq!(t.history.len(), 15);
    // Loss of the untrained network on the validation windows (normalised units).
    let norm = NormF64::from_flights(&train_f);
    let va = WindowSet::new(&val_f, &norm, 5);
    let (l0, _) = evaluate(&Params::init(Dims::PAPER, 4), &va, &norm);
    let best = t
        .history
        .iter()
        .filter_map(|s| s.val_loss)
        .fold(f64::INFINITY, f64::min);
    assert!(l0 > 0.5, "untrained loss {l0}");
    eprintln!("validation loss {l0} -> {best}");
    assert!(
        best < l0 / 20.0,
        "validation loss {l0} -> {best}: less than 20x better"
    );
    // The saved f32 model's residuals are the kept epoch's validation RMSE (up to f32).
    let kept = t.history[t.best_epoch - 1].val_rmse.unwrap();
    for k in 0..3 {
        assert!(
            (t.residual_rmse[k] - kept[k]).abs() < 1e-4,
            "{:?} vs {kept:?}",
            t.residual_rmse
        );
        assert!((t.model.sigma_v_air_b[k] - kept[k]).abs() < 1e-4);
    }
    let var: Vec<f64> = t.model.metadata[RESIDUAL_VAR_KEY]
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    for k in 0..3 {
        assert!((var[k].sqrt() - t.residual_rmse[k]).abs() < 1e-5);
    }
    // Same seed, same result.
    let again = train(&train_f, &val_f, &opts, |_| {}).unwrap();
    assert_eq!(again.model.weights, t.model.weights);
}

#[test]
fn saved_model_matches_the_training_forward_pass() {
    let p = Params::init(Dims::PAPER, 21);
    let flights = [synthetic_flight(9, 200)];
    let norm = NormF64::from_flights(&flights);
    let model = p
        .to_model(
            norm.to_model(),
            Vector3::new(0.3, 0.2, 0.4),
            5,
            BTreeMap::new(),
        )
        .unwrap();
    let path =
        std::env::temp_dir().join(format!("whiskerd-train-{}.safetensors", std::process::id()));
    model.save(&path).unwrap();
    let loaded = LstmModel::load(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(loaded.weights, model.weights);
    let set = WindowSet::new(&flights, &norm, 5);
    let idx: Vec<usize> = (0..set.len()).step_by(3).collect();
    let (xs, _) = set.batch(&idx);
    let (y, _) = net::forward(&p, &xs);
    let mut worst = 0.0f64;
    for (j, &w) in idx.iter().enumerate() {
        let (_, end) = set.windows[w];
        let v = loaded.predict(&flights[0].x[end - 4..=end]).unwrap();
        for k in 0..3 {
            let want = y[(k, j)] * norm.out_std[k] + norm.out_mean[k];
            worst = worst.max((v[k] - want).abs());
        }
    }
    assert!(idx.len() > 60);
    assert!(
        worst < 1e-5,
        "f32 inference differs from the f64 training pass by {worst:e}"
    );
}

#[test]
fn bad_options_are_errors() {
    let f = [synthetic_flight(1, 50)];
    for (o, want) in [
        (
            TrainOptions {
                epochs: 0,
                ..Default::default()
            },
            "epochs",
        ),
        (
            TrainOptions {
                lr: -1.0,
                ..Default::default()
            },
            "learning rate",
        ),
        (
            TrainOptions {
                seq_len: 0,
                ..Default::default()
            },
            "seq",
        ),
        (
            TrainOptions {
                batch_size: 0,
                ..Default::default()
            },
            "batch",
        ),
    ] {
        let e = train(&f, &[], &o, |_| {}).unwrap_err().to_string();
        assert!(e.contains(want), "{e}");
    }
    let short = [synthetic_flight(1, 3)];
    assert!(matches!(
        train(
            &short,
            &[],
            &TrainOptions {
                epochs: 1,
                ..Default::default()
            },
            |_| {}
        ),
        Err(TrainError::NoData { seq_len: 5 })
    ));
}

#[test]
fn the_noise_comes_from_the_metadata_variance_without_a_noise_tensor() {
    let flights = [synthetic_flight(5, 40)];
    let norm = NormF64::from_flights(&flights);
    let mut md = BTreeMap::new();
    md.insert(RESIDUAL_VAR_KEY.to_string(), "0.25,0.0625,1.0".to_string());
    let model = Params::init(Dims::PAPER, 1)
        .to_model(norm.to_model(), Vector3::new(9.0, 9.0, 9.0), 5, md)
        .unwrap();
    let mut file = model.to_tensor_file();
    // With the tensor, the tensor is the σ.
    assert_eq!(
        LstmModel::from_tensor_file(&file).unwrap().sigma_v_air_b,
        Vector3::new(9.0, 9.0, 9.0)
    );
    file.tensors.remove("noise.sigma_v_air_b");
    let m = LstmModel::from_bytes(&file.to_bytes()).unwrap();
    assert_eq!(m.sigma_v_air_b, Vector3::new(0.5, 0.25, 1.0));
    for bad in ["0.25,0.0625", "0.25,-1,1", "a,b,c", "0.25,NaN,1"] {
        file.metadata
            .insert(RESIDUAL_VAR_KEY.to_string(), bad.to_string());
        let e = LstmModel::from_tensor_file(&file).unwrap_err();
        assert!(
            matches!(&e, LstmError::Metadata { key, .. } if key == RESIDUAL_VAR_KEY),
            "{bad}: {e}"
        );
    }
    file.metadata.remove(RESIDUAL_VAR_KEY);
    assert!(matches!(
        LstmModel::from_tensor_file(&file),
        Err(LstmError::Missing { .. })
    ));
}
