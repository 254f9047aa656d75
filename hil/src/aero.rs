//! Aerodynamic truth of the airframe: the paper's isotropic drag plus rotor (momentum) drag,
//! each evaluated where it acts on the frame, with the local airflow there.
//!
//! Sign convention: `v_air` is the *relative airflow* of the paper (`eq:relative_airflow`),
//! `v_∞ = v_wind − v`, i.e. the velocity of the air seen from the vehicle; drag pushes the
//! vehicle along it. At a point `r_b` of the rigid frame (body FRD, from the CoM) the local
//! airflow in body axes is
//!
//! ```text
//!   v_∞(r)_b = Rᵀ (v_wind(p + R r) − v) − ω_b × r
//! ```
//!
//! (the frame point moves with `v + R (ω × r)`), which for `r = 0` is the paper's
//! `eq:rel_airflow_in_body`.
//!
//! - Isotropic drag (`eq:drag_force`): `f_iso = (μ1 |v_∞| + μ2 |v_∞|²) v_∞ / |v_∞|`.
//!   The airframe is not a point: the central body (battery, electronics) and the six rotor
//!   units (motor, arm end, guard ring, propeller) each meet the air where they are. The
//!   truth distributes the drag over [`AeroParams::drag_points`] with weights `w_j`
//!   (Σ w_j = 1): `f_iso = Σ_j w_j (μ1 + μ2 |v_∞(r_j)|) v_∞(r_j)`. The lumped μ1, μ2 of the
//!   paper (identified from steady flights in still air, where every point sees the same
//!   airflow) are the sums of the parts' coefficients, `μ_k = Σ_j μ_k,j`, and
//!   `w_j = μ_k,j / μ_k` is each part's share of them (the quadratic share is its share of
//!   `½ ρ C_D A`, i.e. of the frontal area; the linear one is taken alike). In a uniform
//!   field without rotation the distributed form is the lumped one exactly.
//! - Rotor (momentum) drag, the term the paper's model lacks (issue 7, PX4's MCOEF): each
//!   rotor tilts its inflow and sheds in-plane momentum in proportion to its own thrust and
//!   its own in-plane inflow, `f_rd,i_b = k_rd · T_i · (I − e3 e3ᵀ) v_∞(r_i)_b` at hub `r_i`,
//!   summed over the rotors (rotor plane ⟂ z_B). With equal thrusts in a uniform field
//!   without rotation the sum is the familiar lumped `k_rd T_total (I − e3 e3ᵀ) v_∞_b`.
//! - The moment of the distributed forces about the CoM, `τ_b = Σ r × f`, acts on the rigid
//!   body (the estimator's model has no aerodynamic torque; the controller rejects it). The
//!   rotor drag acts at the hubs, above the CoM, so it tilts the top of the frame downwind
//!   (the classic rotor-drag moment: nose up in forward flight); the `−ω × r` part of the
//!   local airflow damps rotation.

use nalgebra::{UnitQuaternion, Vector3};

/// The largest number of isotropic-drag sample points (central body + 12 rotors).
pub const MAX_DRAG_POINTS: usize = 13;

/// One sample point of the distributed isotropic drag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DragPoint {
    /// Position from the CoM in body FRD [m].
    pub r_b: Vector3<f64>,
    /// Share of the lumped μ1, μ2 acting here [-].
    pub weight: f64,
}

/// Drag coefficients and geometry of the truth airframe.
#[derive(Debug, Clone, PartialEq)]
pub struct AeroParams {
    /// Linear isotropic coefficient μ1 of the whole frame [N/(m/s)].
    pub mu1: f64,
    /// Quadratic isotropic coefficient μ2 of the whole frame [N/(m/s)²].
    pub mu2: f64,
    /// Rotor-drag coefficient k_rd [N/(N·m/s)] = [s/m]: in-plane force per newton of a
    /// rotor's thrust per m/s of in-plane airflow at that rotor.
    pub k_rotor_drag: f64,
    /// Where the isotropic drag acts (weights sum to 1); empty: at the CoM alone.
    pub drag_points: Vec<DragPoint>,
}

/// The aerodynamic force on the airframe, split by cause (all world NED) [N], and its moment.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AeroForce {
    /// Isotropic drag (`eq:drag_force`).
    pub f_iso_w: Vector3<f64>,
    /// Rotor (momentum) drag.
    pub f_rotor_w: Vector3<f64>,
    /// Moment of both about the CoM, body FRD [N m].
    pub tau_b: Vector3<f64>,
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

/// Rotor drag in body FRD for a body airflow `v_air_b` (in the rotor's plane ⟂ z_B) and
/// thrust [N]: one rotor with its own inflow, or the lumped frame with the total thrust.
pub fn rotor_drag_b(v_air_b: &Vector3<f64>, thrust: f64, k_rd: f64) -> Vector3<f64> {
    Vector3::new(v_air_b.x, v_air_b.y, 0.0) * (k_rd * thrust)
}

/// The kinematic state of the frame and its rotors' thrust, for [`AeroParams::force`].
#[derive(Debug, Clone, Copy)]
pub struct FrameState<'a> {
    /// CoM position, world NED [m].
    pub p_w: Vector3<f64>,
    /// CoM velocity, world NED [m/s].
    pub v_w: Vector3<f64>,
    /// Attitude body FRD → world NED.
    pub q_bw: UnitQuaternion<f64>,
    /// Angular rate, body FRD [rad/s].
    pub omega_b: Vector3<f64>,
    /// Hub positions from the CoM, body FRD [m], one per rotor.
    pub rotors_b: &'a [Vector3<f64>],
    /// Thrust per rotor [N] (same order as `rotors_b`).
    pub thrust: &'a [f64],
}

impl FrameState<'_> {
    /// Local relative airflow at frame point `r_b`, body FRD, given the wind there.
    fn airflow_b(&self, r_b: &Vector3<f64>, wind_w: &Vector3<f64>) -> Vector3<f64> {
        self.q_bw.inverse_transform_vector(&(wind_w - self.v_w)) - self.omega_b.cross(r_b)
    }

    fn point_w(&self, r_b: &Vector3<f64>) -> Vector3<f64> {
        self.p_w + self.q_bw.transform_vector(r_b)
    }
}

impl AeroParams {
    /// The lumped model: the whole frame's force for one airflow `v_air_w = v_wind_w − v_w`
    /// (at the CoM), attitude `q_bw` and total thrust; no moment. This is the form of the
    /// estimator's model, and what [`force`](Self::force) reduces to in a uniform field
    /// without rotation and with equal thrusts.
    pub fn lumped_force(
        &self,
        v_air_w: &Vector3<f64>,
        q_bw: &UnitQuaternion<f64>,
        thrust_total: f64,
    ) -> AeroForce {
        let f_iso_w = isotropic_drag(v_air_w, self.mu1, self.mu2);
        let v_air_b = q_bw.inverse_transform_vector(v_air_w);
        let f_rotor_w =
            q_bw.transform_vector(&rotor_drag_b(&v_air_b, thrust_total, self.k_rotor_drag));
        AeroForce {
            f_iso_w,
            f_rotor_w,
            tau_b: Vector3::zeros(),
        }
    }

    /// The distributed force and its moment about the CoM: isotropic drag at each of
    /// [`drag_points`](Self::drag_points), rotor drag at each hub, each with the local
    /// airflow (`wind_w` gives the wind at a world point, NED [m/s]).
    pub fn force(
        &self,
        x: &FrameState<'_>,
        wind_w: impl Fn(&Vector3<f64>) -> Vector3<f64>,
    ) -> AeroForce {
        let mut f_iso_b = Vector3::zeros();
        let mut f_rotor_b = Vector3::zeros();
        let mut tau_b = Vector3::zeros();
        if self.drag_points.is_empty() {
            let v = x.airflow_b(&Vector3::zeros(), &wind_w(&x.p_w));
            f_iso_b = isotropic_drag(&v, self.mu1, self.mu2);
        }
        for pt in &self.drag_points {
            let v = x.airflow_b(&pt.r_b, &wind_w(&x.point_w(&pt.r_b)));
            let f = isotropic_drag(&v, self.mu1 * pt.weight, self.mu2 * pt.weight);
            f_iso_b += f;
            tau_b += pt.r_b.cross(&f);
        }
        if self.k_rotor_drag != 0.0 {
            for (r, t) in x.rotors_b.iter().zip(x.thrust) {
                let v = x.airflow_b(r, &wind_w(&x.point_w(r)));
                let f = rotor_drag_b(&v, *t, self.k_rotor_drag);
                f_rotor_b += f;
                tau_b += r.cross(&f);
            }
        }
        AeroForce {
            f_iso_w: x.q_bw.transform_vector(&f_iso_b),
            f_rotor_w: x.q_bw.transform_vector(&f_rotor_b),
            tau_b,
        }
    }
}

/// The default drag points of a frame with rotor hubs `rotors_b`: share `body_share` at the
/// central body, the rest split equally over the rotor units at their hubs. The central
/// body is placed on the body z axis where the frame's centre of pressure (Σ w_j r_j) is the
/// CoM: the CoM of a multirotor lies between its rotor plane and the heavy body slung
/// beneath it, and the config's lumped μ1, μ2 (identified as a force at the CoM, without a
/// moment) describe exactly such a frame. (Its in-plane offset is the rotors' mean, zero
/// for a symmetric frame.) With `body_share = 1` or no rotors, all drag acts at the CoM.
pub fn default_drag_points(rotors_b: &[Vector3<f64>], body_share: f64) -> Vec<DragPoint> {
    let n = rotors_b.len();
    if n == 0 || body_share >= 1.0 {
        return vec![DragPoint {
            r_b: Vector3::zeros(),
            weight: 1.0,
        }];
    }
    let w_rotor = (1.0 - body_share) / n as f64;
    let moment: Vector3<f64> = rotors_b.iter().map(|r| r * w_rotor).sum();
    let mut pts = Vec::with_capacity(n + 1);
    if body_share > 0.0 {
        pts.push(DragPoint {
            r_b: -moment / body_share,
            weight: body_share,
        });
    }
    pts.extend(rotors_b.iter().map(|r| DragPoint {
        r_b: *r,
        weight: w_rotor,
    }));
    pts
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped Hexa X: 0.25 m arms, hubs 3 cm above the CoM.
    fn hexa() -> Vec<Vector3<f64>> {
        (0..6)
            .map(|k| {
                let a = (30.0 + 60.0 * k as f64).to_radians();
                Vector3::new(0.25 * a.cos(), 0.25 * a.sin(), -0.03)
            })
            .collect()
    }

    fn params(k_rd: f64, rotors: &[Vector3<f64>]) -> AeroParams {
        AeroParams {
            mu1: 0.2,
            mu2: 0.07,
            k_rotor_drag: k_rd,
            drag_points: default_drag_points(rotors, 0.4),
        }
    }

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
    fn default_points_weights_and_centre_of_pressure() {
        let r = hexa();
        let pts = default_drag_points(&r, 0.4);
        assert_eq!(pts.len(), 7);
        let w: f64 = pts.iter().map(|p| p.weight).sum();
        assert!((w - 1.0).abs() < 1e-15);
        assert!((pts[0].weight - 0.4).abs() < 1e-15 && (pts[1].weight - 0.1).abs() < 1e-15);
        // Body 4.5 cm below the CoM: 0.4 · 0.045 = 0.6 · 0.03.
        assert!((pts[0].r_b - Vector3::new(0.0, 0.0, 0.045)).norm() < 1e-15);
        let cop: Vector3<f64> = pts.iter().map(|p| p.r_b * p.weight).sum();
        assert!(cop.norm() < 1e-15, "{cop:?}");
        let lumped = default_drag_points(&r, 1.0);
        assert_eq!(lumped.len(), 1);
        assert_eq!(lumped[0].r_b, Vector3::zeros());
    }

    #[test]
    fn uniform_field_without_rotation_is_the_lumped_model() {
        let rotors = hexa();
        let p = params(0.01, &rotors);
        let q = UnitQuaternion::from_euler_angles(0.2, -0.15, 1.1);
        let wind = Vector3::new(3.1, -1.2, 0.4);
        let v_w = Vector3::new(0.5, 0.3, -0.2);
        // Unequal thrusts: the isotropic part and the rotor drag's total depend only on
        // the total thrust in a uniform field.
        let thrust = [2.0, 2.3, 1.8, 2.5, 2.2, 2.05];
        let x = FrameState {
            p_w: Vector3::new(1.0, -2.0, -1.5),
            v_w,
            q_bw: q,
            omega_b: Vector3::zeros(),
            rotors_b: &rotors,
            thrust: &thrust,
        };
        let f = p.force(&x, |_| wind);
        let total: f64 = thrust.iter().sum();
        let lumped = p.lumped_force(&(wind - v_w), &q, total);
        assert!(
            (f.f_iso_w - lumped.f_iso_w).norm() < 1e-12,
            "{f:?} {lumped:?}"
        );
        assert!((f.f_rotor_w - lumped.f_rotor_w).norm() < 1e-12);
        assert!((f.total_w() - lumped.total_w()).norm() < 1e-12);
        // The isotropic drag's moment vanishes (centre of pressure at the CoM); each rotor's
        // drag k T_i (v_x, v_y, 0)_b acts at its hub: τ = Σ r_i × f_i.
        let v_b = q.inverse_transform_vector(&(wind - v_w));
        let tau_rd: Vector3<f64> = rotors
            .iter()
            .zip(thrust)
            .map(|(r, t)| r.cross(&(Vector3::new(v_b.x, v_b.y, 0.0) * (0.01 * t))))
            .sum();
        assert!(
            (f.tau_b - tau_rd).norm() < 1e-12,
            "{:?} vs {tau_rd:?}",
            f.tau_b
        );
        assert!(tau_rd.norm() > 1e-3);
    }

    #[test]
    fn per_rotor_drag_with_equal_thrusts_is_k_t_v_in_plane() {
        let rotors = hexa();
        let mut p = params(0.01, &rotors);
        p.mu1 = 0.0;
        p.mu2 = 0.0;
        // Level vehicle yawed 90°: body x is world east.
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let v_air_w = Vector3::new(0.0, 2.0, 1.0); // 2 m/s blowing east, 1 down
        let x = FrameState {
            p_w: Vector3::zeros(),
            v_w: Vector3::zeros(),
            q_bw: q,
            omega_b: Vector3::zeros(),
            rotors_b: &rotors,
            thrust: &[2.0; 6],
        };
        let f = p.force(&x, |_| v_air_w);
        assert!(f.f_iso_w.norm() < 1e-15);
        // In-plane part only (vertical airflow gives no rotor drag), 0.01 · 12 · 2 = 0.24 N
        // east.
        assert!((f.f_rotor_w - Vector3::new(0.0, 0.24, 0.0)).norm() < 1e-12);
        // The moment of a force along +x_B at 3 cm above the CoM: r × f = (0, −0.0072, 0),
        // nose down (the air flows from the tail and pushes the top of the frame forward).
        assert!((f.tau_b - Vector3::new(0.0, -0.03 * 0.24, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn rotation_damps_and_uneven_field_follows_the_points() {
        let rotors = hexa();
        let p = params(0.01, &rotors);
        let thrust = [2.1; 6];
        // Yaw rotation in still air: tangential airflow at each point. Rotor drag opposes
        // the rotation (negative yaw moment for positive yaw rate), the net force vanishes.
        let x = FrameState {
            p_w: Vector3::zeros(),
            v_w: Vector3::zeros(),
            q_bw: UnitQuaternion::identity(),
            omega_b: Vector3::new(0.0, 0.0, 2.0),
            rotors_b: &rotors,
            thrust: &thrust,
        };
        let f = p.force(&x, |_| Vector3::zeros());
        assert!(f.total_w().norm() < 1e-12, "{f:?}");
        // Each rotor: in-plane airflow ω r = 0.5 m/s against the motion; rotor drag
        // k T ω r² per rotor about z, isotropic (μ1 + μ2 ω r) ω r² · 0.1 per rotor unit.
        let w = 2.0;
        let (r, k_t) = (0.25, 0.01 * 2.1);
        let want = -6.0 * (k_t * w * r * r + 0.1 * (0.2 + 0.07 * w * r) * w * r * r);
        assert!((f.tau_b.z - want).abs() < 1e-12, "{} vs {want}", f.tau_b.z);
        // A field that is stronger on the right (+y_B) side: the distributed force is the
        // weighted sum over the points, and it yaws the nose left, towards the weak side
        // (the right rotors are pushed forward, +x, harder than the left ones).
        let x = FrameState {
            omega_b: Vector3::zeros(),
            ..x
        };
        let field = |p: &Vector3<f64>| Vector3::new(3.0 * (1.0 + p.y), 0.0, 0.0);
        let f = p.force(&x, field);
        let mut want_iso = Vector3::zeros();
        for pt in &p.drag_points {
            want_iso += isotropic_drag(&field(&pt.r_b), 0.2 * pt.weight, 0.07 * pt.weight);
        }
        assert!((f.f_iso_w - want_iso).norm() < 1e-12);
        let want_rd: f64 = rotors.iter().map(|r| 0.01 * 2.1 * 3.0 * (1.0 + r.y)).sum();
        assert!((f.f_rotor_w.x - want_rd).abs() < 1e-12);
        // r × f for f along +x at +y: z component −r_y f_x < 0 (yaw left).
        assert!(f.tau_b.z < -1e-3, "{:?}", f.tau_b);
    }
}
