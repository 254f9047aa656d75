//! The estimator pipeline: THE one path from timestamped inputs to published estimates,
//! shared by the daemon, the replay tool and the hardware-in-the-loop runs (`docs/design.md` §1).
//!
//! ```text
//! push(arrival, Input) ─► ReorderBuffer ─► in time order:
//!     Motors    : PWM per channel → throttle → (f_cmd, τ_cmd) by the rotor model, held
//!     Odometry  : predict to t, odometry update (initializes / re-initializes the filter)
//!     Whiskers  : b (as recorded, f32) → θ (eq:from_b_to_theta, polarity, the rods' mass
//!                 loading by the IMU's specific force off (`mass_loading`), offsets;
//!                 offsets re-zeroed on the ground with the motors off, `ground_zero`) →
//!                 predict to t, whisker update
//!     Imu       : staleness, the mass-loading correction's specific force
//!   and at every output tick T = k·period of the event timeline (before the first input
//!   with t ≥ T): predict to T, estimate, health flags, contact detector → Output
//! ```
//!
//! Determinism: the pipeline is a pure function of the sequence of `(arrival, input)`
//! pairs (no clock, no randomness, integer µs times): replaying the recorded arrivals
//! reproduces every output bit for bit.
//!
//! Staleness: when odometry or motor outputs are older than their timeout the filter is
//! *held* (no prediction past the last good input, the estimate is flagged and
//! `FILTER_OK` is cleared); when both are fresh again the filter is reset and
//! re-initialized from the next odometry sample (the `RESET` bit marks the next estimate).
//! A diverged filter is reset the same way.
//!
//! No-touch mode (`daemon.assume_no_touch`, the stock-autopilot baseline): the filter's
//! interaction force is pinned to zero by giving it a tiny prior and process noise
//! ([`NO_TOUCH_SIGMA`]) and no whisker update is fused, so the whole external force is
//! explained by the drag model and the wind comes from drag alone, in 3-D.

mod contact;
pub mod frontend;
pub mod ground_zero;
pub mod lstm_source;
pub mod mass_loading;
pub mod publish;
mod reorder;
pub mod synthetic;
pub mod types;

pub use contact::ContactDetector;
pub use ground_zero::GroundZero;
pub use lstm_source::{pipeline_for, LstmInputs, LstmSource, LstmStep};
pub use mass_loading::MassCorrection;
pub use reorder::{Refused, ReorderBuffer, MAX_FUTURE_US};
pub use types::*;

use crate::config::{Config, MagnetPolarity, WhiskerSource};
use crate::estimator::{
    ControlInput, EstimatorError, FilterStatus, WhiskerAngles, WindForceFilter, MAX_WHISKERS,
};
use crate::model::RotorModel;
use nalgebra::Vector2;

/// Prior σ [N] and process-noise density [N/√s] of f_touch in no-touch mode.
pub const NO_TOUCH_SIGMA: f64 = 1e-3;

/// The largest wind [m/s] and external force per kilogram [N/kg] an estimate may hold and
/// still be flagged OK: beyond them (a hurricane, 10 g) it is the filter that is wrong.
pub const PLAUSIBLE_WIND: f64 = 70.0;
/// See [`PLAUSIBLE_WIND`].
pub const PLAUSIBLE_FORCE_PER_KG: f64 = 100.0;

/// The output guard: every published quantity finite with a finite, non-negative variance,
/// the wind and the forces within [`PLAUSIBLE_WIND`] and [`PLAUSIBLE_FORCE_PER_KG`] (×
/// the vehicle's mass for the total external force).
fn plausible(e: &crate::estimator::Estimate, max_force_n: f64) -> bool {
    let ok3 = |x: &crate::estimator::Estimated3| {
        x.mean.iter().all(|v| v.is_finite())
            && x.cov.diagonal().iter().all(|v| v.is_finite() && *v >= 0.0)
    };
    [
        &e.v_wind_w,
        &e.f_touch_w,
        &e.f_drag_w,
        &e.f_ext_w,
        &e.v_air_b,
    ]
    .into_iter()
    .all(ok3)
        && e.thrust_scale.0.is_finite()
        && e.v_wind_w.mean.norm() <= PLAUSIBLE_WIND
        && e.f_ext_w.mean.norm() <= max_force_n
}

/// An estimate is late ([`health::LATE`]) when it is emitted more than the reorder window
/// plus the larger of the output period and this [µs] behind the arrival timeline: its
/// inputs were interrupted, it is not fresh.
pub const LATE_MARGIN_US: u64 = 200_000;

/// Why the pipeline cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The filter rejected the configuration.
    #[error(transparent)]
    Estimator(#[from] EstimatorError),
    /// The LSTM source does not fit the vehicle.
    #[error(transparent)]
    Lstm(#[from] crate::lstm::features::FeatureError),
    /// `airflow = "lstm"` without `lstm_model`.
    #[error("daemon.airflow = \"lstm\" needs daemon.lstm_model")]
    NoLstmModel,
    /// The LSTM model file does not load.
    #[error("LSTM model")]
    LstmModel(#[from] crate::lstm::LstmError),
    /// Offsets given for a different number of whiskers.
    #[error("{got} whisker offsets given, {want} whiskers configured")]
    Offsets {
        /// Given.
        got: usize,
        /// Configured.
        want: usize,
    },
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    id: u8,
    polarity: MagnetPolarity,
    last_ok_us: Option<u64>,
}

/// Settings of the pipeline, from `[daemon]`.
#[derive(Debug, Clone)]
struct Settings {
    period_us: u64,
    odometry_timeout_us: u64,
    motors_timeout_us: u64,
    imu_timeout_us: u64,
    whiskers_timeout_us: u64,
    whisker_source: WhiskerSource,
    assume_no_touch: bool,
    /// The reorder window [µs].
    window_us: u64,
    /// An estimate emitted more than this behind the arrival timeline is late [µs].
    late_after_us: u64,
    /// The largest plausible external force [N] ([`PLAUSIBLE_FORCE_PER_KG`] × mass).
    max_force_n: f64,
}

/// The estimator pipeline.
#[derive(Debug, Clone)]
pub struct Pipeline {
    s: Settings,
    filter: WindForceFilter,
    rotors: RotorModel,
    reorder: ReorderBuffer,
    slots: [Slot; MAX_WHISKERS],
    n_slots: usize,
    control: Option<ControlInput>,
    start_us: Option<u64>,
    last_odometry_us: Option<u64>,
    last_motors_us: Option<u64>,
    last_imu_us: Option<u64>,
    last_whiskers_us: Option<u64>,
    /// The filter is held (stale inputs or divergence) and must be reset before use.
    held: bool,
    reset_since_output: bool,
    next_tick_us: Option<u64>,
    contact: ContactDetector,
    last_health: Option<u32>,
    outputs: Vec<Output>,
    counters: PipelineCounters,
    /// The LSTM airflow source, when selected ([`Self::set_lstm`]).
    lstm: Option<LstmSource>,
    /// The source of the latest fused airflow information.
    last_airflow: AirflowSource,
    /// The whisker offsets: calibrated, then zeroed on the ground.
    ground: GroundZero,
    /// The Earth's field taken off the readings (`filter.whisker_model.earth_field_ned_ut`).
    earth: lstm_source::EarthCorrection,
    /// The rods' mass loading taken off the angles (`whiskers[i].mass_coeff`).
    mass: MassCorrection,
    /// When the last motor-rejection warning was logged (pipeline time).
    last_motor_warn_us: Option<u64>,
}

/// Motor outputs that cannot be used are warned about at most this often [µs].
const MOTOR_WARN_PERIOD_US: u64 = 10_000_000;

fn us(s: f64) -> u64 {
    (s * 1e6).round() as u64
}

impl Pipeline {
    /// A pipeline for the validated configuration `cfg` (its `[daemon]` section gives the
    /// loop settings), with the calibrated offset angles of `cfg.whiskers[i]` in
    /// `offsets[i]` (empty: no offsets).
    pub fn new(cfg: &Config, offsets: &[[f64; 2]]) -> Result<Self, PipelineError> {
        if !offsets.is_empty() && offsets.len() != cfg.whiskers.len() {
            return Err(PipelineError::Offsets {
                got: offsets.len(),
                want: cfg.whiskers.len(),
            });
        }
        let d = &cfg.daemon;
        let mut fcfg = cfg.clone();
        if d.assume_no_touch {
            fcfg.filter.q_f_touch = NO_TOUCH_SIGMA;
            fcfg.filter.p0_f_touch = NO_TOUCH_SIGMA;
        }
        let filter = WindForceFilter::new(&fcfg)?;
        let rotors = filter.rotor_model().clone();
        let mut slots = [Slot {
            id: u8::MAX,
            polarity: MagnetPolarity::NorthUp,
            last_ok_us: None,
        }; MAX_WHISKERS];
        for (i, w) in cfg.whiskers.iter().enumerate().take(MAX_WHISKERS) {
            slots[i] = Slot {
                id: w.id,
                polarity: w.magnet,
                last_ok_us: None,
            };
        }
        Ok(Self {
            s: Settings {
                period_us: d.output_period_us(),
                odometry_timeout_us: us(d.odometry_timeout_s),
                motors_timeout_us: us(d.motors_timeout_s),
                imu_timeout_us: us(d.imu_timeout_s),
                whiskers_timeout_us: us(d.whiskers_timeout_s),
                whisker_source: d.whisker_source,
                assume_no_touch: d.assume_no_touch,
                window_us: d.reorder_window_us(),
                late_after_us: d.reorder_window_us() + d.output_period_us().max(LATE_MARGIN_US),
                max_force_n: PLAUSIBLE_FORCE_PER_KG * cfg.vehicle.mass,
            },
            filter,
            rotors,
            reorder: ReorderBuffer::new(d.reorder_window_us()),
            slots,
            n_slots: cfg.whiskers.len().min(MAX_WHISKERS),
            control: None,
            start_us: None,
            last_odometry_us: None,
            last_motors_us: None,
            last_imu_us: None,
            last_whiskers_us: None,
            held: false,
            reset_since_output: false,
            next_tick_us: None,
            contact: ContactDetector::new(
                d.contact_threshold_n,
                d.contact_sigmas,
                us(d.contact_hold_s),
                d.contact_release_fraction,
            ),
            last_health: None,
            outputs: Vec::with_capacity(64),
            counters: PipelineCounters::default(),
            lstm: None,
            last_airflow: AirflowSource::WhiskerModel,
            earth: lstm_source::EarthCorrection::new(cfg),
            mass: MassCorrection::new(cfg),
            last_motor_warn_us: None,
            ground: GroundZero::new(cfg, offsets),
        })
    }

    /// The filter (for counters and inspection).
    pub fn filter(&self) -> &WindForceFilter {
        &self.filter
    }

    /// The pipeline's counters.
    pub fn counters(&self) -> &PipelineCounters {
        &self.counters
    }

    /// The newest arrival time seen [µs].
    pub fn watermark_us(&self) -> u64 {
        self.reorder.watermark()
    }

    /// Inputs waiting in the reorder window.
    pub fn pending(&self) -> usize {
        self.reorder.len()
    }

    /// Selects the LSTM airflow source (`airflow = lstm`): from now on every whisker cycle
    /// with complete inputs fuses the LSTM's v_air_b with the model's σ through
    /// `update_airflow`; incomplete cycles fall back to the whisker model.
    pub fn set_lstm(
        &mut self,
        cfg: &Config,
        model: crate::lstm::LstmModel,
    ) -> Result<(), PipelineError> {
        self.lstm = Some(LstmSource::new(cfg, model)?);
        Ok(())
    }

    /// The airflow source of the estimates (with the LSTM selected: the source of the
    /// latest whisker cycle, `WhiskerModel` during fallback).
    pub fn airflow_source(&self) -> AirflowSource {
        if self.s.assume_no_touch || self.s.whisker_source == WhiskerSource::None {
            AirflowSource::None
        } else {
            self.last_airflow
        }
    }

    /// Adds an input that arrived at `arrival_us` and processes every input whose reorder
    /// window has passed. Outputs collect until [`Self::drain_outputs`].
    pub fn push(&mut self, arrival_us: u64, input: Input) {
        self.counters.inputs += 1;
        match self.reorder.push(arrival_us, input) {
            Ok(()) => {}
            Err(Refused::Late) => {
                self.counters.late += 1;
                tracing::debug!(
                    t_us = input.t_us,
                    arrival_us,
                    "input arrived after the reorder window: dropped"
                );
            }
            Err(Refused::Future) => {
                self.counters.future += 1;
                tracing::debug!(
                    t_us = input.t_us,
                    arrival_us,
                    "input time far ahead of its arrival: dropped"
                );
            }
        }
        self.release();
    }

    /// Moves the arrival timeline without an input (processes what became ready).
    pub fn advance(&mut self, arrival_us: u64) {
        self.reorder.advance(arrival_us);
        self.release();
    }

    /// Processes every input whose window has passed, then emits the output ticks the
    /// window has passed too: no input can change them any more (an input older than the
    /// window is refused), so an estimate goes out even while the inputs are silent — with
    /// the stale bits of what is missing — at every advance of the arrival timeline.
    fn release(&mut self) {
        while let Some(i) = self.reorder.pop_ready() {
            self.process(i);
        }
        if self.start_us.is_some() {
            if let Some(t) = self.reorder.watermark().checked_sub(self.s.window_us) {
                self.ticks_until(t);
            }
        }
    }

    /// End of stream: processes every pending input.
    pub fn flush(&mut self) {
        while let Some(i) = self.reorder.pop_any() {
            self.process(i);
        }
    }

    /// The outputs produced so far, oldest first.
    pub fn drain_outputs(&mut self) -> std::vec::Drain<'_, Output> {
        self.outputs.drain(..)
    }

    fn stale(last: Option<u64>, t: u64, timeout: u64) -> bool {
        last.is_none_or(|l| t.saturating_sub(l) > timeout)
    }

    fn odometry_stale(&self, t: u64) -> bool {
        Self::stale(self.last_odometry_us, t, self.s.odometry_timeout_us)
    }

    fn motors_stale(&self, t: u64) -> bool {
        Self::stale(self.last_motors_us, t, self.s.motors_timeout_us)
    }

    /// Holds a running filter whose inputs went stale (no prediction past them).
    fn check_hold(&mut self, t: u64) {
        let running = self.filter.status() != FilterStatus::Uninitialized;
        if running && !self.held && (self.odometry_stale(t) || self.motors_stale(t)) {
            tracing::warn!(t_us = t, "estimator inputs stale: filter held");
            self.held = true;
        }
    }

    fn filter_error(&mut self, what: &'static str, e: EstimatorError) {
        self.counters.filter_errors += 1;
        tracing::debug!(what, error = %e, "filter call failed");
        if self.filter.status() == FilterStatus::Diverged
            || matches!(e, EstimatorError::GapTooLong { .. })
        {
            self.held = true;
        }
    }

    fn usable(&self) -> bool {
        !self.held && self.filter.status() == FilterStatus::Running
    }

    fn process(&mut self, input: Input) {
        let t = input.t_us;
        self.counters.processed += 1;
        self.start_us.get_or_insert(t);
        self.ticks_until(t);
        self.check_hold(t);
        match input.kind {
            InputKind::Imu(imu) => {
                self.last_imu_us = Some(t);
                self.mass.on_imu(t, &imu);
                if let Some(l) = self.lstm.as_mut() {
                    l.on_imu(t, &imu);
                }
            }
            InputKind::Motors(m) => self.on_motors(t, &m),
            InputKind::Odometry(o) => self.on_odometry(t, &o),
            InputKind::Whiskers(w) => self.on_whiskers(t, &w),
        }
    }

    fn on_motors(&mut self, t: u64, m: &MotorPwm) {
        let mut ch = [f64::NAN; MAX_CHANNELS];
        for (c, p) in ch.iter_mut().zip(m.pwm_us.iter()) {
            *c = f64::from(*p);
        }
        let u = match self.rotors.mix_channels(&ch) {
            Ok(out) => out.input,
            Err(e) => {
                self.counters.motor_rejects += 1;
                let due = self
                    .last_motor_warn_us
                    .is_none_or(|l| t.saturating_sub(l) >= MOTOR_WARN_PERIOD_US);
                if due {
                    self.last_motor_warn_us = Some(t);
                    tracing::warn!(
                        rejected = self.counters.motor_rejects,
                        error = %e,
                        "motor outputs rejected: the filter has no thrust input and waits \
                         (motors stale) until they can be used"
                    );
                }
                return;
            }
        };
        self.control = Some(u);
        self.last_motors_us = Some(t);
        self.ground.on_control(t, u.f_cmd);
        if let Some(l) = self.lstm.as_mut() {
            l.on_motors(t, &ch);
        }
        if self.usable() {
            if let Err(e) = self.filter.apply_control(t, &u) {
                self.filter_error("motors", e);
            }
        }
    }

    fn on_odometry(&mut self, t: u64, o: &crate::estimator::Odometry) {
        self.last_odometry_us = Some(t);
        self.earth.on_odometry(&o.q_wb);
        self.ground.on_odometry(&o.v_w);
        let fresh_motors = !self.motors_stale(t);
        let needs_init = self.held || self.filter.status() != FilterStatus::Running;
        if needs_init {
            if !fresh_motors {
                return; // wait for a control input
            }
            if self.filter.status() != FilterStatus::Uninitialized {
                self.filter.reset();
                self.counters.resets += 1;
                self.reset_since_output = true;
                tracing::info!(t_us = t, "filter reset: inputs fresh again");
            }
            if let Some(u) = self.control {
                // Stored as the held input of the uninitialized filter.
                let _ = self.filter.apply_control(t, &u);
            }
            match self.filter.update_odometry(t, o) {
                Ok(_) => self.held = false,
                Err(e) => self.filter_error("odometry", e),
            }
            return;
        }
        if let Err(e) = self.filter.update_odometry(t, o) {
            self.filter_error("odometry", e);
        }
    }

    /// The mass-loading correction (its counters: IMU samples refused, rest fallbacks).
    pub fn mass_correction(&self) -> &MassCorrection {
        &self.mass
    }

    /// The current offset of whisker slot `i`: calibrated, or zeroed on the ground.
    pub fn whisker_offset(&self, i: usize) -> Vector2<f64> {
        self.ground.offset(i)
    }

    fn on_whiskers(&mut self, t: u64, w: &WhiskerCycle) {
        if self.s.whisker_source == WhiskerSource::None {
            return;
        }
        self.last_whiskers_us = Some(t);
        let mut raw = [None; MAX_WHISKERS];
        for r in w.readings() {
            let Some(i) = self.slots[..self.n_slots]
                .iter()
                .position(|s| s.id == r.sensor_id)
            else {
                self.counters.whisker_rejects += 1;
                continue;
            };
            // eq:from_b_to_theta on the magnet's field: the Earth's in the chip axes off.
            let r = self.earth.reading(i, r);
            match lstm_source::reading_theta(&r, self.slots[i].polarity, &Vector2::zeros()) {
                Some(th) => {
                    // The rods' mass loading off, before the ground zero (`mass_loading`).
                    raw[i] = Some(self.mass.theta(i, t, &th));
                    self.slots[i].last_ok_us = Some(t);
                }
                None => self.counters.whisker_rejects += 1,
            }
        }
        let before = self.ground.segments();
        if self.ground.on_cycle(t, &raw) && self.ground.segments() != before {
            self.counters.ground_zeros += 1;
            tracing::info!(
                t_us = t,
                offsets = ?(0..self.n_slots).map(|i| self.ground.offset(i)).collect::<Vec<_>>(),
                "whiskers zeroed on the ground (motors off, at rest)"
            );
        }
        let mut angles = WhiskerAngles::default();
        let mut any = false;
        for (i, th) in raw.iter().enumerate().take(self.n_slots) {
            if let Some(th) = th {
                angles.theta[i] = Some(th - self.ground.offset(i));
                any = true;
            }
        }
        if !any || self.s.assume_no_touch || !self.usable() {
            return;
        }
        if let Some(l) = self.lstm.as_mut() {
            let (imu_to, motors_to) = (self.s.imu_timeout_us, self.s.motors_timeout_us);
            match l.step(t, &angles, imu_to, motors_to) {
                LstmStep::Measurement(m) => {
                    self.last_airflow = AirflowSource::Lstm;
                    if let Err(e) = self.filter.update_airflow(t, &m) {
                        self.filter_error("lstm airflow", e);
                    }
                    return;
                }
                LstmStep::Filling => {}
                LstmStep::Incomplete => self.counters.lstm_fallbacks += 1,
            }
        }
        self.last_airflow = AirflowSource::WhiskerModel;
        if let Err(e) = self.filter.update_whiskers(t, &angles) {
            self.filter_error("whiskers", e);
        }
    }

    /// Emits the estimate of every output tick up to `t` (only the newest after a gap).
    fn ticks_until(&mut self, t: u64) {
        let p = self.s.period_us;
        let next = *self.next_tick_us.get_or_insert((t / p + 1) * p);
        if t < next {
            return;
        }
        let tick = t / p * p; // newest tick ≤ t
        self.emit(tick);
        self.next_tick_us = Some(tick + p);
    }

    fn health_at(&self, t: u64, est: &crate::estimator::Estimate) -> u32 {
        let mut h = 0;
        let odo = self.odometry_stale(t);
        let mot = self.motors_stale(t);
        if odo {
            h |= health::ODOMETRY_STALE;
        }
        if mot {
            h |= health::MOTORS_STALE;
        }
        if Self::stale(self.last_imu_us, t, self.s.imu_timeout_us) {
            h |= health::IMU_STALE;
        }
        let running = self.usable() && est.status == FilterStatus::Running;
        if running && !est.airborne {
            h |= health::ON_GROUND;
        }
        let late = self.reorder.watermark().saturating_sub(t) > self.s.late_after_us;
        if late {
            h |= health::LATE;
        }
        if running && est.airborne && !odo && !mot && !late && plausible(est, self.s.max_force_n) {
            h |= health::FILTER_OK;
        }
        let separable = h & health::FILTER_OK != 0 && est.wind_touch_separable;
        if !(self.s.assume_no_touch || separable) {
            h |= health::NOT_SEPARABLE;
        }
        if self.s.whisker_source != WhiskerSource::None {
            if Self::stale(self.last_whiskers_us, t, self.s.whiskers_timeout_us) {
                h |= health::WHISKERS_STALE;
            }
            let start = self.start_us.unwrap_or(t);
            for (i, s) in self.slots[..self.n_slots].iter().enumerate() {
                if Self::stale(
                    Some(s.last_ok_us.unwrap_or(start)),
                    t,
                    self.s.whiskers_timeout_us,
                ) {
                    h |= health::SENSOR_0_FAILED << i;
                }
            }
        }
        h
    }

    fn emit(&mut self, tick: u64) {
        self.check_hold(tick);
        if self.usable() && self.filter.time_us() < tick {
            let u = *self.filter.held_control();
            if let Err(e) = self.filter.predict_to(tick, &u) {
                self.filter_error("output prediction", e);
            }
        }
        let est = self.filter.estimate();
        let mut h = self.health_at(tick, &est);
        if est.status == FilterStatus::Running && !plausible(&est, self.s.max_force_n) {
            self.counters.implausible_estimates += 1;
        }
        let valid = h & health::FILTER_OK != 0 && h & health::NOT_SEPARABLE == 0;
        if let Some(active) =
            self.contact
                .update(tick, &est.f_touch_w, valid && !self.s.assume_no_touch)
        {
            if active {
                tracing::info!(t_us = tick, f_touch = ?est.f_touch_w.mean.as_slice(), "contact detected");
            } else {
                tracing::info!(t_us = tick, "contact ended");
            }
            self.outputs.push(Output::Contact {
                t_us: tick,
                active,
                f_touch_w: est.f_touch_w.mean,
            });
        }
        if self.last_health != Some(h) {
            if let Some(old) = self.last_health {
                self.outputs.push(Output::Health {
                    t_us: tick,
                    old,
                    new: h,
                });
            }
            self.last_health = Some(h);
        }
        if self.contact.active() {
            h |= health::CONTACT;
        }
        if self.reset_since_output {
            h |= health::RESET;
            self.reset_since_output = false;
        }
        self.counters.estimates += 1;
        self.outputs.push(Output::Estimate(Report {
            t_us: tick,
            estimate: est,
            health: h,
            airflow_source: self.airflow_source(),
        }));
    }
}

#[cfg(test)]
mod lifecycle_tests;
#[cfg(test)]
mod lstm_tests;
#[cfg(test)]
mod tests;
