//! Airflow and aerodynamic drag: `eq:relative_airflow`, `eq:drag_force`,
//! `eq:rel_airflow_in_body`, `eq:rel_airflow_whisker_in_whisker_frame`.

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

/// The isotropic drag coefficients of `eq:drag_force`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DragModel {
    /// Linear coefficient μ1 \[N/(m/s)\].
    pub mu1: f64,
    /// Quadratic coefficient μ2 \[N/(m/s)²\].
    pub mu2: f64,
}

impl DragModel {
    /// The drag model of a configuration.
    pub fn from_config(cfg: &Config) -> Self {
        Self {
            mu1: cfg.drag.mu1,
            mu2: cfg.drag.mu2,
        }
    }

    /// Drag force in the world frame from wind and vehicle velocity
    /// (`eq:drag_force` with `eq:relative_airflow`).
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
        let dm = DragModel { mu1, mu2 };
        let f = dm.force_w(&Vector3::new(3.0, 0.0, 0.0), &Vector3::zeros());
        assert!((f - Vector3::new(1.23, 0.0, 0.0)).norm() < 1e-12);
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
        // Rod pointing forward, chip x up (the guard-front sensor): body airflow −x (head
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
