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

/// Pose and coefficient of one whisker, precomputed from its configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WhiskerGeometry {
    /// Sensor base position in body FRD, `r_s_b` \[m\].
    pub r_s_b: Vector3<f64>,
    /// Rotation matrix S → B (`R_B^S`).
    pub r_bs: Matrix3<f64>,
    /// Lumped coefficient c_i \[rad/(m/s)²\].
    pub coeff: f64,
    /// Propeller-wash coefficient κ_i \[(m/s)/√N\] ([`super::prop_wash_b`]; 0: none).
    pub wash: f64,
    /// Magnet polarity.
    pub magnet: MagnetPolarity,
}

impl WhiskerGeometry {
    /// Geometry of a validated whisker configuration (`None` if its rotation is invalid,
    /// which validation rules out).
    pub fn from_config(w: &WhiskerConfig) -> Option<Self> {
        let q = w.rotation.to_rotation().ok()?;
        Some(Self {
            r_s_b: Vector3::from(w.position_b),
            r_bs: *q.to_rotation_matrix().matrix(),
            coeff: w.coeff,
            wash: w.wash_coeff,
            magnet: w.magnet,
        })
    }

    /// Predicted deflection from the body airflow and angular rate:
    /// `eq:rel_airflow_whisker_in_whisker_frame` then `eq:whisker_measurement`.
    #[inline]
    pub fn deflection(&self, v_inf_b: &Vector3<f64>, omega_b: &Vector3<f64>) -> Vector2<f64> {
        let v_s = airflow_at_whisker_s(v_inf_b, omega_b, &self.r_s_b, &self.r_bs);
        whisker_deflection(&v_s, self.coeff)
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
        let g = WhiskerGeometry {
            r_s_b: Vector3::new(0.36, 0.0, -0.02),
            r_bs: Matrix3::from_columns(&[
                Vector3::new(0.0, 0.0, -1.0),
                Vector3::new(0.0, 1.0, 0.0),
                Vector3::new(1.0, 0.0, 0.0),
            ]),
            coeff: 0.016,
            wash: 0.3,
            magnet: MagnetPolarity::NorthUp,
        };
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
