//! Rigid-body dynamics of the multirotor, `eq:mav_dynamic_model`, in NED/FRD.
//!
//! The paper (z up): `m v̇ = R e3 f_cmd + f_drag − m g e3 + f_touch`. Mapping both the
//! world and the body frame by `T = diag(1, −1, −1)` (z up → z down) gives our form
//! `m v̇ = −R e3 f_cmd + f_drag + m g e3 + f_touch`: thrust along −z_B, gravity along +z_W.
//! The rotational equation `J ω̇ = −ω × Jω + τ_cmd` keeps its form (T is a proper rotation).

use crate::config::Config;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// Mass, inertia and gravity of the vehicle (the parameters of `eq:mav_dynamic_model`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBody {
    /// Mass m \[kg\].
    pub mass: f64,
    /// Inertia tensor J in body FRD \[kg m²\].
    pub inertia_b: Matrix3<f64>,
    /// J⁻¹ \[1/(kg m²)\].
    pub inertia_inv_b: Matrix3<f64>,
    /// Gravitational acceleration g \[m/s²\] (positive; gravity is `+g e3` in NED).
    pub gravity: f64,
}

impl RigidBody {
    /// Rigid-body parameters of a validated configuration (J is positive definite there).
    pub fn from_config(cfg: &Config) -> Self {
        let j = cfg.inertia();
        let j_inv = j.try_inverse().unwrap_or_else(Matrix3::identity);
        Self {
            mass: cfg.vehicle.mass,
            inertia_b: j,
            inertia_inv_b: j_inv,
            gravity: cfg.vehicle.gravity,
        }
    }

    /// Gravity vector in NED, `g_w = +g e3` (the paper's `−e3 g` with z up).
    #[inline]
    pub fn gravity_w(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, self.gravity)
    }

    /// Translational part of `eq:mav_dynamic_model` in NED/FRD:
    /// `v̇_w = (R_W^B (−e3 f_cmd) + f_drag_w + f_touch_w) / m + g e3`.
    ///
    /// `f_cmd` is the scalar collective thrust \[N\] (positive = upwards push along −z_B).
    #[inline]
    pub fn linear_acceleration_w(
        &self,
        q_wb: &UnitQuaternion<f64>,
        f_cmd: f64,
        f_drag_w: &Vector3<f64>,
        f_touch_w: &Vector3<f64>,
    ) -> Vector3<f64> {
        let thrust_w = q_wb.transform_vector(&Vector3::new(0.0, 0.0, -f_cmd));
        (thrust_w + f_drag_w + f_touch_w) / self.mass + self.gravity_w()
    }

    /// Rotational part of `eq:mav_dynamic_model`: `ω̇_b = J⁻¹ (τ_cmd_b − ω_b × J ω_b)`.
    #[inline]
    pub fn angular_acceleration_b(
        &self,
        omega_b: &Vector3<f64>,
        tau_cmd_b: &Vector3<f64>,
    ) -> Vector3<f64> {
        self.inertia_inv_b * (tau_cmd_b - omega_b.cross(&(self.inertia_b * omega_b)))
    }
}

/// Attitude kinematics of `eq:mav_dynamic_model`, `Ṙ_W^B = R_W^B [ω_b×]`, for a Hamilton
/// body → world quaternion: `q̇ = ½ q ⊗ (0, ω_b)`.
#[inline]
pub fn quaternion_derivative(q_wb: &Quaternion<f64>, omega_b: &Vector3<f64>) -> Quaternion<f64> {
    q_wb * Quaternion::from_parts(0.0, *omega_b) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn body() -> RigidBody {
        let cfg =
            Config::from_toml_str(include_str!("../../config/hexarotor.toml"), "h.toml").unwrap();
        RigidBody::from_config(&cfg)
    }

    /// The paper's translational equation, literally, in its z-up frames.
    fn paper_accel_z_up(
        rb: &RigidBody,
        r_wb_up: &Matrix3<f64>,
        f_cmd: f64,
        f_drag_up: &Vector3<f64>,
        f_touch_up: &Vector3<f64>,
    ) -> Vector3<f64> {
        (r_wb_up * Vector3::z() * f_cmd + f_drag_up - rb.mass * rb.gravity * Vector3::z()
            + f_touch_up)
            / rb.mass
    }

    #[test]
    fn paper_z_up_equals_ned() {
        let rb = body();
        let t = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        for (k, (roll, pitch, yaw)) in [(0.1, -0.3, 2.0), (-0.7, 0.2, -1.0), (0.0, 0.0, 0.0)]
            .into_iter()
            .enumerate()
        {
            let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
            let r_ned = *q.to_rotation_matrix().matrix();
            // Same physical rotation seen from the z-up world and z-up body frames.
            let r_up = t * r_ned * t;
            let f_cmd = 11.0 + k as f64;
            let f_drag_w = Vector3::new(0.4, -0.3, 0.2);
            let f_touch_w = Vector3::new(-4.0, 1.0, 0.5);
            let a_ned = rb.linear_acceleration_w(&q, f_cmd, &f_drag_w, &f_touch_w);
            let a_up = paper_accel_z_up(&rb, &r_up, f_cmd, &(t * f_drag_w), &(t * f_touch_w));
            assert!((t * a_up - a_ned).norm() < 1e-12, "{a_ned} vs {}", t * a_up);
        }
    }

    #[test]
    fn hover_thrust_balances_gravity() {
        let rb = body();
        let a = rb.linear_acceleration_w(
            &UnitQuaternion::identity(),
            rb.mass * rb.gravity,
            &Vector3::zeros(),
            &Vector3::zeros(),
        );
        assert!(a.norm() < 1e-12);
        // No thrust: free fall, downwards in NED.
        let a = rb.linear_acceleration_w(
            &UnitQuaternion::identity(),
            0.0,
            &Vector3::zeros(),
            &Vector3::zeros(),
        );
        assert!((a - Vector3::new(0.0, 0.0, 9.80665)).norm() < 1e-12);
        // Pitched nose-up (positive pitch in FRD), thrust tilts backwards: a.x < 0.
        let q = UnitQuaternion::from_euler_angles(0.0, 0.2, 0.0);
        let a = rb.linear_acceleration_w(&q, 15.0, &Vector3::zeros(), &Vector3::zeros());
        assert!(a.x < -1.0, "{a}");
    }

    #[test]
    fn rotational_dynamics() {
        let rb = body();
        let tau = Vector3::new(0.03, -0.015, 0.054);
        let a = rb.angular_acceleration_b(&Vector3::zeros(), &tau);
        assert!((a - Vector3::new(2.0, -1.0, 2.0)).norm() < 1e-12);
        // Torque-free spin about a principal axis stays put; about a mixed axis it precesses
        // with −J⁻¹ (ω × Jω).
        let w = Vector3::new(1.0, 0.0, 2.0);
        let a = rb.angular_acceleration_b(&w, &Vector3::zeros());
        // ω × Jω = (1,0,2) × (0.015, 0, 0.054) = (0, 0.015·2 − 0.054·1, 0) = (0, −0.024, 0)
        assert!(
            (a - Vector3::new(0.0, 0.024 / 0.015, 0.0)).norm() < 1e-9,
            "{a}"
        );
    }

    #[test]
    fn quaternion_derivative_matches_rotation_matrix_derivative() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let w = Vector3::new(0.4, -1.2, 0.7);
        let dq = quaternion_derivative(q.quaternion(), &w);
        let h = 1e-6;
        let q2 = UnitQuaternion::from_quaternion(q.quaternion() + dq * h);
        let r_dot_num = (q2.to_rotation_matrix().matrix() - q.to_rotation_matrix().matrix()) / h;
        let r_dot = q.to_rotation_matrix().matrix() * w.cross_matrix();
        assert!((r_dot_num - r_dot).norm() < 1e-5, "{r_dot_num} vs {r_dot}");
    }
}
