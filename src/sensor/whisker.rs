//! Whisker processing: magnetic field b → deflection angles θ (`eq:from_b_to_theta`,
//! via [`crate::model::whisker::field_to_angles`]), per-sensor offset calibration,
//! the paper's outlier rejection and per-sensor health.
//!
//! # Outlier rejection (paper, "Sensor driver")
//! Each component of b is compared with a low-pass filtered version; if any differs by
//! more than the threshold T the reading is discarded, but the low-pass filter
//! `lp ← lp + α (b − lp)` is updated anyway. A genuine step of size S in one component is
//! therefore rejected for exactly k = ⌈log(S/T) / log(1/(1−α))⌉ samples (0 if S ≤ T) and
//! accepted from the (k+1)-th sample on: with the defaults α = 0.5, T = 1000 µT a step of
//! up to 1 mT is accepted at once, up to 2 mT on the 2nd sample, up to 4 mT on the 3rd,
//! up to 8 mT on the 4th ([`OutlierFilter::rejections_for_step`]). An isolated spike of
//! size S is rejected when a component exceeds T (a 2 mT spike in any direction has a
//! component ≥ 2/√3 mT > T); it pulls the filter by α·S, so the genuine readings after it
//! are rejected while α(1−α)^(j−1)·S > T: a spike up to T/α (2 mT) costs no genuine
//! reading, a 20 mT spike costs four ([`OutlierFilter::rejections_after_spike`]).
//! Rejections are
//! counted per sensor.
//!
//! # Health
//! A reading fails on a bus error, a chip ERROR bit, an unexpected chip reset, saturated
//! output, a field weaker than `min_field_ut` (no magnet), an angle that cannot be
//! computed, or stuck data (identical raw words for `stuck_window` samples while the
//! vehicle moves). Outliers are counted but are not failures. After K = `fail_after`
//! consecutive failures the sensor is marked failed; it is then retried after 1, 2, 4, …
//! sample periods (at most `retry_backoff_max_s`), re-initialized at each retry, and
//! recovers at the first good reading.

use std::path::{Path, PathBuf};

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::config::{MagnetPolarity, WhiskerConfig};
use crate::model::whisker::field_to_angles;
use crate::sensor::mlx90393::{self, Measurement};
use crate::sensor::settings::SensorsConfig;

/// The paper's outlier gate on b.
#[derive(Debug, Clone)]
pub struct OutlierFilter {
    threshold_ut: f64,
    alpha: f64,
    lowpass: Option<Vector3<f64>>,
}

impl OutlierFilter {
    /// A gate with threshold T [µT] and low-pass gain α ∈ (0, 1].
    pub fn new(threshold_ut: f64, alpha: f64) -> Self {
        OutlierFilter {
            threshold_ut,
            alpha,
            lowpass: None,
        }
    }

    /// Checks a reading: `true` if accepted. The low-pass filter is updated either way
    /// (the first reading initializes it and is accepted). Non-finite readings are
    /// rejected and do not touch the filter.
    pub fn check(&mut self, b_ut: &Vector3<f64>) -> bool {
        if !b_ut.iter().all(|x| x.is_finite()) {
            return false;
        }
        match self.lowpass.as_mut() {
            None => {
                self.lowpass = Some(*b_ut);
                true
            }
            Some(lp) => {
                let accept = (b_ut - *lp).iter().all(|d| d.abs() <= self.threshold_ut);
                *lp += (b_ut - *lp) * self.alpha;
                accept
            }
        }
    }

    /// The low-pass filtered field [µT].
    pub fn lowpass(&self) -> Option<Vector3<f64>> {
        self.lowpass
    }

    /// Number of genuine readings rejected after an isolated spike of size `spike_ut`
    /// (from a settled filter): the smallest j ≥ 0 with α(1−α)^j·S ≤ T.
    pub fn rejections_after_spike(&self, spike_ut: f64) -> u32 {
        let mut d = self.alpha * spike_ut.abs();
        let mut j = 0;
        while d > self.threshold_ut && j < 1000 {
            d *= 1.0 - self.alpha;
            j += 1;
        }
        j
    }

    /// Forgets the filter state (after a sensor recovers).
    pub fn reset(&mut self) {
        self.lowpass = None;
    }

    /// Number of samples a genuine step of size `step_ut` (in one component, from a
    /// settled filter) is rejected before it is accepted: ⌈log(S/T) / log(1/(1−α))⌉.
    pub fn rejections_for_step(&self, step_ut: f64) -> u32 {
        let s = step_ut.abs();
        if s <= self.threshold_ut {
            return 0;
        }
        if self.alpha >= 1.0 {
            return 1;
        }
        let k = (s / self.threshold_ut).ln() / (1.0 / (1.0 - self.alpha)).ln();
        // Guard against k landing a hair above an integer through rounding.
        (k - 1e-9).ceil() as u32
    }
}

/// Why a reading failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fault {
    /// Bus error (NACK, collision…).
    Bus,
    /// The chip set its ERROR bit.
    ChipError,
    /// The chip reported an unexpected reset (it is reconfigured).
    Reset,
    /// Another protocol error (length, mode, read-back).
    Protocol,
    /// Output saturated.
    Saturated,
    /// |b| below `min_field_ut`: no magnet in view.
    NoField,
    /// θ could not be computed (wrong polarity, deflection ≥ 90°).
    BadAngle,
    /// Identical raw readings over the stuck window while the vehicle moves.
    Stuck,
}

impl Fault {
    /// From a driver error.
    pub fn from_driver<E: core::fmt::Debug>(e: &mlx90393::Error<E>) -> Fault {
        use mlx90393::Error as E;
        match e {
            E::I2c(_) => Fault::Bus,
            E::Chip(_) => Fault::ChipError,
            E::UnexpectedReset(_) | E::ResetNotConfirmed(_) => Fault::Reset,
            _ => Fault::Protocol,
        }
    }
}

/// Health state of a sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorState {
    /// Read every cycle.
    Healthy,
    /// K consecutive failures: retried with back-off.
    Failed,
}

/// Counters per sensor, for telemetry.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct HealthCounters {
    /// Good readings (θ published).
    pub ok: u64,
    /// Readings rejected as outliers.
    pub outliers: u64,
    /// Bus errors.
    pub bus_errors: u64,
    /// Chip ERROR bits.
    pub chip_errors: u64,
    /// Unexpected resets seen.
    pub resets: u64,
    /// Other protocol errors.
    pub protocol_errors: u64,
    /// Saturated readings.
    pub saturated: u64,
    /// Readings with no magnet in view.
    pub no_field: u64,
    /// Readings whose angle could not be computed.
    pub bad_angle: u64,
    /// Stuck readings.
    pub stuck: u64,
    /// Transitions to failed.
    pub failures: u64,
    /// Retries of a failed sensor.
    pub retries: u64,
    /// Recoveries from failed.
    pub recoveries: u64,
}

impl HealthCounters {
    fn count(&mut self, f: Fault) {
        match f {
            Fault::Bus => self.bus_errors += 1,
            Fault::ChipError => self.chip_errors += 1,
            Fault::Reset => self.resets += 1,
            Fault::Protocol => self.protocol_errors += 1,
            Fault::Saturated => self.saturated += 1,
            Fault::NoField => self.no_field += 1,
            Fault::BadAngle => self.bad_angle += 1,
            Fault::Stuck => self.stuck += 1,
        }
    }
    /// Failed readings of any kind.
    pub fn errors(&self) -> u64 {
        self.bus_errors
            + self.chip_errors
            + self.resets
            + self.protocol_errors
            + self.saturated
            + self.no_field
            + self.bad_angle
            + self.stuck
    }
}

/// Health bookkeeping of one sensor (counted in sample cycles).
#[derive(Debug, Clone)]
pub struct Health {
    fail_after: u32,
    max_backoff: u64,
    consecutive: u32,
    state: SensorState,
    backoff: u64,
    retry_at: u64,
    /// Counters.
    pub counters: HealthCounters,
}

impl Health {
    /// K = `fail_after`, back-off capped at `max_backoff_cycles`.
    pub fn new(fail_after: u32, max_backoff_cycles: u64) -> Self {
        Health {
            fail_after: fail_after.max(1),
            max_backoff: max_backoff_cycles.max(1),
            consecutive: 0,
            state: SensorState::Healthy,
            backoff: 0,
            retry_at: 0,
            counters: HealthCounters::default(),
        }
    }
    /// Current state.
    pub fn state(&self) -> SensorState {
        self.state
    }
    /// Consecutive failures so far.
    pub fn consecutive_failures(&self) -> u32 {
        self.consecutive
    }
    /// Whether the sensor is read in `cycle` (always when healthy; at the retry cycle
    /// when failed). A failed sensor's attempt counts as a retry.
    pub fn due(&mut self, cycle: u64) -> bool {
        match self.state {
            SensorState::Healthy => true,
            SensorState::Failed => {
                if cycle >= self.retry_at {
                    self.counters.retries += 1;
                    true
                } else {
                    false
                }
            }
        }
    }
    /// Whether the sensor is failed and due for a retry in `cycle` (read-only).
    pub fn is_retry(&self, cycle: u64) -> bool {
        self.state == SensorState::Failed && cycle >= self.retry_at
    }
    /// A good reading. Returns `true` if this recovered a failed sensor.
    pub fn ok(&mut self) -> bool {
        self.consecutive = 0;
        self.counters.ok += 1;
        if self.state == SensorState::Failed {
            self.state = SensorState::Healthy;
            self.backoff = 0;
            self.counters.recoveries += 1;
            return true;
        }
        false
    }
    /// An outlier (not a failure).
    pub fn outlier(&mut self) {
        self.counters.outliers += 1;
    }
    /// A failed reading in `cycle`. Returns `true` if this marked the sensor failed.
    pub fn fault(&mut self, cycle: u64, f: Fault) -> bool {
        self.counters.count(f);
        self.consecutive = self.consecutive.saturating_add(1);
        match self.state {
            SensorState::Healthy if self.consecutive >= self.fail_after => {
                self.state = SensorState::Failed;
                self.counters.failures += 1;
                self.backoff = 1;
                self.retry_at = cycle + 1;
                true
            }
            SensorState::Healthy => false,
            SensorState::Failed => {
                self.backoff = (self.backoff * 2).min(self.max_backoff);
                self.retry_at = cycle + self.backoff;
                false
            }
        }
    }
}

/// Detects stuck data: identical raw words for `window` samples while moving.
#[derive(Debug, Clone)]
pub struct StuckDetector {
    window: u32,
    last: Option<[u16; 3]>,
    run: u32,
}

impl StuckDetector {
    /// A detector over `window` samples.
    pub fn new(window: u32) -> Self {
        StuckDetector {
            window: window.max(2),
            last: None,
            run: 0,
        }
    }
    /// Feeds one reading; `true` if the data is stuck.
    pub fn update(&mut self, raw: [u16; 3], moving: bool) -> bool {
        if !moving {
            self.run = 0;
            self.last = Some(raw);
            return false;
        }
        if self.last == Some(raw) {
            self.run += 1;
        } else {
            self.run = 1;
        }
        self.last = Some(raw);
        self.run >= self.window
    }
    /// Forgets the history.
    pub fn reset(&mut self) {
        self.last = None;
        self.run = 0;
    }
}

/// Outcome of one sensor in one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "fault")]
pub enum SampleStatus {
    /// Good reading: θ is published.
    Ok,
    /// Rejected by the outlier gate.
    Outlier,
    /// Failed reading.
    Fault(Fault),
    /// Not read this cycle (failed, waiting for its retry).
    Skipped,
}

/// One sensor's data in one cycle (everything WHISKER_RAW needs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SensorSample {
    /// Sensor id (`whiskers[].id`).
    pub id: u8,
    /// Outcome.
    pub status: SampleStatus,
    /// Health state after this cycle.
    pub state: SensorState,
    /// Chip status byte of the RM response.
    pub chip_status: Option<u8>,
    /// Raw x/y/z words.
    pub raw: Option<[u16; 3]>,
    /// Raw temperature word.
    pub raw_t: Option<u16>,
    /// Measured b in the chip's axes [µT] (polarity not applied).
    pub b_ut: Option<[f64; 3]>,
    /// Chip temperature [°C].
    pub temperature_c: Option<f64>,
    /// Calibrated deflection angles θ_x, θ_y [rad] (only when `status` is `Ok`).
    pub theta: Option<[f64; 2]>,
    /// Health counters after this cycle.
    pub counters: HealthCounters,
}

/// Per-sensor processing: polarity, offsets, outlier gate, health.
#[derive(Debug, Clone)]
pub struct WhiskerChannel {
    id: u8,
    polarity: MagnetPolarity,
    offset: Vector2<f64>,
    min_field_ut: f64,
    /// Outlier gate.
    pub filter: OutlierFilter,
    /// Health.
    pub health: Health,
    stuck: StuckDetector,
}

impl WhiskerChannel {
    /// A channel for sensor `w` with the settings `s` and calibrated offset angles.
    pub fn new(w: &WhiskerConfig, s: &SensorsConfig, offset_rad: [f64; 2]) -> Self {
        let max_backoff = (s.retry_backoff_max_s * s.rate_hz).ceil().max(1.0) as u64;
        WhiskerChannel {
            id: w.id,
            polarity: w.magnet,
            offset: Vector2::from(offset_rad),
            min_field_ut: s.min_field_ut,
            filter: OutlierFilter::new(s.outlier_threshold_ut, s.outlier_lowpass_alpha),
            health: Health::new(s.fail_after, max_backoff),
            stuck: StuckDetector::new(s.stuck_window),
        }
    }

    /// Sensor id.
    pub fn id(&self) -> u8 {
        self.id
    }

    /// The offset angles subtracted from θ [rad].
    pub fn offset(&self) -> [f64; 2] {
        self.offset.into()
    }

    /// Uncalibrated angles of a field (no offset), `eq:from_b_to_theta`.
    pub fn raw_angles(&self, b_ut: &Vector3<f64>) -> Option<Vector2<f64>> {
        field_to_angles(b_ut, self.polarity).ok()
    }

    /// A sample that was not taken (failed sensor waiting for its retry).
    pub fn skipped(&self) -> SensorSample {
        SensorSample {
            id: self.id,
            status: SampleStatus::Skipped,
            state: self.health.state(),
            chip_status: None,
            raw: None,
            raw_t: None,
            b_ut: None,
            temperature_c: None,
            theta: None,
            counters: self.health.counters.clone(),
        }
    }

    /// A failed exchange with the chip in `cycle`.
    pub fn failed(&mut self, cycle: u64, fault: Fault) -> SensorSample {
        if self.health.fault(cycle, fault) {
            tracing::warn!(sensor = self.id, ?fault, "whisker sensor marked failed");
        }
        SensorSample {
            status: SampleStatus::Fault(fault),
            ..self.skipped()
        }
    }

    /// Processes a measurement taken in `cycle`; `moving` enables stuck detection.
    pub fn process(&mut self, cycle: u64, m: &Measurement, moving: bool) -> SensorSample {
        let raw = match (m.raw[0], m.raw[1], m.raw[2]) {
            (Some(x), Some(y), Some(z)) => Some([x, y, z]),
            _ => None,
        };
        let b = m.field_ut();
        let mut out = SensorSample {
            id: self.id,
            status: SampleStatus::Ok,
            state: self.health.state(),
            chip_status: Some(m.status.0),
            raw,
            raw_t: m.raw_t,
            b_ut: b,
            temperature_c: m.temperature_c(),
            theta: None,
            counters: HealthCounters::default(),
        };
        let (Some(raw), Some(b)) = (raw, b) else {
            out.status = SampleStatus::Fault(Fault::Protocol);
            self.health.fault(cycle, Fault::Protocol);
            out.state = self.health.state();
            out.counters = self.health.counters.clone();
            return out;
        };
        let b = Vector3::from(b);
        let fault = if m.saturated() {
            Some(Fault::Saturated)
        } else if self.stuck.update(raw, moving) {
            Some(Fault::Stuck)
        } else if b.norm() < self.min_field_ut {
            Some(Fault::NoField)
        } else {
            None
        };
        let theta = match fault {
            Some(f) => Err(f),
            None => self.raw_angles(&b).ok_or(Fault::BadAngle),
        };
        match theta {
            Err(f) => {
                if self.health.fault(cycle, f) {
                    tracing::warn!(sensor = self.id, fault = ?f, "whisker sensor marked failed");
                }
                out.status = SampleStatus::Fault(f);
            }
            Ok(th) => {
                let recovering = self.health.state() == SensorState::Failed;
                if recovering {
                    // Old low-pass state is meaningless after an outage.
                    self.filter.reset();
                }
                if self.filter.check(&b) {
                    if self.health.ok() {
                        tracing::info!(sensor = self.id, "whisker sensor recovered");
                    }
                    let th = th - self.offset;
                    out.theta = Some([th.x, th.y]);
                } else {
                    self.health.outlier();
                    out.status = SampleStatus::Outlier;
                }
            }
        }
        out.state = self.health.state();
        out.counters = self.health.counters.clone();
        out
    }
}

/// Offset calibration file (TOML), written by `whiskerd calibrate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// When it was made [s since the UNIX epoch].
    pub created_unix_s: u64,
    /// Readings averaged per sensor.
    pub samples: u32,
    /// One entry per sensor.
    #[serde(rename = "sensor", default)]
    pub sensors: Vec<SensorOffset>,
}

/// Calibration of one sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorOffset {
    /// Sensor id.
    pub id: u8,
    /// Offset angles θ_x, θ_y at rest [rad], subtracted from every θ.
    pub theta_offset_rad: [f64; 2],
    /// Standard deviation of θ_x, θ_y during the calibration [rad].
    pub theta_spread_rad: [f64; 2],
    /// Mean field during the calibration [µT].
    pub b_mean_ut: [f64; 3],
}

/// Calibration errors.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file could not be read or written.
    #[error("{}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The file is not a valid calibration.
    #[error("{}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// θ varied too much: the vehicle (or the whisker) moved.
    #[error(
        "sensor {id}: θ spread ({:.4}, {:.4}) rad exceeds {max:.4} rad — the vehicle or the \
         whisker moved; calibrate on the ground, motors off, no wind",
        spread[0], spread[1]
    )]
    Moving {
        /// Sensor id.
        id: u8,
        /// Standard deviation of θ_x, θ_y.
        spread: [f64; 2],
        /// The limit.
        max: f64,
    },
    /// The sensor gave no usable readings.
    #[error("sensor {id} is dead: {reason}")]
    Dead {
        /// Sensor id.
        id: u8,
        /// Why.
        reason: String,
    },
    /// A sensor in the file is not configured, or a configured sensor is missing.
    #[error("{}: {message}", path.display())]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

impl Calibration {
    /// Reads a calibration file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, CalibrationError> {
        let path = path.as_ref();
        let text = crate::input_file::read_to_string(path, crate::input_file::MAX_TEXT_BYTES)
            .map_err(|source| CalibrationError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        let c: Calibration = toml::from_str(&text).map_err(|e| CalibrationError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        for s in &c.sensors {
            if !s
                .theta_offset_rad
                .iter()
                .all(|x| x.is_finite() && x.abs() < 1.0)
            {
                return Err(CalibrationError::Parse {
                    path: path.to_path_buf(),
                    message: format!(
                        "sensor {}: theta_offset_rad must be finite and < 1 rad",
                        s.id
                    ),
                });
            }
        }
        Ok(c)
    }

    /// Writes the file (with a header comment).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), CalibrationError> {
        let path = path.as_ref();
        let body = toml::to_string_pretty(self).map_err(|e| CalibrationError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let text = format!(
            "# whiskerd whisker offset calibration (written by `whiskerd calibrate`).\n\
             # theta_offset_rad is subtracted from eq:from_b_to_theta's angles.\n{body}"
        );
        std::fs::write(path, text).map_err(|source| CalibrationError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Offset angles for every configured sensor; a sensor in the file that is not
    /// configured is an error, a configured sensor missing from the file is an error.
    pub fn offsets_for(
        &self,
        whiskers: &[WhiskerConfig],
        path: &Path,
    ) -> Result<Vec<[f64; 2]>, CalibrationError> {
        for s in &self.sensors {
            if !whiskers.iter().any(|w| w.id == s.id) {
                return Err(CalibrationError::Mismatch {
                    path: path.to_path_buf(),
                    message: format!("sensor {} is not in the configuration", s.id),
                });
            }
        }
        whiskers
            .iter()
            .map(|w| {
                self.sensors
                    .iter()
                    .find(|s| s.id == w.id)
                    .map(|s| s.theta_offset_rad)
                    .ok_or_else(|| CalibrationError::Mismatch {
                        path: path.to_path_buf(),
                        message: format!(
                            "sensor {} has no calibration: run `whiskerd calibrate`",
                            w.id
                        ),
                    })
            })
            .collect()
    }
}

/// Collects readings at rest for one sensor (from a sampler built with zero offsets,
/// so the published θ are the uncalibrated angles of `eq:from_b_to_theta`).
#[derive(Debug, Clone)]
pub struct CalibrationAccumulator {
    id: u8,
    thetas: Vec<Vector2<f64>>,
    b_sum: Vector3<f64>,
    first_raw: Option<[u16; 3]>,
    all_identical: bool,
    failures: u32,
    reasons: Vec<String>,
}

impl CalibrationAccumulator {
    /// An empty accumulator for sensor `id`.
    pub fn new(id: u8) -> Self {
        CalibrationAccumulator {
            id,
            thetas: Vec::new(),
            b_sum: Vector3::zeros(),
            first_raw: None,
            all_identical: true,
            failures: 0,
            reasons: Vec::new(),
        }
    }

    /// Adds one cycle's sample of this sensor: good readings are averaged, anything
    /// else (fault, outlier, skipped) counts as a failed reading.
    pub fn add(&mut self, s: &SensorSample) {
        match (s.status, s.theta, s.b_ut, s.raw) {
            (SampleStatus::Ok, Some(th), Some(b), Some(raw)) => {
                match self.first_raw {
                    None => self.first_raw = Some(raw),
                    Some(r) if r != raw => self.all_identical = false,
                    Some(_) => {}
                }
                self.thetas.push(Vector2::from(th));
                self.b_sum += Vector3::from(b);
            }
            (SampleStatus::Fault(f), ..) => self.fail(format!("{f:?}")),
            (SampleStatus::Outlier, ..) => self.fail("outlier".into()),
            _ => self.fail("not read (sensor failed)".into()),
        }
    }

    /// Readings that went into the average.
    pub fn good(&self) -> usize {
        self.thetas.len()
    }

    fn fail(&mut self, reason: String) {
        self.failures += 1;
        if !self.reasons.contains(&reason) && self.reasons.len() < 3 {
            self.reasons.push(reason);
        }
    }

    /// The offsets, or why this sensor cannot be calibrated: more than 10 % failed
    /// readings, identical raw words throughout (frozen chip: a real chip always shows
    /// a few LSB of noise), or a θ spread above `max_spread_rad` (motion).
    pub fn finish(&self, max_spread_rad: f64) -> Result<SensorOffset, CalibrationError> {
        let n = self.thetas.len();
        let total = n + self.failures as usize;
        if total == 0 || self.failures as usize * 10 > total {
            return Err(CalibrationError::Dead {
                id: self.id,
                reason: format!(
                    "{} of {total} readings failed ({})",
                    self.failures,
                    self.reasons.join("; ")
                ),
            });
        }
        if n >= 2 && self.all_identical {
            return Err(CalibrationError::Dead {
                id: self.id,
                reason: format!("all {n} raw readings identical: frozen chip, no noise"),
            });
        }
        let nf = n as f64;
        let mean = self.thetas.iter().sum::<Vector2<f64>>() / nf;
        let var = self
            .thetas
            .iter()
            .map(|t| (t - mean).component_mul(&(t - mean)))
            .sum::<Vector2<f64>>()
            / (nf - 1.0).max(1.0);
        let spread = [var.x.sqrt(), var.y.sqrt()];
        if spread.iter().any(|s| *s > max_spread_rad) {
            return Err(CalibrationError::Moving {
                id: self.id,
                spread,
                max: max_spread_rad,
            });
        }
        let b = self.b_sum / nf;
        Ok(SensorOffset {
            id: self.id,
            theta_offset_rad: [mean.x, mean.y],
            theta_spread_rad: spread,
            b_mean_ut: [b.x, b.y, b.z],
        })
    }
}
