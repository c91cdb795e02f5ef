//! # vigil-rl
//!
//! Learners for vigil: PPO (categorical and diagonal Gaussian), Lagrangian PPO and Dueling
//! Double DQN, each with a reward penalty Z ∈ {none, cost, violation} (the paper's Equation 4),
//! online properties, and run directories (`progress.csv`, TensorBoard events, atomic
//! checkpoints, `final.safetensors` / `final.onnx`).

pub mod logger;
pub mod tensorboard;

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
