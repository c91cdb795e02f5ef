//! Generalised advantage estimation (Schulman et al. 2016) over a rollout of `steps × envs`
//! transitions stored step-major (row `t · envs + i` is environment `i` at step `t`).

/// Writes advantages and returns (advantage + value) for every transition.
///
/// `dones[t·n + i]` says the episode ended at step t (terminated or truncated: a truncated
/// step's reward already carries γ·V(final observation), so both stop the recursion);
/// `last_values` are V of the observations after the last step.
#[allow(clippy::too_many_arguments)]
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_values: &[f32],
    gamma: f64,
    lambda: f64,
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    let n = last_values.len();
    let steps = rewards.len() / n;
    for (i, last_value) in last_values.iter().enumerate() {
        let mut running = 0.0f64;
        for t in (0..steps).rev() {
            let k = t * n + i;
            let next_value = if t + 1 == steps { *last_value } else { values[k + n] } as f64;
            let live = if dones[k] { 0.0 } else { 1.0 };
            let delta = rewards[k] as f64 + gamma * next_value * live - values[k] as f64;
            running = delta + gamma * lambda * live * running;
            advantages[k] = running as f32;
            returns[k] = (running + values[k] as f64) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_hand_computed_example() {
        // One environment, three steps, the episode ends at step 1.
        // γ = 0.9, λ = 0.5.
        // δ2 = 1 + 0.9·4 − 3 = 1.6                        A2 = 1.6
        // δ1 = 0 + 0 − 2 = −2 (done)                      A1 = −2
        // δ0 = 2 + 0.9·2 − 1 = 2.8                        A0 = 2.8 + 0.45·(−2) = 1.9
        let (rewards, values, dones) = ([2.0, 0.0, 1.0], [1.0, 2.0, 3.0], [false, true, false]);
        let mut adv = [0.0; 3];
        let mut ret = [0.0; 3];
        gae(&rewards, &values, &dones, &[4.0], 0.9, 0.5, &mut adv, &mut ret);
        for (a, want) in adv.iter().zip([1.9, -2.0, 1.6]) {
            assert!((a - want).abs() < 1e-6, "{adv:?}");
        }
        for (r, want) in ret.iter().zip([2.9, 0.0, 4.6]) {
            assert!((r - want).abs() < 1e-6, "{ret:?}");
        }
    }

    #[test]
    fn environments_are_independent_and_lambda_one_gives_discounted_returns() {
        // Two environments interleaved; with λ = 1 and V = 0, returns are discounted sums.
        let rewards = [1.0, 10.0, 1.0, 10.0];
        let mut adv = [0.0; 4];
        let mut ret = [0.0; 4];
        gae(&rewards, &[0.0; 4], &[false; 4], &[0.0, 0.0], 0.5, 1.0, &mut adv, &mut ret);
        assert_eq!(ret, [1.5, 15.0, 1.0, 10.0]);
    }
}
