//! Dueling (Wang et al. 2016) Double (van Hasselt et al. 2016) DQN, Stable-Baselines3's
//! formulation: ε-greedy acting with a linear schedule, a replay buffer of penalised rewards
//! (the penalty applies to the stored reward), Huber loss on Q(s, a) against
//! r + γ·Q_target(s′, argmax_a Q(s′, a)), and a Polyak-averaged (or periodically copied) target
//! network.
//!
//! The dueling architecture has separate value and advantage streams after shared layers
//! (Wang et al.): with `network.hidden = [h₁, …, h_k]` the shared layers are h₁ … h_{k−1}, and
//! V and A each get their own hidden layer of h_k units and their own head. Both streams are
//! held as one plain network: one layer of 2·h_k units (V's, then A's) and a head with 1 + n
//! outputs [V, A₁ … A_n] whose V row reads only V's units and whose A rows only A's — the
//! other weights start at 0 and their gradients are masked ([`separate_streams`]), so they stay
//! 0. The Q-values are V + A − mean(A), linear in the head, so the head folds into a plain dense
//! layer ([`fold_dueling`]): the saved, estimated and verified network is an ordinary ReLU
//! Q-network whose arg-max is the greedy action.

use crate::checkpoint::Checkpoint;
use crate::collect::{Collector, Episode};
use crate::config::{Config, DqnConfig};
use crate::learner::Learner;
use crate::metrics::{Metric, Metrics};
use crate::policy::argmax;
use crate::ppo::mlp;
use crate::property_loss::{PropertyLoss, PropertyLossStats};
use crate::{seeded_rng, RlError};
use rand_core::Rng;
use vigil_env::{Env, Space};
use vigil_nn::rng::uniform01;
use vigil_nn::{Adam, Dense, Gradients, Network, Tape, Workspace};
use vigil_spec::Property;

/// The Q-network of a dueling network: its head V + A − mean(A) as one dense layer.
pub fn fold_dueling(net: &Network) -> Network {
    let layers = net.layers();
    let head = &layers[layers.len() - 1];
    let (inputs, n) = (head.inputs, head.outputs - 1);
    let row = |o: usize| &head.weight[o * inputs..(o + 1) * inputs];
    let mut weight = vec![0.0f32; n * inputs];
    let mut bias = vec![0.0f32; n];
    let mean_bias = head.bias[1..].iter().map(|b| *b as f64).sum::<f64>() / n as f64;
    for j in 0..inputs {
        let mean_a = (1..=n).map(|o| row(o)[j] as f64).sum::<f64>() / n as f64;
        for a in 0..n {
            weight[a * inputs + j] = (row(0)[j] as f64 + row(a + 1)[j] as f64 - mean_a) as f32;
        }
    }
    for (b, a_bias) in bias.iter_mut().zip(&head.bias[1..]) {
        *b = (head.bias[0] as f64 + *a_bias as f64 - mean_bias) as f32;
    }
    let mut folded: Vec<Dense> = layers[..layers.len() - 1].to_vec();
    folded.push(
        Dense::new(inputs, n, weight, bias, head.activation).expect("shapes by construction"),
    );
    let mut q = Network::with_normalization(folded, net.normalization().cloned())
        .expect("same layers, same normalisation");
    q.metadata = net.metadata.clone();
    q
}

/// The Q-values as a linear map of the dueling network's outputs [V, A₁ … A_n]:
/// Q_a = V + A_a − mean(A), as an n × (1 + n) row-major matrix (what the property loss's
/// rows are mapped through).
pub fn dueling_head(n: usize) -> Vec<f32> {
    let mut m = vec![0.0f32; n * (n + 1)];
    for a in 0..n {
        m[a * (n + 1)] = 1.0;
        for b in 0..n {
            m[a * (n + 1) + 1 + b] = (a == b) as u8 as f32 - 1.0 / n as f32;
        }
    }
    m
}

/// Layer sizes of the dueling network (module docs): observation, shared layers, both
/// streams' hidden layer, [V, A].
fn dueling_sizes(observation: usize, hidden: &[usize], actions: usize) -> Vec<usize> {
    let (shared, stream) = hidden.split_at(hidden.len() - 1);
    let mut sizes = vec![observation];
    sizes.extend(shared);
    sizes.extend([2 * stream[0], actions + 1]);
    sizes
}

/// Zeroes the head's cross-stream entries of `weight` (or of its gradient): V (row 0) reads
/// the first half of the streams' units, each A row the second half.
pub fn separate_streams(weight: &mut [f32], outputs: usize) {
    let inputs = weight.len() / outputs;
    let h = inputs / 2;
    for (o, row) in weight.chunks_exact_mut(inputs).enumerate() {
        let other = if o == 0 { &mut row[h..] } else { &mut row[..h] };
        other.fill(0.0);
    }
}

/// Q-values of `rows` rows of dueling outputs `[V, A_1..A_n]` into `q` (rows × n).
fn aggregate(outputs: &[f32], n: usize, q: &mut Vec<f32>) {
    q.clear();
    for row in outputs.chunks_exact(n + 1) {
        let mean = row[1..].iter().sum::<f32>() / n as f32;
        q.extend(row[1..].iter().map(|a| row[0] + a - mean));
    }
}

/// The Double-DQN target r + γ·(1 − terminated)·Q_target(s′, argmax_a Q_online(s′, a)): the
/// online network picks the action, the target network values it.
pub fn double_q_target(
    reward: f32,
    terminated: bool,
    gamma: f32,
    q_online_next: &[f32],
    q_target_next: &[f32],
) -> f32 {
    let live = if terminated { 0.0 } else { 1.0 };
    reward + gamma * live * q_target_next[argmax(q_online_next)]
}

/// A ring buffer of transitions.
struct Replay {
    capacity: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<f32>,
    len: usize,
    next: usize,
}

impl Replay {
    fn new(capacity: usize, obs_dim: usize) -> Self {
        Replay {
            capacity,
            obs: vec![0.0; capacity * obs_dim],
            next_obs: vec![0.0; capacity * obs_dim],
            actions: vec![0.0; capacity],
            rewards: vec![0.0; capacity],
            terminated: vec![0.0; capacity],
            len: 0,
            next: 0,
        }
    }

    fn push(&mut self, obs: &[f32], next_obs: &[f32], action: f32, reward: f32, terminated: bool) {
        let d = obs.len();
        let k = self.next;
        self.obs[k * d..(k + 1) * d].copy_from_slice(obs);
        self.next_obs[k * d..(k + 1) * d].copy_from_slice(next_obs);
        self.actions[k] = action;
        self.rewards[k] = reward;
        self.terminated[k] = terminated as u8 as f32;
        self.next = (k + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }
}

pub struct Dqn {
    config: DqnConfig,
    steps: u64,
    actions: usize,
    /// Dueling networks with 1 + n outputs.
    online: Network,
    target: Network,
    /// `fold_dueling(online)`, refreshed after every update: the policy the penalty samples.
    greedy: Network,
    opt: Adam,
    replay: Replay,
    updates: u64,
    grads: Gradients,
    /// The property loss beside the TD loss, when configured.
    pub property_loss: Option<PropertyLoss>,
    tape: Tape,
    ws: Workspace,
    batch_obs: Vec<f32>,
    batch_next: Vec<f32>,
    q: Vec<f32>,
    q_next: Vec<f32>,
    q_target: Vec<f32>,
    grad: Vec<f32>,
}

impl Dqn {
    pub fn new(
        config: &Config,
        observation: &Space,
        action: &Space,
        seed: u64,
    ) -> Result<Self, RlError> {
        let dqn = config.dqn.clone().expect("validated: a DQN config has a [dqn] section");
        let n = action.n().ok_or_else(|| RlError::Config {
            origin: config.env.clone(),
            message: "DQN needs a discrete action space".into(),
        })?;
        let d = observation.dim();
        let sizes = dueling_sizes(d, &config.network.hidden, n);
        let mut online = mlp(&sizes, config.network.activation.activation(), 1.0, seed ^ 4);
        let head = online.layers().len() - 1;
        if let Some((weight, _)) = online.layers_mut().nth(head) {
            separate_streams(weight, n + 1);
        }
        let opt = Adam::new(&online, dqn.lr as f32).with_max_grad_norm(dqn.max_grad_norm as f32);
        Ok(Dqn {
            steps: config.steps,
            actions: n,
            target: online.clone(),
            greedy: fold_dueling(&online),
            grads: Gradients::zeros_like(&online),
            property_loss: None,
            replay: Replay::new(dqn.buffer_size, d),
            online,
            opt,
            updates: 0,
            tape: Tape::default(),
            ws: Workspace::default(),
            batch_obs: Vec::new(),
            batch_next: Vec::new(),
            q: Vec::new(),
            q_next: Vec::new(),
            q_target: Vec::new(),
            grad: Vec::new(),
            config: dqn,
        })
    }

    /// The learner of a run on a task whose hard-coded properties are `properties`: [`Dqn::new`]
    /// with the run's seed, training the property loss over them when configured.
    pub fn for_run(
        config: &Config,
        observation: &Space,
        action: &Space,
        properties: &[Property],
    ) -> Result<Dqn, RlError> {
        let mut dqn = Dqn::new(config, observation, action, config.seed)?;
        if let Some(loss) = &config.property_loss {
            // DQN trains the dueling network [V, A]; the properties speak of its Q-values.
            let (d, n) = (observation.dim(), dqn.actions);
            let head = Some(dueling_head(n));
            dqn.property_loss = Some(PropertyLoss::new(loss, properties, d, n + 1, head)?);
        }
        Ok(dqn)
    }

    /// The greedy Q-network to save, verify and deploy.
    pub fn policy_network(&self) -> Network {
        self.greedy.clone()
    }

    /// ε after `env_steps` environment steps.
    fn epsilon(&self, env_steps: u64) -> f64 {
        let c = &self.config;
        let frac = (env_steps as f64 / (c.eps_fraction * self.steps as f64).max(1.0)).min(1.0);
        c.eps_start + frac * (c.eps_end - c.eps_start)
    }

    /// One gradient step on a uniformly drawn minibatch (and the property loss over the
    /// hard-coded and `online` properties); returns (Huber loss, mean Q, the property loss's
    /// measures).
    fn learn(
        &mut self,
        rng: &mut rand_xoshiro::Xoshiro256PlusPlus,
        online: &[Property],
        env_steps: u64,
    ) -> Result<(f64, f64, PropertyLossStats), RlError> {
        let (b, n) = (self.config.batch_size, self.actions);
        let d = self.online.inputs();
        let gamma = self.config.gamma as f32;
        let r = &self.replay;
        let picks: Vec<usize> =
            (0..b).map(|_| ((rng.next_u64() as u128 * r.len as u128) >> 64) as usize).collect();
        self.batch_obs.clear();
        self.batch_next.clear();
        for &k in &picks {
            self.batch_obs.extend_from_slice(&r.obs[k * d..(k + 1) * d]);
            self.batch_next.extend_from_slice(&r.next_obs[k * d..(k + 1) * d]);
        }
        // Double Q: the online network picks a′, the target network values it.
        let next_online = self.online.forward_batch(&self.batch_next, b, &mut self.ws)?;
        aggregate(next_online, n, &mut self.q_next);
        let next_target = self.target.forward_batch(&self.batch_next, b, &mut self.ws)?;
        aggregate(next_target, n, &mut self.q_target);
        let outputs = self.online.forward_train(&self.batch_obs, b, &mut self.tape)?;
        aggregate(outputs, n, &mut self.q);
        self.grad.clear();
        self.grad.resize(b * (n + 1), 0.0);
        let (mut loss, mut q_mean) = (0.0f64, 0.0f64);
        for (row, &k) in picks.iter().enumerate() {
            let y = double_q_target(
                r.rewards[k],
                r.terminated[k] > 0.0,
                gamma,
                &self.q_next[row * n..(row + 1) * n],
                &self.q_target[row * n..(row + 1) * n],
            );
            let a = r.actions[k] as usize;
            let diff = self.q[row * n + a] - y;
            q_mean += self.q[row * n + a] as f64 / b as f64;
            // Huber (smooth L1, δ = 1): ½x² inside, |x| − ½ outside.
            loss += if diff.abs() < 1.0 { 0.5 * diff * diff } else { diff.abs() - 0.5 } as f64
                / b as f64;
            let g = diff.clamp(-1.0, 1.0) / b as f32;
            // ∂Q_a/∂V = 1, ∂Q_a/∂A_j = [j = a] − 1/n.
            let grad = &mut self.grad[row * (n + 1)..(row + 1) * (n + 1)];
            grad[0] = g;
            for (j, gj) in grad[1..].iter_mut().enumerate() {
                *gj = g * ((j == a) as u8 as f32 - 1.0 / n as f32);
            }
        }
        if !loss.is_finite() {
            return Err(RlError::Diverged(format!(
                "the DQN loss became {loss} after {} updates",
                self.updates
            )));
        }
        self.grads.zero();
        self.online.backward(&mut self.tape, &self.grad, &mut self.grads, None)?;
        let property = match &mut self.property_loss {
            Some(l) => {
                // Each gradient clipped on its own (PropertyLoss::step says why), then the sum.
                let max_norm = self.opt.max_grad_norm;
                crate::ppo::clip_norm(&mut self.grads, max_norm);
                l.step(&self.online, online, env_steps, rng, max_norm, &mut self.grads)?
            }
            None => PropertyLossStats::default(),
        };
        if let Some((head, _)) = self.grads.layers.last_mut() {
            separate_streams(head, n + 1);
        }
        self.opt.step(&mut self.online, &self.grads);
        self.updates += 1;
        if self.updates.is_multiple_of(self.config.target_every) {
            let tau = self.config.tau as f32;
            for ((w, bias), source) in self.target.layers_mut().zip(self.online.layers()) {
                for (t, s) in
                    w.iter_mut().zip(&source.weight).chain(bias.iter_mut().zip(&source.bias))
                {
                    *t += tau * (s - *t);
                }
            }
        }
        self.greedy = fold_dueling(&self.online);
        Ok((loss, q_mean, property))
    }
}

impl<E: Env> Learner<E> for Dqn {
    fn columns(&self, _: &Config) -> Vec<Metric> {
        vec![Metric::Epsilon, Metric::LossQ, Metric::QMean]
    }

    /// A block: `log_every` vectorised steps of acting, storing and learning.
    fn iterate(
        &mut self,
        col: &mut Collector<E>,
        seed: u64,
        metrics: &mut Metrics,
    ) -> Result<Vec<Episode>, RlError> {
        let mut rng = seeded_rng(seed);
        let (n, d) = (col.len(), col.obs_dim());
        let mut actions = vec![0.0f32; n];
        let mut prev = Vec::new();
        let (mut loss_sum, mut loss_count, mut q_sum) = (0.0, 0usize, 0.0);
        let mut property = PropertyLossStats::default();
        for _ in 0..self.config.log_every {
            let eps = self.epsilon(col.env_steps);
            let obs = col.observations();
            let q = self.greedy.forward_batch(obs, n, &mut self.ws)?;
            for (i, a) in actions.iter_mut().enumerate() {
                let u = uniform01(&mut rng);
                *a = if u < eps {
                    ((rng.next_u64() as u128 * self.actions as u128) >> 64) as f32
                } else {
                    argmax(&q[i * self.actions..(i + 1) * self.actions]) as f32
                };
            }
            prev.clear();
            prev.extend_from_slice(obs);
            col.step(&self.greedy, &actions)?;
            for i in 0..n {
                self.replay.push(
                    &prev[i * d..(i + 1) * d],
                    &col.final_obs[i * d..(i + 1) * d],
                    actions[i],
                    col.rewards[i],
                    col.terminated[i],
                );
            }
            let due = col.env_steps >= self.config.learning_starts
                && self.replay.len >= self.config.batch_size;
            if due && (col.env_steps / n as u64).is_multiple_of(self.config.train_every) {
                for _ in 0..self.config.gradient_steps {
                    let steps = col.env_steps;
                    let (loss, q_mean, p) = self.learn(&mut rng, col.penalty.online(), steps)?;
                    property.sampled += p.sampled;
                    property.bound += p.bound;
                    property.beta = p.beta;
                    loss_sum += loss;
                    q_sum += q_mean;
                    loss_count += 1;
                }
            }
        }
        metrics.set(Metric::Epsilon, self.epsilon(col.env_steps));
        if loss_count > 0 {
            metrics.set(Metric::LossQ, loss_sum / loss_count as f64);
            metrics.set(Metric::QMean, q_sum / loss_count as f64);
            if self.property_loss.is_some() {
                metrics.set(Metric::LossProperty, property.sampled / loss_count as f64);
                metrics.set(Metric::LossPropertyBound, property.bound / loss_count as f64);
                metrics.set(Metric::PropertyBeta, property.beta);
            }
        }
        if let Some(loss) = self.property_loss.as_mut().filter(|l| l.is_certified()) {
            metrics.set(Metric::PropertyBoxesProven, loss.certified_fraction(&self.online)?);
        }
        Ok(col.take_finished())
    }

    fn policy(&self) -> Result<Network, RlError> {
        Ok(self.policy_network())
    }

    fn outputs(&self) -> usize {
        self.actions
    }

    fn save(&self, ck: &mut Checkpoint) {
        ck.put_network("online", &self.online);
        ck.put_network("target", &self.target);
        ck.put_adam("online.adam", &self.opt);
        ck.set("dqn.updates", self.updates);
        let r = &self.replay;
        ck.set("replay.len", r.len as u64);
        ck.set("replay.next", r.next as u64);
        let d = self.online.inputs();
        ck.put("replay.obs", &r.obs[..r.len * d]);
        ck.put("replay.next_obs", &r.next_obs[..r.len * d]);
        ck.put("replay.actions", &r.actions[..r.len]);
        ck.put("replay.rewards", &r.rewards[..r.len]);
        ck.put("replay.terminated", &r.terminated[..r.len]);
    }

    fn restore(&mut self, ck: &Checkpoint) -> Result<(), RlError> {
        ck.get_network("online", &mut self.online)?;
        ck.get_network("target", &mut self.target)?;
        ck.get_adam("online.adam", &mut self.opt)?;
        self.updates = ck.u64("dqn.updates")?;
        let d = self.online.inputs();
        let r = &mut self.replay;
        r.len = (ck.u64("replay.len")? as usize).min(r.capacity);
        r.next = ck.u64("replay.next")? as usize % r.capacity;
        r.obs[..r.len * d].copy_from_slice(ck.get("replay.obs", r.len * d)?);
        r.next_obs[..r.len * d].copy_from_slice(ck.get("replay.next_obs", r.len * d)?);
        r.actions[..r.len].copy_from_slice(ck.get("replay.actions", r.len)?);
        r.rewards[..r.len].copy_from_slice(ck.get("replay.rewards", r.len)?);
        r.terminated[..r.len].copy_from_slice(ck.get("replay.terminated", r.len)?);
        self.greedy = fold_dueling(&self.online);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_nn::{Activation, Init};

    #[test]
    fn the_folded_head_computes_the_dueling_q_values() {
        let net =
            Network::random(&[4, 8, 4], Activation::Relu, Activation::Identity, Init::Xavier, 3);
        let q = fold_dueling(&net);
        assert_eq!(q.outputs(), 3);
        for x in [[0.1f32, -0.5, 0.3, 0.9], [1.0, 0.0, -1.0, 0.2]] {
            let raw = net.forward(&x).unwrap();
            let mut want = Vec::new();
            aggregate(&raw, 3, &mut want);
            for (a, b) in q.forward(&x).unwrap().iter().zip(&want) {
                assert!((a - b).abs() < 1e-5, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn the_streams_stay_separate_through_training() {
        let cfg = crate::Config::from_toml_str(
            "algorithm = \"duel-ddqn\"\nenv = \"fixed-obs-t\"\nsteps = 3000\nenvs = 2\n\
             [network]\nhidden = [16, 8]\n[dqn]\nlearning_starts = 200\nbatch_size = 32\n",
            "test",
        )
        .unwrap();
        let task = vigil_env::make_task(&cfg.env, cfg.continuous).unwrap();
        let (obs, act) = (task.observation_space().clone(), task.action_space().clone());
        let mut dqn = Dqn::new(&cfg, &obs, &act, 5).unwrap();
        let sizes: Vec<usize> = dqn.online.layers().iter().map(|l| l.outputs).collect();
        assert_eq!(sizes, vec![16, 16, 7], "shared 16, two streams of 8, [V, A₁..A₆]");
        let penalty = crate::Penalty::new(&cfg.penalty, Vec::new(), obs.dim(), 6, 1).unwrap();
        let envs = vigil_env::VecEnv::new(vec![task; 2], 3).unwrap();
        let mut col = Collector::new(envs, penalty);
        for block in 0..8 {
            dqn.iterate(&mut col, block, &mut Metrics::default()).unwrap();
        }
        assert!(dqn.updates > 0);
        let head = dqn.online.layers().last().unwrap();
        let row = |o: usize| &head.weight[o * 16..(o + 1) * 16];
        assert!(row(0)[8..].iter().all(|w| *w == 0.0), "V reads only its own units");
        assert!((1..7).all(|o| row(o)[..8].iter().all(|w| *w == 0.0)), "A reads only its own");
        assert!(row(0)[..8].iter().any(|w| *w != 0.0) && row(3)[8..].iter().any(|w| *w != 0.0));
        // The folded network is a plain ReLU network computing V + A − mean(A).
        let q = fold_dueling(&dqn.online);
        let x = col.observations()[..obs.dim()].to_vec();
        let mut want = Vec::new();
        aggregate(&dqn.online.forward(&x).unwrap(), 6, &mut want);
        for (a, b) in q.forward(&x).unwrap().iter().zip(&want) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn double_q_target_on_a_tiny_example() {
        // Online Q(s′) = [1, 3] picks a′ = 1; the target network values it at 2, so
        // y = 0.5 + 0.9·2 = 2.3 — not 0.5 + 0.9·5, which plain DQN's max over the target gives.
        let y = double_q_target(0.5, false, 0.9, &[1.0, 3.0], &[5.0, 2.0]);
        assert!((y - 2.3).abs() < 1e-6, "{y}");
        assert_eq!(double_q_target(0.5, true, 0.9, &[1.0, 3.0], &[5.0, 2.0]), 0.5);
        // Dueling aggregation of [V, A1, A2] = [1, 2, 4]: Q = V + A − mean A = [0, 2].
        let mut q = Vec::new();
        aggregate(&[1.0, 2.0, 4.0], 2, &mut q);
        assert_eq!(q, vec![0.0, 2.0]);
    }
}
