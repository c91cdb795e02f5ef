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
mod folded_shield;
mod gae;
mod lagrange;
mod learner;
mod lock;
mod logger;
mod loss;
mod metrics;
mod normalize;
mod penalty;
mod policy;
mod ppo;
mod progress;
mod property_loss;
mod registry;
mod run;
mod run_dir;
mod shield;
pub mod tensorboard;

pub use config::{
    Algorithm, Config, DqnConfig, EvalConfig, HiddenActivation, LagrangeConfig, LagrangeMethod,
    NetworkConfig, PenaltyConfig, PenaltyKind, PpoConfig, Precondition, PropertyLossConfig,
    PropertyLossMode, MAX_STEP_SAMPLES,
};
pub use eval::{
    evaluate, evaluate_with_shield, EvalReport, MeanStd, PropertyCount, PropertyTime, ShieldReport,
};
pub use folded_shield::{fold_shield, ShieldMask, DEFAULT_BAND};
pub use lock::{RunLock, LOCK_FILE};
pub use logger::RunLog;
pub use metrics::Metric;
pub use penalty::{Penalty, Violations};
pub use policy::{argmax, NetworkPolicy};
pub use ppo::SHIELDED_LOGIT;
pub use progress::{ProgressLog, STEPS};
pub use property_loss::{PropertyLoss, PropertyLossStats};
pub use registry::{algorithm_name, registered, Registered, ALGORITHMS};
pub use run::{resume, resume_env, snapshot_steps, train, train_env, Progress, Summary};
pub use run_dir::{holds_run, SNAPSHOTS};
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
    Config {
        /// The configuration file (or `config` for one built in code).
        origin: String,
        /// Which key is wrong and what was expected.
        message: String,
    },
    /// Reading or writing a file of a run failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What the operating system reported.
        source: std::io::Error,
    },
    /// A file of a run directory that is not what vigil wrote.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A line of a run's file that is not what vigil wrote.
    #[error("{}:{line}: {message}", path.display())]
    FormatAt {
        /// The file.
        path: std::path::PathBuf,
        /// The line (1 is the first).
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A checkpoint that does not fit the run's configuration.
    #[error("cannot resume: {0}")]
    Resume(String),
    /// The observer asked the run to stop; it continues with `--resume` from its last checkpoint.
    #[error("{}: stopped after {env_steps} environment steps; continue it with --resume", dir.display())]
    Interrupted {
        /// The run directory.
        dir: std::path::PathBuf,
        /// Environment steps done when it stopped.
        env_steps: u64,
    },
    /// Another process is writing the run directory (it holds the run's [`RunLock`]).
    #[error("{}: another vigil process{} is writing this run; wait for it to end or stop it", dir.display(), pid.map(|p| format!(" (PID {p})")).unwrap_or_default())]
    Busy {
        /// The run directory.
        dir: std::path::PathBuf,
        /// The process holding the lock, when it has written its PID.
        pid: Option<u32>,
    },
    /// Training produced a non-finite value; the last good checkpoint is kept.
    #[error("{0}")]
    Diverged(String),
    /// What cannot be folded into a shield: a band, a network or properties it does not
    /// apply to, or a folded network too large to hold.
    #[error("{0}")]
    Fold(String),
    /// A network or model file error.
    #[error(transparent)]
    Nn(#[from] vigil_nn::NnError),
    /// A property or estimator error.
    #[error(transparent)]
    Spec(#[from] vigil_spec::SpecError),
    /// A task error.
    #[error(transparent)]
    Env(#[from] vigil_env::EnvError),
}
