//! Training configuration: one TOML file per task × algorithm (`configs/<task>/<algo>.toml`).
//!
//! Every hyperparameter is a named field with a documented default; unknown keys are errors
//! naming the key, and a section that the algorithm does not use (`[dqn]` in a PPO config) is an
//! error too, so a typo never silently falls back to a default. The resolved configuration
//! (defaults filled in, command-line overrides applied) is saved with every run.

use crate::RlError;
use serde::{Deserialize, Serialize};
use vigil_nn::SpecBound;

/// The learner.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// Proximal Policy Optimisation (Schulman et al. 2017), CleanRL's formulation.
    Ppo,
    /// PPO with a cost critic and a Lagrange multiplier on the episode cost.
    Lppo,
    /// Dueling (Wang et al. 2016) Double (van Hasselt et al. 2016) DQN.
    DuelDdqn,
}

/// What is subtracted from the reward (the paper's Equation 4: maximise E[Σ γᵗ (rₜ − Zₜ)]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PenaltyKind {
    /// Z = 0.
    None,
    /// Z = w · costₜ: the indicator-cost baseline.
    Cost,
    /// Z = w · vₜ: Algorithm 1's sampled violation at sₜ over the properties containing sₜ.
    Violation,
}

/// The input set vₜ samples for a property active at sₜ.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Precondition {
    /// The property's own input set (the paper's per-input boxes, Algorithm 1).
    #[default]
    Property,
    /// The property's input set cut to the box sₜ ± ε (`precondition_eps`): how unsafe the
    /// policy is near the state, not over the whole box (an ablation).
    AroundState,
}

/// How the Lagrange multiplier follows the constraint violation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LagrangeMethod {
    /// Gradient ascent by Adam on λ, projected onto λ ≥ 0 (OmniSafe's Lagrange multiplier).
    Adam,
    /// PID Lagrangian (Stooke, Achiam and Abbeel 2020).
    Pid,
}

/// The activation between hidden layers of every network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HiddenActivation {
    /// ReLU (the verifier's tightest relaxation: exact on stable units).
    Relu,
    /// tanh (CleanRL's continuous-action default; the verifier bounds it too).
    Tanh,
}

impl HiddenActivation {
    /// The network activation it stands for.
    pub fn activation(self) -> vigil_nn::Activation {
        match self {
            HiddenActivation::Relu => vigil_nn::Activation::Relu,
            HiddenActivation::Tanh => vigil_nn::Activation::Tanh,
        }
    }
}

/// A whole training configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The learner: PPO, LPPO or Dueling Double DQN.
    pub algorithm: Algorithm,
    /// A built-in task name (`fixed-obs-nt`, …) or the path of a task `.toml` file.
    pub env: String,
    /// Train on the task's continuous-action variant ((v, ω) in [−1, 1]²); PPO and LPPO only.
    #[serde(default)]
    pub continuous: bool,
    /// Seed of every random choice of the run (networks, episodes, minibatches).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Environment steps in total (over all parallel environments).
    pub steps: u64,
    /// Parallel environments.
    #[serde(default = "default_envs")]
    pub envs: usize,
    /// Logged rows (PPO iterations, DQN blocks) between checkpoints.
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: u64,
    /// Policy snapshots kept during training (`snapshots/step-<N>.safetensors`), at this many
    /// steps drawn uniformly from the run's seed (for "best model" choices and checks of the
    /// verifier over training; 0: none).
    #[serde(default)]
    pub snapshots: usize,
    /// Hidden sizes and activation.
    #[serde(default)]
    pub network: NetworkConfig,
    /// The reward penalty Z.
    #[serde(default)]
    pub penalty: PenaltyConfig,
    /// A loss on the properties beside the learner's own: a hinge on sampled points, or on
    /// interval bounds over sub-boxes (certified training). Absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub property_loss: Option<PropertyLossConfig>,
    /// PPO's hyperparameters (PPO and LPPO; filled with defaults when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ppo: Option<PpoConfig>,
    /// The Lagrange multiplier's settings (LPPO).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lagrange: Option<LagrangeConfig>,
    /// DQN's hyperparameters (DuelDDQN).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dqn: Option<DqnConfig>,
    /// The evaluation written at the end of training.
    #[serde(default)]
    pub eval: EvalConfig,
}

fn default_seed() -> u64 {
    0
}
fn default_envs() -> usize {
    16
}
fn default_checkpoint_every() -> u64 {
    10
}

/// The networks' architecture.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// Hidden layer sizes of every network (policy, critics, Q). Dueling DQN shares all but
    /// the last and gives its value and advantage streams one last-size layer each (the saved
    /// Q-network's last hidden layer is twice as wide).
    pub hidden: Vec<usize>,
    /// Activation between hidden layers.
    pub activation: HiddenActivation,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        NetworkConfig { hidden: vec![64, 64], activation: HiddenActivation::Relu }
    }
}

/// Most samples per active property and step of an episode (`penalty.samples` of a training
/// run, `--samples` of `vigil eval`): an estimate runs at every step of every episode, so the
/// cap is a thousandth of a one-off estimate's ([`vigil_spec::MAX_ESTIMATE_SAMPLES`]) —
/// minutes, not days.
pub const MAX_STEP_SAMPLES: usize = 1_000_000;

/// The reward penalty Z ∈ {none, cost, violation} (the paper's Equation 4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PenaltyConfig {
    /// Which penalty.
    pub kind: PenaltyKind,
    /// w in Z = w · cost or w · v.
    pub weight: f64,
    /// The weight ramps linearly from 0 to `weight` over this many environment steps (0: none).
    pub warmup_steps: u64,
    /// m: samples per active property in Algorithm 1 (at most [`MAX_STEP_SAMPLES`]).
    pub samples: usize,
    /// Which input set vₜ samples for each active property (violation penalty).
    pub precondition: Precondition,
    /// ε of `precondition = "around-state"`: the box sₜ ± ε, the same ε for every input.
    pub precondition_eps: f64,
    /// Add online properties on unsafe steps that no property covers (violation penalty only).
    pub online: bool,
    /// ε of the online property box s ± ε.
    pub online_eps: f64,
    /// δ: continuous actions forbid outputs within ± δ of the action taken.
    pub action_radius: f64,
    /// The online store keeps at most this many properties, evicting the oldest.
    pub online_max: usize,
    /// Also add an online property after an unsafe step inside properties' boxes when none of
    /// them forbids the action taken. By default only a step outside every box adds one (the
    /// specification's "not covered by any property"), so a costly action that a box allows —
    /// driving on into a wall inside p_left's box — is never penalised (BENCHMARKS.md,
    /// "Certified training").
    pub online_in_boxes: bool,
}

impl Default for PenaltyConfig {
    fn default() -> Self {
        PenaltyConfig {
            kind: PenaltyKind::None,
            weight: 1.0,
            warmup_steps: 0,
            samples: 100,
            precondition: Precondition::Property,
            precondition_eps: 0.05,
            online: true,
            online_eps: vigil_env::properties::DEFAULT_ONLINE_EPS,
            action_radius: vigil_env::properties::DEFAULT_ACTION_RADIUS,
            online_max: 256,
            online_in_boxes: false,
        }
    }
}

impl PenaltyConfig {
    /// The penalty weight after `step` environment steps.
    pub fn weight_at(&self, step: u64) -> f64 {
        if self.warmup_steps == 0 {
            self.weight
        } else {
            self.weight * (step as f64 / self.warmup_steps as f64).min(1.0)
        }
    }
}

/// What the property loss is taken over.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PropertyLossMode {
    /// The hinge at points drawn uniformly from the properties' input sets.
    Sampled,
    /// The hinge on interval bounds (IBP) of the margin over sub-boxes of each property,
    /// reached from the sampled hinge by the warm-up schedule.
    Certified,
}

/// The property loss `weight · mean relu(κ − margin)`, added to the policy's (PPO's actor's,
/// DQN's Q-network's) loss at every update. A property's margin at an output `y` is
/// `min over its unsafe conjunctions of max over their rows of (c·y − rhs)`: positive exactly
/// when `y` is safe; for "the arg-max is forbidden" it is `max allowed − max forbidden`, so the
/// hinge is `relu(max forbidden − max allowed + κ)`; for a continuous policy's near-action set
/// it is how far `y` lies outside it, row by row.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PropertyLossConfig {
    /// Sampled points, or certified bounds.
    pub mode: PropertyLossMode,
    /// The loss's weight beside the learner's loss (0: logged, not trained on).
    pub weight: f64,
    /// κ: the margin asked for, in output units (logits or Q-values).
    pub kappa: f64,
    /// Points drawn per update: as many for each hard-coded property as for the online ones
    /// together.
    pub points: usize,
    /// Certified: sub-boxes each hard-coded property's box is split into (first where the
    /// other properties' boxes begin and end, then by halving the widest side of the widest
    /// box); an online property is one box, and when there are more online properties than
    /// this (or than `boxes_per_update`, when given), this many of them drawn at random share
    /// their part of each update.
    pub sub_boxes: usize,
    /// Certified: sub-boxes of each hard-coded property bounded per update, drawn at random
    /// from its `sub_boxes` (absent: all of them). A fine partition sampled keeps the cost of a
    /// coarse one while each small cell may be proven with its own action.
    pub boxes_per_update: Option<usize>,
    /// Certified: each bounded sub-box is replaced, at every update, by a box this fraction of
    /// its size at a uniformly random place inside it (SABR-style, Müller et al. 2023: small
    /// boxes regularise less than the whole); 1, the default: the sub-box itself.
    pub box_scale: f64,
    /// Certified: how the margin is bounded over a sub-box — `"ibp"` (interval bounds) or
    /// `"crown-ibp"` (the larger of those and a linear back-substitution through them: tighter,
    /// several times the cost).
    pub bound: SpecBound,
    /// Environment steps before the loss is trained on (it is measured and logged from the
    /// first update): a policy that first learns the task under the loss alone can settle on
    /// standing still, which every property allows (BENCHMARKS.md, "Certified training").
    pub start: u64,
    /// Certified: environment steps on the sampled hinge alone before the bound enters.
    pub warmup_start: u64,
    /// Certified: over this many steps the bound's weight β ramps from 0 to 1 and the bounded
    /// boxes grow from their centres to their full size (the loss is sampled + β·bound over
    /// the boxes shrunk by β).
    pub warmup_steps: u64,
    /// Train on the online properties too (when the penalty keeps them).
    pub online: bool,
}

impl Default for PropertyLossConfig {
    fn default() -> Self {
        PropertyLossConfig {
            mode: PropertyLossMode::Sampled,
            weight: 1.0,
            kappa: 0.5,
            points: 256,
            sub_boxes: 64,
            boxes_per_update: None,
            box_scale: 1.0,
            bound: SpecBound::Interval,
            start: 0,
            warmup_start: 0,
            warmup_steps: 0,
            online: true,
        }
    }
}

impl PropertyLossConfig {
    /// β after `step` environment steps: the bound's weight in the loss (0 for sampled).
    pub fn beta_at(&self, step: u64) -> f64 {
        match self.mode {
            PropertyLossMode::Sampled => 0.0,
            PropertyLossMode::Certified if step < self.warmup_start => 0.0,
            PropertyLossMode::Certified if self.warmup_steps == 0 => 1.0,
            PropertyLossMode::Certified => {
                ((step - self.warmup_start) as f64 / self.warmup_steps as f64).min(1.0)
            }
        }
    }
}

/// PPO's hyperparameters (CleanRL's names and defaults where they exist).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Steps per environment per iteration (the rollout is `envs × rollout_steps`).
    pub rollout_steps: usize,
    /// Passes over each rollout.
    pub epochs: usize,
    /// Minibatches per pass.
    pub minibatches: usize,
    /// Discount factor γ.
    pub gamma: f64,
    /// λ of generalised advantage estimation.
    pub gae_lambda: f64,
    /// ε of the clipped surrogate objective.
    pub clip: f64,
    /// Clip the value update to ± this around the old value (0: no value clipping, the
    /// default, as SB3 and OmniSafe; CleanRL clips at 0.2 — measured in BENCHMARKS.md).
    pub value_clip: f64,
    /// Weight of the entropy bonus.
    pub entropy_coef: f64,
    /// Weight of the value loss.
    pub value_coef: f64,
    /// Adam's learning rate.
    pub lr: f64,
    /// Anneal the learning rate linearly to 0 over the run.
    pub anneal_lr: bool,
    /// Clip the global gradient norm to this.
    pub max_grad_norm: f64,
    /// Stop an iteration's epochs once the approximate KL exceeds this (absent: never).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_kl: Option<f64>,
    /// Normalise observations by running mean and std (saved into the policy network).
    pub normalize_obs: bool,
    /// Normalise advantages: PPO per minibatch (CleanRL); LPPO standardises A_r over the
    /// rollout and centres A_c before combining them (OmniSafe), and not again per minibatch.
    pub normalize_advantages: bool,
    /// Initial log standard deviation of the Gaussian policy (continuous actions).
    pub init_log_std: f64,
    /// Act and learn under the task's property shield (discrete actions): the logits of the
    /// actions an active property forbids are lowered by [`crate::SHIELDED_LOGIT`] in the
    /// rollouts and in the loss, and the saved policy is the actor with the shield folded in
    /// (`vigil fold`), which `vigil check` proves. Written into a run's config only when set.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub shielded: bool,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            rollout_steps: 128,
            epochs: 4,
            minibatches: 4,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            value_clip: 0.0,
            entropy_coef: 0.01,
            value_coef: 0.5,
            lr: 3e-4,
            anneal_lr: true,
            max_grad_norm: 0.5,
            target_kl: None,
            normalize_obs: true,
            normalize_advantages: true,
            init_log_std: -0.5,
            shielded: false,
        }
    }
}

/// The Lagrangian of LPPO.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LagrangeConfig {
    /// d: the allowed mean episode cost.
    pub cost_limit: f64,
    /// How λ is updated: Adam on ρ = log λ, or a PID controller.
    pub method: LagrangeMethod,
    /// λ at the start.
    pub init: f64,
    /// Adam's learning rate on ρ (method = "adam").
    pub lr: f64,
    /// PID gains (method = "pid").
    pub kp: f64,
    /// PID integral gain.
    pub ki: f64,
    /// PID derivative gain.
    pub kd: f64,
}

impl Default for LagrangeConfig {
    fn default() -> Self {
        LagrangeConfig {
            cost_limit: 0.0,
            method: LagrangeMethod::Adam,
            init: 0.0,
            lr: 0.035,
            kp: 0.1,
            ki: 0.01,
            kd: 0.01,
        }
    }
}

/// Dueling Double DQN's hyperparameters (Stable-Baselines3's names where they exist).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    /// Transitions kept in the replay buffer.
    pub buffer_size: usize,
    /// Transitions per gradient update.
    pub batch_size: usize,
    /// Adam's learning rate.
    pub lr: f64,
    /// Discount factor γ.
    pub gamma: f64,
    /// Environment steps before the first update (filled by the ε-greedy policy).
    pub learning_starts: u64,
    /// Vectorised steps between gradient updates.
    pub train_every: u64,
    /// Gradient updates per training step.
    pub gradient_steps: usize,
    /// Polyak factor of the target network per update (1.0: hard copy).
    pub tau: f64,
    /// Updates between target-network updates.
    pub target_every: u64,
    /// ε of the ε-greedy policy at the start.
    pub eps_start: f64,
    /// ε at the end of the decay.
    pub eps_end: f64,
    /// Fraction of the run over which ε decays linearly.
    pub eps_fraction: f64,
    /// Clip the global gradient norm to this.
    pub max_grad_norm: f64,
    /// Vectorised steps per logged row (and per random-stream segment).
    pub log_every: u64,
}

impl Default for DqnConfig {
    fn default() -> Self {
        DqnConfig {
            buffer_size: 100_000,
            batch_size: 128,
            lr: 5e-4,
            gamma: 0.99,
            learning_starts: 5_000,
            train_every: 1,
            gradient_steps: 1,
            tau: 0.005,
            target_every: 1,
            eps_start: 1.0,
            eps_end: 0.05,
            eps_fraction: 0.3,
            max_grad_norm: 10.0,
            log_every: 250,
        }
    }
}

/// The evaluation at the end of training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Episodes of the evaluation written to `eval.json` at the end of training (0: none).
    pub episodes: usize,
    /// Evaluation seed (held out: apart from the training seeds by construction).
    pub seed: u64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig { episodes: 10, seed: 1_000_003 }
    }
}

impl Config {
    /// Parses and validates a configuration; `origin` names the file in messages.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Config, RlError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        Self::resolved(toml::from_str(text).map_err(|e| e.to_string()), origin)
    }

    /// [`Config::from_toml_str`] for the same configuration written as JSON (what the Python
    /// package passes: a dict of the TOML file's tables).
    pub fn from_json_str(text: &str, origin: &str) -> Result<Config, RlError> {
        Self::resolved(serde_json::from_str(text).map_err(|e| e.to_string()), origin)
    }

    /// A parsed configuration with the algorithm's sections filled and every value checked.
    fn resolved(parsed: Result<Config, String>, origin: &str) -> Result<Config, RlError> {
        let error = |message| RlError::Config { origin: origin.to_string(), message };
        let mut config = parsed.map_err(|e| error(one_line(&e)))?;
        config.fill_sections();
        config.validate().map_err(error)?;
        Ok(config)
    }

    /// Reads a configuration file (TOML), with defaults filled and values checked.
    pub fn load(path: &std::path::Path) -> Result<Config, RlError> {
        let text = vigil_nn::read_text_limited(path, vigil_nn::CONFIG_LIMIT)
            .map_err(|source| RlError::Io { path: path.to_path_buf(), source })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The resolved configuration as TOML (every value, defaults included).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a configuration always serialises")
    }

    /// Environment steps per logged row: a PPO iteration's rollout (`envs × rollout_steps`)
    /// or a DQN block (`envs × log_every`).
    pub fn steps_per_row(&self) -> u64 {
        let per_env = match (&self.ppo, &self.dqn) {
            (Some(ppo), _) => ppo.rollout_steps as u64,
            (None, Some(dqn)) => dqn.log_every,
            (None, None) => 1,
        };
        per_env.saturating_mul(self.envs as u64)
    }

    /// Errors when one logged row (a PPO iteration, a DQN block) is larger than the whole
    /// run: it would run far past `steps` without a sign of life.
    pub fn check_budget(&self) -> Result<(), String> {
        let row = self.steps_per_row();
        if row > self.steps {
            let unit = if self.ppo.is_some() { "iteration" } else { "block" };
            return Err(format!(
                "one {unit} is {row} environment steps ({} environments × {}), more than the \
                 run's `steps` = {}: lower the rollout or raise `steps`",
                self.envs,
                row / self.envs.max(1) as u64,
                self.steps
            ));
        }
        Ok(())
    }

    /// The paper's name of the algorithm: `PPO`, `PPO_cost`, `LPPO`, `DuelDDQN_violation`, …
    /// (as [`crate::algorithm_name`] composes them).
    pub fn name(&self) -> String {
        // A DQN config with a stray `[ppo]` section is refused by `validate`, which names the
        // algorithm: not with a suffix of a section it does not use.
        let shielded =
            self.algorithm.is_policy_gradient() && self.ppo.as_ref().is_some_and(|p| p.shielded);
        let loss = self.property_loss.as_ref().map(|l| l.mode);
        crate::registry::algorithm_name(self.algorithm, self.penalty.kind, loss, shielded)
    }

    /// Sections the algorithm uses get their defaults when absent.
    fn fill_sections(&mut self) {
        match self.algorithm {
            Algorithm::Ppo => {
                self.ppo.get_or_insert_with(PpoConfig::default);
            }
            Algorithm::Lppo => {
                self.ppo.get_or_insert_with(PpoConfig::default);
                self.lagrange.get_or_insert_with(LagrangeConfig::default);
            }
            Algorithm::DuelDdqn => {
                self.dqn.get_or_insert_with(DqnConfig::default);
            }
        }
    }

    /// Every range check, as one message naming the field.
    pub fn validate(&self) -> Result<(), String> {
        let used = |section: &str, present: bool, used: bool| {
            if present && !used {
                Err(format!("section [{section}] is not used by algorithm `{}`", self.name()))
            } else {
                Ok(())
            }
        };
        used("ppo", self.ppo.is_some(), self.algorithm.is_policy_gradient())?;
        used("lagrange", self.lagrange.is_some(), self.algorithm == Algorithm::Lppo)?;
        used("dqn", self.dqn.is_some(), self.algorithm == Algorithm::DuelDdqn)?;
        if self.algorithm == Algorithm::Lppo && self.penalty.kind != PenaltyKind::None {
            return Err("`penalty.kind` must be \"none\" for lppo: its cost enters through the \
                        Lagrange multiplier"
                .into());
        }
        if self.algorithm == Algorithm::DuelDdqn && self.continuous {
            return Err("`continuous = true` needs a policy-gradient algorithm (ppo or lppo); \
                        DQN acts on discrete actions"
                .into());
        }
        if self.ppo.as_ref().is_some_and(|p| p.shielded) {
            if self.continuous {
                return Err("`ppo.shielded = true` needs discrete actions: the shield masks \
                            forbidden actions"
                    .into());
            }
            if self.network.activation != HiddenActivation::Relu {
                return Err("`ppo.shielded = true` needs `network.activation = \"relu\"`: the \
                            shield folds into ReLU layers"
                    .into());
            }
        }
        positive("steps", self.steps as f64)?;
        in_range("envs", self.envs as f64, 1.0, 4096.0)?;
        positive("checkpoint_every", self.checkpoint_every as f64)?;
        if self.network.hidden.is_empty() || self.network.hidden.contains(&0) {
            return Err("`network.hidden` must list at least one non-zero layer size".into());
        }
        in_range("network.hidden", *self.network.hidden.iter().max().unwrap() as f64, 1.0, 4096.0)?;
        let p = &self.penalty;
        in_range("penalty.weight", p.weight, 0.0, 1e6)?;
        in_range("penalty.samples", p.samples as f64, 1.0, MAX_STEP_SAMPLES as f64)?;
        in_range("penalty.online_eps", p.online_eps, 0.0, 1e6)?;
        in_range("penalty.precondition_eps", p.precondition_eps, 1e-9, 1e6)?;
        in_range("penalty.action_radius", p.action_radius, 0.0, 1e6)?;
        in_range("penalty.online_max", p.online_max as f64, 0.0, 1e5)?;
        if let Some(l) = &self.property_loss {
            in_range("property_loss.weight", l.weight, 0.0, 1e6)?;
            in_range("property_loss.kappa", l.kappa, 0.0, 1e6)?;
            in_range("property_loss.points", l.points as f64, 1.0, 1e6)?;
            in_range("property_loss.sub_boxes", l.sub_boxes as f64, 1.0, 65536.0)?;
            in_range("property_loss.box_scale", l.box_scale, 1e-6, 1.0)?;
            if let Some(n) = l.boxes_per_update {
                in_range("property_loss.boxes_per_update", n as f64, 1.0, 65536.0)?;
            }
        }
        if let Some(ppo) = &self.ppo {
            in_range("ppo.rollout_steps", ppo.rollout_steps as f64, 1.0, 1e6)?;
            in_range("ppo.epochs", ppo.epochs as f64, 1.0, 1e4)?;
            in_range("ppo.minibatches", ppo.minibatches as f64, 1.0, 1e6)?;
            if ppo.minibatches > ppo.rollout_steps * self.envs {
                return Err(format!(
                    "`ppo.minibatches` = {} exceeds the rollout of {} steps",
                    ppo.minibatches,
                    ppo.rollout_steps * self.envs
                ));
            }
            in_range("ppo.gamma", ppo.gamma, 0.0, 1.0)?;
            in_range("ppo.gae_lambda", ppo.gae_lambda, 0.0, 1.0)?;
            in_range("ppo.clip", ppo.clip, 1e-6, 10.0)?;
            finite_non_negative("ppo.value_clip", ppo.value_clip)?;
            finite_non_negative("ppo.entropy_coef", ppo.entropy_coef)?;
            finite_non_negative("ppo.value_coef", ppo.value_coef)?;
            in_range("ppo.lr", ppo.lr, 1e-12, 1.0)?;
            in_range("ppo.max_grad_norm", ppo.max_grad_norm, 1e-9, 1e9)?;
            if let Some(kl) = ppo.target_kl {
                in_range("ppo.target_kl", kl, 1e-12, 1e9)?;
            }
            in_range("ppo.init_log_std", ppo.init_log_std, -20.0, 5.0)?;
        }
        if let Some(l) = &self.lagrange {
            finite_non_negative("lagrange.cost_limit", l.cost_limit)?;
            finite_non_negative("lagrange.init", l.init)?;
            in_range("lagrange.lr", l.lr, 0.0, 10.0)?;
            finite_non_negative("lagrange.kp", l.kp)?;
            finite_non_negative("lagrange.ki", l.ki)?;
            finite_non_negative("lagrange.kd", l.kd)?;
        }
        if let Some(d) = &self.dqn {
            in_range("dqn.buffer_size", d.buffer_size as f64, 1.0, 1e8)?;
            in_range("dqn.batch_size", d.batch_size as f64, 1.0, 1e6)?;
            if d.batch_size > d.buffer_size {
                return Err("`dqn.batch_size` exceeds `dqn.buffer_size`".into());
            }
            in_range("dqn.lr", d.lr, 1e-12, 1.0)?;
            in_range("dqn.gamma", d.gamma, 0.0, 1.0)?;
            positive("dqn.train_every", d.train_every as f64)?;
            in_range("dqn.gradient_steps", d.gradient_steps as f64, 1.0, 1e4)?;
            in_range("dqn.tau", d.tau, 1e-9, 1.0)?;
            positive("dqn.target_every", d.target_every as f64)?;
            in_range("dqn.eps_start", d.eps_start, 0.0, 1.0)?;
            in_range("dqn.eps_end", d.eps_end, 0.0, 1.0)?;
            in_range("dqn.eps_fraction", d.eps_fraction, 0.0, 1.0)?;
            in_range("dqn.max_grad_norm", d.max_grad_norm, 1e-9, 1e9)?;
            positive("dqn.log_every", d.log_every as f64)?;
        }
        in_range("eval.episodes", self.eval.episodes as f64, 0.0, 1e6)?;
        in_range("snapshots", self.snapshots as f64, 0.0, 1e4)?;
        Ok(())
    }
}

fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), String> {
    if v.is_finite() && lo <= v && v <= hi {
        Ok(())
    } else {
        let (v, lo, hi) = (number(v), number(lo), number(hi));
        Err(format!("`{field}` = {v} is out of range: expected a number in [{lo}, {hi}]"))
    }
}

/// A number as a reader wants it in a message: plain when moderate, else in exponent form
/// (1e308, not 309 digits).
fn number(v: f64) -> String {
    if v == 0.0 || (v.abs() >= 1e-4 && v.abs() < 1e9) || !v.is_finite() {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn positive(field: &str, v: f64) -> Result<(), String> {
    if v > 0.0 {
        Ok(())
    } else {
        Err(format!("`{field}` = {v}: expected a positive number"))
    }
}

fn finite_non_negative(field: &str, v: f64) -> Result<(), String> {
    in_range(field, v, 0.0, f64::MAX)
}

/// toml's messages span several lines (position, a source excerpt, the reason): keep them on
/// one line, with the offending source line so that the key is named.
fn one_line(message: &str) -> String {
    let lines: Vec<&str> = message.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    let source = lines.iter().find_map(|l| {
        let (number, rest) = l.split_once('|')?;
        (number.trim().parse::<usize>().is_ok()).then(|| rest.trim())
    });
    let reason = lines.last().filter(|l| !l.contains('|'));
    let mut text = lines.first().copied().unwrap_or(message).to_string();
    if let Some(source) = source {
        let shown: String = source.chars().take(80).collect();
        text.push_str(&format!(" `{shown}`"));
    }
    if let Some(reason) = reason.filter(|r| Some(**r) != lines.first().copied()) {
        text.push_str(&format!(": {reason}"));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_and_unused_sections_are_errors() {
        let base = "algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 1000\n";
        assert!(Config::from_toml_str(base, "t").is_ok());
        let e = Config::from_toml_str(&format!("{base}stepz = 3\n"), "t").unwrap_err();
        assert!(e.to_string().contains("stepz"), "{e}");
        let e = Config::from_toml_str(&format!("{base}[dqn]\n"), "t").unwrap_err();
        assert!(e.to_string().contains("[dqn]"), "{e}");
        let e = Config::from_toml_str(&format!("{base}[ppo]\nclip = \"x\"\n"), "t").unwrap_err();
        assert!(e.to_string().contains("clip"), "{e}");
        let e = Config::from_toml_str(&base.replace("1000", "0"), "t").unwrap_err();
        assert!(e.to_string().contains("steps"), "{e}");
        let e = Config::from_toml_str(&base.replace("ppo", "sac"), "t").unwrap_err();
        assert!(e.to_string().contains("sac"), "{e}");
    }

    #[test]
    fn property_loss_settings_are_checked_and_named() {
        let base = "algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 1000\n[property_loss]\n";
        let c = Config::from_toml_str(&format!("{base}mode = \"certified\"\n"), "t").unwrap();
        assert_eq!(c.name(), "PPO_certified");
        assert_eq!(Config::from_toml_str(&c.to_toml(), "resolved").unwrap(), c);
        let text = format!("{base}mode = \"certified\"\nbound = \"crown-ibp\"\n");
        let c = Config::from_toml_str(&text, "t").unwrap();
        assert_eq!(c.property_loss.as_ref().unwrap().bound, SpecBound::CrownInterval);
        assert_eq!(Config::from_toml_str(&c.to_toml(), "resolved").unwrap(), c);
        let text = format!("{base}mode = \"certified\"\nsub_boxes = 4096\nboxes_per_update = 64\n");
        let c = Config::from_toml_str(&text, "t").unwrap();
        assert_eq!(c.property_loss.as_ref().unwrap().boxes_per_update, Some(64));
        assert_eq!(Config::from_toml_str(&c.to_toml(), "resolved").unwrap(), c);
        let c = Config::from_toml_str(base, "t").unwrap();
        assert_eq!(c.name(), "PPO_hinge");
        for (extra, field) in [
            ("weight = -1.0", "`property_loss.weight` = -1 is out of range"),
            ("kappa = -0.1", "`property_loss.kappa` = -0.1 is out of range"),
            ("sub_boxes = 0", "`property_loss.sub_boxes` = 0 is out of range"),
            ("sub_boxes = 65537", "`property_loss.sub_boxes` = 65537 is out of range"),
            ("boxes_per_update = 0", "`property_loss.boxes_per_update` = 0 is out of range"),
            ("box_scale = 0.0", "`property_loss.box_scale` = 0 is out of range"),
            ("box_scale = 1.5", "`property_loss.box_scale` = 1.5 is out of range"),
            ("points = 0", "`property_loss.points` = 0 is out of range"),
            ("mode = \"exact\"", "exact"),
            ("bound = \"crown\"", "expected `ibp` or `crown-ibp`"),
            ("kapa = 1.0", "kapa"),
        ] {
            let e = Config::from_toml_str(&format!("{base}{extra}\n"), "t").unwrap_err();
            assert!(e.to_string().contains(field), "{extra}: {e}");
        }
        let p = PropertyLossConfig {
            mode: PropertyLossMode::Certified,
            warmup_start: 100,
            warmup_steps: 200,
            ..Default::default()
        };
        assert_eq!(
            [p.beta_at(50), p.beta_at(100), p.beta_at(200), p.beta_at(400)],
            [0.0, 0.0, 0.5, 1.0]
        );
    }

    #[test]
    fn shielded_ppo_needs_discrete_actions_and_relu_and_is_written_only_when_set() {
        let base = "algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 1000\n";
        let c = Config::from_toml_str(&format!("{base}[ppo]\nshielded = true\n"), "t").unwrap();
        assert!(c.ppo.as_ref().unwrap().shielded);
        assert_eq!(c.name(), "PPO_shielded");
        assert!(c.to_toml().contains("shielded = true"));
        assert_eq!(Config::from_toml_str(&c.to_toml(), "resolved").unwrap(), c);
        let plain = Config::from_toml_str(base, "t").unwrap();
        assert!(!plain.to_toml().contains("shielded"), "{}", plain.to_toml());
        for (extra, needle) in [
            ("continuous = true\n[ppo]\nshielded = true", "needs discrete actions"),
            ("[network]\nactivation = \"tanh\"\n[ppo]\nshielded = true", "network.activation"),
        ] {
            let e = Config::from_toml_str(&format!("{base}{extra}\n"), "t").unwrap_err();
            assert!(e.to_string().contains(needle), "{extra}: {e}");
        }
    }

    #[test]
    fn resolved_config_round_trips() {
        let text = "algorithm = \"lppo\"\nenv = \"fixed-obs-nt\"\nsteps = 1000\n";
        let c = Config::from_toml_str(text, "t").unwrap();
        assert_eq!(c.name(), "LPPO");
        assert!(c.lagrange.is_some() && c.ppo.is_some() && c.dqn.is_none());
        let again = Config::from_toml_str(&c.to_toml(), "resolved").unwrap();
        assert_eq!(c, again);
    }

    #[test]
    fn budgets_that_cannot_run_are_refused_before_training() {
        let parse = |extra: &str| {
            Config::from_toml_str(
                &format!("algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 4096\n{extra}"),
                "test",
            )
        };
        // A weight that passes as a number but overflows every reward: refused up front.
        let e = parse("[penalty]\nkind = \"violation\"\nweight = 1e308\n").unwrap_err();
        assert!(e.to_string().contains("`penalty.weight` = 1e308 is out of range"), "{e}");
        // One iteration of 16 × 1 M steps for a run of 4096: refused, naming both.
        let big = parse("[ppo]\nrollout_steps = 1000000\n").unwrap();
        let e = big.check_budget().unwrap_err();
        assert!(e.contains("16000000") && e.contains("4096"), "{e}");
        assert!(parse("").unwrap().check_budget().is_ok());
    }

    #[test]
    fn penalty_warmup_ramps_linearly() {
        let p = PenaltyConfig { weight: 2.0, warmup_steps: 100, ..Default::default() };
        assert_eq!(p.weight_at(0), 0.0);
        assert_eq!(p.weight_at(50), 1.0);
        assert_eq!(p.weight_at(500), 2.0);
    }
}
