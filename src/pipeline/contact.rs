//! Contact detection: an interaction force above a threshold, with confidence, for a while.
//!
//! With `n = |f̂_touch|` and `σ = √(uᵀ P u)` the standard deviation of the force along its
//! own direction `u = f̂/n`, contact starts when `n − k σ > threshold` has held for
//! `hold`; it ends when `n < release_fraction · threshold` (or the estimate is invalid)
//! has held for `hold`. Evaluated at the output ticks of the event timeline.

use crate::estimator::Estimated3;

/// The detector's state.
#[derive(Debug, Clone)]
pub struct ContactDetector {
    threshold: f64,
    sigmas: f64,
    hold_us: u64,
    release_fraction: f64,
    active: bool,
    since: Option<u64>,
}

impl ContactDetector {
    /// A detector; see the module documentation for the parameters.
    pub fn new(threshold: f64, sigmas: f64, hold_us: u64, release_fraction: f64) -> Self {
        Self {
            threshold,
            sigmas,
            hold_us,
            release_fraction,
            active: false,
            since: None,
        }
    }

    /// Contact currently declared.
    pub fn active(&self) -> bool {
        self.active
    }

    /// The confidence margin `|f| − k σ` [N] (NaN if the covariance is not finite).
    pub fn margin(&self, f: &Estimated3) -> f64 {
        let n = f.mean.norm();
        let var = if n > 1e-12 {
            let u = f.mean / n;
            (u.transpose() * f.cov * u)[(0, 0)]
        } else {
            f.cov.diagonal().max()
        };
        n - self.sigmas * var.max(0.0).sqrt()
    }

    /// Feeds the estimate at `t_us` (`valid` = filter running with separable wind and
    /// touch); returns the new state when it changes.
    pub fn update(&mut self, t_us: u64, f: &Estimated3, valid: bool) -> Option<bool> {
        let n = f.mean.norm();
        let condition = if self.active {
            !valid || !n.is_finite() || n < self.release_fraction * self.threshold
        } else {
            let m = self.margin(f);
            valid && m.is_finite() && m > self.threshold
        };
        if !condition {
            self.since = None;
            return None;
        }
        let since = *self.since.get_or_insert(t_us);
        if t_us.saturating_sub(since) >= self.hold_us {
            self.active = !self.active;
            self.since = None;
            return Some(self.active);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    fn f(x: f64, sigma: f64) -> Estimated3 {
        Estimated3 {
            mean: Vector3::new(x, 0.0, 0.0),
            cov: Matrix3::identity() * sigma * sigma,
        }
    }

    #[test]
    fn needs_confidence_duration_and_has_hysteresis() {
        let mut d = ContactDetector::new(2.0, 2.0, 300_000, 0.5);
        // 3 N with σ = 0.6: margin 1.8 < 2: no contact however long.
        for k in 0..10 {
            assert_eq!(d.update(k * 100_000, &f(3.0, 0.6), true), None);
        }
        // 3 N with σ = 0.3: margin 2.4 > 2, declared after 300 ms of it.
        assert_eq!(d.update(1_000_000, &f(3.0, 0.3), true), None);
        assert_eq!(d.update(1_200_000, &f(3.0, 0.3), true), None);
        assert_eq!(d.update(1_300_000, &f(3.0, 0.3), true), Some(true));
        assert!(d.active());
        // 1.5 N (between release 1 N and threshold): stays in contact.
        for k in 0..10 {
            assert_eq!(d.update(1_400_000 + k * 100_000, &f(1.5, 0.3), true), None);
        }
        // 0.5 N: released after 300 ms, an interruption restarts the hold.
        assert_eq!(d.update(2_500_000, &f(0.5, 0.3), true), None);
        assert_eq!(d.update(2_700_000, &f(1.5, 0.3), true), None);
        assert_eq!(d.update(2_800_000, &f(0.5, 0.3), true), None);
        assert_eq!(d.update(3_000_000, &f(0.5, 0.3), true), None);
        assert_eq!(d.update(3_100_000, &f(0.5, 0.3), true), Some(false));
        // An invalid estimate never declares contact.
        for k in 0..10 {
            assert_eq!(d.update(4_000_000 + k * 100_000, &f(9.0, 0.1), false), None);
        }
    }
}
