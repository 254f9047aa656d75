//! Emulated TCA9548A I2C switch: one control byte, bit n connects channel n.

/// The switch's state.
#[derive(Debug, Clone)]
pub struct EmulatedTca9548a {
    /// 7-bit address (0x70–0x77).
    pub address: u8,
    /// Control register: connected channels.
    pub control: u8,
    /// Writes of the control register seen (for tests).
    pub writes: u64,
}

impl EmulatedTca9548a {
    /// A switch at `address` with all channels open (power-on state).
    pub fn new(address: u8) -> Self {
        EmulatedTca9548a {
            address,
            control: 0,
            writes: 0,
        }
    }
    /// A write: the last byte written sets the control register.
    pub fn write(&mut self, bytes: &[u8]) {
        if let Some(&b) = bytes.last() {
            self.control = b;
            self.writes += 1;
        }
    }
    /// A read returns the control register (repeated for longer reads).
    pub fn read(&self, buf: &mut [u8]) {
        buf.fill(self.control);
    }
    /// Whether channel `ch` is connected.
    pub fn connects(&self, ch: u8) -> bool {
        ch < 8 && self.control & (1 << ch) != 0
    }
}
