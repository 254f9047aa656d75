//! The wind–force UKF: construction, time handling, USQUE-style prediction and the
//! generic unscented measurement update shared by the aiding sources
//! ([`super::odometry`], [`super::whiskers`], [`super::airflow`]).

use super::chi2::chi_square_quantile;
use super::propagate::{ProcessModel, MAX_SUBSTEP_US};
use super::state::{
    idx, initial_variance, process_noise_density, Covariance, ErrorVector, State, N_ERR, N_SIGMA,
};
use super::types::*;
use super::ut::{sigma_offset, UtWeights};
use crate::config::{Config, ThrustScaleConfig};
use crate::model::{
    AirframeSpread, ControlInput, DragModel, RigidBody, RotorModel, WhiskerGeometry,
};
use nalgebra::{SMatrix, SVector, Vector3};

/// Consecutive gated odometry samples after which the kinematic states are re-initialized
/// from odometry (at 100 Hz: 0.2 s). Without this, a jump in the autopilot's estimate would
/// lock the filter out of its main aiding source for good.
pub const ODOMETRY_REJECTIONS_BEFORE_RESET: u32 = 20;

/// Consecutive gated whisker updates after which the update is fused anyway with its noise
/// inflated by `2 NIS / threshold` (a soft gate; at 50 Hz after 0.5 s), and again at every
/// further rejection until one passes the gate. Without this a wind estimate that drifted
/// while the whiskers disagreed (e.g. a growing pull that the touch random walk lags,
/// booked as drag) locks the filter out of its only wind sensor for good, as persistent
/// odometry rejection would lock out the kinematics (issue 7: under the blowers with the
/// pull, the whiskers were gated for 15 s and the wind drifted 1.9 m/s east). Re-setting
/// the wind's covariance instead was tried and is worse: the first update from a wide
/// prior through the quadratic whisker model lands far off.
pub const WHISKER_REJECTIONS_BEFORE_RESET: u32 = 25;

/// Longest interval one prediction integrates \[µs\]; longer gaps need re-initialization.
pub const MAX_PREDICT_US: u64 = 1_000_000;

/// Outer sigma points (all but the centre).
const N_OUTER: usize = N_SIGMA - 1;

/// Error-state rows of the rotational states (attitude, angular rate): the first ones.
const ROT_ROWS: usize = 6;
const _: () = assert!(
    (idx::ATT == 0 && idx::OMEGA == 3) || (idx::OMEGA == 0 && idx::ATT == 3),
    "the rotational blocks must come first in the error state"
);

/// Order of the error-state indices in which P is factorized for the sigma points (see
/// [`WindForceFilter::sigma_offsets`]): the rotational states, then the states the
/// measurements and the translational dynamics depend on (the wind's fall-off is read by
/// the whiskers), then f_touch and the thrust scale (dynamics only), then p (nothing
/// depends on it).
const SQRT_ORDER: [usize; N_ERR] = {
    let blocks = [
        idx::ATT,
        idx::OMEGA,
        idx::V,
        idx::V_WIND,
        idx::WIND_FALLOFF,
        idx::F_TOUCH,
        idx::THRUST_SCALE,
        idx::P,
    ];
    let mut out = [0; N_ERR];
    let (mut b, mut n) = (0, 0);
    while b < blocks.len() {
        let mut k = 0;
        while k < idx::width(blocks[b]) {
            out[n] = blocks[b] + k;
            n += 1;
            k += 1;
        }
        b += 1;
    }
    assert!(n == N_ERR, "SQRT_ORDER must cover the error state");
    out
};

/// Whether every value is finite: `v · 0` is 0 for finite `v` and NaN otherwise, summed in
/// four lanes.
#[inline]
fn all_finite(v: &[f64]) -> bool {
    let mut acc = [0.0; 4];
    let mut c = v.chunks_exact(4);
    for x in &mut c {
        for k in 0..4 {
            acc[k] += x[k] * 0.0;
        }
    }
    let tail: f64 = c.remainder().iter().map(|x| x * 0.0).sum();
    (acc[0] + acc[1] + acc[2] + acc[3] + tail) == 0.0
}

/// Dot product with four partial sums (instruction-level parallelism).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        tail += x * y;
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
}

/// Which aiding source an update belongs to (for counters and error stages).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Source {
    Odometry,
    Whiskers,
    Airflow,
    /// The "no vertical touch" prior of thrust-scale adaptation.
    NoTouch,
}

impl Source {
    pub(crate) fn name(self) -> &'static str {
        match self {
            Source::Odometry => "odometry",
            Source::Whiskers => "whiskers",
            Source::Airflow => "airflow",
            Source::NoTouch => "no-touch prior",
        }
    }
}

/// Process-noise density of the interaction force on the ground, per newton of weight
/// \[1/√s\]: the support force rises from zero to the weight within about a second of
/// spool-up or touchdown.
pub const GROUND_TOUCH_SIGMA_PER_WEIGHT: f64 = 1.0;

/// σ \[m/s\] of the vertical wind while no whisker sees the airflow: it is held at its
/// mean (a vertical wind and a thrust-scale error look alike in hover) and assumed known
/// to this, as the stock autopilots assume no vertical wind at all.
pub const UNOBSERVED_VERTICAL_WIND_SIGMA: f64 = 0.3;

/// Scales row and column `k` of `p` so that its variance is at most `var` (a congruence
/// with a diagonal matrix: `p` stays positive definite, correlations are kept).
fn assume_variance_at_most(p: &mut Covariance, k: usize, var: f64) {
    let v = p[(k, k)];
    if v > var {
        let f = (var / v).sqrt();
        for j in 0..N_ERR {
            p[(k, j)] *= f;
            p[(j, k)] *= f;
        }
    }
}

/// What a [`WindForceFilter::reset`] keeps for the next start: the thrust scale (a
/// property of the vehicle, which an input gap or a numerical failure says nothing about)
/// and the wind's mean (its covariance restarts from the prior).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Carry {
    thrust_scale: f64,
    thrust_scale_var: f64,
    adapted: bool,
    v_wind_w: Vector3<f64>,
}

/// The thrust scales a reset carries over; outside, the configured initial value.
const CARRIED_THRUST_SCALE: std::ops::RangeInclusive<f64> = 0.3..=3.0;
/// The largest wind \[m/s\] a reset carries over.
const CARRIED_WIND_MAX: f64 = 40.0;

/// Whether the thrust scale is adapted now (issue 7; see [`ThrustScaleConfig`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ThrustScaleMode {
    pub(crate) cfg_adapt: bool,
    pub(crate) initial: f64,
    pub(crate) p0_var: f64,
    pub(crate) touch_threshold: f64,
    pub(crate) no_touch_var: f64,
    pub(crate) resume_after_us: u64,
    pub(crate) min_height: f64,
    /// Adapting now: process noise on s, s updated, the no-touch prior applied.
    pub(crate) adapting: bool,
    /// Since when the no-contact condition holds.
    pub(crate) quiet_since_us: Option<u64>,
    /// A contact was seen since the filter started (adaptation then waits `resume_after`).
    pub(crate) contact_seen: bool,
    /// Adaptation has started since the filter started (until then s is the configured
    /// constant, of negligible variance).
    pub(crate) started: bool,
    /// Down position of the ground \[m\] (take-off reference): where the thrust was last
    /// below half the weight, or where the filter started.
    pub(crate) start_down: f64,
    /// Airborne: the thrust is at least half the weight and the vehicle has climbed
    /// `min_height` above the ground reference since the thrust was last below that
    /// (landed), or the filter started with that thrust (an in-air start).
    pub(crate) airborne: bool,
}

impl ThrustScaleMode {
    fn new(c: &ThrustScaleConfig) -> Self {
        Self {
            cfg_adapt: c.adapt,
            initial: c.initial,
            p0_var: c.p0 * c.p0,
            touch_threshold: c.touch_threshold,
            no_touch_var: c.no_touch_sigma * c.no_touch_sigma,
            resume_after_us: (c.resume_after * 1e6).round() as u64,
            min_height: c.min_height,
            adapting: false,
            quiet_since_us: None,
            contact_seen: false,
            started: false,
            start_down: 0.0,
            airborne: false,
        }
    }

    fn restart(&mut self, start_down: f64, airborne: bool) {
        self.adapting = false;
        self.quiet_since_us = None;
        self.contact_seen = false;
        self.started = false;
        self.start_down = start_down;
        self.airborne = airborne;
    }
}

/// The model-based wind, drag and interaction-force filter of the paper.
///
/// State `eq:ukf_state` plus the thrust scale and the wind's fall-off (21 values,
/// 20-dimensional error state, USQUE attitude), driven by
/// (f_cmd, τ_cmd), fusing odometry, whisker angles and body airflow at arbitrary times.
/// No heap allocation after construction.
#[derive(Debug, Clone)]
pub struct WindForceFilter {
    pub(crate) process: ProcessModel,
    pub(crate) drag: DragModel,
    pub(crate) rotors: RotorModel,
    pub(crate) whiskers: [WhiskerGeometry; MAX_WHISKERS],
    pub(crate) n_whiskers: usize,
    pub(crate) weights: UtWeights,
    pub(crate) weights9: UtWeights,
    pub(crate) weights10: UtWeights,
    q_density: ErrorVector,
    pub(crate) p0: ErrorVector,
    pub(crate) r_odometry: SVector<f64, 12>,
    pub(crate) r_theta_var: f64,
    pub(crate) r_theta_rel_sq: f64,
    /// `filter.wind_gradient` [1/m].
    pub(crate) wind_gradient: f64,
    /// `filter.wind_falloff.min_wind` [m/s].
    falloff_min_wind: f64,
    pub(crate) r_airflow_var: Vector3<f64>,
    pub(crate) thrust_mode: ThrustScaleMode,
    /// Gate thresholds by measurement dimension (index = dimension).
    gate: [f64; 2 * MAX_WHISKERS + 1],
    separable_timeout_us: u64,

    pub(crate) status: FilterStatus,
    pub(crate) t_us: u64,
    pub(crate) x: State,
    pub(crate) p: Covariance,
    last_u: ControlInput,
    pub(crate) last_separating_fusion_us: Option<u64>,
    pub(crate) counters: Counters,
    pub(crate) odometry_gated_in_a_row: u32,
    pub(crate) whiskers_gated_in_a_row: u32,
    sigma: [State; N_SIGMA],
    carry: Option<Carry>,
}

impl WindForceFilter {
    /// Builds the filter from a validated configuration. The filter starts
    /// [`FilterStatus::Uninitialized`]; the first odometry sample (or [`Self::initialize`])
    /// starts it.
    pub fn new(cfg: &Config) -> Result<Self, EstimatorError> {
        let f = &cfg.filter;
        if cfg.whiskers.len() > MAX_WHISKERS {
            return Err(EstimatorError::Config("more whiskers than MAX_WHISKERS"));
        }
        let weights = UtWeights::new(N_ERR, f.ut_alpha, f.ut_beta, f.ut_kappa).map_err(|_| {
            EstimatorError::Config("ut_alpha/ut_kappa give no valid sigma spread for n = 20")
        })?;
        let weights9 = UtWeights::new(9, f.ut_alpha, f.ut_beta, f.ut_kappa).map_err(|_| {
            EstimatorError::Config("ut_alpha/ut_kappa give no valid sigma spread for n = 9")
        })?;
        let weights10 = UtWeights::new(10, f.ut_alpha, f.ut_beta, f.ut_kappa).map_err(|_| {
            EstimatorError::Config("ut_alpha/ut_kappa give no valid sigma spread for n = 10")
        })?;
        let mut whiskers = [WhiskerGeometry {
            r_s_b: Vector3::zeros(),
            r_air_b: Vector3::zeros(),
            r_bs: nalgebra::Matrix3::identity(),
            coeff: 0.0,
            wash: 0.0,
            magnet: crate::config::MagnetPolarity::NorthUp,
            large_deflection: false,
        }; MAX_WHISKERS];
        for (i, w) in cfg.whiskers.iter().enumerate() {
            whiskers[i] = WhiskerGeometry::from_configs(w, &f.whisker_model)
                .ok_or(EstimatorError::Config("invalid whisker rotation"))?;
        }
        let mut gate = [f64::INFINITY; 2 * MAX_WHISKERS + 1];
        for (dim, g) in gate.iter_mut().enumerate().skip(1) {
            *g = chi_square_quantile(f.gate_probability, dim as u32).ok_or(
                EstimatorError::Config("gate_probability must be within (0, 1)"),
            )?;
        }
        let mut r_odometry = SVector::<f64, 12>::zeros();
        for k in 0..3 {
            r_odometry[k] = f.r_position.powi(2);
            r_odometry[3 + k] = f.r_attitude.powi(2);
            r_odometry[6 + k] = f.r_velocity.powi(2);
            r_odometry[9 + k] = f.r_omega.powi(2);
        }
        Ok(Self {
            process: ProcessModel {
                body: RigidBody::from_config(cfg),
                drag: DragModel::from_config(cfg),
                spread: AirframeSpread::from_config(cfg),
            },
            drag: DragModel::from_config(cfg),
            rotors: RotorModel::from_config(cfg)?,
            whiskers,
            n_whiskers: cfg.whiskers.len(),
            weights,
            weights9,
            weights10,
            q_density: process_noise_density(f),
            p0: initial_variance(f),
            r_odometry,
            r_theta_var: f.r_theta.powi(2),
            r_theta_rel_sq: f.r_theta_rel.powi(2),
            wind_gradient: f.wind_gradient,
            falloff_min_wind: f.wind_falloff.min_wind,
            thrust_mode: ThrustScaleMode::new(&f.thrust_scale),
            r_airflow_var: Vector3::from(f.r_airflow).map(|s| s * s),
            gate,
            separable_timeout_us: (f.separable_timeout * 1e6).round() as u64,
            status: FilterStatus::Uninitialized,
            t_us: 0,
            x: State::default(),
            p: Covariance::identity(),
            last_u: ControlInput {
                f_cmd: cfg.vehicle.mass * cfg.vehicle.gravity,
                tau_cmd_b: Vector3::zeros(),
            },
            last_separating_fusion_us: None,
            counters: Counters::default(),
            odometry_gated_in_a_row: 0,
            whiskers_gated_in_a_row: 0,
            sigma: [State::default(); N_SIGMA],
            carry: None,
        })
    }

    /// Starts the filter at `t_us` from an odometry sample: kinematics from the sample,
    /// f_touch = 0, v_wind = 0 (still air, no contact), covariance from the odometry noise
    /// and `filter.p0_*`. After a [`Self::reset`] the thrust scale (with its variance, once
    /// it has adapted) and the wind's mean are those before it. The held control input is
    /// kept (hover thrust after `new`); a start with at least half the weight in thrust is
    /// an in-air start.
    pub fn initialize(&mut self, t_us: u64, odom: &Odometry) -> Result<(), EstimatorError> {
        let q = validate_odometry(odom)?;
        let carry = self.carry.take();
        let thrust_scale = carry.map_or(self.thrust_mode.initial, |c| c.thrust_scale);
        self.x = State {
            p_w: odom.p_w,
            q_wb: q,
            v_w: odom.v_w,
            omega_b: odom.omega_b,
            f_touch_w: Vector3::zeros(),
            v_wind_w: carry.map_or(Vector3::zeros(), |c| c.v_wind_w),
            thrust_scale,
            wind_falloff: 0.0,
        };
        self.p = Covariance::from_diagonal(&self.p0);
        let weight = self.process.body.mass * self.process.body.gravity;
        let in_air = self.last_u.f_cmd * thrust_scale >= 0.5 * weight;
        self.thrust_mode.restart(odom.p_w.z, in_air);
        if let Some(c) = carry.filter(|c| c.adapted) {
            self.thrust_mode.started = true;
            self.p[(idx::THRUST_SCALE, idx::THRUST_SCALE)] = c.thrust_scale_var;
        }
        self.t_us = t_us;
        self.last_separating_fusion_us = None;
        self.odometry_gated_in_a_row = 0;
        self.whiskers_gated_in_a_row = 0;
        self.status = FilterStatus::Running;
        Ok(())
    }

    /// Forgets the state (keeps the counters): the filter is
    /// [`FilterStatus::Uninitialized`] until the next odometry sample or
    /// [`Self::initialize`]. The way out of [`FilterStatus::Diverged`]. A finite thrust
    /// scale and wind are kept for the next start (see [`Self::initialize`]).
    pub fn reset(&mut self) {
        let x = &self.x;
        let k = idx::THRUST_SCALE;
        if self.status != FilterStatus::Uninitialized
            && x.is_finite()
            && self.p[(k, k)].is_finite()
            && CARRIED_THRUST_SCALE.contains(&x.thrust_scale)
            && x.v_wind_w.norm() <= CARRIED_WIND_MAX
        {
            self.carry = Some(Carry {
                thrust_scale: x.thrust_scale,
                thrust_scale_var: self.p[(k, k)].max(0.0),
                adapted: self.thrust_mode.started,
                v_wind_w: x.v_wind_w,
            });
        }
        self.status = FilterStatus::Uninitialized;
        self.x = State::default();
        self.p = Covariance::from_diagonal(&self.p0);
        self.last_separating_fusion_us = None;
        self.counters.resets += 1;
    }

    /// Filter health.
    pub fn status(&self) -> FilterStatus {
        self.status
    }

    /// Time of the state \[µs\].
    pub fn time_us(&self) -> u64 {
        self.t_us
    }

    /// The current nominal state.
    pub fn state(&self) -> &State {
        &self.x
    }

    /// The current error-state covariance (layout in [`super::state::idx`]).
    pub fn covariance(&self) -> &Covariance {
        &self.p
    }

    /// Accepted/rejected counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The rotor model of the configuration (PWM/throttle → f_cmd, τ_cmd).
    pub fn rotor_model(&self) -> &RotorModel {
        &self.rotors
    }

    /// The control input held for predictions that updates trigger.
    pub fn held_control(&self) -> &ControlInput {
        &self.last_u
    }

    /// Number of configured whiskers (valid slots of [`WhiskerAngles::theta`]).
    pub fn whisker_count(&self) -> usize {
        self.n_whiskers
    }

    /// Replaces the covariance (e.g. to restore a saved filter). Fails, leaving the filter
    /// unchanged, if `p` is not symmetric positive definite.
    pub fn set_covariance(&mut self, p: &Covariance) -> Result<(), EstimatorError> {
        let asym = (p - p.transpose()).abs().max();
        if !p.iter().all(|x| x.is_finite())
            || asym > 1e-9 * p.abs().max().max(1.0)
            || p.cholesky().is_none()
        {
            return Err(EstimatorError::InvalidInput { what: "covariance" });
        }
        self.p = *p;
        Ok(())
    }

    pub(crate) fn check_running(&self) -> Result<(), EstimatorError> {
        match self.status {
            FilterStatus::Running => Ok(()),
            FilterStatus::Uninitialized => Err(EstimatorError::NotInitialized),
            FilterStatus::Diverged => Err(EstimatorError::Diverged),
        }
    }

    pub(crate) fn source_counters(&mut self, s: Source) -> &mut SourceCounters {
        match s {
            Source::Odometry => &mut self.counters.odometry,
            Source::Whiskers => &mut self.counters.whiskers,
            Source::Airflow => &mut self.counters.airflow,
            Source::NoTouch => &mut self.counters.no_touch,
        }
    }

    /// Marks the filter diverged and returns the error.
    pub(crate) fn fail(&mut self, e: EstimatorError) -> EstimatorError {
        self.status = FilterStatus::Diverged;
        self.counters.numerical_failures += 1;
        tracing::warn!(error = %e, "wind-force filter diverged");
        e
    }

    /// Propagates the filter to `t_us` holding `u` over `[filter time, t_us]`, and keeps
    /// `u` as the input for predictions that later updates trigger. Equal times only
    /// replace the held input. Times before the filter's are rejected (counted).
    pub fn predict_to(&mut self, t_us: u64, u: &ControlInput) -> Result<(), EstimatorError> {
        if let Err(e) = self.check_running() {
            self.counters.predictions_rejected += 1;
            return Err(e);
        }
        if !u.is_finite() {
            self.counters.predictions_rejected += 1;
            return Err(EstimatorError::InvalidInput {
                what: "control input",
            });
        }
        self.advance(t_us, u).inspect_err(|_| {
            self.counters.predictions_rejected += 1;
        })?;
        self.last_u = *u;
        Ok(())
    }

    /// The daemon's form for actuator messages: predicts to `t_us` with the input held so
    /// far, then holds `u` from `t_us` on.
    /// Before initialization the input is only stored.
    pub fn apply_control(&mut self, t_us: u64, u: &ControlInput) -> Result<(), EstimatorError> {
        if self.status == FilterStatus::Uninitialized {
            if !u.is_finite() {
                self.counters.predictions_rejected += 1;
                return Err(EstimatorError::InvalidInput {
                    what: "control input",
                });
            }
            self.last_u = *u;
            return Ok(());
        }
        let held = self.last_u;
        self.predict_to(t_us, &held)?;
        self.last_u = *u;
        Ok(())
    }

    /// Time checks then the prediction, used by predictions and updates.
    fn advance(&mut self, t_us: u64, u: &ControlInput) -> Result<(), EstimatorError> {
        if t_us < self.t_us {
            return Err(EstimatorError::TimeWentBackwards {
                t_us,
                filter_t_us: self.t_us,
            });
        }
        let dt_us = t_us - self.t_us;
        if dt_us == 0 {
            return Ok(());
        }
        if dt_us > MAX_PREDICT_US {
            return Err(EstimatorError::GapTooLong {
                dt_us,
                max_us: MAX_PREDICT_US,
            });
        }
        self.predict_sigma_points(dt_us, u)
            .map_err(|e| self.fail(e))?;
        self.t_us = t_us;
        self.counters.predictions += 1;
        Ok(())
    }

    /// Brings the filter to an update's time (predicting with the held input); rejects and
    /// counts times before the filter's.
    pub(crate) fn advance_for_update(
        &mut self,
        t_us: u64,
        source: Source,
    ) -> Result<(), EstimatorError> {
        self.check_running()?;
        if t_us < self.t_us {
            self.source_counters(source).rejected_time += 1;
            return Err(EstimatorError::TimeWentBackwards {
                t_us,
                filter_t_us: self.t_us,
            });
        }
        let u = self.last_u;
        self.advance(t_us, &u)
    }

    /// The sigma-point offsets `γ S` (column `j` is point `1 + j`, its negative point
    /// `1 + N_ERR + j`), where `S Sᵀ = P` is the Cholesky factor of P taken in
    /// [`SQRT_ORDER`] and mapped back to the error-state layout.
    ///
    /// Any square root of P gives a valid scaled sigma-point set (same mean and
    /// covariance); this order makes the set sparse where it pays: the lower-triangular
    /// factor leaves the rotational states at the mean for every column after the first
    /// six (those points share the mean's rotational dynamics), the measurements (which do
    /// not depend on f_touch or p) unchanged for the f_touch and p columns, and the
    /// dynamics (on which p has no influence) trivially shifted for the p columns.
    pub(crate) fn sigma_offsets(&self) -> Option<Covariance> {
        let p = &self.p;
        let pp = Covariance::from_fn(|a, b| p[(SQRT_ORDER[a], SQRT_ORDER[b])]);
        let chol = pp.cholesky()?;
        let l = chol.l_dirty();
        let g = self.weights.gamma;
        let mut s = Covariance::zeros();
        for j in 0..N_ERR {
            for a in j..N_ERR {
                s[(SQRT_ORDER[a], j)] = g * l[(a, j)];
            }
        }
        Some(s)
    }

    /// USQUE prediction: sigma points of the error state around the mean, each propagated
    /// through the dynamics, attitude errors taken relative to the propagated central point
    /// as GRP, weighted mean and covariance, plus additive process noise `q² dt`.
    ///
    /// With `d_i = χ_i ⊟ χ_0` (so `d_0 = 0`) and mean `m = Σ wm_i d_i = wi Σ d_i`, the
    /// weighted covariance `Σ wc_i (d_i − m)(d_i − m)ᵀ` equals
    /// `wi Σ d_i d_iᵀ + (Σ wc_i − 2) m mᵀ` exactly; written this way the points that share
    /// the centre's rotation (`d_i` zero in the rotational rows) add nothing to the
    /// rotational rows and columns, which are summed over the other points only.
    fn predict_sigma_points(&mut self, dt_us: u64, u: &ControlInput) -> Result<(), EstimatorError> {
        debug_assert!(dt_us <= MAX_PREDICT_US && MAX_SUBSTEP_US > 0);
        let offsets = self
            .sigma_offsets()
            .ok_or(EstimatorError::NotPositiveDefinite { stage: "predict" })?;
        for i in 0..N_SIGMA {
            self.sigma[i] = self.x.boxplus(&sigma_offset(&offsets, i));
        }
        self.process.propagate_set(&mut self.sigma, u, dt_us);
        let center = self.sigma[0];
        // Deviations from the central point, one row per outer point (so the sums over
        // points below are contiguous dot products): points that move the rotational
        // states first, the others (exactly zero there) after them.
        let mut dev = SMatrix::<f64, N_OUTER, N_ERR>::zeros();
        let (mut front, mut back) = (0, N_OUTER);
        let mut sum = ErrorVector::zeros();
        for x in &self.sigma[1..] {
            let d = x.boxminus(&center);
            sum += d;
            let col = if d.fixed_rows::<ROT_ROWS>(0).iter().any(|v| *v != 0.0) {
                front += 1;
                front - 1
            } else {
                back -= 1;
                back
            };
            dev.set_row(col, &d.transpose());
        }
        let n_rot = front;
        let held = self.held_states();
        let airborne = self.thrust_mode.airborne;
        let ground_touch_q =
            (GROUND_TOUCH_SIGMA_PER_WEIGHT * self.process.body.mass * self.process.body.gravity)
                .powi(2);
        let w = &self.weights;
        let mean = sum * w.wi;
        let k_mean = w.wc0 + N_OUTER as f64 * w.wi - 2.0;
        let dt = dt_us as f64 * 1e-6;
        let col = |k: usize, len: usize| &dev.as_slice()[k * N_OUTER..k * N_OUTER + len];
        // P = wi Σ d dᵀ + k m mᵀ + Q dt, lower triangle then mirrored.
        let mut p = Covariance::zeros();
        for c in 0..N_ERR {
            let len = if c < ROT_ROWS { n_rot } else { N_OUTER };
            let dc = col(c, len);
            for r in c..N_ERR {
                let v = dot(col(r, len), dc) * w.wi + k_mean * mean[r] * mean[c];
                p[(r, c)] = v;
                p[(c, r)] = v;
            }
            let touch = (idx::F_TOUCH..idx::F_TOUCH + 3).contains(&c);
            if !held[c] {
                let q = if touch && !airborne {
                    self.q_density[c].max(ground_touch_q)
                } else {
                    self.q_density[c]
                };
                p[(c, c)] += q * dt;
            }
        }
        if airborne && !self.vertical_wind_observable() {
            assume_variance_at_most(
                &mut p,
                idx::V_WIND + 2,
                UNOBSERVED_VERTICAL_WIND_SIGMA.powi(2),
            );
        }
        let x = center.boxplus(&mean);
        if !x.is_finite() || !all_finite(p.as_slice()) {
            return Err(EstimatorError::NonFiniteState { stage: "predict" });
        }
        self.p = p;
        self.x = x;
        Ok(())
    }

    /// Unscented measurement update with measurement dimension up to `M`; rows `dim..M` of
    /// `z`, `h` and `r_var` are padding (zeros, variance 1) and decouple exactly.
    ///
    /// `h` must depend on the error-state blocks listed in `depends` (start indices from
    /// [`idx`]) only: sigma points that leave all of them at the mean predict exactly the
    /// centre's measurement and are skipped (they add exactly nothing below).
    ///
    /// With `e_i = h(χ_i) − h(χ_0)`, `μ = wi Σ e_i` (so the predicted mean is
    /// `h(χ_0) + μ`): `S = wi Σ e_i e_iᵀ + (Σ wc_i − 2) μ μᵀ + R` and
    /// `Pxz = wi Σ_j γ S_j (e_{+j} − e_{−j})ᵀ`, then [`Self::gain_update`].
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn ut_update<const M: usize>(
        &mut self,
        source: Source,
        z: &SVector<f64, M>,
        r_var: &SVector<f64, M>,
        dim: usize,
        depends: &[usize],
        mut h: impl FnMut(&State) -> SVector<f64, M>,
    ) -> Result<UpdateOutcome, EstimatorError> {
        let stage = source.name();
        let Some(offsets) = self.sigma_offsets() else {
            return Err(self.fail(EstimatorError::NotPositiveDefinite { stage }));
        };
        let w = self.weights;
        let z0 = h(&self.x);
        let mut sum = SVector::<f64, M>::zeros();
        let mut s = SMatrix::<f64, M, M>::zeros();
        let mut pxz = SMatrix::<f64, N_ERR, M>::zeros();
        for j in 0..N_ERR {
            let col = offsets.column(j);
            if depends
                .iter()
                .all(|&b| (b..b + idx::width(b)).all(|i| col[i] == 0.0))
            {
                continue;
            }
            let col = col.into_owned();
            let ep = h(&self.x.boxplus(&col)) - z0;
            let em = h(&self.x.boxplus(&-col)) - z0;
            sum += ep + em;
            s.ger(1.0, &ep, &ep, 1.0);
            s.ger(1.0, &em, &em, 1.0);
            pxz.ger(w.wi, &col, &(ep - em), 1.0);
        }
        let mu = sum * w.wi;
        let k_mean = w.wc0 + N_OUTER as f64 * w.wi - 2.0;
        s *= w.wi;
        s.ger(k_mean, &mu, &mu, 1.0);
        for k in 0..M {
            s[(k, k)] += r_var[k];
        }
        let nu = z - z0 - mu;
        self.gain_update(source, &pxz, &s, &nu, dim)
    }

    /// The Kalman update shared by every aiding source, in square-root-gain form:
    /// with `S = L Lᵀ` (Cholesky), `w = L⁻¹ ν`, `U = Pxz L⁻ᵀ`:
    /// NIS `= |w|²` (gated against the chi-square threshold of `dim`),
    /// `δx = K ν = U w`, `P⁺ = P − K S Kᵀ = P − U Uᵀ`.
    ///
    /// This is the optimal-gain update (algebraically equal to the Joseph form at the
    /// optimal gain) at a third of the Joseph form's cost, symmetric by construction; the
    /// Cholesky factorizations at every step detect any loss of definiteness, which is
    /// reported ([`EstimatorError::NotPositiveDefinite`]) and needs a reset.
    pub(crate) fn gain_update<const M: usize>(
        &mut self,
        source: Source,
        pxz: &SMatrix<f64, N_ERR, M>,
        s: &SMatrix<f64, M, M>,
        nu: &SVector<f64, M>,
        dim: usize,
    ) -> Result<UpdateOutcome, EstimatorError> {
        let stage = source.name();
        let s = (s + s.transpose()) * 0.5;
        let Some(s_chol) = s.cholesky() else {
            return Err(self.fail(EstimatorError::NotPositiveDefinite { stage }));
        };
        let l = s_chol.l();
        let Some(w) = l.solve_lower_triangular(nu) else {
            return Err(self.fail(EstimatorError::NotPositiveDefinite { stage }));
        };
        let nis = w.norm_squared();
        let threshold = self.gate[dim];
        if !nis.is_finite() || nis > threshold {
            self.source_counters(source).rejected_gate += 1;
            tracing::debug!(source = stage, nis, threshold, "update gated");
            return Ok(UpdateOutcome::Gated {
                nis,
                threshold,
                dim,
            });
        }
        // Uᵀ = L⁻¹ Pxzᵀ (M × N_ERR).
        let Some(ut) = l.solve_lower_triangular(&pxz.transpose()) else {
            return Err(self.fail(EstimatorError::NotPositiveDefinite { stage }));
        };
        let mut dx = ut.tr_mul(&w);
        let mut p = self.p;
        let col = |k: usize| &ut.as_slice()[k * M..(k + 1) * M];
        for c in 0..N_ERR {
            for r in c..N_ERR {
                let v = p[(r, c)] - dot(col(r), col(c));
                p[(r, c)] = v;
                p[(c, r)] = v;
            }
        }
        // Held states ([`Self::held_states`]): the Schmidt ("consider") update with zero
        // gain rows for them — their means and their covariance block stay, their
        // cross-covariances with the others are updated — which is the Joseph form at that
        // gain, so P stays positive definite.
        let held = self.held_states();
        for r in 0..N_ERR {
            if held[r] {
                dx[r] = 0.0;
                for c in 0..N_ERR {
                    if held[c] {
                        p[(r, c)] = self.p[(r, c)];
                    }
                }
            }
        }
        let x = self.x.boxplus(&dx);
        if !x.is_finite() || !all_finite(p.as_slice()) {
            return Err(self.fail(EstimatorError::NonFiniteState { stage }));
        }
        self.x = x;
        self.p = p;
        self.source_counters(source).accepted += 1;
        Ok(UpdateOutcome::Fused { nis, dim })
    }

    /// The gate threshold for a measurement dimension.
    pub fn gate_threshold(&self, dim: usize) -> f64 {
        self.gate.get(dim).copied().unwrap_or(f64::INFINITY)
    }

    /// Whether the thrust scale is being adapted now (issue 7).
    pub fn thrust_scale_adapting(&self) -> bool {
        self.thrust_mode.adapting
    }

    /// Whether the wind's fall-off is being adapted now: it is estimated
    /// (`filter.wind_falloff.estimate`), the whiskers see the airflow (only they observe
    /// it: [`Self::vertical_wind_observable`]) and the wind estimate is at least
    /// `filter.wind_falloff.min_wind`. In weaker wind the fall-off is barely seen (it scales
    /// the wind), and what the whiskers' model errors in fast flight leave in the wind
    /// estimate would be booked as fall-off: k is held (no process noise, no update) and
    /// adapts again when the wind returns.
    pub fn wind_falloff_adapting(&self) -> bool {
        self.process.spread.is_some()
            && self.vertical_wind_observable()
            && self.x.v_wind_w.norm() >= self.falloff_min_wind
    }

    /// Updates the flight phase and decides whether the thrust scale adapts from now on
    /// (called at every odometry update).
    ///
    /// On the ground (the thrust below half the weight, or not yet `min_height` above where
    /// it was) the ground's support force is an unknown external force: the interaction
    /// force takes it (with [`GROUND_TOUCH_SIGMA_PER_WEIGHT`] process noise), the wind is held,
    /// and the estimate says so ([`Estimate::airborne`]). At take-off the interaction force
    /// restarts from its prior and the wind's covariance from `filter.p0_v_wind` (mean kept).
    ///
    /// The thrust scale adapts while airborne (an in-air start counts: no climb is needed),
    /// the horizontal touch estimate is below `touch_threshold`, and after a contact that
    /// has held for `resume_after`.
    pub(crate) fn update_thrust_scale_mode(&mut self) {
        let weight = self.process.body.mass * self.process.body.gravity;
        let z = self.x.p_w.z;
        let low_thrust = self.last_u.f_cmd * self.x.thrust_scale < 0.5 * weight;
        let m = &mut self.thrust_mode;
        let was_airborne = m.airborne;
        if low_thrust {
            m.airborne = false;
            m.start_down = z;
        } else if !m.airborne && m.start_down - z >= m.min_height {
            m.airborne = true;
        }
        if m.airborne && !was_airborne {
            self.take_off();
        }
        let m = &mut self.thrust_mode;
        if !m.cfg_adapt {
            m.adapting = false;
            return;
        }
        let f = self.x.f_touch_w;
        let airborne = m.airborne;
        // A horizontal touch counts as a contact once the estimate has converged from its
        // prior (not in the first moments after a start or a take-off, while its σ is
        // still more than half the prior's).
        let k = idx::F_TOUCH;
        let var_h = self.p[(k, k)] + self.p[(k + 1, k + 1)];
        let converging = var_h > 0.25 * (self.p0[k] + self.p0[k + 1]);
        let quiet = airborne && (f.x.hypot(f.y) < m.touch_threshold || converging);
        if quiet {
            let since = *m.quiet_since_us.get_or_insert(self.t_us);
            m.adapting = !m.contact_seen || self.t_us.saturating_sub(since) >= m.resume_after_us;
            if m.adapting && !m.started {
                // First adaptation: from the configured constant to an uncertain state.
                m.started = true;
                let v = m.p0_var;
                self.restart_block(idx::THRUST_SCALE, 1, v);
            }
        } else {
            if airborne && m.adapting {
                m.contact_seen = true;
            }
            m.quiet_since_us = None;
            m.adapting = false;
        }
    }

    /// Lift-off: what the ground's support force left in the interaction force goes, and
    /// the wind (held on the ground) becomes as uncertain as at the start.
    fn take_off(&mut self) {
        self.x.f_touch_w = Vector3::zeros();
        self.restart_block(idx::F_TOUCH, 3, self.p0[idx::F_TOUCH]);
        for k in 0..3 {
            let v = self.p0[idx::V_WIND + k];
            self.restart_block(idx::V_WIND + k, 1, v);
        }
        tracing::debug!(t_us = self.t_us, "take-off: interaction force restarted");
    }

    /// Rows and columns `start..start + len` of P cleared, variance `var` on the diagonal.
    fn restart_block(&mut self, start: usize, len: usize, var: f64) {
        for k in start..start + len {
            self.p.row_mut(k).fill(0.0);
            self.p.column_mut(k).fill(0.0);
            self.p[(k, k)] = var;
        }
    }

    /// Whether the vehicle is airborne (see [`Self::update_thrust_scale_mode`]).
    pub fn airborne(&self) -> bool {
        self.thrust_mode.airborne
    }

    /// Whether the vertical wind is observable now: a whisker or airflow update was fused
    /// within `filter.separable_timeout` while airborne. Without the whiskers a vertical
    /// wind and a thrust-scale error look alike in hover, so the vertical wind is then held.
    pub fn vertical_wind_observable(&self) -> bool {
        self.thrust_mode.airborne && self.separable()
    }

    /// The error-state components held now (Schmidt: no process noise, zero gain):
    /// the thrust scale unless it adapts, the fall-off unless it adapts, the wind on the
    /// ground, the vertical wind unless it is observable.
    pub(crate) fn held_states(&self) -> [bool; N_ERR] {
        let mut h = [false; N_ERR];
        h[idx::THRUST_SCALE] = !self.thrust_mode.adapting;
        h[idx::WIND_FALLOFF] = !self.wind_falloff_adapting();
        let airborne = self.thrust_mode.airborne;
        for k in 0..2 {
            h[idx::V_WIND + k] = !airborne;
        }
        h[idx::V_WIND + 2] = !self.vertical_wind_observable();
        h
    }

    /// While the thrust scale adapts: the prior "no vertical touch", `f_touch_w.z = 0`
    /// with σ `no_touch_sigma`, a linear update that resolves the hover ambiguity between
    /// a vertical touch and a thrust-scale error in favour of the scale. It is not gated:
    /// its innovation is the very discrepancy the scale is there to absorb (when adaptation
    /// starts it is the whole thrust error, many σ of the touch alone); contact is
    /// detected by the horizontal touch instead ([`Self::update_thrust_scale_mode`]).
    pub(crate) fn no_touch_update(&mut self) -> Result<(), EstimatorError> {
        if !self.thrust_mode.adapting {
            return Ok(());
        }
        let k = idx::F_TOUCH + 2;
        let pxz = SMatrix::<f64, N_ERR, 1>::from_fn(|r, _| self.p[(r, k)]);
        let s = SMatrix::<f64, 1, 1>::new(self.p[(k, k)] + self.thrust_mode.no_touch_var);
        let nu = SVector::<f64, 1>::new(-self.x.f_touch_w.z);
        // Dimension 0 has no gate (its threshold is infinite).
        self.gain_update(Source::NoTouch, &pxz, &s, &nu, 0)?;
        Ok(())
    }

    /// Whether a separating (whisker/airflow) fusion happened within the timeout.
    pub(crate) fn separable(&self) -> bool {
        self.last_separating_fusion_us
            .is_some_and(|t| self.t_us.saturating_sub(t) <= self.separable_timeout_us)
    }
}

/// Checks an odometry sample and returns its (renormalized) attitude.
pub(crate) fn validate_odometry(
    odom: &Odometry,
) -> Result<nalgebra::UnitQuaternion<f64>, EstimatorError> {
    let finite = [&odom.p_w, &odom.v_w, &odom.omega_b]
        .iter()
        .all(|v| v.iter().all(|x| x.is_finite()))
        && odom.q_wb.coords.iter().all(|x| x.is_finite());
    let n = odom.q_wb.coords.norm();
    if !finite || (n - 1.0).abs() > 1e-3 {
        return Err(EstimatorError::InvalidInput { what: "odometry" });
    }
    Ok(nalgebra::UnitQuaternion::new_normalize(
        odom.q_wb.into_inner(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::relative_airflow_b;
    use nalgebra::{UnitQuaternion, Vector2};

    fn running() -> WindForceFilter {
        let cfg =
            Config::from_toml_str(include_str!("../../config/hexarotor.toml"), "h.toml").unwrap();
        let mut f = WindForceFilter::new(&cfg).unwrap();
        f.initialize(
            0,
            &Odometry {
                p_w: Vector3::zeros(),
                q_wb: UnitQuaternion::identity(),
                v_w: Vector3::zeros(),
                omega_b: Vector3::zeros(),
            },
        )
        .unwrap();
        f
    }

    #[test]
    fn cholesky_failure_in_each_stage_is_reported_then_reset_recovers() {
        let u = ControlInput {
            f_cmd: 12.85,
            tau_cmd_b: Vector3::zeros(),
        };
        let mut w = WhiskerAngles::default();
        w.theta[0] = Some(Vector2::zeros());
        let odom = Odometry {
            p_w: Vector3::zeros(),
            q_wb: UnitQuaternion::identity(),
            v_w: Vector3::zeros(),
            omega_b: Vector3::zeros(),
        };
        for stage in ["predict", "whiskers", "airflow"] {
            let mut f = running();
            // Force an indefinite covariance (not reachable through the public API).
            f.p = -Covariance::identity();
            let r = match stage {
                "predict" => f.predict_to(10_000, &u).map(|_| UpdateOutcome::Skipped),
                "whiskers" => f.update_whiskers(0, &w),
                _ => f.update_airflow(
                    0,
                    &AirflowMeasurement {
                        v_air_b: Vector3::zeros(),
                        sigma: None,
                    },
                ),
            };
            assert_eq!(r, Err(EstimatorError::NotPositiveDefinite { stage }));
            assert_eq!(f.status(), FilterStatus::Diverged);
            assert_eq!(f.counters().numerical_failures, 1);
            assert_eq!(f.predict_to(20_000, &u), Err(EstimatorError::Diverged));
            f.reset();
            assert_eq!(
                f.update_odometry(30_000, &odom).unwrap(),
                UpdateOutcome::Initialized
            );
            f.predict_to(40_000, &u).unwrap();
            assert!(matches!(
                f.update_whiskers(40_000, &w).unwrap(),
                UpdateOutcome::Fused { dim: 2, .. }
            ));
        }
        // An innovation covariance that is not PD (odometry: S = H P Hᵀ + R with P ≪ −R).
        let mut f = running();
        f.p = -Covariance::identity();
        assert_eq!(
            f.update_odometry(0, &odom),
            Err(EstimatorError::NotPositiveDefinite { stage: "odometry" })
        );
    }

    /// A filter after 1 s of synthetic flight in wind: a dense, correlated covariance.
    fn converging() -> WindForceFilter {
        use crate::estimator::synthetic::{Scenario, SyntheticRun};
        let cfg =
            Config::from_toml_str(include_str!("../../config/hexarotor.toml"), "h.toml").unwrap();
        let sc = Scenario {
            wind_w: Vector3::new(2.0, -1.0, 0.0),
            ..Scenario::default()
        };
        let mut gen = SyntheticRun::new(&cfg, sc, 3);
        let mut f = WindForceFilter::new(&cfg).unwrap();
        while gen.time_us() < 1_000_000 {
            for ev in gen.events().into_iter().flatten() {
                let _ = ev.apply_to(&mut f);
            }
            gen.advance();
        }
        f
    }

    #[test]
    fn permuted_square_root_reproduces_the_covariance() {
        let f = converging();
        let s = f.sigma_offsets().unwrap();
        let g2 = f.weights.gamma * f.weights.gamma;
        let err = (s * s.transpose() / g2 - f.p).abs().max();
        assert!(err < 1e-12 * f.p.abs().max(), "{err}");
        // The structure the filter relies on: the columns after the rotational ones leave
        // the rotational states exactly at the mean, the last three move p only.
        for j in ROT_ROWS..N_ERR {
            assert!(s
                .column(j)
                .fixed_rows::<ROT_ROWS>(0)
                .iter()
                .all(|v| *v == 0.0));
        }
        for j in N_ERR - 3..N_ERR {
            for r in (0..N_ERR).filter(|r| !(idx::P..idx::P + 3).contains(r)) {
                assert_eq!(s[(r, j)], 0.0);
            }
        }
        // Not positive definite: no factor.
        let mut g = f.clone();
        g.p[(idx::V, idx::V)] = -1.0;
        assert!(g.sigma_offsets().is_none());
    }

    #[test]
    fn measurement_ut_skips_exactly_the_points_h_ignores() {
        // The airflow map depends on attitude, v and wind only: declaring that must give
        // the update of declaring every block, with fewer evaluations.
        let f = converging();
        let z =
            relative_airflow_b(&f.x.q_wb, &f.x.v_wind_w, &f.x.v_w) + Vector3::new(0.2, -0.1, 0.1);
        let r = Vector3::repeat(0.09);
        let mut runs = Vec::new();
        for depends in [
            &[idx::ATT, idx::V, idx::V_WIND][..],
            &[
                idx::ATT,
                idx::OMEGA,
                idx::P,
                idx::V,
                idx::F_TOUCH,
                idx::V_WIND,
            ][..],
        ] {
            let mut g = f.clone();
            let mut calls = 0;
            let out = g
                .ut_update::<3>(Source::Airflow, &z, &r, 3, depends, |x| {
                    calls += 1;
                    relative_airflow_b(&x.q_wb, &x.v_wind_w, &x.v_w)
                })
                .unwrap();
            assert!(matches!(out, UpdateOutcome::Fused { .. }), "{out:?}");
            runs.push((g, calls));
        }
        let ((a, calls_a), (b, calls_b)) = (&runs[0], &runs[1]);
        assert_eq!((*calls_a, *calls_b), (1 + 2 * 12, 1 + 2 * N_ERR));
        assert!(a.x.boxminus(&b.x).norm() < 1e-12);
        assert!((a.p - b.p).abs().max() < 1e-12 * f.p.abs().max());
    }

    #[test]
    fn persistent_whisker_rejection_ends_in_a_soft_fusion_that_recovers_the_wind() {
        use crate::estimator::synthetic::{Scenario, SyntheticRun};
        let cfg =
            Config::from_toml_str(include_str!("../../config/hexarotor.toml"), "h.toml").unwrap();
        let sc = Scenario {
            wind_w: Vector3::new(3.0, 0.0, 0.0),
            ..Scenario::default()
        };
        let mut gen = SyntheticRun::new(&cfg, sc, 9);
        let mut f = WindForceFilter::new(&cfg).unwrap();
        let run_to = |f: &mut WindForceFilter, gen: &mut SyntheticRun, t_us: u64| {
            while gen.time_us() < t_us {
                for ev in gen.events().into_iter().flatten() {
                    let _ = ev.apply_to(f);
                }
                gen.advance();
            }
        };
        run_to(&mut f, &mut gen, 3_000_000);
        assert!((f.x.v_wind_w - Vector3::new(3.0, 0.0, 0.0)).norm() < 0.3);
        assert_eq!(f.counters.whisker_soft_fusions, 0);
        // A wind estimate knocked 6 m/s east, confidently: every whisker update is gated
        // (the wind's random walk alone would take seconds to widen the gate).
        f.x.v_wind_w.y += 6.0;
        for k in idx::V_WIND..idx::V_WIND + 3 {
            f.p.row_mut(k).fill(0.0);
            f.p.column_mut(k).fill(0.0);
            f.p[(k, k)] = 1e-4;
        }
        let gated = f.counters.whiskers.rejected_gate;
        run_to(&mut f, &mut gen, 3_400_000);
        assert!(f.counters.whiskers.rejected_gate >= gated + 15);
        assert_eq!(f.counters.whisker_soft_fusions, 0);
        // After WHISKER_REJECTIONS_BEFORE_RESET rejections the soft gate fuses them and the
        // wind comes back (with `filter.whisker_model.large_deflection` on it takes ~4 s: its
        // larger innovations inflate the soft fusions' noise more).
        run_to(&mut f, &mut gen, 6_000_000);
        assert!(f.counters.whisker_soft_fusions > 0);
        let err = (f.x.v_wind_w - Vector3::new(3.0, 0.0, 0.0)).norm();
        assert!(err < 0.3, "wind error {err} after the soft fusions");
    }

    #[test]
    fn initial_covariance_follows_the_configuration() {
        let f = running();
        let p = f.covariance();
        assert!((p[(idx::F_TOUCH, idx::F_TOUCH)] - 4.0).abs() < 1e-12); // p0_f_touch = 2 N
        assert!((p[(idx::V_WIND + 2, idx::V_WIND + 2)] - 4.0).abs() < 1e-12); // 2 m/s
        assert!((p[(idx::P, idx::P)] - 1e-4).abs() < 1e-12); // r_position = 0.01 m
        assert_eq!(p[(idx::P, idx::V)], 0.0);
    }

    #[test]
    fn process_noise_grows_the_random_walks_by_q_squared_dt() {
        let mut f = running();
        let u = ControlInput {
            f_cmd: 1.31 * 9.80665,
            tau_cmd_b: Vector3::zeros(),
        };
        let before = *f.covariance();
        f.predict_to(50_000, &u).unwrap();
        let after = f.covariance();
        // f_touch and v_wind are decoupled random walks at hover with zero airflow
        // (the drag's derivative is μ1 there, small over 50 ms): growth q² dt.
        let d_touch = after[(idx::F_TOUCH, idx::F_TOUCH)] - before[(idx::F_TOUCH, idx::F_TOUCH)];
        assert!((d_touch - 0.25 * 0.05).abs() < 1e-9, "{d_touch}");
        let d_wind = after[(idx::V_WIND, idx::V_WIND)] - before[(idx::V_WIND, idx::V_WIND)];
        assert!((d_wind - 0.25 * 0.05).abs() < 1e-9, "{d_wind}");
    }
}

#[cfg(test)]
mod wind_gradient_tests {
    use super::*;
    use crate::estimator::synthetic::{Scenario, SyntheticRun};
    use crate::model::relative_airflow_b;

    /// A filter converged on 3 s of synthetic hover in `wind_w` (uniform), with
    /// `filter.wind_gradient = 0`, the small-angle whisker model (the one `angles` below
    /// and the synthetic generator use) and a uniform wind (no fall-off state): this test
    /// is about the noise term only.
    fn converged(wind_w: Vector3<f64>) -> WindForceFilter {
        converged_with(wind_w, false)
    }

    /// [`converged`] with the wind's fall-off state on or off.
    fn converged_with(wind_w: Vector3<f64>, falloff: bool) -> WindForceFilter {
        let mut cfg =
            Config::from_toml_str(include_str!("../../config/hexarotor.toml"), "h.toml").unwrap();
        cfg.filter.wind_gradient = 0.0;
        cfg.filter.whisker_model.large_deflection = false;
        cfg.filter.wind_falloff.estimate = falloff;
        let sc = Scenario {
            wind_w,
            ..Scenario::default()
        };
        let mut gen = SyntheticRun::new(&cfg, sc, 4);
        let mut f = WindForceFilter::new(&cfg).unwrap();
        while gen.time_us() < 3_000_000 {
            for ev in gen.events().into_iter().flatten() {
                let _ = ev.apply_to(&mut f);
            }
            gen.advance();
        }
        f
    }

    /// The deflections of the model when sensor i sees `scale(i) × wind` (a jet that is
    /// weaker at the guards than at the CoM).
    fn angles(f: &WindForceFilter, scale: impl Fn(usize) -> f64) -> WhiskerAngles {
        let per_rotor = f.held_control().f_cmd * f.x.thrust_scale / f.rotors.len() as f64;
        let mut a = WhiskerAngles::default();
        for (i, g) in f.whiskers.iter().enumerate().take(f.n_whiskers) {
            let v = relative_airflow_b(&f.x.q_wb, &(f.x.v_wind_w * scale(i)), &f.x.v_w);
            a.theta[i] = Some(g.deflection_in_wash(&v, &f.x.omega_b, per_rotor));
        }
        a
    }

    #[test]
    fn representativeness_noise_weights_the_sensor_near_the_com_in_wind_only() {
        let wind = Vector3::new(3.0, 0.0, 0.0);
        let f0 = converged(wind);
        assert!((f0.x.v_wind_w - wind).norm() < 0.3, "{}", f0.x.v_wind_w);
        let mut f1 = f0.clone();
        f1.wind_gradient = 0.25;
        // The top sensor (0.12 m from the CoM) sees the CoM's wind, the guard sensors
        // (0.36 m) 20 % less, as in a jet narrower than the frame.
        let near = |i: usize| f0.whiskers[i].r_s_b.norm() < 0.2;
        assert_eq!((0..f0.n_whiskers).filter(|&i| near(i)).count(), 1);
        let a = angles(&f0, |i| if near(i) { 1.0 } else { 0.8 });
        let t = f0.time_us() + 20_000;
        let (mut g0, mut g1) = (f0.clone(), f1.clone());
        for _ in 0..10 {
            g0.update_whiskers(t, &a).unwrap();
            g1.update_whiskers(t, &a).unwrap();
        }
        // Uniform noise: the wind lands near the sensors' average; with the gradient term
        // the guard sensors weigh less and the near sensor pulls it towards the CoM's.
        let (w0, w1) = (g0.x.v_wind_w.x, g1.x.v_wind_w.x);
        assert!(w1 > w0 + 0.1, "with gradient {w1}, without {w0}");
        // Still air: the term vanishes and both filters update identically.
        let (mut s0, mut s1) = (f0.clone(), f1.clone());
        s0.x.v_wind_w = Vector3::zeros();
        s1.x.v_wind_w = Vector3::zeros();
        let a = angles(&s0, |_| 1.0);
        s0.update_whiskers(t, &a).unwrap();
        s1.update_whiskers(t, &a).unwrap();
        assert_eq!(s0.x.v_wind_w, s1.x.v_wind_w);
        assert_eq!(s0.p, s1.p);
    }

    /// The part of sensor i's fins' position across the wind, squared \[m²\].
    fn across_sq(f: &WindForceFilter, i: usize) -> f64 {
        let r = f.whiskers[i].r_air_b;
        let w = f.x.q_wb.inverse_transform_vector(&f.x.v_wind_w).normalize();
        r.norm_squared() - r.dot(&w).powi(2)
    }

    #[test]
    fn wind_falloff_state_reads_a_jet_narrower_than_the_frame() {
        let wind = Vector3::new(3.0, 0.0, 0.0);
        let (f_on, f_off) = (converged_with(wind, true), converged(wind));
        // Uniform (synthetic) wind: no fall-off, and the state adapts in 3 m/s.
        assert!(f_on.wind_falloff_adapting());
        assert!(f_on.x.wind_falloff.abs() < 0.3, "{}", f_on.x.wind_falloff);
        assert!((f_on.x.v_wind_w - wind).norm() < 0.3, "{}", f_on.x.v_wind_w);
        // A Gaussian jet of half-width 0.6 m on the CoM (k = ln 2 / 0.36 = 1.93 /m² to
        // second order): each sensor sees exp(−ln 2 ρ²/b²) of the axis wind, the guards'
        // fins (0.44 m out) 0.69 of it, the top one's (0.2 m) 0.93.
        let jet = |f: &WindForceFilter, i: usize| {
            (-std::f64::consts::LN_2 * across_sq(f, i) / 0.36).exp()
        };
        let (a_on, a_off) = (
            angles(&f_on, |i| jet(&f_on, i)),
            angles(&f_off, |i| jet(&f_off, i)),
        );
        let t = f_on.time_us() + 20_000;
        let (mut g_on, mut g_off) = (f_on.clone(), f_off.clone());
        // The uniform wind has taught the filter k ≈ 0 to within ~0.07; a new jet starts
        // from the prior again (σ `p0`, uncorrelated), as after a spell of weak wind.
        let kk = idx::WIND_FALLOFF;
        for j in 0..N_ERR {
            g_on.p[(kk, j)] = 0.0;
            g_on.p[(j, kk)] = 0.0;
        }
        g_on.p[(kk, kk)] = 1.0;
        for _ in 0..30 {
            g_on.update_whiskers(t, &a_on).unwrap();
            g_off.update_whiskers(t, &a_off).unwrap();
        }
        // With the state: the axis wind and about the jet's k (the quadratic profile is a
        // little steeper than the Gaussian at the guards); a uniform wind reads the jet low.
        let (k, w_on, w_off) = (g_on.x.wind_falloff, g_on.x.v_wind_w.x, g_off.x.v_wind_w.x);
        assert!((1.3..2.3).contains(&k), "k {k}");
        assert!((w_on - f_on.x.v_wind_w.x).abs() < 0.15, "on {w_on}");
        assert!(w_off < f_off.x.v_wind_w.x - 0.3, "off {w_off}");
        // Below min_wind the fall-off is held: a disagreement between the sensors moves
        // neither its mean nor its variance.
        let mut s = f_on.clone();
        s.x.v_wind_w = Vector3::new(0.5, 0.0, 0.0);
        assert!(!s.wind_falloff_adapting());
        let a = angles(&s, |i| if across_sq(&s, i) > 0.1 { 0.5 } else { 1.0 });
        let (k0, pk0) = (
            s.x.wind_falloff,
            s.p[(idx::WIND_FALLOFF, idx::WIND_FALLOFF)],
        );
        for _ in 0..10 {
            s.update_whiskers(t, &a).unwrap();
        }
        // (The first update predicts 20 ms: the sigma points give P's k entry back to
        // rounding.)
        assert!(
            (s.x.wind_falloff - k0).abs() < 1e-12,
            "{}",
            s.x.wind_falloff
        );
        let pk = s.p[(idx::WIND_FALLOFF, idx::WIND_FALLOFF)];
        assert!((pk - pk0).abs() < 1e-12 * pk0, "{pk} vs {pk0}");
    }
}
