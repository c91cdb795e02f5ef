//! The [`Learner`] trait: what a training run drives, one logged row at a time. A learner
//! owns its networks, optimisers and buffers; the run owns the environments (a
//! [`Collector`]), the directory and the log. Adding an algorithm is a file implementing this
//! trait plus its entries in the registry (`registry.rs`).

use crate::checkpoint::Checkpoint;
use crate::collect::{Collector, Episode};
use crate::config::Config;
use crate::metrics::{Metric, Metrics};
use crate::RlError;
use vigil_env::Env;
use vigil_nn::Network;

/// A learner on environments of type `E`.
pub(crate) trait Learner<E: Env> {
    /// Its own columns of `progress.csv` for `config`, in the order of [`Metric`]: after the
    /// run's episode columns, before the property loss's and the times.
    fn columns(&self, config: &Config) -> Vec<Metric>;

    /// One logged row (a PPO iteration, a DQN block): acts in `collector`'s environments and
    /// learns, with every random choice drawn from `seed`; records its columns in `metrics`
    /// (a column it has no value for stays NaN) and returns the episodes that finished.
    fn iterate(
        &mut self,
        collector: &mut Collector<E>,
        seed: u64,
        metrics: &mut Metrics,
    ) -> Result<Vec<Episode>, RlError>;

    /// The policy network to save, verify and deploy (it may be built on each call: a
    /// shielded actor is folded).
    fn policy(&self) -> Result<Network, RlError>;

    /// The policy's outputs (logits or Q-values per action, or the action's dimensions),
    /// without building it.
    fn outputs(&self) -> usize;

    /// Writes everything its next row depends on into a checkpoint.
    fn save(&self, ck: &mut Checkpoint);

    /// Continues from a checkpoint [`Learner::save`] wrote.
    fn restore(&mut self, ck: &Checkpoint) -> Result<(), RlError>;
}

/// `net`, or an error unless every parameter is finite (a diverged run must not be saved).
pub(crate) fn finite(net: Network) -> Result<Network, RlError> {
    let bad = net.layers().iter().any(|l| l.weight.iter().chain(&l.bias).any(|v| !v.is_finite()));
    if bad {
        Err(RlError::Diverged("the policy's parameters are not finite".into()))
    } else {
        Ok(net)
    }
}
