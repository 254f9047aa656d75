//! The bus interface: one command/response exchange is an I2C write of the command
//! bytes followed, after a repeated start, by a read of the status byte and the data.

use embedded_hal::i2c::I2c;

/// I2C interface to one chip.
#[derive(Debug)]
pub struct I2cInterface<I2C> {
    pub(crate) i2c: I2C,
    pub(crate) address: u8,
}

impl<I2C: I2c> I2cInterface<I2C> {
    /// Sends `command` and reads `response.len()` bytes (status first).
    pub fn exchange(&mut self, command: &[u8], response: &mut [u8]) -> Result<(), I2C::Error> {
        self.i2c.write_read(self.address, command, response)
    }
}
