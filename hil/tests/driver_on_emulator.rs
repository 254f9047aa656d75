//! The daemon's MLX90393 driver on the emulated bus: bring-up, single and burst
//! measurements recover the applied field within half an LSB, an emulated brown-out is
//! detected and the chip reconfigured, and a too-short wait is reported as ERROR.

use std::sync::Arc;

use embedded_hal::delay::DelayNs;
use hil::i2c::{EmulatedBus, SimClock};
use whiskerd::sensor::bus::{MuxChannel, SharedBus};
use whiskerd::sensor::mlx90393::{Axes, Config, Error, Mlx90393};

/// A delay that advances simulated time.
struct SimDelay(SimClock);
impl DelayNs for SimDelay {
    fn delay_ns(&mut self, ns: u32) {
        self.0.advance_us(u64::from(ns).div_ceil(1000));
    }
}

#[test]
fn init_measure_burst_and_recover_from_brown_out() {
    let clock = SimClock::new();
    let mut bus = EmulatedBus::new(Arc::new(clock.clone())).with_mux(0x70);
    let chip = bus.add_chip(Some(5), 0x0E).unwrap();
    let shared = SharedBus::new(bus);
    let mut dev = Mlx90393::new(
        shared.device(Some(MuxChannel {
            address: 0x70,
            channel: 5,
        })),
        0x0E,
    );
    let mut delay = SimDelay(clock.clone());
    let cfg = Config::default();
    dev.init(cfg, &mut delay).unwrap();
    assert_eq!(chip.register(2), 0x054D);

    let b = [1234.5, -987.6, -15000.0];
    chip.set_field_ut(b);
    chip.set_temperature_c(-12.5);
    let m = dev.measure(Axes::XYZT, &mut delay).unwrap();
    let got = m.field_ut().unwrap();
    for i in 0..3 {
        let half_lsb = cfg.sensitivity(i) / 2.0;
        assert!(
            (got[i] - b[i]).abs() <= half_lsb + 1e-9,
            "axis {i}: {got:?}"
        );
    }
    assert!((m.temperature_c().unwrap() + 12.5).abs() <= 0.5 / 45.2 + 1e-9);

    // Burst: one read per period.
    dev.start_burst().unwrap();
    assert!(chip.in_burst());
    for k in 0..5 {
        clock.advance_us(u64::from(dev.burst_period_us()));
        chip.set_field_ut([10.0 * k as f64, 0.0, 100.0]);
        let m = dev.read_measurement(Axes::XYZT).unwrap();
        assert!((m.x_ut().unwrap() - 10.0 * k as f64).abs() <= 0.3 + 1e-9);
    }
    dev.exit().unwrap();

    // Brown-out: the next exchange sees RS; the next start reconfigures.
    chip.spontaneous_reset();
    clock.advance_us(2_000);
    assert!(matches!(
        dev.start_single(Axes::XYZT),
        Err(Error::UnexpectedReset(_))
    ));
    assert_eq!(chip.register(2), 0x0000);
    dev.start_single(Axes::XYZT).unwrap();
    assert_eq!(chip.register(2), 0x054D);
    // Reading before the conversion time: the chip says ERROR.
    assert!(matches!(dev.read_measurement(Axes::XYZT), Err(Error::Chip(s)) if s.error()));
    let m = dev.measure(Axes::XYZT, &mut delay).unwrap();
    assert!((m.z_ut().unwrap() - 100.0).abs() <= 0.49);
}
