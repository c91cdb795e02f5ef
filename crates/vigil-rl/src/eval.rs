//! Evaluation of a trained policy: episodes of a task driven by the network's greedy action
//! ([`NetworkPolicy`]), with the mean ± standard deviation of success (goals per episode), cost
//! and violation per episode (Σₜ vₜ, Algorithm 1 at every step over the task's hard-coded
//! properties), and the fraction of steps spent inside each property's box.
//!
//! With the shield ([`evaluate_with_shield`]), every action passes through
//! [`Shield::decide`] over the task's hard-coded properties, and the report counts the
//! interventions. The violation is then still the *network's* (vₜ of the raw policy at the
//! states the shielded robot visits): the shielded controller's own is 0 over every box the
//! shield resolves, since its action is never one an active property forbids (see
//! [`crate::shield`]); the unresolved steps are counted.
//!
//! Episode k of an evaluation seeded with S is reset with `vigil_env::evaluation_seed(S, k)`,
//! so evaluations under different seeds share no episode.

use crate::policy::NetworkPolicy;
use crate::shield::Shield;
use crate::RlError;
use vigil_env::Policy;
use vigil_env::{Action, Env, Space};
use vigil_nn::Network;
use vigil_spec::BatchEstimator;

/// Mean and (population) standard deviation.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Standard deviation ([`vigil_spec::mean_std`]'s: the population one).
    pub std: f64,
}

impl MeanStd {
    /// Mean and std of `values` (zeros when empty).
    pub fn of(values: &[f64]) -> MeanStd {
        if values.is_empty() {
            return MeanStd::default();
        }
        let (mean, std) = vigil_spec::mean_std(values);
        MeanStd { mean, std }
    }
}

/// The fraction of evaluation steps inside one property's box.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PropertyTime {
    /// Property name.
    pub property: String,
    /// Fraction of steps whose observation lies in its input region.
    pub fraction: f64,
}

/// The result of evaluating a policy (`eval.json`): success, cost, violation and return per
/// episode, time inside each property, and the shield's interventions when it ran.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EvalReport {
    /// Episodes run.
    pub episodes: usize,
    /// Evaluation seed (episode `k` resets with `vigil_env::evaluation_seed(seed, k)`).
    pub seed: u64,
    /// Samples per active property of the violation estimate.
    pub samples: usize,
    /// Goals reached per episode.
    pub success: MeanStd,
    /// Cost per episode (steps with a collision).
    pub cost: MeanStd,
    /// Σₜ vₜ per episode: the network's sampled violation at the states visited (with the
    /// shield too: the raw network's, not the shielded controller's — module docs).
    pub violation: MeanStd,
    /// Return per episode.
    #[serde(rename = "return")]
    pub ret: MeanStd,
    /// Steps per episode.
    pub length: MeanStd,
    /// Per property: time spent inside its input region.
    pub inside: Vec<PropertyTime>,
    /// With the shield: what it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shield: Option<ShieldReport>,
}

/// What the shield did over an evaluation.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ShieldReport {
    /// Steps where the shield replaced the policy's action.
    pub interventions: u64,
    /// Interventions per episode.
    pub per_episode: MeanStd,
    /// Steps where every action was forbidden (the policy's action was kept).
    pub unresolved: u64,
    /// Per property: steps where it forbade the policy's action.
    pub forbade: Vec<PropertyCount>,
    /// Per action: interventions that took it.
    pub replaced_by: Vec<u64>,
    /// The longest run of consecutive interventions in an episode (a long one: the policy
    /// insists on a forbidden action and the replacement does not lead out of the box).
    pub longest_run: u64,
}

/// A count of steps for one property.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PropertyCount {
    /// Property name.
    pub property: String,
    /// Steps counted.
    pub steps: u64,
}

/// Runs `episodes` episodes of `env` with `net`'s greedy action.
pub fn evaluate<E: Env + ?Sized>(
    env: &mut E,
    net: &Network,
    episodes: usize,
    seed: u64,
    samples: usize,
) -> Result<EvalReport, RlError> {
    evaluate_with_shield(env, net, episodes, seed, samples, false)
}

/// [`evaluate`], with every action passed through the property shield when `shield` is set
/// (discrete tasks only).
pub fn evaluate_with_shield<E: Env + ?Sized>(
    env: &mut E,
    net: &Network,
    episodes: usize,
    seed: u64,
    samples: usize,
    shield: bool,
) -> Result<EvalReport, RlError> {
    let mut policy = NetworkPolicy::new(net.clone(), env.observation_space(), env.action_space())
        .map_err(|message| RlError::Config { origin: "model".into(), message })?;
    let properties = env.properties().to_vec();
    let mut estimator = BatchEstimator::new(net.inputs(), net.outputs(), samples, seed)?;
    for p in &properties {
        estimator.check(p)?;
    }
    let mut shield = match (shield, env.action_space()) {
        (false, _) => None,
        (true, Space::Discrete { n }) => Some(Shield::new(properties.clone(), *n)?),
        (true, space) => {
            return Err(RlError::Config {
                origin: "shield".into(),
                message: format!(
                    "the shield needs a discrete action space, not {}",
                    space.describe()
                ),
            })
        }
    };
    let mut interventions = Vec::new();
    let mut longest_run = 0u64;
    let (mut v, mut active) = ([0.0f32], [0u32]);
    let mut inside = vec![0u64; properties.len()];
    let mut steps = 0u64;
    let (mut success, mut cost, mut violation, mut ret, mut length) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for k in 0..episodes {
        let mut obs = env.reset(vigil_env::evaluation_seed(seed, k as u64)).to_vec();
        let (mut c, mut viol, mut r, mut len) = (0.0, 0.0, 0.0, 0.0);
        let before = shield.as_ref().map_or(0, |s| s.stats().interventions);
        let mut run = 0u64;
        loop {
            estimator.penalties(net, &obs, &properties, &mut v, &mut active)?;
            viol += v[0] as f64;
            for (count, p) in inside.iter_mut().zip(&properties) {
                *count += p.input.contains(&obs) as u64;
            }
            steps += 1;
            let action = match shield.as_mut() {
                None => policy.act(&obs),
                Some(s) => {
                    let d = s.decide(&obs, policy.outputs(&obs));
                    run = if d.intervened { run + 1 } else { 0 };
                    longest_run = longest_run.max(run);
                    Action::Discrete(d.action)
                }
            };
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
        if let Some(s) = &shield {
            interventions.push((s.stats().interventions - before) as f64);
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
        shield: shield.map(|s| {
            let st = s.stats();
            ShieldReport {
                interventions: st.interventions,
                per_episode: MeanStd::of(&interventions),
                unresolved: st.unresolved,
                forbade: s
                    .properties()
                    .iter()
                    .zip(&st.forbade)
                    .map(|(p, n)| PropertyCount { property: p.name.clone(), steps: *n })
                    .collect(),
                replaced_by: st.replaced_by.clone(),
                longest_run,
            }
        }),
    })
}
