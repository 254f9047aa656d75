//! Criterion benchmarks of the estimator pipeline at nominal input rates: 200 Hz IMU,
//! 100 Hz odometry, 50 Hz whiskers (four sensors), 50 Hz motor outputs, 10 Hz outputs.
//!
//! - `pipeline/one_second_of_flight`: CPU time to process one second of inputs (reorder
//!   window, PWM → wrench, b → θ, filter, outputs) on a converged pipeline.
//! - `pipeline/replay_10s`: a whole 10 s flight from a fresh pipeline (× real time =
//!   10 s / median).
//! - The whisker-sample → estimate latency on the arrival timeline (p50/p99) is printed
//!   once (it depends on the reorder window and output rate, not on the CPU).
//!
//! `cargo bench --bench pipeline`

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use std::hint::black_box;
use whiskerd::config::Config;
use whiskerd::estimator::synthetic::Scenario;
use whiskerd::pipeline::synthetic::{fly, quantile, whisker_latencies, Encoder};
use whiskerd::pipeline::{ImuSample, Input, InputKind, Pipeline};

/// 10 s of synthetic hover in wind at nominal rates (motors thinned to 50 Hz, 200 Hz IMU
/// added).
fn inputs(cfg: &Config) -> Vec<Input> {
    let enc = Encoder::new(cfg, &[]);
    let sc = Scenario {
        wind_w: Vector3::new(3.0, 1.0, 0.0),
        ..Scenario::default()
    };
    let f = fly(cfg, sc, 5, 10.0, &enc);
    let t0 = f.inputs[0].t_us;
    let mut out: Vec<Input> = f
        .inputs
        .into_iter()
        .filter(|i| !matches!(i.kind, InputKind::Motors(_)) || (i.t_us - t0).is_multiple_of(20_000))
        .collect();
    for k in 0..2000u64 {
        out.push(Input {
            t_us: t0 + 2_500 + k * 5_000,
            kind: InputKind::Imu(ImuSample {
                accel_b: Vector3::new(0.0, 0.0, -9.81),
                gyro_b: Vector3::zeros(),
            }),
        });
    }
    out.sort_by_key(|i| i.t_us);
    out
}

fn bench(c: &mut Criterion) {
    let cfg =
        Config::from_toml_str(include_str!("../config/hexarotor.toml"), "hexarotor.toml").unwrap();
    let all = inputs(&cfg);
    let t0 = all[0].t_us;
    let split = |a: u64, b: u64| -> Vec<Input> {
        all.iter()
            .filter(|i| i.t_us >= t0 + a && i.t_us < t0 + b)
            .copied()
            .collect()
    };
    let warm = split(0, 5_000_000);
    let second = split(5_000_000, 6_000_000);
    let mut base = Pipeline::new(&cfg, &[]).unwrap();
    for i in &warm {
        base.push(i.t_us + 2_000, *i);
    }
    base.drain_outputs().for_each(drop);
    println!("inputs per second of flight: {}", second.len());

    let lat = whisker_latencies(&cfg, &all, 2_000);
    println!(
        "whisker sample -> estimate latency (20 ms window, 10 Hz outputs, 2 ms transport): p50 {:.1} ms, p99 {:.1} ms",
        quantile(&lat, 0.5) as f64 * 1e-3,
        quantile(&lat, 0.99) as f64 * 1e-3
    );
    let fast = Config::from_toml_str(
        &format!(
            "{}\n[daemon]\noutput_rate_hz = 50\nreorder_window_ms = 5\n",
            include_str!("../config/hexarotor.toml")
        ),
        "fast.toml",
    )
    .unwrap();
    let lat = whisker_latencies(&fast, &all, 2_000);
    println!(
        "whisker sample -> estimate latency (5 ms window, 50 Hz outputs, 2 ms transport): p50 {:.1} ms, p99 {:.1} ms",
        quantile(&lat, 0.5) as f64 * 1e-3,
        quantile(&lat, 0.99) as f64 * 1e-3
    );

    let mut g = c.benchmark_group("pipeline");
    g.bench_function("one_second_of_flight", |b| {
        b.iter_batched_ref(
            || base.clone(),
            |p| {
                for i in &second {
                    p.push(i.t_us + 2_000, *i);
                }
                black_box(p.drain_outputs().count())
            },
            criterion::BatchSize::SmallInput,
        )
    });
    g.sample_size(10);
    g.bench_function("replay_10s", |b| {
        b.iter(|| {
            let mut p = Pipeline::new(&cfg, &[]).unwrap();
            let mut n = 0;
            for i in &all {
                p.push(i.t_us + 2_000, *i);
                n += p.drain_outputs().count();
            }
            p.flush();
            black_box(n + p.drain_outputs().count())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
