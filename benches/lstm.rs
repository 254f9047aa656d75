//! Criterion benchmark of one 50 Hz LSTM step: push one feature sample into the live window
//! and evaluate the 5-sample window from a zero state (target ≤ 5 µs).
//!
//! `cargo bench --bench lstm`

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::SVector;
use std::hint::black_box;
use whiskerd::lstm::{LstmAirflow, LstmModel, LstmWeights, Normalisation, INPUT_SIZE};

fn model() -> LstmModel {
    // Deterministic non-trivial weights (the cost does not depend on the values).
    let mut k = 0u32;
    let mut next = move || {
        k = k.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (k >> 8) as f32 / (1u32 << 24) as f32 - 0.5
    };
    let weights = LstmWeights {
        w_ih0: nalgebra::SMatrix::from_fn(|_, _| next()),
        w_hh0: nalgebra::SMatrix::from_fn(|_, _| next()),
        b0: nalgebra::SVector::from_fn(|_, _| next()),
        w_ih1: nalgebra::SMatrix::from_fn(|_, _| next()),
        w_hh1: nalgebra::SMatrix::from_fn(|_, _| next()),
        b1: nalgebra::SVector::from_fn(|_, _| next()),
        fc_w: nalgebra::SMatrix::from_fn(|_, _| next()),
        fc_b: nalgebra::SVector::from_fn(|_, _| next()),
    };
    LstmModel {
        weights,
        norm: Normalisation::identity(),
        sigma_v_air_b: nalgebra::Vector3::new(0.3, 0.3, 0.3),
        seq_len: 5,
        metadata: Default::default(),
    }
}

fn bench(c: &mut Criterion) {
    let mut live = LstmAirflow::new(model());
    let xs: Vec<SVector<f64, INPUT_SIZE>> = (0..16)
        .map(|i| SVector::from_fn(|r, _| ((i * 7 + r) as f64 * 0.37).sin()))
        .collect();
    for x in &xs[..5] {
        live.push(x).unwrap();
    }
    let mut i = 0;
    c.bench_function("lstm_step_50hz_window5", |b| {
        b.iter(|| {
            i = (i + 1) % xs.len();
            black_box(live.push(black_box(&xs[i])).unwrap())
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
