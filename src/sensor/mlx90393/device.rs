//! The MLX90393 device driver.

use core::ops::RangeInclusive;

use embedded_hal::delay::DelayNs;
use embedded_hal::i2c::I2c;

use super::interface::I2cInterface;
use super::register::{cmd, field, reg};
use super::types::{Axes, Config, Error, Measurement, Status};

/// The I2C addresses an MLX90393 can take with its A0/A1 pins (7 bit).
pub const ADDRESSES: RangeInclusive<u8> = 0x0C..=0x0F;

/// Wait after RT before the chip answers again [µs].
pub const RESET_WAIT_US: u32 = 2_000;

/// The driver's view of the chip's operating mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// No measurement running.
    Idle,
    /// A single measurement (SM) was started and not yet read.
    Single(Axes),
    /// Burst mode (SB) is running.
    Burst(Axes),
    /// An exchange failed mid-way: the next start sends EX first.
    Unknown,
}

/// An MLX90393 on an I2C bus.
#[derive(Debug)]
pub struct Mlx90393<I2C> {
    iface: I2cInterface<I2C>,
    config: Config,
    configured: bool,
    mode: Mode,
}

type Res<T, I2C> = Result<T, Error<<I2C as embedded_hal::i2c::ErrorType>::Error>>;

impl<I2C: I2c> Mlx90393<I2C> {
    /// A driver for the chip at `address`. Nothing is sent yet. An address outside
    /// 0x0C–0x0F makes every command fail with [`Error::InvalidConfig`] without bus
    /// traffic (the bus is kept, so [`destroy`](Self::destroy) still returns it).
    pub fn new(i2c: I2C, address: u8) -> Self {
        Mlx90393 {
            iface: I2cInterface { i2c, address },
            config: Config::default(),
            configured: false,
            mode: Mode::Unknown,
        }
    }

    /// One raw exchange, after the address check.
    fn raw(&mut self, command: &[u8], response: &mut [u8]) -> Res<(), I2C> {
        if !ADDRESSES.contains(&self.iface.address) {
            return Err(Error::InvalidConfig("MLX90393 address must be 0x0C–0x0F"));
        }
        self.iface.exchange(command, response).map_err(Error::I2c)
    }

    /// Gives the bus back.
    pub fn destroy(self) -> I2C {
        self.iface.i2c
    }

    /// The chip's 7-bit address.
    pub fn address(&self) -> u8 {
        self.iface.address
    }

    /// The configuration the driver keeps the chip in.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Whether the chip must be (re)configured before the next measurement (after a
    /// reset, expected or not).
    pub fn needs_reconfigure(&self) -> bool {
        !self.configured
    }

    /// The driver's view of the chip mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Time from SM to data ready for `axes` with the current configuration [µs].
    pub fn conversion_time_us(&self, axes: Axes) -> u32 {
        self.config.conversion_time_us(axes)
    }

    /// Burst period with the current configuration [µs].
    pub fn burst_period_us(&self) -> u32 {
        self.config.burst_period_us()
    }

    /// One checked exchange: RS → [`Error::UnexpectedReset`] (and the chip is marked
    /// for reconfiguration), ERROR → [`Error::Chip`], and if `data_bytes > 0` the
    /// D1:D0 length must match.
    fn command(&mut self, command: &[u8], response: &mut [u8]) -> Res<Status, I2C> {
        if let Err(e) = self.raw(command, response) {
            self.mode = Mode::Unknown;
            return Err(e);
        }
        let status = Status(response[0]);
        if status.reset() {
            self.configured = false;
            self.mode = Mode::Unknown;
            return Err(Error::UnexpectedReset(status));
        }
        if status.error() {
            self.mode = Mode::Unknown;
            return Err(Error::Chip(status));
        }
        let data_bytes = response.len() - 1;
        if data_bytes > 0 && status.data_bytes() != data_bytes {
            self.mode = Mode::Unknown;
            return Err(Error::ResponseLength {
                expected: data_bytes,
                reported: status.data_bytes(),
                status,
            });
        }
        Ok(status)
    }

    /// NOP: returns the status byte (checked).
    pub fn nop(&mut self) -> Res<Status, I2C> {
        let mut r = [0u8; 1];
        self.command(&[cmd::NOP], &mut r)
    }

    /// EX: leaves burst / single / wake-up-on-change mode.
    pub fn exit(&mut self) -> Res<Status, I2C> {
        let mut r = [0u8; 1];
        let st = self.command(&[cmd::EX], &mut r)?;
        self.mode = Mode::Idle;
        Ok(st)
    }

    /// HR (memory recall): reloads the volatile registers from the non-volatile memory.
    /// The driver's configuration is no longer guaranteed: it reconfigures before the
    /// next measurement.
    pub fn memory_recall(&mut self) -> Res<Status, I2C> {
        if self.mode != Mode::Idle {
            self.exit()?;
        }
        let mut r = [0u8; 1];
        let st = self.command(&[cmd::HR], &mut r)?;
        self.configured = false;
        Ok(st)
    }

    /// HS (memory store): writes the volatile registers into the non-volatile memory,
    /// so the current configuration survives resets and power cycles. Wears the
    /// memory: for commissioning, not for every start.
    pub fn memory_store(&mut self) -> Res<Status, I2C> {
        if self.mode != Mode::Idle {
            self.exit()?;
        }
        let mut r = [0u8; 1];
        self.command(&[cmd::HS], &mut r)
    }

    /// RT: resets the chip, waits [`RESET_WAIT_US`] and checks with a NOP that the chip
    /// reports the reset (RS bit). The registers are back at their stored values, so the
    /// chip needs [`configure`](Self::configure) again.
    pub fn reset<D: DelayNs>(&mut self, delay: &mut D) -> Res<(), I2C> {
        let mut r = [0u8; 1];
        self.configured = false;
        self.mode = Mode::Unknown;
        // The RT response carries the status from before the reset: only the bus matters.
        self.raw(&[cmd::RT], &mut r)?;
        delay.delay_us(RESET_WAIT_US);
        self.raw(&[cmd::NOP], &mut r)?;
        let st = Status(r[0]);
        if !st.reset() {
            return Err(Error::ResetNotConfirmed(st));
        }
        if st.error() {
            return Err(Error::Chip(st));
        }
        self.mode = Mode::Idle;
        Ok(())
    }

    /// RR: reads a 16-bit register.
    pub fn read_register(&mut self, register: u8) -> Res<u16, I2C> {
        if register > reg::LAST {
            return Err(Error::InvalidConfig("register address above 0x3F"));
        }
        let mut r = [0u8; 3];
        self.command(&[cmd::RR, register << 2], &mut r)?;
        Ok(u16::from_be_bytes([r[1], r[2]]))
    }

    /// WR then RR: writes a 16-bit register and verifies it by reading it back.
    pub fn write_register(&mut self, register: u8, value: u16) -> Res<(), I2C> {
        if register > reg::LAST {
            return Err(Error::InvalidConfig("register address above 0x3F"));
        }
        let [hi, lo] = value.to_be_bytes();
        let mut r = [0u8; 1];
        self.command(&[cmd::WR, hi, lo, register << 2], &mut r)?;
        let read = self.read_register(register)?;
        if read != value {
            return Err(Error::ReadBack {
                register,
                wrote: value,
                read,
            });
        }
        Ok(())
    }

    /// Writes `config` into registers 0–2 by read-modify-write (reserved bits kept),
    /// each write verified. Leaves a running mode first.
    pub fn configure(&mut self, config: Config) -> Res<(), I2C> {
        config.validate().map_err(Error::InvalidConfig)?;
        if self.mode != Mode::Idle {
            self.exit()?;
        }
        let r0 = self.read_register(reg::CONF0)?;
        let mut w0 = field::set(r0, field::HALLCONF, config.hallconf.bits());
        w0 = field::set(w0, field::GAIN_SEL, u16::from(config.gain_sel));
        w0 = field::set(w0, field::Z_SERIES, 0);
        w0 = field::set(w0, field::BIST, 0);
        self.write_register(reg::CONF0, w0)?;

        let r1 = self.read_register(reg::CONF1)?;
        let mut w1 = field::set(
            r1,
            field::BURST_DATA_RATE,
            u16::from(config.burst_data_rate),
        );
        w1 = field::set(w1, field::BURST_SEL, u16::from(config.burst_axes.bits()));
        w1 = field::set(w1, field::TCMP_EN, 0);
        w1 = field::set(w1, field::EXT_TRIG, 0);
        self.write_register(reg::CONF1, w1)?;

        let r2 = self.read_register(reg::CONF2)?;
        let mut w2 = field::set(r2, field::OSR, u16::from(config.osr));
        w2 = field::set(w2, field::DIG_FILT, u16::from(config.dig_filt));
        w2 = field::set(w2, field::RES_X, config.res[0] as u16);
        w2 = field::set(w2, field::RES_Y, config.res[1] as u16);
        w2 = field::set(w2, field::RES_Z, config.res[2] as u16);
        w2 = field::set(w2, field::OSR2, u16::from(config.osr2));
        self.write_register(reg::CONF2, w2)?;

        self.config = config;
        self.configured = true;
        Ok(())
    }

    /// Bring-up: EX (in case a previous run left burst mode on), RT, then configure.
    pub fn init<D: DelayNs>(&mut self, config: Config, delay: &mut D) -> Res<(), I2C> {
        config.validate().map_err(Error::InvalidConfig)?;
        self.config = config;
        // EX may see a pending RS (power-on): that is the expected state here.
        let mut r = [0u8; 1];
        self.raw(&[cmd::EX], &mut r)?;
        self.reset(delay)?;
        self.configure(config)
    }

    /// Reconfigures if a reset was seen, and leaves a running or unknown mode.
    fn prepare_start(&mut self) -> Res<(), I2C> {
        if !self.configured {
            tracing::info!(
                address = self.iface.address,
                "MLX90393 lost its configuration: reconfiguring"
            );
            self.configure(self.config)?;
        }
        if self.mode != Mode::Idle {
            self.exit()?;
        }
        Ok(())
    }

    /// SM: starts a single measurement of `axes`; read it after
    /// [`conversion_time_us`](Self::conversion_time_us) with
    /// [`read_measurement`](Self::read_measurement).
    pub fn start_single(&mut self, axes: Axes) -> Res<(), I2C> {
        self.prepare_start()?;
        let mut r = [0u8; 1];
        let st = self.command(&[cmd::SM | axes.bits()], &mut r)?;
        if !st.single() {
            self.mode = Mode::Unknown;
            return Err(Error::ModeNotEntered {
                mode: "single",
                status: st,
            });
        }
        self.mode = Mode::Single(axes);
        Ok(())
    }

    /// SB: starts burst mode with the configured BURST_SEL axes; read with
    /// [`read_measurement`](Self::read_measurement) every
    /// [`burst_period_us`](Self::burst_period_us).
    pub fn start_burst(&mut self) -> Res<(), I2C> {
        self.prepare_start()?;
        let axes = self.config.burst_axes;
        let mut r = [0u8; 1];
        let st = self.command(&[cmd::SB | axes.bits()], &mut r)?;
        if !st.burst() {
            self.mode = Mode::Unknown;
            return Err(Error::ModeNotEntered {
                mode: "burst",
                status: st,
            });
        }
        self.mode = Mode::Burst(axes);
        Ok(())
    }

    /// RM: reads the measured channels `axes` (status, then T, X, Y, Z words for the
    /// selected channels). In single mode the chip returns to idle; in burst mode the
    /// BURST bit must still be set.
    pub fn read_measurement(&mut self, axes: Axes) -> Res<Measurement, I2C> {
        let mut buf = [0u8; 9];
        let n = 1 + 2 * axes.words();
        let st = self.command(&[cmd::RM | axes.bits()], &mut buf[..n])?;
        if let Mode::Burst(_) = self.mode {
            if !st.burst() {
                self.mode = Mode::Unknown;
                return Err(Error::ModeNotEntered {
                    mode: "burst",
                    status: st,
                });
            }
        } else {
            self.mode = Mode::Idle;
        }
        let mut words = buf[1..n]
            .chunks_exact(2)
            .map(|w| u16::from_be_bytes([w[0], w[1]]));
        let raw_t = if axes.has_t() { words.next() } else { None };
        let mut raw = [None; 3];
        for (i, r) in raw.iter_mut().enumerate() {
            if axes.has_axis(i) {
                *r = words.next();
            }
        }
        let c = &self.config;
        Ok(Measurement {
            status: st,
            raw_t,
            raw,
            res: c.res,
            sens_ut: [c.sensitivity(0), c.sensitivity(1), c.sensitivity(2)],
        })
    }

    /// SM, wait the conversion time, RM.
    pub fn measure<D: DelayNs>(&mut self, axes: Axes, delay: &mut D) -> Res<Measurement, I2C> {
        self.start_single(axes)?;
        delay.delay_us(self.conversion_time_us(axes));
        self.read_measurement(axes)
    }
}
