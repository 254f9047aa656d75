//! The rods' mass loading by the specific force (issue 7, beyond the paper): the whisker's
//! own mass on an accelerating, tilting vehicle deflects it like airflow does.
//!
//! `eq:model:drag_and_spring` balances the spring against the fins' drag only: the rod is
//! massless. A real rod is not: the fins and the carbon rod above the pivot and the magnet
//! below it have a first mass moment `m₁ = Σ m_j s_j` along the rod (s_j the distance from
//! the pivot, the magnet's negative). In the pivot's accelerating frame that mass feels the
//! effective gravity `g − a_p = −f_p`, with `f_p = a_p − g` the *specific force* at the
//! pivot (what an accelerometer there would read: `(0, 0, −g)` in FRD at rest and level).
//! Its torque about the pivot is `m₁ d × (−f_p)`; at the small angles of
//! `eq:model:drag_and_spring` (d ≈ z_S) the spring balance `k θ = τ_xy` gains the term
//!
//! `θ_m = λ [z_S × (−f_s)]_xy = λ (f_s.y, −f_s.x)`,  `λ = m₁ / k` \[rad/(m/s²)\]
//!
//! (f_s the pivot's specific force in S, k the torsional stiffness). It adds to the drag
//! deflection of `eq:whisker_measurement` (the small-angle balance is linear in the
//! torques). The chip's read-out gain (`eq:from_b_to_theta`) multiplies both alike, so the
//! identified λ_i (`whiskerd sysid whiskers`) is in the units of the measured θ, like c_i.
//! The tilted rod's own term `−λ f_s.z θ` (the top rod an inverted pendulum, |λ g| ≈ 1 %)
//! only rescales the deflection and is left in c_i.
//!
//! Scale: λ ≈ 9e-4 rad/(m/s²) for an 8 cm rod with foam fins on a 20 Hz spring, so 1 g
//! across a rod is ~9 mrad, what 0.75 m/s of airflow gives at c = 0.016. Across the guard
//! rods the vertical specific force (the thrust over the mass) varies by a few m/s² in a
//! manoeuvre, and in every rod the lateral one by the drag and touch force over the mass:
//! a few mrad, 0.05–0.1 m/s of airflow at low speed.

use nalgebra::{Vector2, Vector3};

/// Specific force at the point `r_b` of the rigid body \[m/s²\], body FRD, from the specific
/// force `f_b` measured at the body origin (the IMU at the centre of mass):
/// `f_p = f_b + α_b × r_b + ω_b × (ω_b × r_b)` (the rigid-body acceleration of a point;
/// gravity is the same everywhere and cancels). At 0.44 m from the centre of mass a yaw
/// rate of 2 rad/s adds 1.8 m/s², an angular acceleration of 5 rad/s² 2.2 m/s².
#[inline]
pub fn specific_force_at_b(
    f_b: &Vector3<f64>,
    omega_b: &Vector3<f64>,
    alpha_b: &Vector3<f64>,
    r_b: &Vector3<f64>,
) -> Vector3<f64> {
    f_b + alpha_b.cross(r_b) + omega_b.cross(&omega_b.cross(r_b))
}

/// The mass-loading deflection `θ_m = λ (f_s.y, −f_s.x)` \[rad\] of a rod with mass
/// coefficient `lambda` (λ = m₁/k, `whiskers[i].mass_coeff`) for the specific force `f_s` at
/// its pivot in S (see the module docs; added to `eq:whisker_measurement`).
///
/// Specific force along +x_S (the base accelerating along +x_S, or gravity along −x_S)
/// leaves the fins behind: the tip tilts towards −x_S, θ_y < 0 (`eq:from_b_to_theta`:
/// θ_y > 0 tilts it towards +x_S). Along the rod it deflects nothing.
#[inline]
pub fn mass_loading_deflection(f_s: &Vector3<f64>, lambda: f64) -> Vector2<f64> {
    Vector2::new(lambda * f_s.y, -lambda * f_s.x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    /// The front guard whisker of `config/hexarotor.toml`: pivot 0.36 m ahead, rod along
    /// +x_B (z_S = x_B), x_S = −z_B, y_S = y_B.
    fn front_guard() -> (Vector3<f64>, Matrix3<f64>) {
        let r_bs = Matrix3::from_columns(&[
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
        ]);
        (Vector3::new(0.36, 0.0, -0.02), r_bs)
    }

    const G: f64 = 9.80665;
    const LAMBDA: f64 = 9e-4;

    #[test]
    fn gravity_sags_a_horizontal_rod_downwards() {
        // At rest, level: f_b = (0, 0, −g); along x_S = −z_B that is +g, so θ_y = −λ g: the
        // tip tilts towards −x_S = +z_B, down. 9e-4 · 9.80665 = 8.826e-3 rad.
        let (_, r_bs) = front_guard();
        let f_s = r_bs.tr_mul(&Vector3::new(0.0, 0.0, -G));
        assert!((f_s - Vector3::new(G, 0.0, 0.0)).norm() < 1e-12, "{f_s}");
        let th = mass_loading_deflection(&f_s, LAMBDA);
        assert!((th.y + 8.826e-3).abs() < 1e-6 && th.x == 0.0, "{th}");
        // The same rod pointing up (z_S = −z_B): gravity along the rod, no deflection.
        let up = Matrix3::from_columns(&[Vector3::x(), -Vector3::y(), -Vector3::z()]);
        let th = mass_loading_deflection(&up.tr_mul(&Vector3::new(0.0, 0.0, -G)), LAMBDA);
        assert_eq!(th, Vector2::zeros());
    }

    #[test]
    fn the_fins_lag_behind_an_accelerating_base() {
        let (_, r_bs) = front_guard();
        // Level, accelerating 2 m/s² to the right (+y_B = +y_S): relative to the rest
        // reading θ_x = +λ 2: a positive θ_x tilts the tip towards −y_S, to the left.
        let rest = mass_loading_deflection(&r_bs.tr_mul(&Vector3::new(0.0, 0.0, -G)), LAMBDA);
        let f_b = Vector3::new(0.0, 2.0, -G);
        let th = mass_loading_deflection(&r_bs.tr_mul(&f_b), LAMBDA) - rest;
        assert!((th - Vector2::new(1.8e-3, 0.0)).norm() < 1e-12, "{th}");
        // Climbing at 3 m/s² (f_b.z = −(g + 3)): the fins sag 3λ further down.
        let f_b = Vector3::new(0.0, 0.0, -G - 3.0);
        let th = mass_loading_deflection(&r_bs.tr_mul(&f_b), LAMBDA) - rest;
        assert!((th - Vector2::new(0.0, -2.7e-3)).norm() < 1e-12, "{th}");
        // Accelerating forward, along the rod: nothing.
        let f_b = Vector3::new(4.0, 0.0, -G);
        let th = mass_loading_deflection(&r_bs.tr_mul(&f_b), LAMBDA) - rest;
        assert!(th.norm() < 1e-15, "{th}");
    }

    #[test]
    fn rotation_loads_the_pivot_through_its_lever() {
        let (r, r_bs) = front_guard();
        let f0 = Vector3::new(0.0, 0.0, -G);
        // Yaw acceleration 5 rad/s²: the pivot accelerates by α × r = (0, 1.8, 0) (to the
        // right), the fins lag: θ_x = λ 1.8 relative to rest.
        let f = specific_force_at_b(&f0, &Vector3::zeros(), &Vector3::new(0.0, 0.0, 5.0), &r);
        assert!((f - Vector3::new(0.0, 1.8, -G)).norm() < 1e-12, "{f}");
        let th = mass_loading_deflection(&r_bs.tr_mul(&f), LAMBDA)
            - mass_loading_deflection(&r_bs.tr_mul(&f0), LAMBDA);
        assert!((th - Vector2::new(1.62e-3, 0.0)).norm() < 1e-12, "{th}");
        // Yaw rate 2 rad/s: the centripetal −ω² r_xy = (−1.44, 0, 0) is along this rod.
        let f = specific_force_at_b(&f0, &Vector3::new(0.0, 0.0, 2.0), &Vector3::zeros(), &r);
        assert!((f - Vector3::new(-1.44, 0.0, -G)).norm() < 1e-12, "{f}");
        // Roll rate 2 rad/s: the pivot, 0.02 m above the roll axis, accelerates towards it
        // (ω × (ω × r) = (0, 0, 0.08), down), so it feels 0.08 m/s² less gravity across the
        // rod: the rod sags less, θ_y − rest = +λ 0.08.
        let f = specific_force_at_b(&f0, &Vector3::new(2.0, 0.0, 0.0), &Vector3::zeros(), &r);
        assert!(
            (f - Vector3::new(0.0, 0.0, -G + 0.08)).norm() < 1e-12,
            "{f}"
        );
        let th = mass_loading_deflection(&r_bs.tr_mul(&f), LAMBDA)
            - mass_loading_deflection(&r_bs.tr_mul(&f0), LAMBDA);
        assert!(
            (th - Vector2::new(0.0, 0.08 * LAMBDA)).norm() < 1e-15,
            "{th}"
        );
    }

    #[test]
    fn spring_balance_with_the_rod_mass_written_out() {
        // Literal small-angle torque balance: k θ = [m₁ z_S × g_eff]_xy, g_eff = −f_s,
        // with made-up masses and stiffness, for an arbitrary specific force.
        let (m1, k) = (5.48e-6, 6.1e-3);
        let f_s = Vector3::new(1.3, -2.2, -7.0);
        let tau = (Vector3::z() * m1).cross(&(-f_s));
        let th = mass_loading_deflection(&f_s, m1 / k);
        assert!((th * k - tau.xy()).norm() < 1e-18, "{th}");
        // Linear in f and in λ; zero λ is the paper's massless rod.
        assert_eq!(mass_loading_deflection(&f_s, 0.0), Vector2::zeros());
        let two = mass_loading_deflection(&(f_s * 2.0), m1 / k);
        assert!((two - th * 2.0).norm() < 1e-18);
    }
}
