//! Chi-square distribution: CDF and quantile, for innovation gates and consistency tests.
//!
//! The CDF of χ²(k) at x is the regularized lower incomplete gamma function
//! `P(k/2, x/2)`. It is evaluated by its power series below `a + 1` and by the continued
//! fraction of the upper function `Q = 1 − P` above (the classic split, each side where it
//! converges fast), with `ln Γ(k/2)` exact for integer and half-integer arguments. The
//! quantile is found by bisection on whichever of P or Q is the smaller tail, so that
//! probabilities such as 0.9999 keep their precision.

/// `ln Γ(a)` for `a = k/2`, k ≥ 1, exactly (a sum of logarithms).
fn ln_gamma_half(k: u32) -> f64 {
    if k.is_multiple_of(2) {
        (1..k / 2).map(|j| f64::from(j).ln()).sum()
    } else {
        let m = (k - 1) / 2;
        0.5 * std::f64::consts::PI.ln() + (0..m).map(|j| (f64::from(j) + 0.5).ln()).sum::<f64>()
    }
}

/// `(P(a, x), Q(a, x))` for `a = k/2`.
fn gamma_pq(k: u32, x: f64) -> (f64, f64) {
    if x <= 0.0 {
        return (0.0, 1.0);
    }
    let a = f64::from(k) * 0.5;
    let log_prefactor = -x + a * x.ln() - ln_gamma_half(k);
    if x < a + 1.0 {
        // P = e^{−x} x^a / Γ(a) · Σ_n x^n / (a (a+1) … (a+n)).
        let mut term = 1.0 / a;
        let mut sum = term;
        for n in 1..10_000 {
            term *= x / (a + f64::from(n));
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        let p = (sum.ln() + log_prefactor).exp().min(1.0);
        (p, 1.0 - p)
    } else {
        // Q = e^{−x} x^a / Γ(a) · 1/(x+1−a − 1(1−a)/(x+3−a − 2(2−a)/(x+5−a − …))),
        // evaluated with the modified Lentz method.
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let fi = f64::from(i);
            let an = -fi * (fi - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-16 {
                break;
            }
        }
        let q = (h.ln() + log_prefactor).exp().min(1.0);
        (1.0 - q, q)
    }
}

/// CDF of the chi-square distribution with `dof` degrees of freedom at `x`.
pub fn chi_square_cdf(x: f64, dof: u32) -> f64 {
    if dof == 0 || x.is_nan() {
        return f64::NAN;
    }
    gamma_pq(dof, 0.5 * x).0
}

/// Quantile of the chi-square distribution: the x with `P[χ²(dof) ≤ x] = p`.
///
/// `None` for `p ∉ (0, 1)` or `dof = 0`. Relative accuracy about 1e-12.
pub fn chi_square_quantile(p: f64, dof: u32) -> Option<f64> {
    if !(p > 0.0 && p < 1.0) || dof == 0 {
        return None;
    }
    let upper = p > 0.5;
    // Residual that increases with x and is 0 at the quantile, on the smaller tail.
    let resid = |x: f64| {
        let (pp, qq) = gamma_pq(dof, 0.5 * x);
        if upper {
            (1.0 - p) - qq
        } else {
            pp - p
        }
    };
    let k = f64::from(dof);
    let mut lo = 0.0;
    let mut hi = k + 10.0 * (2.0 * k).sqrt() + 50.0;
    while resid(hi) < 0.0 {
        lo = hi;
        hi *= 2.0;
        if !hi.is_finite() {
            return None;
        }
    }
    for _ in 0..400 {
        let mid = 0.5 * (lo + hi);
        if resid(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-13 * hi {
            break;
        }
    }
    Some(0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs()
    }

    #[test]
    fn table_values() {
        // Standard table values (6–7 significant digits).
        let cases = [
            (0.95, 1, 3.841459),
            (0.95, 2, 5.991465),
            (0.95, 3, 7.814728),
            (0.95, 10, 18.30704),
            (0.05, 10, 3.940299),
            (0.99, 12, 26.21697),
            (0.9999, 1, 15.13671),
            (0.975, 1, 5.023886),
            (0.025, 3, 0.2157953),
            (0.5, 2, 1.386294),
        ];
        for (p, k, x) in cases {
            let q = chi_square_quantile(p, k).unwrap();
            assert!(close(q, x, 2e-6), "p {p} k {k}: {q} vs {x}");
            assert!((chi_square_cdf(q, k) - p).abs() < 1e-10);
        }
    }

    #[test]
    fn two_dof_closed_form() {
        // χ²(2) is exponential with mean 2: quantile −2 ln(1 − p).
        for &p in &[1e-6, 0.01, 0.3, 0.9, 0.9999, 1.0 - 1e-9] {
            let q = chi_square_quantile(p, 2).unwrap();
            let exact = -2.0 * (-p).ln_1p();
            assert!(close(q, exact, 1e-10), "p {p}: {q} vs {exact}");
        }
    }

    #[test]
    fn even_dof_closed_form() {
        // For k = 2m: P[χ² > x] = e^{−x/2} Σ_{j<m} (x/2)^j / j!.
        for m in [2u32, 6, 10] {
            for &p in &[0.025, 0.5, 0.975, 0.9999] {
                let x = chi_square_quantile(p, 2 * m).unwrap();
                let (mut term, mut sum) = (1.0, 1.0);
                for j in 1..m {
                    term *= 0.5 * x / f64::from(j);
                    sum += term;
                }
                let upper = (-0.5 * x).exp() * sum;
                assert!(
                    (upper - (1.0 - p)).abs() < 1e-12 * (1.0 - p).max(1e-3),
                    "k {} p {p}",
                    2 * m
                );
            }
        }
    }

    #[test]
    fn large_dof_agrees_with_wilson_hilferty() {
        // z quantiles of the standard normal at 0.025/0.975.
        let z = 1.959963984540054;
        for &k in &[100u32, 450, 1000, 5000] {
            let kf = f64::from(k);
            let c = 2.0 / (9.0 * kf);
            let wh_hi = kf * (1.0 - c + z * c.sqrt()).powi(3);
            let wh_lo = kf * (1.0 - c - z * c.sqrt()).powi(3);
            assert!(close(chi_square_quantile(0.975, k).unwrap(), wh_hi, 1e-3));
            assert!(close(chi_square_quantile(0.025, k).unwrap(), wh_lo, 1e-3));
        }
    }

    #[test]
    fn invalid_arguments() {
        assert_eq!(chi_square_quantile(0.0, 3), None);
        assert_eq!(chi_square_quantile(1.0, 3), None);
        assert_eq!(chi_square_quantile(f64::NAN, 3), None);
        assert_eq!(chi_square_quantile(0.5, 0), None);
        assert!(chi_square_cdf(1.0, 0).is_nan());
        assert_eq!(chi_square_cdf(-1.0, 3), 0.0);
    }
}
