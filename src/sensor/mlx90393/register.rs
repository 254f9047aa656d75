//! Command codes, register addresses and register bit fields of the MLX90393
//! (Melexis datasheet: "Command List", "Status byte" and "Memory map" sections).
//!
//! Every command is one byte; the measurement commands carry the axis selection
//! in their low nibble `zyxt` (bit 3 = z, bit 2 = y, bit 1 = x, bit 0 = temperature).
//! The register commands address a 16-bit word with the address shifted left by two.

/// Command bytes (high nibble; measurement commands are OR-ed with `zyxt`).
pub mod cmd {
    /// Start burst mode (`0x1` | zyxt).
    pub const SB: u8 = 0x10;
    /// Start wake-up-on-change mode (`0x2` | zyxt). Not used by this driver.
    pub const SW: u8 = 0x20;
    /// Start a single measurement (`0x3` | zyxt).
    pub const SM: u8 = 0x30;
    /// Read measurement (`0x4` | zyxt).
    pub const RM: u8 = 0x40;
    /// Read register: `[RR, addr << 2]`, response: status, data high, data low.
    pub const RR: u8 = 0x50;
    /// Write register: `[WR, data high, data low, addr << 2]`, response: status.
    pub const WR: u8 = 0x60;
    /// Exit the current mode (burst / wake-up-on-change / single).
    pub const EX: u8 = 0x80;
    /// Memory recall: copy the non-volatile memory into the volatile registers.
    pub const HR: u8 = 0xD0;
    /// Memory store: copy the volatile registers into the non-volatile memory.
    pub const HS: u8 = 0xE0;
    /// Reset.
    pub const RT: u8 = 0xF0;
    /// No operation: returns the status byte.
    pub const NOP: u8 = 0x00;
}

/// Volatile configuration register addresses (word addresses).
pub mod reg {
    /// Register 0: HALLCONF, GAIN_SEL, Z_SERIES, BIST.
    pub const CONF0: u8 = 0x00;
    /// Register 1: BURST_DATA_RATE, BURST_SEL, TCMP_EN, EXT_TRIG, WOC_DIFF, COMM_MODE, TRIG_INT.
    pub const CONF1: u8 = 0x01;
    /// Register 2: OSR, DIG_FILT, RES_X, RES_Y, RES_Z, OSR2.
    pub const CONF2: u8 = 0x02;
    /// Highest register address the chip decodes.
    pub const LAST: u8 = 0x3F;
}

/// Bit fields of the configuration registers: `(shift, width)` per field.
pub mod field {
    /// Register 0, bits 3:0: Hall plate spinning configuration.
    pub const HALLCONF: (u8, u8) = (0, 4);
    /// Register 0, bits 6:4: analog gain selection.
    pub const GAIN_SEL: (u8, u8) = (4, 3);
    /// Register 0, bit 7: Z-series connection of the Hall plates.
    pub const Z_SERIES: (u8, u8) = (7, 1);
    /// Register 0, bit 8: built-in self test coil.
    pub const BIST: (u8, u8) = (8, 1);
    /// Register 1, bits 5:0: burst period in units of 20 ms (0: back-to-back).
    pub const BURST_DATA_RATE: (u8, u8) = (0, 6);
    /// Register 1, bits 9:6: axes converted in burst mode (zyxt).
    pub const BURST_SEL: (u8, u8) = (6, 4);
    /// Register 1, bit 10: on-chip temperature compensation (changes the output format).
    pub const TCMP_EN: (u8, u8) = (10, 1);
    /// Register 1, bit 11: external trigger input.
    pub const EXT_TRIG: (u8, u8) = (11, 1);
    /// Register 2, bits 1:0: magnetic oversampling ratio.
    pub const OSR: (u8, u8) = (0, 2);
    /// Register 2, bits 4:2: digital filter.
    pub const DIG_FILT: (u8, u8) = (2, 3);
    /// Register 2, bits 6:5: X resolution selection.
    pub const RES_X: (u8, u8) = (5, 2);
    /// Register 2, bits 8:7: Y resolution selection.
    pub const RES_Y: (u8, u8) = (7, 2);
    /// Register 2, bits 10:9: Z resolution selection.
    pub const RES_Z: (u8, u8) = (9, 2);
    /// Register 2, bits 12:11: temperature oversampling ratio.
    pub const OSR2: (u8, u8) = (11, 2);

    /// Mask of a field in its register.
    pub const fn mask(f: (u8, u8)) -> u16 {
        (((1u32 << f.1) - 1) << f.0) as u16
    }
    /// Extracts a field.
    pub const fn get(word: u16, f: (u8, u8)) -> u16 {
        (word & mask(f)) >> f.0
    }
    /// Replaces a field (the value is truncated to the field's width).
    pub const fn set(word: u16, f: (u8, u8), value: u16) -> u16 {
        (word & !mask(f)) | ((value << f.0) & mask(f))
    }
}

/// Status byte bits (first byte of every response).
pub mod status {
    /// Bit 7: burst mode active.
    pub const BURST_MODE: u8 = 0x80;
    /// Bit 6: wake-up-on-change mode active.
    pub const WOC_MODE: u8 = 0x40;
    /// Bit 5: single measurement mode active.
    pub const SM_MODE: u8 = 0x20;
    /// Bit 4: error (command rejected, data read before ready, uncorrectable memory error).
    pub const ERROR: u8 = 0x10;
    /// Bit 3: single-bit memory error detected and corrected.
    pub const SED: u8 = 0x08;
    /// Bit 2: the chip has been reset (power-on or RT) since the last command.
    pub const RS: u8 = 0x04;
    /// Bits 1:0: number of data bytes that follow = 2 + 2·D.
    pub const D_MASK: u8 = 0x03;
}
