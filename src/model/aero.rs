//! Airflow and aerodynamic drag: `eq:relative_airflow`, `eq:drag_force`,
//! `eq:rel_airflow_in_body`, `eq:rel_airflow_whisker_in_whisker_frame`, and, beyond the
//! paper (issue 7), the rotor (momentum) drag of [`rotor_drag_w`].

use crate::config::Config;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Relative airflow at the centre of mass in the world frame, `eq:relative_airflow`:
/// `v_inf_w = v_wind_w − v_w`.
#[inline]
pub fn relative_airflow_w(v_wind_w: &Vector3<f64>, v_w: &Vector3<f64>) -> Vector3<f64> {
    v_wind_w - v_w
}

/// Relative airflow at the centre of mass in body FRD, `eq:rel_airflow_in_body`:
/// `v_inf_b = R_W^Bᵀ (v_wind_w − v_w)`, with `q_wb` rotating body → world.
#[inline]
pub fn relative_airflow_b(
    q_wb: &UnitQuaternion<f64>,
    v_wind_w: &Vector3<f64>,
    v_w: &Vector3<f64>,
) -> Vector3<f64> {
    q_wb.inverse_transform_vector(&relative_airflow_w(v_wind_w, v_w))
}

/// Isotropic drag force, `eq:drag_force`:
/// `f_drag = (μ1 |v_inf| + μ2 |v_inf|²) v_inf / |v_inf|`, along the relative airflow.
///
/// Written as `(μ1 + μ2 |v_inf|) v_inf`, which is the same for `v_inf ≠ 0`, needs no
/// division and is continuous (and continuously differentiable) at `v_inf = 0`, where it
/// is zero. Any frame: the result is in the frame of `v_inf`.
#[inline]
pub fn drag_force_w(v_inf: &Vector3<f64>, mu1: f64, mu2: f64) -> Vector3<f64> {
    v_inf * (mu1 + mu2 * v_inf.norm())
}

/// Rotor (momentum) drag in the frame of its inputs (issue 7; PX4's MCOEF), the term that
/// `eq:drag_force` lacks: a rotor moving through the air edgewise sheds in-plane momentum
/// in proportion to its thrust, so
///
/// `f_rd = k_rd · T · (I − z zᵀ) v_inf`
///
/// with `v_inf = v_wind − v` the relative airflow of `eq:relative_airflow`, `z` the unit
/// rotor axis (body z axis, in the same frame as `v_inf`), `T` the total thrust \[N\] and
/// `k_rd` \[N/(N·m/s)\] = \[s/m\] the force per newton of thrust per m/s of in-plane
/// airflow. In body FRD (`z = e3`) this is `k_rd T (v_inf_x, v_inf_y, 0)`; written with the
/// vehicle's air-relative velocity `v_rel = −v_inf` it is the familiar `−k_rd T (I − e3 e3ᵀ)
/// v_rel`: it opposes the in-plane motion through the air, i.e. pushes along the in-plane
/// part of the airflow. Airflow along the rotor axis gives no rotor drag; negative thrust
/// (a numerical artefact) counts as zero.
#[inline]
pub fn rotor_drag_w(
    v_inf: &Vector3<f64>,
    z: &Vector3<f64>,
    thrust: f64,
    k_rd: f64,
) -> Vector3<f64> {
    (v_inf - z * z.dot(v_inf)) * (k_rd * thrust.max(0.0))
}

/// The aerodynamic model: the isotropic coefficients of `eq:drag_force` plus the rotor-drag
/// coefficient of [`rotor_drag_w`] (zero gives the paper's model).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DragModel {
    /// Linear coefficient μ1 \[N/(m/s)\].
    pub mu1: f64,
    /// Quadratic coefficient μ2 \[N/(m/s)²\].
    pub mu2: f64,
    /// Rotor-drag coefficient k_rd \[N/(N·m/s)\] (issue 7); 0 = the paper's model.
    pub k_rd: f64,
}

impl DragModel {
    /// The drag model of a configuration (`drag.mu1`, `drag.mu2`, `drag.rotor_drag_coeff`).
    pub fn from_config(cfg: &Config) -> Self {
        Self {
            mu1: cfg.drag.mu1,
            mu2: cfg.drag.mu2,
            k_rd: cfg.drag.rotor_drag_coeff,
        }
    }

    /// Total aerodynamic force in the world frame: `eq:drag_force` with
    /// `eq:relative_airflow` plus the rotor drag [`rotor_drag_w`] for the body z axis
    /// `z_b_w` (in NED) and the total thrust `thrust` \[N\].
    #[inline]
    pub fn total_force_w(
        &self,
        v_wind_w: &Vector3<f64>,
        v_w: &Vector3<f64>,
        z_b_w: &Vector3<f64>,
        thrust: f64,
    ) -> Vector3<f64> {
        let v_inf = relative_airflow_w(v_wind_w, v_w);
        let f = drag_force_w(&v_inf, self.mu1, self.mu2);
        if self.k_rd == 0.0 {
            f
        } else {
            f + rotor_drag_w(&v_inf, z_b_w, thrust, self.k_rd)
        }
    }

    /// Isotropic drag force in the world frame from wind and vehicle velocity
    /// (`eq:drag_force` with `eq:relative_airflow`), without the rotor drag.
    #[inline]
    pub fn force_w(&self, v_wind_w: &Vector3<f64>, v_w: &Vector3<f64>) -> Vector3<f64> {
        drag_force_w(&relative_airflow_w(v_wind_w, v_w), self.mu1, self.mu2)
    }
}

/// Relative airflow at a whisker, in its sensor frame S,
/// `eq:rel_airflow_whisker_in_whisker_frame`:
/// `v_inf_s = R_B^Sᵀ (v_inf_b − ω_b × r_s_b)`.
///
/// `r_bs` is the rotation matrix S → B (`R_B^S`), `r_s_b` the sensor position in body FRD.
#[inline]
pub fn airflow_at_whisker_s(
    v_inf_b: &Vector3<f64>,
    omega_b: &Vector3<f64>,
    r_s_b: &Vector3<f64>,
    r_bs: &Matrix3<f64>,
) -> Vector3<f64> {
    r_bs.tr_mul(&(v_inf_b - omega_b.cross(r_s_b)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drag_matches_paper_form_and_is_zero_at_rest() {
        let (mu1, mu2) = (0.20, 0.07);
        let v = Vector3::new(3.0, -1.0, 0.5);
        let n = v.norm();
        let paper = (v / n) * (mu1 * n + mu2 * n * n);
        assert!((drag_force_w(&v, mu1, mu2) - paper).norm() < 1e-12);
        assert_eq!(drag_force_w(&Vector3::zeros(), mu1, mu2), Vector3::zeros());
        // Continuous at 0: a tiny airflow gives a tiny force along it.
        let tiny = Vector3::new(1e-9, 0.0, 0.0);
        let f = drag_force_w(&tiny, mu1, mu2);
        assert!((f.x - 0.2e-9).abs() < 1e-18 && f.y == 0.0 && f.z == 0.0);
        // 3 m/s wind on a hovering vehicle: f = 0.2*3 + 0.07*9 = 1.23 N along the wind
        // (the paper's "about 1.2 N at 3 m/s").
        let dm = DragModel {
            mu1,
            mu2,
            k_rd: 0.0,
        };
        let f = dm.force_w(&Vector3::new(3.0, 0.0, 0.0), &Vector3::zeros());
        assert!((f - Vector3::new(1.23, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn rotor_drag_is_in_the_rotor_plane_along_the_airflow() {
        // Level hover (z_B = down), 3.6 m/s wind from the north blowing south... i.e. the air
        // moves towards −x (v_inf = (−3.6, 0, 0.5)): rotor drag k T v_inf_xy only.
        let z = Vector3::new(0.0, 0.0, 1.0);
        let v = Vector3::new(-3.6, 0.0, 0.5);
        let f = rotor_drag_w(&v, &z, 12.85, 0.01);
        assert!(
            (f - Vector3::new(-0.01 * 12.85 * 3.6, 0.0, 0.0)).norm() < 1e-12,
            "{f}"
        );
        // Flying north at 2 m/s in still air: airflow −x, the force opposes the motion.
        let f = rotor_drag_w(&Vector3::new(-2.0, 0.0, 0.0), &z, 10.0, 0.01);
        assert!((f.x + 0.2).abs() < 1e-12);
        // Airflow along the rotor axis: no rotor drag, whatever the tilt.
        let zt = Vector3::new(0.3, -0.2, 0.9).normalize();
        assert!(rotor_drag_w(&(zt * 4.0), &zt, 12.0, 0.01).norm() < 1e-12);
        // Tilted rotor: the force is perpendicular to the axis.
        let f = rotor_drag_w(&Vector3::new(3.0, 1.0, 0.0), &zt, 12.0, 0.01);
        assert!(f.dot(&zt).abs() < 1e-12 && f.norm() > 0.3);
        // The model adds it to the isotropic drag; k_rd = 0 is the paper's model.
        let dm = DragModel {
            mu1: 0.2,
            mu2: 0.07,
            k_rd: 0.01,
        };
        let tot = dm.total_force_w(&Vector3::new(3.6, 0.0, 0.0), &Vector3::zeros(), &z, 12.85);
        let iso = 0.2 * 3.6 + 0.07 * 3.6 * 3.6;
        assert!((tot.x - iso - 0.01 * 12.85 * 3.6).abs() < 1e-12, "{tot}");
        let dm0 = DragModel { k_rd: 0.0, ..dm };
        let t0 = dm0.total_force_w(&Vector3::new(3.6, 0.0, 0.0), &Vector3::zeros(), &z, 12.85);
        assert!((t0.x - iso).abs() < 1e-12);
    }

    #[test]
    fn body_airflow_rotates_into_body() {
        // Vehicle yawed +90° (nose east, so body y points south), still air, flying north
        // at 2 m/s: the relative airflow blows towards the south, i.e. along body +y.
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let v_w = Vector3::new(2.0, 0.0, 0.0);
        let v_b = relative_airflow_b(&q, &Vector3::zeros(), &v_w);
        assert!((v_b - Vector3::new(0.0, 2.0, 0.0)).norm() < 1e-12, "{v_b}");
    }

    #[test]
    fn whisker_airflow_includes_rotation_lever_arm() {
        // Sensor 0.36 m ahead of the CoM, S = B; yaw rate +1 rad/s (nose turning right):
        // the sensor moves towards +y at 0.36 m/s, so it feels airflow −0.36 m/s along y.
        let r = Vector3::new(0.36, 0.0, 0.0);
        let w = Vector3::new(0.0, 0.0, 1.0);
        let v_s = airflow_at_whisker_s(&Vector3::zeros(), &w, &r, &Matrix3::identity());
        assert!((v_s - Vector3::new(0.0, -0.36, 0.0)).norm() < 1e-12);
        // Rod pointing forward, x_S up (the guard-front sensor): body airflow −x (head
        // wind) is −z in S.
        let r_bs = Matrix3::from_columns(&[
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(1.0, 0.0, 0.0).cross(&Vector3::new(0.0, 0.0, -1.0)),
            Vector3::new(1.0, 0.0, 0.0),
        ]);
        let v_s = airflow_at_whisker_s(&Vector3::new(-2.0, 0.0, 0.0), &Vector3::zeros(), &r, &r_bs);
        assert!((v_s - Vector3::new(0.0, 0.0, -2.0)).norm() < 1e-12, "{v_s}");
    }
}
