//! An emulated Melexis MLX90393, written from the datasheet independently of the
//! daemon's driver (a real chip knows nothing of its driver).
//!
//! Behaviour:
//! - Commands: NOP, SB, SW, SM, RM, RR, WR, EX, HR, HS, RT (first byte; measurement
//!   commands carry `zyxt` in the low nibble). Unknown commands or bad lengths set ERROR.
//! - Status byte: BURST (bit 7), WOC (6), SM (5) mode bits as they are after the command,
//!   ERROR (4), SED (3, never set here), RS (2: set in the first response after a reset,
//!   then cleared), D1:D0 = (data bytes − 2) / 2 for RM and RR, 0 otherwise.
//! - Conversion time before data is ready: wake-up + one T_CONVM =
//!   67 + 64·2^OSR·(2 + 2^DIG_FILT) µs per magnetic axis + T_CONVT = 67 + 192·2^OSR2 µs.
//!   RM before that sets ERROR (data not ready) and keeps the measurement running.
//! - Burst: conversions every max(BURST_DATA_RATE × 20 ms, conversion time).
//! - Data: counts = round(B / sensitivity) with the datasheet table (GAIN_SEL, HALLCONF,
//!   RES; XY and Z differ), saturated at the format limits; RES 0/1 two's complement,
//!   RES 2 offset 32768, RES 3 offset 16384. Temperature 46244 + 45.2·(T − 25 °C).
//! - The field is sampled when the data is read (as if the conversion ended then).
//! - After RT the chip is busy for [`RESET_BUSY_US`] and NACKs.
//! - Volatile registers 0x00–0x1F are writable (0x20–0x3F are the maker's area,
//!   read-only); power-on and RT load them from the non-volatile copy (HS stores it).

use std::sync::{Arc, Mutex, MutexGuard};

/// How long the chip NACKs after RT [µs].
pub const RESET_BUSY_US: u64 = 1_000;
/// Wake-up time before the first conversion [µs].
pub const WAKE_US: u64 = 400;

const XY_Z_SENS_C: [(f64, f64); 8] = [
    (0.751, 1.210),
    (0.601, 0.968),
    (0.451, 0.726),
    (0.376, 0.605),
    (0.300, 0.484),
    (0.250, 0.403),
    (0.200, 0.323),
    (0.150, 0.242),
];
/// HALLCONF 0x0: 0.196 / 0.316 µT/LSB at the lowest gain, times the gain ratio.
const GAIN_RATIO: [f64; 8] = [5.0, 4.0, 3.0, 2.5, 2.0, 5.0 / 3.0, 4.0 / 3.0, 1.0];

/// Power-on content of the volatile registers (GAIN_SEL 7, HALLCONF 0xC, the rest 0;
/// a few constants in the maker's area).
fn factory_registers() -> [u16; 64] {
    let mut r = [0u16; 64];
    r[0] = 0x007C;
    for (i, v) in r.iter_mut().enumerate().skip(0x20) {
        *v = 0xA500 | i as u16;
    }
    r
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ChipMode {
    Idle,
    Single { axes: u8, start_us: u64 },
    Burst { axes: u8, start_us: u64 },
    WakeOnChange,
}

/// Faults to inject (set through [`ChipHandle`]).
#[derive(Debug, Clone, Default)]
pub struct Faults {
    /// NACK the next n transactions addressed to the chip.
    pub nack_next: u32,
    /// Set ERROR in the next n responses (the command is then not executed).
    pub error_next: u32,
    /// Data words frozen at their last value (a stuck ADC / frozen chip).
    pub stuck: bool,
    /// The chip is disconnected: every transaction NACKs.
    pub absent: bool,
}

/// Transaction counters for tests and telemetry.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ChipCounters {
    /// Transactions addressed to the chip (including NACKed ones).
    pub transactions: u64,
    /// Transactions NACKed.
    pub nacks: u64,
    /// Responses with ERROR set.
    pub errors: u64,
    /// Resets (RT, spontaneous).
    pub resets: u64,
    /// RM responses that carried data.
    pub data_reads: u64,
}

#[derive(Debug)]
pub(crate) struct ChipState {
    regs: [u16; 64],
    nvm: [u16; 64],
    mode: ChipMode,
    rs_pending: bool,
    busy_until_us: u64,
    last_words: Option<[u16; 4]>,
    field_ut: [f64; 3],
    temperature_c: f64,
    faults: Faults,
    counters: ChipCounters,
}

/// The world's and the test's handle to one emulated chip.
#[derive(Debug, Clone)]
pub struct ChipHandle {
    pub(crate) state: Arc<Mutex<ChipState>>,
    address: u8,
    channel: Option<u8>,
}

impl ChipHandle {
    pub(crate) fn new(address: u8, channel: Option<u8>) -> Self {
        let regs = factory_registers();
        ChipHandle {
            state: Arc::new(Mutex::new(ChipState {
                regs,
                nvm: regs,
                mode: ChipMode::Idle,
                rs_pending: true, // power-on reset
                busy_until_us: 0,
                last_words: None,
                field_ut: [0.0; 3],
                temperature_c: 25.0,
                faults: Faults::default(),
                counters: ChipCounters::default(),
            })),
            address,
            channel,
        }
    }

    pub(crate) fn lock(&self) -> MutexGuard<'_, ChipState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// 7-bit address.
    pub fn address(&self) -> u8 {
        self.address
    }
    /// Mux channel, if behind the switch.
    pub fn channel(&self) -> Option<u8> {
        self.channel
    }
    /// Sets the magnetic field at the chip, in the chip's axes [µT].
    pub fn set_field_ut(&self, b: [f64; 3]) {
        self.lock().field_ut = b;
    }
    /// The field currently applied [µT].
    pub fn field_ut(&self) -> [f64; 3] {
        self.lock().field_ut
    }
    /// Sets the die temperature [°C].
    pub fn set_temperature_c(&self, t: f64) {
        self.lock().temperature_c = t;
    }
    /// NACK the next `n` transactions (a burst of bus errors).
    pub fn nack_next(&self, n: u32) {
        self.lock().faults.nack_next = n;
    }
    /// Set ERROR in the next `n` responses.
    pub fn error_next(&self, n: u32) {
        self.lock().faults.error_next = n;
    }
    /// Freeze (or unfreeze) the data words.
    pub fn set_stuck(&self, stuck: bool) {
        self.lock().faults.stuck = stuck;
    }
    /// Disconnect (or reconnect) the chip.
    pub fn set_absent(&self, absent: bool) {
        self.lock().faults.absent = absent;
    }
    /// A spontaneous reset (brown-out): registers reload, mode idle, RS reported in the
    /// next response. Takes effect at once (no busy period).
    pub fn spontaneous_reset(&self) {
        let mut st = self.lock();
        st.reset(0);
        st.busy_until_us = 0;
    }
    /// A volatile register's content (inspection, no bus traffic).
    pub fn register(&self, addr: u8) -> u16 {
        self.lock().regs[usize::from(addr & 0x3F)]
    }
    /// Counters.
    pub fn counters(&self) -> ChipCounters {
        self.lock().counters.clone()
    }
    /// Whether the chip is in burst mode.
    pub fn in_burst(&self) -> bool {
        matches!(self.lock().mode, ChipMode::Burst { .. })
    }
}

/// Result of a transaction attempt on the chip.
pub(crate) enum Access {
    /// The chip NACKs its address.
    Nack,
    /// The chip answers; a following read returns these bytes.
    Response(Vec<u8>),
}

impl ChipState {
    fn reset(&mut self, now_us: u64) {
        self.regs = self.nvm;
        self.mode = ChipMode::Idle;
        self.rs_pending = true;
        self.busy_until_us = now_us + RESET_BUSY_US;
        self.last_words = None;
        self.counters.resets += 1;
    }

    fn bits(&self, reg: usize, shift: u32, width: u32) -> u32 {
        (u32::from(self.regs[reg]) >> shift) & ((1 << width) - 1)
    }
    fn gain_sel(&self) -> usize {
        self.bits(0, 4, 3) as usize
    }
    fn hallconf(&self) -> u32 {
        self.bits(0, 0, 4)
    }
    fn burst_rate(&self) -> u64 {
        u64::from(self.bits(1, 0, 6))
    }
    fn burst_sel(&self) -> u8 {
        self.bits(1, 6, 4) as u8
    }
    fn osr(&self) -> u32 {
        self.bits(2, 0, 2)
    }
    fn dig_filt(&self) -> u32 {
        self.bits(2, 2, 3)
    }
    fn res(&self, axis: usize) -> u32 {
        self.bits(2, 5 + 2 * axis as u32, 2)
    }
    fn osr2(&self) -> u32 {
        self.bits(2, 11, 2)
    }

    /// Time from start to data ready for the channels `zyxt` [µs].
    pub(crate) fn conversion_us(&self, zyxt: u8) -> u64 {
        let per_axis = 67 + 64 * (1u64 << self.osr()) * (2 + (1u64 << self.dig_filt()));
        let n_mag = u64::from((zyxt & 0xE).count_ones());
        let t = if zyxt & 1 != 0 {
            67 + 192 * (1u64 << self.osr2())
        } else {
            0
        };
        WAKE_US + n_mag * per_axis + t
    }

    fn burst_period_us(&self, zyxt: u8) -> u64 {
        (self.burst_rate() * 20_000).max(self.conversion_us(zyxt))
    }

    fn sensitivity(&self, axis: usize) -> f64 {
        let g = self.gain_sel();
        let (xy, z) = if self.hallconf() == 0x0 {
            (0.196 * GAIN_RATIO[g], 0.316 * GAIN_RATIO[g])
        } else {
            XY_Z_SENS_C[g]
        };
        let base = if axis == 2 { z } else { xy };
        base * f64::from(1u32 << self.res(axis))
    }

    fn encode_axis(&self, axis: usize) -> u16 {
        let counts = (self.field_ut[axis] / self.sensitivity(axis)).round();
        let counts = if counts.is_nan() { 0.0 } else { counts };
        match self.res(axis) {
            0 | 1 => counts.clamp(-32768.0, 32767.0) as i16 as u16,
            2 => (counts.clamp(-32768.0, 32767.0) + 32768.0) as u16,
            _ => (counts.clamp(-16384.0, 16383.0) + 16384.0) as u16,
        }
    }

    fn encode_temperature(&self) -> u16 {
        let w = (46244.0 + 45.2 * (self.temperature_c - 25.0)).round();
        if w.is_nan() {
            0
        } else {
            w.clamp(0.0, 65535.0) as u16
        }
    }

    fn mode_bits(&self) -> u8 {
        match self.mode {
            ChipMode::Idle => 0,
            ChipMode::Single { .. } => 0x20,
            ChipMode::Burst { .. } => 0x80,
            ChipMode::WakeOnChange => 0x40,
        }
    }

    /// Status byte after a command; consumes a pending RS.
    fn status(&mut self, error: bool, d: u8) -> u8 {
        let mut s = self.mode_bits() | (d & 3);
        if error {
            s |= 0x10;
            self.counters.errors += 1;
        }
        if self.rs_pending {
            s |= 0x04;
            self.rs_pending = false;
        }
        s
    }

    /// Handles one transaction's write phase.
    pub(crate) fn access(&mut self, now_us: u64, command: Option<&[u8]>) -> Access {
        self.counters.transactions += 1;
        if self.faults.absent || now_us < self.busy_until_us {
            self.counters.nacks += 1;
            return Access::Nack;
        }
        if self.faults.nack_next > 0 {
            self.faults.nack_next -= 1;
            self.counters.nacks += 1;
            return Access::Nack;
        }
        let Some(cmd) = command.filter(|c| !c.is_empty()) else {
            // A read without a command: the bus floats high.
            return Access::Response(vec![0xFF; 9]);
        };
        if self.faults.error_next > 0 {
            self.faults.error_next -= 1;
            let s = self.status(true, 0);
            return Access::Response(vec![s]);
        }
        Access::Response(self.execute(now_us, cmd))
    }

    fn execute(&mut self, now_us: u64, cmd: &[u8]) -> Vec<u8> {
        let op = cmd[0] & 0xF0;
        let zyxt = cmd[0] & 0x0F;
        let one = cmd.len() == 1;
        match op {
            0x00 if cmd[0] == 0x00 && one => vec![self.status(false, 0)],
            0x10 | 0x20 | 0x30 if one => {
                let axes = if op == 0x10 && zyxt == 0 {
                    self.burst_sel()
                } else {
                    zyxt
                };
                if self.mode != ChipMode::Idle || axes == 0 {
                    return vec![self.status(true, 0)];
                }
                self.mode = match op {
                    0x10 => ChipMode::Burst {
                        axes,
                        start_us: now_us,
                    },
                    0x20 => ChipMode::WakeOnChange,
                    _ => ChipMode::Single {
                        axes,
                        start_us: now_us,
                    },
                };
                vec![self.status(false, 0)]
            }
            0x40 if one => self.read_measurement(now_us, zyxt),
            0x50 if cmd[0] == 0x50 && cmd.len() == 2 => {
                let v = self.regs[usize::from(cmd[1] >> 2)];
                let s = self.status(false, 0);
                let [h, l] = v.to_be_bytes();
                vec![s, h, l]
            }
            0x60 if cmd[0] == 0x60 && cmd.len() == 4 => {
                let addr = usize::from(cmd[3] >> 2);
                if self.mode != ChipMode::Idle || addr >= 0x20 {
                    return vec![self.status(true, 0)];
                }
                self.regs[addr] = u16::from_be_bytes([cmd[1], cmd[2]]);
                vec![self.status(false, 0)]
            }
            0x80 if cmd[0] == 0x80 && one => {
                self.mode = ChipMode::Idle;
                vec![self.status(false, 0)]
            }
            0xD0 if cmd[0] == 0xD0 && one => {
                if self.mode != ChipMode::Idle {
                    return vec![self.status(true, 0)];
                }
                self.regs = self.nvm;
                vec![self.status(false, 0)]
            }
            0xE0 if cmd[0] == 0xE0 && one => {
                if self.mode != ChipMode::Idle {
                    return vec![self.status(true, 0)];
                }
                self.nvm = self.regs;
                vec![self.status(false, 0)]
            }
            0xF0 if cmd[0] == 0xF0 && one => {
                // The status goes out, then the chip resets.
                let s = self.status(false, 0);
                self.reset(now_us);
                vec![s]
            }
            _ => vec![self.status(true, 0)],
        }
    }

    fn read_measurement(&mut self, now_us: u64, zyxt: u8) -> Vec<u8> {
        let words = zyxt.count_ones() as usize;
        let d = words.saturating_sub(1) as u8;
        let (measured, ready) = match self.mode {
            ChipMode::Single { axes, start_us } => {
                (axes, now_us >= start_us + self.conversion_us(axes))
            }
            ChipMode::Burst { axes, start_us } => {
                (axes, now_us >= start_us + self.conversion_us(axes))
            }
            _ => (0, false),
        };
        let valid = zyxt != 0 && ready && zyxt & !measured == 0;
        let mut out = Vec::with_capacity(1 + 2 * words);
        if !valid {
            out.push(self.status(true, d));
            out.resize(1 + 2 * words, 0);
            return out;
        }
        let fresh = [
            self.encode_temperature(),
            self.encode_axis(0),
            self.encode_axis(1),
            self.encode_axis(2),
        ];
        let all = match (self.faults.stuck, self.last_words) {
            (true, Some(w)) => w,
            _ => fresh,
        };
        self.last_words = Some(all);
        if let ChipMode::Single { .. } = self.mode {
            self.mode = ChipMode::Idle;
        }
        self.counters.data_reads += 1;
        out.push(self.status(false, d));
        for (i, w) in all.iter().enumerate() {
            if zyxt & (1 << i) != 0 {
                out.extend_from_slice(&w.to_be_bytes());
            }
        }
        out
    }

    /// Burst period for the running burst [µs] (inspection).
    pub(crate) fn burst_period(&self) -> Option<u64> {
        match self.mode {
            ChipMode::Burst { axes, .. } => Some(self.burst_period_us(axes)),
            _ => None,
        }
    }
}

impl ChipHandle {
    /// Conversion time the chip needs for `zyxt` with its current registers [µs].
    pub fn conversion_us(&self, zyxt: u8) -> u64 {
        self.lock().conversion_us(zyxt)
    }
    /// The running burst's period [µs].
    pub fn burst_period_us(&self) -> Option<u64> {
        self.lock().burst_period()
    }
}
