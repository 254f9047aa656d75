//! The issue-7 ablation on a short fast-mode recording of the four-phase experiment
//! (hover, then the 3.6 m/s blowers; `hil::recording::record_to_records`, 35 s): the filter
//! with every beyond-the-paper option on ("all-on", the shipped configuration) must beat the
//! paper's filter on the rows the options exist for — the hover's vertical touch (the 10 %
//! thrust-curve error of the simulated rotors) and the hover's vertical wind (propeller wash
//! at the guard whiskers) — and, with the blowers on, keep the whiskers fused and hold the
//! drag error and the spurious touch at the levels measured against the simulator's
//! distributed aerodynamic truth (0.32 N and 0.27 N; the 0.2 N is not met yet,
//! see below).

use hil::recording::record_scenario;
use std::path::PathBuf;
use whiskerd::pipeline::health;
use whiskerd::replay::ablation::{phase_errors, variant_config, AblationOptions};
use whiskerd::replay::run_records;

#[test]
fn all_options_beat_the_paper_on_a_four_phase_recording() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let (loaded, records) =
        record_scenario(root.join("hil/scenarios/four_phase.toml"), None, Some(35.0)).unwrap();
    let o = AblationOptions::default();
    // No calibration file: the pipeline zeroes the whiskers on the ground before take-off
    // (`daemon.ground_zero_s`, the paper's calibration).
    let offsets: Vec<[f64; 2]> = Vec::new();
    let mut results = Vec::new();
    for v in ["paper", "all-on"] {
        let cfg = variant_config(&loaded.config, v).unwrap();
        let run = run_records(&cfg, &offsets, &records).unwrap();
        let e = phase_errors(&run, &o);
        // Separable share of the estimates with the blowers on.
        let t_wind = run
            .truth
            .iter()
            .find(|t| t.v_wind_w.norm() > 1.0)
            .map(|t| t.t_us)
            .unwrap();
        let windy: Vec<_> = run
            .reports()
            .into_iter()
            .filter(|r| r.t_us > t_wind + 3_000_000)
            .collect();
        let separable = windy
            .iter()
            .filter(|r| r.health & health::NOT_SEPARABLE == 0)
            .count() as f64
            / windy.len().max(1) as f64;
        eprintln!(
            "{v}: hover touch {:?} wind_z {:.3}; wind touch {:?} drag {:.3} spurious {:.3}; separable with blowers {:.2}",
            e.touch[0].axes(),
            e.wind[0].axes()[2],
            e.touch[1].axes(),
            e.drag[1].norm(),
            e.spurious_touch.norm(),
            separable
        );
        eprintln!(
            "{v}: wind-phase wind err {:?} drag err {:?}; airflow RMSE {:?}",
            e.wind[1].axes(),
            e.drag[1].axes(),
            e.airflow.axes()
        );
        assert!(e.touch[0].n > 120 && e.touch[1].n > 80, "{v}: {e:?}");
        results.push((e, separable));
    }
    let ((paper, sep_paper), (all, sep_all)) = (&results[0], &results[1]);
    // Hover, vertical touch: the 10 % thrust error books ~1.3 N as touch in the paper's
    // filter; the thrust-scale state takes it (measured: 1.34 N → 0.001 N).
    let (tz_paper, tz_all) = (paper.touch[0].axes()[2], all.touch[0].axes()[2]);
    assert!(tz_paper > 1.0, "paper hover touch z {tz_paper}");
    assert!(tz_all < 0.1, "all-on hover touch z {tz_all}");
    // Hover, vertical wind: the guard whiskers see only the wash (~0.3 m/s, θ ≈ 1.3 mrad
    // against 10 mrad of noise), which the paper's filter reads as vertical wind. With κ_i
    // identified on the joint fit over circles (33–40 % high, see `sysid::whiskers`) the
    // all-on filter was no better than the paper's (0.17 vs 0.18 m/s); with κ_i from the
    // hover samples (the shipped config) it is: measured 0.131 vs 0.177 m/s. Over the whole
    // recording the vertical airflow is no worse than the paper's (0.184 vs 0.187 m/s; the
    // full 84 s four-phase flight: 0.181 vs 0.209, where it was 0.223 with the joint fit's
    // κ_i).
    let (wz_paper, wz_all) = (paper.wind[0].axes()[2], all.wind[0].axes()[2]);
    assert!(
        wz_all < wz_paper - 0.03,
        "vertical wind {wz_all} vs paper {wz_paper}"
    );
    let (az_paper, az_all) = (paper.airflow.axes()[2], all.airflow.axes()[2]);
    assert!(
        az_all <= az_paper + 0.01,
        "vertical airflow {az_all} vs paper {az_paper}"
    );
    // Blowers: whiskers fused; the rotor drag and the thrust scale remove most of the drag
    // deficit and the spurious touch. The rest came from the blowers' jet profile: the three
    // jets converge on the centre of mass, the guard whiskers 0.36 m from it see ~20 % less
    // wind than the frame's drag-weighted average, and a uniform wind fitted to all whiskers
    // alike under-predicts the drag. The representativeness noise
    // (`filter.wind_gradient`) weighs the top whisker, near the CoM, more in strong wind.
    // Measured on this 35 s recording (14:40 UTC): drag 0.66 → 0.197 N, spurious touch
    // 1.53 → 0.108 N. The targets are 0.2 N for both: spurious touch is held to
    // it, the drag (no margin) to 0.25 N.
    assert!(
        *sep_all > 0.95 && *sep_all >= *sep_paper - 0.01,
        "separable {sep_all}"
    );
    assert!(
        all.drag[1].norm() < paper.drag[1].norm() - 0.25 && all.drag[1].norm() < 0.25,
        "drag error {} vs paper {}",
        all.drag[1].norm(),
        paper.drag[1].norm()
    );
    assert!(
        all.spurious_touch.norm() < paper.spurious_touch.norm() - 1.0
            && all.spurious_touch.norm() <= 0.2,
        "spurious touch {} vs paper {}",
        all.spurious_touch.norm(),
        paper.spurious_touch.norm()
    );
    // The touch target, met in both phases of this recording: touch error ≤ 0.4 N
    // on every axis (measured: largest 0.10 N, north with the blowers).
    for (ph, name) in [(0, "hover"), (1, "wind")] {
        let t = all.touch[ph].axes();
        assert!(t.iter().all(|x| *x <= 0.4), "{name}: touch error {t:?}");
    }
    let (tz_wind_paper, tz_wind_all) = (paper.touch[1].axes()[2], all.touch[1].axes()[2]);
    assert!(
        tz_wind_paper > 1.0 && tz_wind_all < 0.1,
        "wind touch z {tz_wind_all}"
    );
}

/// The joystick test flight (30 s of it): the propeller wash term removes most of the
/// vertical relative-airflow error (the wash adds 2 v w to the fins' dynamic pressure at
/// speed v, which the paper's model reads as vertical airflow).
#[test]
fn wash_term_removes_the_vertical_airflow_error_in_the_joystick_flight() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let (loaded, records) = record_scenario(
        root.join("hil/scenarios/joystick_test.toml"),
        None,
        Some(30.0),
    )
    .unwrap();
    let o = AblationOptions::default();
    let offsets: Vec<[f64; 2]> = Vec::new();
    let mut rmse = Vec::new();
    for v in ["paper", "wash", "all-on"] {
        let cfg = variant_config(&loaded.config, v).unwrap();
        let run = run_records(&cfg, &offsets, &records).unwrap();
        let e = phase_errors(&run, &o);
        eprintln!(
            "{v}: airflow RMSE {:?} over {}",
            e.airflow.axes(),
            e.airflow.n
        );
        assert!(e.airflow.n > 200, "{v}: {}", e.airflow.n);
        rmse.push(e.airflow.axes());
    }
    let (paper, wash, all) = (rmse[0], rmse[1], rmse[2]);
    assert!(
        wash[2] < 0.5 * paper[2],
        "wash z {} vs paper {}",
        wash[2],
        paper[2]
    );
    assert!(
        all[2] < paper[2] - 0.1,
        "all-on z {} vs paper {}",
        all[2],
        paper[2]
    );
    for k in 0..2 {
        assert!(
            wash[k] <= paper[k] + 0.01,
            "wash axis {k}: {wash:?} vs {paper:?}"
        );
    }

    // The filter's wash is κ_i √(T/n), the mean thrust per rotor (`model::prop_wash_b`); the
    // issue asks for the nearby rotors' thrust. The simulator's wash weights each rotor by
    // where the fins are (a guard sees its two nearest rotors): with the flight's commanded
    // per-rotor thrusts (SERVO_OUTPUT_RAW through the config's curve and the truth's thrust
    // scale, without the motors' lag) the truth's wash at the guard whiskers differs from the
    // same wash at equal thrusts (same mean √T) by a few mm/s RMS: measured 0.0063 m/s over
    // these 30 s (0.007 with the true, lagged thrusts over the whole flight) against a mean
    // wash of 0.32 m/s and a vertical airflow error of 0.07 m/s. Should the airframe's thrusts differ more (heavier
    // manoeuvres, an off-centre payload), this fails and the filter needs per-rotor thrusts.
    let cfg = &loaded.config;
    let rotors = whiskerd::model::RotorModel::from_config(cfg).unwrap();
    let truth =
        hil::whisker::WhiskerArray::new(&loaded.truth, &loaded.truth.whisker_physics, 0).unwrap();
    let n = rotors.len();
    let scale = loaded.scenario.truth.thrust_scale;
    let hover_per_rotor = cfg.vehicle.mass * cfg.vehicle.gravity / n as f64;
    let (mut sq, mut sum, mut m) = (0.0, 0.0, 0usize);
    for r in &records {
        let whiskerd::dialect::MavMessage::SERVO_OUTPUT_RAW(s) = &r.message else {
            continue;
        };
        let raw = [
            s.servo1_raw,
            s.servo2_raw,
            s.servo3_raw,
            s.servo4_raw,
            s.servo5_raw,
            s.servo6_raw,
            s.servo7_raw,
            s.servo8_raw,
        ];
        let mut t = [0.0; whiskerd::model::MAX_ROTORS];
        for (i, ti) in t.iter_mut().enumerate().take(n) {
            let pwm = f64::from(raw[usize::from(rotors.output_channel(i)) - 1]);
            let (u, _) = rotors.throttle_from_pwm(i, pwm).unwrap();
            *ti = scale * rotors.thrust(i, u);
        }
        let t = &t[..n];
        if t.iter().sum::<f64>() < 0.5 * hover_per_rotor * n as f64 {
            continue; // on the ground or spinning up
        }
        let root_mean = t.iter().map(|x| x.sqrt()).sum::<f64>() / n as f64;
        let equal = vec![root_mean * root_mean; n];
        for k in 1..truth.len() {
            let w = truth.prop_wash_b(k, t).z;
            sq += (w - truth.prop_wash_b(k, &equal).z).powi(2);
            sum += w;
            m += 1;
        }
    }
    let (rms, mean) = ((sq / m as f64).sqrt(), sum / m as f64);
    eprintln!("per-rotor wash distribution: {rms:.4} m/s RMS over {m}, mean wash {mean:.3} m/s");
    assert!(m > 1000 && mean > 0.2, "{m} samples, mean wash {mean}");
    assert!(rms < 0.02, "per-rotor wash distribution {rms} m/s RMS");
}
