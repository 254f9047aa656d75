//! Airflow and aerodynamic drag: `eq:relative_airflow`, `eq:drag_force`,
//! `eq:rel_airflow_in_body`, `eq:rel_airflow_whisker_in_whisker_frame`, and, beyond the
//! paper (issue 7), the rotor (momentum) drag of [`rotor_drag_w`].

use crate::config::{Config, QuadraticDrag};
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

/// Drag with the quadratic term per body axis (the ballistic-coefficient form of ArduPilot's
/// EKF3 and PX4's ekf2, a variant of `eq:drag_force`):
/// `f_drag = μ1 v_inf + R (μ2 (v_x |v_x|, v_y |v_y|, v_z |v_z|))`, with
/// `(v_x, v_y, v_z) = Rᵀ v_inf` the airflow in body FRD and `R` the rotation `q_wb`. Along a
/// body axis it is [`drag_force_w`]; between the axes its quadratic part is smaller and
/// leans towards the nearer axis (at 45° in the rotor plane, 1/√2 of the isotropic force,
/// along the airflow). The result is in the frame of `v_inf` (the world).
#[inline]
pub fn drag_force_body_axes_w(
    v_inf_w: &Vector3<f64>,
    q_wb: &UnitQuaternion<f64>,
    mu1: f64,
    mu2: f64,
) -> Vector3<f64> {
    let v_b = q_wb.inverse_transform_vector(v_inf_w);
    let quad_b = v_b.component_mul(&v_b.abs()) * mu2;
    v_inf_w * mu1 + q_wb.transform_vector(&quad_b)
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
    /// The form of the μ2 term.
    pub quadratic: QuadraticDrag,
}

impl DragModel {
    /// The drag model of a configuration (`drag.mu1`, `drag.mu2`, `drag.rotor_drag_coeff`).
    pub fn from_config(cfg: &Config) -> Self {
        Self {
            mu1: cfg.drag.mu1,
            mu2: cfg.drag.mu2,
            k_rd: cfg.drag.rotor_drag_coeff,
            quadratic: cfg.drag.quadratic,
        }
    }

    /// The μ1 and μ2 terms of the drag for the relative airflow `v_inf` (world) at attitude
    /// `q_wb` ([`drag_force_w`] or [`drag_force_body_axes_w`]).
    #[inline]
    pub fn airframe_force_w(
        &self,
        v_inf: &Vector3<f64>,
        q_wb: &UnitQuaternion<f64>,
    ) -> Vector3<f64> {
        match self.quadratic {
            QuadraticDrag::Isotropic => drag_force_w(v_inf, self.mu1, self.mu2),
            QuadraticDrag::BodyAxes => drag_force_body_axes_w(v_inf, q_wb, self.mu1, self.mu2),
        }
    }

    /// Total aerodynamic force in the world frame: `eq:drag_force` (in the form
    /// [`Self::quadratic`]) with `eq:relative_airflow` plus the rotor drag [`rotor_drag_w`]
    /// for the attitude `q_wb`, its body z axis `z_b_w` (in NED, given: the callers have it)
    /// and the total thrust `thrust` \[N\].
    #[inline]
    pub fn total_force_w(
        &self,
        v_wind_w: &Vector3<f64>,
        v_w: &Vector3<f64>,
        q_wb: &UnitQuaternion<f64>,
        z_b_w: &Vector3<f64>,
        thrust: f64,
    ) -> Vector3<f64> {
        let v_inf = relative_airflow_w(v_wind_w, v_w);
        let f = self.airframe_force_w(&v_inf, q_wb);
        if self.k_rd == 0.0 {
            f
        } else {
            f + rotor_drag_w(&v_inf, z_b_w, thrust, self.k_rd)
        }
    }

    /// Drag force in the world frame from wind and vehicle velocity (`eq:drag_force` with
    /// `eq:relative_airflow`), without the rotor drag.
    #[inline]
    pub fn force_w(
        &self,
        v_wind_w: &Vector3<f64>,
        v_w: &Vector3<f64>,
        q_wb: &UnitQuaternion<f64>,
    ) -> Vector3<f64> {
        self.airframe_force_w(&relative_airflow_w(v_wind_w, v_w), q_wb)
    }
}

/// The wind's fall-off factor at a body point (issue 7, beyond the paper's uniform wind,
/// extending `eq:relative_airflow` and `eq:rel_airflow_whisker_in_whisker_frame`): the wind
/// at `r_b` (from the CoM, body FRD) is `v_wind (1 − k |r_⊥|²)`, with
/// `|r_⊥|² = |r|² − (r · ŵ)²` the squared distance across the wind (`w_hat_b` the wind's
/// unit direction in body axes). Clamped at 0 (no reversed wind), unbounded above for
/// k < 0 (a wind that grows away from the CoM).
///
/// A jet of Gaussian profile `exp(−ln 2 ρ²/b²)` has `k = ln 2 / b²` to second order on its
/// axis: 1.9 /m² for a half-width b = 0.6 m (a leaf blower 6 m away).
#[inline]
pub fn wind_falloff_factor(k: f64, r_b: &Vector3<f64>, w_hat_b: &Vector3<f64>) -> f64 {
    let along = r_b.dot(w_hat_b);
    (1.0 - k * (r_b.norm_squared() - along * along)).max(0.0)
}

/// Relative airflow at the body point `r_b` (body FRD) in a wind that falls off across the
/// airframe (issue 7; `eq:rel_airflow_in_body` with the wind of [`wind_falloff_factor`]):
/// `v_inf_b − (1 − f) v_wind_b`, with `v_inf_b` the CoM's relative airflow, `v_wind_b` the
/// CoM's wind in body axes, `w_hat_b` its unit direction (computed once for all the sensors
/// of a sigma point) and `f` the fall-off factor at `r_b`. The rotation's part
/// (`eq:rel_airflow_whisker_in_whisker_frame`) comes on top.
#[inline]
pub fn airflow_in_falloff_b(
    v_inf_b: &Vector3<f64>,
    v_wind_b: &Vector3<f64>,
    w_hat_b: &Vector3<f64>,
    k: f64,
    r_b: &Vector3<f64>,
) -> Vector3<f64> {
    v_inf_b - v_wind_b * (1.0 - wind_falloff_factor(k, r_b, w_hat_b))
}

/// Where the airframe's drag acts, for the wind's fall-off ([`wind_falloff_factor`]): the
/// drag-weighted second moments of the parts' positions about the CoM, split into the part
/// in the rotor plane and the part along the rotor axis.
///
/// The isotropic drag `eq:drag_force` is split between the central body (at the CoM, no
/// fall-off) and the n rotor units (`share` of it, `share/n` at each rotor); the rotor drag
/// acts at the rotors. For a part set with second moment `M = Σ w_j r_j r_jᵀ`, the
/// drag-weighted squared distance across a wind along ŵ is `tr M − ŵᵀ M ŵ`; with M
/// axially symmetric about the rotor axis z (`M = m_p (I − z zᵀ) + m_z z zᵀ`, exact for
/// every rotor layout with equal spacing: quad, hexa, octo) that is
/// `m_p (1 + (ŵ·z)²) + m_z (1 − (ŵ·z)²)` and needs only the body z axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirframeSpread {
    /// Isotropic drag: in-plane and axial second moments (m_p, m_z) \[m²\].
    pub iso: (f64, f64),
    /// Rotor drag: (m_p, m_z) of the rotor positions \[m²\].
    pub rotor: (f64, f64),
}

impl AirframeSpread {
    /// The spread of a configuration's airframe when the filter estimates the wind's
    /// fall-off (`filter.wind_falloff.estimate`), else `None` (uniform wind).
    pub fn from_config(cfg: &Config) -> Option<Self> {
        let wf = &cfg.filter.wind_falloff;
        wf.estimate.then(|| {
            let mut r = [Vector3::zeros(); crate::model::MAX_ROTORS];
            let n = cfg.rotors.len().min(r.len());
            for (slot, rotor) in r.iter_mut().zip(&cfg.rotors) {
                *slot = Vector3::from(rotor.position_b);
            }
            Self::new(&r[..n], wf.rotor_unit_share)
        })
    }

    /// From the rotor positions (body FRD) and the rotor units' share of the isotropic
    /// drag.
    pub fn new(rotor_positions_b: &[Vector3<f64>], share: f64) -> Self {
        let n = rotor_positions_b.len().max(1) as f64;
        let (mut m_p, mut m_z) = (0.0, 0.0);
        for r in rotor_positions_b {
            m_p += 0.5 * (r.x * r.x + r.y * r.y) / n;
            m_z += r.z * r.z / n;
        }
        Self {
            iso: (share * m_p, share * m_z),
            rotor: (m_p, m_z),
        }
    }

    /// Drag-weighted squared distance across the wind for moments `m` and
    /// `c² = (ŵ · z)²` (the wind direction against the rotor axis).
    #[inline]
    fn across_c2(m: (f64, f64), c2: f64) -> f64 {
        m.0 * (1.0 + c2) + m.1 * (1.0 - c2)
    }
}

impl DragModel {
    /// [`Self::total_force_w`] in a wind that falls off across the airframe
    /// ([`wind_falloff_factor`] with fall-off `k`): the isotropic drag at the wind scaled by
    /// `1 − k ρ²_iso`, the rotor drag at `1 − k ρ²_rotor`, the drag-weighted squared
    /// distances across the wind of [`AirframeSpread`] (first order in the spread: the
    /// parts' drags are summed as one drag at their weighted mean wind). `k = 0` is
    /// [`Self::total_force_w`] exactly.
    // The model's inputs, each one quantity (the body z axis is the attitude's, passed
    // because every caller has it at hand).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn total_force_in_falloff_w(
        &self,
        v_wind_w: &Vector3<f64>,
        v_w: &Vector3<f64>,
        q_wb: &UnitQuaternion<f64>,
        z_b_w: &Vector3<f64>,
        thrust: f64,
        k: f64,
        spread: &AirframeSpread,
    ) -> Vector3<f64> {
        let speed_sq = v_wind_w.norm_squared();
        if k == 0.0 || speed_sq == 0.0 {
            return self.total_force_w(v_wind_w, v_w, q_wb, z_b_w, thrust);
        }
        // (ŵ · z)², without the square root of |v_wind|.
        let c2 = z_b_w.dot(v_wind_w).powi(2) / speed_sq;
        let scale = |m| (1.0 - k * AirframeSpread::across_c2(m, c2)).max(0.0);
        let v_inf_iso = v_wind_w * scale(spread.iso) - v_w;
        let f = self.airframe_force_w(&v_inf_iso, q_wb);
        if self.k_rd == 0.0 {
            f
        } else {
            let v_inf_rot = v_wind_w * scale(spread.rotor) - v_w;
            f + rotor_drag_w(&v_inf_rot, z_b_w, thrust, self.k_rd)
        }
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
            quadratic: QuadraticDrag::Isotropic,
        };
        let q = UnitQuaternion::identity();
        let f = dm.force_w(&Vector3::new(3.0, 0.0, 0.0), &Vector3::zeros(), &q);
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
            quadratic: QuadraticDrag::Isotropic,
        };
        let q = UnitQuaternion::identity();
        let tot = dm.total_force_w(
            &Vector3::new(3.6, 0.0, 0.0),
            &Vector3::zeros(),
            &q,
            &z,
            12.85,
        );
        let iso = 0.2 * 3.6 + 0.07 * 3.6 * 3.6;
        assert!((tot.x - iso - 0.01 * 12.85 * 3.6).abs() < 1e-12, "{tot}");
        let dm0 = DragModel { k_rd: 0.0, ..dm };
        let t0 = dm0.total_force_w(
            &Vector3::new(3.6, 0.0, 0.0),
            &Vector3::zeros(),
            &q,
            &z,
            12.85,
        );
        assert!((t0.x - iso).abs() < 1e-12);
    }

    #[test]
    fn body_axes_drag_leans_towards_the_axes() {
        let (mu1, mu2) = (0.2, 0.07);
        let q = UnitQuaternion::identity();
        // Along a body axis: the isotropic drag.
        let v = Vector3::new(-3.0, 0.0, 0.0);
        assert!(
            (drag_force_body_axes_w(&v, &q, mu1, mu2) - drag_force_w(&v, mu1, mu2)).norm() < 1e-12
        );
        // At 45° in the rotor plane: along the airflow, quadratic part 1/√2 of the
        // isotropic one.
        let v = Vector3::new(2.0, 2.0, 0.0);
        let f = drag_force_body_axes_w(&v, &q, mu1, mu2);
        let n = v.norm();
        let expect = v * mu1 + v / n * (mu2 * n * n / std::f64::consts::SQRT_2);
        assert!((f - expect).norm() < 1e-12, "{f} vs {expect}");
        // At 30° from the nose (a 4 m/s airflow): the quadratic part points at
        // atan(tan² 30°) = 18.4°, 11.6° towards the nose.
        let v = Vector3::new(
            4.0 * 30f64.to_radians().cos(),
            4.0 * 30f64.to_radians().sin(),
            0.0,
        );
        let f = drag_force_body_axes_w(&v, &q, 0.0, mu2);
        assert!((f.y.atan2(f.x).to_degrees() - 18.435).abs() < 1e-3, "{f}");
        // The same airflow in the body of a vehicle yawed 90° (nose east): the world
        // airflow towards the east is along the body x axis, the isotropic drag again.
        let q90 = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let v = Vector3::new(0.0, 3.0, 0.0);
        assert!(
            (drag_force_body_axes_w(&v, &q90, mu1, mu2) - drag_force_w(&v, mu1, mu2)).norm()
                < 1e-12
        );
        // The model's form selects it.
        let dm = DragModel {
            mu1,
            mu2,
            k_rd: 0.0,
            quadratic: QuadraticDrag::BodyAxes,
        };
        let v = Vector3::new(2.0, 2.0, 0.0);
        assert_eq!(
            dm.force_w(&v, &Vector3::zeros(), &q),
            drag_force_body_axes_w(&v, &q, mu1, mu2)
        );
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
    fn falloff_factor_is_quadratic_across_the_wind_only() {
        let w = Vector3::new(1.0, 0.0, 0.0);
        // Along the wind: no fall-off; across it: 1 − k ρ².
        assert_eq!(
            wind_falloff_factor(2.0, &Vector3::new(0.4, 0.0, 0.0), &w),
            1.0
        );
        let f = wind_falloff_factor(2.0, &Vector3::new(0.4, 0.3, 0.0), &w);
        assert!((f - (1.0 - 2.0 * 0.09)).abs() < 1e-15, "{f}");
        let f = wind_falloff_factor(2.0, &Vector3::new(0.0, 0.2, -0.1), &w);
        assert!((f - (1.0 - 2.0 * 0.05)).abs() < 1e-15, "{f}");
        // Never reversed; more wind away from the CoM for k < 0.
        assert_eq!(
            wind_falloff_factor(50.0, &Vector3::new(0.0, 0.5, 0.0), &w),
            0.0
        );
        assert!(wind_falloff_factor(-1.0, &Vector3::new(0.0, 0.5, 0.0), &w) > 1.0);
        // A Gaussian jet exp(−ln2 ρ²/b²) with b = 0.6 m: k = ln2/b² matches it to 0.3 % at
        // 0.3 m from the axis.
        let k = std::f64::consts::LN_2 / 0.36;
        let f = wind_falloff_factor(k, &Vector3::new(0.0, 0.3, 0.0), &w);
        let gauss = (-std::f64::consts::LN_2 * 0.09 / 0.36).exp();
        assert!((f / gauss - 1.0).abs() < 0.02, "{f} vs {gauss}");
    }

    #[test]
    fn airframe_spread_equals_the_sum_over_the_parts() {
        // Six rotors on 0.25 m arms, 0.03 m above the CoM (−z in FRD); half the isotropic
        // drag at the rotor units.
        let rotors: Vec<Vector3<f64>> = (0..6)
            .map(|j| {
                let a = std::f64::consts::FRAC_PI_3 * f64::from(j) + 0.3;
                Vector3::new(0.25 * a.cos(), 0.25 * a.sin(), -0.03)
            })
            .collect();
        let sp = AirframeSpread::new(&rotors, 0.5);
        // Any wind direction against any body z: the closed form equals Σ w_j |r_j⊥|².
        let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let z = q * Vector3::z();
        for w in [
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.3, -0.8, 0.5).normalize(),
            Vector3::new(0.0, 0.0, 1.0),
        ] {
            let w_b = q.inverse_transform_vector(&w);
            let sum: f64 = rotors
                .iter()
                .map(|r| (1.0 - wind_falloff_factor(1.0, r, &w_b)) / 6.0)
                .sum();
            let c = z.dot(&w);
            assert!((AirframeSpread::across_c2(sp.rotor, c * c) - sum).abs() < 1e-15);
            assert!((AirframeSpread::across_c2(sp.iso, c * c) - 0.5 * sum).abs() < 1e-15);
        }
        // The drag: k = 0 is the uniform model exactly; k > 0 lowers it as the parts' mean
        // wind: isotropic drag at 3.6 · (1 − k · 0.5 · 0.25²/2) for a level wind.
        let dm = DragModel {
            mu1: 0.2,
            mu2: 0.07,
            k_rd: 0.0,
            quadratic: QuadraticDrag::Isotropic,
        };
        let (wind, v0, zz) = (Vector3::new(3.6, 0.0, 0.0), Vector3::zeros(), Vector3::z());
        let q = UnitQuaternion::identity();
        assert_eq!(
            dm.total_force_in_falloff_w(&wind, &v0, &q, &zz, 12.0, 0.0, &sp),
            dm.total_force_w(&wind, &v0, &q, &zz, 12.0)
        );
        let f = dm.total_force_in_falloff_w(&wind, &v0, &q, &zz, 12.0, 1.5, &sp);
        let v_eff = 3.6 * (1.0 - 1.5 * 0.5 * 0.0625 / 2.0 * (1.0 + 0.0) - 1.5 * 0.5 * 0.0009);
        let expect = drag_force_w(&Vector3::new(v_eff, 0.0, 0.0), 0.2, 0.07);
        assert!((f - expect).norm() < 1e-12, "{f} vs {expect}");
        // The vehicle's own motion is not scaled: in still air the fall-off does nothing.
        let v = Vector3::new(-2.0, 1.0, 0.0);
        assert_eq!(
            dm.total_force_in_falloff_w(&Vector3::zeros(), &v, &q, &zz, 12.0, 1.5, &sp),
            dm.total_force_w(&Vector3::zeros(), &v, &q, &zz, 12.0)
        );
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
