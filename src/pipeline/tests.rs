//! Pipeline tests on model-consistent synthetic flights (`estimator::synthetic`), fed the
//! way the daemon sees them: PWM per channel, raw magnetic fields, arrival jitter.

use super::synthetic::{fly, reports, run_pipeline, Encoder};
use super::*;
use crate::config::Config;
use crate::estimator::synthetic::{Scenario, Truth};
use crate::estimator::MAX_WHISKERS;
use nalgebra::Vector3;

const BASE: &str = include_str!("../../config/hexarotor.toml");

pub(crate) fn config(daemon: &str) -> Config {
    Config::from_toml_str(&format!("{BASE}\n[daemon]\n{daemon}\n"), "t.toml").unwrap()
}

fn truth_at(truth: &[Truth], t: u64) -> &Truth {
    let i = truth.partition_point(|x| x.t_us <= t);
    &truth[i.saturating_sub(1)]
}

/// Error of the window means (bias) of (wind, touch, drag) over reports in [from, to) s.
fn bias(rs: &[Report], truth: &[Truth], from_s: f64, to_s: f64) -> (f64, f64, f64) {
    let t0 = truth[0].t_us;
    let (mut e, mut n) = ([Vector3::zeros(); 3], 0.0);
    for r in rs.iter().filter(|r| {
        let s = (r.t_us - t0) as f64 * 1e-6;
        s >= from_s && s < to_s
    }) {
        let tr = truth_at(truth, r.t_us);
        e[0] += r.estimate.v_wind_w.mean - tr.state.v_wind_w;
        e[1] += r.estimate.f_touch_w.mean - tr.state.f_touch_w;
        e[2] += r.estimate.f_drag_w.mean - tr.f_drag_w;
        n += 1.0;
    }
    assert!(n > 0.0);
    ((e[0] / n).norm(), (e[1] / n).norm(), (e[2] / n).norm())
}

/// Mean error norms of (wind, touch, drag) over reports in [from, to) s after the start.
fn mean_errors(rs: &[Report], truth: &[Truth], from_s: f64, to_s: f64) -> (f64, f64, f64) {
    let t0 = truth[0].t_us;
    let sel: Vec<&Report> = rs
        .iter()
        .filter(|r| {
            let s = (r.t_us - t0) as f64 * 1e-6;
            s >= from_s && s < to_s
        })
        .collect();
    assert!(!sel.is_empty());
    let mut e = (0.0, 0.0, 0.0);
    for r in &sel {
        assert!(r.is_ok(), "health {:#x} at {}", r.health, r.t_us);
        let tr = truth_at(truth, r.t_us);
        e.0 += (r.estimate.v_wind_w.mean - tr.state.v_wind_w).norm();
        e.1 += (r.estimate.f_touch_w.mean - tr.state.f_touch_w).norm();
        e.2 += (r.estimate.f_drag_w.mean - tr.f_drag_w).norm();
    }
    let n = sel.len() as f64;
    (e.0 / n, e.1 / n, e.2 / n)
}

fn wind_and_pull() -> Scenario {
    Scenario {
        wind_w: Vector3::new(3.0, -1.0, 0.0),
        touch_w: Vector3::new(0.0, 4.0, 0.0),
        touch_start_us: 6_000_000,
        ..Scenario::default()
    }
}

#[test]
fn encoder_round_trips_through_the_rotor_model_and_b_to_theta() {
    let mut cfg = config("");
    cfg.filter.whisker_model.earth_field_ned_ut = Some([19.6, -4.9, 47.6]);
    let enc = Encoder::new(&cfg, &[[0.01, -0.02]; 4]);
    let u = ControlInput {
        f_cmd: 13.0,
        tau_cmd_b: Vector3::new(0.05, -0.03, 0.01),
    };
    let m = enc.motors(&u);
    let ch: Vec<f64> = m.pwm_us.iter().map(|p| f64::from(*p)).collect();
    let back = RotorModel::from_config(&cfg)
        .unwrap()
        .mix_channels(&ch)
        .unwrap()
        .input;
    assert!((back.f_cmd - u.f_cmd).abs() < 1e-3, "{back:?}");
    assert!((back.tau_cmd_b - u.tau_cmd_b).norm() < 1e-4, "{back:?}");
    let mut a = WhiskerAngles::default();
    a.theta[2] = Some(Vector2::new(0.1, -0.2));
    let c = enc.whiskers(&a);
    let mut p = Pipeline::new(&cfg, &[[0.01, -0.02]; 4]).unwrap();
    let slot = &p.slots[2];
    // The encoder adds the Earth's field at the (level, north) attitude; the pipeline takes
    // it off before eq:from_b_to_theta.
    let mut earth = lstm_source::EarthCorrection::new(&cfg);
    earth.on_odometry(&nalgebra::UnitQuaternion::identity());
    let clean = earth.reading(2, &c.readings()[0]);
    let th = lstm_source::reading_theta(&clean, slot.polarity, &p.whisker_offset(2)).unwrap();
    // And the rods' rest sag (`mass_coeff`; no IMU samples: the level rest value).
    let th = MassCorrection::new(&cfg).theta(2, 0, &th);
    assert!((th - Vector2::new(0.1, -0.2)).norm() < 1e-6, "{th}");
    let raw =
        lstm_source::reading_theta(&c.readings()[0], slot.polarity, &p.whisker_offset(2)).unwrap();
    assert!(
        (raw - th).norm() > 1e-3,
        "the Earth's field is in the reading: {raw}"
    );
    // Bad status bits make the reading unusable.
    let mut r = c.readings()[0];
    r.status = whisker_status::OK | whisker_status::OUTLIER;
    assert!(lstm_source::reading_theta(&r, slot.polarity, &p.whisker_offset(2)).is_none());
    p.flush();
}

#[test]
fn wind_and_pull_converge_and_contact_is_detected_once() {
    let cfg = config("");
    let enc = Encoder::new(&cfg, &[]);
    let f = fly(&cfg, wind_and_pull(), 3, 14.0, &enc);
    let (out, p) = run_pipeline(&cfg, &f.inputs, |i| 1_000 + (i as u64 * 7_919) % 15_000);
    let rs = reports(&out);
    // Ticks every 100 ms on the event timeline.
    assert!(rs.windows(2).all(|w| w[1].t_us - w[0].t_us == 100_000));
    assert!(rs.iter().all(|r| r.t_us % 100_000 == 0));
    assert!((138..=141).contains(&rs.len()), "{}", rs.len());
    // Wind only (3.2 m/s), 3..6 s: wind within 0.3 m/s, touch noise below 0.8 N, no bias.
    let (ew, et, ed) = mean_errors(&rs, &f.truth, 3.0, 6.0);
    assert!(
        ew < 0.3 && et < 0.8 && ed < 0.3,
        "wind {ew} touch {et} drag {ed}"
    );
    let (bw, bt, bd) = bias(&rs, &f.truth, 3.0, 6.0);
    assert!(
        bw < 0.15 && bt < 0.6 && bd < 0.15,
        "bias: wind {bw} touch {bt} drag {bd}"
    );
    // Wind and a 4 N pull, 10..14 s: both right (touch: noise ≈ 0.3 N per axis, bias
    // below 0.6 N: the synthetic's white specific-force noise makes f_touch wander).
    let (ew, et, ed) = mean_errors(&rs, &f.truth, 10.0, 14.0);
    assert!(
        ew < 0.3 && et < 0.8 && ed < 0.3,
        "wind {ew} touch {et} drag {ed}"
    );
    let (bw, bt, bd) = bias(&rs, &f.truth, 10.0, 14.0);
    assert!(
        bw < 0.15 && bt < 0.6 && bd < 0.15,
        "bias: wind {bw} touch {bt} drag {bd}"
    );
    // Exactly one contact event, within 2 s of the pull's start, none before.
    let contacts: Vec<_> = out
        .iter()
        .filter_map(|o| match o {
            Output::Contact { t_us, active, .. } => Some((*t_us - f.truth[0].t_us, *active)),
            _ => None,
        })
        .collect();
    assert_eq!(contacts.len(), 1, "{contacts:?}");
    assert!(
        contacts[0].1 && (6_000_000..8_000_000).contains(&contacts[0].0),
        "{contacts:?}"
    );
    assert!(rs.last().unwrap().health & health::CONTACT != 0);
    assert_eq!(p.counters().late, 0);
    assert_eq!(p.counters().motor_rejects, 0);
    assert_eq!(p.counters().whisker_rejects, 0);
}

#[test]
fn arrival_jitter_within_the_window_changes_nothing() {
    let cfg = config("reorder_window_ms = 20");
    let enc = Encoder::new(&cfg, &[]);
    let f = fly(&cfg, wind_and_pull(), 5, 4.0, &enc);
    let (a, _) = run_pipeline(&cfg, &f.inputs, |_| 500);
    let (b, _) = run_pipeline(&cfg, &f.inputs, |i| (i as u64 * 104_729) % 19_000);
    assert_eq!(a.len(), b.len());
    assert!(a == b, "outputs differ");
    // Beyond the window, inputs are dropped and counted (and outputs differ).
    let (c, p) = run_pipeline(&cfg, &f.inputs, |i| if i % 50 == 7 { 45_000 } else { 0 });
    assert!(p.counters().late > 0);
    assert!(c != a);
}

#[test]
fn no_touch_mode_explains_everything_with_drag() {
    let cfg = config("assume_no_touch = true");
    let enc = Encoder::new(&cfg, &[]);
    // Without the synthetic's white specific-force noise: drag alone cannot tell it from
    // wind changes (whiskers can), and this test is about the mode, not that limitation.
    let sc = Scenario {
        kinematic_noise: false,
        ..wind_and_pull()
    };
    let f = fly(&cfg, sc, 3, 10.0, &enc);
    let (out, _) = run_pipeline(&cfg, &f.inputs, |_| 1_000);
    let rs = reports(&out);
    assert!(rs.iter().all(|r| r.airflow_source == AirflowSource::None));
    // Before the pull: the drag-only wind is right (3-D).
    let (bw, bt, _) = bias(&rs, &f.truth, 2.0, 6.0);
    assert!(bw < 0.2 && bt < 0.01, "bias: wind {bw} touch {bt}");
    let (ew, _, _) = mean_errors(&rs, &f.truth, 2.0, 6.0);
    assert!(ew < 0.4, "wind {ew}");
    // During the pull f_touch stays pinned at zero and the external force is all "drag".
    let late: Vec<&Report> = rs
        .iter()
        .filter(|r| r.t_us - f.truth[0].t_us >= 8_000_000)
        .collect();
    let mut ext_err = Vector3::zeros();
    for r in &late {
        assert!(
            r.estimate.f_touch_w.mean.norm() < 0.05,
            "{}",
            r.estimate.f_touch_w.mean
        );
        assert!(r.health & health::NOT_SEPARABLE == 0);
        let tr = truth_at(&f.truth, r.t_us);
        ext_err += r.estimate.f_ext_w.mean - (tr.f_drag_w + tr.state.f_touch_w);
    }
    // The 4 N pull shows up as "drag" of a wrong wind (> 3 m/s off), the total is right.
    let ext_bias = (ext_err / late.len() as f64).norm();
    assert!(ext_bias < 0.5, "external force bias {ext_bias}");
    let (bw, _, _) = bias(&rs, &f.truth, 8.0, 10.0);
    assert!(bw > 3.0, "wind bias under the pull {bw}");
    // No contact is ever declared in this mode.
    assert!(!out.iter().any(|o| matches!(o, Output::Contact { .. })));
}

#[test]
fn stopped_motor_stream_holds_then_resets_cleanly() {
    let cfg = config("motors_timeout_s = 0.3");
    let enc = Encoder::new(&cfg, &[]);
    let f = fly(
        &cfg,
        Scenario {
            wind_w: Vector3::new(2.0, 0.0, 0.0),
            ..Scenario::default()
        },
        9,
        12.0,
        &enc,
    );
    let t0 = f.truth[0].t_us;
    // Motors stop between 5 and 6 s.
    let inputs: Vec<Input> = f
        .inputs
        .iter()
        .filter(|i| {
            let s = i.t_us - t0;
            !(matches!(i.kind, InputKind::Motors(_)) && (5_000_000..6_000_000).contains(&s))
        })
        .copied()
        .collect();
    let (out, p) = run_pipeline(&cfg, &inputs, |_| 1_000);
    let rs = reports(&out);
    let at = |s: f64| rs.iter().find(|r| r.t_us - t0 >= (s * 1e6) as u64).unwrap();
    assert!(at(4.9).is_ok());
    let stale = at(5.5);
    assert!(
        stale.health & health::MOTORS_STALE != 0 && !stale.is_ok(),
        "{:#x}",
        stale.health
    );
    // Held: the filter did not predict past the last motor message.
    assert!(p.filter().counters().resets >= 1);
    // Health outputs say so, both ways.
    let changes: Vec<(u32, u32)> = out
        .iter()
        .filter_map(|o| match o {
            Output::Health { old, new, .. } => Some((*old, *new)),
            _ => None,
        })
        .collect();
    assert!(changes
        .iter()
        .any(|(o, n)| o & health::MOTORS_STALE == 0 && n & health::MOTORS_STALE != 0));
    assert!(changes
        .iter()
        .any(|(o, n)| o & health::MOTORS_STALE != 0 && n & health::MOTORS_STALE == 0));
    // Back: reset once (RESET bit on one estimate), then converged again by 11 s.
    let resets: Vec<&Report> = rs
        .iter()
        .filter(|r| r.health & health::RESET != 0)
        .collect();
    assert_eq!(resets.len(), 1);
    assert!(resets[0].t_us - t0 >= 6_000_000 && resets[0].t_us - t0 < 6_300_000);
    assert_eq!(p.counters().resets, 1);
    let (ew, _, _) = mean_errors(&rs, &f.truth, 10.0, 12.0);
    assert!(ew < 0.3, "wind error after recovery {ew}");
}

#[test]
fn stopped_odometry_and_dead_whisker_set_their_flags() {
    let cfg = config("");
    let enc = Encoder::new(&cfg, &[]);
    let f = fly(&cfg, Scenario::default(), 2, 6.0, &enc);
    let t0 = f.truth[0].t_us;
    let inputs: Vec<Input> = f
        .inputs
        .iter()
        .filter(|i| !(matches!(i.kind, InputKind::Odometry(_)) && i.t_us - t0 > 4_000_000))
        .map(|i| {
            let mut i = *i;
            if let InputKind::Whiskers(w) = &mut i.kind {
                // Sensor id 1 reports read errors from 2 s on.
                if i.t_us - t0 > 2_000_000 {
                    let mut c = WhiskerCycle::default();
                    for r in w.readings() {
                        let mut r = *r;
                        if r.sensor_id == 1 {
                            r.status = whisker_status::READ_ERROR;
                        }
                        c.push(r);
                    }
                    *w = c;
                }
            }
            i
        })
        .collect();
    let (out, _) = run_pipeline(&cfg, &inputs, |_| 1_000);
    let rs = reports(&out);
    let at = |s: f64| rs.iter().find(|r| r.t_us - t0 >= (s * 1e6) as u64).unwrap();
    assert!(at(1.5).is_ok() && at(1.5).health & (health::SENSOR_0_FAILED << 1) == 0);
    // Still fusing three sensors: OK, separable, sensor 1 flagged.
    let h = at(3.0).health;
    assert!(
        h & health::FILTER_OK != 0 && h & health::NOT_SEPARABLE == 0,
        "{h:#x}"
    );
    assert!(h & (health::SENSOR_0_FAILED << 1) != 0, "{h:#x}");
    let h = at(5.0).health;
    assert!(
        h & health::ODOMETRY_STALE != 0 && h & health::FILTER_OK == 0,
        "{h:#x}"
    );
    // IMU never came: always flagged.
    assert!(rs.iter().all(|r| r.health & health::IMU_STALE != 0));
    let _ = MAX_WHISKERS;
}

#[test]
fn same_inputs_same_outputs_bit_for_bit() {
    let cfg = config("");
    let enc = Encoder::new(&cfg, &[]);
    let f = fly(&cfg, wind_and_pull(), 11, 3.0, &enc);
    let (a, _) = run_pipeline(&cfg, &f.inputs, |i| (i as u64 * 31) % 9_000);
    let (b, _) = run_pipeline(&cfg, &f.inputs, |i| (i as u64 * 31) % 9_000);
    let bits = |o: &[Output]| -> Vec<u64> {
        reports(o)
            .iter()
            .flat_map(|r| {
                let e = &r.estimate;
                e.v_wind_w
                    .mean
                    .iter()
                    .chain(e.f_touch_w.mean.iter())
                    .chain(e.v_air_b.cov.iter())
                    .map(|x| x.to_bits())
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
    assert!(!bits(&a).is_empty());
}

#[test]
fn whisker_to_estimate_latency_is_window_plus_tick_spacing() {
    use super::synthetic::{quantile, whisker_latencies};
    for (rate, window_ms) in [(10.0, 20.0), (50.0, 5.0)] {
        let cfg = config(&format!(
            "output_rate_hz = {rate}\nreorder_window_ms = {window_ms}"
        ));
        let enc = Encoder::new(&cfg, &[]);
        let f = fly(&cfg, Scenario::default(), 1, 3.0, &enc);
        let lat = whisker_latencies(&cfg, &f.inputs, 2_000);
        assert!(lat.len() > 140, "{}", lat.len());
        let period = (1e6 / rate) as u64;
        let window = (window_ms * 1e3) as u64;
        // At least the window and the delay; at most a tick period more, plus the 5 ms
        // spacing of the synthetic inputs (the tick is emitted at the first input after it).
        assert!(lat.iter().all(|&l| l >= window + 2_000), "{lat:?}");
        assert!(
            lat.iter().all(|&l| l <= period + window + 2_000 + 5_000),
            "{lat:?}"
        );
        let (p50, p99) = (quantile(&lat, 0.5), quantile(&lat, 0.99));
        assert!(p50 <= p99 && p99 <= period + window + 7_000, "{p50} {p99}");
    }
}

/// The pipeline zeroes the whiskers while the vehicle stands with its motors off
/// (`ground_zero`): the offsets it finds are the encoded ones (f32 field quantisation only),
/// exactly one ground segment is counted, and the offsets freeze when the motors spin up,
/// whatever the rods read in flight.
#[test]
fn whiskers_are_zeroed_on_the_ground_and_frozen_at_spin_up() {
    let cfg = config("");
    let offsets = [[0.03, -0.02], [-0.01, 0.015], [0.0, 0.04], [0.02, 0.02]];
    let enc = Encoder::new(&cfg, &offsets);
    let mut p = Pipeline::new(&cfg, &[]).unwrap();
    let at_rest = crate::estimator::Odometry {
        p_w: Vector3::zeros(),
        q_wb: nalgebra::UnitQuaternion::identity(),
        v_w: Vector3::zeros(),
        omega_b: Vector3::zeros(),
    };
    let level = |th: f64| {
        let mut a = WhiskerAngles::default();
        for x in a.theta.iter_mut().take(4) {
            *x = Some(Vector2::new(th, -th));
        }
        enc.whiskers(&a)
    };
    let weight = cfg.vehicle.mass * cfg.vehicle.gravity;
    let push = |p: &mut Pipeline, t_us: u64, f_cmd: f64, th: f64| {
        let u = ControlInput {
            f_cmd,
            tau_cmd_b: Vector3::zeros(),
        };
        p.push(
            t_us,
            Input {
                t_us,
                kind: InputKind::Motors(enc.motors(&u)),
            },
        );
        p.push(
            t_us + 1,
            Input {
                t_us: t_us + 1,
                kind: InputKind::Odometry(at_rest),
            },
        );
        p.push(
            t_us + 2,
            Input {
                t_us: t_us + 2,
                kind: InputKind::Whiskers(level(th)),
            },
        );
    };
    // 1 s on the ground, motors off, still air.
    for k in 0..50 {
        push(&mut p, k * 20_000, 0.0, 0.0);
    }
    p.flush();
    assert_eq!(p.counters().ground_zeros, 1);
    for (i, o) in offsets.iter().enumerate() {
        let got = p.whisker_offset(i);
        assert!(
            (got - Vector2::from(*o)).norm() < 1e-6,
            "{i}: {got} vs {o:?}"
        );
    }
    // Motors up (hover thrust) and the rods deflected by wash: the offsets stay.
    for k in 50..100 {
        push(&mut p, k * 20_000, weight, 0.1);
    }
    p.flush();
    assert_eq!(p.counters().ground_zeros, 1);
    for (i, o) in offsets.iter().enumerate() {
        assert!(
            (p.whisker_offset(i) - Vector2::from(*o)).norm() < 1e-6,
            "{i}"
        );
    }
    // Disabled: the calibrated offsets are kept.
    let mut off = config("");
    off.daemon.ground_zero_s = 0.0;
    let mut p = Pipeline::new(&off, &[[0.5, 0.5]; 4]).unwrap();
    for k in 0..50 {
        push(&mut p, k * 20_000, 0.0, 0.0);
    }
    p.flush();
    assert_eq!(p.counters().ground_zeros, 0);
    assert_eq!(p.whisker_offset(0), Vector2::new(0.5, 0.5));
}
