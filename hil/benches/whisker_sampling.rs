//! CPU cost of the whisker path: one synchronous sampling cycle of four MLX90393 chips
//! behind a TCA9548A (driver + emulated bus + processing, simulated clock), and the
//! per-sample processing alone (outlier gate + eq:from_b_to_theta + health).

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use hil::i2c::{Clock, EmulatedBus, SimClock};
use whiskerd::config::Config;
use whiskerd::sensor::bus::SharedBus;
use whiskerd::sensor::mlx90393::{Measurement, Status};
use whiskerd::sensor::sampler::{Sampler, Timebase};
use whiskerd::sensor::whisker::WhiskerChannel;

struct SimTimebase(SimClock);
impl Timebase for SimTimebase {
    fn now(&self) -> Duration {
        Duration::from_micros(self.0.now_us())
    }
    fn sleep_until(&mut self, t: Duration) {
        self.0.advance_to_us(t.as_micros() as u64);
    }
}

fn bench(c: &mut Criterion) {
    let mut cfg = Config::from_toml_str(
        include_str!("../../config/hexarotor.toml"),
        "hexarotor.toml",
    )
    .unwrap();
    for (i, w) in cfg.whiskers.iter_mut().enumerate() {
        w.i2c.mux_channel = Some(i as u8);
    }
    let clock = SimClock::new();
    let mut bus = EmulatedBus::new(Arc::new(clock.clone())).with_mux(0x70);
    for w in &cfg.whiskers {
        let chip = bus.add_chip(w.i2c.mux_channel, w.i2c.address).unwrap();
        chip.set_field_ut([300.0, -200.0, 9000.0 * w.magnet.sign()]);
    }
    let bus = SharedBus::new(bus);
    let mut s = Sampler::from_config(
        &cfg,
        &[[0.0; 2]; 4],
        |_| Ok::<_, String>(bus.clone()),
        SimTimebase(clock),
    )
    .unwrap();
    s.init_all();
    c.bench_function("sampler_cycle_4_chips_mux", |b| {
        b.iter(|| black_box(s.cycle()))
    });

    let chip = cfg.sensors.chip_config().unwrap();
    let mut ch = WhiskerChannel::new(&cfg.whiskers[0], &cfg.sensors, [0.001, -0.002]);
    let m = Measurement {
        status: Status(0x03),
        raw_t: Some(46244),
        raw: [Some(0x8100), Some(0x7F00), Some(0xA000)],
        res: chip.res,
        sens_ut: [
            chip.sensitivity(0),
            chip.sensitivity(1),
            chip.sensitivity(2),
        ],
    };
    let mut k = 0u64;
    c.bench_function("whisker_channel_process", |b| {
        b.iter(|| {
            k += 1;
            black_box(ch.process(k, black_box(&m), false))
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(Duration::from_secs(2)).warm_up_time(Duration::from_millis(500));
    targets = bench
}
criterion_main!(benches);
