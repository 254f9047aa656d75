//! Closed-loop runs of the wind–force filter on model-consistent synthetic data
//! (`whiskerd::estimator::synthetic`, not the simulator): convergence of wind, drag and
//! touch, separability, and robustness over a long run.

use nalgebra::Vector3;
use whiskerd::config::Config;
use whiskerd::estimator::synthetic::{Scenario, SyntheticRun, Trajectory, Truth};
use whiskerd::estimator::{Estimate, FilterStatus, WindForceFilter};

fn config() -> Config {
    Config::from_toml_str(include_str!("../config/hexarotor.toml"), "hexarotor.toml").unwrap()
}

/// Maximum errors over the checked part of a run.
#[derive(Debug, Default)]
struct MaxErr {
    wind: f64,
    touch: f64,
    drag: f64,
    ext: f64,
    air: f64,
    touch_norm: f64,
    drag_norm: f64,
}

/// Runs `sc` for `dur_s` seconds and collects the maximum errors after `from_s`, sampled
/// every 100 ms; `each` sees every sample too.
fn run(
    sc: Scenario,
    seed: u64,
    dur_s: f64,
    from_s: f64,
    each: impl FnMut(&Estimate, &Truth),
) -> (MaxErr, WindForceFilter) {
    run_with(config(), sc, seed, dur_s, from_s, each)
}

fn run_with(
    cfg: Config,
    sc: Scenario,
    seed: u64,
    dur_s: f64,
    from_s: f64,
    mut each: impl FnMut(&Estimate, &Truth),
) -> (MaxErr, WindForceFilter) {
    let mut gen = SyntheticRun::new(&cfg, sc, seed);
    let mut f = WindForceFilter::new(&cfg).unwrap();
    let mut m = MaxErr::default();
    let steps = (dur_s * 1000.0) as u64;
    for _ in 0..steps {
        for ev in gen.events().into_iter().flatten() {
            match ev.apply_to(&mut f) {
                Ok(_) => {}
                // Whisker samples before the first odometry sample.
                Err(whiskerd::estimator::EstimatorError::NotInitialized) => {}
                Err(e) => panic!("t = {} µs: {e}", ev.time_us()),
            }
        }
        let t = gen.time_us();
        if t >= (from_s * 1e6) as u64 && t.is_multiple_of(100_000) {
            let e = f.estimate();
            let tr = gen.truth();
            assert_eq!(e.status, FilterStatus::Running);
            m.wind = m.wind.max((e.v_wind_w.mean - tr.state.v_wind_w).norm());
            m.touch = m.touch.max((e.f_touch_w.mean - tr.state.f_touch_w).norm());
            m.drag = m.drag.max((e.f_drag_w.mean - tr.f_drag_w).norm());
            m.ext = m
                .ext
                .max((e.f_ext_w.mean - tr.f_drag_w - tr.state.f_touch_w).norm());
            m.air = m.air.max((e.v_air_b.mean - tr.v_air_b).norm());
            m.touch_norm = m.touch_norm.max(e.f_touch_w.mean.norm());
            m.drag_norm = m.drag_norm.max(e.f_drag_w.mean.norm());
            each(&e, &tr);
        }
        gen.advance();
    }
    (m, f)
}

fn hover_in(wind: Vector3<f64>, touch: Vector3<f64>) -> Scenario {
    Scenario {
        wind_w: wind,
        touch_w: touch,
        // Measurement noise only: with white kinematic noise in the truth, f_touch
        // legitimately follows those random forces (see filter_consistency.rs for runs with
        // every noise on).
        kinematic_noise: false,
        ..Scenario::default()
    }
}

fn circle() -> Trajectory {
    Trajectory::Circle {
        center: Vector3::new(0.0, 0.0, -2.0),
        radius: 3.0,
        speed: 2.0,
    }
}

#[test]
fn constant_wind_without_touch_hovering() {
    let (m, f) = run(
        hover_in(Vector3::new(3.0, 0.0, 0.0), Vector3::zeros()),
        11,
        12.0,
        4.0,
        |e, _| assert!(e.wind_touch_separable),
    );
    // Measured (seed 11): wind 0.23 m/s, |f_touch| 0.16 N, drag 0.10 N.
    assert!(m.wind < 0.3, "{m:?}");
    assert!(m.touch_norm < 0.3, "{m:?}");
    assert!(m.drag < 0.2, "{m:?}");
    assert!(m.air < 0.3, "{m:?}");
    assert_eq!(f.counters().odometry.rejected_gate, 0);
    assert_eq!(f.counters().whiskers.rejected_gate, 0);
}

#[test]
fn constant_wind_without_touch_moving() {
    let sc = Scenario {
        trajectory: circle(),
        ..hover_in(Vector3::new(0.0, 3.0, 0.0), Vector3::zeros())
    };
    let (m, _) = run(sc, 12, 12.0, 4.0, |_, _| {});
    assert!(m.wind < 0.3, "{m:?}");
    assert!(m.touch_norm < 0.3, "{m:?}");
    assert!(m.drag < 0.25, "{m:?}");
}

#[test]
fn pull_in_still_air() {
    let (m, _) = run(
        hover_in(Vector3::zeros(), Vector3::new(0.0, -4.0, 0.0)),
        13,
        12.0,
        4.0,
        |_, _| {},
    );
    // In still air the whiskers barely deflect (θ ∝ v²), so the wind is only known to
    // ~0.6 m/s; the drag that implies stays small.
    assert!(m.drag_norm < 0.3, "{m:?}");
    assert!(m.touch < 0.3, "{m:?}");
}

#[test]
fn wind_and_pull_together_while_moving() {
    let sc = Scenario {
        trajectory: circle(),
        touch_start_us: 5_000_000,
        ..hover_in(Vector3::new(2.0, 2.0, 0.0), Vector3::new(-4.0, 0.0, 0.0))
    };
    // The pull starts at 5 s as a step; check from 8 s.
    let (m, _) = run(sc, 14, 15.0, 8.0, |_, _| {});
    // Around the circle the relative airflow drops to 0.8 m/s where the whiskers
    // (θ ∝ v²) see little: measured 0.35 m/s worst case, 0.23 m/s when hovering.
    assert!(m.wind < 0.4, "{m:?}");
    assert!(m.touch < 0.35, "{m:?}");
    assert!(m.drag < 0.2, "{m:?}");
    assert!(m.ext < 0.35, "{m:?}");
}

#[test]
fn touch_step_converges_within_three_seconds() {
    let sc = Scenario {
        touch_start_us: 4_000_000,
        ..hover_in(Vector3::new(3.0, 0.0, 0.0), Vector3::new(0.0, 4.0, 0.0))
    };
    let mut at_1s = f64::NAN;
    let (m, _) = run(sc, 15, 10.0, 5.0, |e, t| {
        if t.t_us == 5_000_000 {
            at_1s = (e.f_touch_w.mean - t.state.f_touch_w).norm();
        }
    });
    // After 1 s most of the step is there; after 3 s it has converged.
    assert!(at_1s < 1.5, "{at_1s}");
    let (m7, _) = run(sc, 15, 10.0, 7.0, |_, _| {});
    assert!(m7.touch < 0.3, "{m7:?}");
    assert!(m.touch >= m7.touch);
}

#[test]
fn odometry_only_gives_total_force_but_no_separation() {
    let sc = Scenario {
        whiskers: false,
        ..hover_in(Vector3::new(3.0, 0.0, 0.0), Vector3::new(0.0, 2.0, 0.0))
    };
    let (m, f) = run(sc, 16, 10.0, 3.0, |e, _| assert!(!e.wind_touch_separable));
    // Total external force (1.23 N drag + 2 N touch) is observable from odometry alone.
    assert!(m.ext < 0.3, "{m:?}");
    assert_eq!(f.counters().whiskers.accepted, 0);
}

#[test]
fn separability_lapses_when_whiskers_stop() {
    let cfg = config();
    let sc = hover_in(Vector3::new(3.0, 0.0, 0.0), Vector3::zeros());
    let mut gen = SyntheticRun::new(&cfg, sc, 17);
    let mut f = WindForceFilter::new(&cfg).unwrap();
    let mut seen = Vec::new();
    while gen.time_us() <= 6_000_000 {
        for ev in gen.events().into_iter().flatten() {
            let whisker = matches!(ev, whiskerd::estimator::synthetic::Event::Whiskers(..));
            // Whiskers only until 3 s.
            if whisker && (gen.time_us() > 3_000_000 || gen.time_us() < 10_000) {
                continue;
            }
            ev.apply_to(&mut f).unwrap();
        }
        if gen.time_us().is_multiple_of(500_000) && gen.time_us() > 0 {
            seen.push((gen.time_us(), f.estimate().wind_touch_separable));
        }
        gen.advance();
    }
    for (t, sep) in seen {
        // separable_timeout = 1 s after the last fusion at 2.983 s.
        assert_eq!(sep, t <= 3_500_000, "t = {t}");
    }
}

#[test]
fn airflow_measurement_alone_separates_wind_and_touch() {
    let sc = Scenario {
        whiskers: false,
        airflow: true,
        ..hover_in(Vector3::new(3.0, 0.0, 0.0), Vector3::new(0.0, 2.0, 0.0))
    };
    // The thrust is known exactly in this world: the thrust scale is not adapted (with a
    // pull from the first moment on, an adapted scale is held at what the converging touch
    // left in it, and that is not what this test is about).
    let mut cfg = config();
    cfg.filter.thrust_scale.adapt = false;
    let (m, _) = run_with(cfg, sc, 18, 12.0, 4.0, |e, _| {
        assert!(e.wind_touch_separable)
    });
    // σ = 0.3 m/s per axis at 50 Hz.
    assert!(m.wind < 0.5, "{m:?}");
    assert!(m.touch < 0.35, "{m:?}");
}

#[test]
fn replay_is_bit_exact() {
    let sc = Scenario {
        trajectory: circle(),
        kinematic_noise: true,
        airflow: true,
        ..hover_in(Vector3::new(1.0, 2.0, 0.3), Vector3::new(1.0, 0.0, 0.0))
    };
    let mut a = Vec::new();
    let mut b = Vec::new();
    run(sc, 19, 3.0, 0.5, |e, _| a.push(*e));
    run(sc, 19, 3.0, 0.5, |e, _| b.push(*e));
    assert_eq!(a.len(), 25);
    assert!(a == b);
}

#[test]
fn covariance_stays_symmetric_positive_definite_over_a_long_run() {
    let sc = Scenario {
        trajectory: circle(),
        wind_w: Vector3::new(2.0, -1.0, 0.5),
        touch_w: Vector3::new(0.0, 0.0, 3.0),
        touch_start_us: 10_000_000,
        disturbance_random_walk: true,
        kinematic_noise: true,
        airflow: true,
        ..Scenario::default()
    };
    let cfg = config();
    let mut gen = SyntheticRun::new(&cfg, sc, 20);
    let mut f = WindForceFilter::new(&cfg).unwrap();
    let mut checks = 0;
    while gen.time_us() <= 30_000_000 {
        for ev in gen.events().into_iter().flatten() {
            match ev.apply_to(&mut f) {
                Ok(_) | Err(whiskerd::estimator::EstimatorError::NotInitialized) => {}
                Err(e) => panic!("{e}"),
            }
        }
        if gen.time_us() % 100_000 == 50_000 {
            let p = f.covariance();
            assert_eq!(*p, p.transpose());
            let eig = p.symmetric_eigenvalues();
            assert!(
                eig.min() > 0.0,
                "t {}: min eigenvalue {}",
                gen.time_us(),
                eig.min()
            );
            // Nothing collapses below what the measurements can give or grows unbounded.
            assert!(eig.max() < 10.0, "{}", eig.max());
            checks += 1;
        }
        gen.advance();
    }
    assert_eq!(checks, 300);
    assert_eq!(f.counters().numerical_failures, 0);
}
