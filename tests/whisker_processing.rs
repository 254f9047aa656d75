//! Whisker processing: the paper's outlier gate (spikes rejected, genuine steps followed
//! within the documented number of samples, property tests over random fields), health
//! with K-failure marking, back-off and recovery, stuck detection, b → θ with polarity
//! and offsets, and the offset calibration with its rejections.

use nalgebra::Vector3;
use proptest::prelude::*;
use whiskerd::config::{Config, MagnetPolarity};
use whiskerd::sensor::mlx90393::{Config as ChipConfig, Measurement, Resolution, Status};
use whiskerd::sensor::settings::SensorsConfig;
use whiskerd::sensor::whisker::{
    Calibration, CalibrationAccumulator, CalibrationError, Fault, Health, OutlierFilter,
    SampleStatus, SensorState, StuckDetector, WhiskerChannel,
};

const SHIPPED: &str = include_str!("../config/hexarotor.toml");
const T: f64 = 2000.0;

fn cfg() -> Config {
    Config::from_toml_str(SHIPPED, "hexarotor.toml").unwrap()
}

fn settled(b0: Vector3<f64>) -> OutlierFilter {
    let mut f = OutlierFilter::new(T, 0.5);
    for _ in 0..40 {
        assert!(f.check(&b0));
    }
    f
}

#[test]
fn isolated_spike_is_rejected_and_the_next_reading_accepted() {
    let b0 = Vector3::new(120.0, -80.0, 9000.0);
    let mut f = settled(b0);
    // Spike of 3.5 mT on x: rejected; it pulls the filter by 1.75 mT < T.
    assert!(!f.check(&(b0 + Vector3::new(3500.0, 0.0, 0.0))));
    assert_eq!(f.rejections_after_spike(3500.0), 0);
    assert!(f.check(&b0));
    // A 20 mT spike costs the three following genuine readings (10, 5, 2.5 mT > T).
    let mut f = settled(b0);
    assert!(!f.check(&(b0 + Vector3::new(0.0, 0.0, -20000.0))));
    assert_eq!(f.rejections_after_spike(20000.0), 3);
    assert_eq!((0..3).filter(|_| !f.check(&b0)).count(), 3);
    assert!(f.check(&b0));
    // Non-finite readings are rejected without touching the filter.
    let lp = f.lowpass().unwrap();
    assert!(!f.check(&Vector3::new(f64::NAN, 0.0, 9000.0)));
    assert_eq!(f.lowpass().unwrap(), lp);
}

#[test]
fn genuine_step_is_followed_within_the_stated_samples() {
    let b0 = Vector3::new(0.0, 0.0, 10000.0);
    // Documented: ≤ 2 mT → 0 rejections, ≤ 4 mT → 1, ≤ 8 mT → 2, ≤ 16 mT → 3.
    let f = OutlierFilter::new(T, 0.5);
    assert_eq!(f.rejections_for_step(2000.0), 0);
    assert_eq!(f.rejections_for_step(4000.0), 1);
    assert_eq!(f.rejections_for_step(4001.0), 2);
    assert_eq!(f.rejections_for_step(8000.0), 2);
    assert_eq!(f.rejections_for_step(16000.0), 3);
    for step in [1500.0, 3000.0, 7000.0, 15000.0] {
        let mut f = settled(b0);
        let b1 = b0 + Vector3::new(step, -0.3 * step, 0.0);
        let k = f.rejections_for_step(step);
        let rejected = (0..k).filter(|_| !f.check(&b1)).count() as u32;
        assert_eq!(rejected, k, "step {step}");
        for _ in 0..5 {
            assert!(f.check(&b1), "step {step} not followed after {k} samples");
        }
    }
}

proptest! {
    #[test]
    fn steps_are_rejected_exactly_k_times(
        b0 in prop::array::uniform3(-20000.0f64..20000.0),
        step in prop::array::uniform3(-30000.0f64..30000.0),
        alpha in 0.2f64..1.0,
    ) {
        let b0 = Vector3::from(b0);
        let step = Vector3::from(step);
        let mut f = OutlierFilter::new(T, alpha);
        for _ in 0..200 { f.check(&b0); }
        let k = f.rejections_for_step(step.amax());
        let b1 = b0 + step;
        let mut rejected = 0;
        for _ in 0..(k + 20) {
            if !f.check(&b1) { rejected += 1; }
        }
        // Exactly k rejections (±1 at an exact power boundary), all at the start.
        prop_assert!((rejected as i64 - k as i64).abs() <= 1, "k {} rejected {}", k, rejected);
        prop_assert!(f.check(&b1));
    }

    #[test]
    fn stationary_noisy_field_is_never_rejected(
        b0 in prop::array::uniform3(-20000.0f64..20000.0),
        noise in prop::collection::vec(prop::array::uniform3(-900.0f64..900.0), 50),
    ) {
        let mut f = OutlierFilter::new(T, 0.5);
        for n in noise {
            prop_assert!(f.check(&(Vector3::from(b0) + Vector3::from(n))));
        }
    }

    #[test]
    fn moderate_spikes_cost_no_genuine_reading(
        b0 in prop::array::uniform3(-20000.0f64..20000.0),
        axis in 0usize..3,
        spike in (T * 1.01)..(T / 0.5 * 0.99),
        sign in prop::bool::ANY,
    ) {
        let b0 = Vector3::from(b0);
        let mut f = OutlierFilter::new(T, 0.5);
        for _ in 0..50 { f.check(&b0); }
        let mut s = Vector3::zeros();
        s[axis] = if sign { spike } else { -spike };
        prop_assert!(!f.check(&(b0 + s)));
        prop_assert!(f.check(&b0));
    }
}

#[test]
fn health_marks_failed_after_k_backs_off_and_recovers() {
    let mut h = Health::new(3, 8);
    assert!(h.due(0));
    assert!(!h.fault(0, Fault::Bus));
    assert!(!h.fault(1, Fault::ChipError));
    assert!(!h.ok()); // fine again: no recovery event (it was not failed)…
    assert_eq!(h.state(), SensorState::Healthy);
    assert_eq!(h.consecutive_failures(), 0);
    // …three in a row: failed at the third.
    assert!(!h.fault(2, Fault::Bus));
    assert!(!h.fault(3, Fault::Bus));
    assert!(h.fault(4, Fault::Bus));
    assert_eq!(h.state(), SensorState::Failed);
    // Retries after 1, 2, 4, 8, 8 cycles while it keeps failing.
    let mut c = 4;
    let mut gaps = Vec::new();
    for _ in 0..5 {
        let next = (c + 1..c + 100).find(|&k| h.is_retry(k)).unwrap();
        assert!(!h.due(next - 1) || next - 1 == c);
        assert!(h.due(next));
        gaps.push(next - c);
        c = next;
        h.fault(c, Fault::Bus);
    }
    assert_eq!(gaps, [1, 2, 4, 8, 8]);
    let next = (c + 1..c + 100).find(|&k| h.is_retry(k)).unwrap();
    assert!(h.due(next));
    assert!(h.ok()); // recovered
    assert_eq!(h.state(), SensorState::Healthy);
    let k = &h.counters;
    assert_eq!((k.failures, k.recoveries, k.retries), (1, 1, 6));
    assert_eq!(k.bus_errors, 9); // 1 + 3 + 5 retries
    assert_eq!(k.chip_errors, 1);
}

#[test]
fn stuck_only_while_moving() {
    let mut s = StuckDetector::new(5);
    let raw = [0x8000, 0x8001, 0x9000];
    for _ in 0..20 {
        assert!(!s.update(raw, false));
    }
    for i in 1..=6 {
        assert_eq!(s.update(raw, true), i >= 5, "sample {i}");
    }
    assert!(!s.update([0x8000, 0x8002, 0x9000], true));
}

fn meas(chip: &ChipConfig, b_ut: [f64; 3]) -> Measurement {
    let raw = [0, 1, 2].map(|i| {
        // Encoded like the chip: saturated at the format limits.
        let c = (b_ut[i] / chip.sensitivity(i)).round() as i64;
        match chip.res[i] {
            Resolution::Res0 | Resolution::Res1 => c.clamp(-32768, 32767) as i16 as u16,
            Resolution::Res2 => (c.clamp(-32768, 32767) + 32768) as u16,
            Resolution::Res3 => (c.clamp(-16384, 16383) + 16384) as u16,
        }
    });
    Measurement {
        status: Status(0x03),
        raw_t: Some(46244),
        raw: raw.map(Some),
        res: chip.res,
        sens_ut: [
            chip.sensitivity(0),
            chip.sensitivity(1),
            chip.sensitivity(2),
        ],
    }
}

#[test]
fn channel_turns_b_into_calibrated_theta_with_polarity() {
    let c = cfg();
    let s = SensorsConfig::default();
    let chip = s.chip_config().unwrap();
    let mut w = c.whiskers[0].clone();
    // North up: θ_x = −atan(b_y/b_z), θ_y = atan(b_x/b_z) (eq:from_b_to_theta).
    w.magnet = MagnetPolarity::NorthUp;
    let mut ch = WhiskerChannel::new(&w, &s, [0.01, -0.02]);
    let b = [600.0, -1200.0, 12000.0];
    let out = ch.process(0, &meas(&chip, b), false);
    assert_eq!(out.status, SampleStatus::Ok);
    let bq = out.b_ut.unwrap(); // quantized to 0.6 / 0.968 µT
    let th = out.theta.unwrap();
    assert!((th[0] - (-(bq[1] / bq[2]).atan() - 0.01)).abs() < 1e-12);
    assert!((th[1] - ((bq[0] / bq[2]).atan() + 0.02)).abs() < 1e-12);
    assert!((th[1] - ((600.0f64 / 12000.0).atan() + 0.02)).abs() < 1e-4);
    // South up: the chip sees −b for the same deflection; same angles.
    w.magnet = MagnetPolarity::SouthUp;
    let mut ch = WhiskerChannel::new(&w, &s, [0.01, -0.02]);
    let out_s = ch.process(0, &meas(&chip, b.map(|x| -x)), false);
    let th_s = out_s.theta.unwrap();
    assert!((th_s[0] - th[0]).abs() < 2e-4 && (th_s[1] - th[1]).abs() < 2e-4);
    // Wrong polarity configured: a fault, not a 180° flip.
    let out_w = ch.process(1, &meas(&chip, b), false);
    assert_eq!(out_w.status, SampleStatus::Fault(Fault::BadAngle));
    assert_eq!(out_w.theta, None);
}

#[test]
fn channel_faults_saturation_no_field_and_stuck() {
    let c = cfg();
    let s = SensorsConfig {
        stuck_window: 3,
        fail_after: 2,
        ..SensorsConfig::default()
    };
    let chip = s.chip_config().unwrap();
    let mut ch = WhiskerChannel::new(&c.whiskers[0], &s, [0.0, 0.0]);
    let out = ch.process(0, &meas(&chip, [0.0, 0.0, 1e6]), false);
    assert_eq!(out.status, SampleStatus::Fault(Fault::Saturated));
    let out = ch.process(1, &meas(&chip, [0.0, 0.0, 100.0]), false);
    assert_eq!(out.status, SampleStatus::Fault(Fault::NoField));
    assert_eq!(out.state, SensorState::Failed);
    assert_eq!((out.counters.saturated, out.counters.no_field), (1, 1));
    // A good reading recovers it.
    let good = meas(&chip, [100.0, 50.0, 9000.0]);
    let out = ch.process(2, &good, true);
    assert_eq!(
        (out.status, out.state),
        (SampleStatus::Ok, SensorState::Healthy)
    );
    // Identical words while moving: stuck at the third.
    assert_eq!(ch.process(3, &good, true).status, SampleStatus::Ok);
    assert_eq!(
        ch.process(4, &good, true).status,
        SampleStatus::Fault(Fault::Stuck)
    );
    // Standing still: identical readings are fine.
    assert_eq!(ch.process(5, &good, false).status, SampleStatus::Ok);
}

fn sample_at(
    ch: &mut WhiskerChannel,
    chip: &ChipConfig,
    k: u64,
    b: [f64; 3],
) -> whiskerd::sensor::whisker::SensorSample {
    ch.process(k, &meas(chip, b), false)
}

#[test]
fn calibration_averages_at_rest_and_rejects_motion_and_dead_sensors() {
    let c = cfg();
    let s = SensorsConfig::default();
    let chip = s.chip_config().unwrap();
    let w = &c.whiskers[0];
    let mut ch = WhiskerChannel::new(w, &s, [0.0, 0.0]);
    let mut acc = CalibrationAccumulator::new(w.id);
    // At rest with a tilted magnet and ±2 LSB of noise.
    let b0 = [250.0, -400.0, 10000.0];
    for k in 0..100u64 {
        let n = ((k * 7919) % 5) as f64 - 2.0;
        let b = [b0[0] + 0.6 * n, b0[1] - 0.6 * n, b0[2] + 0.968 * n];
        acc.add(&sample_at(&mut ch, &chip, k, b));
    }
    let off = acc.finish(0.005).unwrap();
    let want = [-(b0[1] / b0[2]).atan(), (b0[0] / b0[2]).atan()];
    assert!((off.theta_offset_rad[0] - want[0]).abs() < 1e-4, "{off:?}");
    assert!((off.theta_offset_rad[1] - want[1]).abs() < 1e-4, "{off:?}");
    assert!(off.theta_spread_rad[0] < 1e-3);

    // Moving: θ_y sweeps ±0.05 rad.
    let mut ch = WhiskerChannel::new(w, &s, [0.0, 0.0]);
    let mut acc = CalibrationAccumulator::new(w.id);
    for k in 0..100u64 {
        let th = 0.05 * (k as f64 * 0.3).sin();
        acc.add(&sample_at(
            &mut ch,
            &chip,
            k,
            [10000.0 * th.tan(), 0.0, 10000.0],
        ));
    }
    assert!(matches!(
        acc.finish(0.005),
        Err(CalibrationError::Moving { id: 0, .. })
    ));

    // Frozen chip: identical words throughout.
    let mut ch = WhiskerChannel::new(w, &s, [0.0, 0.0]);
    let mut acc = CalibrationAccumulator::new(w.id);
    for k in 0..50u64 {
        acc.add(&sample_at(&mut ch, &chip, k, b0));
    }
    let e = acc.finish(0.005).unwrap_err();
    assert!(
        matches!(e, CalibrationError::Dead { .. }) && e.to_string().contains("identical"),
        "{e}"
    );

    // No magnet: all readings fail.
    let mut ch = WhiskerChannel::new(w, &s, [0.0, 0.0]);
    let mut acc = CalibrationAccumulator::new(w.id);
    for k in 0..50u64 {
        acc.add(&sample_at(&mut ch, &chip, k, [1.0 + k as f64, 2.0, 3.0]));
    }
    let e = acc.finish(0.005).unwrap_err();
    assert!(e.to_string().contains("NoField"), "{e}");
}

#[test]
fn calibration_file_round_trip_and_mismatch() {
    let c = cfg();
    let dir = std::env::temp_dir().join(format!("whiskerd-cal-{}", std::process::id()));
    let cal = Calibration {
        created_unix_s: 1_700_000_000,
        samples: 100,
        sensors: c
            .whiskers
            .iter()
            .map(|w| whiskerd::sensor::whisker::SensorOffset {
                id: w.id,
                theta_offset_rad: [0.001 * f64::from(w.id), -0.002],
                theta_spread_rad: [1e-4, 1e-4],
                b_mean_ut: [0.0, 0.0, 9000.0],
            })
            .collect(),
    };
    cal.save(&dir).unwrap();
    let back = Calibration::load(&dir).unwrap();
    assert_eq!(back, cal);
    let offs = back.offsets_for(&c.whiskers, &dir).unwrap();
    assert_eq!(offs[2], [0.002, -0.002]);
    // A configured sensor missing from the file.
    let mut partial = cal.clone();
    partial.sensors.pop();
    let e = partial.offsets_for(&c.whiskers, &dir).unwrap_err();
    assert!(e.to_string().contains("whiskerd calibrate"), "{e}");
    // A sensor in the file that is not configured.
    let e = cal.offsets_for(&c.whiskers[..2], &dir).unwrap_err();
    assert!(e.to_string().contains("not in the configuration"), "{e}");
    // Corrupt file and absurd offsets.
    std::fs::write(&dir, "samples = \"x\"").unwrap();
    assert!(matches!(
        Calibration::load(&dir),
        Err(CalibrationError::Parse { .. })
    ));
    std::fs::write(&dir, "created_unix_s = 1\nsamples = 1\n[[sensor]]\nid = 0\ntheta_offset_rad = [3.0, 0.0]\ntheta_spread_rad = [0.0, 0.0]\nb_mean_ut = [0.0, 0.0, 1.0]\n").unwrap();
    assert!(matches!(
        Calibration::load(&dir),
        Err(CalibrationError::Parse { .. })
    ));
    std::fs::remove_file(&dir).ok();
    let e = Calibration::load("/nonexistent/cal.toml").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/cal.toml"));
}

#[test]
fn documented_default_gate_numbers() {
    let s = SensorsConfig::default();
    let f = OutlierFilter::new(s.outlier_threshold_ut, s.outlier_lowpass_alpha);
    // Module docs: ≤ 1 mT at once, ≤ 2 mT on the 2nd, ≤ 4 mT on the 3rd, ≤ 8 mT on the 4th.
    let k: Vec<u32> = [1000.0, 2000.0, 4000.0, 8000.0]
        .iter()
        .map(|&x| f.rejections_for_step(x))
        .collect();
    assert_eq!(k, [0, 1, 2, 3]);
    assert_eq!(f.rejections_for_step(8001.0), 4);
    // A 2 mT spike costs no genuine reading, a 20 mT spike four.
    assert_eq!(f.rejections_after_spike(2000.0), 0);
    assert_eq!(f.rejections_after_spike(20000.0), 4);
    // Every 2 mT spike direction has a component above T.
    assert!(2000.0 / 3f64.sqrt() > s.outlier_threshold_ut);
}
