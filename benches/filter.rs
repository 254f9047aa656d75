//! Criterion benchmarks of the wind–force filter's hot path, at the default configuration
//! (`config/hexarotor.toml`): one prediction (10 ms and 20 ms), each update type, and the
//! **full 50 Hz cycle** of issue 2's speed target (≤ 20 µs median):
//! `full_50hz_cycle/predict_20ms+odometry+whiskers_4` = one 20 ms prediction, one odometry
//! update and one update with the 4 whiskers at the same time stamp. Variants with a body
//! airflow update and with the prediction split into two 10 ms steps (the daemon predicts at
//! every actuator message) are reported next to it, and the cycle and the whisker update with
//! the paper's small-angle whisker model (`…/small_angle`) and without the wind's fall-off
//! state (`…/uniform_wind`).
//!
//! `cargo bench --bench filter`
//!
//! Instruction counts (repeatable on a loaded machine, unlike wall time): with
//! `WHISKERD_BENCH_ICOUNT=N` in the environment the binary skips criterion and runs each
//! operation N times through a non-inlined `op_*` function, for
//! `valgrind --tool=callgrind` (inclusive cost of each `op_*` divided by N);
//! `WHISKERD_BENCH_OP=op_cycle` runs that one only (CPU time with `perf stat -e task-clock`,
//! minus a run with N = 0 for the set-up). `WHISKERD_BENCH_VARIANT=small_angle` or
//! `uniform_wind` counts the variants of the same names instead of the shipped configuration.

use criterion::{BatchSize, Criterion};
use nalgebra::Vector3;
use std::hint::black_box;
use whiskerd::config::Config;
use whiskerd::estimator::synthetic::{Event, Scenario, SyntheticRun};
use whiskerd::estimator::{
    AirflowMeasurement, ControlInput, Odometry, UpdateOutcome, WhiskerAngles, WindForceFilter,
};

/// A converged filter and one sample of every input, from 3 s of synthetic hover in wind.
struct Setup {
    f0: WindForceFilter,
    u: ControlInput,
    odom: Odometry,
    wh: WhiskerAngles,
    air: AirflowMeasurement,
}

fn setup() -> Setup {
    setup_with(|_| {})
}

/// [`setup`] with the shipped configuration changed by `edit` first.
fn setup_with(edit: impl FnOnce(&mut Config)) -> Setup {
    let mut cfg =
        Config::from_toml_str(include_str!("../config/hexarotor.toml"), "hexarotor.toml").unwrap();
    edit(&mut cfg);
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
    let s = Setup {
        f0: f,
        u: last.0.unwrap(),
        odom: last.1.unwrap(),
        wh: last.2.unwrap(),
        air: last.3.unwrap(),
    };
    // The cycle must do the full work: every update fused, none gated or skipped.
    let mut f = s.f0.clone();
    cycle_with_airflow(&mut f, &s);
    assert_eq!(
        f.counters().odometry.accepted,
        s.f0.counters().odometry.accepted + 1
    );
    assert_eq!(
        f.counters().whiskers.accepted,
        s.f0.counters().whiskers.accepted + 1
    );
    assert_eq!(
        f.counters().airflow.accepted,
        s.f0.counters().airflow.accepted + 1
    );
    s
}

fn fused(r: UpdateOutcome) -> UpdateOutcome {
    debug_assert!(matches!(r, UpdateOutcome::Fused { .. }), "{r:?}");
    r
}

/// The full 50 Hz cycle: predict 20 ms, odometry, 4 whiskers at the same time stamp.
#[inline(always)]
fn cycle(f: &mut WindForceFilter, s: &Setup) {
    let t = s.f0.time_us() + 20_000;
    f.predict_to(black_box(t), black_box(&s.u)).unwrap();
    fused(f.update_odometry(t, black_box(&s.odom)).unwrap());
    fused(f.update_whiskers(t, black_box(&s.wh)).unwrap());
}

/// The full cycle plus a body-airflow update at the same time stamp.
#[inline(always)]
fn cycle_with_airflow(f: &mut WindForceFilter, s: &Setup) {
    cycle(f, s);
    let t = s.f0.time_us() + 20_000;
    fused(f.update_airflow(t, black_box(&s.air)).unwrap());
}

/// The full cycle with the prediction split in two 10 ms steps.
#[inline(always)]
fn cycle_2x10ms(f: &mut WindForceFilter, s: &Setup) {
    let t0 = s.f0.time_us();
    f.predict_to(black_box(t0 + 10_000), black_box(&s.u))
        .unwrap();
    f.predict_to(black_box(t0 + 20_000), black_box(&s.u))
        .unwrap();
    fused(f.update_odometry(t0 + 20_000, black_box(&s.odom)).unwrap());
    fused(f.update_whiskers(t0 + 20_000, black_box(&s.wh)).unwrap());
}

#[inline(always)]
fn predict(f: &mut WindForceFilter, s: &Setup, dt_us: u64) {
    f.predict_to(black_box(s.f0.time_us() + dt_us), black_box(&s.u))
        .unwrap();
}

#[inline(always)]
fn odometry(f: &mut WindForceFilter, s: &Setup) {
    fused(
        f.update_odometry(s.f0.time_us(), black_box(&s.odom))
            .unwrap(),
    );
}

#[inline(always)]
fn whiskers(f: &mut WindForceFilter, s: &Setup) {
    fused(f.update_whiskers(s.f0.time_us(), black_box(&s.wh)).unwrap());
}

#[inline(always)]
fn airflow(f: &mut WindForceFilter, s: &Setup) {
    fused(f.update_airflow(s.f0.time_us(), black_box(&s.air)).unwrap());
}

/// Each operation starts from a fresh copy of the converged filter (copy not measured).
fn bench(c: &mut Criterion, name: &str, s: &Setup, op: impl Fn(&mut WindForceFilter, &Setup)) {
    c.bench_function(name, |b| {
        b.iter_batched_ref(|| s.f0.clone(), |f| op(f, s), BatchSize::SmallInput)
    });
}

fn benches(c: &mut Criterion) {
    let s = setup();
    bench(
        c,
        "full_50hz_cycle/predict_20ms+odometry+whiskers_4",
        &s,
        cycle,
    );
    bench(
        c,
        "full_50hz_cycle/predict_20ms+odometry+whiskers_4+airflow",
        &s,
        cycle_with_airflow,
    );
    bench(
        c,
        "full_50hz_cycle/predict_2x10ms+odometry+whiskers_4",
        &s,
        cycle_2x10ms,
    );
    bench(c, "predict_10ms", &s, |f, s| predict(f, s, 10_000));
    bench(c, "predict_20ms", &s, |f, s| predict(f, s, 20_000));
    bench(c, "update_odometry", &s, odometry);
    bench(c, "update_whiskers_4", &s, whiskers);
    bench(c, "update_airflow", &s, airflow);
    c.bench_function("estimate", |b| b.iter(|| black_box(&s.f0).estimate()));
    // What two options of the shipped configuration cost: the small-angle whisker model of
    // the paper instead of the large-deflection one, and a uniform wind (no fall-off state).
    for (name, _) in VARIANTS {
        let v = setup_variant(Some(name));
        bench(
            c,
            &format!("full_50hz_cycle/predict_20ms+odometry+whiskers_4/{name}"),
            &v,
            cycle,
        );
        bench(c, &format!("update_whiskers_4/{name}"), &v, whiskers);
    }
}

/// An edit of the shipped configuration.
type Edit = fn(&mut Config);

/// The benchmarked variants of the shipped configuration, by name.
const VARIANTS: [(&str, Edit); 2] = [
    ("small_angle", |cfg| {
        cfg.filter.whisker_model.large_deflection = false
    }),
    ("uniform_wind", |cfg| {
        cfg.filter.wind_falloff.estimate = false
    }),
];

/// [`setup`] for a named variant ([`VARIANTS`]; `None` or an unknown name: the shipped
/// configuration).
fn setup_variant(name: Option<&str>) -> Setup {
    match VARIANTS.iter().find(|(n, _)| Some(*n) == name) {
        Some((_, edit)) => setup_with(edit),
        None => setup(),
    }
}

macro_rules! icount_ops {
    ($($name:ident => $body:expr;)*) => {
        $(
            #[inline(never)]
            fn $name(f: &mut WindForceFilter, s: &Setup) {
                let op: fn(&mut WindForceFilter, &Setup) = $body;
                op(f, s)
            }
        )*
        fn icount(n: usize, only: Option<&str>) {
            let s = setup_variant(std::env::var("WHISKERD_BENCH_VARIANT").ok().as_deref());
            $(
                let skip = only.is_some_and(|o| o != stringify!($name));
                for _ in 0..if skip { 0 } else { n } {
                    let mut f = s.f0.clone();
                    $name(black_box(&mut f), &s);
                    black_box(&f);
                }
            )*
        }
    };
}

icount_ops! {
    op_cycle => cycle;
    op_cycle_with_airflow => cycle_with_airflow;
    op_cycle_2x10ms => cycle_2x10ms;
    op_predict_10ms => |f, s| predict(f, s, 10_000);
    op_predict_20ms => |f, s| predict(f, s, 20_000);
    op_odometry => odometry;
    op_whiskers => whiskers;
    op_airflow => airflow;
    op_estimate => |f, _| { black_box(f.estimate()); };
}

fn main() {
    if let Some(n) = std::env::var_os("WHISKERD_BENCH_ICOUNT") {
        let n = n.to_str().and_then(|s| s.parse().ok()).unwrap_or(10);
        icount(n, std::env::var("WHISKERD_BENCH_OP").ok().as_deref());
        return;
    }
    let mut c = Criterion::default()
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2))
        .configure_from_args();
    benches(&mut c);
    c.final_summary();
}
