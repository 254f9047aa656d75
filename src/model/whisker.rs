//! The whisker airflow sensor: deflection model `eq:whisker_measurement` and the
//! magnetic-field-to-angle conversion `eq:from_b_to_theta`.

use crate::config::{MagnetPolarity, WhiskerConfig};
use nalgebra::{Matrix3, Vector2, Vector3};

use super::aero::airflow_at_whisker_s;

/// Deflection angles of a whisker from the airflow it feels, `eq:whisker_measurement`:
/// `θ = (ρ/2) c_D K⁻¹ S_xy A |v_s| v_s`.
///
/// With `K = [[0, l k], [−l k, 0]]` (`eq:model:drag_and_spring`), `K⁻¹ = [[0, −1], [1, 0]] / (l k)`,
/// `A = diag(a_xy, a_xy, 0)` and the lumped coefficient `c = ρ c_D a_xy / (2 k l)` of the
/// sensor-identification section this is
/// `θ = c |v_s| [−v_s.y, v_s.x]` (|v_s| is the full 3-D norm; the z component, along the rod,
/// adds no deflection but does enter the dynamic pressure).
///
/// Airflow along +x_S gives `θ_y > 0`; along +y_S gives `θ_x < 0`.
#[inline]
pub fn whisker_deflection(v_s: &Vector3<f64>, coeff: f64) -> Vector2<f64> {
    let k = coeff * v_s.norm();
    Vector2::new(-k * v_s.y, k * v_s.x)
}

/// Largest axial-flow loop gain `−c |v_s| v_s.z` the large-deflection model takes
/// ([`whisker_deflection_tilted`]). At a gain of 1 (airflow along the rod towards the base
/// at `|v_s| = 1/√c`, ≈ 7.9 m/s for c = 0.016) the spring no longer holds the rod up
/// against the drag that the deflection itself creates; the model saturates there.
pub const MAX_AXIAL_GAIN: f64 = 0.9;

/// Deflection angles with the rod's own tilt (issue 7, beyond the paper): the
/// large-deflection equilibrium that `eq:model:drag_and_spring` and
/// `eq:whisker_measurement` linearize.
///
/// The paper balances the spring against the drag torque of a rod that stays along z_S:
/// `K θ = S_xy f` with the torque `l e3 × f`. The deflected rod points along
/// `d(θ) = (θy sinc|θ|, −θx sinc|θ|, cos|θ|)` (a tilt by |θ| about θ/|θ|). The drag of
/// the fins, `f = (ρ/2) c_D a_xy |v_s| (v_s − (v_s·d) d)` for the fins' transverse area
/// (`eq:model:whisker_drag` in the deflected rod's frame; the axial part along d has no
/// lever), then has the torque `l d × f = l (ρ/2) c_D a_xy |v_s| d × v_s`, and the spring
/// balance is, with the same lumped `c` as the paper,
///
/// `θ = c |v_s| [d(θ) × v_s]_xy = c |v_s| (−cos|θ| v_s.y − sinc|θ| v_s.z θx,
///                                         cos|θ| v_s.x − sinc|θ| v_s.z θy)`.
///
/// So θ is parallel to the paper's deflection φ = [`whisker_deflection`] and its size
/// t = |θ| solves `t + g sin t = |φ| cos t` with the axial-flow gain `g = c |v_s| v_s.z`.
/// To first order `θ = φ / (1 + g)`: airflow along the rod towards its base (`v_s.z < 0`,
/// e.g. a guard whisker pointing forward in forward flight) amplifies the deflection,
/// airflow towards the tip stiffens it, by tens of percent at a few m/s; and the lever
/// shortens by cos t (−8 % at 0.4 rad). Without axial airflow and at small angles this is
/// `eq:whisker_measurement`.
///
/// Solved on [0, π/2] (f' = 1 + g cos t + |φ| sin t > 0.1 for `g ≥ −`[`MAX_AXIAL_GAIN`],
/// so the root is unique) by [`tilt_angle`]: the second-order root as the start and one
/// Halley step with a polynomial sine and cosine, a fixed amount of work (deterministic,
/// no allocation, no libm call: this runs for every sigma point and sensor).
#[inline]
pub fn whisker_deflection_tilted(v_s: &Vector3<f64>, coeff: f64) -> Vector2<f64> {
    // `whisker_deflection` written out to share |v_s| with the axial gain.
    let k = coeff * v_s.norm();
    let phi = Vector2::new(-k * v_s.y, k * v_s.x);
    let p = phi.norm();
    if p == 0.0 || !p.is_finite() {
        return phi;
    }
    let g = (k * v_s.z).max(-MAX_AXIAL_GAIN);
    phi * (tilt_angle(p, g) / p)
}

/// The tilt t ∈ [0, π/2] of the large-deflection balance `t + g sin t = p cos t`
/// ([`whisker_deflection_tilted`], for `p > 0`, `g ≥ −`[`MAX_AXIAL_GAIN`]).
///
/// Start: the positive root of the balance to second order in t,
/// `(1 + g) t + (p/2) t² = p`, i.e. `t₀ = 2p / ((1 + g) + √((1 + g)² + 2p²))` (≤ √2, so
/// inside the interval). Then one Halley step `t ← t − 2 f f' / (2 f'² − f f'')` (cubically
/// convergent): for p ≤ 1 rad the error is ≤ 5e-6 rad for g ≥ −0.5 (airflow along the rod
/// towards the base up to 5.6 m/s at c = 0.016), ≤ 1e-4 rad for g ≥ −0.7 and ≤ 5e-3 rad at
/// the clamp g = −0.9, against a whisker's angle noise of ~0.01 rad. (A second step gives
/// 2e-13 rad but costs as much again, for every sigma point and sensor.)
#[inline]
pub fn tilt_angle(p: f64, g: f64) -> f64 {
    let half_pi = std::f64::consts::FRAC_PI_2;
    let a = 1.0 + g;
    let t = 2.0 * p / (a + (a * a + 2.0 * p * p).sqrt());
    let (s, c) = sin_cos_quadrant(t);
    let f = t + g * s - p * c;
    let df = 1.0 + g * c + p * s;
    let ddf = p * c - g * s;
    (t - 2.0 * f * df / (2.0 * df * df - f * ddf)).clamp(0.0, half_pi)
}

/// `(sin t, cos t)` for t ∈ [0, π/2] by their Taylor series to t¹³ and t¹² (truncation
/// error ≤ (π/2)¹⁴/14! = 7e-9, below [`tilt_angle`]'s own; 1e-13 at t ≤ 0.5), in nested
/// (Horner) form on u = t²: `sin t = t (1 − u/(2·3) (1 − u/(4·5) (…)))`,
/// `cos t = 1 − u/(1·2) (1 − u/(3·4) (…))`.
#[inline]
fn sin_cos_quadrant(t: f64) -> (f64, f64) {
    /// 1 / ((2k)(2k + 1)) and 1 / ((2k − 1)(2k)) for k = 6 … 1, innermost first.
    const SIN: [f64; 6] = [
        1.0 / 156.0,
        1.0 / 110.0,
        1.0 / 72.0,
        1.0 / 42.0,
        1.0 / 20.0,
        1.0 / 6.0,
    ];
    const COS: [f64; 6] = [
        1.0 / 132.0,
        1.0 / 90.0,
        1.0 / 56.0,
        1.0 / 30.0,
        1.0 / 12.0,
        1.0 / 2.0,
    ];
    let u = t * t;
    let (mut s, mut c) = (1.0, 1.0);
    for k in 0..6 {
        s = 1.0 - u * SIN[k] * s;
        c = 1.0 - u * COS[k] * c;
    }
    (t * s, c)
}

/// The lumped coefficient from one observed deflection and the airflow that caused it, the
/// identification formula of the sensor-identification section:
/// `c = |θ| / (|v_s| |[[0, −1, 0], [1, 0, 0]] v_s|)`.
///
/// `None` when the airflow has no component across the rod (the formula is 0/0 there).
pub fn lumped_coefficient(theta: &Vector2<f64>, v_s: &Vector3<f64>) -> Option<f64> {
    let across = Vector2::new(-v_s.y, v_s.x).norm();
    let denom = v_s.norm() * across;
    (denom > 1e-12 && theta.iter().all(|x| x.is_finite())).then(|| theta.norm() / denom)
}

/// Why a magnetic field reading cannot be turned into angles.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FieldError {
    /// A component is NaN or infinite.
    #[error("magnetic field has a non-finite component")]
    NonFinite,
    /// The field is (numerically) zero: no magnet seen, the angles are undefined.
    #[error("magnetic field is zero: no magnet in view")]
    Zero,
    /// The (polarity-corrected) axial field points away from the rod: the deflection would
    /// exceed 90°, or the configured polarity is wrong.
    #[error("axial field b_z = {bz} has the wrong sign for the configured polarity")]
    WrongPolarity {
        /// The polarity-corrected axial component \[same unit as the input\].
        bz: f64,
    },
}

/// Deflection angles from the measured magnetic field, `eq:from_b_to_theta`:
/// `θ_x = −atan(b_y / b_z)`, `θ_y = atan(b_x / b_z)`, using `−b` for a south-pole-up
/// magnet.
///
/// Computed as `−atan2(b_y, b_z)` and `atan2(b_x, b_z)`, identical for `b_z > 0` and
/// defined at `b_z → 0`. A corrected `b_z ≤ 0` (deflection ≥ 90°, or wrong polarity in the
/// configuration) is an error. The unit of `b` does not matter.
pub fn field_to_angles(
    b: &Vector3<f64>,
    polarity: MagnetPolarity,
) -> Result<Vector2<f64>, FieldError> {
    if !b.iter().all(|x| x.is_finite()) {
        return Err(FieldError::NonFinite);
    }
    if b.norm() == 0.0 {
        return Err(FieldError::Zero);
    }
    let b = b * polarity.sign();
    if b.z <= 0.0 {
        return Err(FieldError::WrongPolarity { bz: b.z });
    }
    Ok(Vector2::new(-b.y.atan2(b.z), b.x.atan2(b.z)))
}

/// The Earth's magnetic field in a whisker chip's axes \[same unit as `earth_w`\] (issue 7,
/// beyond the paper), for the vehicle attitude `q_wb` (body → world) and the sensor
/// rotation `r_bs` (S → B).
///
/// `eq:from_b_to_theta` assumes the chip sees the magnet only. The magnet hangs below the
/// spring's pivot and swings opposite to the rod, so the field at the chip turns away from
/// the tilt: the chip is mounted turned by 180° about the rod (chip x, y = −x_S, −y_S, chip
/// z = z_S) for `eq:from_b_to_theta` to give the rod's angles in S. In those axes the Earth's
/// field is `diag(−1, −1, 1) R_B^Sᵀ R_W^Bᵀ b_E,w`; subtracting it from the reading (before
/// the polarity flip) leaves the magnet's field.
#[inline]
pub fn earth_field_chip_ut(
    q_wb: &nalgebra::UnitQuaternion<f64>,
    r_bs: &Matrix3<f64>,
    earth_w: &Vector3<f64>,
) -> Vector3<f64> {
    let e_s = r_bs.tr_mul(&q_wb.inverse_transform_vector(earth_w));
    Vector3::new(-e_s.x, -e_s.y, e_s.z)
}

/// Pose and coefficient of one whisker, precomputed from its configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WhiskerGeometry {
    /// Sensor base position in body FRD, `r_s_b` \[m\].
    pub r_s_b: Vector3<f64>,
    /// Where the sensor's airflow is evaluated, body FRD \[m\]: the fins' centre of
    /// pressure `r_s_b + rod_length · z_S` (`whiskers[i].rod_length`; the pivot for 0, the
    /// paper).
    pub r_air_b: Vector3<f64>,
    /// Rotation matrix S → B (`R_B^S`).
    pub r_bs: Matrix3<f64>,
    /// Lumped coefficient c_i \[rad/(m/s)²\].
    pub coeff: f64,
    /// Propeller-wash coefficient κ_i \[(m/s)/√N\] ([`super::prop_wash_b`]; 0: none).
    pub wash: f64,
    /// Magnet polarity.
    pub magnet: MagnetPolarity,
    /// Large-deflection equilibrium ([`whisker_deflection_tilted`], issue 7) instead of
    /// the paper's small-angle `eq:whisker_measurement`.
    pub large_deflection: bool,
}

impl WhiskerGeometry {
    /// Geometry of a validated whisker configuration (`None` if its rotation is invalid,
    /// which validation rules out).
    pub fn from_config(w: &WhiskerConfig) -> Option<Self> {
        let q = w.rotation.to_rotation().ok()?;
        let r_s_b = Vector3::from(w.position_b);
        Some(Self {
            r_s_b,
            r_air_b: r_s_b + q * Vector3::z() * w.rod_length,
            r_bs: *q.to_rotation_matrix().matrix(),
            coeff: w.coeff,
            wash: w.wash_coeff,
            magnet: w.magnet,
            large_deflection: false,
        })
    }

    /// [`Self::from_config`] with the whisker-model options of the filter
    /// (`filter.whisker_model`).
    pub fn from_configs(w: &WhiskerConfig, m: &crate::config::WhiskerModelConfig) -> Option<Self> {
        Self::from_config(w).map(|g| Self {
            large_deflection: m.large_deflection,
            ..g
        })
    }

    /// The deflection for the airflow `v_s` in S: `eq:whisker_measurement`, or
    /// [`whisker_deflection_tilted`] with `large_deflection`.
    #[inline]
    pub fn deflection_s(&self, v_s: &Vector3<f64>) -> Vector2<f64> {
        if self.large_deflection {
            whisker_deflection_tilted(v_s, self.coeff)
        } else {
            whisker_deflection(v_s, self.coeff)
        }
    }

    /// Predicted deflection from the body airflow and angular rate:
    /// `eq:rel_airflow_whisker_in_whisker_frame` (at the fins, [`Self::r_air_b`]) then `eq:whisker_measurement` (or its
    /// large-deflection form, [`Self::deflection_s`]).
    #[inline]
    pub fn deflection(&self, v_inf_b: &Vector3<f64>, omega_b: &Vector3<f64>) -> Vector2<f64> {
        let v_s = airflow_at_whisker_s(v_inf_b, omega_b, &self.r_air_b, &self.r_bs);
        self.deflection_s(&v_s)
    }

    /// Predicted deflection with the propeller wash (issue 7), extending
    /// `eq:rel_airflow_whisker_in_whisker_frame` by the induced velocity at the sensor:
    /// `v_s = R_B^Sᵀ (v_inf_b − ω_b × r_s_b + v_wash_b)`, `v_wash_b = κ_i √(T/n) e3_B`
    /// ([`super::prop_wash_b`] with all n rotors at the mean thrust T/n), then
    /// `eq:whisker_measurement`. `thrust_per_rotor` is the real thrust per rotor T/n \[N\].
    #[inline]
    pub fn deflection_in_wash(
        &self,
        v_inf_b: &Vector3<f64>,
        omega_b: &Vector3<f64>,
        thrust_per_rotor: f64,
    ) -> Vector2<f64> {
        let wash = super::prop_wash_b(self.wash, &[thrust_per_rotor]);
        self.deflection(&(v_inf_b + wash), omega_b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The front guard whisker: rod along +x_B, x_S along −z_B, c = 0.016.
    fn front_guard(wash: f64, large_deflection: bool) -> WhiskerGeometry {
        WhiskerGeometry {
            r_s_b: Vector3::new(0.36, 0.0, -0.02),
            r_air_b: Vector3::new(0.36, 0.0, -0.02),
            r_bs: Matrix3::from_columns(&[
                Vector3::new(0.0, 0.0, -1.0),
                Vector3::new(0.0, 1.0, 0.0),
                Vector3::new(1.0, 0.0, 0.0),
            ]),
            coeff: 0.016,
            wash,
            magnet: MagnetPolarity::NorthUp,
            large_deflection,
        }
    }

    #[test]
    fn deflection_sign_follows_k() {
        // Airflow along +x_S: the drag pushes the fins towards +x, i.e. a rotation about +y.
        let th = whisker_deflection(&Vector3::new(4.0, 0.0, 0.0), 0.02);
        assert!((th - Vector2::new(0.0, 0.32)).norm() < 1e-12, "{th}");
        // Along +y_S: rotation about −x.
        let th = whisker_deflection(&Vector3::new(0.0, 2.0, 0.0), 0.02);
        assert!((th - Vector2::new(-0.08, 0.0)).norm() < 1e-12, "{th}");
        // Along the rod: no deflection.
        assert_eq!(
            whisker_deflection(&Vector3::new(0.0, 0.0, 5.0), 0.02),
            Vector2::zeros()
        );
        // Quadratic in speed.
        let a = whisker_deflection(&Vector3::new(1.0, 1.0, 0.0), 0.02);
        let b = whisker_deflection(&Vector3::new(2.0, 2.0, 0.0), 0.02);
        assert!((b - 4.0 * a).norm() < 1e-12);
    }

    #[test]
    fn deflection_equals_k_inverse_s_a_form() {
        // Literal eq:whisker_measurement with made-up physical constants.
        let (rho, cd, a_xy, k, l) = (1.225, 1.1, 3e-4, 0.02, 0.05);
        let kmat = nalgebra::Matrix2::new(0.0, l * k, -l * k, 0.0);
        let s = nalgebra::Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        let a = Matrix3::from_diagonal(&Vector3::new(a_xy, a_xy, 0.0));
        let v = Vector3::new(1.3, -2.1, 0.7);
        let literal = kmat.try_inverse().unwrap() * s * a * v * (rho / 2.0 * cd * v.norm());
        let c = rho / 2.0 * cd * a_xy / (k * l);
        assert!((whisker_deflection(&v, c) - literal).norm() < 1e-12);
        // And the identification formula recovers c.
        let c_back = lumped_coefficient(&literal, &v).unwrap();
        assert!((c_back - c).abs() < 1e-12 * c);
        assert_eq!(
            lumped_coefficient(&literal, &Vector3::new(0.0, 0.0, 3.0)),
            None
        );
    }

    #[test]
    fn wash_adds_downward_airflow_before_the_sensor_rotation() {
        // A guard whisker: rod along +x_B, x_S along −z_B. In still air at hover (no
        // rotation) the wash κ √(T/n) e3_B is airflow along −x_S: θ_y = −c w².
        let g = front_guard(0.3, false);
        let w = 0.3 * 2.25f64.sqrt();
        let th = g.deflection_in_wash(&Vector3::zeros(), &Vector3::zeros(), 2.25);
        assert!(
            (th - Vector2::new(0.0, -0.016 * w * w)).norm() < 1e-12,
            "{th}"
        );
        // Without wash it is the paper's model.
        let v = Vector3::new(1.0, -0.5, 0.2);
        let no = WhiskerGeometry { wash: 0.0, ..g };
        assert_eq!(
            no.deflection_in_wash(&v, &Vector3::zeros(), 2.25),
            no.deflection(&v, &Vector3::zeros())
        );
        // The wash equals an airflow at the CoM of the same body-frame value.
        let with = g.deflection_in_wash(&v, &Vector3::zeros(), 2.25);
        let same = no.deflection(&(v + Vector3::new(0.0, 0.0, w)), &Vector3::zeros());
        assert!((with - same).norm() < 1e-15);
    }

    /// The large-deflection equilibrium written out independently: the rod direction of a
    /// tilt θ and the torque balance θ = c |v| [d(θ) × v]_xy.
    fn equilibrium_residual(theta: &Vector2<f64>, v: &Vector3<f64>, c: f64) -> f64 {
        let rot = nalgebra::Rotation3::new(Vector3::new(theta.x, theta.y, 0.0));
        let d = rot * Vector3::z();
        let tau = d.cross(v) * (c * v.norm());
        (theta - Vector2::new(tau.x, tau.y)).norm()
    }

    #[test]
    fn large_deflection_solves_the_tilted_rod_balance() {
        let c = 0.016;
        for v in [
            Vector3::new(5.5, 0.0, 0.0),
            Vector3::new(1.3, -2.1, 0.7),
            Vector3::new(-0.3, 0.2, -4.0),
            Vector3::new(3.0, 3.0, 2.5),
            Vector3::new(0.0, -4.5, -3.0),
        ] {
            let th = whisker_deflection_tilted(&v, c);
            // One Halley step ([`tilt_angle`]): the balance to within 1e-6 rad in this range.
            let r = equilibrium_residual(&th, &v, c);
            assert!(r < 1e-6, "{v}: residual {r}");
            // Parallel to the paper's deflection.
            let phi = whisker_deflection(&v, c);
            assert!((th.x * phi.y - th.y * phi.x).abs() < 1e-14 && th.dot(&phi) > 0.0);
        }
        // No deflection without transverse airflow.
        assert_eq!(
            whisker_deflection_tilted(&Vector3::new(0.0, 0.0, -6.0), c),
            Vector2::zeros()
        );
    }

    #[test]
    fn polynomial_sine_and_cosine_on_the_quadrant() {
        for i in 0..=1000 {
            let t = std::f64::consts::FRAC_PI_2 * f64::from(i) / 1000.0;
            let (s, c) = sin_cos_quadrant(t);
            let tol = if t <= 0.5 { 1e-13 } else { 7e-9 };
            assert!((s - t.sin()).abs() < tol, "sin {t}: {s}");
            assert!((c - t.cos()).abs() < tol, "cos {t}: {c}");
        }
    }

    #[test]
    fn tilt_angle_solves_the_balance_over_the_operating_range() {
        // p up to 1 rad of small-angle deflection, g over [−0.9, 1]: the root against 60
        // plain Newton steps with libm.
        for i in 1..=100 {
            let p = f64::from(i) / 100.0;
            for j in 0..=95 {
                let g = -0.9 + f64::from(j) / 50.0;
                let t = tilt_angle(p, g);
                let mut r = p / (1.0 + g);
                for _ in 0..60 {
                    let (s, c) = r.sin_cos();
                    r = (r - (r + g * s - p * c) / (1.0 + g * c + p * s))
                        .clamp(0.0, std::f64::consts::FRAC_PI_2);
                }
                let tol = if g >= -0.5 {
                    5e-6
                } else if g >= -0.7 {
                    1e-4
                } else {
                    5e-3
                };
                assert!((t - r).abs() < tol, "p {p} g {g}: {t} vs {r}");
            }
        }
    }

    #[test]
    fn large_deflection_magnitudes_against_the_paper() {
        let c = 0.016;
        // Small angles, no axial airflow: the paper's model (cos 0.016 = 1 − 1.3e-4).
        let v = Vector3::new(1.0, 0.0, 0.0);
        let (th, phi) = (whisker_deflection_tilted(&v, c), whisker_deflection(&v, c));
        assert!((th.y / phi.y - 1.0).abs() < 2e-4, "{th} vs {phi}");
        // 5.5 m/s across the rod: φ = 0.484 rad, the shortened lever gives t = φ cos t,
        // t = 0.4384 (9.4 % below the paper's model).
        let th = whisker_deflection_tilted(&Vector3::new(5.5, 0.0, 0.0), c);
        assert!((th.y - 0.4384).abs() < 5e-4 && th.x.abs() < 1e-15, "{th}");
        // 1 m/s across, 4 m/s along the rod: the axial gain g = c |v| v_z = ∓0.264 makes the
        // deflection 1/(1 + g) of the paper's, ×1.36 towards the base, ×0.79 towards the tip.
        let across = Vector3::new(1.0, 0.0, 0.0);
        let phi = whisker_deflection(&(across + Vector3::new(0.0, 0.0, 4.0)), c).y;
        let g = c * 17f64.sqrt() * 4.0;
        let to_base = whisker_deflection_tilted(&(across - Vector3::new(0.0, 0.0, 4.0)), c).y;
        let to_tip = whisker_deflection_tilted(&(across + Vector3::new(0.0, 0.0, 4.0)), c).y;
        assert!(
            (to_base / phi - 1.0 / (1.0 - g)).abs() < 0.01,
            "{}",
            to_base / phi
        );
        assert!(
            (to_tip / phi - 1.0 / (1.0 + g)).abs() < 0.01,
            "{}",
            to_tip / phi
        );
        assert!(to_base / phi > 1.35 && to_tip / phi < 0.80);
        // Beyond the divergence speed the model saturates: finite, below π/2.
        let th = whisker_deflection_tilted(&Vector3::new(1.0, 0.0, -12.0), c);
        assert!(th.iter().all(|x| x.is_finite()) && th.norm() <= std::f64::consts::FRAC_PI_2);
    }

    #[test]
    fn large_deflection_of_a_forward_guard_whisker_in_forward_flight() {
        // The front guard whisker (rod along +x_B, x_S along −z_B) flying forward at 4 m/s
        // with 0.3 m/s of downward airflow at the fins: the airflow runs along the rod
        // towards the base and amplifies the (negative) θ_y the downflow causes.
        let g = front_guard(0.0, true);
        let v_inf_b = Vector3::new(-4.0, 0.0, 0.3);
        let tilted = g.deflection(&v_inf_b, &Vector3::zeros());
        let paper = WhiskerGeometry {
            large_deflection: false,
            ..g
        }
        .deflection(&v_inf_b, &Vector3::zeros());
        // Paper: θ_y = c |v| v_s.x = 0.016 · 4.011 · (−0.3) = −0.01925 rad.
        assert!(
            (paper.y + 0.01925).abs() < 1e-5 && paper.x.abs() < 1e-15,
            "{paper}"
        );
        // Large deflection: ÷ (1 − 0.016 · 4.011 · 4) = ÷ 0.743.
        assert!(
            (tilted.y / paper.y - 1.0 / 0.7433).abs() < 0.005,
            "{tilted}"
        );
        assert!(tilted.x.abs() < 1e-15);
    }

    #[test]
    fn rotation_airflow_is_taken_at_the_fins() {
        // The front guard whisker (pivot 0.36 m ahead, rod along +x_B, 0.08 m to the fins;
        // x_S = −z_B, y_S = y_B) yawing at 2 rad/s in still air: the fins move at
        // ω × r = (0, 2 · 0.44, 0), the air flows past them at −0.88 m/s along y_S, and
        // θx = −c |v| v_s.y = c · 0.88² (the pivot's lever would give c · 0.72²).
        let toml = include_str!("../../config/hexarotor.toml");
        let cfg = crate::config::Config::from_toml_str(toml, "h.toml").unwrap();
        let mut w = cfg.whiskers[1].clone();
        w.rod_length = 0.08;
        let g = WhiskerGeometry::from_config(&w).unwrap();
        assert!(
            (g.r_air_b - Vector3::new(0.44, 0.0, -0.02)).norm() < 1e-12,
            "{}",
            g.r_air_b
        );
        let omega = Vector3::new(0.0, 0.0, 2.0);
        let th = g.deflection(&Vector3::zeros(), &omega);
        let c = w.coeff;
        assert!(
            (th - Vector2::new(c * 0.88 * 0.88, 0.0)).norm() < 1e-6 * c,
            "{th}"
        );
        w.rod_length = 0.0;
        let at_pivot = WhiskerGeometry::from_config(&w).unwrap();
        let th = at_pivot.deflection(&Vector3::zeros(), &omega);
        assert!(
            (th - Vector2::new(c * 0.72 * 0.72, 0.0)).norm() < 1e-6 * c,
            "{th}"
        );
    }

    #[test]
    fn field_to_angles_signs_and_polarity() {
        // eq:from_b_to_theta, north pole up: θ_y = atan(b_x / b_z), θ_x = −atan(b_y / b_z).
        let b = Vector3::new(0.2, 0.0, 1.0);
        let th = field_to_angles(&b, MagnetPolarity::NorthUp).unwrap();
        assert!((th - Vector2::new(0.0, 0.2f64.atan())).norm() < 1e-12);
        let b = Vector3::new(0.0, 0.3, 1.0);
        let th = field_to_angles(&b, MagnetPolarity::NorthUp).unwrap();
        assert!((th - Vector2::new(-(0.3f64.atan()), 0.0)).norm() < 1e-12);
        // South up: the chip sees −b; the same physical deflection gives the same angles.
        let th_s = field_to_angles(&-b, MagnetPolarity::SouthUp).unwrap();
        assert!((th_s - th).norm() < 1e-12);
        // Wrong polarity configured: error, not a 180° flip.
        assert_eq!(
            field_to_angles(&-b, MagnetPolarity::NorthUp),
            Err(FieldError::WrongPolarity { bz: -1.0 })
        );
        assert_eq!(
            field_to_angles(&Vector3::new(f64::NAN, 0.0, 1.0), MagnetPolarity::NorthUp),
            Err(FieldError::NonFinite)
        );
        assert_eq!(
            field_to_angles(&Vector3::zeros(), MagnetPolarity::NorthUp),
            Err(FieldError::Zero)
        );
        // Near 90°: finite, close to ±π/2.
        let th = field_to_angles(&Vector3::new(1.0, 0.0, 1e-12), MagnetPolarity::NorthUp).unwrap();
        assert!((th.y - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }

    #[test]
    fn round_trip_angles_to_field_and_back() {
        for &(tx, ty) in &[(0.1, -0.2), (-0.35, 0.05), (0.0, 0.0)] {
            // A field consistent with eq:from_b_to_theta: b ∝ (tan θ_y, −tan θ_x, 1).
            let b = Vector3::new(f64::tan(ty), -f64::tan(tx), 1.0) * 37.0;
            let th = field_to_angles(&b, MagnetPolarity::NorthUp).unwrap();
            assert!((th - Vector2::new(tx, ty)).norm() < 1e-12);
        }
    }
}
