//! Criterion benchmarks of the wind–force filter's hot path: one prediction (10 ms step),
//! each update type, and a full 50 Hz cycle (2 predictions + odometry + whiskers).
//!
//! `cargo bench --bench filter`

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use std::hint::black_box;
use whiskerd::config::Config;
use whiskerd::estimator::synthetic::{Event, Scenario, SyntheticRun};
use whiskerd::estimator::{
    AirflowMeasurement, ControlInput, Odometry, WhiskerAngles, WindForceFilter,
};

/// A converged filter and one sample of every input, from 3 s of synthetic hover in wind.
fn setup() -> (
    WindForceFilter,
    ControlInput,
    Odometry,
    WhiskerAngles,
    AirflowMeasurement,
) {
    let cfg =
        Config::from_toml_str(include_str!("../config/hexarotor.toml"), "hexarotor.toml").unwrap();
    let sc = Scenario {
        wind_w: Vector3::new(3.0, 1.0, 0.0),
        airflow: true,
        ..Scenario::default()
    };
    let mut gen = SyntheticRun::new(&cfg, sc, 5);
    let mut f = WindForceFilter::new(&cfg).unwrap();
    let mut last = (None, None, None, None);
    while gen.time_us() < 3_000_000 {
        for ev in gen.events().into_iter().flatten() {
            let _ = ev.apply_to(&mut f);
            match ev {
                Event::Control(_, u) => last.0 = Some(u),
                Event::Odometry(_, o) => last.1 = Some(o),
                Event::Whiskers(_, w) => last.2 = Some(w),
                Event::Airflow(_, a) => last.3 = Some(a),
            }
        }
        gen.advance();
    }
    (
        f,
        last.0.unwrap(),
        last.1.unwrap(),
        last.2.unwrap(),
        last.3.unwrap(),
    )
}

fn benches(c: &mut Criterion) {
    let (f0, u, odom, wh, air) = setup();
    let t0 = f0.time_us();

    c.bench_function("predict_10ms", |b| {
        b.iter_batched_ref(
            || f0.clone(),
            |f| f.predict_to(black_box(t0 + 10_000), black_box(&u)).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    c.bench_function("update_odometry", |b| {
        b.iter_batched_ref(
            || f0.clone(),
            |f| f.update_odometry(black_box(t0), black_box(&odom)).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    c.bench_function("update_whiskers_4", |b| {
        b.iter_batched_ref(
            || f0.clone(),
            |f| f.update_whiskers(black_box(t0), black_box(&wh)).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    c.bench_function("update_airflow", |b| {
        b.iter_batched_ref(
            || f0.clone(),
            |f| f.update_airflow(black_box(t0), black_box(&air)).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    c.bench_function("cycle_50hz", |b| {
        // 20 ms: predict 10 ms, predict 10 ms, odometry, whiskers.
        b.iter_batched_ref(
            || f0.clone(),
            |f| {
                f.predict_to(t0 + 10_000, black_box(&u)).unwrap();
                f.predict_to(t0 + 20_000, black_box(&u)).unwrap();
                f.update_odometry(t0 + 20_000, black_box(&odom)).unwrap();
                f.update_whiskers(t0 + 20_000, black_box(&wh)).unwrap();
            },
            criterion::BatchSize::SmallInput,
        )
    });
    c.bench_function("estimate", |b| b.iter(|| black_box(&f0).estimate()));
}

criterion_group! {
    name = filter;
    config = Criterion::default()
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = benches
}
criterion_main!(filter);
