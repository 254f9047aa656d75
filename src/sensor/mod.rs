//! Whisker airflow sensors (`docs/design.md` §2.1, the paper's "sensor driver" node):
//! the MLX90393 magnetometer driver, the I2C bus plumbing (shared bus, TCA9548A mux,
//! Linux `/dev/i2c-N`), and the whisker processing b → θ.

pub mod bus;
pub mod cli;
pub mod linux;
pub mod message;
pub mod mlx90393;
pub mod sampler;
pub mod settings;
pub mod tca9548a;
pub mod whisker;
