//! The model-based estimator of the paper: an unscented Kalman filter over
//! `eq:ukf_state` that estimates wind, drag force and interaction force.
//!
//! - [`ut`]: the generic unscented transform (static sizes), kept apart from the filter.
//! - [`chi2`]: chi-square CDF/quantile for innovation gates and consistency checks.
//! - [`attitude`]: GRP attitude error and exponential map (USQUE).
//! - [`state`]: the state, its error-state layout (the one place with indices).
//! - [`propagate`]: RK4 integration of `eq:mav_dynamic_model`.
//! - `filter`: [`WindForceFilter`]: construction, time handling, prediction, the generic
//!   UT update; aiding sources each in their own file: `odometry`, `whiskers`, `airflow`;
//!   `output`: the estimate.
//! - [`synthetic`]: a model-consistent data generator for tests and examples (NOT the
//!   simulator).
//!
//! Time is integer microseconds (u64) so replays are bit-exact.

mod airflow;
pub mod attitude;
pub mod chi2;
mod filter;
mod odometry;
mod output;
pub mod propagate;
pub mod state;
pub mod synthetic;
mod types;
pub mod ut;
mod whiskers;

pub use crate::model::ControlInput;
pub use filter::{
    WindForceFilter, MAX_PREDICT_US, ODOMETRY_REJECTIONS_BEFORE_RESET,
    WHISKER_REJECTIONS_BEFORE_RESET,
};
pub use types::*;
