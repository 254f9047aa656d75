//! Rotors: thrust curve, throttle → rotor speed map and the first-order motor lag.
//!
//! The truth model of one rotor: rotor speed ω (normalized here as n = ω/ω_max ∈ [0, 1])
//! follows the commanded steady-state speed through a first-order lag with time constant
//! τ_m; thrust and the reaction (yaw) torque are both ∝ ω²:
//!
//! ```text
//!   τ_m ṅ = n_ss(u) − n,        T = T_max n²,        τ_yaw = ± k_m T  (about z_B)
//! ```
//!
//! The steady-state map is chosen so that in steady state the thrust follows the PX4
//! `THR_MDL_FAC`-style curve of the vehicle config, `T(u) = T_max ((1 − f) u + f u²)`,
//! i.e. `n_ss(u) = sqrt((1 − f) u + f u²)`. The truth may use a different `T_max` (a
//! thrust-scale error, issue 7) and a different shape `f` than the config the controller
//! and the estimator believe in. Throttle is saturated to [0, 1].

/// The thrust curve shape `c(u) = (1 − f) u + f u²` on saturated throttle u ∈ [0, 1].
pub fn thrust_curve(u: f64, f: f64) -> f64 {
    let u = saturate_throttle(u);
    (1.0 - f) * u + f * u * u
}

/// Inverse of [`thrust_curve`]: the throttle giving a thrust fraction `x` ∈ [0, 1].
pub fn thrust_curve_inverse(x: f64, f: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.0 {
        return 0.0;
    }
    if f < 1e-9 {
        return x;
    }
    // f u² + (1 − f) u − x = 0, positive root written to avoid cancellation.
    let b = 1.0 - f;
    let u = 2.0 * x / (b + (b * b + 4.0 * f * x).sqrt());
    u.clamp(0.0, 1.0)
}

/// Saturates a throttle command to [0, 1]; NaN (a broken command) becomes 0 (motor off).
pub fn saturate_throttle(u: f64) -> f64 {
    if u.is_nan() {
        0.0
    } else {
        u.clamp(0.0, 1.0)
    }
}

/// The normalized steady-state rotor speed n_ss(u) = sqrt(c(u)).
pub fn steady_speed(u: f64, f: f64) -> f64 {
    thrust_curve(u, f).max(0.0).sqrt()
}

/// PWM pulse width [µs] for a normalized throttle, linear over the rotor's range.
pub fn throttle_to_pwm(u: f64, pwm_min: u16, pwm_max: u16) -> u16 {
    let u = saturate_throttle(u);
    let w = f64::from(pwm_min) + u * f64::from(pwm_max - pwm_min);
    w.round() as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curve_inverse_round_trip() {
        for &f in &[0.0, 0.3, 0.5, 1.0] {
            for i in 0..=100 {
                let u = i as f64 / 100.0;
                let x = thrust_curve(u, f);
                let back = thrust_curve_inverse(x, f);
                assert!((back - u).abs() < 1e-12, "f {f} u {u} back {back}");
            }
        }
        assert_eq!(thrust_curve(0.5, 0.5), 0.375);
        assert_eq!(thrust_curve(1.7, 0.5), 1.0);
        assert_eq!(thrust_curve(-0.2, 0.5), 0.0);
    }

    #[test]
    fn pwm_mapping() {
        assert_eq!(throttle_to_pwm(0.0, 1000, 2000), 1000);
        assert_eq!(throttle_to_pwm(1.0, 1000, 2000), 2000);
        assert_eq!(throttle_to_pwm(0.4567, 1000, 2000), 1457);
        assert_eq!(throttle_to_pwm(f64::NAN, 1100, 1900), 1100);
        assert_eq!(throttle_to_pwm(3.0, 1100, 1900), 1900);
    }

    #[test]
    fn steady_speed_gives_curve_thrust() {
        let f = 0.5;
        let u = 0.6;
        let n = steady_speed(u, f);
        assert!((n * n - thrust_curve(u, f)).abs() < 1e-15);
    }
}
