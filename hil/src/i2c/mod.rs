//! An emulated I2C bus with MLX90393 chips and an optional TCA9548A switch.
//!
//! [`EmulatedBus`] implements `embedded_hal::i2c::I2c`, so the daemon's driver runs on
//! it exactly as on `/dev/i2c-N`. Chips answer at 0x0C–0x0F, directly on the bus or
//! behind a switch channel; an address nobody answers is NACKed. Each chip reads its
//! field and temperature from a [`ChipHandle`] the world updates, and its notion of
//! time from a [`Clock`] (real time for live runs, [`SimClock`] for fast runs).
//! Fault injection per chip: NACK bursts, ERROR responses, stuck data, spontaneous
//! resets, disconnection.

mod clock;
mod mlx90393;
mod tca9548a;

pub use clock::{Clock, MonotonicClock, SimClock};
pub use mlx90393::{ChipCounters, ChipHandle, Faults, RESET_BUSY_US, WAKE_US};
pub use tca9548a::EmulatedTca9548a;

use std::sync::Arc;

use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, NoAcknowledgeSource, Operation};

use mlx90393::Access;

/// Bus errors the emulated bus produces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum BusError {
    /// Nobody acknowledged the address (absent, busy or faulty chip).
    #[error("NACK ({0:?})")]
    Nack(NoAcknowledgeSource),
    /// Two devices answered the same address (two switch channels with the same chip
    /// address connected at once).
    #[error("bus collision: several devices answer address 0x{0:02X}")]
    Collision(u8),
}

impl embedded_hal::i2c::Error for BusError {
    fn kind(&self) -> ErrorKind {
        match self {
            BusError::Nack(s) => ErrorKind::NoAcknowledge(*s),
            BusError::Collision(_) => ErrorKind::ArbitrationLoss,
        }
    }
}

/// Errors when building a bus.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SetupError {
    /// Address outside the device's range.
    #[error("address 0x{0:02X} is not an MLX90393 address (0x0C–0x0F)")]
    BadAddress(u8),
    /// A chip behind a channel but no switch, or channel > 7.
    #[error("channel {0:?} needs a TCA9548A with channels 0–7")]
    BadChannel(Option<u8>),
    /// Same address on the same segment twice.
    #[error("two chips at address 0x{address:02X} on channel {channel:?}")]
    Duplicate {
        /// Address.
        address: u8,
        /// Channel.
        channel: Option<u8>,
    },
}

/// The emulated bus.
pub struct EmulatedBus {
    clock: Arc<dyn Clock>,
    mux: Option<EmulatedTca9548a>,
    chips: Vec<ChipHandle>,
    transactions: u64,
}

impl std::fmt::Debug for EmulatedBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EmulatedBus")
            .field("mux", &self.mux)
            .field("chips", &self.chips.len())
            .field("transactions", &self.transactions)
            .finish()
    }
}

impl EmulatedBus {
    /// An empty bus.
    pub fn new(clock: Arc<dyn Clock>) -> Self {
        EmulatedBus {
            clock,
            mux: None,
            chips: Vec::new(),
            transactions: 0,
        }
    }

    /// Adds a TCA9548A at `address` (0x70–0x77).
    pub fn with_mux(mut self, address: u8) -> Self {
        self.mux = Some(EmulatedTca9548a::new(address));
        self
    }

    /// Adds an MLX90393 at `address`, behind switch channel `channel` if given.
    pub fn add_chip(&mut self, channel: Option<u8>, address: u8) -> Result<ChipHandle, SetupError> {
        if !(0x0C..=0x0F).contains(&address) {
            return Err(SetupError::BadAddress(address));
        }
        if let Some(ch) = channel {
            if self.mux.is_none() || ch > 7 {
                return Err(SetupError::BadChannel(channel));
            }
        }
        if self
            .chips
            .iter()
            .any(|c| c.address() == address && c.channel() == channel)
        {
            return Err(SetupError::Duplicate { address, channel });
        }
        let h = ChipHandle::new(address, channel);
        self.chips.push(h.clone());
        Ok(h)
    }

    /// The switch's state.
    pub fn mux(&self) -> Option<&EmulatedTca9548a> {
        self.mux.as_ref()
    }

    /// Transactions seen.
    pub fn transactions(&self) -> u64 {
        self.transactions
    }

    fn reachable(&self, address: u8) -> Vec<ChipHandle> {
        self.chips
            .iter()
            .filter(|c| c.address() == address)
            .filter(|c| match (c.channel(), &self.mux) {
                (None, _) => true,
                (Some(ch), Some(m)) => m.connects(ch),
                (Some(_), None) => false,
            })
            .cloned()
            .collect()
    }
}

impl ErrorType for EmulatedBus {
    type Error = BusError;
}

impl I2c for EmulatedBus {
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [Operation<'_>],
    ) -> Result<(), Self::Error> {
        self.transactions += 1;
        if let Some(m) = self.mux.as_mut().filter(|m| m.address == address) {
            for op in operations.iter_mut() {
                match op {
                    Operation::Write(w) => m.write(w),
                    Operation::Read(r) => m.read(r),
                }
            }
            return Ok(());
        }
        let chips = self.reachable(address);
        let chip = match chips.len() {
            0 => return Err(BusError::Nack(NoAcknowledgeSource::Address)),
            1 => &chips[0],
            _ => return Err(BusError::Collision(address)),
        };
        let now = self.clock.now_us();
        let mut st = chip.lock();
        // Command/response: each write is a command; a read returns the response of the
        // preceding write (repeated start), padded with 0xFF.
        let mut response: Option<Vec<u8>> = None;
        let mut started = false;
        for op in operations.iter_mut() {
            match op {
                Operation::Write(w) => {
                    started = true;
                    match st.access(now, Some(w)) {
                        Access::Nack => return Err(BusError::Nack(NoAcknowledgeSource::Address)),
                        Access::Response(r) => response = Some(r),
                    }
                }
                Operation::Read(buf) => {
                    if !started {
                        started = true;
                        match st.access(now, None) {
                            Access::Nack => {
                                return Err(BusError::Nack(NoAcknowledgeSource::Address))
                            }
                            Access::Response(r) => response = Some(r),
                        }
                    }
                    let r = response.take().unwrap_or_default();
                    for (i, b) in buf.iter_mut().enumerate() {
                        *b = r.get(i).copied().unwrap_or(0xFF);
                    }
                }
            }
        }
        Ok(())
    }
}
