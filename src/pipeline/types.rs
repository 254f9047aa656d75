//! Inputs and outputs of the pipeline: plain data, time in µs on the pipeline's timeline.

use crate::estimator::{Estimate, Odometry, MAX_WHISKERS};
use nalgebra::Vector3;

/// Motor output channels an input carries (ACTUATOR_OUTPUT_STATUS has 32).
pub const MAX_CHANNELS: usize = 32;

/// WHISKER_STATUS bits of a reading (the project dialect's enum, same values).
pub mod whisker_status {
    /// Valid reading, used.
    pub const OK: u8 = 1;
    /// Rejected by the outlier filter.
    pub const OUTLIER: u8 = 2;
    /// Bus transfer failed.
    pub const READ_ERROR: u8 = 4;
    /// The chip reported an error.
    pub const CHIP_ERROR: u8 = 8;
    /// The chip was reset since the previous reading.
    pub const RESET_SEEN: u8 = 16;
    /// An axis is at the end of the range.
    pub const SATURATED: u8 = 32;
    /// Data stuck.
    pub const STUCK: u8 = 64;
    /// Bits that make a reading unusable.
    pub const UNUSABLE: u8 = OUTLIER | READ_ERROR | CHIP_ERROR | SATURATED | STUCK;
}

/// AIRFLOW_HEALTH bits of an estimate (the project dialect's enum, same values).
pub mod health {
    /// Filter initialized, state finite, inputs fresh.
    pub const FILTER_OK: u32 = 1;
    /// No odometry within `daemon.odometry_timeout_s`.
    pub const ODOMETRY_STALE: u32 = 2;
    /// No motor outputs within `daemon.motors_timeout_s`.
    pub const MOTORS_STALE: u32 = 4;
    /// Wind and interaction force are not separable (no whisker fused recently).
    pub const NOT_SEPARABLE: u32 = 8;
    /// The filter was reset since the previous estimate.
    pub const RESET: u32 = 16;
    /// Contact detected.
    pub const CONTACT: u32 = 32;
    /// No IMU within `daemon.imu_timeout_s`.
    pub const IMU_STALE: u32 = 64;
    /// No whisker cycle within `daemon.whiskers_timeout_s`.
    pub const WHISKERS_STALE: u32 = 128;
    /// Sensor `i` (configuration order) failed: bit `SENSOR_0_FAILED << i`.
    pub const SENSOR_0_FAILED: u32 = 256;
    /// On the ground: the support force is not drag (wind held, not an estimate of the air).
    pub const ON_GROUND: u32 = 1 << 16;
    /// Published later than its time by more than the output delay (inputs interrupted).
    pub const LATE: u32 = 1 << 17;

    /// Human-readable names of the set bits (for STATUSTEXT and logs).
    pub fn describe(bits: u32) -> String {
        let mut out = Vec::new();
        for (b, name) in [
            (FILTER_OK, "filter ok"),
            (ODOMETRY_STALE, "odometry stale"),
            (MOTORS_STALE, "motors stale"),
            (NOT_SEPARABLE, "wind/touch not separable"),
            (IMU_STALE, "imu stale"),
            (WHISKERS_STALE, "whiskers stale"),
            (ON_GROUND, "on the ground"),
            (LATE, "late"),
        ] {
            if bits & b != 0 {
                out.push(name.to_string());
            }
        }
        for i in 0..8 {
            if bits & (SENSOR_0_FAILED << i) != 0 {
                out.push(format!("whisker {i} failed"));
            }
        }
        if out.is_empty() {
            "no flags".into()
        } else {
            out.join(", ")
        }
    }
}

/// Where the airflow information of the estimate comes from (AIRFLOW_SOURCE values).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum AirflowSource {
    /// No airflow measurement (no whiskers, or the no-touch assumption).
    None = 0,
    /// Whisker readings through the physical whisker model.
    WhiskerModel = 1,
    /// Whisker readings through the learned model.
    Lstm = 2,
}

/// An IMU sample (used for staleness; the filter is driven by the motor outputs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Specific force in FRD [m/s²].
    pub accel_b: Vector3<f64>,
    /// Angular rate in FRD [rad/s].
    pub gyro_b: Vector3<f64>,
}

/// Motor outputs as PWM pulse widths per autopilot channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorPwm {
    /// Pulse width [µs] of channel k + 1 at index k; NaN where not reported.
    pub pwm_us: [f32; MAX_CHANNELS],
}

/// One whisker reading as WHISKER_RAW carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WhiskerReading {
    /// Sensor id (`whiskers[].id`).
    pub sensor_id: u8,
    /// WHISKER_STATUS bits ([`whisker_status`]).
    pub status: u8,
    /// Field in the chip's axes [µT], as f32 exactly as recorded (θ is computed from it).
    pub b_ut: [f32; 3],
}

/// The readings of one sampling cycle (all sensors sampled together).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WhiskerCycle {
    len: usize,
    readings: [WhiskerReading; MAX_WHISKERS],
}

impl Default for WhiskerCycle {
    fn default() -> Self {
        Self {
            len: 0,
            readings: [WhiskerReading {
                sensor_id: 0,
                status: 0,
                b_ut: [f32::NAN; 3],
            }; MAX_WHISKERS],
        }
    }
}

impl WhiskerCycle {
    /// Adds a reading; false (nothing stored) when full or the sensor is already present.
    pub fn push(&mut self, r: WhiskerReading) -> bool {
        if self.len >= MAX_WHISKERS || self.contains(r.sensor_id) {
            return false;
        }
        self.readings[self.len] = r;
        self.len += 1;
        true
    }
    /// Whether a reading of `sensor_id` is present.
    pub fn contains(&self, sensor_id: u8) -> bool {
        self.readings().iter().any(|r| r.sensor_id == sensor_id)
    }
    /// The readings.
    pub fn readings(&self) -> &[WhiskerReading] {
        &self.readings[..self.len]
    }
    /// Number of readings.
    pub fn len(&self) -> usize {
        self.len
    }
    /// No reading.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// What an input carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InputKind {
    /// Pose and twist from the autopilot.
    Odometry(Odometry),
    /// IMU sample.
    Imu(ImuSample),
    /// Motor outputs.
    Motors(MotorPwm),
    /// A whisker sampling cycle.
    Whiskers(WhiskerCycle),
}

/// A timestamped input: `t_us` is the sample time on the pipeline timeline [µs].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Input {
    /// Sample time [µs].
    pub t_us: u64,
    /// Payload.
    pub kind: InputKind,
}

/// One published estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    /// Output time on the event timeline [µs] (a multiple of the output period).
    pub t_us: u64,
    /// The filter's estimate (predicted to `t_us` unless the filter is held).
    pub estimate: Estimate,
    /// AIRFLOW_HEALTH bits ([`health`]).
    pub health: u32,
    /// Airflow source.
    pub airflow_source: AirflowSource,
}

impl Report {
    /// Whether the estimate is usable (filter running and inputs fresh).
    pub fn is_ok(&self) -> bool {
        self.health & health::FILTER_OK != 0
    }
}

/// What the pipeline produces.
// Outputs are produced at 10 Hz and moved once: a box per estimate would cost more.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Output {
    /// An estimate at an output tick.
    Estimate(Report),
    /// Contact detected (`active`) or ended.
    Contact {
        /// Time [µs].
        t_us: u64,
        /// Contact now active.
        active: bool,
        /// Estimated interaction force NED [N].
        f_touch_w: Vector3<f64>,
    },
    /// Health flags changed (CONTACT and RESET bits excluded).
    Health {
        /// Time [µs].
        t_us: u64,
        /// Previous flags.
        old: u32,
        /// New flags.
        new: u32,
    },
}

impl Output {
    /// Time of the output [µs].
    pub fn t_us(&self) -> u64 {
        match self {
            Output::Estimate(r) => r.t_us,
            Output::Contact { t_us, .. } | Output::Health { t_us, .. } => *t_us,
        }
    }
}

/// Counters of the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PipelineCounters {
    /// Inputs pushed.
    pub inputs: u64,
    /// Inputs dropped: older than one already processed (arrived after the reorder window).
    pub late: u64,
    /// Inputs dropped: time implausibly far ahead of their arrival.
    pub future: u64,
    /// Inputs processed (in time order).
    pub processed: u64,
    /// Motor messages that could not be mixed (missing channel, NaN).
    pub motor_rejects: u64,
    /// Whisker readings not used (bad status, unknown sensor, no angle from the field).
    pub whisker_rejects: u64,
    /// Filter calls that failed (time, gap, numerical): each is also in the filter's counters.
    pub filter_errors: u64,
    /// Filter resets done by the pipeline (staleness, divergence).
    pub resets: u64,
    /// Estimates produced.
    pub estimates: u64,
    /// Whisker cycles where the LSTM source lacked an input and the whisker model was used.
    pub lstm_fallbacks: u64,
    /// On-ground whisker zeros applied (one per ground segment, `ground_zero`).
    pub ground_zeros: u64,
    /// Estimates with a non-finite or physically impossible value (never flagged OK).
    pub implausible_estimates: u64,
}
