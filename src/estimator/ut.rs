//! A generic scaled unscented transform with nalgebra static dimensions.
//!
//! Kept apart from the filter (as in filterpy): sigma-point weights, sigma-point offsets,
//! the UT of a nonlinear map `f: R^N → R^M` with its output covariance and the
//! input–output cross-covariance. No heap allocation.
//!
//! Scaled sigma points (Julier 2002, as in Simon, *Optimal State Estimation*, §14.3):
//! `λ = α² (N + κ) − N`, `γ = √(N + λ)`, points `x̄`, `x̄ ± γ L_j` (L the lower Cholesky
//! factor of P, L_j its columns); weights `Wm0 = λ/(N+λ)`, `Wc0 = Wm0 + 1 − α² + β`,
//! `Wi = 1/(2(N+λ))`.

use nalgebra::{SMatrix, SVector};

/// Why an unscented transform could not be computed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum UtError {
    /// `N + λ ≤ 0` or non-finite parameters: no valid sigma-point spread.
    #[error("invalid unscented-transform parameters (alpha {alpha}, kappa {kappa}, n {n})")]
    InvalidParameters {
        /// α.
        alpha: f64,
        /// κ.
        kappa: f64,
        /// Dimension.
        n: usize,
    },
    /// The covariance has no Cholesky factor.
    #[error("covariance is not positive definite")]
    NotPositiveDefinite,
}

/// Weights and spread of the scaled sigma-point set of dimension `n`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UtWeights {
    /// Dimension n.
    pub n: usize,
    /// Spread γ = √(n + λ).
    pub gamma: f64,
    /// Mean weight of the central point.
    pub wm0: f64,
    /// Covariance weight of the central point.
    pub wc0: f64,
    /// Weight of each of the 2n outer points (mean and covariance).
    pub wi: f64,
}

impl UtWeights {
    /// Weights for dimension `n` with spread α, prior-knowledge β and secondary scaling κ.
    pub fn new(n: usize, alpha: f64, beta: f64, kappa: f64) -> Result<Self, UtError> {
        let nf = n as f64;
        let lambda = alpha * alpha * (nf + kappa) - nf;
        let s = nf + lambda;
        if !(alpha.is_finite() && beta.is_finite() && kappa.is_finite()) || s <= 0.0 || n == 0 {
            return Err(UtError::InvalidParameters { alpha, kappa, n });
        }
        let wm0 = lambda / s;
        Ok(Self {
            n,
            gamma: s.sqrt(),
            wm0,
            wc0: wm0 + 1.0 - alpha * alpha + beta,
            wi: 0.5 / s,
        })
    }

    /// Number of sigma points, 2n + 1.
    pub fn count(&self) -> usize {
        2 * self.n + 1
    }

    /// Mean weight of sigma point `i` (0 is the centre).
    #[inline]
    pub fn wm(&self, i: usize) -> f64 {
        if i == 0 {
            self.wm0
        } else {
            self.wi
        }
    }

    /// Covariance weight of sigma point `i`.
    #[inline]
    pub fn wc(&self, i: usize) -> f64 {
        if i == 0 {
            self.wc0
        } else {
            self.wi
        }
    }
}

/// The sigma-point offsets `γ L` (columns): point `1 + j` is `x̄ + γ L_j`, point `1 + N + j`
/// is `x̄ − γ L_j`.
pub fn sigma_offsets<const N: usize>(
    cov: &SMatrix<f64, N, N>,
    w: &UtWeights,
) -> Result<SMatrix<f64, N, N>, UtError> {
    debug_assert_eq!(w.n, N);
    let chol = cov.cholesky().ok_or(UtError::NotPositiveDefinite)?;
    Ok(chol.l() * w.gamma)
}

/// The offset of sigma point `i` (0 ≤ i ≤ 2N) from the centre, given the offsets matrix.
#[inline]
pub fn sigma_offset<const N: usize>(offsets: &SMatrix<f64, N, N>, i: usize) -> SVector<f64, N> {
    if i == 0 {
        SVector::zeros()
    } else if i <= N {
        offsets.column(i - 1).into_owned()
    } else {
        -offsets.column(i - 1 - N).into_owned()
    }
}

/// The result of an unscented transform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UtResult<const N: usize, const M: usize> {
    /// Mean of f(x).
    pub mean: SVector<f64, M>,
    /// Covariance of f(x).
    pub cov: SMatrix<f64, M, M>,
    /// Cross-covariance E\[(x − x̄)(f(x) − ȳ)ᵀ\].
    pub cross: SMatrix<f64, N, M>,
}

/// Unscented transform of `f` for `x ~ (mean, cov)`.
///
/// `f` is evaluated twice per sigma point (once for the mean, once for the centred
/// second moments) so that nothing needs storing; maps used here are cheap.
pub fn unscented_transform<const N: usize, const M: usize, F>(
    mean: &SVector<f64, N>,
    cov: &SMatrix<f64, N, N>,
    w: &UtWeights,
    mut f: F,
) -> Result<UtResult<N, M>, UtError>
where
    F: FnMut(&SVector<f64, N>) -> SVector<f64, M>,
{
    let offsets = sigma_offsets(cov, w)?;
    let mut y_mean = SVector::<f64, M>::zeros();
    for i in 0..2 * N + 1 {
        y_mean += f(&(mean + sigma_offset(&offsets, i))) * w.wm(i);
    }
    let mut y_cov = SMatrix::<f64, M, M>::zeros();
    let mut cross = SMatrix::<f64, N, M>::zeros();
    for i in 0..2 * N + 1 {
        let dx = sigma_offset(&offsets, i);
        let dy = f(&(mean + dx)) - y_mean;
        y_cov += dy * dy.transpose() * w.wc(i);
        cross += dx * dy.transpose() * w.wc(i);
    }
    Ok(UtResult {
        mean: y_mean,
        cov: (y_cov + y_cov.transpose()) * 0.5,
        cross,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Matrix3, Matrix3x2, Vector2, Vector3};

    fn spd3() -> Matrix3<f64> {
        let a = Matrix3::new(1.0, 0.2, -0.3, 0.0, 0.7, 0.5, 0.4, -0.1, 1.5);
        a * a.transpose() + Matrix3::identity() * 0.1
    }

    #[test]
    fn weights_sum_to_one() {
        for &(a, b, k) in &[
            (0.5, 2.0, 0.0),
            (1.0, 2.0, 0.0),
            (1e-3, 2.0, 1.0),
            (1.0, 0.0, 3.0),
        ] {
            let w = UtWeights::new(18, a, b, k).unwrap();
            let sum_m = w.wm0 + 36.0 * w.wi;
            assert!((sum_m - 1.0).abs() < 1e-9, "{sum_m}");
            let sum_c = w.wc0 + 36.0 * w.wi;
            assert!((sum_c - (2.0 - a * a + b)).abs() < 1e-9);
        }
        assert!(UtWeights::new(3, 0.5, 2.0, -3.0).is_err());
        assert!(UtWeights::new(3, f64::NAN, 2.0, 0.0).is_err());
    }

    #[test]
    fn exact_for_linear_maps() {
        let w = UtWeights::new(3, 0.5, 2.0, 0.0).unwrap();
        let m = Vector3::new(1.0, -2.0, 0.5);
        let p = spd3();
        let a = Matrix3x2::new(0.3, -1.0, 2.0, 0.5, -0.7, 1.1).transpose();
        let b = Vector2::new(4.0, -3.0);
        let r = unscented_transform(&m, &p, &w, |x| a * x + b).unwrap();
        assert!((r.mean - (a * m + b)).norm() < 1e-12);
        assert!((r.cov - a * p * a.transpose()).norm() < 1e-12);
        assert!((r.cross - p * a.transpose()).norm() < 1e-12);
    }

    #[test]
    fn exact_mean_for_quadratic_maps() {
        // E[xᵀ Q x] = m ᵀ Q m + tr(Q P); E[x_i x_j] = m_i m_j + P_ij.
        for &(a, k) in &[(0.5, 0.0), (1.0, 0.0), (0.1, 2.0)] {
            let w = UtWeights::new(3, a, 2.0, k).unwrap();
            let m = Vector3::new(0.3, 1.0, -0.4);
            let p = spd3();
            let q = Matrix3::new(2.0, 0.5, 0.0, 0.5, 1.0, -0.3, 0.0, -0.3, 0.8);
            let r = unscented_transform(&m, &p, &w, |x| {
                Vector2::new((x.transpose() * q * x)[0], x[0] * x[2])
            })
            .unwrap();
            let e0 = (m.transpose() * q * m)[0] + (q * p).trace();
            let e1 = m[0] * m[2] + p[(0, 2)];
            assert!((r.mean[0] - e0).abs() < 1e-10, "{} vs {e0}", r.mean[0]);
            assert!((r.mean[1] - e1).abs() < 1e-10);
        }
    }

    #[test]
    fn gaussian_variance_of_square_with_beta_two() {
        // y = x², x ~ N(0, σ²): Var y = 2σ⁴; with β = 2 the scaled UT gets it exactly in 1-D.
        let w = UtWeights::new(1, 1.0, 2.0, 0.0).unwrap();
        let s2 = 0.7;
        let r = unscented_transform(
            &nalgebra::Vector1::new(0.0),
            &nalgebra::Matrix1::new(s2),
            &w,
            |x| nalgebra::Vector1::new(x[0] * x[0]),
        )
        .unwrap();
        assert!((r.mean[0] - s2).abs() < 1e-12);
        assert!(
            (r.cov[(0, 0)] - 2.0 * s2 * s2).abs() < 1e-12,
            "{}",
            r.cov[(0, 0)]
        );
    }

    #[test]
    fn not_positive_definite_is_an_error() {
        let w = UtWeights::new(2, 0.5, 2.0, 0.0).unwrap();
        let p = Matrix2::new(1.0, 2.0, 2.0, 1.0);
        let r = unscented_transform(&Vector2::zeros(), &p, &w, |x| *x);
        assert_eq!(r.unwrap_err(), UtError::NotPositiveDefinite);
    }
}
