//! Conformance of the emulated MLX90393 / TCA9548A with the datasheet: byte-exact
//! command/response exchanges through the `embedded_hal::i2c::I2c` trait, including
//! the error responses, timing, data encodings and injected faults.
//! Expected words are computed by hand from the datasheet (comments show the sums).

use std::sync::Arc;

use embedded_hal::i2c::{I2c, NoAcknowledgeSource};
use hil::i2c::{BusError, ChipHandle, EmulatedBus, SetupError, SimClock};

const A: u8 = 0x0C;

fn bus() -> (EmulatedBus, SimClock, ChipHandle) {
    let clock = SimClock::new();
    let mut bus = EmulatedBus::new(Arc::new(clock.clone()));
    let chip = bus.add_chip(None, A).unwrap();
    (bus, clock, chip)
}

fn x(bus: &mut EmulatedBus, addr: u8, cmd: &[u8], n: usize) -> Result<Vec<u8>, BusError> {
    let mut r = vec![0u8; n];
    bus.write_read(addr, cmd, &mut r)?;
    Ok(r)
}

fn ok(bus: &mut EmulatedBus, cmd: &[u8], n: usize) -> Vec<u8> {
    x(bus, A, cmd, n).unwrap()
}

const NACK: BusError = BusError::Nack(NoAcknowledgeSource::Address);

#[test]
fn power_on_reports_rs_once_then_plain_status() {
    let (mut b, _, _) = bus();
    assert_eq!(ok(&mut b, &[0x00], 1), [0x04]);
    assert_eq!(ok(&mut b, &[0x00], 1), [0x00]);
}

#[test]
fn register_read_write_and_protection() {
    let (mut b, _, chip) = bus();
    ok(&mut b, &[0x00], 1);
    // RR 0: GAIN_SEL 7, HALLCONF 0xC.
    assert_eq!(ok(&mut b, &[0x50, 0x00], 3), [0x00, 0x00, 0x7C]);
    // WR 2 = 0x054D, read back.
    assert_eq!(ok(&mut b, &[0x60, 0x05, 0x4D, 0x08], 1), [0x00]);
    assert_eq!(ok(&mut b, &[0x50, 0x08], 3), [0x00, 0x05, 0x4D]);
    assert_eq!(chip.register(2), 0x054D);
    // The maker's area 0x20–0x3F reads but does not write.
    assert_eq!(ok(&mut b, &[0x50, 0x21 << 2], 3), [0x00, 0xA5, 0x21]);
    assert_eq!(ok(&mut b, &[0x60, 0x00, 0x01, 0x20 << 2], 1), [0x10]);
    assert_eq!(chip.register(0x20), 0xA520);
    // Malformed commands: RR without address, WR too short, unknown opcode.
    assert_eq!(ok(&mut b, &[0x50], 1), [0x10]);
    assert_eq!(ok(&mut b, &[0x60, 0x00, 0x08], 1), [0x10]);
    assert_eq!(ok(&mut b, &[0x90], 1), [0x10]);
}

fn configure_default(b: &mut EmulatedBus) {
    ok(b, &[0x00], 1);
    // OSR 1, DIG_FILT 3, RES 2/2/2; burst every 20 ms of z, y, x, t.
    assert_eq!(ok(b, &[0x60, 0x05, 0x4D, 0x08], 1), [0x00]);
    assert_eq!(ok(b, &[0x60, 0x03, 0xC1, 0x04], 1), [0x00]);
}

#[test]
fn single_measurement_timing_and_res2_encoding() {
    let (mut b, clock, chip) = bus();
    configure_default(&mut b);
    chip.set_field_ut([100.0, -200.0, 3000.0]);
    chip.set_temperature_c(35.0);
    // 400 µs wake-up + 3 × (67 + 64·2·(2 + 8)) + (67 + 192) = 4700 µs.
    assert_eq!(chip.conversion_us(0xF), 4700);
    assert_eq!(ok(&mut b, &[0x3F], 1), [0x20]);
    clock.advance_us(4699);
    // Too early: SM | ERROR | D=3, no data.
    assert_eq!(ok(&mut b, &[0x4F], 9), [0x33, 0, 0, 0, 0, 0, 0, 0, 0]);
    clock.advance_us(1);
    // T = 46244 + 45.2·10 = 46696 = 0xB668; x = 32768 + round(100/0.6) = 0x80A7;
    // y = 32768 + round(−200/0.6) = 0x7EB3; z = 32768 + round(3000/0.968) = 0x8C1B.
    assert_eq!(
        ok(&mut b, &[0x4F], 9),
        [0x03, 0xB6, 0x68, 0x80, 0xA7, 0x7E, 0xB3, 0x8C, 0x1B]
    );
    // The measurement was consumed: idle, reading again is an error.
    assert_eq!(ok(&mut b, &[0x4F], 9)[0], 0x13);
    // RM of axes that were not measured is an error too.
    ok(&mut b, &[0x32], 1);
    clock.advance_us(10_000);
    assert_eq!(ok(&mut b, &[0x4C], 5)[0], 0x31);
    assert_eq!(ok(&mut b, &[0x42], 3), [0x00, 0x80, 0xA7]);
}

#[test]
fn res0_res1_res3_encodings_and_saturation() {
    let (mut b, clock, chip) = bus();
    ok(&mut b, &[0x00], 1);
    let measure = |b: &mut EmulatedBus, reg2: u16| {
        let [h, l] = reg2.to_be_bytes();
        assert_eq!(ok(b, &[0x60, h, l, 0x08], 1), [0x00]);
        ok(b, &[0x3E], 1);
        clock.advance_us(100_000);
        ok(b, &[0x4E], 7)
    };
    chip.set_field_ut([-100.0, -100.0, -5000.0]);
    // OSR 1, DIG_FILT 3; RES x=0, y=3, z=1: word = 0x000D | 3 << 7 | 1 << 9 = 0x038D.
    // x: round(−100/0.150) = −667 → 0xFD65 (two's complement);
    // y: 16384 + round(−100/1.2) = 16301 = 0x3FAD; z: round(−5000/0.484) = −10331 → 0xD7A5.
    assert_eq!(
        measure(&mut b, 0x038D),
        [0x02, 0xFD, 0x65, 0x3F, 0xAD, 0xD7, 0xA5]
    );
    chip.set_field_ut([1e6, -1e6, 1e6]);
    // Saturation: RES 0 → 0x7FFF; RES 3 → 0x0000 (−16384 + 16384); RES 1 → 0x7FFF.
    assert_eq!(
        measure(&mut b, 0x038D),
        [0x02, 0x7F, 0xFF, 0x00, 0x00, 0x7F, 0xFF]
    );
    // RES 2 everywhere: +sat 0xFFFF, −sat 0x0000.
    assert_eq!(
        measure(&mut b, 0x054D),
        [0x02, 0xFF, 0xFF, 0x00, 0x00, 0xFF, 0xFF]
    );
    // HALLCONF 0x0, GAIN_SEL 0: 0.196·5 = 0.98 µT/LSB XY at RES 0.
    chip.set_field_ut([98.0, 0.0, 0.0]);
    assert_eq!(ok(&mut b, &[0x60, 0x00, 0x00, 0x00], 1), [0x00]);
    assert_eq!(measure(&mut b, 0x000D)[1..3], [0x00, 100]);
}

#[test]
fn burst_mode_status_rejections_and_exit() {
    let (mut b, clock, chip) = bus();
    configure_default(&mut b);
    chip.set_field_ut([0.0, 0.0, 0.0]);
    // SB with zyxt = 0 uses BURST_SEL (xyzt).
    assert_eq!(ok(&mut b, &[0x10], 1), [0x80]);
    assert!(chip.in_burst());
    assert_eq!(chip.burst_period_us(), Some(20_000));
    assert_eq!(ok(&mut b, &[0x4F], 9)[0], 0x93);
    clock.advance_us(4700);
    // T at 25 °C = 46244 = 0xB4A4; zero field at RES 2 = 0x8000.
    assert_eq!(
        ok(&mut b, &[0x4F], 9),
        [0x83, 0xB4, 0xA4, 0x80, 0x00, 0x80, 0x00, 0x80, 0x00]
    );
    // Still bursting; SM, SB and WR are rejected while a mode runs.
    assert_eq!(ok(&mut b, &[0x3F], 1), [0x90]);
    assert_eq!(ok(&mut b, &[0x1F], 1), [0x90]);
    assert_eq!(ok(&mut b, &[0x60, 0x00, 0x00, 0x08], 1), [0x90]);
    assert_eq!(ok(&mut b, &[0x80], 1), [0x00]);
    assert!(!chip.in_burst());
    // SB with an empty BURST_SEL and no zyxt is an error.
    assert_eq!(ok(&mut b, &[0x60, 0x00, 0x01, 0x04], 1), [0x00]);
    assert_eq!(ok(&mut b, &[0x10], 1), [0x10]);
}

#[test]
fn reset_nacks_while_busy_then_reports_rs_and_reloads_registers() {
    let (mut b, clock, chip) = bus();
    configure_default(&mut b);
    assert_eq!(ok(&mut b, &[0xF0], 1), [0x00]);
    assert_eq!(x(&mut b, A, &[0x00], 1), Err(NACK));
    clock.advance_us(1_000);
    assert_eq!(ok(&mut b, &[0x00], 1), [0x04]);
    assert_eq!(chip.register(2), 0x0000);
    // HS stores the registers; they survive the next reset. HR recalls them.
    assert_eq!(ok(&mut b, &[0x60, 0x05, 0x4D, 0x08], 1), [0x00]);
    assert_eq!(ok(&mut b, &[0xE0], 1), [0x00]);
    assert_eq!(ok(&mut b, &[0x60, 0x00, 0x00, 0x08], 1), [0x00]);
    assert_eq!(ok(&mut b, &[0xD0], 1), [0x00]);
    assert_eq!(chip.register(2), 0x054D);
    ok(&mut b, &[0xF0], 1);
    clock.advance_us(1_000);
    assert_eq!(ok(&mut b, &[0x00], 1), [0x04]);
    assert_eq!(chip.register(2), 0x054D);
    assert_eq!(chip.counters().resets, 2);
}

#[test]
fn absent_addresses_nack_and_setup_is_checked() {
    let (mut b, _, _) = bus();
    assert_eq!(x(&mut b, 0x0D, &[0x00], 1), Err(NACK));
    assert_eq!(x(&mut b, 0x70, &[0x01], 0), Err(NACK));
    assert_eq!(
        b.add_chip(None, 0x10).unwrap_err(),
        SetupError::BadAddress(0x10)
    );
    assert_eq!(
        b.add_chip(Some(1), 0x0D).unwrap_err(),
        SetupError::BadChannel(Some(1))
    );
    assert!(matches!(
        b.add_chip(None, A),
        Err(SetupError::Duplicate { .. })
    ));
}

#[test]
fn chips_behind_the_mux_answer_only_on_their_channel() {
    let clock = SimClock::new();
    let mut b = EmulatedBus::new(Arc::new(clock)).with_mux(0x70);
    let c1 = b.add_chip(Some(1), A).unwrap();
    let _c2 = b.add_chip(Some(2), A).unwrap();
    assert_eq!(x(&mut b, A, &[0x00], 1), Err(NACK));
    b.write(0x70, &[0x02]).unwrap();
    let mut ctl = [0u8; 1];
    b.read(0x70, &mut ctl).unwrap();
    assert_eq!(ctl, [0x02]);
    assert_eq!(x(&mut b, A, &[0x00], 1).unwrap(), [0x04]);
    assert_eq!(c1.counters().transactions, 1);
    // Both channels connected: two chips answer 0x0C.
    b.write(0x70, &[0x06]).unwrap();
    assert_eq!(x(&mut b, A, &[0x00], 1), Err(BusError::Collision(A)));
    b.write(0x70, &[0x04]).unwrap();
    assert_eq!(x(&mut b, A, &[0x00], 1).unwrap(), [0x04]);
    assert_eq!(b.mux().unwrap().writes, 3);
}

#[test]
fn injected_faults() {
    let (mut b, clock, chip) = bus();
    configure_default(&mut b);
    // A NACK burst of three transactions.
    chip.nack_next(3);
    for _ in 0..3 {
        assert_eq!(x(&mut b, A, &[0x00], 1), Err(NACK));
    }
    assert_eq!(ok(&mut b, &[0x00], 1), [0x00]);
    // ERROR on the next response, command not executed.
    chip.error_next(1);
    assert_eq!(ok(&mut b, &[0x3F], 1), [0x10]);
    assert_eq!(ok(&mut b, &[0x3F], 1), [0x20]);
    clock.advance_us(5_000);
    chip.set_field_ut([60.0, 0.0, 0.0]);
    let first = ok(&mut b, &[0x4F], 9);
    // Stuck data: the field changes, the words do not.
    chip.set_stuck(true);
    chip.set_field_ut([600.0, -600.0, 0.0]);
    ok(&mut b, &[0x3F], 1);
    clock.advance_us(5_000);
    assert_eq!(ok(&mut b, &[0x4F], 9), first);
    chip.set_stuck(false);
    // A spontaneous reset: RS in the next status, registers back at power-on values.
    chip.spontaneous_reset();
    clock.advance_us(1_000);
    assert_eq!(ok(&mut b, &[0x00], 1), [0x04]);
    assert_eq!(chip.register(2), 0);
    // Disconnected.
    chip.set_absent(true);
    assert_eq!(x(&mut b, A, &[0x00], 1), Err(NACK));
    let c = chip.counters();
    assert_eq!(c.nacks, 4);
    assert_eq!(c.resets, 1);
}
