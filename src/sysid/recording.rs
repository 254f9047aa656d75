//! Flights for identification from recordings (`.tlog`, real or simulated alike).
//!
//! A recording goes through the daemon's own [`Frontend`] (source filter, the link's
//! decoder with its clock alignment and unit/frame conversions, whisker cycle grouping),
//! so the identification sees exactly the inputs the filter sees. The inputs are then
//! sampled on the odometry timeline at `rate_hz`:
//!
//! - pose, velocity and angular rate from the odometry sample;
//! - throttles from the newest motor outputs no older than `max_motor_age_s`, through the
//!   configured PWM range of each rotor ([`RotorModel::throttle_from_pwm`]);
//! - whisker angles θ from the nearest whisker cycle within half a sample period
//!   (`eq:from_b_to_theta` with the configured magnet polarity), zeroed by the mean θ
//!   measured on the ground with the motors off before take-off, by the pipeline's own
//!   rule ([`GroundZero`], `daemon.ground_zero_s`), so identification, replay and flight
//!   see the same θ. Without such a segment the configured offsets apply, or none, and the
//!   report says so;
//! - acceleration by differentiating the velocity ([`Flight::new`]);
//! - per whisker the rods' mass-loading regressor from the IMU's specific force at the
//!   whisker cycle ([`crate::pipeline::MassCorrection`]), zeroed by the same rule as θ (the
//!   angles themselves keep the mass loading, whatever `mass_coeff` the config holds, so that
//!   `sysid whiskers` can identify it).
//!
//! One file is one flight. Samples without fresh odometry or motor outputs are dropped and
//! counted, never silently.

use super::{Flight, Sample, SysidError, MAX_ROTORS};
use crate::config::Config;
use crate::model::RotorModel;
use crate::pipeline::frontend::Frontend;
use crate::pipeline::lstm_source::{reading_theta, EarthCorrection};
use crate::pipeline::{GroundZero, Input, InputKind, MassCorrection, WhiskerCycle};
use crate::record::Record;
use nalgebra::{Vector2, Vector3};
use std::fmt;
use std::path::{Path, PathBuf};

/// How recordings become flights.
#[derive(Debug, Clone, Copy)]
pub struct LoadOptions {
    /// Sample rate [Hz] (odometry samples are decimated to it).
    pub rate_hz: f64,
    /// Motor outputs older than this make a sample unusable [s].
    pub max_motor_age_s: f64,
    /// Zero θ by the on-ground, motors-off reading before take-off.
    pub calibrate_on_ground: bool,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            max_motor_age_s: 0.1,
            calibrate_on_ground: true,
        }
    }
}

/// Where the whisker zero came from.
#[derive(Debug, Clone, PartialEq)]
pub enum WhiskerZero {
    /// Mean θ of `cycles` on-ground cycles before take-off, per sensor (config order).
    OnGround {
        /// Cycles averaged.
        cycles: usize,
        /// The offsets subtracted [rad].
        offsets: Vec<[f64; 2]>,
    },
    /// The offsets given by the caller (e.g. the `calibrate` command's file).
    Given,
    /// No offsets (no on-ground segment and none given).
    None,
}

/// What loading a recording did.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadReport {
    /// The file.
    pub file: PathBuf,
    /// Records read.
    pub records: usize,
    /// Samples produced.
    pub samples: usize,
    /// Odometry samples dropped: no motor outputs yet or too old.
    pub dropped_no_motors: usize,
    /// Odometry samples dropped: a PWM value outside what the rotor model accepts (NaN).
    pub dropped_bad_motors: usize,
    /// Samples without a whisker cycle close enough in time (θ NaN).
    pub without_whiskers: usize,
    /// Inputs the frontend rejected (counted per reason by its decoder).
    pub rejected_inputs: u64,
    /// The whisker zero.
    pub zero: WhiskerZero,
}

impl fmt::Display for LoadReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} records -> {} samples ({} without motor outputs, {} with bad motor outputs, {} without whiskers, {} rejected inputs); whisker zero: ",
            self.file.display(),
            self.records,
            self.samples,
            self.dropped_no_motors,
            self.dropped_bad_motors,
            self.without_whiskers,
            self.rejected_inputs
        )?;
        match &self.zero {
            WhiskerZero::OnGround { cycles, .. } => {
                write!(f, "on-ground reading ({cycles} cycles)")
            }
            WhiskerZero::Given => write!(f, "given offsets"),
            WhiskerZero::None => write!(f, "NONE (no on-ground segment; θ not zeroed)"),
        }
    }
}

/// θ per configured whisker (config order) of a cycle (the Earth's field taken off as the
/// pipeline does, [`EarthCorrection`]); NaN where missing or unusable.
fn cycle_theta(cfg: &Config, earth: &EarthCorrection, cycle: &WhiskerCycle) -> Vec<Vector2<f64>> {
    cfg.whiskers
        .iter()
        .enumerate()
        .map(|(k, w)| {
            cycle
                .readings()
                .iter()
                .find(|r| r.sensor_id == w.id)
                .and_then(|r| reading_theta(&earth.reading(k, r), w.magnet, &Vector2::zeros()))
                .unwrap_or_else(|| Vector2::repeat(f64::NAN))
        })
        .collect()
}

/// A whisker cycle of a recording: time \[µs\], θ and the mass-loading regressor per whisker.
type Cycle = (u64, Vec<Vector2<f64>>, Vec<Vector2<f64>>);

/// A flight from the records of one recording.
pub fn flight_from_records(
    name: &Path,
    records: &[Record],
    cfg: &Config,
    offsets: &[[f64; 2]],
    opt: &LoadOptions,
) -> Result<(Flight, LoadReport), SysidError> {
    let rotors = RotorModel::from_config(cfg).map_err(|e| SysidError::Config {
        file: name.to_path_buf(),
        message: e.to_string(),
    })?;
    let n_rotors = cfg.rotors.len().min(MAX_ROTORS);
    let mut frontend = Frontend::new(cfg);
    let mut inputs: Vec<Input> = Vec::new();
    for r in records {
        frontend.push_frame(
            r.timestamp_us,
            u8::try_from(r.header.system_id).unwrap_or(u8::MAX),
            r.header.component_id,
            &r.message,
            &mut |_, i| inputs.push(i),
        );
    }
    frontend.flush(&mut |_, i| inputs.push(i));
    inputs.sort_by_key(|i| i.t_us);

    let mut rep = LoadReport {
        file: name.to_path_buf(),
        records: records.len(),
        samples: 0,
        dropped_no_motors: 0,
        dropped_bad_motors: 0,
        without_whiskers: 0,
        rejected_inputs: frontend.counters().rejected,
        zero: WhiskerZero::None,
    };

    // Whisker cycles in time order, for nearest-in-time lookup, with the mass-loading
    // regressor per whisker (NaN where θ is).
    let mut earth = EarthCorrection::new(cfg);
    let mut mass = MassCorrection::new(cfg);
    let units = |mass: &MassCorrection, t: u64, th: &[Vector2<f64>]| -> Vec<Vector2<f64>> {
        th.iter()
            .enumerate()
            .map(|(k, th)| {
                if th.iter().all(|x| x.is_finite()) && k < crate::estimator::MAX_WHISKERS {
                    mass.unit_deflection(k, t)
                } else {
                    Vector2::repeat(f64::NAN)
                }
            })
            .collect()
    };
    let cycles: Vec<Cycle> = inputs
        .iter()
        .filter_map(|i| match &i.kind {
            InputKind::Odometry(o) => {
                earth.on_odometry(&o.q_wb);
                None
            }
            InputKind::Imu(s) => {
                mass.on_imu(i.t_us, s);
                None
            }
            InputKind::Whiskers(c) => {
                let th = cycle_theta(cfg, &earth, c);
                let u = units(&mass, i.t_us, &th);
                Some((i.t_us, th, u))
            }
            _ => None,
        })
        .collect();
    let period_us = (1e6 / opt.rate_hz).round() as u64;
    let max_motor_age_us = (opt.max_motor_age_s * 1e6).round() as u64;

    let mut samples = Vec::new();
    let mut motors: Option<(u64, [f64; MAX_ROTORS])> = None;
    let mut motors_ok = true;
    let mut last_t: Option<u64> = None;
    let t0 = inputs.first().map_or(0, |i| i.t_us);
    for input in &inputs {
        match &input.kind {
            InputKind::Motors(m) => {
                let mut u = [0.0; MAX_ROTORS];
                motors_ok = true;
                for (i, ui) in u.iter_mut().enumerate().take(n_rotors) {
                    let k = usize::from(rotors.output_channel(i)).saturating_sub(1);
                    let p = m.pwm_us.get(k).map_or(f64::NAN, |p| f64::from(*p));
                    match rotors.throttle_from_pwm(i, p) {
                        Ok((c, _)) => *ui = c,
                        Err(_) => motors_ok = false,
                    }
                }
                motors = Some((input.t_us, u));
            }
            InputKind::Odometry(o) => {
                if last_t.is_some_and(|t| input.t_us < t + period_us - period_us / 10) {
                    continue;
                }
                let Some((_, u)) = motors.filter(|(tm, _)| input.t_us <= tm + max_motor_age_us)
                else {
                    rep.dropped_no_motors += 1;
                    continue;
                };
                if !motors_ok {
                    rep.dropped_bad_motors += 1;
                    continue;
                }
                last_t = Some(input.t_us);
                let k = cycles.partition_point(|(t, _, _)| *t < input.t_us);
                let near = [k.checked_sub(1), Some(k)]
                    .into_iter()
                    .flatten()
                    .filter_map(|j| cycles.get(j))
                    .min_by_key(|(t, _, _)| t.abs_diff(input.t_us))
                    .filter(|(t, _, _)| t.abs_diff(input.t_us) <= period_us / 2);
                let (theta, mass_unit) = match near {
                    Some((_, th, u)) => (th.clone(), u.clone()),
                    None => {
                        rep.without_whiskers += 1;
                        let nan = vec![Vector2::repeat(f64::NAN); cfg.whiskers.len()];
                        (nan.clone(), nan)
                    }
                };
                samples.push(Sample {
                    t: (input.t_us - t0) as f64 * 1e-6,
                    p_w: o.p_w,
                    v_w: o.v_w,
                    a_w: Vector3::repeat(f64::NAN),
                    q_wb: o.q_wb,
                    omega_b: o.omega_b,
                    throttle: u,
                    n_rotors,
                    theta,
                    mass_unit,
                });
            }
            _ => {}
        }
    }

    // The whisker zero: the pipeline's on-ground zero as it stood when the motors first
    // spun up after it was applied (a landing at the end would zero again).
    let mut ground = GroundZero::new(cfg, &[]);
    // The same state machine on the mass-loading regressor: its zero is the regressor's
    // mean over the cycles that zeroed θ.
    let mut ground_mass = GroundZero::new(cfg, &[]);
    let mut mass = MassCorrection::new(cfg);
    let mut zero: Option<(u32, Vec<[f64; 2]>)> = None;
    let mut zero_mass: Option<Vec<Vector2<f64>>> = None;
    let n_whiskers = cfg.whiskers.len().min(crate::estimator::MAX_WHISKERS);
    let zeroing = opt.calibrate_on_ground && ground.enabled();
    let mut earth = EarthCorrection::new(cfg);
    let scanned: &[Input] = if zeroing { &inputs } else { &[] };
    for input in scanned {
        match &input.kind {
            InputKind::Motors(m) => {
                let ch: Vec<f64> = m.pwm_us.iter().map(|p| f64::from(*p)).collect();
                let Ok(out) = rotors.mix_channels(&ch) else {
                    continue;
                };
                let cycles = ground.segment_cycles();
                ground.on_control(input.t_us, out.input.f_cmd);
                ground_mass.on_control(input.t_us, out.input.f_cmd);
                if ground.segments() > 0 && !ground.motors_off() {
                    // The motors spun up: the zero of the segment that just ended.
                    let z = (0..n_whiskers)
                        .map(|i| ground.offset(i).into())
                        .collect::<Vec<[f64; 2]>>();
                    zero = Some((cycles, z));
                    zero_mass = Some((0..n_whiskers).map(|i| ground_mass.offset(i)).collect());
                    break;
                }
            }
            InputKind::Odometry(o) => {
                ground.on_odometry(&o.v_w);
                ground_mass.on_odometry(&o.v_w);
                earth.on_odometry(&o.q_wb);
            }
            InputKind::Whiskers(c) => {
                let th = cycle_theta(cfg, &earth, c);
                let u = units(&mass, input.t_us, &th);
                let mut raw = [None; crate::estimator::MAX_WHISKERS];
                let mut raw_mass = [None; crate::estimator::MAX_WHISKERS];
                for ((r, rm), (t, u)) in raw
                    .iter_mut()
                    .zip(raw_mass.iter_mut())
                    .zip(th.iter().zip(&u))
                {
                    *r = Some(*t);
                    *rm = t.iter().all(|x| x.is_finite()).then_some(*u);
                }
                ground.on_cycle(input.t_us, &raw);
                ground_mass.on_cycle(input.t_us, &raw_mass);
            }
            InputKind::Imu(s) => mass.on_imu(input.t_us, s),
        }
    }
    // Without an on-ground zero the regressor is taken relative to the level rest value,
    // what a calibration on level ground holds.
    let zero_mass = zero_mass.unwrap_or_else(|| {
        let rest = mass.rest();
        (0..n_whiskers)
            .map(|i| {
                crate::model::mass_loading_deflection(&mass.pivot_specific_force_s(i, &rest), 1.0)
            })
            .collect()
    });
    let (subtract, zero_kind) = match zero {
        Some((cycles, z)) => (
            z.clone(),
            WhiskerZero::OnGround {
                cycles: cycles as usize,
                offsets: z,
            },
        ),
        None if offsets.len() == cfg.whiskers.len() && !offsets.is_empty() => {
            (offsets.to_vec(), WhiskerZero::Given)
        }
        None => (vec![[0.0; 2]; cfg.whiskers.len()], WhiskerZero::None),
    };
    for s in &mut samples {
        for (th, z) in s.theta.iter_mut().zip(&subtract) {
            *th -= Vector2::from(*z);
        }
        for (u, z) in s.mass_unit.iter_mut().zip(&zero_mass) {
            *u -= z;
        }
    }
    rep.zero = zero_kind;
    rep.samples = samples.len();
    let name = name.display().to_string();
    Ok((Flight::new(name, samples)?, rep))
}

/// Loads each file as one flight (`whiskerd sysid …`), with progress over the files.
pub fn load_flights(
    files: &[PathBuf],
    cfg: &Config,
    offsets: &[[f64; 2]],
    opt: &LoadOptions,
) -> Result<Vec<(Flight, LoadReport)>, SysidError> {
    let mut progress = crate::progress::Progress::new("reading", files.len() as u64, "files");
    let flights = files
        .iter()
        .map(|f| {
            progress.set_message(f.display().to_string());
            progress.inc(0);
            let records = crate::replay::read_files(std::slice::from_ref(f)).map_err(|e| {
                SysidError::Recording {
                    file: f.clone(),
                    message: e.to_string(),
                }
            })?;
            let flight = flight_from_records(f, &records, cfg, offsets, opt);
            progress.inc(1);
            flight
        })
        .collect();
    progress.finish();
    flights
}
