//! The simulated world around whiskerd (see `DESIGN.md` §1): a hexarotor with its flight
//! controller, wind and interaction forces, whisker physics, emulated MLX90393 chips on an
//! emulated I2C bus, and a mock autopilot. Its truth physics is deliberately richer than
//! the estimator's model.
pub mod i2c;
pub mod whisker;
