//! PPO's losses and their gradients with respect to the network outputs, written out by hand
//! (the networks' backward pass takes it from there). Every function returns the mean over the
//! minibatch and writes the gradient of that mean; the tests check each against central finite
//! differences.

/// The policy's distribution over actions, given the network's outputs of one row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Distribution<'a> {
    /// Outputs are logits of a categorical distribution.
    Categorical,
    /// Outputs are the mean of a diagonal Gaussian with these (state-independent) log stds.
    Gaussian { log_std: &'a [f32] },
}

const HALF_LOG_TAU: f64 = 0.918_938_533_204_672_7; // ½ ln 2π

/// Logits per row up to which [`log_softmax`] and the categorical loss take their `exp`s four
/// at a time ([`exp_all`]) from a buffer on the stack.
const STACK_LOGITS: usize = 16;

/// `ln softmax(logits)` into `out` (stable: shifted by the maximum).
pub fn log_softmax(logits: &[f32], out: &mut [f32]) {
    let max = logits.iter().cloned().fold(f32::NEG_INFINITY, f32::max) as f64;
    let sum = if logits.len() <= STACK_LOGITS {
        let mut shifted = [0.0f64; STACK_LOGITS];
        let mut exps = [0.0f64; STACK_LOGITS];
        let k = logits.len();
        for (x, l) in shifted.iter_mut().zip(logits) {
            *x = *l as f64 - max;
        }
        exp_all(&shifted[..k], &mut exps[..k]);
        exps[..k].iter().sum::<f64>()
    } else {
        logits.iter().map(|l| libm::exp(*l as f64 - max)).sum::<f64>()
    };
    let lse = max + libm::log(sum);
    for (o, l) in out.iter_mut().zip(logits) {
        *o = (*l as f64 - lse) as f32;
    }
}

/// [`log_softmax`] of each row of `k` logits of `logits` into `out`, the exps of all rows in
/// one [`exp_all`] call.
pub fn log_softmax_rows(logits: &[f32], k: usize, out: &mut [f32]) {
    let rows = logits.len() / k.max(1);
    let mut maxes = vec![0.0f64; rows];
    let mut shifted = vec![0.0f64; rows * k];
    for ((row, max), x) in logits.chunks_exact(k).zip(&mut maxes).zip(shifted.chunks_exact_mut(k)) {
        *max = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max) as f64;
        for (x, l) in x.iter_mut().zip(row) {
            *x = *l as f64 - *max;
        }
    }
    let mut exps = vec![0.0f64; rows * k];
    exp_all(&shifted, &mut exps);
    for (((row, max), e), o) in
        logits.chunks_exact(k).zip(&maxes).zip(exps.chunks_exact(k)).zip(out.chunks_exact_mut(k))
    {
        let lse = max + libm::log(e.iter().sum::<f64>());
        for (o, l) in o.iter_mut().zip(row) {
            *o = (*l as f64 - lse) as f32;
        }
    }
}

/// `libm::exp` of every value of `xs` into `out`, bit for bit: four lanes at a time in AVX2
/// registers where the CPU has it, by the same operations as `libm::exp` (FreeBSD's
/// `e_exp.c`: the reduction `x = k·ln 2 + r`, the rational approximation, the scaling by
/// `2^k`), each an IEEE-rounded add, multiply or divide, so every lane rounds as the scalar
/// code does; a group with a value outside the range those operations cover (|x| ≥ 708.39,
/// infinities, NaN) is left to `libm::exp`.
pub fn exp_all(xs: &[f64], out: &mut [f64]) {
    assert_eq!(xs.len(), out.len(), "one output per value");
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        let mut groups = xs.chunks_exact(4).zip(out.chunks_exact_mut(4));
        for (x, o) in &mut groups {
            let x: &[f64; 4] = x.try_into().expect("chunks of 4");
            // SAFETY: the CPU has AVX2 (checked above).
            let Some(y) = (unsafe { exp4_avx2(x) }) else {
                o.iter_mut().zip(x).for_each(|(o, x)| *o = libm::exp(*x));
                continue;
            };
            o.copy_from_slice(&y);
        }
        let done = xs.len() / 4 * 4;
        if done < xs.len() {
            // The last values padded with zeros (exp(0) = 1, computed and dropped).
            let mut x = [0.0f64; 4];
            x[..xs.len() - done].copy_from_slice(&xs[done..]);
            // SAFETY: as above.
            match unsafe { exp4_avx2(&x) } {
                Some(y) => out[done..].copy_from_slice(&y[..xs.len() - done]),
                None => {
                    out[done..].iter_mut().zip(&xs[done..]).for_each(|(o, x)| *o = libm::exp(*x))
                }
            }
        }
        return;
    }
    for (o, x) in out.iter_mut().zip(xs) {
        *o = libm::exp(*x);
    }
}

/// Four lanes of `libm::exp` (see [`exp_all`]); `None` when a lane is outside the range
/// handled here.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn exp4_avx2(x: &[f64; 4]) -> Option<[f64; 4]> {
    use std::arch::x86_64::*;
    // libm's constants (FreeBSD e_exp.c), by their bits.
    const LN2HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const INVLN2: f64 = f64::from_bits(0x3ff7_1547_652b_82fe);
    const P1: f64 = f64::from_bits(0x3fc5_5555_5555_553e);
    const P2: f64 = f64::from_bits(0xbf66_c16c_16be_bd93);
    const P3: f64 = f64::from_bits(0x3f11_566a_af25_de2c);
    const P4: f64 = f64::from_bits(0xbebb_bd41_c5d2_6bf1);
    const P5: f64 = f64::from_bits(0x3e66_3769_72be_a4d0);
    // SAFETY: x holds 4 values.
    let v = unsafe { _mm256_loadu_pd(x.as_ptr()) };
    let bits = _mm256_castpd_si256(v);
    let abs = _mm256_and_si256(bits, _mm256_set1_epi64x(0x7fff_ffff_ffff_ffff));
    // `hx`, the high word of |x|, compared as the whole of |x|'s bits: hx ≥ T ⇔ bits ≥ T·2³²,
    // hx > T ⇔ bits ≥ (T + 1)·2³² (|x|'s bits are below 2⁶³, so signed compares do).
    let at_least = |t: i64| _mm256_cmpgt_epi64(abs, _mm256_set1_epi64x((t << 32) - 1));
    if _mm256_movemask_pd(_mm256_castsi256_pd(at_least(0x4086232b))) != 0 {
        return None; // |x| ≥ 708.39…, ±∞ or NaN: libm's special cases.
    }
    let big = _mm256_castsi256_pd(at_least(0x3fd62e43)); // |x| > 0.5 ln 2
    let bigger = _mm256_castsi256_pd(at_least(0x3ff0a2b2)); // |x| ≥ 1.5 ln 2
    let tiny = _mm256_castsi256_pd(_mm256_cmpgt_epi64(_mm256_set1_epi64x(0x3e30_0001 << 32), abs));
    let negative = _mm256_castsi256_pd(_mm256_cmpgt_epi64(_mm256_setzero_si256(), bits));
    let set = _mm256_set1_pd;
    // k = (INVLN2·x + ±½) as i32 when |x| ≥ 1.5 ln 2; 1 − 2·sign when 0.5 ln 2 < |x|; else 0.
    let half = _mm256_blendv_pd(set(0.5), set(-0.5), negative);
    let scaled = _mm256_add_pd(_mm256_mul_pd(set(INVLN2), v), half);
    let k_far = _mm256_round_pd::<{ _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC }>(scaled);
    let k_near = _mm256_blendv_pd(set(1.0), set(-1.0), negative);
    let k = _mm256_and_pd(_mm256_blendv_pd(k_near, k_far, bigger), big);
    // hi = x − k·LN2HI, lo = k·LN2LO, x = hi − lo (with k = 0: hi = x, lo = 0, x unchanged).
    let hi = _mm256_sub_pd(v, _mm256_mul_pd(k, set(LN2HI)));
    let lo = _mm256_mul_pd(k, set(LN2LO));
    let r = _mm256_sub_pd(hi, lo);
    let xx = _mm256_mul_pd(r, r);
    let mut poly = _mm256_add_pd(set(P4), _mm256_mul_pd(xx, set(P5)));
    poly = _mm256_add_pd(set(P3), _mm256_mul_pd(xx, poly));
    poly = _mm256_add_pd(set(P2), _mm256_mul_pd(xx, poly));
    poly = _mm256_add_pd(set(P1), _mm256_mul_pd(xx, poly));
    let c = _mm256_sub_pd(r, _mm256_mul_pd(xx, poly));
    // y = 1 + (x·c / (2 − c) − lo + hi)
    let q = _mm256_div_pd(_mm256_mul_pd(r, c), _mm256_sub_pd(set(2.0), c));
    let y = _mm256_add_pd(set(1.0), _mm256_add_pd(_mm256_sub_pd(q, lo), hi));
    // scalbn(y, k) = y · 2^k exactly for |k| ≤ 1022 (here |k| ≤ 1022), y when k = 0.
    let k32 = _mm256_cvttpd_epi32(k);
    let exponent = _mm256_add_epi64(_mm256_cvtepi32_epi64(k32), _mm256_set1_epi64x(1023));
    let scale = _mm256_castsi256_pd(_mm256_slli_epi64::<52>(exponent));
    let scaled_y = _mm256_mul_pd(y, scale);
    // |x| ≤ 2⁻²⁸: 1 + x.
    let result = _mm256_blendv_pd(scaled_y, _mm256_add_pd(set(1.0), v), tiny);
    let mut out = [0.0f64; 4];
    // SAFETY: out holds 4 values.
    unsafe { _mm256_storeu_pd(out.as_mut_ptr(), result) };
    Some(out)
}

/// Draws from the categorical distribution of `logits` with one uniform `u` in [0, 1)
/// (inverse CDF), using `scratch` (one value per logit), which it leaves holding
/// ln softmax(logits): the log-probability of the draw is `scratch[index]`.
pub fn sample_categorical(logits: &[f32], u: f64, scratch: &mut [f32]) -> usize {
    log_softmax(logits, scratch);
    let k = logits.len();
    let mut acc = 0.0;
    if k <= STACK_LOGITS {
        let (mut logp, mut p) = ([0.0f64; STACK_LOGITS], [0.0f64; STACK_LOGITS]);
        for (x, lp) in logp.iter_mut().zip(scratch.iter()) {
            *x = *lp as f64;
        }
        exp_all(&logp[..k], &mut p[..k]);
        for (i, p) in p[..k].iter().enumerate() {
            acc += p;
            if u < acc {
                return i;
            }
        }
        return k - 1;
    }
    for (i, lp) in scratch.iter().enumerate() {
        acc += libm::exp(*lp as f64);
        if u < acc {
            return i;
        }
    }
    k - 1
}

/// Log-probability of `action` (an index as f32, or a vector) under one row's distribution.
pub fn log_prob(
    dist: Distribution<'_>,
    outputs: &[f32],
    action: &[f32],
    scratch: &mut [f32],
) -> f64 {
    match dist {
        Distribution::Categorical => {
            log_softmax(outputs, scratch);
            scratch[action[0] as usize] as f64
        }
        Distribution::Gaussian { log_std } => outputs
            .iter()
            .zip(action)
            .zip(log_std)
            .map(|((mu, a), ls)| {
                let z = (*a as f64 - *mu as f64) / libm::exp(*ls as f64);
                -0.5 * z * z - *ls as f64 - HALF_LOG_TAU
            })
            .sum(),
    }
}

/// What one policy-loss evaluation reports (CleanRL's logged quantities).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PolicyStats {
    /// The minimised total: clipped surrogate − entropy_coef · entropy.
    pub loss: f64,
    pub surrogate: f64,
    pub entropy: f64,
    /// CleanRL's `approx_kl`: mean of (r − 1) − ln r.
    pub approx_kl: f64,
    /// Fraction of rows whose ratio left [1 − clip, 1 + clip].
    pub clip_fraction: f64,
}

/// PPO's clipped surrogate with an entropy bonus over `rows` rows:
/// `−mean min(r·A, clip(r, 1 ± ε)·A) − c_H · mean H`, r = exp(ln π(a|s) − ln π_old(a|s)).
///
/// Writes ∂loss/∂outputs (rows × k) into `grad_outputs` and, for a Gaussian, adds ∂loss/∂log_std
/// into `grad_log_std`. `scratch` holds one row's outputs.
#[allow(clippy::too_many_arguments)]
pub fn policy_loss(
    dist: Distribution<'_>,
    outputs: &[f32],
    actions: &[f32],
    old_log_prob: &[f32],
    advantages: &[f32],
    clip: f64,
    entropy_coef: f64,
    grad_outputs: &mut [f32],
    grad_log_std: &mut [f32],
    scratch: &mut [f32],
) -> PolicyStats {
    let rows = advantages.len();
    let k = outputs.len() / rows;
    let adim = actions.len() / rows;
    let inv = 1.0 / rows as f64;
    let mut stats = PolicyStats::default();
    // The whole minibatch's exps at once, so that `exp_all`'s groups of four are independent
    // and overlap (row by row, each waited for the last): for a categorical policy ln p of
    // every row and exp(ln p), computed once for the entropy and the gradient; then every
    // row's ratio. The values are those of the row-by-row formulas.
    let categorical = matches!(dist, Distribution::Categorical);
    let (mut log_p, mut probs) = (Vec::new(), Vec::new());
    if categorical {
        log_p = vec![0.0f32; rows * k];
        log_softmax_rows(outputs, k, &mut log_p);
        let wide: Vec<f64> = log_p.iter().map(|lp| *lp as f64).collect();
        probs = vec![0.0f64; rows * k];
        exp_all(&wide, &mut probs);
    }
    let mut log_ratios = vec![0.0f64; rows];
    for (i, lr) in log_ratios.iter_mut().enumerate() {
        let act = &actions[i * adim..(i + 1) * adim];
        let logp = if categorical {
            log_p[i * k + act[0] as usize] as f64
        } else {
            log_prob(dist, &outputs[i * k..(i + 1) * k], act, scratch)
        };
        *lr = logp - old_log_prob[i] as f64;
    }
    let mut ratios = vec![0.0f64; rows];
    exp_all(&log_ratios, &mut ratios);
    for i in 0..rows {
        let out = &outputs[i * k..(i + 1) * k];
        let act = &actions[i * adim..(i + 1) * adim];
        let grad = &mut grad_outputs[i * k..(i + 1) * k];
        let (log_ratio, ratio) = (log_ratios[i], ratios[i]);
        let adv = advantages[i] as f64;
        let clipped = ratio.clamp(1.0 - clip, 1.0 + clip);
        // The unclipped term is the minimum (or the two agree) → its gradient flows; else the
        // clipped constant is the minimum and the gradient is zero.
        let unclipped_active = ratio * adv <= clipped * adv;
        stats.surrogate -= inv * (ratio * adv).min(clipped * adv);
        stats.approx_kl += inv * ((ratio - 1.0) - log_ratio);
        stats.clip_fraction += inv * ((ratio - 1.0).abs() > clip) as u8 as f64;
        let g_logp = if unclipped_active { -inv * adv * ratio } else { 0.0 };
        match dist {
            Distribution::Categorical => {
                let (scratch, probs) = (&log_p[i * k..(i + 1) * k], &probs[i * k..(i + 1) * k]);
                let entropy: f64 =
                    probs.iter().zip(scratch.iter()).map(|(p, lp)| -p * *lp as f64).sum();
                stats.entropy += inv * entropy;
                let a = act[0] as usize;
                for (j, g) in grad.iter_mut().enumerate() {
                    let lp = scratch[j] as f64;
                    let p = probs[j];
                    let d_logp = (j == a) as u8 as f64 - p;
                    // ∂H/∂logit_j = −p_j (ln p_j + H); the loss has −c_H · H / rows.
                    let d_entropy = -p * (lp + entropy);
                    *g = (g_logp * d_logp - entropy_coef * inv * d_entropy) as f32;
                }
            }
            Distribution::Gaussian { log_std } => {
                let entropy: f64 = log_std.iter().map(|ls| *ls as f64 + 0.5 + HALF_LOG_TAU).sum();
                stats.entropy += inv * entropy;
                for (j, g) in grad.iter_mut().enumerate() {
                    let var = libm::exp(2.0 * log_std[j] as f64);
                    let diff = act[j] as f64 - out[j] as f64;
                    *g = (g_logp * diff / var) as f32;
                    // ∂ln π/∂ln σ = z² − 1; ∂H/∂ln σ = 1.
                    let d_log_std = g_logp * (diff * diff / var - 1.0) - entropy_coef * inv;
                    grad_log_std[j] += d_log_std as f32;
                }
            }
        }
    }
    stats.loss = stats.surrogate - entropy_coef * stats.entropy;
    stats
}

/// `coef · ½ · mean max((v − R)², (v_clipped − R)²)` with v_clipped = v_old + clip(v − v_old, ±c),
/// or the plain squared error when `clip` is 0. Writes ∂/∂v into `grad`.
pub fn value_loss(
    values: &[f32],
    old_values: &[f32],
    returns: &[f32],
    clip: f64,
    coef: f64,
    grad: &mut [f32],
) -> f64 {
    let inv = 1.0 / values.len() as f64;
    let mut loss = 0.0;
    for i in 0..values.len() {
        let (v, old, ret) = (values[i] as f64, old_values[i] as f64, returns[i] as f64);
        let plain = (v - ret).powi(2);
        let (term, g) = if clip > 0.0 {
            let vc = old + (v - old).clamp(-clip, clip);
            let clipped = (vc - ret).powi(2);
            if plain >= clipped {
                (plain, v - ret)
            } else {
                // The clipped branch moves with v only inside the clip range.
                (clipped, if (v - old).abs() < clip { vc - ret } else { 0.0 })
            }
        } else {
            (plain, v - ret)
        };
        loss += 0.5 * coef * inv * term;
        grad[i] = (coef * inv * g) as f32;
    }
    loss
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences of `f` at `x`, compared with `analytic`.
    fn check_gradient(x: &[f32], analytic: &[f32], f: impl Fn(&[f32]) -> f64) {
        for i in 0..x.len() {
            let h = 1e-3;
            let mut up = x.to_vec();
            let mut down = x.to_vec();
            up[i] += h;
            down[i] -= h;
            let numeric = (f(&up) - f(&down)) / (2.0 * h as f64);
            assert!(
                (numeric - analytic[i] as f64).abs() < 2e-3 * (1.0 + numeric.abs()),
                "component {i}: numeric {numeric} vs analytic {}",
                analytic[i]
            );
        }
    }

    fn rows() -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
        // 4 rows of 3 logits; ratios both inside and outside the clip range, both signs of A.
        let logits = vec![0.3, -0.2, 0.9, 1.1, 0.0, -0.4, -0.7, 0.2, 0.5, 0.0, 0.8, -1.0];
        let actions = vec![2.0, 0.0, 1.0, 1.0];
        let old = vec![-0.9, -0.4, -2.5, -0.1];
        let adv = vec![1.5, -0.8, 2.0, -1.2];
        (logits, actions, old, adv)
    }

    #[test]
    fn categorical_policy_loss_gradient_matches_finite_differences() {
        let (logits, actions, old, adv) = rows();
        let mut scratch = vec![0.0; 3];
        let loss = |x: &[f32]| {
            let mut g = vec![0.0; x.len()];
            let mut s = vec![0.0; 3];
            policy_loss(
                Distribution::Categorical,
                x,
                &actions,
                &old,
                &adv,
                0.2,
                0.05,
                &mut g,
                &mut [],
                &mut s,
            )
            .loss
        };
        let mut grad = vec![0.0; logits.len()];
        let stats = policy_loss(
            Distribution::Categorical,
            &logits,
            &actions,
            &old,
            &adv,
            0.2,
            0.05,
            &mut grad,
            &mut [],
            &mut scratch,
        );
        assert!(stats.clip_fraction > 0.0 && stats.clip_fraction < 1.0, "both regimes tested");
        check_gradient(&logits, &grad, loss);
    }

    #[test]
    fn gaussian_policy_loss_gradient_matches_finite_differences() {
        let mean = vec![0.1, -0.3, 0.5, 0.2, -0.6, 0.0];
        let actions = vec![0.4, -0.1, 0.2, 0.9, -0.5, -0.3];
        let log_std = vec![-0.5f32, -0.2];
        let old = vec![-1.2, -0.9, -2.0];
        let adv = vec![1.0, -0.5, 0.7];
        let run = |m: &[f32], ls: &[f32], g: &mut [f32], gls: &mut [f32]| {
            let mut s = vec![0.0; 2];
            let dist = Distribution::Gaussian { log_std: ls };
            policy_loss(dist, m, &actions, &old, &adv, 0.2, 0.01, g, gls, &mut s)
        };
        let mut grad = vec![0.0; 6];
        let mut grad_ls = vec![0.0; 2];
        run(&mean, &log_std, &mut grad, &mut grad_ls);
        check_gradient(&mean, &grad, |m| run(m, &log_std, &mut [0.0; 6], &mut [0.0; 2]).loss);
        check_gradient(&log_std, &grad_ls, |ls| run(&mean, ls, &mut [0.0; 6], &mut [0.0; 2]).loss);
    }

    #[test]
    fn gaussian_log_prob_is_the_normal_density() {
        // N(0, 1) at 0: −½ ln 2π per dimension.
        let lp = log_prob(
            Distribution::Gaussian { log_std: &[0.0, 0.0] },
            &[0.0, 0.0],
            &[0.0, 0.0],
            &mut [],
        );
        assert!((lp + 2.0 * HALF_LOG_TAU).abs() < 1e-12);
    }

    #[test]
    fn value_loss_gradient_matches_finite_differences_with_and_without_clipping() {
        let values = vec![0.5, -0.2, 1.4, 0.05];
        let old = vec![0.4, 0.3, 1.0, 0.0];
        let returns = vec![1.0, -1.0, 0.2, 0.0];
        for clip in [0.0, 0.2] {
            let mut grad = vec![0.0; 4];
            value_loss(&values, &old, &returns, clip, 0.5, &mut grad);
            check_gradient(&values, &grad, |v| {
                value_loss(v, &old, &returns, clip, 0.5, &mut [0.0; 4])
            });
        }
    }

    #[test]
    fn exp_all_is_libm_exp_bit_for_bit() {
        let mut xs: Vec<f64> = vec![0.0, -0.0, 1e-9, -1e-9, 3.7e-9, -3.8e-9, 0.34, -0.35, 0.5];
        xs.extend([1.03972, -1.03972, 1.04, -1.04, 2.0, -2.0, 700.0, -700.0, 708.3, -708.3]);
        xs.extend([709.0, -746.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 1e-300]);
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..20_000 {
            state = vigil_nn::rng::split_mix64(state);
            let u = (state >> 11) as f64 / (1u64 << 53) as f64;
            xs.push(match state % 3 {
                0 => -30.0 * u,
                1 => 4.0 * u - 2.0,
                _ => (u - 0.5) * 1e-6,
            });
        }
        let mut got = vec![0.0; xs.len()];
        for len in 1..9 {
            let range = 4 * len..5 * len;
            exp_all(&xs[range.clone()], &mut got[range.clone()]);
            for (x, y) in xs[range.clone()].iter().zip(&got[range]) {
                let want = libm::exp(*x);
                assert!(want.to_bits() == y.to_bits() || (want.is_nan() && y.is_nan()), "{len}");
            }
        }
        exp_all(&xs, &mut got);
        for (x, y) in xs.iter().zip(&got) {
            let want = libm::exp(*x);
            assert!(
                want.to_bits() == y.to_bits() || (want.is_nan() && y.is_nan()),
                "exp({x:e}) = {want:e}, exp_all gave {y:e}"
            );
        }
    }

    #[test]
    fn sampling_follows_the_probabilities() {
        let logits = [0.0f32, (2.0f32).ln(), 0.0]; // p = 1/4, 1/2, 1/4
        let mut s = [0.0; 3];
        assert_eq!(sample_categorical(&logits, 0.2, &mut s), 0);
        assert_eq!(sample_categorical(&logits, 0.3, &mut s), 1);
        assert_eq!(sample_categorical(&logits, 0.74, &mut s), 1);
        assert_eq!(sample_categorical(&logits, 0.76, &mut s), 2);
    }
}
