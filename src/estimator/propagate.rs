//! Numerical integration of the process model (`eq:mav_dynamic_model` with random-walk
//! f_touch and v_wind, drag `eq:drag_force` plus the rotor drag of
//! [`crate::model::rotor_drag_w`]) over one prediction interval.
//!
//! Beyond the paper (issue 7) the collective thrust is `s · f_cmd`, with `s` the state's
//! thrust scale (1 when the configured rotor curve is right), in the thrust term of
//! `eq:mav_dynamic_model` and in the rotor drag. The torque `τ_cmd` is not scaled: the
//! rotational dynamics stay independent of the translational states (the sigma points
//! that share the mean's attitude and rate share its rotation step), and a torque-scale
//! error is absorbed by the angular-rate process noise (ω follows odometry closely).
//!
//! Runge–Kutta 4 on (p, v, ω) with the attitude carried on the unit-quaternion manifold:
//! the step's attitude is `q_n ⊗ exp(φ)` with φ the integral of the rate by Simpson's rule
//! on the RK4 rates plus a coning correction (exact for rotation about a fixed axis), and
//! the translational stages see the attitude at their times, the midpoint one from the
//! integral of the quadratic rate fitted through the start, midpoint and end rates. The
//! 20 ms sub-step keeps the error about 1e-9 of the state over 50 ms (test below), five
//! orders of magnitude under the process noise of one step. Intervals longer than
//! [`MAX_SUBSTEP_US`] are split into equal sub-steps.

use super::attitude::exp_rotation_vector;
use super::state::State;
use crate::model::{AirframeSpread, ControlInput, DragModel, RigidBody};
use nalgebra::{UnitQuaternion, Vector3};

/// Longest integration sub-step \[µs\].
pub const MAX_SUBSTEP_US: u64 = 20_000;

/// The process model: rigid body + drag, driven by (f_cmd, τ_cmd).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessModel {
    /// Mass, inertia, gravity.
    pub body: RigidBody,
    /// Isotropic and rotor drag.
    pub drag: DragModel,
    /// Where the drag acts, with the wind's fall-off estimated
    /// (`filter.wind_falloff`; `None`: uniform wind, the paper).
    pub spread: Option<AirframeSpread>,
}

/// The rotational part of one RK4 step: it depends only on (q, ω, τ), so sigma points
/// that share the mean's attitude and rate share it too.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotationStep {
    /// Body z axis in the world at the four RK4 stages (thrust direction is −z).
    pub z_w: [Vector3<f64>; 4],
    /// Attitude at the four RK4 stages (for drag per body axis).
    pub q_w: [UnitQuaternion<f64>; 4],
    /// Attitude at the end of the step.
    pub q_end: UnitQuaternion<f64>,
    /// Angular rate at the end of the step.
    pub omega_end: Vector3<f64>,
}

/// Third column of the rotation matrix of `q` (the body z axis in the world).
#[inline]
fn body_z(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    Vector3::new(
        2.0 * (x * z + w * y),
        2.0 * (y * z - w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

impl ProcessModel {
    /// Rotational RK4 step of length `h` \[s\] from (q, ω) under torque τ.
    #[inline]
    pub fn rotation_step(
        &self,
        q0: &UnitQuaternion<f64>,
        w0: &Vector3<f64>,
        tau: &Vector3<f64>,
        h: f64,
    ) -> RotationStep {
        let w1 = *w0;
        let kw1 = self.body.angular_acceleration_b(&w1, tau);
        let w2 = w0 + kw1 * (0.5 * h);
        let kw2 = self.body.angular_acceleration_b(&w2, tau);
        let w3 = w0 + kw2 * (0.5 * h);
        let kw3 = self.body.angular_acceleration_b(&w3, tau);
        let w4 = w0 + kw3 * h;
        let kw4 = self.body.angular_acceleration_b(&w4, tau);
        let s = h * (1.0 / 6.0);
        let w_end = w0 + (kw1 + (kw2 + kw3) * 2.0 + kw4) * s;
        // Rotation vectors from q0 (to the midpoint and to the end): ∫ω dt plus the coning
        // term of the rotation-vector equation φ̇ = ω + ½ φ × ω, (τ²/12) ω_start × ω_end for
        // a linearly varying rate over an interval τ. ∫ω dt of the quadratic through the
        // rates at the start, the midpoint ((w2 + w3)/2, second order) and the end: to the
        // midpoint (h/24)(5 ω0 + 8 ω_mid − ω_end), to the end Simpson's rule.
        let w_mid = (w2 + w3) * 0.5;
        let phi_mid = (w1 * 5.0 + w_mid * 8.0 - w_end) * (h * (1.0 / 24.0))
            + w1.cross(&w_mid) * (h * h * (1.0 / 48.0));
        let phi = (w1 + (w2 + w3) * 2.0 + w4) * s + w1.cross(&w_end) * (h * h * (1.0 / 12.0));
        let q_mid = q0 * exp_rotation_vector(&phi_mid);
        let q_end = UnitQuaternion::new_normalize((q0 * exp_rotation_vector(&phi)).into_inner());
        let z_mid = body_z(&q_mid);
        RotationStep {
            z_w: [body_z(q0), z_mid, z_mid, body_z(&q_end)],
            q_w: [*q0, q_mid, q_mid, q_end],
            q_end,
            omega_end: w_end,
        }
    }

    /// Translational RK4 step of length `h` given the step's rotation.
    #[inline]
    pub fn translation_step(&self, x: &State, rot: &RotationStep, f_cmd: f64, h: f64) -> State {
        let (dp, dv) = self.translation_increments(x, rot, f_cmd, h);
        State {
            p_w: x.p_w + dp,
            q_wb: rot.q_end,
            v_w: x.v_w + dv,
            omega_b: rot.omega_end,
            f_touch_w: x.f_touch_w,
            v_wind_w: x.v_wind_w,
            thrust_scale: x.thrust_scale,
            wind_falloff: x.wind_falloff,
        }
    }

    /// The increments (Δp, Δv) of the translational RK4 step; they do not depend on p.
    #[inline]
    fn translation_increments(
        &self,
        x: &State,
        rot: &RotationStep,
        f_cmd: f64,
        h: f64,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let inv_m = 1.0 / self.body.mass;
        let g = self.body.gravity_w();
        let f_cmd = f_cmd * x.thrust_scale;
        // Everything but the drag is known at each stage.
        let base = |k: usize| (x.f_touch_w - rot.z_w[k] * f_cmd) * inv_m + g;
        let acc = |k: usize, v: &Vector3<f64>| {
            let (z, q) = (&rot.z_w[k], &rot.q_w[k]);
            let drag = match &self.spread {
                None => self.drag.total_force_w(&x.v_wind_w, v, q, z, f_cmd),
                Some(sp) => {
                    let fall = x.wind_falloff;
                    self.drag
                        .total_force_in_falloff_w(&x.v_wind_w, v, q, z, f_cmd, fall, sp)
                }
            };
            base(k) + drag * inv_m
        };
        let v0 = x.v_w;
        let kv1 = acc(0, &v0);
        let v2 = v0 + kv1 * (0.5 * h);
        let kv2 = acc(1, &v2);
        let v3 = v0 + kv2 * (0.5 * h);
        let kv3 = acc(2, &v3);
        let v4 = v0 + kv3 * h;
        let kv4 = acc(3, &v4);
        let s = h * (1.0 / 6.0);
        (
            (v0 + (v2 + v3) * 2.0 + v4) * s,
            (kv1 + (kv2 + kv3) * 2.0 + kv4) * s,
        )
    }

    /// One RK4 step of length `h` \[s\].
    #[inline]
    pub fn step(&self, x: &State, u: &ControlInput, h: f64) -> State {
        let rot = self.rotation_step(&x.q_wb, &x.omega_b, &u.tau_cmd_b, h);
        self.translation_step(x, &rot, u.f_cmd, h)
    }

    /// Propagates over `dt_us` µs with the input held constant, in
    /// `ceil(dt / MAX_SUBSTEP_US)` equal sub-steps.
    #[inline]
    pub fn propagate(&self, x: &State, u: &ControlInput, dt_us: u64) -> State {
        let n = substeps(dt_us);
        let h = dt_us as f64 * 1e-6 / n as f64;
        let mut s = *x;
        for _ in 0..n {
            s = self.step(&s, u, h);
        }
        s
    }

    /// Propagates a set of sigma points together over `dt_us`; points whose attitude and
    /// rate equal those of point 0 reuse its rotational step, and points that equal it in
    /// everything but the position reuse its position and velocity increments (both
    /// bit-identical to propagating them alone).
    pub fn propagate_set(&self, xs: &mut [State], u: &ControlInput, dt_us: u64) {
        let n = substeps(dt_us);
        let h = dt_us as f64 * 1e-6 / n as f64;
        let Some((first, rest)) = xs.split_first_mut() else {
            return;
        };
        for _ in 0..n {
            let center = *first;
            let rot0 = self.rotation_step(&center.q_wb, &center.omega_b, &u.tau_cmd_b, h);
            let (dp0, dv0) = self.translation_increments(&center, &rot0, u.f_cmd, h);
            *first = State {
                p_w: center.p_w + dp0,
                q_wb: rot0.q_end,
                v_w: center.v_w + dv0,
                omega_b: rot0.omega_end,
                ..center
            };
            for x in rest.iter_mut() {
                if x.q_wb == center.q_wb && x.omega_b == center.omega_b {
                    if x.v_w == center.v_w
                        && x.f_touch_w == center.f_touch_w
                        && x.v_wind_w == center.v_wind_w
                        && x.thrust_scale == center.thrust_scale
                        && x.wind_falloff == center.wind_falloff
                    {
                        *x = State {
                            p_w: x.p_w + dp0,
                            ..*first
                        };
                    } else {
                        *x = self.translation_step(x, &rot0, u.f_cmd, h);
                    }
                } else {
                    let rot = self.rotation_step(&x.q_wb, &x.omega_b, &u.tau_cmd_b, h);
                    *x = self.translation_step(x, &rot, u.f_cmd, h);
                }
            }
        }
    }
}

/// Number of sub-steps for an interval.
#[inline]
pub fn substeps(dt_us: u64) -> u64 {
    dt_us.div_ceil(MAX_SUBSTEP_US).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn model() -> ProcessModel {
        let cfg =
            Config::from_toml_str(include_str!("../../config/hexarotor.toml"), "h.toml").unwrap();
        ProcessModel {
            body: RigidBody::from_config(&cfg),
            drag: DragModel::from_config(&cfg),
            spread: None,
        }
    }

    fn start() -> State {
        State {
            p_w: Vector3::new(0.0, 0.0, -2.0),
            q_wb: UnitQuaternion::from_euler_angles(0.15, -0.1, 0.3),
            v_w: Vector3::new(1.5, -0.5, 0.2),
            omega_b: Vector3::new(0.8, -0.6, 1.5),
            f_touch_w: Vector3::new(3.0, 1.0, 0.0),
            v_wind_w: Vector3::new(-2.0, 1.0, 0.3),
            thrust_scale: 0.95,
            wind_falloff: 0.0,
        }
    }

    #[test]
    fn hover_is_an_equilibrium() {
        let m = model();
        let x = State::default();
        let u = ControlInput {
            f_cmd: m.body.mass * m.body.gravity,
            tau_cmd_b: Vector3::zeros(),
        };
        let y = m.propagate(&x, &u, 50_000);
        assert!(y.boxminus(&x).norm() < 1e-12);
    }

    #[test]
    fn thrust_scale_multiplies_the_collective_thrust() {
        // With s = 0.9 the hover needs f_cmd = m g / 0.9; the nominal m g sinks at
        // 0.1 g (RK4 exact for constant acceleration, no airflow at t = 0 so no drag
        // in the first instant; over 10 ms the drag of 0.01 m/s is ~1e-5 of it).
        let m = model();
        let x = State {
            thrust_scale: 0.9,
            ..State::default()
        };
        let hover = ControlInput {
            f_cmd: m.body.mass * m.body.gravity / 0.9,
            tau_cmd_b: Vector3::zeros(),
        };
        assert!(m.propagate(&x, &hover, 50_000).boxminus(&x).norm() < 1e-12);
        let nominal = ControlInput {
            f_cmd: m.body.mass * m.body.gravity,
            tau_cmd_b: Vector3::zeros(),
        };
        let y = m.propagate(&x, &nominal, 10_000);
        let a = y.v_w.z / 0.01;
        assert!((a - 0.1 * m.body.gravity).abs() < 1e-3, "{a}");
    }

    #[test]
    fn free_fall_is_exact_without_drag_and_reaches_terminal_speed_with_it() {
        let mut m = model();
        let drag = m.drag;
        m.drag = DragModel {
            mu1: 0.0,
            mu2: 0.0,
            k_rd: 0.0,
            quadratic: crate::config::QuadraticDrag::Isotropic,
        };
        let y = m.propagate(&State::default(), &ControlInput::default(), 50_000);
        // RK4 is exact for polynomial motion: p = ½ g t², v = g t.
        let t = 0.05;
        assert!((y.v_w.z - 9.80665 * t).abs() < 1e-12, "{}", y.v_w);
        assert!((y.p_w.z - 0.5 * 9.80665 * t * t).abs() < 1e-12);
        // With drag: μ1 v + μ2 v² = m g at terminal speed.
        m.drag = drag;
        let y = m.propagate(&State::default(), &ControlInput::default(), 20_000_000);
        let (a, b, c) = (drag.mu2, drag.mu1, -m.body.mass * m.body.gravity);
        let v_term = (-b + (b * b - 4.0 * a * c).sqrt()) / (2.0 * a);
        assert!((y.v_w.z - v_term).abs() < 1e-6, "{} vs {v_term}", y.v_w.z);
    }

    #[test]
    fn rk4_converges_for_steps_from_1_to_50_ms() {
        // Reference: 0.05 s in 500 steps of 0.1 ms.
        let m = model();
        let u = ControlInput {
            f_cmd: 14.0,
            tau_cmd_b: Vector3::new(0.02, -0.01, 0.005),
        };
        let x = start();
        let mut r = x;
        for _ in 0..500 {
            r = m.step(&r, &u, 1e-4);
        }
        for dt_us in [1_000u64, 10_000, 50_000] {
            let mut y = x;
            for _ in 0..50_000 / dt_us {
                y = m.propagate(&y, &u, dt_us);
            }
            let e = y.boxminus(&r);
            // Measured: 5.7e-14 (1 ms), 1.4e-10 (10 ms), 1.0e-9 (50 ms = 3 × 16.7 ms
            // sub-steps). The earlier stage attitudes exp(c h ω_stage) gave 3.3e-11, 3.3e-8
            // and 3.3e-8 (with 10 ms sub-steps).
            let tol = match dt_us {
                1_000 => 1e-12,
                10_000 => 1e-9,
                _ => 1e-8,
            };
            assert!(e.norm() < tol, "dt {dt_us} µs: error {}", e.norm());
        }
        // The 50 Hz cycle's single 20 ms step, three times, against 0.06 s in 600 steps of
        // 0.1 ms. Measured: 2.6e-9 (the earlier stage attitudes: 3.1e-7).
        let mut r60 = x;
        for _ in 0..600 {
            r60 = m.step(&r60, &u, 1e-4);
        }
        let mut y = x;
        for _ in 0..3 {
            y = m.propagate(&y, &u, 20_000);
        }
        let e = y.boxminus(&r60);
        assert!(e.norm() < 1e-8, "dt 20 ms: error {}", e.norm());
        // Attitude stays a unit quaternion.
        assert!((r.q_wb.quaternion().norm() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn set_propagation_equals_one_by_one() {
        let m = model();
        let u = ControlInput {
            f_cmd: 14.0,
            tau_cmd_b: Vector3::new(0.02, -0.01, 0.005),
        };
        let x = start();
        let mut other = x;
        other.v_wind_w.x += 1.0; // shares the rotation
        let mut third = x;
        third.omega_b.y += 0.3; // does not
        let mut fourth = x;
        fourth.p_w.y -= 0.7; // shares the rotation and the increments
        let mut fifth = x;
        fifth.thrust_scale = 1.05; // shares the rotation, not the increments
        let mut sixth = x;
        sixth.wind_falloff = 0.7; // keeps its own fall-off
        let mut set = [x, other, third, fourth, fifth, sixth];
        m.propagate_set(&mut set, &u, 30_000);
        assert_ne!(set[4].v_w, set[0].v_w);
        assert_eq!(set[5].wind_falloff, 0.7);
        for (a, b) in set.iter().zip([x, other, third, fourth, fifth, sixth]) {
            assert_eq!(*a, m.propagate(&b, &u, 30_000));
        }
    }

    #[test]
    fn constant_axis_rotation_is_exact() {
        let m = model();
        let x = State {
            omega_b: Vector3::new(0.0, 0.0, 2.0),
            ..State::default()
        };
        let u = ControlInput {
            f_cmd: m.body.mass * m.body.gravity,
            tau_cmd_b: Vector3::zeros(),
        };
        let y = m.propagate(&x, &u, 50_000);
        let expect = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1);
        assert!(y.q_wb.angle_to(&expect) < 1e-13);
    }
}
