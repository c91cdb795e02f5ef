//! The mean and standard deviation every "mean ± std" of vigil means, and exact binomial
//! confidence intervals (Clopper–Pearson) via the regularised incomplete beta function.
//! Hand-written (about sixty lines) rather than pulling a statistics crate and its
//! linear-algebra dependencies for one function.

use crate::SpecError;

/// Mean and standard deviation of `values`, the population one (the squared deviations
/// divided by n, numpy's default): what `vigil eval`, the reproduction's tables and
/// Safe-DroneRun print as "mean ± std". NaN for no values. Tests of significance use their own
/// variance estimate (n − 1), as part of their statistic.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// `ln Γ(x)` for `x > 0` (Lanczos, g = 7, nine coefficients; relative error ~1e-15).
fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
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
        // Reflection keeps the series in its accurate range.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let t = x + G + 0.5;
    let series = C[1..].iter().enumerate().fold(C[0], |acc, (i, c)| acc + c / (x + i as f64 + 1.0));
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + series.ln()
}

/// Continued fraction of the incomplete beta function (modified Lentz), valid for
/// `x < (a + 1) / (a + b + 2)`.
fn beta_continued_fraction(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let mut c = 1.0;
    let mut d = 1.0 - (a + b) * x / (a + 1.0);
    d = 1.0 / if d.abs() < TINY { TINY } else { d };
    let mut h = d;
    for m in 1..100_000 {
        let m = m as f64;
        for numerator in [
            m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0)),
        ] {
            d = 1.0 + numerator * d;
            d = 1.0 / if d.abs() < TINY { TINY } else { d };
            c = 1.0 + numerator / c;
            if c.abs() < TINY {
                c = TINY;
            }
            h *= d * c;
            if (d * c - 1.0).abs() < 1e-15 && numerator < 0.0 {
                return h;
            }
        }
    }
    h
}

/// The regularised incomplete beta function `I_x(a, b)`.
pub(crate) fn incomplete_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    if x < (a + 1.0) / (a + b + 2.0) {
        ln_front.exp() * beta_continued_fraction(a, b, x) / a
    } else {
        1.0 - ln_front.exp() * beta_continued_fraction(b, a, 1.0 - x) / b
    }
}

/// The `p`-quantile of Beta(a, b), by bisection (monotone, so it cannot fail to converge).
fn beta_quantile(p: f64, a: f64, b: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        // Twelve significant digits are far below any sampling error.
        if hi - lo <= 1e-12 * hi {
            break;
        }
        if incomplete_beta(a, b, mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The exact (Clopper–Pearson) two-sided interval for a binomial proportion: `successes` out of
/// `trials`, at `confidence` (e.g. 0.95). With no trials it is the vacuous `[0, 1]`. A
/// confidence outside (0, 1) (or NaN), or more successes than trials, is an
/// [`SpecError::Argument`].
pub fn clopper_pearson(
    successes: u64,
    trials: u64,
    confidence: f64,
) -> Result<(f64, f64), SpecError> {
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(SpecError::Argument(format!(
            "confidence must lie strictly between 0 and 1, got {confidence}"
        )));
    }
    if successes > trials {
        return Err(SpecError::Argument(format!("{successes} successes out of {trials} trials")));
    }
    if trials == 0 {
        return Ok((0.0, 1.0));
    }
    let alpha = 1.0 - confidence;
    let (k, n) = (successes as f64, trials as f64);
    let lower = match successes {
        0 => 0.0,
        s if s == trials => (alpha / 2.0).powf(1.0 / n),
        _ => beta_quantile(alpha / 2.0, k, n - k + 1.0),
    };
    let upper = match successes {
        s if s == trials => 1.0,
        0 => 1.0 - (alpha / 2.0).powf(1.0 / n),
        _ => beta_quantile(1.0 - alpha / 2.0, k + 1.0, n - k),
    };
    Ok((lower, upper))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-300) || (a - b).abs() < 1e-14
    }

    #[test]
    fn ln_gamma_matches_factorials() {
        let mut fact = 1.0f64;
        for n in 1..30 {
            assert!(close(ln_gamma(n as f64), fact.ln(), 1e-12), "n = {n}");
            fact *= n as f64;
        }
        assert!(close(ln_gamma(0.5), std::f64::consts::PI.sqrt().ln(), 1e-12));
    }

    #[test]
    fn bad_arguments_are_errors() {
        for c in [0.0, 1.0, -0.5, 1.5, f64::NAN] {
            assert!(clopper_pearson(1, 10, c).is_err(), "confidence {c}");
        }
        assert!(clopper_pearson(11, 10, 0.95).is_err());
    }

    #[test]
    fn incomplete_beta_closed_forms() {
        // I_x(1, 1) = x; I_x(a, 1) = x^a; I_x(1, b) = 1 - (1 - x)^b.
        for x in [0.01, 0.3, 0.5, 0.77, 0.999] {
            assert!(close(incomplete_beta(1.0, 1.0, x), x, 1e-12));
            assert!(close(incomplete_beta(3.5, 1.0, x), x.powf(3.5), 1e-11));
            assert!(close(incomplete_beta(1.0, 4.0, x), 1.0 - (1.0 - x).powi(4), 1e-11));
        }
    }

    #[test]
    fn matches_the_reference_intervals_of_the_acas_xu_data() {
        // From data/acasxu/violation_rates_dev.csv (99.9% Clopper–Pearson).
        let (lo, hi) = clopper_pearson(47, 1_000_000, 0.999).unwrap();
        assert!(close(lo, 2.765462e-05, 1e-6), "{lo}");
        assert!(close(hi, 7.411302e-05, 1e-6), "{hi}");
        let (lo, hi) = clopper_pearson(0, 100_000, 0.999).unwrap();
        assert_eq!(lo, 0.0);
        assert!(close(hi, 7.600614e-05, 1e-6), "{hi}");
    }

    #[test]
    fn textbook_values() {
        // 95% interval for 5 of 20: [0.0866, 0.4910] (standard tables).
        let (lo, hi) = clopper_pearson(5, 20, 0.95).unwrap();
        assert!((lo - 0.086_571_5).abs() < 1e-6 && (hi - 0.491_046_1).abs() < 1e-6, "{lo} {hi}");
        assert_eq!(clopper_pearson(3, 3, 0.95).unwrap().1, 1.0);
        assert_eq!(clopper_pearson(0, 0, 0.95).unwrap(), (0.0, 1.0));
    }
}
