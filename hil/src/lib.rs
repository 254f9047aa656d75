//! The simulated world around whiskerd (see `docs/design.md` §1, §6): a hexarotor with its flight
//! controller, wind and interaction forces, whisker physics, emulated MLX90393 chips on an
//! emulated I2C bus, and a mock autopilot. Its truth physics is deliberately richer than
//! the estimator's model.
#![warn(missing_docs)]

pub mod aero;
pub mod autopilot;
pub mod controller;
pub mod demo;
pub mod i2c;
pub mod imu;
pub mod motor;
pub mod odometry;
pub mod recording;
pub mod report;
pub mod rng;
pub mod scenario;
pub mod sim;
pub mod sitl;
pub mod touch;
pub mod trajectory;
pub mod truth;
pub mod vehicle;
pub mod whisker;
pub mod wind;
