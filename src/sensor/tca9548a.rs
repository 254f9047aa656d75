//! Driver for the TI TCA9548A 1-to-8 I2C switch.
//!
//! The switch has a single 8-bit control register, written and read without a
//! register address: bit n set connects downstream channel n to the upstream bus
//! (several channels may be connected at once; 0 disconnects all). Addresses
//! 0x70–0x77 (A2..A0 pins).

use core::ops::RangeInclusive;

use embedded_hal::i2c::I2c;

/// The TCA9548A's possible 7-bit addresses.
pub const ADDRESSES: RangeInclusive<u8> = 0x70..=0x77;

/// Errors of the mux driver.
#[derive(Debug, thiserror::Error)]
pub enum Error<CommE: core::fmt::Debug> {
    /// Bus error.
    #[error("I2C error: {0:?}")]
    I2c(CommE),
    /// Address outside 0x70–0x77 or channel above 7.
    #[error("invalid argument: {0}")]
    Invalid(&'static str),
    /// The control register did not read back what was written.
    #[error("TCA9548A control register: wrote 0x{wrote:02X}, read back 0x{read:02X}")]
    ReadBack {
        /// Written value.
        wrote: u8,
        /// Read value.
        read: u8,
    },
}

/// A TCA9548A on an I2C bus.
#[derive(Debug)]
pub struct Tca9548a<I2C> {
    i2c: I2C,
    address: u8,
}

impl<I2C: I2c> Tca9548a<I2C> {
    /// A driver for the switch at `address`. An address outside 0x70–0x77 makes every
    /// call fail with [`Error::Invalid`] without bus traffic.
    pub fn new(i2c: I2C, address: u8) -> Self {
        Tca9548a { i2c, address }
    }
    fn check(&self) -> Result<(), Error<I2C::Error>> {
        if ADDRESSES.contains(&self.address) {
            Ok(())
        } else {
            Err(Error::Invalid("TCA9548A address must be 0x70–0x77"))
        }
    }
    /// Gives the bus back.
    pub fn destroy(self) -> I2C {
        self.i2c
    }
    /// Connects exactly the channels whose bits are set in `mask`.
    pub fn set_channels(&mut self, mask: u8) -> Result<(), Error<I2C::Error>> {
        self.check()?;
        self.i2c.write(self.address, &[mask]).map_err(Error::I2c)
    }
    /// Connects channel `channel` (0–7) alone.
    pub fn select(&mut self, channel: u8) -> Result<(), Error<I2C::Error>> {
        if channel > 7 {
            return Err(Error::Invalid("TCA9548A channel must be 0–7"));
        }
        self.set_channels(1 << channel)
    }
    /// Reads the control register.
    pub fn channels(&mut self) -> Result<u8, Error<I2C::Error>> {
        self.check()?;
        let mut b = [0u8; 1];
        self.i2c.read(self.address, &mut b).map_err(Error::I2c)?;
        Ok(b[0])
    }
    /// Writes `mask` and verifies it by reading the control register back.
    pub fn set_channels_verified(&mut self, mask: u8) -> Result<(), Error<I2C::Error>> {
        self.set_channels(mask)?;
        let read = self.channels()?;
        if read != mask {
            return Err(Error::ReadBack { wrote: mask, read });
        }
        Ok(())
    }
}
