//! The daemon's whisker sampler against emulated MLX90393 chips: full configuration
//! and synchronous 50 Hz sampling of four sensors behind a TCA9548A with a simulated
//! clock (θ recovered, one time stamp per cycle at the middle of the conversion), a
//! NACK burst driving a sensor to failed and back, an unexpected reset followed by
//! reconfiguration, overrun accounting, and the threaded sampler in real time.
//!
//! Expected angles use the paper's eq:from_b_to_theta written out here with atan.

use std::sync::Arc;
use std::time::Duration;

use hil::i2c::{ChipHandle, EmulatedBus, MonotonicClock, SimClock};
use whiskerd::config::{Config, MagnetPolarity};
use whiskerd::sensor::bus::SharedBus;
use whiskerd::sensor::sampler::{Sampler, SystemTimebase, Timebase};
use whiskerd::sensor::whisker::{Fault, SampleStatus, SensorState};

const SHIPPED: &str = include_str!("../../config/hexarotor.toml");

struct SimTimebase(SimClock);
impl Timebase for SimTimebase {
    fn now(&self) -> Duration {
        Duration::from_micros(hil::i2c::Clock::now_us(&self.0))
    }
    fn sleep_until(&mut self, t: Duration) {
        self.0.advance_to_us(t.as_micros() as u64);
    }
}

/// The shipped vehicle with its four whiskers moved behind mux channels 0–3.
fn config() -> Config {
    let mut c = Config::from_toml_str(SHIPPED, "hexarotor.toml").unwrap();
    for (i, w) in c.whiskers.iter_mut().enumerate() {
        w.i2c.mux_channel = Some(i as u8);
    }
    c.validate(std::path::Path::new("t.toml")).unwrap();
    c
}

fn emulated(
    c: &Config,
    clock: Arc<dyn hil::i2c::Clock>,
) -> (SharedBus<EmulatedBus>, Vec<ChipHandle>) {
    let mut bus = EmulatedBus::new(clock).with_mux(c.sensors.mux_address);
    let chips = c
        .whiskers
        .iter()
        .map(|w| bus.add_chip(w.i2c.mux_channel, w.i2c.address).unwrap())
        .collect();
    (SharedBus::new(bus), chips)
}

/// The field a chip sees for deflection θ with axial field bz (polarity applied).
fn field_for(theta: [f64; 2], bz: f64, polarity: MagnetPolarity) -> [f64; 3] {
    let b = [bz * theta[1].tan(), -bz * theta[0].tan(), bz];
    b.map(|x| x * polarity.sign())
}

fn sim_sampler(
    c: &Config,
) -> (
    Sampler<whiskerd::sensor::bus::BusDevice<EmulatedBus>, SimTimebase>,
    Vec<ChipHandle>,
    SimClock,
    SharedBus<EmulatedBus>,
) {
    let clock = SimClock::new();
    clock.advance_us(1_000_000);
    let (bus, chips) = emulated(c, Arc::new(clock.clone()));
    let b2 = bus.clone();
    let offsets = vec![[0.0, 0.0]; c.whiskers.len()];
    let s = Sampler::from_config(
        c,
        &offsets,
        move |path| {
            if path == "/dev/i2c-1" {
                Ok(b2.clone())
            } else {
                Err(format!("{path}: no such bus"))
            }
        },
        SimTimebase(clock.clone()),
    )
    .unwrap();
    let mut s = s;
    s.init_all();
    (s, chips, clock, bus)
}

fn set_all(c: &Config, chips: &[ChipHandle], k: u64) -> Vec<[f64; 2]> {
    c.whiskers
        .iter()
        .zip(chips)
        .enumerate()
        .map(|(i, (w, chip))| {
            let ph = 0.2 * k as f64 + i as f64;
            let th = [0.15 * ph.sin(), -0.1 * ph.cos()];
            chip.set_field_ut(field_for(th, 9000.0 + 500.0 * i as f64, w.magnet));
            th
        })
        .collect()
}

#[test]
fn four_sensors_behind_a_mux_at_50_hz() {
    let c = config();
    let (mut s, chips, _clock, bus) = sim_sampler(&c);
    let mut t_prev: Option<Duration> = None;
    for k in 0..100u64 {
        let truth = set_all(&c, &chips, k);
        let ev = s.cycle();
        assert_eq!(ev.cycle, k);
        assert_eq!(ev.sensors.len(), 4);
        assert_eq!(ev.jitter_us, 0);
        // One stamp per cycle: start + half the 4998 µs conversion.
        if let Some(t) = t_prev {
            assert_eq!(ev.t_mid - t, Duration::from_millis(20), "cycle {k}");
        }
        t_prev = Some(ev.t_mid);
        let thetas: Vec<_> = ev.thetas().collect();
        assert_eq!(thetas.len(), 4, "cycle {k}: {:?}", ev.sensors);
        for ((id, th), (w, want)) in thetas.iter().zip(c.whiskers.iter().zip(&truth)) {
            assert_eq!(*id, w.id);
            // Quantization: 0.6 µT on ~9 mT ≈ 7e-5 rad.
            assert!(
                (th[0] - want[0]).abs() < 2e-4,
                "sensor {id} θx {th:?} vs {want:?}"
            );
            assert!(
                (th[1] - want[1]).abs() < 2e-4,
                "sensor {id} θy {th:?} vs {want:?}"
            );
        }
    }
    // Bring-up took 4 × 2 ms of reset waits after the clock start at 1 s; the first cycle
    // started then: t_mid = 1.008 s + k · 20 ms + 4998 µs / 2.
    assert_eq!(
        t_prev.unwrap(),
        Duration::from_micros(1_008_000 + 99 * 20_000 + 2_499)
    );
    for chip in &chips {
        assert_eq!(
            [chip.register(0), chip.register(1), chip.register(2)],
            [0x007C, 0x03C1, 0x054D]
        );
        assert_eq!(chip.counters().data_reads, 100);
        assert_eq!(chip.counters().errors, 0);
    }
    assert_eq!(s.stats().overruns, 0);
    assert_eq!(s.stats().max_jitter_us, 0);
    // Bring-up: 4 selections; each cycle: SM pass 0→1→2→3 and RM pass 0→1→2→3 = 8.
    assert_eq!(bus.mux_selections(), 4 + 8 * 100);
    for ch in s.channels() {
        assert_eq!(ch.health.counters.ok, 100);
        assert_eq!(ch.health.counters.errors(), 0);
    }
}

#[test]
fn nack_burst_fails_the_sensor_then_it_recovers_with_back_off() {
    let c = config();
    assert_eq!(c.sensors.fail_after, 5);
    let (mut s, chips, _clock, _bus) = sim_sampler(&c);
    let mut statuses = Vec::new();
    for k in 0..30u64 {
        set_all(&c, &chips, k);
        if k == 1 {
            chips[2].nack_next(8);
        }
        let ev = s.cycle();
        statuses.push((ev.sensors[2].status, ev.sensors[2].state));
        for i in [0usize, 1, 3] {
            assert_eq!(
                ev.sensors[i].status,
                SampleStatus::Ok,
                "cycle {k} sensor {i}"
            );
        }
    }
    let bus = SampleStatus::Fault(Fault::Bus);
    use SensorState::{Failed, Healthy};
    // Cycles 1–5: five NACKs (SM, then EX of the unknown mode) → failed at 5;
    // retries at 6, 8, 12 (back-off 1, 2, 4) still NACK; 20 reads well.
    let mut want = vec![(SampleStatus::Ok, Healthy)];
    want.extend([(bus, Healthy); 4]);
    want.push((bus, Failed));
    for k in 6..30 {
        want.push(match k {
            6 | 8 | 12 => (bus, Failed),
            k if k < 20 => (SampleStatus::Skipped, Failed),
            _ => (SampleStatus::Ok, Healthy),
        });
    }
    assert_eq!(statuses, want);
    let h = &s.channels().nth(2).unwrap().health.counters;
    assert_eq!(
        (h.failures, h.recoveries, h.retries, h.bus_errors),
        (1, 1, 4, 8)
    );
    assert_eq!(chips[2].counters().nacks, 8);
}

#[test]
fn unexpected_reset_is_seen_and_the_chip_reconfigured() {
    let c = config();
    let (mut s, chips, _clock, _bus) = sim_sampler(&c);
    for k in 0..10 {
        set_all(&c, &chips, k);
        s.cycle();
    }
    chips[1].spontaneous_reset();
    assert_eq!(chips[1].register(2), 0x0000);
    let ev = s.cycle();
    assert_eq!(ev.sensors[1].status, SampleStatus::Fault(Fault::Reset));
    assert_eq!(ev.sensors[1].state, SensorState::Healthy);
    let ev = s.cycle();
    assert_eq!(ev.sensors[1].status, SampleStatus::Ok);
    assert_eq!(chips[1].register(2), 0x054D);
    assert_eq!(s.channels().nth(1).unwrap().health.counters.resets, 1);
}

#[test]
fn a_stall_counts_overruns_and_the_schedule_skips_ahead() {
    let c = config();
    let (mut s, chips, clock, _bus) = sim_sampler(&c);
    for k in 0..5 {
        set_all(&c, &chips, k);
        s.cycle();
    }
    // The thread was descheduled for 70 ms: slots 5, 6, 7 are missed.
    clock.advance_us(70_000);
    let ev = s.cycle();
    assert_eq!(ev.cycle, 8);
    assert_eq!(ev.stats.overruns, 3);
    let ev = s.cycle();
    assert_eq!((ev.cycle, ev.jitter_us), (9, 0));
}

#[test]
fn threaded_sampler_in_real_time() {
    let c = config();
    let clock = Arc::new(MonotonicClock::new());
    let (bus, chips) = emulated(&c, clock);
    set_all(&c, &chips, 0);
    let offsets = vec![[0.0, 0.0]; 4];
    let s = Sampler::from_config(
        &c,
        &offsets,
        |_| Ok::<_, String>(bus.clone()),
        SystemTimebase::new(),
    )
    .unwrap();
    let h = s.spawn(16).unwrap();
    let evs: Vec<_> = (0..5)
        .map(|_| h.events.recv_timeout(Duration::from_secs(2)).unwrap())
        .collect();
    let stats = h.stop().unwrap();
    assert!(stats.cycles >= 5);
    for w in evs.windows(2) {
        assert_eq!(
            w[1].cycle,
            w[0].cycle + 1 + (w[1].stats.overruns - w[0].stats.overruns)
        );
        assert!(w[1].t_mid > w[0].t_mid);
    }
    assert!(evs.iter().all(|e| e.thetas().count() == 4));
}

#[test]
fn a_missing_bus_is_a_clear_error() {
    let c = config();
    let r = Sampler::from_config(
        &c,
        &[[0.0; 2]; 4],
        |p| Err::<SharedBus<EmulatedBus>, _>(format!("{p}: no such I2C bus")),
        SimTimebase(SimClock::new()),
    );
    let e = r.err().unwrap().to_string();
    assert!(e.contains("whisker 0") && e.contains("/dev/i2c-1"), "{e}");
}

/// A timebase whose sleeps also let the "world" move: a few LSB of chip noise.
struct NoisyWorld {
    clock: SimClock,
    chips: Vec<ChipHandle>,
    base: Vec<[f64; 3]>,
    k: u64,
    wobble_rad: f64,
}
impl Timebase for NoisyWorld {
    fn now(&self) -> Duration {
        Duration::from_micros(hil::i2c::Clock::now_us(&self.clock))
    }
    fn sleep_until(&mut self, t: Duration) {
        self.clock.advance_to_us(t.as_micros() as u64);
        self.k += 1;
        for (i, (chip, b)) in self.chips.iter().zip(&self.base).enumerate() {
            // Deterministic pseudo-noise of ±1.5 µT, plus an optional rocking motion.
            let n = (((self.k * 2654435761 + i as u64 * 97) % 7) as f64 - 3.0) * 0.5;
            let rock = self.wobble_rad * (self.k as f64 * 0.37).sin() * b[2];
            chip.set_field_ut([b[0] + n + rock, b[1] - n, b[2] + n]);
        }
    }
}

fn calibrate_on_emulator(
    wobble_rad: f64,
) -> (
    Result<whiskerd::sensor::whisker::Calibration, whiskerd::sensor::cli::CliError>,
    Vec<[f64; 3]>,
) {
    let c = config();
    let clock = SimClock::new();
    let (bus, chips) = emulated(&c, Arc::new(clock.clone()));
    // Mounting imperfections: each rod rests slightly tilted.
    let base: Vec<[f64; 3]> = c
        .whiskers
        .iter()
        .enumerate()
        .map(|(i, w)| {
            field_for(
                [0.01 * i as f64, -0.02 + 0.005 * i as f64],
                9000.0,
                w.magnet,
            )
        })
        .collect();
    let world = NoisyWorld {
        clock,
        chips,
        base: base.clone(),
        k: 0,
        wobble_rad,
    };
    let mut s =
        Sampler::from_config(&c, &[[0.0; 2]; 4], |_| Ok::<_, String>(bus.clone()), world).unwrap();
    (whiskerd::sensor::cli::calibrate_with(&mut s, &c), base)
}

#[test]
fn calibration_at_rest_finds_the_mounting_offsets() {
    let (cal, _) = calibrate_on_emulator(0.0);
    let cal = cal.unwrap();
    assert_eq!(cal.samples, 100);
    for (i, s) in cal.sensors.iter().enumerate() {
        let want = [0.01 * i as f64, -0.02 + 0.005 * i as f64];
        assert!((s.theta_offset_rad[0] - want[0]).abs() < 2e-4, "{s:?}");
        assert!((s.theta_offset_rad[1] - want[1]).abs() < 2e-4, "{s:?}");
    }
}

#[test]
fn calibration_while_moving_is_rejected() {
    let (cal, _) = calibrate_on_emulator(0.02);
    let e = cal.unwrap_err().to_string();
    assert!(e.contains("moved"), "{e}");
}

#[test]
fn stuck_chip_is_detected_only_while_the_vehicle_moves() {
    let c = config();
    assert_eq!(c.sensors.stuck_window, 25);
    let (mut s, chips, _clock, _bus) = sim_sampler(&c);
    let moving = s.moving_flag();
    chips[3].set_stuck(true);
    // Standing still: frozen words are indistinguishable from a quiet sensor.
    for k in 0..40 {
        set_all(&c, &chips, k);
        assert_eq!(s.cycle().sensors[3].status, SampleStatus::Ok, "cycle {k}");
    }
    moving.store(true, std::sync::atomic::Ordering::Relaxed);
    let mut first_stuck = None;
    let mut failed_at = None;
    for k in 40..80 {
        set_all(&c, &chips, k);
        let ev = s.cycle();
        let smp = &ev.sensors[3];
        if smp.status == SampleStatus::Fault(Fault::Stuck) && first_stuck.is_none() {
            first_stuck = Some(k);
        }
        if smp.state == SensorState::Failed && failed_at.is_none() {
            failed_at = Some(k);
        }
        // The other chips' fields change every cycle: never stuck.
        assert_eq!(ev.sensors[0].status, SampleStatus::Ok);
    }
    // 25 identical readings while moving (cycles 40–64) → stuck at 64; K = 5 → failed at 68.
    assert_eq!(first_stuck, Some(64));
    assert_eq!(failed_at, Some(68));
}
