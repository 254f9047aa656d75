//! Synthetic flights as pipeline inputs, for tests and benchmarks: the estimator's
//! model-consistent generator (`estimator::synthetic`, NOT the simulator) with its control
//! inputs turned into PWM per channel (least-norm inverse of the mixer) and its whisker
//! angles into raw magnetic fields (inverse of `eq:from_b_to_theta`), so the pipeline sees
//! what the daemon sees.

use super::types::*;
use super::{Output, Pipeline, Report};
use crate::config::Config;
use crate::estimator::synthetic::{Event, Scenario, SyntheticRun, Truth};
use crate::estimator::{ControlInput, WhiskerAngles};
use crate::model::RotorModel;
use nalgebra::{Matrix4, SMatrix, Vector3, Vector4};

/// |b| of the magnet at rest [µT] (a 2e-3 A m² magnet 4.5 mm above the chip; the angles
/// depend on ratios only, except against the Earth's field).
const B0_UT: f64 = 4400.0;

/// UNIX-like start of the synthetic timeline [µs] (the daemon's timeline is UNIX time).
pub const T0_US: u64 = 1_700_000_000_000_000;

/// Inverts the mixer (least-norm rotor thrusts for a wrench) and the PWM map.
pub struct Encoder {
    rotors: RotorModel,
    a: SMatrix<f64, 4, 6>,
    pwm: Vec<(f64, f64, u8)>,
    polarity: Vec<(u8, f64)>,
    offsets: Vec<[f64; 2]>,
    /// Rotation S → B per whisker (for the Earth's field in the chip axes).
    r_bs: Vec<nalgebra::Matrix3<f64>>,
    /// The Earth's field NED [µT] the chips see (`filter.whisker_model.earth_field_ned_ut`).
    earth_w: Option<Vector3<f64>>,
    /// The rods' mass loading at the level rest value per whisker \[rad\]
    /// (`whiskers[i].mass_coeff`; the synthetic flights have no IMU, so the pipeline's
    /// [`super::MassCorrection`] takes exactly this off again).
    mass_rest: Vec<nalgebra::Vector2<f64>>,
}

impl Encoder {
    /// An encoder for the vehicle of `cfg` with whisker offsets (empty: none).
    pub fn new(cfg: &Config, offsets: &[[f64; 2]]) -> Self {
        let rotors = RotorModel::from_config(cfg).unwrap();
        assert_eq!(rotors.len(), 6);
        // Column i: the wrench of 1 N of thrust on rotor i (the mixer is linear in thrust).
        let mut a = SMatrix::<f64, 4, 6>::zeros();
        for i in 0..6 {
            let mut u = [0.0; 6];
            u[i] = rotors.throttle_for_thrust(i, 1.0);
            let w = rotors.mix(&u).unwrap().input;
            a.set_column(
                i,
                &Vector4::new(w.f_cmd, w.tau_cmd_b.x, w.tau_cmd_b.y, w.tau_cmd_b.z),
            );
        }
        Self {
            rotors,
            a,
            pwm: cfg
                .rotors
                .iter()
                .map(|r| (f64::from(r.pwm_min), f64::from(r.pwm_max), r.output_channel))
                .collect(),
            polarity: cfg
                .whiskers
                .iter()
                .map(|w| (w.id, w.magnet.sign()))
                .collect(),
            offsets: if offsets.is_empty() {
                vec![[0.0; 2]; cfg.whiskers.len()]
            } else {
                offsets.to_vec()
            },
            r_bs: cfg
                .whiskers
                .iter()
                .map(|w| {
                    *w.rotation
                        .to_rotation()
                        .unwrap()
                        .to_rotation_matrix()
                        .matrix()
                })
                .collect(),
            earth_w: cfg
                .filter
                .whisker_model
                .earth_field_ned_ut
                .map(Vector3::from),
            mass_rest: {
                let m = super::MassCorrection::new(cfg);
                (0..cfg.whiskers.len().min(crate::estimator::MAX_WHISKERS))
                    .map(|i| m.unit_deflection(i, 0) * m.lambda(i))
                    .collect()
            },
        }
    }

    /// PWM per channel that the rotor model maps back to `u`.
    pub fn motors(&self, u: &ControlInput) -> MotorPwm {
        let w = Vector4::new(u.f_cmd, u.tau_cmd_b.x, u.tau_cmd_b.y, u.tau_cmd_b.z);
        let aat: Matrix4<f64> = self.a * self.a.transpose();
        let t = self.a.transpose() * aat.try_inverse().unwrap() * w;
        let mut pwm = [f32::NAN; MAX_CHANNELS];
        for (i, &(lo, hi, ch)) in self.pwm.iter().enumerate() {
            let thr = self.rotors.throttle_for_thrust(i, t[i]);
            pwm[usize::from(ch) - 1] = (lo + thr * (hi - lo)) as f32;
        }
        MotorPwm { pwm_us: pwm }
    }

    /// Fields whose angles (`eq:from_b_to_theta`) minus the offsets are `theta`, for a level
    /// vehicle facing north ([`Self::whiskers_at`] with the identity attitude).
    pub fn whiskers(&self, angles: &WhiskerAngles) -> WhiskerCycle {
        self.whiskers_at(angles, &nalgebra::UnitQuaternion::identity())
    }

    /// Fields whose angles (`eq:from_b_to_theta`) minus the offsets and the rods' rest sag
    /// (`whiskers[i].mass_coeff` at the level rest value, which the pipeline takes off without
    /// IMU samples) are `theta`, plus the Earth's field in each chip's axes at the attitude
    /// `q_wb` when the configuration has one (`filter.whisker_model.earth_field_ned_ut`, which
    /// the pipeline subtracts again).
    pub fn whiskers_at(
        &self,
        angles: &WhiskerAngles,
        q_wb: &nalgebra::UnitQuaternion<f64>,
    ) -> WhiskerCycle {
        let mut c = WhiskerCycle::default();
        for (i, &(id, sign)) in self.polarity.iter().enumerate() {
            let Some(th) = angles.theta[i] else { continue };
            let sag = self.mass_rest.get(i).copied().unwrap_or_default();
            let (tx, ty) = (
                th.x + self.offsets[i][0] + sag.x,
                th.y + self.offsets[i][1] + sag.y,
            );
            let bz = B0_UT / (1.0 + tx.tan().powi(2) + ty.tan().powi(2)).sqrt();
            let mut b = Vector3::new(bz * ty.tan(), -bz * tx.tan(), bz) * sign;
            if let Some(e) = &self.earth_w {
                b += crate::model::earth_field_chip_ut(q_wb, &self.r_bs[i], e);
            }
            c.push(WhiskerReading {
                sensor_id: id,
                status: whisker_status::OK,
                b_ut: [b.x as f32, b.y as f32, b.z as f32],
            });
        }
        c
    }
}

/// A synthetic flight as pipeline inputs with their truth.
pub struct Flight {
    /// Inputs in time order.
    pub inputs: Vec<Input>,
    /// Truth every 10 ms.
    pub truth: Vec<Truth>,
}

/// `duration_s` of `scenario`; truth every 10 ms.
pub fn fly(cfg: &Config, scenario: Scenario, seed: u64, duration_s: f64, enc: &Encoder) -> Flight {
    let mut run = SyntheticRun::new(cfg, scenario, seed);
    let mut inputs = Vec::new();
    let mut truth = Vec::new();
    let end = (duration_s * 1e6) as u64;
    // Start the timeline at a UNIX-like epoch, as the daemon's clock does.
    let t0 = T0_US;
    while run.time_us() < end {
        let q_wb = run.truth().state.q_wb;
        if run.time_us().is_multiple_of(10_000) {
            let mut tr = run.truth();
            tr.t_us += t0;
            truth.push(tr);
        }
        for e in run.events().into_iter().flatten() {
            let t_us = e.time_us() + t0;
            let kind = match e {
                Event::Control(_, u) => InputKind::Motors(enc.motors(&u)),
                Event::Odometry(_, o) => InputKind::Odometry(o),
                Event::Whiskers(_, w) => InputKind::Whiskers(enc.whiskers_at(&w, &q_wb)),
                Event::Airflow(..) => continue,
            };
            inputs.push(Input { t_us, kind });
        }
        run.advance();
    }
    Flight { inputs, truth }
}

/// Runs the pipeline over inputs arriving `delay(i)` µs after their sample time (arrival
/// order = sorted arrival times, stable).
pub fn run_pipeline(
    cfg: &Config,
    inputs: &[Input],
    delay: impl Fn(usize) -> u64,
) -> (Vec<Output>, Pipeline) {
    let mut arrivals: Vec<(u64, Input)> = inputs
        .iter()
        .enumerate()
        .map(|(i, inp)| (inp.t_us + delay(i), *inp))
        .collect();
    arrivals.sort_by_key(|(a, _)| *a);
    let mut p = Pipeline::new(cfg, &[]).unwrap();
    let mut out = Vec::new();
    for (a, inp) in arrivals {
        p.push(a, inp);
        out.extend(p.drain_outputs());
    }
    p.flush();
    out.extend(p.drain_outputs());
    (out, p)
}

/// The estimates among outputs.
pub fn reports(out: &[Output]) -> Vec<Report> {
    out.iter()
        .filter_map(|o| match o {
            Output::Estimate(r) => Some(*r),
            _ => None,
        })
        .collect()
}

/// Latency from each whisker sample to the estimate that first uses it, on the arrival
/// timeline [µs]: every input arrives `delay_us` after its sample time; the estimate is
/// the first output tick after the sample, and its latency is the newest arrival time at
/// the moment the pipeline produced it minus the sample time (reorder window, tick spacing
/// and transport delay included; CPU time is not).
pub fn whisker_latencies(cfg: &Config, inputs: &[Input], delay_us: u64) -> Vec<u64> {
    let mut p = Pipeline::new(cfg, &[]).expect("valid configuration");
    let mut waiting: std::collections::VecDeque<u64> = std::collections::VecDeque::new();
    let mut out = Vec::new();
    for i in inputs {
        if matches!(i.kind, InputKind::Whiskers(_)) {
            waiting.push_back(i.t_us);
        }
        p.push(i.t_us + delay_us, *i);
        let now = p.watermark_us();
        for o in p.drain_outputs() {
            if let Output::Estimate(r) = o {
                while waiting.front().is_some_and(|&t| t < r.t_us) {
                    let t = waiting.pop_front().unwrap_or_default();
                    out.push(now - t);
                }
            }
        }
    }
    out
}

/// The `q`-quantile (0..=1) of `v` (sorted copy, nearest rank).
pub fn quantile(v: &[u64], q: f64) -> u64 {
    let mut s = v.to_vec();
    s.sort_unstable();
    if s.is_empty() {
        return 0;
    }
    let k = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1;
    s[k]
}
