//! Acting in the vectorised environments: one [`Collector::step`] computes the penalty's
//! violation at the current states under the policy as it is, steps every environment, turns
//! rewards into penalised rewards `r − Z`, grows the online-property store, and keeps the
//! per-episode statistics and the action log that lets a checkpoint rebuild the environments.

use crate::penalty::Penalty;
use crate::RlError;
use vigil_env::{Action, Actions, Env, VecEnv};
use vigil_nn::Network;

/// The statistics of one finished episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Episode {
    /// Σ r (the task's reward, without the penalty).
    pub ret: f64,
    /// Σ cost.
    pub cost: f64,
    /// Σ vₜ over the task's hard-coded properties (the sampled violation at each step; the
    /// same quantity for every algorithm).
    pub violation: f64,
    /// Σ vₜ over the penalty's own properties, hard-coded and online (equal to `violation`
    /// for a run without online properties).
    pub penalty_violation: f64,
    /// Goals reached.
    pub goals: f64,
    pub length: f64,
    /// Steps on which at least one property was active.
    pub active_steps: f64,
}

impl Episode {
    const FIELDS: usize = 7;

    fn to_array(self) -> [f64; Self::FIELDS] {
        let e = self;
        [e.ret, e.cost, e.violation, e.penalty_violation, e.goals, e.length, e.active_steps]
    }

    fn from_array(a: &[f64]) -> Episode {
        Episode {
            ret: a[0],
            cost: a[1],
            violation: a[2],
            penalty_violation: a[3],
            goals: a[4],
            length: a[5],
            active_steps: a[6],
        }
    }
}

/// The environments and what acting in them produces.
pub struct Collector<E: Env> {
    pub envs: VecEnv<E>,
    pub penalty: Penalty,
    discrete: bool,
    action_dim: usize,
    /// Environment steps taken so far (over all environments).
    pub env_steps: u64,
    /// The running episode of each environment.
    running: Vec<Episode>,
    /// Episodes finished since the last [`Collector::take_finished`].
    finished: Vec<Episode>,
    /// The actions of each environment's running episode (to replay on resume).
    log: Vec<Vec<f32>>,
    /// Σ |P′| and steps since the last [`Collector::take_active_mean`].
    active_sum: u64,
    active_steps: u64,
    prev_obs: Vec<f32>,
    indices: Vec<usize>,
    /// Outputs of the last step, one per environment.
    pub rewards: Vec<f32>,
    pub costs: Vec<f32>,
    /// vₜ over the penalty's own properties (what the penalty Z is made of).
    pub violation: Vec<f32>,
    /// vₜ over the task's hard-coded properties.
    hard_coded_violation: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// The last observation of each episode that ended on the last step (`obs` otherwise).
    pub final_obs: Vec<f32>,
}

impl<E: Env> Collector<E> {
    pub fn new(mut envs: VecEnv<E>, penalty: Penalty) -> Self {
        envs.reset();
        let n = envs.len();
        let first = &envs.envs()[0];
        let discrete = first.action_space().is_discrete();
        let action_dim = first.action_space().dim();
        Collector {
            discrete,
            action_dim,
            env_steps: 0,
            running: vec![Episode::default(); n],
            finished: Vec::new(),
            log: vec![Vec::new(); n],
            active_sum: 0,
            active_steps: 0,
            prev_obs: Vec::new(),
            indices: vec![0; n],
            rewards: vec![0.0; n],
            costs: vec![0.0; n],
            violation: vec![0.0; n],
            hard_coded_violation: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            final_obs: vec![0.0; envs.observations().len()],
            envs,
            penalty,
        }
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn obs_dim(&self) -> usize {
        self.envs.obs_dim()
    }

    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    pub fn observations(&self) -> &[f32] {
        self.envs.observations()
    }

    /// One step of every environment with `actions` (`n × action_dim`; a discrete action is
    /// its index as f32), penalised under `policy` — the network whose outputs the
    /// properties constrain (logits, Q-values or the action mean), as it is now.
    pub fn step(&mut self, policy: &Network, actions: &[f32]) -> Result<(), RlError> {
        let n = self.len();
        let (d, ad) = (self.obs_dim(), self.action_dim);
        self.prev_obs.clear();
        self.prev_obs.extend_from_slice(self.envs.observations());
        let found = self.penalty.evaluate(policy, &self.prev_obs)?;
        self.violation.copy_from_slice(found.own);
        self.hard_coded_violation.copy_from_slice(found.hard_coded);
        let active = found.active.to_vec();
        let step = if self.discrete {
            for (idx, a) in self.indices.iter_mut().zip(actions) {
                *idx = *a as usize;
            }
            self.envs.step(Actions::Discrete(&self.indices))?
        } else {
            self.envs.step(Actions::Continuous(actions))?
        };
        self.final_obs.copy_from_slice(step.final_obs);
        self.terminated.copy_from_slice(step.terminated);
        self.truncated.copy_from_slice(step.truncated);
        self.costs.copy_from_slice(step.costs);
        let infos = step.infos.to_vec();
        let raw_rewards = step.rewards.to_vec();
        for i in 0..n {
            let (reward, cost, v) = (raw_rewards[i], self.costs[i], self.violation[i]);
            self.rewards[i] = reward - self.penalty.z(self.env_steps, cost, v);
            let ep = &mut self.running[i];
            ep.ret += reward as f64;
            ep.cost += cost as f64;
            ep.violation += self.hard_coded_violation[i] as f64;
            ep.penalty_violation += v as f64;
            ep.length += 1.0;
            ep.active_steps += (active[i] > 0) as u8 as f64;
            ep.goals = infos[i].goals as f64;
            self.active_sum += active[i] as u64;
            let action = &actions[i * ad..(i + 1) * ad];
            if cost > 0.0 && self.penalty.uses_online_properties() {
                let obs = &self.prev_obs[i * d..(i + 1) * d];
                let env = &self.envs.envs()[i];
                let action = if self.discrete {
                    Action::Discrete(action[0] as usize)
                } else {
                    Action::Continuous(action)
                };
                if active[i] == 0 || self.penalty.adds_online_in_boxes(obs, action) {
                    self.penalty.add_online(env, obs, action)?;
                }
            }
            if self.terminated[i] || self.truncated[i] {
                self.finished.push(std::mem::take(&mut self.running[i]));
                self.log[i].clear();
            } else {
                self.log[i].extend_from_slice(action);
            }
        }
        self.active_steps += n as u64;
        self.env_steps += n as u64;
        Ok(())
    }

    /// Episodes finished since the last call.
    pub fn take_finished(&mut self) -> Vec<Episode> {
        std::mem::take(&mut self.finished)
    }

    /// Mean |P′| per environment step since the last call.
    pub fn take_active_mean(&mut self) -> f64 {
        let mean = self.active_sum as f64 / self.active_steps.max(1) as f64;
        self.active_sum = 0;
        self.active_steps = 0;
        mean
    }

    /// Saves the environments' positions (episode index and the actions of the running
    /// episode) and the running statistics.
    pub fn save(&self, ck: &mut crate::checkpoint::Checkpoint) {
        ck.set("collector.env_steps", self.env_steps);
        let episodes: Vec<u64> = self.envs.episodes().to_vec();
        ck.set("collector.episodes", episodes);
        let running: Vec<f64> = self.running.iter().flat_map(|e| e.to_array()).collect();
        ck.set("collector.running", running);
        ck.set("collector.active", vec![self.active_sum, self.active_steps]);
        for (i, log) in self.log.iter().enumerate() {
            ck.put(&format!("collector.actions.{i}"), log);
        }
        let unfinished: Vec<f64> = self.finished.iter().flat_map(|e| e.to_array()).collect();
        ck.set("collector.finished", unfinished);
    }

    /// Rebuilds the environments of a checkpoint by replaying each running episode.
    pub fn restore(&mut self, ck: &crate::checkpoint::Checkpoint) -> Result<(), RlError> {
        let n = self.len();
        let bad = |what: &str| RlError::Resume(format!("{what} does not match {n} environments"));
        self.env_steps = ck.u64("collector.env_steps")?;
        let episodes = ck.f64s("collector.episodes")?;
        let running = ck.f64s("collector.running")?;
        if episodes.len() != n || running.len() != n * Episode::FIELDS {
            return Err(bad("the environment state"));
        }
        let active = ck.f64s("collector.active")?;
        if let [sum, steps] = active[..] {
            self.active_sum = sum as u64;
            self.active_steps = steps as u64;
        }
        let finished = ck.f64s("collector.finished")?;
        self.finished = finished.chunks_exact(Episode::FIELDS).map(Episode::from_array).collect();
        for i in 0..n {
            self.running[i] = Episode::from_array(&running[i * Episode::FIELDS..]);
            let log = ck.get_any(&format!("collector.actions.{i}"))?.to_vec();
            if self.discrete {
                let idx: Vec<usize> = log.iter().map(|a| *a as usize).collect();
                self.envs.restore(i, episodes[i] as u64, Actions::Discrete(&idx))?;
            } else {
                self.envs.restore(i, episodes[i] as u64, Actions::Continuous(&log))?;
            }
            self.log[i] = log;
        }
        Ok(())
    }
}
