//! Attitude error parametrisation for the USQUE-style filter (Crassidis & Markley 2003,
//! "Unscented filtering for spacecraft attitude estimation"): generalized Rodrigues
//! parameters (GRP) `δp` of an error quaternion `δq`, and the exponential map.
//!
//! The attitude error is on the body side: `q = q̂ ⊗ δq(δp)` (Hamilton, body → world), so
//! `δp` is expressed in body FRD. With `a = 1`, `f = 2 (a + 1) = 4` (the paper's reference
//! choice), `δp = 4 tan(φ/4) e` for a rotation of angle φ about the unit axis e: for small
//! errors δp equals the rotation vector in radians, so covariances are in rad².

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// GRP parameter a.
pub const GRP_A: f64 = 1.0;
/// GRP scale f = 2 (a + 1).
pub const GRP_F: f64 = 2.0 * (GRP_A + 1.0);

/// Error quaternion from GRP:
/// `δq4 = (−a |δp|² + f √(f² + (1 − a²) |δp|²)) / (f² + |δp|²)`, `δρ = (a + δq4) δp / f`.
#[inline]
pub fn grp_to_quat(dp: &Vector3<f64>) -> UnitQuaternion<f64> {
    let s = dp.norm_squared();
    let f2 = GRP_F * GRP_F;
    // With a = 1 the square root is f: δq4 = (f² − |δp|²)/(f² + |δp|²) and
    // δρ = (1 + δq4) δp / f = 2 f δp / (f² + |δp|²).
    const _: () = assert!(GRP_A == 1.0);
    let inv = 1.0 / (f2 + s);
    let w = (f2 - s) * inv;
    let v = dp * (2.0 * GRP_F * inv);
    // The formula is unit-norm by construction (exactly, up to rounding).
    UnitQuaternion::new_unchecked(Quaternion::from_parts(w, v))
}

/// GRP of an error quaternion, `δp = f δρ / (a + δq4)`, taking the representative with
/// `δq4 ≥ 0` (the shorter rotation, so `|φ| ≤ π` and the denominator is ≥ a).
#[inline]
pub fn quat_to_grp(dq: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (w, v) = if dq.w < 0.0 {
        (-dq.w, -dq.imag())
    } else {
        (dq.w, dq.imag())
    };
    v * (GRP_F / (GRP_A + w))
}

/// `q_a ⊖ q_b`: GRP of `q_b⁻¹ ⊗ q_a` (body-side error of `q_a` relative to `q_b`).
#[inline]
pub fn attitude_difference(q_a: &UnitQuaternion<f64>, q_b: &UnitQuaternion<f64>) -> Vector3<f64> {
    quat_to_grp(&(q_b.inverse() * q_a))
}

/// Exponential map of a rotation vector φ (angle |φ| about φ/|φ|) to a unit quaternion:
/// `(cos(|φ|/2), sin(|φ|/2) φ/|φ|)`. Uses the Taylor series (error < 1e-15) for
/// |φ| < 0.1, which is every integration sub-step below 5 rad/s, and trigonometry beyond.
#[inline]
pub fn exp_rotation_vector(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    let h = phi * 0.5;
    let t2 = h.norm_squared();
    let (c, sinc) = if t2 < 0.0025 {
        let t4 = t2 * t2;
        (
            1.0 - t2 * 0.5 + t4 * (1.0 / 24.0) - t4 * t2 * (1.0 / 720.0),
            1.0 - t2 * (1.0 / 6.0) + t4 * (1.0 / 120.0) - t4 * t2 * (1.0 / 5040.0),
        )
    } else {
        let t = t2.sqrt();
        (t.cos(), t.sin() / t)
    };
    UnitQuaternion::new_unchecked(Quaternion::from_parts(c, h * sinc))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grp_round_trip() {
        for dp in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.01, -0.02, 0.005),
            Vector3::new(0.5, 1.0, -2.0),
            Vector3::new(3.0, 0.0, 0.0),
        ] {
            let q = grp_to_quat(&dp);
            assert!((q.quaternion().norm() - 1.0).abs() < 1e-14);
            assert!((quat_to_grp(&q) - dp).norm() < 1e-12, "{dp}");
        }
        // The other way, including the double cover.
        let q = UnitQuaternion::from_euler_angles(0.4, -1.2, 2.5);
        let dp = quat_to_grp(&q);
        assert!(grp_to_quat(&dp).angle_to(&q) < 1e-12);
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        assert!((quat_to_grp(&neg) - dp).norm() < 1e-12);
    }

    #[test]
    fn grp_is_four_tan_quarter_angle() {
        let axis = Vector3::new(1.0, 2.0, -2.0).normalize();
        for &phi in &[1e-4, 0.1, 1.0, 3.0] {
            let q = UnitQuaternion::from_scaled_axis(axis * phi);
            let dp = quat_to_grp(&q);
            let expect = axis * (4.0 * (phi / 4.0).tan());
            assert!((dp - expect).norm() < 1e-12 * (1.0 + expect.norm()));
        }
        // Small errors: GRP ≈ rotation vector to second order.
        let v = Vector3::new(1e-3, -2e-3, 5e-4);
        assert!((quat_to_grp(&UnitQuaternion::from_scaled_axis(v)) - v).norm() < 1e-9);
    }

    #[test]
    fn difference_is_body_side() {
        let q_b = UnitQuaternion::from_euler_angles(0.2, 0.1, 1.0);
        let dp = Vector3::new(0.02, -0.01, 0.03);
        let q_a = q_b * grp_to_quat(&dp);
        assert!((attitude_difference(&q_a, &q_b) - dp).norm() < 1e-14);
        // A body-frame rotation about +z_B seen as a GRP along +z.
        let q_a = q_b * UnitQuaternion::from_euler_angles(0.0, 0.0, 0.05);
        let d = attitude_difference(&q_a, &q_b);
        assert!(d.x.abs() < 1e-15 && d.y.abs() < 1e-15 && (d.z - 0.05).abs() < 1e-5);
    }

    #[test]
    fn exp_map_matches_nalgebra() {
        for phi in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1e-3, 2e-3, -1e-3),
            Vector3::new(0.05, -0.06, 0.02),
            Vector3::new(0.09, 0.0, 0.0),
            Vector3::new(0.5, -1.0, 2.0),
        ] {
            let a = exp_rotation_vector(&phi);
            let b = UnitQuaternion::from_scaled_axis(phi);
            assert!((a.into_inner() - b.into_inner()).norm() < 1e-15, "{phi}");
        }
    }
}
