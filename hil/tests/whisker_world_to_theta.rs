//! End to end from the truth physics to the daemon's angles: the hil whisker array
//! (rod dynamics, fins, dipole field, Earth field, chip misalignment, noise, corruption
//! spikes) drives the emulated MLX90393 chips; the daemon's sampler reads them over the
//! emulated bus, the calibration at rest removes the mounting offsets, and in a steady
//! wind the calibrated θ match the true rod deflection change. Every corrupted sample
//! is rejected by the outlier gate.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use hil::i2c::{ChipHandle, Clock, EmulatedBus, SimClock};
use hil::whisker::{WhiskerArray, WhiskerInputs, WhiskerTruth, WhiskerTruthParams};
use nalgebra::{UnitQuaternion, Vector3};
use whiskerd::config::Config;
use whiskerd::sensor::bus::SharedBus;
use whiskerd::sensor::cli::calibrate_with;
use whiskerd::sensor::sampler::{Sampler, Timebase};
use whiskerd::sensor::whisker::SampleStatus;

const SHIPPED: &str = include_str!("../../config/hexarotor.toml");

struct World {
    array: WhiskerArray,
    chips: Vec<ChipHandle>,
    wind_w: Vector3<f64>,
    last: Vec<WhiskerTruth>,
}

impl World {
    fn step(&mut self, dt: f64) {
        let n = self.chips.len();
        let wind = vec![self.wind_w; n];
        let thrust = [0.0; 6];
        let inputs = WhiskerInputs {
            q_wb: UnitQuaternion::identity(),
            v_w: Vector3::zeros(),
            omega_b: Vector3::zeros(),
            omega_dot_b: Vector3::zeros(),
            a_w: Vector3::zeros(),
            gravity_w: Vector3::new(0.0, 0.0, 9.80665),
            rotor_thrust: &thrust,
            wind_at_sensor_w: &wind,
        };
        let out = self.array.step(dt, &inputs).unwrap();
        for (chip, t) in self.chips.iter().zip(out) {
            chip.set_field_ut(t.b_chip_ut.into());
        }
        self.last = out.to_vec();
    }
}

/// Simulated time; every sleep advances the world in 1 ms steps.
struct WorldTime {
    clock: SimClock,
    world: Arc<Mutex<World>>,
}

impl Timebase for WorldTime {
    fn now(&self) -> Duration {
        Duration::from_micros(self.clock.now_us())
    }
    fn sleep_until(&mut self, t: Duration) {
        let target = t.as_micros() as u64;
        let mut w = self.world.lock().unwrap();
        while self.clock.now_us() + 1000 <= target {
            self.clock.advance_us(1000);
            w.step(1e-3);
        }
        self.clock.advance_to_us(target);
    }
}

#[test]
fn truth_deflection_is_read_back_through_chip_bus_driver_and_processing() {
    let cfg = Config::from_toml_str(SHIPPED, "hexarotor.toml").unwrap();
    let params = WhiskerTruthParams {
        corruption_probability: 0.03,
        ..Default::default()
    };
    let clock = SimClock::new();
    let mut bus = EmulatedBus::new(Arc::new(clock.clone()));
    let chips: Vec<ChipHandle> = cfg
        .whiskers
        .iter()
        .map(|w| bus.add_chip(w.i2c.mux_channel, w.i2c.address).unwrap())
        .collect();
    let bus = SharedBus::new(bus);
    let world = Arc::new(Mutex::new(World {
        array: WhiskerArray::new(
            &hil::truth::TruthVehicle::hexa_guarded().unwrap(),
            &params,
            11,
        )
        .unwrap(),
        chips,
        wind_w: Vector3::zeros(),
        last: Vec::new(),
    }));
    world.lock().unwrap().step(1e-3);
    let time = |w: &Arc<Mutex<World>>| WorldTime {
        clock: clock.clone(),
        world: Arc::clone(w),
    };

    // Calibration on the ground, motors off, no wind.
    let zeros = vec![[0.0; 2]; cfg.whiskers.len()];
    let mut s =
        Sampler::from_config(&cfg, &zeros, |_| Ok::<_, String>(bus.clone()), time(&world)).unwrap();
    let cal = calibrate_with(&mut s, &cfg).unwrap();
    let rest: Vec<[f64; 2]> = world
        .lock()
        .unwrap()
        .last
        .iter()
        .map(|t| [t.theta.x, t.theta.y])
        .collect();
    drop(s);

    // A steady 4 m/s wind from the north-east, slightly downward.
    world.lock().unwrap().wind_w = Vector3::new(-2.8, -2.8, 0.6);
    let offsets = cal
        .offsets_for(&cfg.whiskers, std::path::Path::new("cal.toml"))
        .unwrap();
    let mut s = Sampler::from_config(
        &cfg,
        &offsets,
        |_| Ok::<_, String>(bus.clone()),
        time(&world),
    )
    .unwrap();
    s.init_all();
    let (mut corrupted, mut caught, mut compared) = (0, 0, 0);
    let mut max_err: f64 = 0.0;
    let mut max_pipe: f64 = 0.0;
    let mut prev_corrupt = vec![false; cfg.whiskers.len()];
    for k in 0..150 {
        let ev = s.cycle();
        let truth = world.lock().unwrap().last.clone();
        for (i, (smp, t)) in ev.sensors.iter().zip(&truth).enumerate() {
            if t.corrupted {
                corrupted += 1;
                if k >= 5 {
                    assert_eq!(
                        smp.status,
                        SampleStatus::Outlier,
                        "cycle {k} sensor {i}: corrupted sample passed"
                    );
                    caught += 1;
                }
            } else if k >= 50 {
                // Settled (rod damping time ≈ 1/(ζ ω_n) ≈ 66 ms): a clean reading passes
                // unless the previous one was a spike that pulled the low-pass filter.
                if !prev_corrupt[i] {
                    assert_eq!(smp.status, SampleStatus::Ok, "cycle {k} sensor {i}");
                }
                if let Some(th) = smp.theta {
                    // 1. The pipeline (chip encoding, bus, driver scaling, polarity,
                    //    offsets) reproduces eq:from_b_to_theta of the clean truth field
                    //    within 5σ of the chip noise and quantization (3 µT ·√2 + 1 µT
                    //    over b_z).
                    let b = t.b_chip_clean_ut * cfg.whiskers[i].magnet.sign();
                    let ideal = [
                        -b.y.atan2(b.z) - offsets[i][0],
                        b.x.atan2(b.z) - offsets[i][1],
                    ];
                    let e_pipe = (th[0] - ideal[0]).hypot(th[1] - ideal[1]);
                    let tol = 5.0 * (params.noise_ut * 2f64.sqrt() + 1.0) / b.z.abs();
                    assert!(
                        e_pipe < tol,
                        "cycle {k} sensor {i}: θ {th:?} vs ideal {ideal:?} (tol {tol:.1e})"
                    );
                    max_pipe = max_pipe.max(e_pipe / tol);
                    // 2. Against the true rod deflection change: the truth magnet's dipole
                    //    read-out is not linear at large angles (≈ 6 % high at 0.33 rad),
                    //    plus 0.01 rad chip misalignment: 10 % of |Δθ| + 3 mrad.
                    let want = [t.theta.x - rest[i][0], t.theta.y - rest[i][1]];
                    let mag = (want[0].hypot(want[1])).max(1e-3);
                    let err = (th[0] - want[0]).hypot(th[1] - want[1]);
                    assert!(
                        err <= 0.10 * mag + 3e-3,
                        "cycle {k} sensor {i}: θ {th:?} vs truth change {want:?}"
                    );
                    max_err = max_err.max(err / mag);
                    compared += 1;
                }
            }
            prev_corrupt[i] = t.corrupted;
        }
    }
    assert!(compared > 300, "{compared}");
    assert!(caught > 0 && corrupted > 0, "the test saw no corruption");
    // The wind deflects the rods measurably (the test is not comparing zeros).
    let truth = world.lock().unwrap().last.clone();
    let moved = truth
        .iter()
        .zip(&rest)
        .map(|(t, r)| (t.theta.x - r[0]).hypot(t.theta.y - r[1]))
        .fold(0.0, f64::max);
    assert!(moved > 0.05, "max deflection change {moved} rad");
    eprintln!(
        "max pipeline θ error {max_pipe:.2} of the 5σ tolerance, max relative error vs truth {max_err:.3}, corrupted {corrupted}, caught {caught}"
    );
}
