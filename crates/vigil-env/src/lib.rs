//! # vigil-env
//!
//! Environments for vigil: the [`Env`] trait (Gymnasium-like `reset(seed)` / `step(action)`
//! with terminated/truncated split and a safety cost), observation and action [`Space`]s, the
//! vectorised wrapper [`VecEnv`], and the TurtleBot3 mapless-navigation family of
//! `NAVIGATION.md` ([`NavEnv`]): a 2-D simulator with exact unicycle kinematics, analytic
//! lidar ray casting against walls, boxes and (moving) cylinders, terminal and non-terminal
//! obstacles.
//!
//! Each task is a TOML file ([`TaskConfig`]); the five built-in ones ship inside the crate
//! and every parameter the specification leaves open is a named field there. Each task also
//! exposes the paper's hard-coded properties (`p_forward`, `p_left`, `p_right`) over its own
//! observation layout ([`Env::properties`]) and builds online properties
//! ([`properties::online`]), so the learner and the verifier use exactly the task's boxes.
//!
//! ```
//! use vigil_env::{Action, Env};
//! let mut env = vigil_env::make("fixed-obs-nt").unwrap();
//! let obs = env.reset(7);
//! assert_eq!(obs.len(), 13);
//! let step = env.step(Action::Discrete(4)).unwrap(); // forward
//! assert!(step.reward.is_finite());
//! // An action outside the action space is an error, not a panic or a silent default.
//! assert!(env.step(Action::Discrete(6)).is_err());
//! assert!(env.step(Action::Continuous(&[f32::NAN, 0.0])).is_err());
//! ```
//!
//! Evaluations over several episodes reset episode `k` of seed `S` with
//! [`evaluation_seed`]`(S, k)`, so that different seeds never share episodes and any one
//! episode can be drawn again alone.
//!
//! [`render`] draws a task's current state as an RGB buffer (Gymnasium's `rgb_array`) and
//! whole episodes as SVG; the `encode` feature adds PNG and animated GIF encoders.

mod env;
mod nav;
mod policy;
pub mod properties;
pub mod render;
mod space;
mod vec_env;

pub use env::{Action, Env, Info, Pose, Step};
pub use nav::{
    builtin_names, cell_sides, ActionConfig, ActionKind, ActionMap, ArenaConfig, BoxConfig,
    CylinderConfig, DynamicConfig, EpisodeConfig, LaserScan, LidarConfig, NavEnv,
    ObservationConfig, ObservationEncoder, Obstacles, OnlineConfig, PropertyConfig, RewardConfig,
    RobotConfig, RobotLimits, RobotProfile, Scene, Speed, TaskConfig, BUILTIN, FREE_CELL,
    MAX_ACTIONS, MAX_ANGULAR_SPEED, MAX_ARENA_SIDE, MAX_DISTANCE, MAX_DT, MAX_FREE_CELLS,
    MAX_LIDAR_RAYS, MAX_LINEAR_SPEED, MAX_OBSTACLES, MAX_PROPERTIES, MAX_REWARD,
};
pub use policy::{GreedyPolicy, Policy, RandomPolicy};
pub use space::Space;
pub use vec_env::{episode_seed, evaluation_seed, Actions, Autoreset, VecEnv, VecStep};

use std::path::PathBuf;

/// Everything that can go wrong building a task or acting in it.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// A task name that is neither built in nor a path to a `.toml` file.
    #[error("unknown task `{name}`; built-in tasks are: {}", valid.join(", "))]
    UnknownTask {
        /// The name asked for.
        name: String,
        /// The built-in task names.
        valid: Vec<String>,
    },
    /// A task file that is not valid TOML or does not match the task schema, printed as one
    /// line `origin:line:column: `key`: message`: `line` and `column` are 1-based (0 when the
    /// parser gives no position), `key` is the dotted path at that position
    /// (`arena.boxes[0].size`; empty when none applies), `message` says what was expected.
    #[error("{origin}{}: {}{message}", at(*line, *column), key_prefix(key))]
    Parse {
        /// The file path, or `task <name>` for a built-in task.
        origin: String,
        /// 1-based line (0: unknown).
        line: usize,
        /// 1-based column (0: unknown).
        column: usize,
        /// Dotted key at the position (empty: none).
        key: String,
        /// What was expected.
        message: String,
    },
    /// A task value that parses but makes no sense (negative size, obstacle outside the arena,
    /// a size limit exceeded…), printed as `origin:line:column: `field` message`; `line` and
    /// `column` locate the field in the file (0 when the file does not write it).
    #[error("{origin}{}: `{field}` {message}", at(*line, *column))]
    Config {
        /// The file path, or `task <name>` for a built-in task.
        origin: String,
        /// 1-based line of the field (0: not written in the file).
        line: usize,
        /// 1-based column of the field (0: not written in the file).
        column: usize,
        /// Dotted name of the field.
        field: String,
        /// What is wrong with its value.
        message: String,
    },
    /// A task file that cannot be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system reported.
        source: std::io::Error,
    },
    /// Actions or spaces that do not fit together (wrong batch size, spaces that differ).
    #[error("{0}")]
    Mismatch(String),
    /// An action outside the action space: the wrong kind, a discrete index out of range, a
    /// continuous vector of the wrong length or with a non-finite value.
    #[error("invalid action: {0}")]
    InvalidAction(String),
    /// A task property that does not make a valid property (from vigil-spec).
    #[error(transparent)]
    Spec(#[from] vigil_spec::SpecError),
    /// An environment from outside vigil (a Gymnasium environment driven from Python) failed;
    /// the message is its own.
    #[error("{0}")]
    External(String),
}

/// `:line:column`, or nothing when the position is unknown (0).
fn at(line: usize, column: usize) -> String {
    if line == 0 {
        String::new()
    } else {
        format!(":{line}:{column}")
    }
}

/// `` `key`: ``, or nothing when no key applies.
fn key_prefix(key: &str) -> String {
    if key.is_empty() {
        String::new()
    } else {
        format!("`{key}`: ")
    }
}

/// Builds a task by built-in name (`fixed-obs-nt`, …) or from a path to a task `.toml` file:
/// [`make_task`] with the task's own actions.
pub fn make(name_or_path: &str) -> Result<NavEnv, EnvError> {
    make_task(name_or_path, false)
}

/// Builds a task by built-in name or from a path to a task `.toml` file, as its
/// continuous-action variant ((v, ω) in [−1, 1]²) when `continuous`: the one constructor of
/// every task vigil trains, evaluates, draws or serves (`vigil train`'s `continuous`, `vigil
/// rollout --continuous`, Python's `Task(task, continuous)`).
///
/// ```
/// let task = vigil_env::make_task("fixed-obs-nt", true).unwrap();
/// assert!(!vigil_env::Env::action_space(&task).is_discrete());
/// ```
pub fn make_task(name_or_path: &str, continuous: bool) -> Result<NavEnv, EnvError> {
    let mut config = TaskConfig::load(name_or_path)?;
    if continuous {
        config.actions.kind = ActionKind::Continuous;
    }
    NavEnv::new(config)
}
