//! The statistics of the report: mean ± standard deviation (`vigil_spec::mean_std`), the
//! Mann–Whitney U test (two- and one-sided) with its effect size, Student's t test of a mean,
//! the exact sign test, Holm's step-down adjustment, and the plateau criterion of a success
//! curve.

use serde::{Deserialize, Serialize};

pub use vigil_spec::mean_std;

/// The sample standard deviation of `values` about their `mean` (n − 1): the variance
/// estimate of Student's t, not a summary (summaries are [`mean_std`]'s). 0 for one value.
fn sample_sd(values: &[f64], mean: f64) -> f64 {
    if values.len() < 2 {
        return 0.0;
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (values.len() - 1) as f64;
    var.sqrt()
}

/// The outcome of a two-sided Mann–Whitney U test of `x` against `y`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MannWhitney {
    /// U of `x`: the pairs (xᵢ, yⱼ) with xᵢ > yⱼ, ties counting ½.
    pub u: f64,
    /// Two-sided p-value.
    pub p: f64,
    /// One-sided p-values: of `x` tending to be greater than `y`, and to be less.
    pub p_greater: f64,
    pub p_less: f64,
    /// Vargha–Delaney A = U / (n_x·n_y): P(X > Y) + ½·P(X = Y); 0.5 is no effect.
    pub effect: f64,
    /// Whether `p` is from the exact permutation distribution (else the normal approximation).
    pub exact: bool,
}

/// Samples of at most this many values in all get the exact permutation distribution.
const EXACT_MAX: usize = 40;

/// The two-sided Mann–Whitney U test (NaN values are left out). Exact — the permutation
/// distribution of the rank sum, ties with their mid-ranks — when both samples together hold
/// at most 40 values; otherwise the normal approximation with tie and continuity corrections
/// (SciPy's `mannwhitneyu(..., method="asymptotic")`). `None` when a sample is empty.
pub fn mann_whitney(x: &[f64], y: &[f64]) -> Option<MannWhitney> {
    let x: Vec<f64> = x.iter().copied().filter(|v| !v.is_nan()).collect();
    let y: Vec<f64> = y.iter().copied().filter(|v| !v.is_nan()).collect();
    let (n1, n2) = (x.len(), y.len());
    if n1 == 0 || n2 == 0 {
        return None;
    }
    // Doubled mid-ranks are integers: rank sums are counted exactly.
    let mut all: Vec<(f64, bool)> =
        x.iter().map(|v| (*v, true)).chain(y.iter().map(|v| (*v, false))).collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = all.len();
    let mut ranks2 = vec![0u64; n];
    let mut ties = Vec::new();
    let mut i = 0;
    while i < n {
        let j = i + all[i..].iter().take_while(|v| v.0 == all[i].0).count();
        // Ranks i+1 … j: mid-rank (i + 1 + j) / 2, doubled.
        ranks2[i..j].fill((i + 1 + j) as u64);
        ties.push((j - i) as f64);
        i = j;
    }
    let r1_2: u64 = (0..n).filter(|&k| all[k].1).map(|k| ranks2[k]).sum();
    let offset2 = (n1 * (n1 + 1)) as u64;
    let u = (r1_2 - offset2) as f64 / 2.0;
    let (m1, m2) = (n1 as f64, n2 as f64);
    let effect = u / (m1 * m2);
    if n <= EXACT_MAX {
        let counts = rank_sum_counts(&ranks2, n1);
        let total: f64 = counts.iter().sum();
        let (mut below, mut above) = (0.0, 0.0);
        for (s, c) in counts.iter().enumerate() {
            if s as u64 <= r1_2 {
                below += c;
            }
            if s as u64 >= r1_2 {
                above += c;
            }
        }
        let (p_less, p_greater) = ((below / total).min(1.0), (above / total).min(1.0));
        let p = (2.0 * p_less.min(p_greater)).min(1.0);
        return Some(MannWhitney { u, p, p_greater, p_less, effect, exact: true });
    }
    let mu = m1 * m2 / 2.0;
    let nn = m1 + m2;
    let tie_term: f64 = ties.iter().map(|t| t * t * t - t).sum::<f64>() / (nn * (nn - 1.0));
    let sigma = (m1 * m2 / 12.0 * ((nn + 1.0) - tie_term)).sqrt();
    let upper_tail = |z: f64| 0.5 * libm::erfc(z / std::f64::consts::SQRT_2);
    let (p, p_greater, p_less) = if sigma == 0.0 {
        (1.0, 1.0, 1.0)
    } else {
        let z = ((u.max(m1 * m2 - u) - mu) - 0.5) / sigma;
        let two_sided = (2.0 * upper_tail(z.max(0.0))).min(1.0);
        (two_sided, upper_tail((u - mu - 0.5) / sigma), upper_tail((mu - u - 0.5) / sigma))
    };
    Some(MannWhitney { u, p, p_greater, p_less, effect, exact: false })
}

/// How many of the subsets of `k` of the values `ranks2` have each sum (index = sum).
fn rank_sum_counts(ranks2: &[u64], k: usize) -> Vec<f64> {
    let max: usize = ranks2.iter().map(|r| *r as usize).sum();
    // ways[j][s]: subsets of j values seen so far with sum s.
    let mut ways = vec![vec![0.0f64; max + 1]; k + 1];
    ways[0][0] = 1.0;
    for &r in ranks2 {
        let r = r as usize;
        for j in (1..=k).rev() {
            let (lower, upper) = ways.split_at_mut(j);
            for s in (r..=max).rev() {
                upper[0][s] += lower[j - 1][s - r];
            }
        }
    }
    ways.swap_remove(k)
}

/// Student's t test of whether the mean of `values` is `mean0` (NaN values left out): the
/// two one-sided p-values, of the mean being above `mean0` and below. `None` with fewer than
/// two values. Values without spread give p = 0 on the side they lie on and 1 on the other
/// (1 on both when they equal `mean0`).
pub fn t_test(values: &[f64], mean0: f64) -> Option<(f64, f64)> {
    let v: Vec<f64> = values.iter().copied().filter(|v| !v.is_nan()).collect();
    if v.len() < 2 {
        return None;
    }
    let mean = mean_std(&v).0;
    let sd = sample_sd(&v, mean);
    let n = v.len() as f64;
    if sd == 0.0 {
        return Some(match mean.partial_cmp(&mean0) {
            Some(std::cmp::Ordering::Greater) => (0.0, 1.0),
            Some(std::cmp::Ordering::Less) => (1.0, 0.0),
            _ => (1.0, 1.0),
        });
    }
    let t = (mean - mean0) / (sd / n.sqrt());
    let upper = student_t_upper_tail(t, n - 1.0);
    Some((upper, 1.0 - upper))
}

/// P(T ≥ t) for Student's t with `dof` degrees of freedom, through the regularised incomplete
/// beta function: P(|T| ≥ |t|) = I_{ν/(ν+t²)}(ν/2, 1/2).
fn student_t_upper_tail(t: f64, dof: f64) -> f64 {
    let two_sided = incomplete_beta(dof / 2.0, 0.5, dof / (dof + t * t));
    if t >= 0.0 {
        two_sided / 2.0
    } else {
        1.0 - two_sided / 2.0
    }
}

/// The regularised incomplete beta function I_x(a, b), by its continued fraction (modified
/// Lentz), on the side where it converges fast.
fn incomplete_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front =
        libm::lgamma(a + b) - libm::lgamma(a) - libm::lgamma(b) + a * x.ln() + b * (1.0 - x).ln();
    if x > (a + 1.0) / (a + b + 2.0) {
        return 1.0 - incomplete_beta(b, a, 1.0 - x);
    }
    let tiny = 1e-300;
    let (mut c, mut d) = (1.0, 1.0 - (a + b) * x / (a + 1.0));
    d = if d.abs() < tiny { 1.0 / tiny } else { 1.0 / d };
    let mut f = d;
    for m in 1..500 {
        let m = m as f64;
        for numerator in [
            m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0)),
        ] {
            d = 1.0 + numerator * d;
            d = if d.abs() < tiny { 1.0 / tiny } else { 1.0 / d };
            c = 1.0 + numerator / c;
            if c.abs() < tiny {
                c = tiny;
            }
            f *= c * d;
        }
        if (c * d - 1.0).abs() < 1e-15 {
            break;
        }
    }
    ln_front.exp() * f / a
}

/// The exact one-sided sign test of `values` against `threshold` (NaN values and values equal
/// to it left out): the p-values of most values lying above it and of most lying below.
/// `None` when no value is left.
pub fn sign_test(values: &[f64], threshold: f64) -> Option<(f64, f64)> {
    let above = values.iter().filter(|v| **v > threshold).count();
    let below = values.iter().filter(|v| **v < threshold).count();
    let n = above + below;
    if n == 0 {
        return None;
    }
    // P(Bin(n, ½) ≥ k), summed in f64 from the binomial coefficients.
    let tail = |k: usize| -> f64 {
        let mut coefficient = 1.0f64;
        let mut sum = 0.0;
        for j in 0..=n {
            if j >= k {
                sum += coefficient;
            }
            coefficient = coefficient * (n - j) as f64 / (j + 1) as f64;
        }
        (sum / 2f64.powi(n as i32)).min(1.0)
    };
    Some((tail(above), tail(below)))
}

/// Holm's step-down adjustment of `p` for a family of tests (NaN entries are no test and stay
/// NaN): the i-th smallest of m p-values becomes max over j ≤ i of (m − j + 1)·p₍ⱼ₎, at most 1.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..p.len()).filter(|&i| !p[i].is_nan()).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let m = order.len();
    let mut adjusted = vec![f64::NAN; p.len()];
    let mut running = 0.0f64;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * p[i]).min(1.0));
        adjusted[i] = running;
    }
    adjusted
}

/// The plateau criterion of a success curve (`vigil reproduce`'s convergence check): the
/// change of each seed's mean success from the 10% of the steps before the last to the last
/// 10% is tested, paired by seed, for a mean of zero (Student's t, two-sided, at
/// [`PLATEAU_ALPHA`]); the curve has reached its plateau when no change is detected. A steady
/// rise fails however spread the seeds' levels are; a flat curve passes 95% of the time.
/// With one seed, the last window's rows are tested against the earlier window's mean (rows of
/// one run are not independent: a rough check only).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plateau {
    /// Mean over seeds of the mean over the last 10% of steps.
    pub last: f64,
    /// Mean over seeds of the mean over the 10% before.
    pub previous: f64,
    /// The standard error of the mean change.
    pub standard_error: f64,
    /// The two-sided p-value of a change.
    pub p: f64,
    /// p ≥ [`PLATEAU_ALPHA`].
    pub met: bool,
}

/// The fraction of the steps in each window of [`Plateau`].
pub const PLATEAU_WINDOW: f64 = 0.1;
/// The level at which a change between the windows is detected.
pub const PLATEAU_ALPHA: f64 = 0.05;

/// The rows of a curve of (step, value) rows in its last [`PLATEAU_WINDOW`] of steps and in
/// the window before (NaN values left out); `None` when either is empty.
pub fn plateau_windows(rows: &[(f64, f64)]) -> Option<(Vec<f64>, Vec<f64>)> {
    let end = rows.last()?.0;
    let window = |from: f64, to: f64| -> Vec<f64> {
        rows.iter()
            .filter(|(s, v)| *s > from * end && *s <= to * end && !v.is_nan())
            .map(|r| r.1)
            .collect()
    };
    let w = PLATEAU_WINDOW;
    let (last, previous) = (window(1.0 - w, 1.0), window(1.0 - 2.0 * w, 1.0 - w));
    (!last.is_empty() && !previous.is_empty()).then_some((last, previous))
}

/// [`Plateau`] of one seed's windows each ([`plateau_windows`]: last, previous).
pub fn plateau(windows: &[(Vec<f64>, Vec<f64>)]) -> Option<Plateau> {
    let changes: Vec<f64> = match windows {
        [] => return None,
        [(last, previous)] => {
            let before = mean_std(previous).0;
            last.iter().map(|v| v - before).collect()
        }
        many => many.iter().map(|(l, p)| mean_std(l).0 - mean_std(p).0).collect(),
    };
    let last = mean_std(&windows.iter().map(|w| mean_std(&w.0).0).collect::<Vec<_>>()).0;
    let previous = mean_std(&windows.iter().map(|w| mean_std(&w.1).0).collect::<Vec<_>>()).0;
    let sd = sample_sd(&changes, mean_std(&changes).0);
    let standard_error = sd / (changes.len() as f64).sqrt();
    let p = t_test(&changes, 0.0).map_or(1.0, |(up, down)| (2.0 * up.min(down)).min(1.0));
    Some(Plateau { last, previous, standard_error, p, met: p >= PLATEAU_ALPHA })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_p_values_by_hand() {
        // 3 vs 3, complete separation: U = 9, one of C(6,3) = 20 splits is as extreme each way.
        let m = mann_whitney(&[4.0, 5.0, 6.0], &[1.0, 2.0, 3.0]).unwrap();
        assert_eq!((m.u, m.effect, m.exact), (9.0, 1.0, true));
        assert!((m.p - 0.1).abs() < 1e-12, "{}", m.p);
        // Identical samples: no evidence at all.
        let m = mann_whitney(&[1.0, 1.0], &[1.0, 1.0]).unwrap();
        assert_eq!((m.u, m.p, m.effect), (2.0, 1.0, 0.5));
        assert!(mann_whitney(&[], &[1.0]).is_none());
    }

    /// SciPy's `mannwhitneyu` (two-sided) on the same samples: the exact permutation
    /// distribution for small ones (`PermutationMethod(n_resamples=inf)`, ties included —
    /// SciPy's `method="exact"` ignores ties), the normal approximation with tie and continuity
    /// corrections for large ones.
    #[test]
    fn agrees_with_scipy() {
        let cases: Vec<(Vec<f64>, Vec<f64>)> = vec![
            (vec![4.0, 5.0, 6.0], vec![1.0, 2.0, 3.0]),
            (vec![1.1, 2.5, 0.3, 4.2, 3.3], vec![2.2, 5.1, 6.0, 4.4, 3.9, 7.5]),
            (vec![1.0, 2.0, 2.0, 3.0], vec![2.0, 3.0, 3.0, 4.0, 5.0]),
            (vec![0.5; 3], vec![0.5, 0.7, 0.2]),
            (
                (0..10).map(|i| (i * 7 % 10) as f64 / 3.0).collect(),
                (0..10).map(|i| 1.0 + (i * 3 % 10) as f64 / 4.0).collect(),
            ),
            (
                (0..30).map(|i| ((i * 13) % 17) as f64).collect(),
                (0..25).map(|i| ((i * 5) % 11) as f64 + 2.0).collect(),
            ),
        ];
        let text = |v: &[f64]| {
            format!("[{}]", v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(","))
        };
        for (x, y) in cases {
            let ours = mann_whitney(&x, &y).unwrap();
            let method =
                if ours.exact { "PermutationMethod(n_resamples=np.inf)" } else { "'asymptotic'" };
            let script = format!(
                "import numpy as np\nfrom scipy.stats import mannwhitneyu, PermutationMethod\n\
                 r = mannwhitneyu({}, {}, alternative='two-sided', method={method})\n\
                 print(r.statistic, r.pvalue)",
                text(&x),
                text(&y)
            );
            let out = std::process::Command::new("python3")
                .args(["-c", &script])
                .output()
                .expect("python3 runs");
            assert!(out.status.success(), "scipy: {}", String::from_utf8_lossy(&out.stderr));
            let stdout = String::from_utf8(out.stdout).unwrap();
            let v: Vec<f64> = stdout.split_whitespace().map(|t| t.parse().unwrap()).collect();
            assert_eq!(ours.u, v[0], "U of {x:?} vs {y:?}");
            assert!(
                (ours.p - v[1]).abs() < 1e-9,
                "{method} p of {x:?} vs {y:?}: {} vs scipy {}",
                ours.p,
                v[1]
            );
        }
    }

    /// SciPy on the one-sided tests: `mannwhitneyu(alternative=...)`, `ttest_1samp` and
    /// `binomtest` (the sign test).
    #[test]
    fn one_sided_tests_agree_with_scipy() {
        let x = [1.1, 2.5, 0.3, 4.2, 3.3, 2.5];
        let y = [2.2, 5.1, 6.0, 4.4, 3.9, 7.5, 2.5];
        let text = |v: &[f64]| {
            format!("[{}]", v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(","))
        };
        let m = mann_whitney(&x, &y).unwrap();
        let (up, down) = t_test(&x, 2.0).unwrap();
        let (above, below) = sign_test(&x, 2.0).unwrap();
        let script = format!(
            "import numpy as np\nfrom scipy.stats import mannwhitneyu, PermutationMethod, \
             ttest_1samp, binomtest\nx, y = {}, {}\nm = PermutationMethod(n_resamples=np.inf)\n\
             print(mannwhitneyu(x, y, alternative='greater', method=m).pvalue, \
             mannwhitneyu(x, y, alternative='less', method=m).pvalue, \
             ttest_1samp(x, 2.0, alternative='greater').pvalue, \
             ttest_1samp(x, 2.0, alternative='less').pvalue, \
             binomtest(4, 6, alternative='greater').pvalue, \
             binomtest(4, 6, alternative='less').pvalue)",
            text(&x),
            text(&y)
        );
        let out = std::process::Command::new("python3").args(["-c", &script]).output().unwrap();
        assert!(out.status.success(), "scipy: {}", String::from_utf8_lossy(&out.stderr));
        let v: Vec<f64> = String::from_utf8(out.stdout)
            .unwrap()
            .split_whitespace()
            .map(|t| t.parse().unwrap())
            .collect();
        let ours = [m.p_greater, m.p_less, up, down, above];
        for (k, (a, b)) in ours.iter().zip(&v).enumerate() {
            assert!((a - b).abs() < 1e-9, "value {k}: {a} vs scipy {b}");
        }
        // Four of six above 2.0: P(Bin(6, ½) ≤ 4) is the p of "most lie below" = 57/64.
        assert!((below - (1.0 - 7.0 / 64.0)).abs() < 1e-12, "{below}");
        assert!((v[5] - below).abs() < 1e-9);
    }

    #[test]
    fn holm_by_hand() {
        let adjusted = holm(&[0.01, 0.04, f64::NAN, 0.03, 0.2]);
        // Sorted 0.01, 0.03, 0.04, 0.2 of m = 4: 0.04, 0.09, max(0.09, 0.08), 0.2.
        let expected = [0.04, 0.09, f64::NAN, 0.09, 0.2];
        for (a, e) in adjusted.iter().zip(expected) {
            assert!((a.is_nan() && e.is_nan()) || (a - e).abs() < 1e-12, "{adjusted:?}");
        }
        assert_eq!(holm(&[0.9, 0.8]), vec![1.0, 1.0]);
    }

    /// A curve per seed, at `level` + `slope` per row + noise of width `noise`.
    fn curves(seeds: u64, slope: f64, noise: f64, trial: u64) -> Vec<(Vec<f64>, Vec<f64>)> {
        (0..seeds)
            .filter_map(|s| {
                let rows: Vec<(f64, f64)> = (1..=200u64)
                    .map(|i| {
                        let hash = vigil_nn::rng::split_mix64((trial * 1000 + s) * 1000 + i);
                        let wiggle = hash as f64 / u64::MAX as f64;
                        let level = 1.0 + 2.0 * s as f64 / (seeds - 1).max(1) as f64;
                        (i as f64 * 1000.0, level + slope * i as f64 + noise * (wiggle - 0.5))
                    })
                    .collect();
                plateau_windows(&rows)
            })
            .collect()
    }

    /// Five seeds rising steadily by 0.3 per window (20 rows) at levels 1 to 3 have not reached
    /// their plateau, however spread the levels; five flat noisy seeds pass at least 90% of the
    /// time (95% expected).
    #[test]
    fn the_plateau_test_fails_a_steady_rise_and_passes_flat_noise() {
        for trial in 0..20 {
            let rising = plateau(&curves(5, 0.3 / 20.0, 0.2, trial)).unwrap();
            assert!(!rising.met && rising.last > rising.previous, "{rising:?}");
        }
        let trials = 400;
        let passed = (0..trials).filter(|&t| plateau(&curves(5, 0.0, 1.0, t)).unwrap().met).count();
        assert!(passed as f64 >= 0.9 * trials as f64, "{passed} of {trials}");
        assert!(plateau_windows(&[]).is_none() && plateau(&[]).is_none());
    }
}
