//! What `vigil rollout` and `vigil render` share: the `--env` argument (built by
//! `vigil_env::make_task`), loading a model checked against the task's spaces, and the
//! [`Driver`] that picks the actions — the network policy of `vigil eval` and the ROS node, a
//! seeded random policy or the scripted one.

use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use std::path::Path;
use vigil_env::{Action, Env, NavEnv, Space};
use vigil_env::{GreedyPolicy, Policy, RandomPolicy};
use vigil_nn::Network;
use vigil_rl::NetworkPolicy;

/// The `--env` argument of `vigil rollout` and `vigil render`.
#[derive(clap::Args)]
pub struct TaskArg {
    /// Task: a built-in name (see `vigil envs`) or a path to a task .toml file.
    #[arg(long)]
    pub env: String,
}

/// Who picks the actions when no model is given.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PolicyKind {
    /// Uniform random actions (seeded).
    Random,
    /// Scripted: head for the goal, turn away from close obstacles.
    Greedy,
}

/// A network (the policy `vigil eval` and the ROS node use), a seeded random policy or the
/// scripted one.
pub(crate) enum Driver {
    // Boxed: the network policy is several times the size of the others.
    Net(Box<NetworkPolicy>),
    Random(RandomPolicy),
    Greedy(GreedyPolicy),
}

impl Driver {
    pub fn new(env: &NavEnv, model: Option<&Network>, kind: PolicyKind, seed: u64) -> Driver {
        match (model, kind) {
            (Some(net), _) => Driver::Net(Box::new(
                NetworkPolicy::new(net.clone(), env.observation_space(), env.action_space())
                    .expect("load_model checked the model against the task"),
            )),
            // A seed stream apart from the environment's.
            (None, PolicyKind::Random) => {
                Driver::Random(RandomPolicy::new(env.action_space(), seed ^ 0x5EED_F00D))
            }
            (None, PolicyKind::Greedy) => Driver::Greedy(GreedyPolicy::new(env)),
        }
    }

    /// How reports name the policy: the model path, or `random` / `greedy`.
    pub fn name(model: Option<&Path>, kind: PolicyKind) -> String {
        match model {
            Some(p) => p.display().to_string(),
            None => format!("{kind:?}").to_lowercase(),
        }
    }
}

impl Policy for Driver {
    fn act(&mut self, obs: &[f32]) -> Action<'_> {
        match self {
            Driver::Net(p) => p.act(obs),
            Driver::Random(p) => p.act(obs),
            Driver::Greedy(p) => p.act(obs),
        }
    }
}

/// The network at `path` (.safetensors or .onnx), checked against the task's spaces.
pub fn load_model(path: &Path, env: &NavEnv) -> Result<Network> {
    let net =
        vigil_nn::load(path).with_context(|| format!("cannot load model {}", path.display()))?;
    let inputs = env.observation_space().dim();
    if net.inputs() != inputs {
        bail!(
            "model {} has {} inputs but task `{}` observes {inputs} values",
            path.display(),
            net.inputs(),
            env.name()
        );
    }
    let want = match env.action_space() {
        Space::Discrete { n } => *n,
        Space::Box { lo, .. } => lo.len(),
    };
    if net.outputs() != want {
        bail!(
            "model {} has {} outputs but task `{}` has action space {} (needs {want})",
            path.display(),
            net.outputs(),
            env.name(),
            env.action_space().describe()
        );
    }
    Ok(net)
}
