//! Propeller wash at a whisker (issue 7, beyond the paper).
//!
//! The paper's whisker model `eq:whisker_measurement` sees only the relative airflow of
//! `eq:rel_airflow_whisker_in_whisker_frame`. A sensor on a propeller guard also sits in
//! the rotors' induced flow. Momentum theory gives an induced velocity `√(T / (2 ρ A))`
//! along the rotor axis, so the wash at sensor `i` is modelled as
//!
//! `v_wash_b = κ_i · mean_j √T_j · e3_B`
//!
//! (body FRD, `+z_B` = downwards, the direction the rotors push air), with one lumped
//! coefficient `κ_i` [(m/s)/√N] per sensor that absorbs `1/√(2ρA)` and how much of the
//! nearby rotors' stream reaches the fins. The wash adds to the relative airflow at the
//! sensor before `eq:rel_airflow_whisker_in_whisker_frame` rotates it into S:
//! `v_inf_s = R_B^Sᵀ (v_inf_b − ω_b × r_s_b + v_wash_b)`.
//! `κ_i` is identified by `whiskerd sysid whiskers` (hover segments).
//!
//! The filter evaluates it at the mean thrust per rotor (the held `f_cmd` times the thrust
//! scale, over n): equal thrusts. Issue 7 asks for the *nearby* rotors' thrust; measured on
//! the simulated airframe (2026-12-13, hil's truth weighting each rotor's slipstream by where
//! the fins are), replacing the per-rotor thrusts by their mean √T changes the wash at a guard
//! whisker by 0.001 m/s RMS in the four-phase experiment (the rotors' √T within 3 % of each
//! other in steady wind and pull) and 0.007 m/s RMS in the joystick flight, against
//! 0.04–0.05 m/s from a 15 % error of κ_i and 0.1–0.2 m/s of vertical-wind error: not worth
//! carrying per-rotor thrusts through `ControlInput` on this airframe.

use nalgebra::Vector3;

/// Propeller wash at a sensor in body FRD [m/s] for the rotor thrusts `rotor_thrust` [N]
/// and the sensor's wash coefficient `kappa` [(m/s)/√N]: `κ · mean_j √max(T_j, 0) · e3_B`.
/// Zero for an empty thrust slice.
#[inline]
pub fn prop_wash_b(kappa: f64, rotor_thrust: &[f64]) -> Vector3<f64> {
    if rotor_thrust.is_empty() {
        return Vector3::zeros();
    }
    let m = rotor_thrust.iter().map(|t| t.max(0.0).sqrt()).sum::<f64>() / rotor_thrust.len() as f64;
    Vector3::new(0.0, 0.0, kappa * m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wash_grows_with_root_thrust_along_body_down() {
        // Six rotors at 2.25 N each: mean √T = 1.5, κ = 0.4 → 0.6 m/s downwards.
        let w = prop_wash_b(0.4, &[2.25; 6]);
        assert!((w - Vector3::new(0.0, 0.0, 0.6)).norm() < 1e-12, "{w}");
        // Quadrupling the thrust doubles the wash.
        let w4 = prop_wash_b(0.4, &[9.0; 6]);
        assert!((w4.z - 1.2).abs() < 1e-12);
        // Negative thrust (numerical) counts as zero; mean over rotors.
        let w = prop_wash_b(1.0, &[4.0, -1.0]);
        assert!((w.z - 1.0).abs() < 1e-12);
        assert_eq!(prop_wash_b(1.0, &[]), Vector3::zeros());
    }
}
