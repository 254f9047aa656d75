//! Aerodynamic truth of the airframe: the paper's isotropic drag plus rotor (momentum) drag.
//!
//! Sign convention: `v_air` is the *relative airflow* of the paper (`eq:relative_airflow`),
//! `v_∞ = v_wind − v`, i.e. the velocity of the air seen from the vehicle; drag pushes the
//! vehicle along it.
//!
//! - Isotropic drag (`eq:drag_force`): `f_iso = (μ1 |v_∞| + μ2 |v_∞|²) v_∞ / |v_∞|`.
//! - Rotor (momentum) drag, the term the paper's model lacks (issue 7, PX4's MCOEF):
//!   the rotors tilt their inflow and shed in-plane momentum in proportion to their
//!   thrust, `f_rd_b = k_rd · T_total · (I − e3 e3ᵀ) v_∞_b` in body FRD, i.e. proportional to
//!   the total thrust and the airflow in the rotor plane. With the airflow expressed as the
//!   vehicle's air-relative velocity `v_rel = −v_∞` this is the familiar
//!   `f = −k_rd T (I − e3 e3ᵀ) v_rel`.

use nalgebra::{UnitQuaternion, Vector3};

/// Drag coefficients of the truth airframe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AeroParams {
    /// Linear isotropic coefficient μ1 [N/(m/s)].
    pub mu1: f64,
    /// Quadratic isotropic coefficient μ2 [N/(m/s)²].
    pub mu2: f64,
    /// Rotor-drag coefficient k_rd [N/(N·m/s)] = [s/m]: in-plane force per newton of total
    /// thrust per m/s of in-plane airflow.
    pub k_rotor_drag: f64,
}

/// The aerodynamic force on the airframe, split by cause (all world NED) [N].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AeroForce {
    /// Isotropic drag (`eq:drag_force`).
    pub f_iso_w: Vector3<f64>,
    /// Rotor (momentum) drag.
    pub f_rotor_w: Vector3<f64>,
}

impl AeroForce {
    /// The total aerodynamic force.
    pub fn total_w(&self) -> Vector3<f64> {
        self.f_iso_w + self.f_rotor_w
    }
}

/// Isotropic drag `eq:drag_force` for a relative airflow `v_air` (any frame, result in the
/// same frame) [N].
pub fn isotropic_drag(v_air: &Vector3<f64>, mu1: f64, mu2: f64) -> Vector3<f64> {
    let s = v_air.norm();
    // (μ1 s + μ2 s²) v/s = (μ1 + μ2 s) v: no division, smooth at s = 0.
    v_air * (mu1 + mu2 * s)
}

/// Rotor drag in body FRD for a body airflow `v_air_b` and total thrust [N].
pub fn rotor_drag_b(v_air_b: &Vector3<f64>, thrust_total: f64, k_rd: f64) -> Vector3<f64> {
    Vector3::new(v_air_b.x, v_air_b.y, 0.0) * (k_rd * thrust_total)
}

impl AeroParams {
    /// The aerodynamic force for the world airflow `v_air_w = v_wind_w − v_w`, attitude
    /// `q_bw` (body → world) and total rotor thrust.
    pub fn force(
        &self,
        v_air_w: &Vector3<f64>,
        q_bw: &UnitQuaternion<f64>,
        thrust_total: f64,
    ) -> AeroForce {
        let f_iso_w = isotropic_drag(v_air_w, self.mu1, self.mu2);
        let v_air_b = q_bw.inverse_transform_vector(v_air_w);
        let f_rotor_w =
            q_bw.transform_vector(&rotor_drag_b(&v_air_b, thrust_total, self.k_rotor_drag));
        AeroForce { f_iso_w, f_rotor_w }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isotropic_drag_magnitude_and_direction() {
        let v = Vector3::new(3.0, 0.0, 4.0); // |v| = 5
        let f = isotropic_drag(&v, 0.2, 0.07);
        let mag = 0.2 * 5.0 + 0.07 * 25.0;
        assert!((f.norm() - mag).abs() < 1e-12);
        assert!((f.normalize() - v.normalize()).norm() < 1e-12);
        assert_eq!(
            isotropic_drag(&Vector3::zeros(), 0.2, 0.07),
            Vector3::zeros()
        );
    }

    #[test]
    fn rotor_drag_is_in_plane_and_along_airflow() {
        let p = AeroParams {
            mu1: 0.0,
            mu2: 0.0,
            k_rotor_drag: 0.01,
        };
        // Level vehicle yawed 90°: body x is world east.
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let v_air_w = Vector3::new(0.0, 2.0, 1.0); // 2 m/s from the west… blowing east, 1 down
        let f = p.force(&v_air_w, &q, 12.0);
        assert!(f.f_iso_w.norm() < 1e-15);
        // In-plane part only (vertical airflow gives no rotor drag), 0.01 * 12 * 2 = 0.24 N east.
        assert!((f.f_rotor_w - Vector3::new(0.0, 0.24, 0.0)).norm() < 1e-12);
    }
}
