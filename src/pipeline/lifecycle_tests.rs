//! The estimate's lifecycle on synthetic flights: input outages and filter resets in the
//! air, an in-air start, and what the filter holds when the sensors cannot observe it.

use super::synthetic::{fly, Encoder, T0_US};
use super::tests::config;
use super::*;
use crate::estimator::synthetic::{Scenario, Truth};
use nalgebra::Vector3;

/// The synthetic airframe's real thrust is 10 % below the configured curve.
const TRUTH_THRUST_SCALE: f64 = 0.9;

/// Hover in a uniform wind, with whiskers. Without the synthetic's white kinematic noise
/// (its touch estimate then wanders by ±0.6 N, far more than in flight, and the thrust
/// scale waits for quiet): these tests are about the lifecycle.
fn hover_in_wind() -> Scenario {
    Scenario {
        wind_w: Vector3::new(2.0, -1.0, 0.0),
        truth_thrust_scale: Some(TRUTH_THRUST_SCALE),
        kinematic_noise: false,
        ..Scenario::default()
    }
}

fn truth_at(truth: &[Truth], t: u64) -> &Truth {
    let k = truth.partition_point(|x| x.t_us < t);
    &truth[k.min(truth.len() - 1)]
}

/// The pipeline over `inputs` arriving 1 ms after their sample time, none with a sample
/// time in `gap` [s after the start], and the arrival timeline advanced once a second as
/// the daemon's HEARTBEAT does. Each estimate with the arrival time at which it came out.
fn run_with_gap(cfg: &Config, inputs: &[Input], gap: (f64, f64)) -> (Vec<(u64, Report)>, Pipeline) {
    let (g0, g1) = (T0_US + (gap.0 * 1e6) as u64, T0_US + (gap.1 * 1e6) as u64);
    let mut events: Vec<(u64, Option<Input>)> = inputs
        .iter()
        .filter(|i| i.t_us < g0 || i.t_us >= g1)
        .map(|i| (i.t_us + 1_000, Some(*i)))
        .collect();
    let end = inputs.last().unwrap().t_us;
    let mut hb = T0_US + 437_000;
    while hb < end {
        events.push((hb, None));
        hb += 1_000_000;
    }
    events.sort_by_key(|(a, _)| *a);
    let mut p = Pipeline::new(cfg, &[]).unwrap();
    let mut out = Vec::new();
    for (a, inp) in events {
        match inp {
            Some(i) => p.push(a, i),
            None => p.advance(a),
        }
        for o in p.drain_outputs() {
            if let Output::Estimate(r) = o {
                out.push((a, r));
            }
        }
    }
    (out, p)
}

fn s_after(t_us: u64) -> f64 {
    t_us.saturating_sub(T0_US) as f64 * 1e-6
}

#[test]
fn the_thrust_scale_adapts_in_hover_without_a_climb() {
    // The synthetic flight starts in the air: no climb ever happens.
    let cfg = config("");
    let enc = Encoder::new(&cfg, &[]);
    let f = fly(&cfg, hover_in_wind(), 11, 15.0, &enc);
    let (out, _) = run_with_gap(&cfg, &f.inputs, (0.0, 0.0));
    let late: Vec<&Report> = out
        .iter()
        .map(|(_, r)| r)
        .filter(|r| s_after(r.t_us) >= 10.0)
        .collect();
    assert!(late.len() > 40);
    for r in late {
        assert!(r.is_ok(), "{}", health::describe(r.health));
        let (s, sigma) = r.estimate.thrust_scale;
        assert!(
            (s - TRUTH_THRUST_SCALE).abs() < 0.02,
            "thrust scale {s} ± {sigma}"
        );
        let err = r.estimate.f_touch_w.mean - truth_at(&f.truth, r.t_us).state.f_touch_w;
        assert!(err.amax() < 0.3, "touch error {err}");
    }
}

#[test]
fn a_reset_in_flight_keeps_the_thrust_scale_and_leaves_no_false_touch() {
    let cfg = config("");
    let enc = Encoder::new(&cfg, &[]);
    let f = fly(&cfg, hover_in_wind(), 12, 30.0, &enc);
    // A 0.6 s input gap at 15 s: beyond the 0.5 s timeouts, so the filter is reset.
    let (out, p) = run_with_gap(&cfg, &f.inputs, (15.0, 15.6));
    assert_eq!(p.counters().resets, 1);
    let before = out
        .iter()
        .rfind(|(_, r)| s_after(r.t_us) < 15.0 && r.is_ok())
        .unwrap()
        .1;
    let mut n = 0;
    for (_, r) in out.iter().filter(|(_, r)| s_after(r.t_us) >= 17.6) {
        assert!(r.is_ok(), "{}", health::describe(r.health));
        let tr = truth_at(&f.truth, r.t_us);
        let touch = r.estimate.f_touch_w.mean - tr.state.f_touch_w;
        assert!(
            touch.amax() < 0.3,
            "touch error {touch} at {}",
            s_after(r.t_us)
        );
        let s = r.estimate.thrust_scale.0;
        assert!((s - TRUTH_THRUST_SCALE).abs() < 0.02, "thrust scale {s}");
        n += 1;
    }
    assert!(n > 100);
    // The first estimate after the reset starts from the thrust scale and wind before it.
    let first = out
        .iter()
        .find(|(_, r)| r.health & health::RESET != 0)
        .unwrap()
        .1;
    let ds = first.estimate.thrust_scale.0 - before.estimate.thrust_scale.0;
    assert!(ds.abs() < 0.01, "thrust scale moved by {ds} over the reset");
    let dw = (first.estimate.v_wind_w.mean - before.estimate.v_wind_w.mean).norm();
    assert!(dw < 0.3, "wind moved by {dw} m/s over the reset");
}

#[test]
fn an_outage_publishes_stale_health_and_never_a_late_estimate_as_fresh() {
    let cfg = config("");
    let enc = Encoder::new(&cfg, &[]);
    let f = fly(&cfg, hover_in_wind(), 13, 22.0, &enc);
    // Every input lost for 5 s (link loss, autopilot reboot), only our HEARTBEATs go on.
    let (gap0, gap1) = (8.0, 13.0);
    let (out, _) = run_with_gap(&cfg, &f.inputs, (gap0, gap1));
    let at = |a: u64| s_after(a);
    // No estimate published more than the output delay after its time is flagged OK.
    let late_us =
        cfg.daemon.reorder_window_us() + LATE_MARGIN_US.max(cfg.daemon.output_period_us());
    for (a, r) in &out {
        if a - r.t_us > late_us {
            assert!(
                !r.is_ok(),
                "late estimate flagged OK: t {} published {}",
                at(r.t_us),
                at(*a)
            );
            assert!(r.health & health::LATE != 0);
        }
    }
    // During the outage: an estimate at every HEARTBEAT (1 Hz), none flagged OK once the
    // inputs are older than their timeout; the stale bits within 1.5 s of the loss (0.5 s
    // timeout + the HEARTBEAT phase).
    let during: Vec<&(u64, Report)> = out
        .iter()
        .filter(|(a, _)| at(*a) > gap0 && at(*a) < gap1)
        .collect();
    assert!(
        during.len() >= 4,
        "{} estimates during the outage",
        during.len()
    );
    let timeout = cfg.daemon.odometry_timeout_s;
    for (_, r) in during.iter().filter(|(_, r)| at(r.t_us) > gap0 + timeout) {
        assert!(!r.is_ok(), "OK at {} during the outage", at(r.t_us));
    }
    let first_stale = during
        .iter()
        .find(|(_, r)| r.health & health::ODOMETRY_STALE != 0)
        .unwrap();
    assert!(
        at(first_stale.0) - gap0 <= 1.5,
        "stale after {} s",
        at(first_stale.0) - gap0
    );
    for w in during.windows(2) {
        assert!(w[1].0 - w[0].0 <= 1_000_000);
    }
    // Back: OK within 2 s of the inputs' return, the wind within 0.3 m/s of before.
    let before = out
        .iter()
        .rfind(|(_, r)| at(r.t_us) < gap0 && r.is_ok())
        .unwrap()
        .1;
    let back = out
        .iter()
        .find(|(a, r)| at(*a) >= gap1 && r.is_ok())
        .unwrap();
    assert!(
        at(back.0) - gap1 < 2.0,
        "OK again after {} s",
        at(back.0) - gap1
    );
    for (_, r) in out.iter().filter(|(a, _)| at(*a) >= gap1 + 5.0) {
        assert!(r.is_ok());
        let dw = (r.estimate.v_wind_w.mean - before.estimate.v_wind_w.mean).norm();
        assert!(dw < 0.3, "wind {dw} m/s off the value before the outage");
    }
    // The same outage in a replay gives the same estimates (the advances are recorded).
    let (again, _) = run_with_gap(&cfg, &f.inputs, (gap0, gap1));
    assert!(again == out);
}

#[test]
fn without_whiskers_the_falloff_and_the_vertical_wind_are_held() {
    let cfg = config("whisker_source = \"none\"\nassume_no_touch = true");
    assert!(
        cfg.filter.wind_falloff.estimate,
        "the shipped config estimates the fall-off"
    );
    let enc = Encoder::new(&cfg, &[]);
    let sc = Scenario {
        whiskers: false,
        ..hover_in_wind()
    };
    let f = fly(&cfg, sc, 14, 20.0, &enc);
    let (out, _) = run_with_gap(&cfg, &f.inputs, (0.0, 0.0));
    let rs: Vec<Report> = out.iter().map(|(_, r)| *r).collect();
    assert!(rs.len() > 150);
    for r in &rs {
        assert!(r.estimate.wind_falloff.0.abs() < 1e-9);
        assert!(
            r.estimate.v_wind_w.mean.z.abs() < 1e-9,
            "{}",
            r.estimate.v_wind_w.mean
        );
    }
    // The horizontal wind from drag, and the thrust scale that now explains the hover.
    for r in rs.iter().filter(|r| s_after(r.t_us) >= 10.0) {
        assert!(r.is_ok());
        let e = r.estimate.v_wind_w.mean - truth_at(&f.truth, r.t_us).state.v_wind_w;
        assert!(e.x.hypot(e.y) < 0.3, "wind error {e}");
        assert!((r.estimate.thrust_scale.0 - TRUTH_THRUST_SCALE).abs() < 0.02);
    }
}
