//! Training data for the LSTM from recordings (`sec:learning_based`; the paper's "LSTM
//! training": inputs resampled at 50 Hz, label the relative airflow, `−v_b` indoors).
//!
//! A recording (`.tlog`, real or simulated) is decoded by the daemon's own frontend
//! ([`Frontend`]), put in time order by the same reorder window ([`ReorderBuffer`]), and
//! the features of every whisker cycle are assembled by [`LstmInputs`] — the code the live
//! [`crate::pipeline::LstmSource`] runs, so training and inference cannot differ. The
//! whisker cycles set the sample times (50 Hz on the vehicle and in the simulator); the
//! 200 Hz IMU and the motor outputs are resampled onto them by sample-and-hold (the newest
//! value at the cycle, as live).
//!
//! Label `v_air_b` (FRD): the recording's WHISKER_SIM_TRUTH interpolated to the cycle when
//! present, otherwise `−v_b = −R_WB^T v_w` from the autopilot's odometry, velocity
//! interpolated linearly and the nearer attitude (indoor flight, no wind: the paper's
//! label).

use std::path::{Path, PathBuf};

use nalgebra::{SVector, Vector2, Vector3};

use super::INPUT_SIZE;
use crate::config::Config;
use crate::estimator::{Odometry, WhiskerAngles, MAX_WHISKERS};
use crate::lstm::features::FeatureError;
use crate::pipeline::frontend::Frontend;
use crate::pipeline::lstm_source::{reading_theta, LstmInputs};
use crate::pipeline::{Input, InputKind, ReorderBuffer};
use crate::record::Record;
use crate::replay::{truth_around, TruthCollector};

/// The nominal sample period of the network [µs] (50 Hz).
pub const SAMPLE_PERIOD_US: u64 = 20_000;

/// Errors building a dataset.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The vehicle does not fit the network.
    #[error(transparent)]
    Features(#[from] FeatureError),
    /// Reading a recording failed.
    #[error(transparent)]
    Replay(#[from] crate::replay::ReplayError),
    /// The rotor configuration cannot mix motor outputs.
    #[error(transparent)]
    Rotors(#[from] crate::model::RotorError),
    /// A flight yielded no labelled sample.
    #[error("{flight}: no labelled 50 Hz samples (whisker cycles: {cycles}, complete: {complete}; needs WHISKER_RAW, IMU, motor outputs and truth or odometry)")]
    Empty {
        /// Flight name.
        flight: String,
        /// Whisker cycles seen.
        cycles: usize,
        /// Cycles with complete inputs.
        complete: usize,
    },
}

/// Where a flight's labels came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LabelSource {
    /// WHISKER_SIM_TRUTH `v_air`.
    Truth,
    /// `−v_b` from odometry.
    Odometry,
}

impl std::fmt::Display for LabelSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LabelSource::Truth => "truth",
            LabelSource::Odometry => "odometry",
        })
    }
}

/// One flight's samples at the whisker cycles, in time order.
#[derive(Debug, Clone)]
pub struct FlightSamples {
    /// Name (the file).
    pub name: String,
    /// Sample times on the pipeline timeline [µs].
    pub t_us: Vec<u64>,
    /// Features ([`super::features::FEATURE_NAMES`] order).
    pub x: Vec<SVector<f64, INPUT_SIZE>>,
    /// Labels v_air_b [m/s], FRD.
    pub y: Vec<Vector3<f64>>,
    /// Where the labels came from.
    pub label: LabelSource,
    /// Whisker cycles seen.
    pub cycles: usize,
    /// Cycles dropped: inputs incomplete (a sensor without θ, IMU or throttles stale).
    pub incomplete: usize,
    /// Cycles dropped: outside the label's time span.
    pub unlabelled: usize,
}

impl FlightSamples {
    /// Samples.
    pub fn len(&self) -> usize {
        self.t_us.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.t_us.is_empty()
    }

    /// Index of the last sample of every window of `seq_len` consecutive samples with no
    /// gap (each spacing below 1.5 sample periods).
    pub fn windows(&self, seq_len: usize) -> Vec<usize> {
        let mut out = Vec::new();
        let mut run = 0usize;
        for i in 0..self.len() {
            let contiguous = i > 0 && self.t_us[i] - self.t_us[i - 1] < SAMPLE_PERIOD_US * 3 / 2;
            run = if contiguous { run + 1 } else { 1 };
            if run >= seq_len.max(1) {
                out.push(i);
            }
        }
        out
    }
}

/// Builds one flight's samples from its records (file order) for configuration `cfg`
/// with the calibrated whisker offsets (empty: none), re-zeroed on the ground with the
/// motors off exactly as the pipeline does (`pipeline::ground_zero`), so the LSTM is
/// trained on the θ it will see in the daemon.
pub fn build_flight(
    cfg: &Config,
    offsets: &[[f64; 2]],
    records: &[Record],
    name: &str,
) -> Result<FlightSamples, DatasetError> {
    let dc = &cfg.daemon;
    let us = |s: f64| (s * 1e6).round() as u64;
    let (imu_to, motors_to) = (us(dc.imu_timeout_s), us(dc.motors_timeout_s));
    let slots: Vec<(u8, crate::config::MagnetPolarity)> = cfg
        .whiskers
        .iter()
        .take(MAX_WHISKERS)
        .map(|w| (w.id, w.magnet))
        .collect();
    let mut ground = crate::pipeline::GroundZero::new(cfg, offsets);
    let mut earth = crate::pipeline::lstm_source::EarthCorrection::new(cfg);
    let mut mass = crate::pipeline::MassCorrection::new(cfg);
    let rotors = crate::model::RotorModel::from_config(cfg)?;
    let mut inputs = LstmInputs::new(cfg)?;
    let mut frontend = Frontend::new(cfg);
    let mut reorder = ReorderBuffer::new(dc.reorder_window_us());
    let mut truth = TruthCollector::default();
    let mut odometry: Vec<(u64, Odometry)> = Vec::new();
    let mut samples: Vec<(u64, SVector<f64, INPUT_SIZE>)> = Vec::new();
    let (mut cycles, mut incomplete) = (0usize, 0usize);
    let mut process = |i: Input| match i.kind {
        InputKind::Imu(imu) => {
            mass.on_imu(i.t_us, &imu);
            inputs.on_imu(i.t_us, &imu);
        }
        InputKind::Motors(m) => {
            let ch: Vec<f64> = m.pwm_us.iter().map(|p| f64::from(*p)).collect();
            if let Ok(out) = rotors.mix_channels(&ch) {
                ground.on_control(i.t_us, out.input.f_cmd);
            }
            inputs.on_motors(i.t_us, &ch);
        }
        InputKind::Odometry(o) => {
            ground.on_odometry(&o.v_w);
            earth.on_odometry(&o.q_wb);
            odometry.push((i.t_us, o));
        }
        InputKind::Whiskers(w) => {
            cycles += 1;
            let mut raw = [None; MAX_WHISKERS];
            for r in w.readings() {
                if let Some(k) = slots.iter().position(|s| s.0 == r.sensor_id) {
                    raw[k] = reading_theta(&earth.reading(k, r), slots[k].1, &Vector2::zeros())
                        .map(|th| mass.theta(k, i.t_us, &th));
                }
            }
            ground.on_cycle(i.t_us, &raw);
            let mut angles = WhiskerAngles::default();
            for (k, th) in raw.iter().enumerate() {
                angles.theta[k] = th.map(|th| th - ground.offset(k));
            }
            match inputs.features(i.t_us, &angles, imu_to, motors_to) {
                Some(x) => samples.push((i.t_us, x)),
                None => incomplete += 1,
            }
        }
    };
    let own = dc.component_id;
    for r in records {
        truth.push(r);
        let sys = u8::try_from(r.header.system_id).unwrap_or(u8::MAX);
        let comp = r.header.component_id;
        // As the live daemon treated the frame (`FramePipeline::role`): our own frames are
        // outputs except the sampler's WHISKER_RAW; our HEARTBEAT advances the timeline.
        use crate::dialect::MavMessage as M;
        let own_frame = comp == own;
        if own_frame && !matches!(r.message, M::WHISKER_RAW(_) | M::HEARTBEAT(_)) {
            continue;
        }
        if !own_frame || matches!(r.message, M::WHISKER_RAW(_)) {
            frontend.push_frame(r.timestamp_us, sys, comp, &r.message, &mut |a, inp| {
                // A refused input (far in the future or too late) is left out, as live.
                let _ = reorder.push(a, inp);
            });
        } else {
            frontend.expire(r.timestamp_us, &mut |a, inp| {
                let _ = reorder.push(a, inp);
            });
            reorder.advance(r.timestamp_us);
        }
        while let Some(i) = reorder.pop_ready() {
            process(i);
        }
    }
    frontend.flush(&mut |a, inp| {
        let _ = reorder.push(a, inp);
    });
    while let Some(i) = reorder.pop_any() {
        process(i);
    }
    let truth = truth.finish();
    odometry.sort_by_key(|o| o.0);
    let label = if truth.len() >= 2 {
        LabelSource::Truth
    } else {
        LabelSource::Odometry
    };
    let mut out = FlightSamples {
        name: name.to_owned(),
        t_us: Vec::with_capacity(samples.len()),
        x: Vec::with_capacity(samples.len()),
        y: Vec::with_capacity(samples.len()),
        label,
        cycles,
        incomplete,
        unlabelled: 0,
    };
    for (t, x) in samples {
        let y = match label {
            LabelSource::Truth => {
                truth_around(&truth, t).map(|(a, b, w)| a.v_air_b + (b.v_air_b - a.v_air_b) * w)
            }
            LabelSource::Odometry => odometry_label(&odometry, t),
        };
        match y {
            Some(y) if y.iter().all(|v| v.is_finite()) => {
                out.t_us.push(t);
                out.x.push(x);
                out.y.push(y);
            }
            _ => out.unlabelled += 1,
        }
    }
    if out.is_empty() {
        return Err(DatasetError::Empty {
            flight: name.to_owned(),
            cycles,
            complete: cycles - incomplete,
        });
    }
    Ok(out)
}

/// `−v_b` at `t_us` from odometry samples in time order (velocity interpolated, the
/// nearer attitude); `None` outside their span or across a gap of more than 0.2 s.
fn odometry_label(odo: &[(u64, Odometry)], t_us: u64) -> Option<Vector3<f64>> {
    let i = odo.partition_point(|o| o.0 <= t_us);
    if i == 0 || i == odo.len() {
        return None;
    }
    let ((ta, a), (tb, b)) = (&odo[i - 1], &odo[i]);
    if tb - ta > 200_000 {
        return None;
    }
    let w = if tb > ta {
        (t_us - ta) as f64 / (tb - ta) as f64
    } else {
        0.0
    };
    let v_w = a.v_w + (b.v_w - a.v_w) * w;
    let q = if w < 0.5 { a.q_wb } else { b.q_wb };
    Some(-(q.inverse() * v_w))
}

/// Reads and builds every file as its own flight.
pub fn load_flights(
    cfg: &Config,
    offsets: &[[f64; 2]],
    files: &[PathBuf],
) -> Result<Vec<FlightSamples>, DatasetError> {
    files
        .iter()
        .map(|f| {
            let records = crate::replay::read_files(std::slice::from_ref(f))?;
            build_flight(cfg, offsets, &records, &display(f))
        })
        .collect()
}

fn display(p: &Path) -> String {
    p.display().to_string()
}
