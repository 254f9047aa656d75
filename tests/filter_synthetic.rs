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
    mut each: impl FnMut(&Estimate, &Truth),
) -> (MaxErr, WindForceFilter) {
    let cfg = config();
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
        if t >= (from_s * 1e6) as u64 && t % 100_000 == 0 {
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

#[test]
fn explore() {
    for (name, sc) in [
        ("wind", Scenario { wind_w: Vector3::new(3.0, 0.0, 0.0), kinematic_noise: false, ..Scenario::default() }),
        ("wind+kin", Scenario { wind_w: Vector3::new(3.0, 0.0, 0.0), ..Scenario::default() }),
        ("pull", Scenario { touch_w: Vector3::new(0.0, -4.0, 0.0), kinematic_noise: false, ..Scenario::default() }),
        ("both circle", Scenario { wind_w: Vector3::new(2.0, 2.0, 0.0), touch_w: Vector3::new(-4.0, 0.0, 0.0), touch_start_us: 5_000_000, kinematic_noise: false,
            trajectory: Trajectory::Circle { center: Vector3::new(0.0, 0.0, -2.0), radius: 3.0, speed: 2.0 }, ..Scenario::default() }),
        ("odom only", Scenario { wind_w: Vector3::new(3.0, 0.0, 0.0), whiskers: false, kinematic_noise: false, ..Scenario::default() }),
        ("airflow only", Scenario { wind_w: Vector3::new(3.0, 0.0, 0.0), whiskers: false, airflow: true, kinematic_noise: false, ..Scenario::default() }),
    ] {
        let (m, f) = run(sc, 3, 12.0, 4.0, |_, _| {});
        println!("{name}: {m:?} {:?}", f.counters());
    }
}
