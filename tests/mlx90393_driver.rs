//! MLX90393 driver against `embedded-hal-mock`: byte-exact exchanges for every command,
//! both measurement modes, every error path, and the conversion to µT / °C at every
//! GAIN_SEL and RES (regressions for the public `mlx90393` crate's bugs: negative
//! fields mis-scaled at RES 0/1, axes mixed up).
//!
//! Expected register words and sensitivities are computed here from the datasheet's
//! bit layout and sensitivity table, independently of the driver's tables.

use embedded_hal::i2c::{ErrorKind, NoAcknowledgeSource};
use embedded_hal_mock::eh1::delay::{CheckedDelay, NoopDelay, Transaction as D};
use embedded_hal_mock::eh1::i2c::{Mock as I2cMock, Transaction as T};
use whiskerd::sensor::bus::{MuxChannel, SharedBus};
use whiskerd::sensor::mlx90393::{
    Axes, Config, Error, HallConf, Mlx90393, Mode, Resolution, Status,
};
use whiskerd::sensor::tca9548a::{self, Tca9548a};

const ADDR: u8 = 0x0C;

fn new_i2c(transactions: &[T]) -> Mlx90393<I2cMock> {
    Mlx90393::new(I2cMock::new(transactions), ADDR)
}

fn destroy(dev: Mlx90393<I2cMock>) {
    dev.destroy().done();
}

/// Datasheet sensitivity table, HALLCONF 0xC, RES 0 [µT/LSB]: (XY, Z) per GAIN_SEL.
const TABLE_C: [(f64, f64); 8] = [
    (0.751, 1.210),
    (0.601, 0.968),
    (0.451, 0.726),
    (0.376, 0.605),
    (0.300, 0.484),
    (0.250, 0.403),
    (0.200, 0.323),
    (0.150, 0.242),
];
/// HALLCONF 0x0: 0.196 / 0.316 at GAIN_SEL 7, scaled by the gain ratios.
const GAIN_RATIO: [f64; 8] = [5.0, 4.0, 3.0, 2.5, 2.0, 5.0 / 3.0, 4.0 / 3.0, 1.0];

fn rr(reg: u8, status: u8, value: u16) -> T {
    let [h, l] = value.to_be_bytes();
    T::write_read(ADDR, vec![0x50, reg << 2], vec![status, h, l])
}
fn wr(reg: u8, value: u16) -> T {
    let [h, l] = value.to_be_bytes();
    T::write_read(ADDR, vec![0x60, h, l, reg << 2], vec![0x00])
}
/// RR, WR, RR-verify for one register.
fn rmw(reg: u8, before: u16, after: u16) -> Vec<T> {
    vec![rr(reg, 0x00, before), wr(reg, after), rr(reg, 0x00, after)]
}

/// Register words for a config, from the datasheet layout (computed by hand here).
#[allow(clippy::too_many_arguments)]
fn words(
    gain: u16,
    hallconf: u16,
    res: [u16; 3],
    osr: u16,
    osr2: u16,
    filt: u16,
    rate: u16,
    sel: u16,
) -> [u16; 3] {
    [
        hallconf | gain << 4,
        rate | sel << 6,
        osr | filt << 2 | res[0] << 5 | res[1] << 7 | res[2] << 9 | osr2 << 11,
    ]
}

/// The configure sequence from registers reading 0.
fn configure_from_zero(w: [u16; 3]) -> Vec<T> {
    let mut v = rmw(0, 0, w[0]);
    v.extend(rmw(1, 0, w[1]));
    v.extend(rmw(2, 0, w[2]));
    v
}

fn default_words() -> [u16; 3] {
    // Config::default(): GAIN 7, HALLCONF 0xC, RES 2/2/2, OSR 1, OSR2 0, DIG_FILT 3,
    // burst every 20 ms of x, y, z, t.
    words(7, 0xC, [2, 2, 2], 1, 0, 3, 1, 0xF)
}

#[test]
fn default_register_words_are_the_datasheet_layout() {
    assert_eq!(default_words(), [0x007C, 0x03C1, 0x054D]);
}

#[test]
fn nop_exit_and_status_decoding() {
    let mut dev = new_i2c(&[
        T::write_read(ADDR, vec![0x00], vec![0x00]),
        T::write_read(ADDR, vec![0x80], vec![0x00]),
    ]);
    assert_eq!(dev.nop().unwrap(), Status(0x00));
    dev.exit().unwrap();
    assert_eq!(dev.mode(), Mode::Idle);
    destroy(dev);

    let s = Status(0b1011_1111);
    assert!(s.burst() && !s.woc() && s.single() && s.error() && s.sed() && s.reset());
    assert_eq!(s.d(), 3);
    assert_eq!(s.data_bytes(), 8);
    assert_eq!(Status(0x00).data_bytes(), 2);
}

#[test]
fn init_exits_resets_confirms_rs_and_configures() {
    let mut tx = vec![
        T::write_read(ADDR, vec![0x80], vec![0x04]), // EX (power-on RS pending is fine)
        T::write_read(ADDR, vec![0xF0], vec![0x00]), // RT
        T::write_read(ADDR, vec![0x00], vec![0x04]), // NOP: RS confirms the reset
    ];
    tx.extend(configure_from_zero(default_words()));
    let mut dev = new_i2c(&tx);
    let mut delay = CheckedDelay::new(&[D::delay_us(2_000)]);
    dev.init(Config::default(), &mut delay).unwrap();
    assert!(!dev.needs_reconfigure());
    assert_eq!(dev.mode(), Mode::Idle);
    delay.done();
    destroy(dev);
}

#[test]
fn memory_recall_and_store() {
    let mut dev = configured(
        Config::default(),
        default_words(),
        &[
            T::write_read(ADDR, vec![0xE0], vec![0x00]), // HS
            T::write_read(ADDR, vec![0xD0], vec![0x00]), // HR
            T::write_read(ADDR, vec![0xD0], vec![0x10]), // HR rejected
        ],
    );
    dev.memory_store().unwrap();
    assert!(!dev.needs_reconfigure());
    dev.memory_recall().unwrap();
    assert!(dev.needs_reconfigure());
    assert!(matches!(dev.memory_recall(), Err(Error::Chip(s)) if s.error()));
    destroy(dev);
}

#[test]
fn reset_not_confirmed_without_rs() {
    let mut dev = new_i2c(&[
        T::write_read(ADDR, vec![0xF0], vec![0x00]),
        T::write_read(ADDR, vec![0x00], vec![0x00]),
    ]);
    match dev.reset(&mut NoopDelay) {
        Err(Error::ResetNotConfirmed(s)) => assert_eq!(s, Status(0x00)),
        other => panic!("{other:?}"),
    }
    assert!(dev.needs_reconfigure());
    destroy(dev);
}

#[test]
fn configure_preserves_reserved_bits_and_clears_tcmp() {
    // reg0 reads 0x1234 (reserved bits 15:9 = 0x1200 kept, old gain/hallconf replaced),
    // reg1 reads 0x6400 (COMM_MODE bits kept, TCMP_EN bit 10 cleared),
    // reg2 reads 0xE000 (reserved bits 15:13 kept).
    let w = default_words();
    let mut tx = rmw(0, 0x1234, 0x1200 | w[0]);
    tx.extend(rmw(1, 0x6400, 0x6000 | w[1]));
    tx.extend(rmw(2, 0xE000, 0xE000 | w[2]));
    // A fresh driver does not know the mode; configure leaves it with EX first.
    let mut with_ex = vec![T::write_read(ADDR, vec![0x80], vec![0x00])];
    with_ex.extend(tx);
    let mut dev = new_i2c(&with_ex);
    dev.configure(Config::default()).unwrap();
    destroy(dev);
}

#[test]
fn read_back_mismatch_is_reported() {
    let mut dev = new_i2c(&[wr(1, 0x03C1), rr(1, 0x00, 0x03C0)]);
    match dev.write_register(1, 0x03C1) {
        Err(Error::ReadBack {
            register,
            wrote,
            read,
        }) => {
            assert_eq!((register, wrote, read), (1, 0x03C1, 0x03C0))
        }
        other => panic!("{other:?}"),
    }
    destroy(dev);
}

#[test]
fn register_address_out_of_range_sends_nothing() {
    let mut dev = new_i2c(&[]);
    assert!(matches!(
        dev.read_register(0x40),
        Err(Error::InvalidConfig(_))
    ));
    assert!(matches!(
        dev.write_register(0x40, 1),
        Err(Error::InvalidConfig(_))
    ));
    destroy(dev);
}

#[test]
fn invalid_configs_are_rejected_before_any_traffic() {
    let mut dev = new_i2c(&[]);
    let forbidden = [(0, 0), (0, 1), (1, 0)];
    for (osr, dig_filt) in forbidden {
        let c = Config {
            osr,
            dig_filt,
            ..Config::default()
        };
        assert!(
            matches!(dev.configure(c), Err(Error::InvalidConfig(_))),
            "{osr}/{dig_filt}"
        );
    }
    let c = Config {
        gain_sel: 8,
        ..Config::default()
    };
    assert!(matches!(dev.configure(c), Err(Error::InvalidConfig(_))));
    let c = Config {
        burst_data_rate: 64,
        ..Config::default()
    };
    assert!(matches!(dev.configure(c), Err(Error::InvalidConfig(_))));
    // At HALLCONF 0x0 the 0xC restriction does not apply.
    let c = Config {
        hallconf: HallConf::Hc0,
        osr: 0,
        dig_filt: 0,
        ..Config::default()
    };
    assert!(c.validate().is_ok());
    destroy(dev);
    let mut bad = Mlx90393::new(I2cMock::new(&[]), 0x10);
    assert!(matches!(bad.nop(), Err(Error::InvalidConfig(_))));
    assert!(matches!(
        bad.reset(&mut NoopDelay),
        Err(Error::InvalidConfig(_))
    ));
    destroy(bad);
}

/// A configured driver (from registers reading zero) plus the given exchanges.
fn configured(cfg: Config, w: [u16; 3], more: &[T]) -> Mlx90393<I2cMock> {
    let mut tx = vec![T::write_read(ADDR, vec![0x80], vec![0x00])];
    tx.extend(configure_from_zero(w));
    tx.extend_from_slice(more);
    let mut dev = new_i2c(&tx);
    dev.configure(cfg).unwrap();
    dev
}

#[test]
fn conversion_time_follows_the_datasheet_formula() {
    let c = Config::default();
    // T_CONVM = 67 + 64·2·(2 + 8) = 1347 µs, T_CONVT = 67 + 192 = 259 µs,
    // + 600 µs wake-up, + 2 %: (600 + 3·1347 + 259) · 1.02 = 4998 µs.
    assert_eq!(c.t_conv_magnetic_us(), 1347);
    assert_eq!(c.t_conv_temperature_us(), 259);
    assert_eq!(c.conversion_time_us(Axes::XYZT), 4998);
    assert_eq!(c.conversion_time_us(Axes::Z), (600 + 1347) * 102 / 100);
    // OSR 3: the per-axis times of the datasheet table (1.6, 2.1, 3.1, 5.2 ms for
    // DIG_FILT 0..3).
    for (f, ms) in [(0u8, 1.603), (1, 2.115), (2, 3.139), (3, 5.187)] {
        let c = Config {
            osr: 3,
            dig_filt: f,
            ..Config::default()
        };
        assert!((f64::from(c.t_conv_magnetic_us()) / 1000.0 - ms).abs() < 1e-9);
    }
    // Burst period: BURST_DATA_RATE × 20 ms, never shorter than a conversion.
    assert_eq!(c.burst_period_us(), 20_000);
    let fast = Config {
        burst_data_rate: 0,
        ..c
    };
    assert_eq!(fast.burst_period_us(), 4998);
    let slow = Config {
        burst_data_rate: 63,
        ..c
    };
    assert_eq!(slow.burst_period_us(), 1_260_000);
}

fn rm_response(status: u8, t: u16, x: u16, y: u16, z: u16) -> Vec<u8> {
    let mut v = vec![status];
    for w in [t, x, y, z] {
        v.extend_from_slice(&w.to_be_bytes());
    }
    v
}

#[test]
fn single_measurement_sm_wait_rm() {
    let more = [
        T::write_read(ADDR, vec![0x3F], vec![0x20]),
        T::write_read(
            ADDR,
            vec![0x4F],
            rm_response(0x03, 46244, 32768 + 100, 32768 - 200, 32768 + 3000),
        ),
    ];
    let mut dev = configured(Config::default(), default_words(), &more);
    let mut delay = CheckedDelay::new(&[D::delay_us(4998)]);
    let m = dev.measure(Axes::XYZT, &mut delay).unwrap();
    delay.done();
    assert_eq!(m.raw_t, Some(46244));
    assert_eq!(m.counts(0), Some(100));
    assert_eq!(m.counts(1), Some(-200));
    assert_eq!(m.counts(2), Some(3000));
    // GAIN 7, RES 2: XY 0.150·4 = 0.600 µT/LSB, Z 0.242·4 = 0.968 µT/LSB.
    let b = m.field_ut().unwrap();
    assert!((b[0] - 60.0).abs() < 1e-9, "{b:?}");
    assert!((b[1] + 120.0).abs() < 1e-9, "{b:?}");
    assert!((b[2] - 2904.0).abs() < 1e-9, "{b:?}");
    assert!((m.temperature_c().unwrap() - 25.0).abs() < 1e-12);
    assert_eq!(dev.mode(), Mode::Idle);
    destroy(dev);
}

#[test]
fn single_measurement_of_a_subset_reads_only_those_words() {
    // RM with zyxt = 0b1010 (z and x): D = 1, four data bytes, x first then z.
    let more = [
        T::write_read(ADDR, vec![0x3A], vec![0x20]),
        T::write_read(ADDR, vec![0x4A], vec![0x01, 0x80, 0x0A, 0x7F, 0xF6]),
    ];
    let mut dev = configured(Config::default(), default_words(), &more);
    dev.start_single(Axes::from_bits(0b1010).unwrap()).unwrap();
    let m = dev
        .read_measurement(Axes::from_bits(0b1010).unwrap())
        .unwrap();
    assert_eq!(m.raw, [Some(0x800A), None, Some(0x7FF6)]);
    assert_eq!((m.counts(0), m.counts(2)), (Some(10), Some(-10)));
    assert_eq!(m.raw_t, None);
    assert!(m.field_ut().is_none());
    destroy(dev);
}

#[test]
fn burst_mode_sb_rm_ex() {
    let more = [
        T::write_read(ADDR, vec![0x1F], vec![0x80]),
        T::write_read(
            ADDR,
            vec![0x4F],
            rm_response(0x83, 46244 + 452, 32768, 32768, 32768 - 1),
        ),
        T::write_read(
            ADDR,
            vec![0x4F],
            rm_response(0x83, 46244 - 904, 32769, 32767, 32768),
        ),
        T::write_read(ADDR, vec![0x80], vec![0x00]),
    ];
    let mut dev = configured(Config::default(), default_words(), &more);
    dev.start_burst().unwrap();
    assert_eq!(dev.mode(), Mode::Burst(Axes::XYZT));
    assert_eq!(dev.burst_period_us(), 20_000);
    let m1 = dev.read_measurement(Axes::XYZT).unwrap();
    assert!((m1.temperature_c().unwrap() - 35.0).abs() < 1e-9);
    assert_eq!(m1.counts(2), Some(-1));
    let m2 = dev.read_measurement(Axes::XYZT).unwrap();
    assert!((m2.temperature_c().unwrap() - 5.0).abs() < 1e-9);
    assert_eq!((m2.counts(0), m2.counts(1)), (Some(1), Some(-1)));
    assert_eq!(dev.mode(), Mode::Burst(Axes::XYZT));
    dev.exit().unwrap();
    assert_eq!(dev.mode(), Mode::Idle);
    destroy(dev);
}

#[test]
fn burst_mode_lost_is_reported() {
    let more = [
        T::write_read(ADDR, vec![0x1F], vec![0x80]),
        T::write_read(ADDR, vec![0x4F], rm_response(0x03, 0, 0, 0, 0)),
    ];
    let mut dev = configured(Config::default(), default_words(), &more);
    dev.start_burst().unwrap();
    match dev.read_measurement(Axes::XYZT) {
        Err(Error::ModeNotEntered {
            mode: "burst",
            status,
        }) => assert_eq!(status, Status(0x03)),
        other => panic!("{other:?}"),
    }
    assert_eq!(dev.mode(), Mode::Unknown);
    destroy(dev);
}

#[test]
fn sm_without_sm_bit_is_reported() {
    let more = [T::write_read(ADDR, vec![0x3F], vec![0x00])];
    let mut dev = configured(Config::default(), default_words(), &more);
    assert!(matches!(
        dev.start_single(Axes::XYZT),
        Err(Error::ModeNotEntered { mode: "single", .. })
    ));
    destroy(dev);
}

#[test]
fn nack_is_an_i2c_error_and_the_next_start_exits_first() {
    let nack = ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address);
    let more = [
        T::write_read(ADDR, vec![0x3F], vec![0x00]).with_error(nack),
        // Mode unknown after the failure: EX, then SM again.
        T::write_read(ADDR, vec![0x80], vec![0x00]),
        T::write_read(ADDR, vec![0x3F], vec![0x20]),
    ];
    let mut dev = configured(Config::default(), default_words(), &more);
    match dev.start_single(Axes::XYZT) {
        Err(Error::I2c(e)) => assert_eq!(e, nack),
        other => panic!("{other:?}"),
    }
    assert_eq!(dev.mode(), Mode::Unknown);
    dev.start_single(Axes::XYZT).unwrap();
    destroy(dev);
}

#[test]
fn error_bit_on_early_read_is_a_chip_error() {
    let more = [
        T::write_read(ADDR, vec![0x3F], vec![0x20]),
        T::write_read(ADDR, vec![0x4F], rm_response(0x33, 0, 0, 0, 0)),
    ];
    let mut dev = configured(Config::default(), default_words(), &more);
    dev.start_single(Axes::XYZT).unwrap();
    match dev.read_measurement(Axes::XYZT) {
        Err(Error::Chip(s)) => assert!(s.error() && s.single()),
        other => panic!("{other:?}"),
    }
    destroy(dev);
}

#[test]
fn short_response_is_a_length_error() {
    // Status announces D = 2 (6 bytes) where 8 were requested.
    let more = [
        T::write_read(ADDR, vec![0x3F], vec![0x20]),
        T::write_read(ADDR, vec![0x4F], rm_response(0x02, 0, 0, 0, 0)),
    ];
    let mut dev = configured(Config::default(), default_words(), &more);
    dev.start_single(Axes::XYZT).unwrap();
    match dev.read_measurement(Axes::XYZT) {
        Err(Error::ResponseLength {
            expected, reported, ..
        }) => {
            assert_eq!((expected, reported), (8, 6))
        }
        other => panic!("{other:?}"),
    }
    destroy(dev);
}

#[test]
fn nack_mid_read_is_an_i2c_error() {
    let nack = ErrorKind::NoAcknowledge(NoAcknowledgeSource::Data);
    let more = [
        T::write_read(ADDR, vec![0x3F], vec![0x20]),
        T::write_read(ADDR, vec![0x4F], rm_response(0x03, 0, 0, 0, 0)).with_error(nack),
    ];
    let mut dev = configured(Config::default(), default_words(), &more);
    dev.start_single(Axes::XYZT).unwrap();
    assert!(matches!(dev.read_measurement(Axes::XYZT), Err(Error::I2c(e)) if e == nack));
    destroy(dev);
}

#[test]
fn unexpected_reset_triggers_reconfiguration_before_the_next_measurement() {
    let w = default_words();
    let mut more = vec![
        T::write_read(ADDR, vec![0x3F], vec![0x20]),
        // The chip browned out: RS set, data meaningless.
        T::write_read(ADDR, vec![0x4F], rm_response(0x07, 0, 0, 0, 0)),
        // Next start: EX (mode unknown), registers back at their stored values (zero
        // here) are rewritten, then SM.
        T::write_read(ADDR, vec![0x80], vec![0x00]),
    ];
    more.extend(configure_from_zero(w));
    more.push(T::write_read(ADDR, vec![0x3F], vec![0x20]));
    let mut dev = configured(Config::default(), w, &more);
    dev.start_single(Axes::XYZT).unwrap();
    match dev.read_measurement(Axes::XYZT) {
        Err(Error::UnexpectedReset(s)) => assert!(s.reset()),
        other => panic!("{other:?}"),
    }
    assert!(dev.needs_reconfigure());
    dev.start_single(Axes::XYZT).unwrap();
    assert!(!dev.needs_reconfigure());
    destroy(dev);
}

/// Raw word for signed `counts` in the format of `res` (datasheet data format).
fn encode(counts: i32, res: u16) -> u16 {
    match res {
        0 | 1 => (counts as i16) as u16,
        2 => (counts + 32768) as u16,
        _ => (counts + 16384) as u16,
    }
}

fn resolution(r: u16) -> Resolution {
    [
        Resolution::Res0,
        Resolution::Res1,
        Resolution::Res2,
        Resolution::Res3,
    ][r as usize]
}

#[test]
fn every_gain_res_and_hallconf_scales_positive_and_negative_fields() {
    // Distinct values per axis catch swapped axes; negatives at RES 0/1 catch the
    // two's-complement bug (a negative count read as unsigned is off by 65536 LSB).
    let counts = [1234i32, -2345, -7];
    for hc in [0xCu16, 0x0] {
        for gain in 0..8u16 {
            for res in 0..4u16 {
                let cfg = Config {
                    gain_sel: gain as u8,
                    hallconf: if hc == 0xC {
                        HallConf::HcC
                    } else {
                        HallConf::Hc0
                    },
                    res: [resolution(res); 3],
                    ..Config::default()
                };
                let w = words(gain, hc, [res; 3], 1, 0, 3, 1, 0xF);
                let raw = counts.map(|c| encode(c, res));
                let more = [
                    T::write_read(ADDR, vec![0x3E], vec![0x20]),
                    T::write_read(ADDR, vec![0x4E], {
                        let mut v = vec![0x02];
                        for r in raw {
                            v.extend_from_slice(&r.to_be_bytes());
                        }
                        v
                    }),
                ];
                let mut dev = configured(cfg, w, &more);
                let m = dev.measure(Axes::XYZ, &mut NoopDelay).unwrap();
                let (xy, z) = if hc == 0xC {
                    TABLE_C[gain as usize]
                } else {
                    (
                        0.196 * GAIN_RATIO[gain as usize],
                        0.316 * GAIN_RATIO[gain as usize],
                    )
                };
                let scale = f64::from(1u32 << res);
                let want = [
                    f64::from(counts[0]) * xy * scale,
                    f64::from(counts[1]) * xy * scale,
                    f64::from(counts[2]) * z * scale,
                ];
                let got = m.field_ut().unwrap();
                for i in 0..3 {
                    // HALLCONF 0 entries are rounded to 3 decimals in the driver table.
                    let tol = if hc == 0xC {
                        1e-9
                    } else {
                        6e-4 * f64::from(counts[i].abs()) * scale
                    };
                    assert!(
                        (got[i] - want[i]).abs() <= tol,
                        "hc {hc:X} gain {gain} res {res} axis {i}: {} vs {}",
                        got[i],
                        want[i]
                    );
                    assert_eq!(got[i].signum(), want[i].signum());
                }
                assert!(!m.saturated());
                destroy(dev);
            }
        }
    }
}

#[test]
fn saturation_is_flagged_at_the_format_limits() {
    let c = Config::default();
    let m = |res: Resolution, raw: u16| whiskerd::sensor::mlx90393::Measurement {
        status: Status(0x02),
        raw_t: None,
        raw: [
            Some(raw),
            Some(encode(0, res as u16)),
            Some(encode(0, res as u16)),
        ],
        res: [res; 3],
        sens_ut: [c.sensitivity(0); 3],
    };
    assert!(m(Resolution::Res0, 0x7FFF).saturated());
    assert!(m(Resolution::Res1, 0x8000).saturated());
    assert!(!m(Resolution::Res0, 0x7FFE).saturated());
    assert!(m(Resolution::Res2, 0xFFFF).saturated());
    assert!(m(Resolution::Res2, 0x0000).saturated());
    assert!(!m(Resolution::Res2, 0x8000).saturated());
    assert!(m(Resolution::Res3, 0x7FFF).saturated());
    assert!(!m(Resolution::Res3, 0x4000).saturated());
}

#[test]
fn mux_selects_the_channel_once_and_again_after_errors() {
    let nack = ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address);
    let mock = I2cMock::new(&[
        T::write(0x70, vec![0x04]), // channel 2
        T::write_read(0x0C, vec![0x00], vec![0x00]),
        T::write_read(0x0C, vec![0x00], vec![0x00]), // no reselect
        T::write(0x70, vec![0x08]),                  // channel 3
        T::write_read(0x0C, vec![0x00], vec![0x00]).with_error(nack),
        T::write(0x70, vec![0x08]), // selection forgotten after the error
        T::write_read(0x0C, vec![0x00], vec![0x00]),
        T::write(0x70, vec![0x00]), // switching muxes: disconnect the first one
        T::write(0x71, vec![0x01]).with_error(nack), // second mux NACKs once
        T::write(0x71, vec![0x01]),
        T::write_read(0x0D, vec![0x80], vec![0x00]),
    ]);
    let bus = SharedBus::new(mock);
    let ch = |address, channel| Some(MuxChannel { address, channel });
    let mut a = Mlx90393::new(bus.device(ch(0x70, 2)), 0x0C);
    let mut b = Mlx90393::new(bus.device(ch(0x70, 3)), 0x0C);
    let mut c = Mlx90393::new(bus.device(ch(0x71, 0)), 0x0D);
    a.nop().unwrap();
    a.nop().unwrap();
    assert!(matches!(b.nop(), Err(Error::I2c(e)) if e == nack));
    b.nop().unwrap();
    assert!(matches!(c.exit(), Err(Error::I2c(_))));
    c.exit().unwrap();
    assert_eq!(bus.mux_selections(), 4);
    drop((a, b, c));
    bus.with_raw(|m| m.done());
}

#[test]
fn tca9548a_driver() {
    let mock = I2cMock::new(&[
        T::write(0x72, vec![0x08]),
        T::read(0x72, vec![0x08]),
        T::write(0x72, vec![0x81]),
        T::read(0x72, vec![0x80]),
    ]);
    let mut mux = Tca9548a::new(mock, 0x72);
    mux.select(3).unwrap();
    assert_eq!(mux.channels().unwrap(), 0x08);
    assert!(matches!(
        mux.set_channels_verified(0x81),
        Err(tca9548a::Error::ReadBack {
            wrote: 0x81,
            read: 0x80
        })
    ));
    assert!(matches!(mux.select(8), Err(tca9548a::Error::Invalid(_))));
    mux.destroy().done();
    let mut bad = Tca9548a::new(I2cMock::new(&[]), 0x69);
    assert!(matches!(bad.select(0), Err(tca9548a::Error::Invalid(_))));
    bad.destroy().done();
}
