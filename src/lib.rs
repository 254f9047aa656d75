//! whiskerd: wind, drag and interaction-force estimation for multirotors with whisker
//! airflow sensors, after "Touch the Wind" (Tagliabue, Paris et al., arXiv:2003.02305).
//!
//! Data flow (see `docs/design.md` §1): inputs become timestamped events, the estimator
//! (an unscented Kalman filter over the paper's models) turns them into estimates.
#![warn(missing_docs)]

pub mod airframe;
pub mod cli;
pub mod config;
pub mod daemon;
pub mod dialect;
pub mod estimator;
pub mod input_file;
pub mod link;
pub mod log_limit;
pub mod lstm;
pub mod model;
pub mod pipeline;
#[cfg(feature = "plot")]
pub mod plot;
pub mod progress;
pub mod record;
pub mod replay;
pub mod sensor;
pub mod sysid;
pub mod train;
