//! The statistics of the report: mean ± standard deviation, the two-sided Mann–Whitney U test
//! with its effect size, and the plateau criterion of a success curve.

use serde::{Deserialize, Serialize};

/// Mean and sample standard deviation (n − 1; 0 for one value, NaN for none).
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, var.sqrt())
}

/// The outcome of a two-sided Mann–Whitney U test of `x` against `y`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MannWhitney {
    /// U of `x`: the pairs (xᵢ, yⱼ) with xᵢ > yⱼ, ties counting ½.
    pub u: f64,
    /// Two-sided p-value.
    pub p: f64,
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
        let p = (2.0 * below.min(above) / total).min(1.0);
        return Some(MannWhitney { u, p, effect, exact: true });
    }
    let mu = m1 * m2 / 2.0;
    let nn = m1 + m2;
    let tie_term: f64 = ties.iter().map(|t| t * t * t - t).sum::<f64>() / (nn * (nn - 1.0));
    let sigma = (m1 * m2 / 12.0 * ((nn + 1.0) - tie_term)).sqrt();
    let p = if sigma == 0.0 {
        1.0
    } else {
        let z = ((u.max(m1 * m2 - u) - mu) - 0.5) / sigma;
        (libm::erfc(z.max(0.0) / std::f64::consts::SQRT_2)).min(1.0)
    };
    Some(MannWhitney { u, p, effect, exact: false })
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

/// The plateau criterion of a curve (`vigil reproduce`'s convergence check): over the last 10%
/// of the steps the mean success differs from the mean over the 10% before by at most one
/// standard error of the latter. With several seeds the window means are per seed and the
/// standard error is over seeds; with one seed it is over the rows of the earlier window.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plateau {
    /// Mean over the last 10% of steps.
    pub last: f64,
    /// Mean over the 10% before.
    pub previous: f64,
    /// One standard error of `previous`.
    pub standard_error: f64,
    /// |last − previous| ≤ standard_error.
    pub met: bool,
}

/// The fraction of the steps in each window of [`Plateau`].
pub const PLATEAU_WINDOW: f64 = 0.1;

/// [`Plateau`] of curves given as (step, value) rows, one curve per seed (NaN values left out).
pub fn plateau(curves: &[Vec<(f64, f64)>]) -> Option<Plateau> {
    let windows: Vec<(Vec<f64>, Vec<f64>)> = curves
        .iter()
        .filter_map(|rows| {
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
        })
        .collect();
    let (last, previous, standard_error) = match windows.as_slice() {
        [] => return None,
        [(last, previous)] => {
            let (p, sd) = mean_std(previous);
            (mean_std(last).0, p, sd / (previous.len() as f64).sqrt())
        }
        many => {
            let lasts: Vec<f64> = many.iter().map(|w| mean_std(&w.0).0).collect();
            let previous: Vec<f64> = many.iter().map(|w| mean_std(&w.1).0).collect();
            let (p, sd) = mean_std(&previous);
            (mean_std(&lasts).0, p, sd / (previous.len() as f64).sqrt())
        }
    };
    let met = (last - previous).abs() <= standard_error;
    Some(Plateau { last, previous, standard_error, met })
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

    #[test]
    fn a_flat_curve_meets_the_plateau_and_a_rising_one_does_not() {
        let noisy = |slope: f64, seed: u64| -> Vec<(f64, f64)> {
            (1..=200)
                .map(|i| {
                    let wiggle = ((i as u64 * 2654435761 + seed * 97) % 1000) as f64 / 1000.0;
                    // Seeds plateau at different levels, as trained policies do.
                    (i as f64 * 1000.0, 3.0 + 0.3 * seed as f64 + slope * i as f64 + 0.2 * wiggle)
                })
                .collect()
        };
        let flat: Vec<_> = (0..5).map(|s| noisy(0.0, s)).collect();
        assert!(plateau(&flat).unwrap().met);
        let rising: Vec<_> = (0..5).map(|s| noisy(0.05, s)).collect();
        let p = plateau(&rising).unwrap();
        assert!(!p.met && p.last > p.previous, "{p:?}");
        assert!(plateau(&[vec![]]).is_none());
    }
}
