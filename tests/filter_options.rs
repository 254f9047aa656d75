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

/// Hovering with 10 % less thrust than the configured rotor curve (the truth's thrust
/// scale 0.9), no touch: the paper's filter books the missing 1.4 N as a vertical touch;
/// with the thrust-scale state adapted (no climb needed here: `min_height = 0`) the scale
/// converges to 0.9 and the touch goes away.
#[test]
fn thrust_scale_state_removes_the_spurious_vertical_touch() {
    let sc = Scenario {
        wind_w: Vector3::new(2.0, 0.0, 0.0),
        kinematic_noise: false,
        truth_thrust_scale: Some(0.9),
        ..Scenario::default()
    };
    let mut off = config();
    off.filter.thrust_scale.adapt = false;
    let mut on = config();
    on.filter.thrust_scale.adapt = true;
    on.filter.thrust_scale.min_height = 0.0;
    let m_off = run(&off, sc, 23, 12.0, 6.0);
    let m_on = run(&on, sc, 23, 12.0, 6.0);
    // The controller commands f_cmd = m g / 0.9; the config's curve says that is
    // m g (1/0.9 − 1) = 1.43 N more than the weight, which the paper's filter books as a
    // touch pushing down (+z NED).
    assert!((m_off.touch.z - 1.43).abs() < 0.1, "off: {m_off:?}");
    assert!(m_on.touch.norm() < 0.1, "on: {m_on:?}");
    // And the scale itself.
    let mut gen = SyntheticRun::new(&on, sc, 23);
    let mut f = WindForceFilter::new(&on).unwrap();
    while gen.time_us() < 12_000_000 {
        for ev in gen.events().into_iter().flatten() {
            let _ = ev.apply_to(&mut f);
        }
        gen.advance();
    }
    let (s, sigma) = f.estimate().thrust_scale;
    assert!((s - 0.9).abs() < 0.01 && sigma < 0.02, "s = {s} ± {sigma}");
    assert!(f.thrust_scale_adapting());
    eprintln!("thrust scale off: {m_off:?}\non: {m_on:?}\ns = {s} ± {sigma}");
}
