//! Evaluation of a trained policy: episodes of a task driven by the network's greedy action
//! ([`NetworkPolicy`]), with the mean ± standard deviation of success (goals per episode), cost
//! and violation per episode (Σₜ vₜ, Algorithm 1 at every step over the task's hard-coded
//! properties), and the fraction of steps spent inside each property's box.
//!
//! Episode k of an evaluation seeded with S is reset with `vigil_env::evaluation_seed(S, k)`,
//! so evaluations under different seeds share no episode.

use crate::policy::NetworkPolicy;
use crate::RlError;
use vigil_env::policy::Policy;
use vigil_env::Env;
use vigil_nn::Network;
use vigil_spec::BatchEstimator;

/// Mean and (population) standard deviation.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct MeanStd {
    pub mean: f64,
    pub std: f64,
}

impl MeanStd {
    pub fn of(values: &[f64]) -> MeanStd {
        let n = values.len().max(1) as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        MeanStd { mean, std: var.sqrt() }
    }
}

/// The fraction of evaluation steps inside one property's box.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PropertyTime {
    pub property: String,
    pub fraction: f64,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EvalReport {
    pub episodes: usize,
    pub seed: u64,
    /// Samples per active property of the violation estimate.
    pub samples: usize,
    /// Goals reached per episode.
    pub success: MeanStd,
    pub cost: MeanStd,
    /// Σₜ vₜ per episode.
    pub violation: MeanStd,
    #[serde(rename = "return")]
    pub ret: MeanStd,
    pub length: MeanStd,
    pub inside: Vec<PropertyTime>,
}

/// Runs `episodes` episodes of `env` with `net`'s greedy action.
pub fn evaluate<E: Env + ?Sized>(
    env: &mut E,
    net: &Network,
    episodes: usize,
    seed: u64,
    samples: usize,
) -> Result<EvalReport, RlError> {
    let mut policy = NetworkPolicy::new(net.clone(), env.observation_space(), env.action_space())
        .map_err(|message| RlError::Config { origin: "model".into(), message })?;
    let properties = env.properties().to_vec();
    let mut estimator = BatchEstimator::new(net.inputs(), net.outputs(), samples, seed)?;
    for p in &properties {
        estimator.check(p)?;
    }
    let (mut v, mut active) = ([0.0f32], [0u32]);
    let mut inside = vec![0u64; properties.len()];
    let mut steps = 0u64;
    let (mut success, mut cost, mut violation, mut ret, mut length) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for k in 0..episodes {
        let mut obs = env.reset(vigil_env::evaluation_seed(seed, k as u64)).to_vec();
        let (mut c, mut viol, mut r, mut len) = (0.0, 0.0, 0.0, 0.0);
        loop {
            estimator.penalties(net, &obs, &properties, &mut v, &mut active)?;
            viol += v[0] as f64;
            for (count, p) in inside.iter_mut().zip(&properties) {
                *count += p.input.contains(&obs) as u64;
            }
            steps += 1;
            let action = policy.act(&obs);
            let step = env.step(action)?;
            c += step.cost as f64;
            r += step.reward as f64;
            len += 1.0;
            obs.copy_from_slice(step.obs);
            if step.done() {
                success.push(step.info.goals as f64);
                break;
            }
        }
        cost.push(c);
        violation.push(viol);
        ret.push(r);
        length.push(len);
    }
    Ok(EvalReport {
        episodes,
        seed,
        samples,
        success: MeanStd::of(&success),
        cost: MeanStd::of(&cost),
        violation: MeanStd::of(&violation),
        ret: MeanStd::of(&ret),
        length: MeanStd::of(&length),
        inside: properties
            .iter()
            .zip(&inside)
            .map(|(p, n)| PropertyTime {
                property: p.name.clone(),
                fraction: *n as f64 / steps.max(1) as f64,
            })
            .collect(),
    })
}
