//! The filter state of `eq:ukf_state` and its error-state layout — the ONE place that
//! defines which index is what.
//!
//! Nominal state (21 values): `p_w`, `q_wb` (unit quaternion, 4), `v_w`, `omega_b`,
//! `f_touch_w`, `v_wind_w` (`eq:ukf_state`) and, beyond the paper (issue 7), the thrust
//! scale `thrust_scale` (real thrust = s × the configured rotor curve) and the wind's
//! fall-off across the airframe `wind_falloff` ([`crate::model::wind_falloff_factor`]).
//! Error state (20 values): the same with the attitude replaced by the 3-parameter GRP
//! error `δp` on the body side (see [`super::attitude`]).
//!
//! To add a state: add a field to [`State`], an index range in [`idx`], grow [`N_ERR`],
//! extend [`State::boxplus`] / [`State::boxminus`], and give it a process-noise density and
//! an initial σ in [`process_noise_density`] and [`initial_variance`]. Nothing else indexes
//! the state by number.

use super::attitude::{attitude_difference, grp_to_quat};
use crate::config::FilterConfig;
use nalgebra::{SMatrix, SVector, UnitQuaternion, Vector3};

/// Dimension of the error state.
pub const N_ERR: usize = 20;
/// Number of sigma points of the error state, 2 N_ERR + 1.
pub const N_SIGMA: usize = 2 * N_ERR + 1;
/// Number of values of the nominal state (the quaternion has 4).
pub const N_NOMINAL: usize = 21;

/// Start index of each 3-vector block (and of the scalar thrust scale) in the error state.
///
/// The rotational blocks come first on purpose: the Cholesky factor of P is lower
/// triangular, so the sigma points spread along the later columns leave attitude and
/// angular rate at the mean, and since the rotational dynamics depend on nothing else
/// the prediction integrates them once for all those points
/// ([`super::propagate::ProcessModel`]). Correctness does not depend on the order.
pub mod idx {
    /// Attitude error `δp` (GRP, body side) \[rad for small errors\].
    pub const ATT: usize = 0;
    /// Angular rate `omega_b` \[rad/s\].
    pub const OMEGA: usize = 3;
    /// Position `p_w` \[m\].
    pub const P: usize = 6;
    /// Velocity `v_w` \[m/s\].
    pub const V: usize = 9;
    /// Interaction force `f_touch_w` \[N\].
    pub const F_TOUCH: usize = 12;
    /// Wind `v_wind_w` \[m/s\].
    pub const V_WIND: usize = 15;
    /// Thrust scale `s` \[-\] (a scalar, issue 7).
    pub const THRUST_SCALE: usize = 18;
    /// The wind's fall-off across the airframe `k` \[1/m²\] (a scalar, issue 7).
    pub const WIND_FALLOFF: usize = 19;

    /// Width of the block that starts at `start`: 1 for the scalars, 3 otherwise.
    #[inline]
    pub const fn width(start: usize) -> usize {
        if start >= THRUST_SCALE {
            1
        } else {
            3
        }
    }
}

/// Error-state vector.
pub type ErrorVector = SVector<f64, N_ERR>;
/// Error-state covariance.
pub type Covariance = SMatrix<f64, N_ERR, N_ERR>;

/// The nominal state of `eq:ukf_state` (NED/FRD).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Position in NED \[m\].
    pub p_w: Vector3<f64>,
    /// Attitude, Hamilton body → world.
    pub q_wb: UnitQuaternion<f64>,
    /// Velocity in NED \[m/s\].
    pub v_w: Vector3<f64>,
    /// Angular rate in FRD \[rad/s\].
    pub omega_b: Vector3<f64>,
    /// Interaction force in NED \[N\].
    pub f_touch_w: Vector3<f64>,
    /// Wind velocity in NED \[m/s\].
    pub v_wind_w: Vector3<f64>,
    /// Thrust scale s \[-\]: the real collective thrust is `s · f_cmd` (issue 7).
    pub thrust_scale: f64,
    /// The wind's fall-off across the airframe k \[1/m²\]: the wind at body point r is
    /// `v_wind_w (1 − k |r_⊥|²)` (issue 7, [`crate::model::wind_falloff_factor`]); 0 is the
    /// paper's uniform wind.
    pub wind_falloff: f64,
}

impl Default for State {
    fn default() -> Self {
        Self {
            p_w: Vector3::zeros(),
            q_wb: UnitQuaternion::identity(),
            v_w: Vector3::zeros(),
            omega_b: Vector3::zeros(),
            f_touch_w: Vector3::zeros(),
            v_wind_w: Vector3::zeros(),
            thrust_scale: 1.0,
            wind_falloff: 0.0,
        }
    }
}

#[inline]
fn block(dx: &ErrorVector, i: usize) -> Vector3<f64> {
    Vector3::new(dx[i], dx[i + 1], dx[i + 2])
}

impl State {
    /// `x ⊞ δx`: applies an error-state increment (attitude: `q ⊗ δq(δp)`).
    #[inline]
    pub fn boxplus(&self, dx: &ErrorVector) -> State {
        State {
            p_w: self.p_w + block(dx, idx::P),
            q_wb: self.q_wb * grp_to_quat(&block(dx, idx::ATT)),
            v_w: self.v_w + block(dx, idx::V),
            omega_b: self.omega_b + block(dx, idx::OMEGA),
            f_touch_w: self.f_touch_w + block(dx, idx::F_TOUCH),
            v_wind_w: self.v_wind_w + block(dx, idx::V_WIND),
            thrust_scale: self.thrust_scale + dx[idx::THRUST_SCALE],
            wind_falloff: self.wind_falloff + dx[idx::WIND_FALLOFF],
        }
    }

    /// `self ⊟ other`: the error-state increment δx with `other ⊞ δx = self`.
    #[inline]
    pub fn boxminus(&self, other: &State) -> ErrorVector {
        // Every entry is written (the blocks cover the error state), so the compiler drops
        // the initialization.
        let mut dx = [0.0; N_ERR];
        for (i, v) in [
            (idx::P, self.p_w - other.p_w),
            (idx::ATT, attitude_difference(&self.q_wb, &other.q_wb)),
            (idx::V, self.v_w - other.v_w),
            (idx::OMEGA, self.omega_b - other.omega_b),
            (idx::F_TOUCH, self.f_touch_w - other.f_touch_w),
            (idx::V_WIND, self.v_wind_w - other.v_wind_w),
        ] {
            dx[i] = v.x;
            dx[i + 1] = v.y;
            dx[i + 2] = v.z;
        }
        dx[idx::THRUST_SCALE] = self.thrust_scale - other.thrust_scale;
        dx[idx::WIND_FALLOFF] = self.wind_falloff - other.wind_falloff;
        ErrorVector::from(dx)
    }

    /// Whether every value is finite.
    pub fn is_finite(&self) -> bool {
        [
            &self.p_w,
            &self.v_w,
            &self.omega_b,
            &self.f_touch_w,
            &self.v_wind_w,
        ]
        .iter()
        .all(|v| v.iter().all(|x| x.is_finite()))
            && self.q_wb.coords.iter().all(|x| x.is_finite())
            && self.thrust_scale.is_finite()
            && self.wind_falloff.is_finite()
    }

    /// The 21 nominal values in the order of `eq:ukf_state`
    /// (p, q as w x y z, v, ω, f_touch, v_wind), then the thrust scale and the wind's
    /// fall-off.
    pub fn to_vector(&self) -> SVector<f64, N_NOMINAL> {
        let q = self.q_wb.quaternion();
        let mut out = SVector::<f64, N_NOMINAL>::zeros();
        out.fixed_rows_mut::<3>(0).copy_from(&self.p_w);
        out[3] = q.w;
        out[4] = q.i;
        out[5] = q.j;
        out[6] = q.k;
        out.fixed_rows_mut::<3>(7).copy_from(&self.v_w);
        out.fixed_rows_mut::<3>(10).copy_from(&self.omega_b);
        out.fixed_rows_mut::<3>(13).copy_from(&self.f_touch_w);
        out.fixed_rows_mut::<3>(16).copy_from(&self.v_wind_w);
        out[19] = self.thrust_scale;
        out[20] = self.wind_falloff;
        out
    }
}

/// Continuous-time process-noise densities squared, per error-state index: the variance
/// added over a step dt is `q² dt` (random walks for f_touch and v_wind). The thrust
/// scale's density is that of adaptation (`filter.thrust_scale.q`); the filter applies it
/// only while it adapts.
pub fn process_noise_density(f: &FilterConfig) -> ErrorVector {
    let mut q = ErrorVector::zeros();
    for (start, sigma) in [
        (idx::P, f.q_position),
        (idx::ATT, f.q_attitude),
        (idx::V, f.q_velocity),
        (idx::OMEGA, f.q_omega),
        (idx::F_TOUCH, f.q_f_touch),
        (idx::V_WIND, f.q_v_wind),
    ] {
        for k in 0..3 {
            q[start + k] = sigma * sigma;
        }
    }
    q[idx::THRUST_SCALE] = f.thrust_scale.q.powi(2);
    if f.wind_falloff.estimate {
        q[idx::WIND_FALLOFF] = f.wind_falloff.q.powi(2);
    }
    q
}

/// σ of the thrust scale before it is first adapted (and always with
/// `filter.thrust_scale.adapt = false`): a known constant, kept as a state of negligible
/// variance so the sizes stay static.
pub const FIXED_THRUST_SCALE_SIGMA: f64 = 1e-6;

/// Initial variances: the kinematic states get the odometry noise they were initialized
/// from, f_touch and v_wind their configured initial σ. The thrust scale starts as the
/// known constant `filter.thrust_scale.initial` ([`FIXED_THRUST_SCALE_SIGMA`]); its σ
/// becomes `filter.thrust_scale.p0` when adaptation first starts (see the filter).
pub fn initial_variance(f: &FilterConfig) -> ErrorVector {
    let mut p = ErrorVector::zeros();
    for (start, sigma) in [
        (idx::P, f.r_position),
        (idx::ATT, f.r_attitude),
        (idx::V, f.r_velocity),
        (idx::OMEGA, f.r_omega),
        (idx::F_TOUCH, f.p0_f_touch),
        (idx::V_WIND, f.p0_v_wind),
    ] {
        for k in 0..3 {
            p[start + k] = sigma * sigma;
        }
    }
    p[idx::THRUST_SCALE] = FIXED_THRUST_SCALE_SIGMA * FIXED_THRUST_SCALE_SIGMA;
    // Not estimated: k = 0 is used by no model (the wind is uniform) and keeps this
    // negligible variance, so the sizes stay static.
    p[idx::WIND_FALLOFF] = if f.wind_falloff.estimate {
        f.wind_falloff.p0.powi(2)
    } else {
        FIXED_THRUST_SCALE_SIGMA * FIXED_THRUST_SCALE_SIGMA
    };
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxplus_boxminus_round_trip() {
        let x = State {
            p_w: Vector3::new(1.0, 2.0, -3.0),
            q_wb: UnitQuaternion::from_euler_angles(0.1, -0.2, 2.9),
            v_w: Vector3::new(0.5, -0.5, 0.1),
            omega_b: Vector3::new(0.01, 0.2, -0.3),
            f_touch_w: Vector3::new(4.0, 0.0, -1.0),
            v_wind_w: Vector3::new(3.0, 1.0, 0.0),
            thrust_scale: 0.93,
            wind_falloff: 1.2,
        };
        let dx = ErrorVector::from_fn(|i, _| {
            0.01 * (i as f64 + 1.0) * if i % 2 == 0 { 1.0 } else { -1.0 }
        });
        let y = x.boxplus(&dx);
        assert!((y.boxminus(&x) - dx).norm() < 1e-13);
        assert!(x.boxminus(&x).norm() == 0.0);
        // Large attitude error still round-trips (GRP is valid up to 180°).
        let mut big = ErrorVector::zeros();
        big[idx::ATT] = 2.5;
        big[idx::ATT + 2] = -1.0;
        assert!((x.boxplus(&big).boxminus(&x) - big).norm() < 1e-12);
        // The 21-value layout.
        let v = x.to_vector();
        assert_eq!(v[3], x.q_wb.w);
        assert_eq!(v[16], 3.0);
        assert_eq!(v[19], 0.93);
        assert_eq!(v[20], 1.2);
    }

    #[test]
    fn layout_blocks_are_disjoint_and_cover_the_error_state() {
        let mut seen = [false; N_ERR];
        for s in [
            idx::P,
            idx::ATT,
            idx::V,
            idx::OMEGA,
            idx::F_TOUCH,
            idx::V_WIND,
        ] {
            for k in 0..3 {
                assert!(!seen[s + k]);
                seen[s + k] = true;
            }
        }
        for s in [idx::THRUST_SCALE, idx::WIND_FALLOFF] {
            assert!(!seen[s]);
            seen[s] = true;
        }
        assert!(seen.iter().all(|&b| b));
    }
}
