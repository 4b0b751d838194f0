//! The χ² distribution (CDF and quantiles) and the NEES consistency interval.
//!
//! The average NEES of `N` independent `D`-dimensional Gaussian errors, each normalised by its own
//! true covariance, is `χ²(D·N) / N`. Its two-sided `1 − a` interval is therefore
//! `[χ²_{DN}(a/2) / N, χ²_{DN}(1 − a/2) / N]`. The χ² CDF is the regularised lower incomplete gamma
//! function `P(k/2, x/2)`, computed by its series (x < a + 1) or continued fraction (otherwise), as
//! in Numerical Recipes §6.2; quantiles are found by bisection to machine precision. No
//! approximation (such as Wilson–Hilferty) is involved.

/// `ln Γ(x)` for `x > 0` (Lanczos, g = 7, 9 terms; relative error about 1e-15).
pub fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularised lower incomplete gamma function `P(a, x)`.
pub fn gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let ln_front = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        // Series: P = e^{-x} x^a / Γ(a+1) Σ x^n / ((a+1)...(a+n)).
        let mut term = 1.0 / a;
        let mut sum = term;
        let mut ap = a;
        for _ in 0..100_000 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        (sum.ln() + ln_front).exp().min(1.0)
    } else {
        // Continued fraction for Q (modified Lentz).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..100_000 {
            let an = -(i as f64) * (i as f64 - a);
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
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (1.0 - (h.ln() + ln_front).exp()).max(0.0)
    }
}

/// The CDF of the χ² distribution with `dof` degrees of freedom.
pub fn chi2_cdf(dof: f64, x: f64) -> f64 {
    gamma_p(dof / 2.0, x / 2.0)
}

/// The `p`-quantile of χ²(`dof`), by bisection.
pub fn chi2_quantile(dof: f64, p: f64) -> f64 {
    assert!(dof > 0.0 && p > 0.0 && p < 1.0, "chi2_quantile needs dof > 0 and 0 < p < 1");
    let (mut lo, mut hi) = (0.0, dof + 40.0 * (2.0 * dof).sqrt() + 100.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2_cdf(dof, mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The two-sided `level` (e.g. 0.95) interval of the average NEES over `samples` independent
/// `dims`-dimensional errors.
pub fn nees_interval(dims: usize, samples: usize, level: f64) -> (f64, f64) {
    let n = samples.max(1) as f64;
    let dof = dims as f64 * n;
    let a = 1.0 - level;
    (chi2_quantile(dof, a / 2.0) / n, chi2_quantile(dof, 1.0 - a / 2.0) / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_of_integers() {
        let mut f = 1.0f64;
        for n in 1..20 {
            assert!((ln_gamma(n as f64) - f.ln()).abs() < 1e-12, "n = {n}");
            f *= n as f64;
        }
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-13);
    }

    #[test]
    fn chi2_two_dof_is_exponential() {
        for x in [0.1, 1.0, 3.0, 7.0, 20.0] {
            assert!((chi2_cdf(2.0, x) - (1.0 - (-x / 2.0f64).exp())).abs() < 1e-13);
        }
        assert!((chi2_quantile(2.0, 0.975) - 7.377_758_908_227_871).abs() < 1e-9);
    }

    #[test]
    fn chi2_quantiles_match_tables() {
        // Tabulated values; the two of 1000 dof were checked with the exact even-dof CDF
        // 1 − e^{−x/2} Σ_{k<500} (x/2)^k / k! in 60-digit decimal arithmetic.
        assert!((chi2_quantile(1.0, 0.95) - 3.841_458_820_694_124).abs() < 1e-8);
        assert!((chi2_quantile(10.0, 0.025) - 3.246_972_780_236_841).abs() < 1e-8);
        assert!((chi2_quantile(1000.0, 0.025) - 914.257_153_799_248).abs() < 1e-6);
        assert!((chi2_quantile(1000.0, 0.975) - 1_089.530_912_774_924).abs() < 1e-6);
    }

    #[test]
    fn nees_interval_brackets_the_dimension() {
        let (lo, hi) = nees_interval(2, 500, 0.95);
        assert!((lo - 914.257_153_799_248 / 500.0).abs() < 1e-8 && (hi - 1_089.530_912_774_924 / 500.0).abs() < 1e-8);
        assert!(lo < 2.0 && hi > 2.0);
    }
}
