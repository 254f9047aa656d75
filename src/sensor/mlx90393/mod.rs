//! Driver for the Melexis MLX90393 3-axis magnetometer, generic over
//! [`embedded_hal::i2c::I2c`] 1.0 (split like eldruin's drivers: [`interface`],
//! [`register`] addresses and fields, [`types`], and the [`Mlx90393`] device).
//!
//! Every exchange is checked: the status byte's ERROR bit, an unexpected RS (reset) bit
//! (the chip lost its configuration: the driver reconfigures it before the next
//! measurement), the mode bits after SM/SB, and the data length D1:D0.
//! Register writes are read back. Measurements keep the raw words; scaled values are
//! computed with the datasheet's sensitivity table for the configured GAIN_SEL,
//! HALLCONF and RES (RES 0/1 two's complement, RES 2/3 offset binary; XY and Z
//! sensitivities differ) — unlike the public `mlx90393` crate, which mis-scales
//! negative fields at RES 0/1 and swaps axes (see the regression tests).
//!
//! ```no_run
//! # use whiskerd::sensor::mlx90393::{Mlx90393, Config, Axes};
//! # fn f<I: embedded_hal::i2c::I2c, D: embedded_hal::delay::DelayNs>(i2c: I, mut delay: D)
//! #   -> Result<(), whiskerd::sensor::mlx90393::Error<I::Error>> {
//! let mut chip = Mlx90393::new(i2c, 0x0C);
//! chip.init(Config::default(), &mut delay)?;
//! let m = chip.measure(Axes::XYZT, &mut delay)?;
//! println!("b = {:?} µT at {:?} °C", m.field_ut(), m.temperature_c());
//! # Ok(()) }
//! ```

mod device;
pub mod interface;
pub mod register;
pub mod types;

pub use device::{Mlx90393, Mode, ADDRESSES, RESET_WAIT_US};
pub use types::{Axes, Config, Error, HallConf, Measurement, Resolution, Status};
