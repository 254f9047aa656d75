//! Inputs, outputs, outcomes, counters and errors of the wind–force filter.

use crate::model::RotorError;
use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};

/// Largest number of whiskers the filter fuses (fixed arrays, no heap per step).
pub const MAX_WHISKERS: usize = 8;

/// An odometry sample from the autopilot's estimator (the paper's `z_odometry`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry {
    /// Position in NED \[m\].
    pub p_w: Vector3<f64>,
    /// Attitude, Hamilton body → world. Its noise is a body-side rotation vector with σ
    /// `filter.r_attitude` per axis.
    pub q_wb: UnitQuaternion<f64>,
    /// Velocity in NED \[m/s\].
    pub v_w: Vector3<f64>,
    /// Angular rate in FRD \[rad/s\].
    pub omega_b: Vector3<f64>,
}

/// Deflection angles of the whiskers sampled together (`z_airflowsensor`).
///
/// `theta[i]` belongs to `config.whiskers[i]` (configuration order, not sensor id);
/// `None` means that sensor has no reading in this sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WhiskerAngles {
    /// `[θ_x, θ_y]` per sensor \[rad\] (`eq:from_b_to_theta`).
    pub theta: [Option<Vector2<f64>>; MAX_WHISKERS],
}

/// A direct measurement of the body-frame relative airflow `v_inf_b` (the LSTM's output).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirflowMeasurement {
    /// Relative airflow in FRD \[m/s\] (`eq:rel_airflow_in_body`).
    pub v_air_b: Vector3<f64>,
    /// Per-axis σ \[m/s\]; `None` uses `filter.r_airflow`.
    pub sigma: Option<Vector3<f64>>,
}

/// What an update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UpdateOutcome {
    /// Fused. `nis` is the normalized innovation squared, `dim` the measurement dimension.
    Fused {
        /// Normalized innovation squared νᵀ S⁻¹ ν.
        nis: f64,
        /// Measurement dimension.
        dim: usize,
    },
    /// Rejected by the innovation gate (counted); the state is unchanged.
    Gated {
        /// Normalized innovation squared.
        nis: f64,
        /// The chi-square threshold it exceeded.
        threshold: f64,
        /// Measurement dimension.
        dim: usize,
    },
    /// The filter was not running; this odometry sample initialized it.
    Initialized,
    /// Odometry was gated [`super::ODOMETRY_REJECTIONS_BEFORE_RESET`] times in a row (e.g.
    /// the autopilot's estimator reset and jumped): the kinematic states were re-initialized
    /// from this sample; wind and touch were kept.
    KinematicsReset {
        /// NIS of this sample against the old state.
        nis: f64,
    },
    /// Nothing to fuse (no sensor present in the sample).
    Skipped,
}

/// Health of the filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FilterStatus {
    /// Waiting for the first odometry sample.
    #[default]
    Uninitialized,
    /// Estimating.
    Running,
    /// A numerical failure happened; every call fails until [`super::WindForceFilter::reset`].
    Diverged,
}

/// Counters of one update source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SourceCounters {
    /// Fused samples.
    pub accepted: u64,
    /// Samples rejected by the innovation gate.
    pub rejected_gate: u64,
    /// Samples rejected for bad values (NaN, infinite, non-unit quaternion, unknown slot).
    pub rejected_invalid: u64,
    /// Samples rejected because their time was before the filter's.
    pub rejected_time: u64,
}

/// Counters of the whole filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    /// Prediction intervals integrated.
    pub predictions: u64,
    /// Predictions rejected (time backwards, gap too long, bad input).
    pub predictions_rejected: u64,
    /// Odometry updates.
    pub odometry: SourceCounters,
    /// Whisker updates.
    pub whiskers: SourceCounters,
    /// Body-airflow updates.
    pub airflow: SourceCounters,
    /// "No vertical touch" priors of thrust-scale adaptation (issue 7).
    pub no_touch: SourceCounters,
    /// Numerical failures (covariance not positive definite, non-finite state).
    pub numerical_failures: u64,
    /// Calls to reset.
    pub resets: u64,
    /// Kinematic re-initializations after persistent odometry rejection.
    pub kinematic_resets: u64,
    /// Whisker updates fused with inflated noise after persistent rejection (the soft gate
    /// of [`super::WHISKER_REJECTIONS_BEFORE_RESET`]).
    pub whisker_soft_fusions: u64,
}

/// A 3-vector estimate with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimated3 {
    /// Mean.
    pub mean: Vector3<f64>,
    /// Covariance.
    pub cov: Matrix3<f64>,
}

impl Estimated3 {
    /// Per-axis standard deviations.
    pub fn sigma(&self) -> Vector3<f64> {
        self.cov.diagonal().map(|v| v.max(0.0).sqrt())
    }
}

/// The filter output y of the paper plus the total external force, at time `t_us`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Time of the estimate \[µs\].
    pub t_us: u64,
    /// Filter health.
    pub status: FilterStatus,
    /// Interaction force `f_touch_w` \[N\] (NED).
    pub f_touch_w: Estimated3,
    /// Wind `v_wind_w` \[m/s\] (NED).
    pub v_wind_w: Estimated3,
    /// Relative airflow at the CoM in body FRD `v_inf_b` \[m/s\] (`eq:rel_airflow_in_body`).
    pub v_air_b: Estimated3,
    /// Drag force `f_drag_w` \[N\] (NED, `eq:drag_force`; covariance through the UT).
    pub f_drag_w: Estimated3,
    /// Total external force `f_drag_w + f_touch_w` \[N\] (NED, covariance through the UT).
    pub f_ext_w: Estimated3,
    /// Whether wind and touch are separately observable now: a whisker or airflow update
    /// was fused within `filter.separable_timeout`. When false only `f_ext_w` is
    /// meaningful.
    pub wind_touch_separable: bool,
    /// Whether the vehicle is airborne. On the ground the support force is not drag: the
    /// wind is held and the interaction force takes the support (see the filter's flight
    /// phase), so neither is an estimate of the air.
    pub airborne: bool,
    /// Position \[m\] (NED).
    pub p_w: Vector3<f64>,
    /// Attitude (body → world).
    pub q_wb: UnitQuaternion<f64>,
    /// Velocity \[m/s\] (NED).
    pub v_w: Vector3<f64>,
    /// Angular rate \[rad/s\] (FRD).
    pub omega_b: Vector3<f64>,
    /// Thrust scale s (real thrust = s × the configured rotor curve, issue 7) and its σ.
    pub thrust_scale: (f64, f64),
    /// The wind's fall-off across the airframe and its σ, (k, σ_k) \[1/m²\] (issue 7,
    /// `filter.wind_falloff`; (0, ~0) when not estimated).
    pub wind_falloff: (f64, f64),
}

/// Errors of the estimator.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    /// The configuration cannot be used by the filter.
    #[error("configuration unusable by the filter: {0}")]
    Config(&'static str),
    /// The rotor model could not be built.
    #[error(transparent)]
    Rotor(#[from] RotorError),
    /// No odometry has initialized the filter yet.
    #[error("filter is not initialized (no odometry yet)")]
    NotInitialized,
    /// A numerical failure happened earlier; call `reset`.
    #[error("filter diverged earlier; call reset()")]
    Diverged,
    /// A timestamp before the filter's time.
    #[error("time went backwards: {t_us} µs is before the filter time {filter_t_us} µs")]
    TimeWentBackwards {
        /// Requested time.
        t_us: u64,
        /// The filter's time.
        filter_t_us: u64,
    },
    /// The prediction interval exceeds the longest the filter integrates.
    #[error("prediction gap of {dt_us} µs exceeds {max_us} µs; re-initialize")]
    GapTooLong {
        /// Requested interval.
        dt_us: u64,
        /// Limit.
        max_us: u64,
    },
    /// An input has a NaN/infinite value (or a non-unit quaternion).
    #[error("invalid {what}: non-finite or out-of-range value")]
    InvalidInput {
        /// Which input.
        what: &'static str,
    },
    /// A whisker slot not in the configuration has a reading.
    #[error("whisker slot {slot} has a reading but only {configured} whiskers are configured")]
    UnknownWhisker {
        /// Slot index.
        slot: usize,
        /// Configured whiskers.
        configured: usize,
    },
    /// A covariance lost positive definiteness; the filter is now [`FilterStatus::Diverged`].
    #[error("covariance not positive definite in {stage}; filter must be reset")]
    NotPositiveDefinite {
        /// Where: "predict", "odometry", "whiskers", "airflow".
        stage: &'static str,
    },
    /// The state became non-finite; the filter is now [`FilterStatus::Diverged`].
    #[error("state became non-finite in {stage}; filter must be reset")]
    NonFiniteState {
        /// Where.
        stage: &'static str,
    },
}
