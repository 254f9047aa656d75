//! Value types of the MLX90393 driver: configuration, axis selection, status byte,
//! measurements (raw counts with scaled getters) and the error type.

use super::register::status as sb;

/// Selection of converted channels, the `zyxt` nibble of SB/SM/RM
/// (bit 3 = z, bit 2 = y, bit 1 = x, bit 0 = temperature).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Axes(u8);

impl Axes {
    /// Temperature only.
    pub const T: Axes = Axes(0x1);
    /// X only.
    pub const X: Axes = Axes(0x2);
    /// Y only.
    pub const Y: Axes = Axes(0x4);
    /// Z only.
    pub const Z: Axes = Axes(0x8);
    /// The three magnetic axes.
    pub const XYZ: Axes = Axes(0xE);
    /// The three magnetic axes and the temperature.
    pub const XYZT: Axes = Axes(0xF);

    /// From a `zyxt` nibble; `None` for zero or values above 0xF.
    pub const fn from_bits(bits: u8) -> Option<Axes> {
        if bits == 0 || bits > 0xF {
            None
        } else {
            Some(Axes(bits))
        }
    }
    /// The `zyxt` nibble.
    pub const fn bits(self) -> u8 {
        self.0
    }
    /// Whether the temperature channel is selected.
    pub const fn has_t(self) -> bool {
        self.0 & 0x1 != 0
    }
    /// Whether magnetic axis `i` (0 = x, 1 = y, 2 = z) is selected.
    pub const fn has_axis(self, i: usize) -> bool {
        self.0 & (0x2 << i) != 0
    }
    /// Number of selected channels (16-bit words in an RM response).
    pub const fn words(self) -> usize {
        self.0.count_ones() as usize
    }
    /// Number of selected magnetic axes.
    pub const fn magnetic(self) -> u32 {
        (self.0 & 0xE).count_ones()
    }
}

/// Hall plate spinning configuration (HALLCONF); the sensitivity table depends on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HallConf {
    /// HALLCONF = 0x0.
    Hc0,
    /// HALLCONF = 0xC, the chip's default and the datasheet's reference.
    HcC,
}

impl HallConf {
    /// The 4-bit register value.
    pub const fn bits(self) -> u16 {
        match self {
            HallConf::Hc0 => 0x0,
            HallConf::HcC => 0xC,
        }
    }
    /// From the register value (only 0x0 and 0xC are documented).
    pub const fn from_bits(b: u16) -> Option<HallConf> {
        match b {
            0x0 => Some(HallConf::Hc0),
            0xC => Some(HallConf::HcC),
            _ => None,
        }
    }
}

/// Output resolution selection RES_X/Y/Z: each step doubles the LSB size.
/// RES 0 and 1 are two's complement; RES 2 is offset binary around 2^15 and RES 3
/// offset binary around 2^14 (datasheet "RES_XYZ" data format note).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resolution {
    /// RES = 0: signed 16 bit, finest LSB.
    Res0 = 0,
    /// RES = 1: signed 16 bit, LSB ×2.
    Res1 = 1,
    /// RES = 2: unsigned, zero field = 32768, LSB ×4.
    Res2 = 2,
    /// RES = 3: unsigned, zero field = 16384, LSB ×8.
    Res3 = 3,
}

impl Resolution {
    /// From the 2-bit field value.
    pub const fn from_bits(b: u16) -> Resolution {
        match b & 3 {
            0 => Resolution::Res0,
            1 => Resolution::Res1,
            2 => Resolution::Res2,
            _ => Resolution::Res3,
        }
    }
    /// Decodes a raw output word into signed counts.
    pub const fn decode(self, raw: u16) -> i32 {
        match self {
            Resolution::Res0 | Resolution::Res1 => raw as i16 as i32,
            Resolution::Res2 => raw as i32 - 32768,
            Resolution::Res3 => raw as i32 - 16384,
        }
    }
    /// Whether a raw word sits at the end of this format's range (saturated output).
    pub const fn is_saturated(self, raw: u16) -> bool {
        match self {
            Resolution::Res0 | Resolution::Res1 => raw == 0x7FFF || raw == 0x8000,
            Resolution::Res2 => raw == 0 || raw == 0xFFFF,
            Resolution::Res3 => raw == 0 || raw >= 0x7FFF,
        }
    }
}

/// Sensitivity [µT/LSB] at RES = 0 and HALLCONF = 0xC for GAIN_SEL 0..7: (XY, Z)
/// (datasheet sensitivity table). Z has its own, coarser, sensitivity.
pub const SENS_HALLCONF_C: [(f64, f64); 8] = [
    (0.751, 1.210),
    (0.601, 0.968),
    (0.451, 0.726),
    (0.376, 0.605),
    (0.300, 0.484),
    (0.250, 0.403),
    (0.200, 0.323),
    (0.150, 0.242),
];

/// Sensitivity [µT/LSB] at RES = 0 and HALLCONF = 0x0 for GAIN_SEL 0..7: (XY, Z).
/// The datasheet gives 0.196 / 0.316 µT/LSB at GAIN_SEL 7; the other gains follow the
/// gain ratios 5, 4, 3, 2.5, 2, 1.667, 1.333, 1 of the GAIN_SEL table.
pub const SENS_HALLCONF_0: [(f64, f64); 8] = [
    (0.980, 1.580),
    (0.784, 1.264),
    (0.588, 0.948),
    (0.490, 0.790),
    (0.392, 0.632),
    (0.327, 0.527),
    (0.261, 0.421),
    (0.196, 0.316),
];

/// Temperature output at 25 °C [LSB] (datasheet).
pub const T_REF_LSB: f64 = 46244.0;
/// Temperature sensitivity [LSB/°C] (datasheet).
pub const T_LSB_PER_C: f64 = 45.2;
/// Reference temperature of [`T_REF_LSB`] [°C].
pub const T_REF_C: f64 = 25.0;

/// Chip configuration written by [`Mlx90393::configure`](super::Mlx90393::configure).
///
/// Fields not listed here (TCMP_EN, EXT_TRIG, Z_SERIES, BIST) are forced off: on-chip
/// temperature compensation changes the output format, and the others are for test
/// and special wiring only. Reserved bits are preserved by read-modify-write.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    /// GAIN_SEL 0..=7 (0: highest gain, smallest LSB).
    pub gain_sel: u8,
    /// Hall plate spinning configuration.
    pub hallconf: HallConf,
    /// Resolution per axis, x/y/z.
    pub res: [Resolution; 3],
    /// Magnetic oversampling OSR 0..=3.
    pub osr: u8,
    /// Temperature oversampling OSR2 0..=3.
    pub osr2: u8,
    /// Digital filter DIG_FILT 0..=7.
    pub dig_filt: u8,
    /// Burst period in units of 20 ms, 0..=63 (0: back-to-back conversions).
    pub burst_data_rate: u8,
    /// Channels converted in burst mode (BURST_SEL).
    pub burst_axes: Axes,
}

impl Default for Config {
    /// GAIN_SEL 7, HALLCONF 0xC, RES 2 on all axes (±19 mT XY, ±31 mT Z range),
    /// OSR 1, OSR2 0, DIG_FILT 3 (4.8 ms for x, y, z and t), burst every 20 ms.
    fn default() -> Self {
        Config {
            gain_sel: 7,
            hallconf: HallConf::HcC,
            res: [Resolution::Res2; 3],
            osr: 1,
            osr2: 0,
            dig_filt: 3,
            burst_data_rate: 1,
            burst_axes: Axes::XYZT,
        }
    }
}

/// Wake-up allowance before the first conversion (standby → active) [µs], included in
/// every conversion-time budget of the driver.
pub const T_WAKE_US: u32 = 600;

impl Config {
    /// Checks field ranges and the combinations the datasheet forbids.
    pub fn validate(&self) -> Result<(), &'static str> {
        if self.gain_sel > 7 {
            return Err("GAIN_SEL must be 0..=7");
        }
        if self.osr > 3 {
            return Err("OSR must be 0..=3");
        }
        if self.osr2 > 3 {
            return Err("OSR2 must be 0..=3");
        }
        if self.dig_filt > 7 {
            return Err("DIG_FILT must be 0..=7");
        }
        if self.burst_data_rate > 63 {
            return Err("BURST_DATA_RATE must be 0..=63");
        }
        // The datasheet's timing table marks OSR/DIG_FILT = 0/0, 0/1 and 1/0 as not
        // permitted at HALLCONF = 0xC.
        if self.hallconf == HallConf::HcC && self.osr + self.dig_filt < 2 {
            return Err("OSR + DIG_FILT must be ≥ 2 at HALLCONF 0xC (datasheet)");
        }
        Ok(())
    }

    /// Sensitivity [µT/LSB] of magnetic axis `i` (0 = x, 1 = y, 2 = z).
    pub fn sensitivity(&self, i: usize) -> f64 {
        let table = match self.hallconf {
            HallConf::HcC => &SENS_HALLCONF_C,
            HallConf::Hc0 => &SENS_HALLCONF_0,
        };
        let (xy, z) = table[usize::from(self.gain_sel & 7)];
        let base = if i == 2 { z } else { xy };
        base * f64::from(1u32 << (self.res[i] as u32))
    }

    /// One magnetic-axis conversion: T_CONVM = 67 + 64·2^OSR·(2 + 2^DIG_FILT) µs.
    pub fn t_conv_magnetic_us(&self) -> u32 {
        67 + 64 * (1u32 << self.osr) * (2 + (1u32 << self.dig_filt))
    }

    /// The temperature conversion: T_CONVT = 67 + 192·2^OSR2 µs.
    pub fn t_conv_temperature_us(&self) -> u32 {
        67 + 192 * (1u32 << self.osr2)
    }

    /// Time budget from SM to data ready for `axes` [µs]: the wake-up allowance plus
    /// one conversion per selected channel, plus 2 % margin. The datasheet tabulates
    /// the timing for HALLCONF 0xC; at 0x0 the budget is doubled (conservative).
    pub fn conversion_time_us(&self, axes: Axes) -> u32 {
        let mut t = T_WAKE_US + axes.magnetic() * self.t_conv_magnetic_us();
        if axes.has_t() {
            t += self.t_conv_temperature_us();
        }
        if self.hallconf == HallConf::Hc0 {
            t *= 2;
        }
        t + t / 50
    }

    /// Burst period [µs]: BURST_DATA_RATE × 20 ms, or back-to-back conversions.
    pub fn burst_period_us(&self) -> u32 {
        let conv = self.conversion_time_us(self.burst_axes);
        (u32::from(self.burst_data_rate) * 20_000).max(conv)
    }
}

/// The status byte that starts every response.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status(pub u8);

impl Status {
    /// Burst mode active.
    pub const fn burst(self) -> bool {
        self.0 & sb::BURST_MODE != 0
    }
    /// Wake-up-on-change mode active.
    pub const fn woc(self) -> bool {
        self.0 & sb::WOC_MODE != 0
    }
    /// Single measurement mode active.
    pub const fn single(self) -> bool {
        self.0 & sb::SM_MODE != 0
    }
    /// ERROR bit.
    pub const fn error(self) -> bool {
        self.0 & sb::ERROR != 0
    }
    /// SED bit: a single memory bit error was corrected (informational).
    pub const fn sed(self) -> bool {
        self.0 & sb::SED != 0
    }
    /// RS bit: the chip was reset since the previous command.
    pub const fn reset(self) -> bool {
        self.0 & sb::RS != 0
    }
    /// D1:D0 field.
    pub const fn d(self) -> u8 {
        self.0 & sb::D_MASK
    }
    /// Number of data bytes the chip reports to follow: 2 + 2·D.
    pub const fn data_bytes(self) -> usize {
        2 + 2 * self.d() as usize
    }
}

impl core::fmt::Display for Status {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "0x{:02X} [", self.0)?;
        let flags = [
            (self.burst(), "BURST"),
            (self.woc(), "WOC"),
            (self.single(), "SM"),
            (self.error(), "ERROR"),
            (self.sed(), "SED"),
            (self.reset(), "RS"),
        ];
        let mut first = true;
        for (on, name) in flags {
            if on {
                if !first {
                    f.write_str(" ")?;
                }
                f.write_str(name)?;
                first = false;
            }
        }
        write!(f, "{}D={}]", if first { "" } else { " " }, self.d())
    }
}

/// One measurement: the raw words as the chip sent them, plus the scale they were
/// taken with. Scaled values are computed on demand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Status byte of the RM response.
    pub status: Status,
    /// Raw temperature word, if it was read.
    pub raw_t: Option<u16>,
    /// Raw x/y/z words, for the axes that were read.
    pub raw: [Option<u16>; 3],
    /// Resolution per axis at the time of the measurement.
    pub res: [Resolution; 3],
    /// Sensitivity per axis [µT/LSB] at the time of the measurement.
    pub sens_ut: [f64; 3],
}

impl Measurement {
    /// Signed counts of axis `i` (0 = x, 1 = y, 2 = z) after format decoding.
    pub fn counts(&self, i: usize) -> Option<i32> {
        self.raw[i].map(|r| self.res[i].decode(r))
    }
    /// Field along x [µT].
    pub fn x_ut(&self) -> Option<f64> {
        self.axis_ut(0)
    }
    /// Field along y [µT].
    pub fn y_ut(&self) -> Option<f64> {
        self.axis_ut(1)
    }
    /// Field along z [µT].
    pub fn z_ut(&self) -> Option<f64> {
        self.axis_ut(2)
    }
    /// Field along axis `i` [µT].
    pub fn axis_ut(&self, i: usize) -> Option<f64> {
        self.counts(i).map(|c| f64::from(c) * self.sens_ut[i])
    }
    /// The field vector in the chip's frame [µT], if all three axes were read.
    pub fn field_ut(&self) -> Option<[f64; 3]> {
        Some([self.x_ut()?, self.y_ut()?, self.z_ut()?])
    }
    /// Chip temperature [°C]: 25 + (raw − 46244) / 45.2.
    pub fn temperature_c(&self) -> Option<f64> {
        self.raw_t
            .map(|t| T_REF_C + (f64::from(t) - T_REF_LSB) / T_LSB_PER_C)
    }
    /// Whether any magnetic axis sits at the end of its output range.
    pub fn saturated(&self) -> bool {
        (0..3).any(|i| self.raw[i].is_some_and(|r| self.res[i].is_saturated(r)))
    }
}

/// Driver error, generic over the bus error.
#[derive(Debug, thiserror::Error)]
pub enum Error<CommE: core::fmt::Debug> {
    /// The bus transaction failed (NACK, arbitration loss, …).
    #[error("I2C error: {0:?}")]
    I2c(CommE),
    /// The chip set its ERROR bit (command rejected, data not ready, memory error).
    #[error("chip reported ERROR, status {0}")]
    Chip(Status),
    /// The chip reports a reset it was not asked for (brown-out, glitch): its
    /// configuration is lost; the driver reconfigures it before the next measurement.
    #[error("unexpected reset (RS bit), status {0}; the chip will be reconfigured")]
    UnexpectedReset(Status),
    /// RT was sent but the chip did not report the reset.
    #[error("reset not confirmed: RS bit clear after RT, status {0}")]
    ResetNotConfirmed(Status),
    /// The status byte announces a different number of data bytes than requested.
    #[error(
        "response length: expected {expected} data bytes, status {status} announces {reported}"
    )]
    ResponseLength {
        /// Data bytes requested.
        expected: usize,
        /// Data bytes announced by D1:D0.
        reported: usize,
        /// The status byte.
        status: Status,
    },
    /// The chip did not enter the requested mode (mode bit missing in the status).
    #[error("mode not entered: {mode} requested, status {status}")]
    ModeNotEntered {
        /// "single" or "burst".
        mode: &'static str,
        /// The status byte.
        status: Status,
    },
    /// A register did not read back what was written.
    #[error("register 0x{register:02X}: wrote 0x{wrote:04X}, read back 0x{read:04X}")]
    ReadBack {
        /// Register address.
        register: u8,
        /// Value written.
        wrote: u16,
        /// Value read back.
        read: u16,
    },
    /// Invalid configuration or argument.
    #[error("invalid configuration: {0}")]
    InvalidConfig(&'static str),
}
