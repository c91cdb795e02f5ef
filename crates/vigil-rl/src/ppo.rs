//! PPO (Schulman et al. 2017) as CleanRL writes it, and LPPO, its Lagrangian variant: read
//! top to bottom, one iteration is "collect a rollout, compute GAE, then epochs of clipped
//! minibatch updates".
//!
//! - Categorical policies act by sampling the logits' softmax; Gaussian ones sample a diagonal
//!   normal around the network's output with state-independent log standard deviations, and
//!   the environment receives the sample clipped to the action box.
//! - Observation normalisation is the actor's and critics' own input normalisation
//!   ([`vigil_nn::Normalization`]): the saved network maps raw observations, which is what the
//!   estimator, the verifier and a robot see. The statistics are updated after each iteration's
//!   update, so the policy is one fixed function while a rollout is collected and learnt from.
//! - Truncated episodes are bootstrapped: the last reward gains γ·V(final observation).
//! - LPPO (OmniSafe's PPOLag) adds a cost critic with its own GAE; A_r is standardised over the
//!   rollout, A_c centred, and the actor maximises (A_r − λ·A_c)/(1 + λ) without renormalising
//!   per minibatch (so λ weighs a cost advantage in its own units against a standardised reward
//!   one). λ is updated once per iteration from the mean cost of the episodes that finished in
//!   it.

use crate::checkpoint::Checkpoint;
use crate::collect::{Collector, Episode};
use crate::config::{Algorithm, Config, PpoConfig};
use crate::gae::gae;
use crate::lagrange::Lagrange;
use crate::learner::Learner;
use crate::loss::{log_prob, policy_loss, sample_categorical, value_loss, Distribution};
use crate::metrics::{Metric, Metrics};
use crate::normalize::RunningMeanStd;
use crate::property_loss::PropertyLoss;
use crate::{seeded_rng, RlError};
use crate::{ShieldMask, DEFAULT_BAND};
use rand_core::Rng;
use rand_xoshiro::Xoshiro256PlusPlus;
use vigil_env::{Env, Space};
use vigil_nn::rng::{standard_normal as normal, uniform01};
use vigil_nn::{Activation, Adam, Gradients, Init, Network, Tape, Workspace};
use vigil_spec::Property;

/// The rollout of one iteration, step-major (`t · envs + i`).
#[derive(Default)]
struct Rollout {
    obs: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    values: Vec<f32>,
    cost_values: Vec<f32>,
    rewards: Vec<f32>,
    costs: Vec<f32>,
    dones: Vec<bool>,
    /// V and V_c of the observations after the last step.
    last_values: Vec<f32>,
    last_cost_values: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    cost_advantages: Vec<f32>,
    cost_returns: Vec<f32>,
}

/// A minibatch gathered from the rollout, and the buffers of one update.
#[derive(Default)]
struct Minibatch {
    rows: Vec<usize>,
    obs: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    values: Vec<f32>,
    grad: Vec<f32>,
    grad_value: Vec<f32>,
    tape: Tape,
}

pub struct Ppo {
    config: PpoConfig,
    pub actor: Network,
    critic: Network,
    cost_critic: Option<Network>,
    /// Gaussian policies: log standard deviation per action dimension.
    log_std: Vec<f32>,
    actor_opt: Adam,
    critic_opt: Adam,
    cost_opt: Option<Adam>,
    log_std_opt: Option<Adam>,
    lagrange: Option<Lagrange>,
    /// The property loss beside the actor's, when configured.
    pub property_loss: Option<PropertyLoss>,
    /// The shield the actor acts and learns under (`ppo.shielded`).
    pub shield: Option<ShieldMask>,
    obs_rms: Option<RunningMeanStd>,
    /// Iterations done, and planned in all (for learning-rate annealing).
    pub iteration: u64,
    iterations: u64,
    rollout: Rollout,
    batch: Minibatch,
    ws: Workspace,
    actor_grads: Gradients,
    critic_grads: Gradients,
    cost_grads: Option<Gradients>,
    scratch: Vec<f32>,
}

/// How far `ppo.shielded` lowers the logit of an action an active property forbids: its
/// probability falls by e⁻¹⁰⁰, so it is never drawn.
pub const SHIELDED_LOGIT: f32 = 100.0;

/// An MLP with orthogonal weights (gain √2 between layers, `head_gain` on the last), as
/// CleanRL initialises PPO's networks.
pub fn mlp(sizes: &[usize], hidden: Activation, head_gain: f32, seed: u64) -> Network {
    let mut net = Network::random(
        sizes,
        hidden,
        Activation::Identity,
        Init::Orthogonal { gain: 2f32.sqrt() },
        seed,
    );
    net.reinit_layer(sizes.len() - 2, head_gain, seed ^ 0xA5A5);
    net
}

impl Ppo {
    pub fn new(
        config: &Config,
        observation: &Space,
        action: &Space,
        seed: u64,
    ) -> Result<Ppo, RlError> {
        let ppo = config.ppo.clone().expect("validated: a PPO config has a [ppo] section");
        let obs_dim = observation.dim();
        let outputs = action.n().unwrap_or_else(|| action.dim());
        let act = config.network.activation.activation();
        let sizes = |out: usize| {
            let mut s = vec![obs_dim];
            s.extend(&config.network.hidden);
            s.push(out);
            s
        };
        let actor = mlp(&sizes(outputs), act, 0.01, seed ^ 1);
        let critic = mlp(&sizes(1), act, 1.0, seed ^ 2);
        let lppo = config.algorithm == Algorithm::Lppo;
        let cost_critic = lppo.then(|| mlp(&sizes(1), act, 1.0, seed ^ 3));
        let lr = ppo.lr as f32;
        let clip = ppo.max_grad_norm as f32;
        let continuous = !action.is_discrete();
        let steps_per_iteration = (ppo.rollout_steps * config.envs) as u64;
        Ok(Ppo {
            actor_opt: Adam::new(&actor, lr).with_max_grad_norm(clip),
            critic_opt: Adam::new(&critic, lr).with_max_grad_norm(clip),
            cost_opt: cost_critic.as_ref().map(|c| Adam::new(c, lr).with_max_grad_norm(clip)),
            log_std_opt: continuous.then(|| Adam::for_parameters(outputs, lr)),
            log_std: if continuous { vec![ppo.init_log_std as f32; outputs] } else { Vec::new() },
            lagrange: config.lagrange.as_ref().filter(|_| lppo).map(Lagrange::new),
            property_loss: None,
            shield: None,
            obs_rms: ppo.normalize_obs.then(|| RunningMeanStd::new(obs_dim)),
            iteration: 0,
            iterations: config.steps.div_ceil(steps_per_iteration),
            rollout: Rollout::default(),
            batch: Minibatch::default(),
            ws: Workspace::default(),
            actor_grads: Gradients::zeros_like(&actor),
            critic_grads: Gradients::zeros_like(&critic),
            cost_grads: cost_critic.as_ref().map(Gradients::zeros_like),
            scratch: vec![0.0; outputs],
            actor,
            critic,
            cost_critic,
            config: ppo,
        })
    }

    /// The learner of a run on a task whose hard-coded properties are `properties`: [`Ppo::new`]
    /// with the run's seed, acting and learning under the shield of `properties` when
    /// `ppo.shielded`, and training the property loss over them when configured.
    pub fn for_run(
        config: &Config,
        observation: &Space,
        action: &Space,
        properties: &[Property],
    ) -> Result<Ppo, RlError> {
        let mut ppo = Ppo::new(config, observation, action, config.seed)?;
        let outputs = ppo.actor.outputs();
        if config.ppo.as_ref().is_some_and(|c| c.shielded) {
            let domain = observation.bounds();
            let shield =
                ShieldMask::new(properties, observation.dim(), outputs, domain, DEFAULT_BAND)
                    .map_err(|e| RlError::Config {
                        origin: config.env.clone(),
                        message: format!("`ppo.shielded`: {e}"),
                    })?;
            ppo.shield = Some(shield);
            // A shield that cannot fold into the actor refuses the run before it starts.
            ppo.policy_network()?;
        }
        if let Some(loss) = &config.property_loss {
            let d = observation.dim();
            ppo.property_loss = Some(PropertyLoss::new(loss, properties, d, outputs, None)?);
        }
        Ok(ppo)
    }

    /// The policy to save, verify and deploy: the actor, normalisation included — with the
    /// shield folded in when it trains under one.
    pub fn policy_network(&self) -> Result<Network, RlError> {
        match &self.shield {
            Some(shield) => shield.fold(&self.actor),
            None => Ok(self.actor.clone()),
        }
    }

    pub fn lambda(&self) -> Option<f64> {
        self.lagrange.as_ref().map(Lagrange::lambda)
    }

    /// Acts `rollout_steps` times in every environment, recording what the update needs.
    fn collect<E: Env>(
        &mut self,
        col: &mut Collector<E>,
        rng: &mut Xoshiro256PlusPlus,
    ) -> Result<(), RlError> {
        let (n, d, ad) = (col.len(), col.obs_dim(), col.action_dim());
        let k = self.actor.outputs();
        let steps = self.config.rollout_steps;
        let gamma = self.config.gamma as f32;
        let Ppo { rollout: r, actor, critic, cost_critic, log_std, ws, scratch, shield, .. } = self;
        r.obs.clear();
        r.actions.clear();
        r.log_probs.clear();
        r.values.clear();
        r.cost_values.clear();
        r.rewards.clear();
        r.costs.clear();
        r.dones.clear();
        let dist = distribution(log_std);
        let bounds =
            col.envs.envs()[0].action_space().bounds().map(|(l, h)| (l.to_vec(), h.to_vec()));
        let mut env_actions = vec![0.0f32; n * ad];
        let mut outputs = vec![0.0f32; n * k];
        for _ in 0..steps {
            let obs = col.observations();
            r.obs.extend_from_slice(obs);
            outputs.copy_from_slice(actor.forward_batch(obs, n, ws)?);
            if let Some(shield) = shield.as_ref() {
                shield.apply(obs, n, &mut outputs, SHIELDED_LOGIT);
            }
            r.values.extend_from_slice(critic.forward_batch(obs, n, ws)?);
            if let Some(cc) = cost_critic.as_ref() {
                r.cost_values.extend_from_slice(cc.forward_batch(obs, n, ws)?);
            }
            for i in 0..n {
                let out = &outputs[i * k..(i + 1) * k];
                let start = r.actions.len();
                match dist {
                    Distribution::Categorical => {
                        let u = uniform01(rng);
                        let a = sample_categorical(out, u, scratch);
                        r.actions.push(a as f32);
                        env_actions[i] = a as f32;
                        // sample_categorical leaves ln softmax in scratch: log_prob's value.
                        r.log_probs.push(scratch[a]);
                        continue;
                    }
                    Distribution::Gaussian { log_std } => {
                        for j in 0..ad {
                            let a = out[j] + libm::expf(log_std[j]) * normal(rng) as f32;
                            r.actions.push(a);
                            let (lo, hi) =
                                bounds.as_ref().map_or((-1.0, 1.0), |(l, h)| (l[j], h[j]));
                            env_actions[i * ad + j] = a.clamp(lo, hi);
                        }
                    }
                }
                let lp = log_prob(dist, out, &r.actions[start..], scratch);
                r.log_probs.push(lp as f32);
            }
            col.step(actor, &env_actions)?;
            for i in 0..n {
                let mut reward = col.rewards[i];
                let mut cost = col.costs[i];
                if col.truncated[i] && !col.terminated[i] {
                    let last = &col.final_obs[i * d..(i + 1) * d];
                    reward += gamma * critic.forward_one(last, ws)?[0];
                    if let Some(cc) = cost_critic.as_ref() {
                        cost += gamma * cc.forward_one(last, ws)?[0];
                    }
                }
                r.rewards.push(reward);
                r.costs.push(cost);
                r.dones.push(col.terminated[i] || col.truncated[i]);
            }
        }
        // Values after the last step, to bootstrap the rollout's end.
        let obs = col.observations();
        r.last_values.clear();
        r.last_values.extend_from_slice(critic.forward_batch(obs, n, ws)?);
        if let Some(cc) = cost_critic.as_ref() {
            r.last_cost_values.clear();
            r.last_cost_values.extend_from_slice(cc.forward_batch(obs, n, ws)?);
        }
        Ok(())
    }

    /// GAE for rewards (and costs), then LPPO's combination (A_r − λ·A_c)/(1 + λ) of the
    /// standardised A_r and the centred A_c (OmniSafe's `standardized_adv_r` / `_c`).
    fn advantages(&mut self) {
        let (g, l) = (self.config.gamma, self.config.gae_lambda);
        let r = &mut self.rollout;
        let len = r.rewards.len();
        r.advantages.resize(len, 0.0);
        r.returns.resize(len, 0.0);
        gae(
            &r.rewards,
            &r.values,
            &r.dones,
            &r.last_values,
            g,
            l,
            &mut r.advantages,
            &mut r.returns,
        );
        if let Some(lagrange) = &self.lagrange {
            r.cost_advantages.resize(len, 0.0);
            r.cost_returns.resize(len, 0.0);
            let (adv, ret) = (&mut r.cost_advantages, &mut r.cost_returns);
            gae(&r.costs, &r.cost_values, &r.dones, &r.last_cost_values, g, l, adv, ret);
            let standardise = self.config.normalize_advantages;
            let (mean_r, std_r) = mean_std(&r.advantages);
            let (mean_c, _) = mean_std(&r.cost_advantages);
            let lambda = lagrange.lambda();
            for (a, c) in r.advantages.iter_mut().zip(&r.cost_advantages) {
                let (a_r, a_c) = (*a as f64, *c as f64 - mean_c);
                let a_r = if standardise { (a_r - mean_r) / (std_r + 1e-8) } else { a_r };
                *a = ((a_r - lambda * a_c) / (1.0 + lambda)) as f32;
            }
        }
    }

    /// Epochs of shuffled minibatch updates of the actor and the critics.
    fn update(
        &mut self,
        rng: &mut Xoshiro256PlusPlus,
        metrics: &mut Metrics,
        online: &[Property],
        env_steps: u64,
    ) -> Result<(), RlError> {
        let cfg = self.config.clone();
        let len = self.rollout.rewards.len();
        let mb = len / cfg.minibatches;
        if cfg.anneal_lr {
            let frac = 1.0 - self.iteration as f64 / self.iterations.max(1) as f64;
            let lr = (cfg.lr * frac.max(0.0)) as f32;
            self.actor_opt.lr = lr;
            self.critic_opt.lr = lr;
            if let Some(o) = &mut self.cost_opt {
                o.lr = lr;
            }
            if let Some(o) = &mut self.log_std_opt {
                o.lr = lr;
            }
        }
        let mut order: Vec<usize> = (0..len).collect();
        let (mut kl, mut entropy, mut pi_loss, mut v_loss, mut c_loss, mut clipfrac) =
            (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let mut updates = 0usize;
        let mut epochs_done = 0;
        let (mut property, mut property_bound, mut beta) = (0.0, 0.0, 0.0);
        for _ in 0..cfg.epochs {
            shuffle(&mut order, rng);
            let mut epoch_kl = 0.0;
            for chunk in order.chunks_exact(mb) {
                self.gather(chunk);
                // LPPO's advantages are normalised over the rollout already.
                let normalize = cfg.normalize_advantages && self.lagrange.is_none();
                let max_norm = Some(cfg.max_grad_norm as f32);
                let s =
                    self.actor_step(cfg.clip, cfg.entropy_coef, normalize, |loss, net, g| {
                        let p = loss.step(net, online, env_steps, rng, max_norm, g)?;
                        (property, property_bound, beta) =
                            (property + p.sampled, property_bound + p.bound, p.beta);
                        Ok(())
                    })?;
                v_loss += self.critic_step(false, &cfg)?;
                if self.cost_critic.is_some() {
                    c_loss += self.critic_step(true, &cfg)?;
                }
                kl += s.approx_kl;
                epoch_kl += s.approx_kl / (len / mb) as f64;
                entropy += s.entropy;
                pi_loss += s.loss;
                clipfrac += s.clip_fraction;
                updates += 1;
                if !(s.loss.is_finite() && v_loss.is_finite() && c_loss.is_finite()) {
                    return Err(RlError::Diverged(format!(
                        "a PPO loss became non-finite at iteration {} (policy {}, value {v_loss})",
                        self.iteration, s.loss
                    )));
                }
            }
            epochs_done += 1;
            if cfg.target_kl.is_some_and(|t| epoch_kl > t) {
                break;
            }
        }
        let u = updates.max(1) as f64;
        metrics.set(Metric::Kl, kl / u);
        metrics.set(Metric::Entropy, entropy / u);
        metrics.set(Metric::LossPi, pi_loss / u);
        metrics.set(Metric::LossRewardCritic, v_loss / u);
        metrics.set(Metric::ClipFraction, clipfrac / u);
        metrics.set(Metric::StopIter, epochs_done as f64);
        metrics.set(Metric::LearningRate, self.actor_opt.lr as f64);
        if self.cost_critic.is_some() {
            metrics.set(Metric::LossCostCritic, c_loss / u);
        }
        if let Some(loss) = &mut self.property_loss {
            metrics.set(Metric::LossProperty, property / u);
            metrics.set(Metric::LossPropertyBound, property_bound / u);
            metrics.set(Metric::PropertyBeta, beta);
            if loss.is_certified() {
                metrics.set(Metric::PropertyBoxesProven, loss.certified_fraction(&self.actor)?);
            }
        }
        if !self.log_std.is_empty() {
            let mean_std = self.log_std.iter().map(|l| libm::exp(*l as f64)).sum::<f64>()
                / self.log_std.len() as f64;
            metrics.set(Metric::PolicyStd, mean_std);
        }
        Ok(())
    }

    /// Copies the rows `rows` of the rollout into the minibatch buffers.
    fn gather(&mut self, rows: &[usize]) {
        let (r, b) = (&self.rollout, &mut self.batch);
        let d = r.obs.len() / r.rewards.len();
        let ad = r.actions.len() / r.rewards.len();
        b.rows.clear();
        b.rows.extend_from_slice(rows);
        b.obs.clear();
        b.actions.clear();
        b.log_probs.clear();
        b.advantages.clear();
        for &k in rows {
            b.obs.extend_from_slice(&r.obs[k * d..(k + 1) * d]);
            b.actions.extend_from_slice(&r.actions[k * ad..(k + 1) * ad]);
            b.log_probs.push(r.log_probs[k]);
            b.advantages.push(r.advantages[k]);
        }
    }

    /// One minibatch step of the actor; `property_step` adds the property loss's gradient
    /// (when there is one) before the optimiser steps.
    fn actor_step(
        &mut self,
        clip: f64,
        entropy_coef: f64,
        normalize: bool,
        mut property_step: impl FnMut(
            &mut PropertyLoss,
            &Network,
            &mut Gradients,
        ) -> Result<(), RlError>,
    ) -> Result<crate::loss::PolicyStats, RlError> {
        let b = &mut self.batch;
        let rows = b.log_probs.len();
        if normalize && rows > 1 {
            let mean = b.advantages.iter().map(|a| *a as f64).sum::<f64>() / rows as f64;
            let var = b.advantages.iter().map(|a| (*a as f64 - mean).powi(2)).sum::<f64>()
                / (rows - 1) as f64;
            let std = var.sqrt() + 1e-8;
            for a in &mut b.advantages {
                *a = ((*a as f64 - mean) / std) as f32;
            }
        }
        let mut outputs = self.actor.forward_train(&b.obs, rows, &mut b.tape)?.to_vec();
        if let Some(shield) = &self.shield {
            // A constant shift of the logits: their gradient is the masked softmax's.
            shield.apply(&b.obs, rows, &mut outputs, SHIELDED_LOGIT);
        }
        b.grad.resize(outputs.len(), 0.0);
        let mut grad_log_std = vec![0.0f32; self.log_std.len()];
        let dist = distribution(&self.log_std);
        let stats = policy_loss(
            dist,
            &outputs,
            &b.actions,
            &b.log_probs,
            &b.advantages,
            clip,
            entropy_coef,
            &mut b.grad,
            &mut grad_log_std,
            &mut self.scratch,
        );
        self.actor_grads.zero();
        self.actor.backward(&mut b.tape, &b.grad, &mut self.actor_grads, None)?;
        if let Some(loss) = &mut self.property_loss {
            // Each gradient clipped on its own (PropertyLoss::step says why), then the sum.
            clip_norm(&mut self.actor_grads, self.actor_opt.max_grad_norm);
            property_step(loss, &self.actor, &mut self.actor_grads)?;
        }
        self.actor_opt.step(&mut self.actor, &self.actor_grads);
        if let Some(opt) = &mut self.log_std_opt {
            opt.step_slice(&mut self.log_std, &grad_log_std);
        }
        Ok(stats)
    }

    /// One minibatch step of the reward critic (or, with `cost`, of the cost critic).
    fn critic_step(&mut self, cost: bool, cfg: &PpoConfig) -> Result<f64, RlError> {
        let (r, b) = (&self.rollout, &mut self.batch);
        let (returns, old) =
            if cost { (&r.cost_returns, &r.cost_values) } else { (&r.returns, &r.values) };
        b.returns.clear();
        b.values.clear();
        b.returns.extend(b.rows.iter().map(|&k| returns[k]));
        b.values.extend(b.rows.iter().map(|&k| old[k]));
        let (net, opt, grads) = if cost {
            (
                self.cost_critic.as_mut().expect("LPPO has a cost critic"),
                self.cost_opt.as_mut().expect("LPPO has a cost optimiser"),
                self.cost_grads.as_mut().expect("LPPO has cost gradients"),
            )
        } else {
            (&mut self.critic, &mut self.critic_opt, &mut self.critic_grads)
        };
        let rows = b.rows.len();
        let values = net.forward_train(&b.obs, rows, &mut b.tape)?;
        b.grad_value.resize(rows, 0.0);
        let loss = value_loss(
            values,
            &b.values,
            &b.returns,
            cfg.value_clip,
            cfg.value_coef,
            &mut b.grad_value,
        );
        grads.zero();
        net.backward(&mut b.tape, &b.grad_value, grads, None)?;
        opt.step(net, grads);
        Ok(loss)
    }

    /// The running observation statistics become the networks' input normalisation.
    fn apply_normalization(&mut self) -> Result<(), RlError> {
        let norm = self.obs_rms.as_ref().map(RunningMeanStd::normalization);
        self.actor.set_normalization(norm.clone())?;
        self.critic.set_normalization(norm.clone())?;
        if let Some(c) = &mut self.cost_critic {
            c.set_normalization(norm)?;
        }
        Ok(())
    }
}

impl<E: Env> Learner<E> for Ppo {
    fn columns(&self, config: &Config) -> Vec<Metric> {
        use Metric::*;
        let mut columns = Vec::new();
        if config.algorithm == Algorithm::Lppo {
            columns.extend([LagrangeMultiplier, LossCostCritic]);
        }
        columns.extend([Kl, Entropy, LossPi, LossRewardCritic, ClipFraction, StopIter]);
        columns.push(LearningRate);
        if config.continuous {
            columns.push(PolicyStd);
        }
        columns
    }

    /// One PPO iteration; records its training statistics in `metrics` and returns the
    /// episodes that finished in it.
    fn iterate(
        &mut self,
        collector: &mut Collector<E>,
        seed: u64,
        metrics: &mut Metrics,
    ) -> Result<Vec<Episode>, RlError> {
        let mut rng = seeded_rng(seed);
        self.collect(collector, &mut rng)?;
        let episodes = collector.take_finished();
        if let Some(lagrange) = &mut self.lagrange {
            let mean_cost = (!episodes.is_empty())
                .then(|| episodes.iter().map(|e| e.cost).sum::<f64>() / episodes.len() as f64);
            let lambda = lagrange.update(mean_cost);
            if !lambda.is_finite() {
                return Err(RlError::Diverged(format!("the Lagrange multiplier became {lambda}")));
            }
        }
        self.advantages();
        let steps = collector.env_steps;
        self.update(&mut rng, metrics, collector.penalty.online(), steps)?;
        if let Some(rms) = &mut self.obs_rms {
            rms.update(&self.rollout.obs);
            self.apply_normalization()?;
        }
        self.iteration += 1;
        if let Some(l) = self.lambda() {
            metrics.set(Metric::LagrangeMultiplier, l);
        }
        Ok(episodes)
    }

    fn policy(&self) -> Result<Network, RlError> {
        // A diverged actor is reported as such, before folding a shield into it.
        crate::learner::finite(self.actor.clone()).and_then(|_| self.policy_network())
    }

    fn outputs(&self) -> usize {
        self.actor.outputs()
    }

    /// Saves everything the next iteration depends on.
    fn save(&self, ck: &mut Checkpoint) {
        ck.set("ppo.iteration", self.iteration);
        ck.put_network("actor", &self.actor);
        ck.put_adam("actor.adam", &self.actor_opt);
        ck.put_network("critic", &self.critic);
        ck.put_adam("critic.adam", &self.critic_opt);
        if let (Some(c), Some(o)) = (&self.cost_critic, &self.cost_opt) {
            ck.put_network("cost_critic", c);
            ck.put_adam("cost_critic.adam", o);
        }
        if let Some(o) = &self.log_std_opt {
            ck.put("log_std", &self.log_std);
            ck.put_adam("log_std.adam", o);
        }
        if let Some(l) = &self.lagrange {
            ck.set("lagrange", l.state().to_vec());
        }
        if let Some(rms) = &self.obs_rms {
            ck.set("obs_rms.count", rms.count);
            ck.set("obs_rms.mean", rms.mean.clone());
            ck.set("obs_rms.var", rms.var.clone());
        }
    }

    fn restore(&mut self, ck: &Checkpoint) -> Result<(), RlError> {
        self.iteration = ck.u64("ppo.iteration")?;
        ck.get_network("actor", &mut self.actor)?;
        ck.get_adam("actor.adam", &mut self.actor_opt)?;
        ck.get_network("critic", &mut self.critic)?;
        ck.get_adam("critic.adam", &mut self.critic_opt)?;
        if let (Some(c), Some(o)) = (&mut self.cost_critic, &mut self.cost_opt) {
            ck.get_network("cost_critic", c)?;
            ck.get_adam("cost_critic.adam", o)?;
        }
        if let Some(o) = &mut self.log_std_opt {
            let n = self.log_std.len();
            self.log_std.copy_from_slice(ck.get("log_std", n)?);
            ck.get_adam("log_std.adam", o)?;
        }
        if let Some(l) = &mut self.lagrange {
            l.restore(&ck.f64s("lagrange")?);
        }
        if let Some(rms) = &mut self.obs_rms {
            rms.count = ck.f64("obs_rms.count")?;
            let (mean, var) = (ck.f64s("obs_rms.mean")?, ck.f64s("obs_rms.var")?);
            if mean.len() != rms.mean.len() || var.len() != rms.var.len() {
                return Err(RlError::Resume("observation statistics of another size".into()));
            }
            rms.mean = mean;
            rms.var = var;
            // The networks normalise from the first update on.
            if self.iteration > 0 {
                self.apply_normalization()?;
            }
        }
        Ok(())
    }
}

/// Categorical without log standard deviations, Gaussian with them.
fn distribution(log_std: &[f32]) -> Distribution<'_> {
    if log_std.is_empty() {
        Distribution::Categorical
    } else {
        Distribution::Gaussian { log_std }
    }
}

/// Scales `grads` down to the norm `max_norm` when it is larger.
pub(crate) fn clip_norm(grads: &mut Gradients, max_norm: Option<f32>) {
    let norm = grads.norm();
    if let Some(m) = max_norm.filter(|m| norm > *m) {
        grads.scale(m / norm);
    }
}

/// Mean and (population) standard deviation, in f64.
fn mean_std(values: &[f32]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().map(|v| *v as f64).sum::<f64>() / n;
    let var = values.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Fisher–Yates.
fn shuffle(order: &mut [usize], rng: &mut Xoshiro256PlusPlus) {
    for i in (1..order.len()).rev() {
        let j = ((rng.next_u64() as u128 * (i as u128 + 1)) >> 64) as usize;
        order.swap(i, j);
    }
}
