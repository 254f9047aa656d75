//! The beyond-the-paper options of issue 7 on model-consistent synthetic data
//! (`whiskerd::estimator::synthetic`): each option off (the paper's filter) versus on,
//! against a truth that contains the effect.

use nalgebra::Vector3;
use whiskerd::config::Config;
use whiskerd::estimator::synthetic::{Scenario, SyntheticRun, Truth};
use whiskerd::estimator::{Estimate, FilterStatus, WindForceFilter};

fn config() -> Config {
    Config::from_toml_str(include_str!("../config/hexarotor.toml"), "hexarotor.toml").unwrap()
}

/// Mean estimate minus truth over the checked part of a run (sampled every 100 ms).
#[derive(Debug, Default)]
struct MeanErr {
    n: f64,
    drag: Vector3<f64>,
    touch: Vector3<f64>,
    drag_true: Vector3<f64>,
}

fn run(cfg: &Config, sc: Scenario, seed: u64, dur_s: f64, from_s: f64) -> MeanErr {
    let mut gen = SyntheticRun::new(cfg, sc, seed);
    let mut f = WindForceFilter::new(cfg).unwrap();
    let mut m = MeanErr::default();
    for _ in 0..(dur_s * 1000.0) as u64 {
        for ev in gen.events().into_iter().flatten() {
            match ev.apply_to(&mut f) {
                Ok(_) | Err(whiskerd::estimator::EstimatorError::NotInitialized) => {}
                Err(e) => panic!("t = {} µs: {e}", ev.time_us()),
            }
        }
        let t = gen.time_us();
        if t >= (from_s * 1e6) as u64 && t.is_multiple_of(100_000) {
            let e: Estimate = f.estimate();
            let tr: Truth = gen.truth();
            assert_eq!(e.status, FilterStatus::Running);
            m.n += 1.0;
            m.drag += e.f_drag_w.mean - tr.f_drag_w;
            m.touch += e.f_touch_w.mean - tr.state.f_touch_w;
            m.drag_true += tr.f_drag_w;
        }
        gen.advance();
    }
    m.drag /= m.n;
    m.touch /= m.n;
    m.drag_true /= m.n;
    m
}

/// Hovering in a 3.6 m/s wind (the paper's blower speed) with a truth that has rotor drag
/// k_rd = 0.01 N/(N·m/s): the isotropic model's 1.63 N misses the 0.46 N rotor part.
#[test]
fn rotor_drag_term_removes_the_drag_deficit_and_its_leak_into_touch() {
    let sc = Scenario {
        wind_w: Vector3::new(3.6, 0.0, 0.0),
        kinematic_noise: false,
        truth_rotor_drag_coeff: Some(0.01),
        ..Scenario::default()
    };
    let mut off = config();
    off.drag.rotor_drag_coeff = 0.0;
    let mut on = config();
    on.drag.rotor_drag_coeff = 0.01;
    let m_off = run(&off, sc, 21, 14.0, 6.0);
    let m_on = run(&on, sc, 21, 14.0, 6.0);
    let d = m_off.drag_true.x;
    // Truth: 0.2·3.6 + 0.07·3.6² + 0.01·12.85·3.6 = 1.63 + 0.46 = 2.09 N.
    assert!((d - 2.09).abs() < 0.1, "true drag {d}");
    // Paper's model: drag low by the rotor part (> 15 % of the total), which the filter
    // books as touch along the wind.
    let low = -m_off.drag.x / d;
    assert!(low > 0.15 && low < 0.3, "off: drag low by {low}: {m_off:?}");
    assert!(m_off.touch.x > 0.3, "off: {m_off:?}");
    // With the term: drag within 0.2 N and no leak.
    assert!(m_on.drag.norm() < 0.2, "on: {m_on:?}");
    assert!(m_on.touch.norm() < 0.2, "on: {m_on:?}");
    eprintln!("rotor drag off: {m_off:?}\nrotor drag on: {m_on:?}");
}
