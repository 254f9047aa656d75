//! The flight controller of the simulated autopilot: position → velocity → attitude → rate
//! cascade and a mixer, producing per-rotor normalized throttles.
//!
//! It knows the vehicle's nameplate — thrust curve, mass, inertia, rotor geometry and drag
//! of its truth vehicle file ([`crate::truth::TruthVehicle`]) — never a flight's
//! deviations from it nor the estimator's config. What the flight does differently
//! (thrust-scale error, rotor drag, wind, a pull) it rejects by feedback, through integrators with anti-windup, just
//! as an autopilot does.
//!
//! Loops (NED / FRD):
//! - position P with velocity feed-forward: `v_sp = v_ref + K_p (p_ref − p)` (speed-limited);
//! - velocity PI with acceleration feed-forward and nominal-drag feed-forward:
//!   `a_sp = a_ref + K_v e_v + ∫K_vi e_v`, `F_sp = m (a_sp − g e3) − f_drag,nom(v_sp)`,
//!   tilt-limited with priority to the vertical component;
//! - attitude P on the quaternion error (yaw weighted lower) giving body-rate set-points;
//! - rate PID (derivative on measurement) with gyroscopic feed-forward: `τ = J α_sp + ω × J ω`;
//! - mixer: pseudo-inverse of the rotor allocation matrix, saturation handled with priority
//!   roll/pitch > thrust > yaw, thrust → throttle through the inverse nominal thrust curve.

use crate::motor;
use crate::truth::TruthVehicle;
use crate::vehicle::{RotorArray, MAX_ROTORS};
use nalgebra::{Matrix3, Matrix4, UnitQuaternion, Vector3, Vector4};
use serde::{Deserialize, Serialize};

/// Controller gains and limits (all optional in a scenario's `[controller]` table).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerGains {
    /// Position gain, horizontal [1/s].
    pub pos_p_xy: f64,
    /// Position gain, vertical [1/s].
    pub pos_p_z: f64,
    /// Velocity gain, horizontal [1/s].
    pub vel_p_xy: f64,
    /// Velocity gain, vertical [1/s].
    pub vel_p_z: f64,
    /// Velocity integral gain, horizontal [1/s²].
    pub vel_i_xy: f64,
    /// Velocity integral gain, vertical [1/s²].
    pub vel_i_z: f64,
    /// Velocity integrator limit per axis [m/s²].
    pub vel_i_limit: f64,
    /// Maximum horizontal speed set-point [m/s].
    pub max_speed_xy: f64,
    /// Maximum vertical speed set-point [m/s].
    pub max_speed_z: f64,
    /// Maximum tilt [deg].
    pub max_tilt_deg: f64,
    /// Attitude gain roll/pitch [1/s].
    pub att_p_rp: f64,
    /// Attitude gain yaw [1/s].
    pub att_p_yaw: f64,
    /// Maximum roll/pitch rate set-point [deg/s].
    pub max_rate_rp_deg: f64,
    /// Maximum yaw rate set-point [deg/s].
    pub max_rate_yaw_deg: f64,
    /// Rate gain roll/pitch [1/s].
    pub rate_p_rp: f64,
    /// Rate integral gain roll/pitch [1/s²].
    pub rate_i_rp: f64,
    /// Rate derivative gain roll/pitch [-].
    pub rate_d_rp: f64,
    /// Rate gain yaw [1/s].
    pub rate_p_yaw: f64,
    /// Rate integral gain yaw [1/s²].
    pub rate_i_yaw: f64,
    /// Rate integrator limit [rad/s²].
    pub rate_i_limit: f64,
    /// Feed-forward the nominal drag of the velocity set-point (config μ1, μ2).
    pub drag_feedforward: bool,
}

impl Default for ControllerGains {
    fn default() -> Self {
        Self {
            pos_p_xy: 1.8,
            pos_p_z: 1.5,
            vel_p_xy: 3.5,
            vel_p_z: 4.0,
            vel_i_xy: 1.5,
            vel_i_z: 2.0,
            vel_i_limit: 6.0,
            max_speed_xy: 8.0,
            max_speed_z: 2.5,
            max_tilt_deg: 45.0,
            att_p_rp: 8.0,
            att_p_yaw: 3.0,
            max_rate_rp_deg: 300.0,
            max_rate_yaw_deg: 120.0,
            rate_p_rp: 18.0,
            rate_i_rp: 10.0,
            rate_d_rp: 0.05,
            rate_p_yaw: 8.0,
            rate_i_yaw: 2.0,
            rate_i_limit: 20.0,
            drag_feedforward: true,
        }
    }
}

impl ControllerGains {
    /// Checks every gain is finite and non-negative, limits positive; names the key.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let all = [
            ("pos_p_xy", self.pos_p_xy, false),
            ("pos_p_z", self.pos_p_z, false),
            ("vel_p_xy", self.vel_p_xy, false),
            ("vel_p_z", self.vel_p_z, false),
            ("vel_i_xy", self.vel_i_xy, false),
            ("vel_i_z", self.vel_i_z, false),
            ("vel_i_limit", self.vel_i_limit, false),
            ("max_speed_xy", self.max_speed_xy, true),
            ("max_speed_z", self.max_speed_z, true),
            ("max_tilt_deg", self.max_tilt_deg, true),
            ("att_p_rp", self.att_p_rp, false),
            ("att_p_yaw", self.att_p_yaw, false),
            ("max_rate_rp_deg", self.max_rate_rp_deg, true),
            ("max_rate_yaw_deg", self.max_rate_yaw_deg, true),
            ("rate_p_rp", self.rate_p_rp, false),
            ("rate_i_rp", self.rate_i_rp, false),
            ("rate_d_rp", self.rate_d_rp, false),
            ("rate_p_yaw", self.rate_p_yaw, false),
            ("rate_i_yaw", self.rate_i_yaw, false),
            ("rate_i_limit", self.rate_i_limit, false),
        ];
        for (k, x, strictly) in all {
            let ok = x.is_finite() && if strictly { x > 0.0 } else { x >= 0.0 };
            if !ok {
                return Err((
                    format!("controller.{k}"),
                    format!(
                        "must be a finite number {} 0, got {x}",
                        if strictly { ">" } else { "≥" }
                    ),
                ));
            }
        }
        if self.max_tilt_deg >= 80.0 {
            return Err(("controller.max_tilt_deg".into(), "must be < 80".into()));
        }
        Ok(())
    }
}

/// A trajectory set-point (world NED).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    /// Position [m].
    pub p_w: Vector3<f64>,
    /// Velocity feed-forward [m/s].
    pub v_w: Vector3<f64>,
    /// Acceleration feed-forward [m/s²].
    pub a_w: Vector3<f64>,
    /// Heading [rad] (0 = north, positive towards east).
    pub yaw: f64,
    /// Heading-rate feed-forward [rad/s].
    pub yaw_rate: f64,
}

/// The controller's view of the vehicle state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlState {
    /// Position NED [m].
    pub p_w: Vector3<f64>,
    /// Velocity NED [m/s].
    pub v_w: Vector3<f64>,
    /// Attitude body → world.
    pub q_bw: UnitQuaternion<f64>,
    /// Body rate FRD [rad/s].
    pub omega_b: Vector3<f64>,
}

/// What the controller produced in one update (for logging and the truth record).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Per-rotor normalized throttle ∈ [0, 1].
    pub throttle: RotorArray,
    /// Commanded per-rotor thrust after saturation handling [N] (nominal model).
    pub thrust_cmd: RotorArray,
    /// Collective thrust set-point [N].
    pub thrust_sp: f64,
    /// Body torque set-point [N m].
    pub torque_sp_b: Vector3<f64>,
    /// Desired attitude.
    pub q_sp: UnitQuaternion<f64>,
    /// Body-rate set-point [rad/s].
    pub rate_sp_b: Vector3<f64>,
    /// Whether the mixer had to cut roll/pitch, thrust or yaw.
    pub saturated: bool,
}

/// The nominal allocation `[τx, τy, τz, T] = A t` and its pseudo-inverse.
#[derive(Debug, Clone)]
pub struct Mixer {
    n: usize,
    /// Pseudo-inverse rows: rotor i's thrust = P_i · [τx, τy, τz, T].
    pinv: [[f64; 4]; MAX_ROTORS],
    thrust_max: RotorArray,
    curve_factor: RotorArray,
}

/// Mixer construction failure (geometry cannot produce every axis).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the rotor geometry cannot control roll, pitch, yaw and thrust independently")]
pub struct MixerError;

impl Mixer {
    /// The mixer of a vehicle's rotors.
    pub fn from_config(cfg: &TruthVehicle) -> Result<Self, MixerError> {
        let n = cfg.rotors.len().min(MAX_ROTORS);
        // A is 4 × n; A Aᵀ is 4 × 4: P = Aᵀ (A Aᵀ)⁻¹.
        let col = |i: usize| {
            let r = &cfg.rotors[i];
            Vector4::new(
                -r.position_b[1],
                r.position_b[0],
                r.spin.yaw_sign() * r.yaw_torque_coeff,
                1.0,
            )
        };
        let mut aat = Matrix4::zeros();
        for i in 0..n {
            let c = col(i);
            aat += c * c.transpose();
        }
        let inv = aat.try_inverse().ok_or(MixerError)?;
        if !inv.iter().all(|x| x.is_finite()) || aat.determinant().abs() < 1e-12 {
            return Err(MixerError);
        }
        let mut pinv = [[0.0; 4]; MAX_ROTORS];
        let mut thrust_max = [0.0; MAX_ROTORS];
        let mut curve_factor = [0.0; MAX_ROTORS];
        for i in 0..n {
            let row = inv * col(i); // (Aᵀ(AAᵀ)⁻¹)_i = ((AAᵀ)⁻¹ a_i)ᵀ
            pinv[i] = [row[0], row[1], row[2], row[3]];
            thrust_max[i] = cfg.rotors[i].thrust_max;
            curve_factor[i] = cfg.rotors[i].thrust_model_factor;
        }
        Ok(Self {
            n,
            pinv,
            thrust_max,
            curve_factor,
        })
    }

    /// Per-rotor thrusts for a torque and collective-thrust demand, with saturation
    /// handling: roll/pitch are scaled to fit the rotor range, thrust is shifted to fit,
    /// then as much yaw as fits is added. Returns (thrusts, saturated).
    pub fn mix(&self, torque_b: &Vector3<f64>, thrust: f64) -> (RotorArray, bool) {
        let n = self.n;
        let mut rp = [0.0; MAX_ROTORS];
        let mut tc = [0.0; MAX_ROTORS];
        let mut yw = [0.0; MAX_ROTORS];
        for i in 0..n {
            let p = &self.pinv[i];
            rp[i] = p[0] * torque_b.x + p[1] * torque_b.y;
            yw[i] = p[2] * torque_b.z;
            tc[i] = p[3] * thrust;
        }
        let mut saturated = false;
        // 1. Roll/pitch must fit within the narrowest rotor range.
        let tmin = self.thrust_max[..n]
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min);
        let (lo, hi) = rp[..n]
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let range = hi - lo;
        if range > tmin {
            let k = tmin / range;
            for x in rp.iter_mut().take(n) {
                *x *= k;
            }
            saturated = true;
        }
        // 2. Shift the collective so every rotor is within [0, T_max].
        let mut base = [0.0; MAX_ROTORS];
        let (mut d_lo, mut d_hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..n {
            base[i] = tc[i] + rp[i];
            d_lo = d_lo.max(-base[i]);
            d_hi = d_hi.min(self.thrust_max[i] - base[i]);
        }
        let shift = if d_lo > d_hi {
            0.5 * (d_lo + d_hi)
        } else {
            0.0f64.clamp(d_lo, d_hi)
        };
        if shift != 0.0 {
            saturated = true;
        }
        for b in base.iter_mut().take(n) {
            *b += shift;
        }
        // 3. As much yaw as fits.
        let mut lambda: f64 = 1.0;
        for i in 0..n {
            if yw[i] > 1e-12 {
                lambda = lambda.min(((self.thrust_max[i] - base[i]) / yw[i]).max(0.0));
            } else if yw[i] < -1e-12 {
                lambda = lambda.min((base[i] / -yw[i]).max(0.0));
            }
        }
        if lambda < 1.0 {
            saturated = true;
        }
        let mut out = [0.0; MAX_ROTORS];
        for i in 0..n {
            out[i] = (base[i] + lambda * yw[i]).clamp(0.0, self.thrust_max[i]);
        }
        (out, saturated)
    }

    /// Nominal throttle for a thrust of rotor `i` (inverse config thrust curve).
    pub fn throttle_for(&self, i: usize, thrust: f64) -> f64 {
        motor::thrust_curve_inverse(thrust / self.thrust_max[i], self.curve_factor[i])
    }

    /// Total nominal maximum thrust [N].
    pub fn thrust_max_total(&self) -> f64 {
        self.thrust_max[..self.n].iter().sum()
    }
}

/// The cascaded flight controller.
#[derive(Debug, Clone)]
pub struct FlightController {
    gains: ControllerGains,
    mass: f64,
    gravity: f64,
    inertia: Matrix3<f64>,
    mu1: f64,
    mu2: f64,
    mixer: Mixer,
    n: usize,
    vel_int: Vector3<f64>,
    rate_int: Vector3<f64>,
    prev_omega: Option<Vector3<f64>>,
    omega_dot_f: Vector3<f64>,
}

impl FlightController {
    /// A controller for the nominal vehicle `cfg`.
    pub fn new(cfg: &TruthVehicle, gains: ControllerGains) -> Result<Self, MixerError> {
        Ok(Self {
            gains,
            mass: cfg.vehicle.mass,
            gravity: cfg.vehicle.gravity,
            inertia: cfg.inertia(),
            mu1: cfg.drag.mu1,
            mu2: cfg.drag.mu2,
            mixer: Mixer::from_config(cfg)?,
            n: cfg.rotors.len().min(MAX_ROTORS),
            vel_int: Vector3::zeros(),
            rate_int: Vector3::zeros(),
            prev_omega: None,
            omega_dot_f: Vector3::zeros(),
        })
    }

    /// Clears the integrators (on the ground, before take-off).
    pub fn reset(&mut self) {
        self.vel_int = Vector3::zeros();
        self.rate_int = Vector3::zeros();
        self.prev_omega = None;
        self.omega_dot_f = Vector3::zeros();
    }

    /// The velocity-loop integrator [m/s²] (what the controller learnt about steady
    /// disturbances: wind drag, a pull, a thrust-curve error).
    pub fn velocity_integrator(&self) -> Vector3<f64> {
        self.vel_int
    }

    /// The mixer.
    pub fn mixer(&self) -> &Mixer {
        &self.mixer
    }

    /// One controller update of period `dt`.
    pub fn update(&mut self, dt: f64, r: &Reference, x: &ControlState) -> ControlOutput {
        let g = &self.gains;
        // Position → velocity set-point.
        let e_p = r.p_w - x.p_w;
        let mut v_sp =
            r.v_w + Vector3::new(g.pos_p_xy * e_p.x, g.pos_p_xy * e_p.y, g.pos_p_z * e_p.z);
        let h = (v_sp.x * v_sp.x + v_sp.y * v_sp.y).sqrt();
        if h > g.max_speed_xy {
            v_sp.x *= g.max_speed_xy / h;
            v_sp.y *= g.max_speed_xy / h;
        }
        v_sp.z = v_sp.z.clamp(-g.max_speed_z, g.max_speed_z);

        // Velocity → acceleration → thrust vector.
        let e_v = v_sp - x.v_w;
        let a_pd = r.a_w + Vector3::new(g.vel_p_xy * e_v.x, g.vel_p_xy * e_v.y, g.vel_p_z * e_v.z);
        let a_sp = a_pd + self.vel_int;
        let e3 = Vector3::z();
        let mut f_sp = (a_sp - e3 * self.gravity) * self.mass;
        if g.drag_feedforward {
            // Expected drag in still air: along −v_sp (eq:drag_force with v_wind = 0).
            let s = v_sp.norm();
            f_sp += v_sp * (self.mu1 + self.mu2 * s);
        }
        // Tilt limit with vertical priority.
        let t_max = self.mixer.thrust_max_total();
        let f_up = (-f_sp.z).clamp(0.1 * self.mass * self.gravity, 0.9 * t_max);
        let tan_tilt = g.max_tilt_deg.to_radians().tan();
        let mut f_h = Vector3::new(f_sp.x, f_sp.y, 0.0);
        let f_h_max = f_up * tan_tilt;
        let mut limited = (f_up - (-f_sp.z)).abs() > 1e-9;
        if f_h.norm() > f_h_max {
            f_h *= f_h_max / f_h.norm();
            limited = true;
        }
        let f_cmd = Vector3::new(f_h.x, f_h.y, -f_up);

        // Anti-windup: integrate only while unsaturated, or when the error unwinds it.
        let ki = Vector3::new(g.vel_i_xy, g.vel_i_xy, g.vel_i_z);
        for k in 0..3 {
            let d = ki[k] * e_v[k] * dt;
            if !limited || d * self.vel_int[k] < 0.0 {
                self.vel_int[k] = (self.vel_int[k] + d).clamp(-g.vel_i_limit, g.vel_i_limit);
            }
        }

        // Desired attitude: body z along −f_cmd, heading from the reference.
        let z_b = -f_cmd.normalize();
        let x_c = Vector3::new(r.yaw.cos(), r.yaw.sin(), 0.0);
        let y_b = z_b.cross(&x_c).normalize();
        let x_b = y_b.cross(&z_b);
        let q_sp = UnitQuaternion::from_rotation_matrix(
            &nalgebra::Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_b, y_b, z_b])),
        );
        // Collective thrust: projection on the current body z (PX4 style).
        let z_now = x.q_bw.transform_vector(&e3);
        let thrust_sp = (-f_cmd.dot(&z_now)).clamp(0.0, t_max);

        // Attitude error → rate set-point.
        let mut q_err = x.q_bw.inverse() * q_sp;
        if q_err.w < 0.0 {
            q_err = UnitQuaternion::new_unchecked(-q_err.into_inner());
        }
        let ev = q_err.imag() * 2.0;
        let mut rate_sp = Vector3::new(g.att_p_rp * ev.x, g.att_p_rp * ev.y, g.att_p_yaw * ev.z);
        // Heading-rate feed-forward expressed in body.
        rate_sp += x.q_bw.inverse_transform_vector(&(e3 * r.yaw_rate));
        let rmax = g.max_rate_rp_deg.to_radians();
        let ymax = g.max_rate_yaw_deg.to_radians();
        rate_sp.x = rate_sp.x.clamp(-rmax, rmax);
        rate_sp.y = rate_sp.y.clamp(-rmax, rmax);
        rate_sp.z = rate_sp.z.clamp(-ymax, ymax);

        // Rate PID (D on measurement, low-passed) → torque.
        let e_w = rate_sp - x.omega_b;
        if let Some(prev) = self.prev_omega {
            let raw = (x.omega_b - prev) / dt;
            let a = (dt / 0.01).min(1.0);
            self.omega_dot_f += (raw - self.omega_dot_f) * a;
        }
        self.prev_omega = Some(x.omega_b);
        let kp = Vector3::new(g.rate_p_rp, g.rate_p_rp, g.rate_p_yaw);
        let kd = Vector3::new(g.rate_d_rp, g.rate_d_rp, 0.0);
        let alpha_sp = kp.component_mul(&e_w) + self.rate_int - kd.component_mul(&self.omega_dot_f);
        let jw = self.inertia * x.omega_b;
        let torque_sp = self.inertia * alpha_sp + x.omega_b.cross(&jw);

        let (thrust_cmd, mix_sat) = self.mixer.mix(&torque_sp, thrust_sp);
        let kir = Vector3::new(g.rate_i_rp, g.rate_i_rp, g.rate_i_yaw);
        for k in 0..3 {
            let d = kir[k] * e_w[k] * dt;
            if !mix_sat || d * self.rate_int[k] < 0.0 {
                self.rate_int[k] = (self.rate_int[k] + d).clamp(-g.rate_i_limit, g.rate_i_limit);
            }
        }
        let mut throttle = [0.0; MAX_ROTORS];
        for (i, u) in throttle.iter_mut().enumerate().take(self.n) {
            *u = self.mixer.throttle_for(i, thrust_cmd[i]);
        }
        ControlOutput {
            throttle,
            thrust_cmd,
            thrust_sp,
            torque_sp_b: torque_sp,
            q_sp,
            rate_sp_b: rate_sp,
            saturated: mix_sat || limited,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::tests::shipped_config;

    #[test]
    fn mixer_reproduces_feasible_demands() {
        let cfg = shipped_config();
        let m = Mixer::from_config(&cfg).unwrap();
        let tau = Vector3::new(0.2, -0.15, 0.05);
        let thrust = 13.0;
        let (t, sat) = m.mix(&tau, thrust);
        assert!(!sat);
        // Re-apply the allocation.
        let mut back = Vector4::zeros();
        for (i, r) in cfg.rotors.iter().enumerate() {
            back += Vector4::new(
                -r.position_b[1],
                r.position_b[0],
                r.spin.yaw_sign() * r.yaw_torque_coeff,
                1.0,
            ) * t[i];
        }
        assert!((back - Vector4::new(tau.x, tau.y, tau.z, thrust)).norm() < 1e-12);
    }

    #[test]
    fn mixer_sheds_yaw_first_then_keeps_roll() {
        let cfg = shipped_config();
        let m = Mixer::from_config(&cfg).unwrap();
        // Near-max thrust with a big yaw demand: yaw is reduced, thrust and roll kept.
        let (t, sat) = m.mix(&Vector3::new(0.3, 0.0, 0.5), 28.0);
        assert!(sat);
        let sum: f64 = t[..6].iter().sum();
        assert!((sum - 28.0).abs() < 1e-9, "thrust {sum}");
        let roll: f64 = cfg
            .rotors
            .iter()
            .enumerate()
            .map(|(i, r)| -r.position_b[1] * t[i])
            .sum();
        assert!((roll - 0.3).abs() < 1e-9, "roll {roll}");
        for x in &t[..6] {
            assert!((0.0..=5.5).contains(x));
        }
    }
}
