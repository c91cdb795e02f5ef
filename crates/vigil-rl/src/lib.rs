//! # vigil-rl
//!
//! Learners for vigil: PPO (categorical and diagonal Gaussian), Lagrangian PPO and Dueling
//! Double DQN, each with a reward penalty Z ∈ {none, cost, violation} (the paper's Equation 4),
//! online properties, and run directories (`progress.csv`, TensorBoard events, atomic
//! checkpoints, `final.safetensors` / `final.onnx`).

mod checkpoint;
mod collect;
mod config;
mod dqn;
mod eval;
mod gae;
mod lagrange;
mod logger;
mod loss;
mod normalize;
mod penalty;
mod policy;
mod ppo;
mod run;
mod shield;
pub mod tensorboard;

pub use config::{
    Algorithm, Config, DqnConfig, EvalConfig, HiddenActivation, LagrangeConfig, LagrangeMethod,
    NetworkConfig, PenaltyConfig, PenaltyKind, PpoConfig,
};
pub use eval::{
    evaluate, evaluate_with_shield, EvalReport, MeanStd, PropertyCount, PropertyTime,
    ShieldReport,
};
pub use logger::RunLog;
pub use penalty::Penalty;
pub use policy::{argmax, NetworkPolicy};
pub use run::{make_task, resume, train, train_env, Progress, Start, Summary};
pub use shield::{Decision, Shield, ShieldStats};

/// A generator for one segment of a run (seeds come from [`vigil_env::episode_seed`]-style
/// mixing in the callers, so neighbouring segments get unrelated streams).
pub(crate) fn seeded_rng(seed: u64) -> rand_xoshiro::Xoshiro256PlusPlus {
    use rand_core::SeedableRng;
    rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed)
}

/// Everything that can go wrong configuring, running or resuming a learner.
#[derive(Debug, thiserror::Error)]
pub enum RlError {
    /// A configuration value that is missing, of the wrong type or out of range.
    #[error("{origin}: {message}")]
    Config { origin: String, message: String },
    #[error("{}: {source}", path.display())]
    Io { path: std::path::PathBuf, source: std::io::Error },
    /// A file of a run directory that is not what vigil wrote.
    #[error("{}: {message}", path.display())]
    Format { path: std::path::PathBuf, message: String },
    /// A checkpoint that does not fit the run's configuration.
    #[error("cannot resume: {0}")]
    Resume(String),
    /// The observer asked the run to stop; it continues with `--resume` from its last checkpoint.
    #[error("{}: stopped after {env_steps} environment steps; continue it with --resume", dir.display())]
    Interrupted { dir: std::path::PathBuf, env_steps: u64 },
    /// Training produced a non-finite value; the last good checkpoint is kept.
    #[error("{0}")]
    Diverged(String),
    #[error(transparent)]
    Nn(#[from] vigil_nn::NnError),
    #[error(transparent)]
    Spec(#[from] vigil_spec::SpecError),
    #[error(transparent)]
    Env(#[from] vigil_env::EnvError),
}
