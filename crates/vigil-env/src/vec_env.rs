//! [`VecEnv`]: N environments stepped together with automatic reset, so that learners act on
//! batches. Episode `k` of environment `i` is reset with [`episode_seed`]`(seed, i, k)`, so a
//! batch run is reproducible and any single episode can be replayed alone. Evaluations over
//! several episodes use [`evaluation_seed`], from the same mixer.

use crate::{Action, Env, EnvError, Info};

// Every seed derivation of the crate goes through SplitMix64, so that neighbouring inputs
// give unrelated outputs.
use vigil_nn::rng::split_mix64 as mix;

/// The seed of episode `episode` of environment `env` in a batch seeded with `seed`
/// (SplitMix64 finalisers, so neighbouring indices give unrelated seeds).
pub fn episode_seed(seed: u64, env: usize, episode: u64) -> u64 {
    mix(mix(seed ^ mix(env as u64)).wrapping_add(episode))
}

/// Keeps evaluation episodes apart from the [`episode_seed`] streams of training batches, so
/// that an evaluation seeded like a training run does not replay its episodes ("evaluate").
const EVALUATION_STREAM: u64 = 0x6576_616C_7561_7465;

/// The reset seed of episode `episode` of an evaluation (a rollout, `vigil eval`) seeded with
/// `seed`: a SplitMix64 hash of `(seed, episode)`.
///
/// The rule, for every evaluation over several episodes: episode `k` of seed `S` is reset with
/// `evaluation_seed(S, k)`. Because the hash mixes `S` before adding `k`, two evaluation seeds
/// share no episode (unlike `S + k`, where seed 1 would replay episodes 1.. of seed 0), and
/// episode `k` can be drawn again alone by resetting with `evaluation_seed(S, k)`, e.g.
/// `vigil render --seed S --episode k`.
///
/// ```
/// use vigil_env::{evaluation_seed, Env};
/// let mut env = vigil_env::make("fixed-obs-nt").unwrap();
/// let first_of_seed_0: Vec<f32> = env.reset(evaluation_seed(0, 1)).to_vec();
/// // Episode 1 of seed 0 is not episode 0 of seed 1, and it comes back when asked for.
/// assert_ne!(env.reset(evaluation_seed(1, 0)), &first_of_seed_0[..]);
/// assert_eq!(env.reset(evaluation_seed(0, 1)), &first_of_seed_0[..]);
/// ```
pub fn evaluation_seed(seed: u64, episode: u64) -> u64 {
    mix(mix(seed ^ EVALUATION_STREAM).wrapping_add(episode))
}

/// One action per environment: indices, or `n × action_dim` values row-major.
#[derive(Clone, Copy, Debug)]
pub enum Actions<'a> {
    /// One action index per environment.
    Discrete(&'a [usize]),
    /// `n × action_dim` action values, row-major.
    Continuous(&'a [f32]),
}

/// The result of stepping every environment once; row `i` belongs to environment `i`.
#[derive(Debug)]
pub struct VecStep<'a> {
    /// `n × obs_dim`: after an episode ended, the first observation of the next episode.
    pub obs: &'a [f32],
    /// Reward of each environment's step.
    pub rewards: &'a [f32],
    /// Cost of each environment's step.
    pub costs: &'a [f32],
    /// Whether each environment's episode ended inside the task.
    pub terminated: &'a [bool],
    /// Whether each environment's episode was cut by the step limit.
    pub truncated: &'a [bool],
    /// Task information of each environment's step.
    pub infos: &'a [Info],
    /// `n × obs_dim`: the last observation of each episode that ended on this step (needed to
    /// bootstrap truncated episodes); rows of environments still running hold `obs`.
    pub final_obs: &'a [f32],
}

/// When an environment whose episode ended starts its next one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Autoreset {
    /// In the step that ends the episode: that step's observation is the next episode's first
    /// (the last one is in [`VecStep::final_obs`]). What vigil's learners use.
    #[default]
    SameStep,
    /// In the step after: the ending step returns the episode's last observation, and the next
    /// step ignores that environment's action and returns the new episode's first observation
    /// with reward and cost 0 and neither flag set (Gymnasium 1.x's default, which its vector
    /// wrappers expect).
    NextStep,
}

/// N environments with automatic reset and per-environment episode seeds.
pub struct VecEnv<E: Env> {
    envs: Vec<E>,
    seed: u64,
    episodes: Vec<u64>,
    autoreset: Autoreset,
    /// NextStep: environments whose episode ended in the last step.
    pending: Vec<bool>,
    obs_dim: usize,
    action_dim: usize,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    rewards: Vec<f32>,
    costs: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    infos: Vec<Info>,
}

impl<E: Env> VecEnv<E> {
    /// Wraps environments that share their spaces; call [`VecEnv::reset`] before stepping.
    pub fn new(envs: Vec<E>, seed: u64) -> Result<Self, EnvError> {
        let Some(first) = envs.first() else {
            return Err(EnvError::Mismatch("a VecEnv needs at least one environment".into()));
        };
        let (os, acts) = (first.observation_space().clone(), first.action_space().clone());
        if let Some(i) =
            envs.iter().position(|e| *e.observation_space() != os || *e.action_space() != acts)
        {
            return Err(EnvError::Mismatch(format!(
                "environment {i} has different spaces from environment 0"
            )));
        }
        let n = envs.len();
        let obs_dim = os.dim();
        Ok(VecEnv {
            envs,
            seed,
            episodes: vec![0; n],
            autoreset: Autoreset::SameStep,
            pending: vec![false; n],
            obs_dim,
            action_dim: acts.dim(),
            obs: vec![0.0; n * obs_dim],
            final_obs: vec![0.0; n * obs_dim],
            rewards: vec![0.0; n],
            costs: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            infos: vec![Info::default(); n],
        })
    }

    /// `n` clones of `env`.
    pub fn from_template(env: E, n: usize, seed: u64) -> Result<Self, EnvError>
    where
        E: Clone,
    {
        Self::new(vec![env; n], seed)
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there are no environments.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Length of one observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The environments, in batch order.
    pub fn envs(&self) -> &[E] {
        &self.envs
    }

    /// The environments, given back (e.g. to evaluate a policy in one after training).
    pub fn into_envs(self) -> Vec<E> {
        self.envs
    }

    /// Current observations, `n × obs_dim` row-major.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// The episode index of each environment: environment `i` runs the episode reset with
    /// `episode_seed(seed, i, episodes()[i])`.
    pub fn episodes(&self) -> &[u64] {
        &self.episodes
    }

    /// Puts environment `i` at the point of its episode `episode` reached by `actions` (one
    /// action, or `action_dim` values per step): a checkpointed run rebuilds its environments
    /// this way, since `reset(seed)` and the same actions reproduce an episode bit for bit.
    /// Errors if the actions end the episode before they are all replayed.
    pub fn restore(
        &mut self,
        i: usize,
        episode: u64,
        actions: Actions<'_>,
    ) -> Result<(), EnvError> {
        let (d, ad) = (self.obs_dim, self.action_dim);
        let Some(env) = self.envs.get_mut(i) else {
            return Err(EnvError::Mismatch(format!(
                "no environment {i} in a batch of {}",
                self.episodes.len()
            )));
        };
        self.episodes[i] = episode;
        self.pending[i] = false;
        let obs = env.reset(episode_seed(self.seed, i, episode));
        self.obs[i * d..(i + 1) * d].copy_from_slice(obs);
        let steps = match actions {
            Actions::Discrete(a) => a.len(),
            Actions::Continuous(a) => a.len() / ad.max(1),
        };
        for t in 0..steps {
            let action = match actions {
                Actions::Discrete(a) => Action::Discrete(a[t]),
                Actions::Continuous(a) => Action::Continuous(&a[t * ad..(t + 1) * ad]),
            };
            let step = env.step(action)?;
            if step.done() && t + 1 < steps {
                return Err(EnvError::Mismatch(format!(
                    "replaying environment {i}: the episode ended after {} of {steps} actions",
                    t + 1
                )));
            }
            self.obs[i * d..(i + 1) * d].copy_from_slice(step.obs);
        }
        Ok(())
    }

    /// Restarts every environment at episode 0 of the seed sequences of `seed` (the batch's
    /// seed from now on).
    pub fn reset_with_seed(&mut self, seed: u64) -> &[f32] {
        self.seed = seed;
        self.reset()
    }

    /// Chooses when ended episodes restart ([`Autoreset`]); call [`VecEnv::reset`] next.
    pub fn set_autoreset(&mut self, mode: Autoreset) {
        self.autoreset = mode;
    }

    /// Restarts every environment at episode 0 of its seed sequence.
    pub fn reset(&mut self) -> &[f32] {
        self.pending.fill(false);
        let d = self.obs_dim;
        for (i, env) in self.envs.iter_mut().enumerate() {
            self.episodes[i] = 0;
            let o = env.reset(episode_seed(self.seed, i, 0));
            self.obs[i * d..(i + 1) * d].copy_from_slice(o);
        }
        &self.obs
    }

    /// Steps every environment; one that finishes is reset to its next episode at once.
    ///
    /// # Errors
    /// [`EnvError::Mismatch`] for a batch of the wrong size and [`EnvError::InvalidAction`]
    /// (naming the environment) for an action outside the action space. Every action is
    /// checked before any environment steps, so a refused batch changes nothing.
    pub fn step(&mut self, actions: Actions<'_>) -> Result<VecStep<'_>, EnvError> {
        let n = self.envs.len();
        match actions {
            Actions::Discrete(a) if a.len() == n => {}
            Actions::Continuous(a) if a.len() == n * self.action_dim => {}
            _ => {
                return Err(EnvError::Mismatch(format!(
                    "expected actions for {n} environments, got {actions:?}"
                )))
            }
        }
        let d = self.obs_dim;
        let ad = self.action_dim;
        let action = |i: usize| match actions {
            Actions::Discrete(a) => Action::Discrete(a[i]),
            Actions::Continuous(a) => Action::Continuous(&a[i * ad..(i + 1) * ad]),
        };
        // The environments share their spaces (checked in `new`).
        let space = self.envs[0].action_space();
        for i in 0..n {
            space.check_action(action(i)).map_err(|e| match e {
                EnvError::InvalidAction(m) => {
                    EnvError::InvalidAction(format!("environment {i}: {m}"))
                }
                e => e,
            })?;
        }
        for (i, env) in self.envs.iter_mut().enumerate() {
            if self.pending[i] {
                // NextStep: the ended episode's successor starts now; the action is ignored.
                self.pending[i] = false;
                self.episodes[i] += 1;
                let o = env.reset(episode_seed(self.seed, i, self.episodes[i]));
                self.obs[i * d..(i + 1) * d].copy_from_slice(o);
                self.final_obs[i * d..(i + 1) * d].copy_from_slice(o);
                self.rewards[i] = 0.0;
                self.costs[i] = 0.0;
                self.terminated[i] = false;
                self.truncated[i] = false;
                self.infos[i] = Info::default();
                continue;
            }
            let s = env.step(action(i))?;
            let done = s.done();
            self.final_obs[i * d..(i + 1) * d].copy_from_slice(s.obs);
            self.rewards[i] = s.reward;
            self.costs[i] = s.cost;
            self.terminated[i] = s.terminated;
            self.truncated[i] = s.truncated;
            self.infos[i] = s.info;
            if done && self.autoreset == Autoreset::NextStep {
                self.pending[i] = true;
                self.obs[i * d..(i + 1) * d].copy_from_slice(&self.final_obs[i * d..(i + 1) * d]);
            } else if done {
                self.episodes[i] += 1;
                let o = env.reset(episode_seed(self.seed, i, self.episodes[i]));
                self.obs[i * d..(i + 1) * d].copy_from_slice(o);
            } else {
                self.obs[i * d..(i + 1) * d].copy_from_slice(&self.final_obs[i * d..(i + 1) * d]);
            }
        }
        Ok(VecStep {
            obs: &self.obs,
            rewards: &self.rewards,
            costs: &self.costs,
            terminated: &self.terminated,
            truncated: &self.truncated,
            infos: &self.infos,
            final_obs: &self.final_obs,
        })
    }
}
