//! A shared I2C bus with optional TCA9548A channel selection.
//!
//! Several sensor drivers own a [`BusDevice`] each; all devices of one bus share a
//! [`SharedBus`] (an `Arc<Mutex<_>>`, so the bus can move into the sampler thread).
//! A device behind a mux selects its channel before each transaction when the channel
//! is not already selected; the selection is cached per bus and forgotten after any
//! failed transaction (a glitch may have changed it), so the next access selects again.
//! With several muxes on one bus, switching to another mux first disconnects the
//! channels of the previous one (all channels would otherwise be connected at once).

use std::sync::{Arc, Mutex, MutexGuard};

use embedded_hal::i2c::{ErrorType, I2c, Operation};

/// A channel of a TCA9548A: the mux's address (0x70–0x77) and the channel (0–7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MuxChannel {
    /// 7-bit address of the TCA9548A.
    pub address: u8,
    /// Channel 0–7.
    pub channel: u8,
}

#[derive(Debug)]
struct Inner<I2C> {
    i2c: I2C,
    /// (mux address, control byte) known to be set.
    selected: Option<(u8, u8)>,
    /// Mux channel selections written (for telemetry and tests).
    selections: u64,
}

/// One physical bus, shared by the devices on it.
#[derive(Debug)]
pub struct SharedBus<I2C> {
    inner: Arc<Mutex<Inner<I2C>>>,
}

impl<I2C> Clone for SharedBus<I2C> {
    fn clone(&self) -> Self {
        SharedBus {
            inner: Arc::clone(&self.inner),
        }
    }
}

impl<I2C> SharedBus<I2C> {
    /// Wraps a bus.
    pub fn new(i2c: I2C) -> Self {
        SharedBus {
            inner: Arc::new(Mutex::new(Inner {
                i2c,
                selected: None,
                selections: 0,
            })),
        }
    }

    /// A device handle, behind `mux` or directly on the bus.
    pub fn device(&self, mux: Option<MuxChannel>) -> BusDevice<I2C> {
        BusDevice {
            bus: self.clone(),
            mux,
        }
    }

    /// Number of mux channel selections written so far.
    pub fn mux_selections(&self) -> u64 {
        self.lock().selections
    }

    /// Runs `f` with exclusive access to the raw bus (e.g. to inspect a test double).
    pub fn with_raw<R>(&self, f: impl FnOnce(&mut I2C) -> R) -> R {
        let mut g = self.lock();
        g.selected = None;
        f(&mut g.i2c)
    }

    fn lock(&self) -> MutexGuard<'_, Inner<I2C>> {
        // A panic while holding the lock cannot leave the bus half-borrowed: recover.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A device's view of a [`SharedBus`]; implements [`I2c`].
#[derive(Debug)]
pub struct BusDevice<I2C> {
    bus: SharedBus<I2C>,
    mux: Option<MuxChannel>,
}

impl<I2C> BusDevice<I2C> {
    /// The mux channel this device sits behind.
    pub fn mux(&self) -> Option<MuxChannel> {
        self.mux
    }
}

impl<I2C: I2c> BusDevice<I2C> {
    fn with<R>(
        &mut self,
        f: impl FnOnce(&mut I2C) -> Result<R, I2C::Error>,
    ) -> Result<R, I2C::Error> {
        let mut g = self.bus.lock();
        if let Some(m) = self.mux {
            let want = (m.address, 1u8 << (m.channel & 7));
            if g.selected != Some(want) {
                if let Some((other, _)) = g.selected {
                    if other != m.address {
                        g.selected = None;
                        g.i2c.write(other, &[0])?;
                    }
                }
                g.selected = None;
                g.i2c.write(m.address, &[want.1])?;
                g.selected = Some(want);
                g.selections += 1;
            }
        }
        let r = f(&mut g.i2c);
        if r.is_err() && self.mux.is_some() {
            g.selected = None;
        }
        r
    }
}

impl<I2C: I2c> ErrorType for BusDevice<I2C> {
    type Error = I2C::Error;
}

impl<I2C: I2c> I2c for BusDevice<I2C> {
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [Operation<'_>],
    ) -> Result<(), Self::Error> {
        self.with(|i2c| i2c.transaction(address, operations))
    }
    fn read(&mut self, address: u8, read: &mut [u8]) -> Result<(), Self::Error> {
        self.with(|i2c| i2c.read(address, read))
    }
    fn write(&mut self, address: u8, write: &[u8]) -> Result<(), Self::Error> {
        self.with(|i2c| i2c.write(address, write))
    }
    fn write_read(
        &mut self,
        address: u8,
        write: &[u8],
        read: &mut [u8],
    ) -> Result<(), Self::Error> {
        self.with(|i2c| i2c.write_read(address, write, read))
    }
}
