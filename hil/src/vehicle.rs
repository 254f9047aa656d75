//! The truth vehicle: a 6-DoF rigid-body multirotor with lagged rotors, integrated by RK4.
//!
//! Equations (world NED, body FRD, Hamilton quaternion q rotating body → world; the NED
//! form of the paper's `eq:mav_dynamic_model`, whose world frame is z-up):
//!
//! ```text
//!   ṗ_w = v_w
//!   q̇   = ½ q ⊗ (0, ω_b)
//!   m v̇_w = R(q) (−e3 Σ T_i) + m g e3 + f_aero_w + f_touch_w
//!   J ω̇_b = Σ r_i × (−e3 T_i) + e3 Σ s_i k_m,i T_i + τ_aero_b − ω_b × J ω_b
//!   τ_m ṅ_i = n_ss(u_i) − n_i,          T_i = T_max,i n_i²
//! ```
//!
//! where `f_aero_w` is the isotropic drag of `eq:drag_force` plus rotor drag and `τ_aero_b`
//! their moment about the CoM (see [`crate::aero`]): the isotropic drag is distributed
//! over the central body and the rotor units, the rotor drag acts at each hub with that
//! rotor's thrust, each with the local airflow (the wind sampled at the point, minus the
//! point's velocity `v + R (ω × r)`) at each RK4 stage; `s_i = ±1` is the reaction-torque
//! sign of the rotor's spin. The truth parameters come
//! from a truth vehicle file ([`crate::truth::TruthVehicle`]) with a scenario's `[truth]`
//! overrides applied; the estimator's config is never read, so the simulated vehicle
//! differs from what the estimator believes wherever the two files differ.

use crate::aero::{default_drag_points, AeroForce, AeroParams, FrameState};
use crate::motor;
use crate::truth::TruthVehicle;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use whiskerd::config::Spin;

/// The largest number of rotors the simulator supports (fixed-size arrays, no allocation
/// in the integration loop).
pub const MAX_ROTORS: usize = 12;

/// Per-rotor fixed-size array.
pub type RotorArray = [f64; MAX_ROTORS];

/// A scenario's `[truth]` table: how this flight's vehicle differs from its truth vehicle
/// file (a battery that sags, a heavier payload, another drag). Every field is optional;
/// the defaults are the truth vehicle's values.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TruthConfig {
    /// Real thrust = `thrust_scale` × the truth vehicle's thrust curve (e.g. 0.9: 10 % less
    /// than its nameplate). Default 1.
    #[serde(default = "one")]
    pub thrust_scale: f64,
    /// Thrust-curve shape factor f of the rotors. Default: the truth vehicle's.
    pub thrust_model_factor: Option<f64>,
    /// Yaw reaction torque = `yaw_torque_scale` × the truth vehicle's. Default 1.
    #[serde(default = "one")]
    pub yaw_torque_scale: f64,
    /// Isotropic drag μ1 [N/(m/s)]. Default: the truth vehicle's `[drag]`.
    pub mu1: Option<f64>,
    /// Isotropic drag μ2 [N/(m/s)²]. Default: the truth vehicle's `[drag]`.
    pub mu2: Option<f64>,
    /// Rotor-drag coefficient k_rd [s/m] (see [`crate::aero`]). Default: the truth
    /// vehicle's `[drag] rotor_drag_coeff`.
    pub rotor_drag: Option<f64>,
    /// Share of the isotropic drag acting on the central body [-]. Default: the truth
    /// vehicle's `[airframe]`.
    pub body_drag_share: Option<f64>,
    /// Motor time constant τ_m [s]. Default: the truth vehicle's `[airframe]`.
    pub motor_time_constant: Option<f64>,
    /// Mass [kg]. Default: the truth vehicle's.
    pub mass: Option<f64>,
    /// Inertia = `inertia_scale` × the truth vehicle's. Default 1.
    #[serde(default = "one")]
    pub inertia_scale: f64,
}

fn one() -> f64 {
    1.0
}

impl Default for TruthConfig {
    fn default() -> Self {
        Self {
            thrust_scale: 1.0,
            thrust_model_factor: None,
            yaw_torque_scale: 1.0,
            mu1: None,
            mu2: None,
            rotor_drag: None,
            body_drag_share: None,
            motor_time_constant: None,
            mass: None,
            inertia_scale: 1.0,
        }
    }
}

impl TruthConfig {
    /// Checks the values; the error names the key (`truth.…`).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let pos = |k: &str, x: f64| -> Result<(), (String, String)> {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err((
                    format!("truth.{k}"),
                    format!("must be a finite number > 0, got {x}"),
                ))
            }
        };
        let nonneg = |k: &str, x: f64| -> Result<(), (String, String)> {
            if x.is_finite() && x >= 0.0 {
                Ok(())
            } else {
                Err((
                    format!("truth.{k}"),
                    format!("must be a finite number ≥ 0, got {x}"),
                ))
            }
        };
        pos("thrust_scale", self.thrust_scale)?;
        nonneg("yaw_torque_scale", self.yaw_torque_scale)?;
        if let Some(f) = self.thrust_model_factor {
            if !(0.0..=1.0).contains(&f) {
                return Err((
                    "truth.thrust_model_factor".into(),
                    format!("must be within [0, 1], got {f}"),
                ));
            }
        }
        if let Some(x) = self.mu1 {
            nonneg("mu1", x)?;
        }
        if let Some(x) = self.mu2 {
            nonneg("mu2", x)?;
        }
        if let Some(x) = self.rotor_drag {
            nonneg("rotor_drag", x)?;
        }
        if let Some(x) = self.body_drag_share {
            if !(x.is_finite() && (0.0..=1.0).contains(&x)) {
                return Err((
                    "truth.body_drag_share".into(),
                    format!("must be within [0, 1], got {x}"),
                ));
            }
        }
        if let Some(x) = self.motor_time_constant {
            pos("motor_time_constant", x)?;
        }
        if let Some(m) = self.mass {
            pos("mass", m)?;
        }
        pos("inertia_scale", self.inertia_scale)?;
        Ok(())
    }
}

/// One truth rotor.
#[derive(Debug, Clone, PartialEq)]
pub struct RotorParams {
    /// Hub position in body FRD [m].
    pub position_b: Vector3<f64>,
    /// Reaction-torque sign about +z_B (FRD): −1 for CW seen from above, +1 for CCW.
    pub yaw_sign: f64,
    /// Yaw torque per newton of thrust k_m [m].
    pub yaw_torque_coeff: f64,
    /// Real thrust at full rotor speed [N].
    pub thrust_max: f64,
    /// Real thrust-curve shape factor f.
    pub curve_factor: f64,
    /// Motor time constant τ_m [s].
    pub time_constant: f64,
}

/// Truth parameters of the simulated vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleParams {
    /// Mass [kg].
    pub mass: f64,
    /// Inertia tensor in body FRD [kg m²].
    pub inertia: Matrix3<f64>,
    /// Its inverse.
    pub inertia_inv: Matrix3<f64>,
    /// Gravitational acceleration [m/s²] (along +z of NED).
    pub gravity: f64,
    /// The rotors, in the autopilot's output order.
    pub rotors: Vec<RotorParams>,
    /// Airframe aerodynamics.
    pub aero: AeroParams,
}

/// A parameter error: the offending key and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("key `{key}`: {message}")]
pub struct ParamError {
    /// Dotted key.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

impl VehicleParams {
    /// The simulated vehicle: the truth vehicle `cfg` with a scenario's `truth` overrides.
    pub fn from_truth(cfg: &TruthVehicle, truth: &TruthConfig) -> Result<Self, ParamError> {
        truth
            .validate()
            .map_err(|(key, message)| ParamError { key, message })?;
        if cfg.rotors.len() > MAX_ROTORS {
            return Err(ParamError {
                key: "rotors".into(),
                message: format!(
                    "the simulator supports at most {MAX_ROTORS} rotors, the config has {}",
                    cfg.rotors.len()
                ),
            });
        }
        let inertia = cfg.inertia() * truth.inertia_scale;
        let inertia_inv = inertia.try_inverse().ok_or_else(|| ParamError {
            key: "vehicle.inertia".into(),
            message: "is singular".into(),
        })?;
        let rotors: Vec<RotorParams> = cfg
            .rotors
            .iter()
            .map(|r| RotorParams {
                position_b: Vector3::from(r.position_b),
                yaw_sign: match r.spin {
                    Spin::Cw => -1.0,
                    Spin::Ccw => 1.0,
                },
                yaw_torque_coeff: r.yaw_torque_coeff * truth.yaw_torque_scale,
                thrust_max: r.thrust_max * truth.thrust_scale,
                curve_factor: truth.thrust_model_factor.unwrap_or(r.thrust_model_factor),
                time_constant: truth
                    .motor_time_constant
                    .unwrap_or(cfg.airframe.motor_time_constant),
            })
            .collect();
        let hubs: Vec<Vector3<f64>> = rotors.iter().map(|r| r.position_b).collect();
        Ok(Self {
            mass: truth.mass.unwrap_or(cfg.vehicle.mass),
            inertia,
            inertia_inv,
            gravity: cfg.vehicle.gravity,
            rotors,
            aero: AeroParams {
                mu1: truth.mu1.unwrap_or(cfg.drag.mu1),
                mu2: truth.mu2.unwrap_or(cfg.drag.mu2),
                k_rotor_drag: truth.rotor_drag.unwrap_or(cfg.drag.rotor_drag_coeff),
                drag_points: default_drag_points(
                    &hubs,
                    truth
                        .body_drag_share
                        .unwrap_or(cfg.airframe.body_drag_share),
                ),
            },
        })
    }

    /// Number of rotors.
    pub fn n_rotors(&self) -> usize {
        self.rotors.len()
    }
}

/// The integrated state of the truth vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    /// CoM position, world NED [m].
    pub p_w: Vector3<f64>,
    /// CoM velocity, world NED [m/s].
    pub v_w: Vector3<f64>,
    /// Attitude, Hamilton, body FRD → world NED.
    pub q_bw: UnitQuaternion<f64>,
    /// Angular rate in body FRD [rad/s].
    pub omega_b: Vector3<f64>,
    /// Normalized rotor speeds n = ω/ω_max [-].
    pub rotor_speed: RotorArray,
}

impl VehicleState {
    /// At rest at `p_w`, level, heading `yaw` [rad], rotors stopped.
    pub fn at_rest(p_w: Vector3<f64>, yaw: f64) -> Self {
        Self {
            p_w,
            v_w: Vector3::zeros(),
            q_bw: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            omega_b: Vector3::zeros(),
            rotor_speed: [0.0; MAX_ROTORS],
        }
    }
}

/// What the world applies to the vehicle besides its own rotors: the wind field (sampled
/// at the CoM position) and the interaction force at the CoM.
pub trait Surroundings {
    /// Wind velocity at world point `p_w` at time `t` [m/s, NED].
    fn wind_w(&self, p_w: &Vector3<f64>, t: f64) -> Vector3<f64>;
    /// Interaction force at the CoM at time `t` [N, NED].
    fn f_touch_w(&self, t: f64) -> Vector3<f64>;
}

/// Still air, no contact.
#[derive(Debug, Clone, Copy, Default)]
pub struct StillAir;

impl Surroundings for StillAir {
    fn wind_w(&self, _p_w: &Vector3<f64>, _t: f64) -> Vector3<f64> {
        Vector3::zeros()
    }
    fn f_touch_w(&self, _t: f64) -> Vector3<f64> {
        Vector3::zeros()
    }
}

/// Every force and torque at one instant (for the truth record).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// Per-rotor thrust [N].
    pub thrust: RotorArray,
    /// Total rotor thrust [N].
    pub thrust_total: f64,
    /// Wind at the CoM [m/s, NED].
    pub v_wind_w: Vector3<f64>,
    /// Relative airflow at the CoM in body FRD, `v_∞_b = Rᵀ (v_wind − v)` [m/s]
    /// (`eq:rel_airflow_in_body`).
    pub v_air_b: Vector3<f64>,
    /// Aerodynamic force [N, NED].
    pub aero: AeroForce,
    /// Interaction force [N, NED].
    pub f_touch_w: Vector3<f64>,
    /// Rotor torque (thrust moments + reaction) in body FRD [N m].
    pub tau_rotors_b: Vector3<f64>,
    /// Aerodynamic moment about the CoM in body FRD [N m] (also in `aero.tau_b`).
    pub tau_aero_b: Vector3<f64>,
    /// CoM acceleration [m/s², NED].
    pub a_w: Vector3<f64>,
    /// Angular acceleration in body FRD [rad/s²].
    pub alpha_b: Vector3<f64>,
}

#[derive(Clone, Copy)]
struct Raw {
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: Quaternion<f64>,
    w: Vector3<f64>,
    n: RotorArray,
}

impl Raw {
    fn from_state(s: &VehicleState) -> Self {
        Self {
            p: s.p_w,
            v: s.v_w,
            q: *s.q_bw.quaternion(),
            w: s.omega_b,
            n: s.rotor_speed,
        }
    }
    fn axpy(&self, h: f64, d: &Raw, nr: usize) -> Raw {
        let mut n = self.n;
        for (i, x) in n.iter_mut().enumerate().take(nr) {
            *x += h * d.n[i];
        }
        Raw {
            p: self.p + d.p * h,
            v: self.v + d.v * h,
            q: self.q + d.q * h,
            w: self.w + d.w * h,
            n,
        }
    }
}

impl VehicleParams {
    /// Evaluates forces, torques and accelerations at state `s`, time `t`, throttles `u`.
    pub fn evaluate(
        &self,
        t: f64,
        s: &VehicleState,
        u: &RotorArray,
        env: &dyn Surroundings,
    ) -> Evaluation {
        let (eval, _) = self.eval_raw(t, &Raw::from_state(s), u, env);
        eval
    }

    fn eval_raw(
        &self,
        t: f64,
        x: &Raw,
        u: &RotorArray,
        env: &dyn Surroundings,
    ) -> (Evaluation, Raw) {
        let q = UnitQuaternion::from_quaternion(x.q);
        let nr = self.n_rotors();
        let mut thrust = [0.0; MAX_ROTORS];
        let mut hubs = [Vector3::zeros(); MAX_ROTORS];
        let mut dn = [0.0; MAX_ROTORS];
        let mut thrust_total = 0.0;
        let mut tau = Vector3::zeros();
        for (i, r) in self.rotors.iter().enumerate() {
            let n = x.n[i].max(0.0);
            let ti = r.thrust_max * n * n;
            thrust[i] = ti;
            hubs[i] = r.position_b;
            thrust_total += ti;
            // r × (0, 0, −T) = (−r_y T, r_x T, 0); reaction torque about z_B.
            tau += Vector3::new(
                -r.position_b.y * ti,
                r.position_b.x * ti,
                r.yaw_sign * r.yaw_torque_coeff * ti,
            );
            dn[i] = (motor::steady_speed(u[i], r.curve_factor) - x.n[i]) / r.time_constant;
        }
        let v_wind_w = env.wind_w(&x.p, t);
        let v_air_w = v_wind_w - x.v;
        let frame = FrameState {
            p_w: x.p,
            v_w: x.v,
            q_bw: q,
            omega_b: x.w,
            rotors_b: &hubs[..nr],
            thrust: &thrust[..nr],
        };
        let aero = self.aero.force(&frame, |p| env.wind_w(p, t));
        let f_touch_w = env.f_touch_w(t);
        let f_thrust_w = q.transform_vector(&Vector3::new(0.0, 0.0, -thrust_total));
        let a_w = (f_thrust_w + aero.total_w() + f_touch_w) / self.mass
            + Vector3::new(0.0, 0.0, self.gravity);
        let jw = self.inertia * x.w;
        let alpha_b = self.inertia_inv * (tau + aero.tau_b - x.w.cross(&jw));
        let dq = x.q * Quaternion::from_parts(0.0, x.w) * 0.5;
        let eval = Evaluation {
            thrust,
            thrust_total,
            v_wind_w,
            v_air_b: q.inverse_transform_vector(&v_air_w),
            aero,
            f_touch_w,
            tau_rotors_b: tau,
            tau_aero_b: aero.tau_b,
            a_w,
            alpha_b,
        };
        let d = Raw {
            p: x.v,
            v: a_w,
            q: dq,
            w: alpha_b,
            n: dn,
        };
        (eval, d)
    }

    /// One classical RK4 step of length `dt` from time `t` with throttles `u` held.
    /// The quaternion is renormalized after the step.
    pub fn rk4_step(
        &self,
        t: f64,
        dt: f64,
        s: &VehicleState,
        u: &RotorArray,
        env: &dyn Surroundings,
    ) -> VehicleState {
        let nr = self.n_rotors();
        let x0 = Raw::from_state(s);
        let (_, k1) = self.eval_raw(t, &x0, u, env);
        let (_, k2) = self.eval_raw(t + 0.5 * dt, &x0.axpy(0.5 * dt, &k1, nr), u, env);
        let (_, k3) = self.eval_raw(t + 0.5 * dt, &x0.axpy(0.5 * dt, &k2, nr), u, env);
        let (_, k4) = self.eval_raw(t + dt, &x0.axpy(dt, &k3, nr), u, env);
        let x = x0
            .axpy(dt / 6.0, &k1, nr)
            .axpy(dt / 3.0, &k2, nr)
            .axpy(dt / 3.0, &k3, nr)
            .axpy(dt / 6.0, &k4, nr);
        let mut n = x.n;
        for v in n.iter_mut().take(nr) {
            *v = v.max(0.0);
        }
        VehicleState {
            p_w: x.p,
            v_w: x.v,
            q_bw: UnitQuaternion::from_quaternion(x.q),
            omega_b: x.w,
            rotor_speed: n,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The project's simulated hexarotor (`hil/vehicles/hexa_guarded.toml`).
    pub(crate) fn shipped_config() -> TruthVehicle {
        TruthVehicle::from_toml_str(
            include_str!("../vehicles/hexa_guarded.toml"),
            "hil/vehicles/hexa_guarded.toml",
        )
        .unwrap()
    }

    struct Push(Vector3<f64>);
    impl Surroundings for Push {
        fn wind_w(&self, _p: &Vector3<f64>, _t: f64) -> Vector3<f64> {
            Vector3::zeros()
        }
        fn f_touch_w(&self, _t: f64) -> Vector3<f64> {
            self.0
        }
    }

    /// A smooth, time- and position-varying environment for the convergence test.
    struct Breeze;
    impl Surroundings for Breeze {
        fn wind_w(&self, p: &Vector3<f64>, t: f64) -> Vector3<f64> {
            Vector3::new(
                2.0 + (0.7 * t).sin(),
                0.5 * p.x.cos(),
                0.2 * (1.3 * t).cos(),
            )
        }
        fn f_touch_w(&self, t: f64) -> Vector3<f64> {
            Vector3::new(0.3 * t.sin(), 0.0, -0.2)
        }
    }

    #[test]
    fn shipped_vehicle_params_and_overrides() {
        let cfg = shipped_config();
        let p = VehicleParams::from_truth(&cfg, &TruthConfig::default()).unwrap();
        assert_eq!(p.n_rotors(), 6);
        assert_eq!(p.mass, 1.31);
        assert_eq!(p.rotors[0].thrust_max, 5.5);
        assert_eq!(p.rotors[0].yaw_sign, -1.0); // motor 1 is CW
        assert_eq!(p.rotors[1].yaw_sign, 1.0);
        let t = TruthConfig {
            thrust_scale: 0.9,
            mu1: Some(0.3),
            ..TruthConfig::default()
        };
        let p = VehicleParams::from_truth(&cfg, &t).unwrap();
        assert!((p.rotors[3].thrust_max - 4.95).abs() < 1e-12);
        assert_eq!(p.aero.mu1, 0.3);
        assert_eq!(p.aero.mu2, 0.07);
        let bad = TruthConfig {
            motor_time_constant: Some(0.0),
            ..TruthConfig::default()
        };
        let e = VehicleParams::from_truth(&cfg, &bad).unwrap_err();
        assert_eq!(e.key, "truth.motor_time_constant");
    }

    #[test]
    fn hover_equilibrium_is_an_equilibrium() {
        // With the hover throttle of the truth curve on every rotor and rotors spun up,
        // the vehicle neither accelerates nor rotates (yaw torques of the Hexa X cancel).
        let cfg = shipped_config();
        let p = VehicleParams::from_truth(&cfg, &TruthConfig::default()).unwrap();
        let w = p.mass * p.gravity;
        let x = w / (6.0 * 5.5);
        let u_h = motor::thrust_curve_inverse(x, 0.5);
        let mut u = [0.0; MAX_ROTORS];
        let mut s = VehicleState::at_rest(Vector3::new(0.0, 0.0, -2.0), 0.3);
        u[..6].fill(u_h);
        s.rotor_speed[..6].fill(x.sqrt());
        let e = p.evaluate(0.0, &s, &u, &StillAir);
        assert!((e.thrust_total - w).abs() < 1e-9 * w);
        assert!(e.a_w.norm() < 1e-9, "{:?}", e.a_w);
        assert!(e.alpha_b.norm() < 1e-9, "{:?}", e.alpha_b);
        for _ in 0..1000 {
            s = p.rk4_step(0.0, 1e-3, &s, &u, &StillAir);
        }
        assert!(s.v_w.norm() < 1e-9 && s.omega_b.norm() < 1e-9);
    }

    /// Uniform wind.
    struct Steady(Vector3<f64>);
    impl Surroundings for Steady {
        fn wind_w(&self, _p: &Vector3<f64>, _t: f64) -> Vector3<f64> {
            self.0
        }
        fn f_touch_w(&self, _t: f64) -> Vector3<f64> {
            Vector3::zeros()
        }
    }

    #[test]
    fn aero_moment_acts_on_the_rigid_body() {
        // Hovering level at the hover rotor speed in a uniform 3 m/s wind from the south
        // (blowing north, +x_B): the force is the lumped model's, the isotropic drag has no
        // moment (centre of pressure at the CoM) and the rotor drag at the hubs, 3 cm above
        // the CoM, pitches the nose down: τ_y = −0.03 · k_rd T 3 m/s, and J ω̇ = τ.
        let cfg = shipped_config();
        let p = VehicleParams::from_truth(&cfg, &TruthConfig::default()).unwrap();
        let w = p.mass * p.gravity;
        let x = w / (6.0 * 5.5);
        let mut s = VehicleState::at_rest(Vector3::new(0.0, 0.0, -2.0), 0.0);
        s.rotor_speed[..6].fill(x.sqrt());
        let wind = Vector3::new(3.0, 0.0, 0.0);
        let e = p.evaluate(0.0, &s, &[0.0; MAX_ROTORS], &Steady(wind));
        let lumped = p.aero.lumped_force(&wind, &s.q_bw, e.thrust_total);
        assert!((e.aero.total_w() - lumped.total_w()).norm() < 1e-12);
        let tau_y = -0.03 * 0.01 * w * 3.0;
        assert!(
            (e.tau_aero_b - Vector3::new(0.0, tau_y, 0.0)).norm() < 1e-12,
            "{:?}",
            e.tau_aero_b
        );
        let alpha = p.inertia_inv * (e.tau_rotors_b + e.tau_aero_b);
        assert!((e.alpha_b - alpha).norm() < 1e-12);
        assert!(e.alpha_b.y < -0.2, "{:?}", e.alpha_b);
    }

    #[test]
    fn rotor_geometry_signs_in_frd() {
        // Motor 1 sits on the right arm (+y): more thrust there rolls left (negative
        // roll torque about x_FRD); CW rotor 1 alone yaws the vehicle negative.
        let cfg = shipped_config();
        let p = VehicleParams::from_truth(&cfg, &TruthConfig::default()).unwrap();
        let mut s = VehicleState::at_rest(Vector3::zeros(), 0.0);
        s.rotor_speed[0] = 0.5;
        let e = p.evaluate(0.0, &s, &[0.0; MAX_ROTORS], &StillAir);
        assert!(e.tau_rotors_b.x < 0.0);
        assert!(e.tau_rotors_b.y.abs() < 1e-12);
        assert!(e.tau_rotors_b.z < 0.0);
        // Motor 3 is at 330° (front right): pitches the nose up (positive about y).
        let mut s = VehicleState::at_rest(Vector3::zeros(), 0.0);
        s.rotor_speed[2] = 0.5;
        let e = p.evaluate(0.0, &s, &[0.0; MAX_ROTORS], &StillAir);
        assert!(e.tau_rotors_b.y > 0.0);
    }

    #[test]
    fn motor_lag_and_saturation() {
        // A throttle step: the rotor speed follows a first-order lag with τ_m, and the
        // steady thrust is the (truth-scaled) thrust curve; commands beyond 1 saturate.
        let cfg = shipped_config();
        let truth = TruthConfig {
            thrust_scale: 0.9,
            motor_time_constant: Some(0.05),
            ..TruthConfig::default()
        };
        let p = VehicleParams::from_truth(&cfg, &truth).unwrap();
        let mut s = VehicleState::at_rest(Vector3::zeros(), 0.0);
        let mut u = [0.0; MAX_ROTORS];
        u[0] = 0.6;
        u[1] = 1.7;
        let n_ss = motor::steady_speed(0.6, 0.5);
        let dt = 1e-3;
        for k in 0..50 {
            s = p.rk4_step(k as f64 * dt, dt, &s, &u, &StillAir);
        }
        // After one time constant: 1 − e⁻¹ of the way.
        let frac = s.rotor_speed[0] / n_ss;
        assert!((frac - (1.0 - (-1f64).exp())).abs() < 1e-6, "{frac}");
        for k in 50..2000 {
            s = p.rk4_step(k as f64 * dt, dt, &s, &u, &StillAir);
        }
        let e = p.evaluate(2.0, &s, &u, &StillAir);
        let want = 0.9 * 5.5 * motor::thrust_curve(0.6, 0.5);
        assert!(
            (e.thrust[0] - want).abs() < 1e-9,
            "{} vs {want}",
            e.thrust[0]
        );
        assert!(
            (e.thrust[1] - 0.9 * 5.5).abs() < 1e-9,
            "saturated thrust {}",
            e.thrust[1]
        );
        assert_eq!(e.thrust[2], 0.0);
    }

    #[test]
    fn free_rigid_body_conserves_momenta() {
        // No gravity, no drag, rotors stopped: linear momentum, world angular momentum
        // R J ω and rotational energy are constants of the motion.
        let mut cfg = shipped_config();
        cfg.vehicle.inertia = [
            [0.015, 0.002, -0.001],
            [0.002, 0.018, 0.0015],
            [-0.001, 0.0015, 0.027],
        ];
        let mut p = VehicleParams::from_truth(&cfg, &TruthConfig::default()).unwrap();
        p.gravity = 0.0;
        p.aero = AeroParams {
            mu1: 0.0,
            mu2: 0.0,
            k_rotor_drag: 0.0,
            drag_points: Vec::new(),
        };
        let mut s = VehicleState::at_rest(Vector3::new(1.0, 2.0, -3.0), 0.4);
        s.v_w = Vector3::new(1.5, -0.7, 0.2);
        s.omega_b = Vector3::new(1.2, -2.0, 0.9);
        let u = [0.0; MAX_ROTORS];
        let l0 = s.q_bw.transform_vector(&(p.inertia * s.omega_b));
        let e0 = 0.5 * s.omega_b.dot(&(p.inertia * s.omega_b));
        let p_lin0 = s.v_w * p.mass;
        let dt = 1e-3;
        for k in 0..5000 {
            s = p.rk4_step(k as f64 * dt, dt, &s, &u, &StillAir);
        }
        let l = s.q_bw.transform_vector(&(p.inertia * s.omega_b));
        let e = 0.5 * s.omega_b.dot(&(p.inertia * s.omega_b));
        assert!(
            (l - l0).norm() / l0.norm() < 1e-9,
            "L drift {}",
            (l - l0).norm() / l0.norm()
        );
        assert!(
            (e - e0).abs() / e0 < 1e-9,
            "E drift {}",
            (e - e0).abs() / e0
        );
        assert!((s.v_w * p.mass - p_lin0).norm() / p_lin0.norm() < 1e-12);
        let p_expected = Vector3::new(1.0, 2.0, -3.0) + Vector3::new(1.5, -0.7, 0.2) * 5.0;
        assert!((s.p_w - p_expected).norm() < 1e-9);
    }

    #[test]
    fn terminal_speed_matches_drag_law() {
        // A constant 2 N push with no gravity and rotors off: the vehicle reaches the
        // speed where μ1 v + μ2 v² = F.
        let cfg = shipped_config();
        let mut p = VehicleParams::from_truth(&cfg, &TruthConfig::default()).unwrap();
        p.gravity = 0.0;
        let f = 2.0;
        let dir = Vector3::new(0.6, 0.0, 0.8);
        let env = Push(dir * f);
        let mut s = VehicleState::at_rest(Vector3::zeros(), 0.0);
        let dt = 2e-3;
        for k in 0..15_000 {
            s = p.rk4_step(k as f64 * dt, dt, &s, &[0.0; MAX_ROTORS], &env);
        }
        let (mu1, mu2) = (p.aero.mu1, p.aero.mu2);
        let v_term = (-mu1 + (mu1 * mu1 + 4.0 * mu2 * f).sqrt()) / (2.0 * mu2);
        assert!((v_term - 4.104).abs() < 1e-3);
        assert!(
            (s.v_w.norm() - v_term).abs() < 1e-6 * v_term,
            "{} vs {v_term}",
            s.v_w.norm()
        );
        assert!((s.v_w.normalize() - dir).norm() < 1e-9);
    }

    #[test]
    fn rk4_is_fourth_order() {
        // Error against a fine reference shrinks 16× per halving of the step.
        let cfg = shipped_config();
        let p = VehicleParams::from_truth(&cfg, &TruthConfig::default()).unwrap();
        let mut u = [0.0; MAX_ROTORS];
        for (i, x) in u.iter_mut().enumerate().take(6) {
            *x = 0.55 + 0.05 * i as f64;
        }
        let mut s0 = VehicleState::at_rest(Vector3::new(0.0, 0.0, -2.0), 0.0);
        s0.v_w = Vector3::new(1.0, 0.0, 0.0);
        s0.omega_b = Vector3::new(0.3, -0.2, 0.5);
        let run = |dt: f64| {
            let n = (0.5 / dt).round() as usize;
            let mut s = s0;
            for k in 0..n {
                s = p.rk4_step(k as f64 * dt, dt, &s, &u, &Breeze);
            }
            s
        };
        let reference = run(0.5 / 3200.0);
        let err = |s: &VehicleState| {
            (s.p_w - reference.p_w).norm()
                + (s.v_w - reference.v_w).norm()
                + (s.omega_b - reference.omega_b).norm()
                + s.q_bw.angle_to(&reference.q_bw)
        };
        let e1 = err(&run(0.5 / 50.0));
        let e2 = err(&run(0.5 / 100.0));
        let e3 = err(&run(0.5 / 200.0));
        let r1 = e1 / e2;
        let r2 = e2 / e3;
        assert!((12.0..20.0).contains(&r1), "ratio {r1} ({e1}, {e2})");
        assert!((12.0..20.0).contains(&r2), "ratio {r2} ({e2}, {e3})");
    }
}
