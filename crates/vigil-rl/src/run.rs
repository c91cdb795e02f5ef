//! A training run: a learner (the [`Learner`] of the configuration's algorithm) driving the
//! environments row by row, the row's metrics logged to `progress.csv` and TensorBoard events,
//! its directory (a [`RunDir`]: `config.toml`, checkpoints, snapshots, the final artefacts)
//! claimed or reopened, locked and written.
//!
//! Determinism: every random choice of logged row `r` (a PPO iteration, a DQN block) derives from
//! (seed, r), and the environments of a checkpoint are rebuilt by replaying their running
//! episodes, so a run killed and resumed from its last checkpoint ends bit for bit where an
//! uninterrupted one does.

use crate::checkpoint::Checkpoint;
use crate::collect::{Collector, Episode};
use crate::config::{Config, PenaltyKind, PropertyLossMode};
use crate::eval::{evaluate, EvalReport};
use crate::learner::{finite, Learner};
use crate::metrics::{Metric, Metrics};
use crate::penalty::Penalty;
use crate::run_dir::RunDir;
use crate::RlError;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;
use vigil_env::{Env, NavEnv, VecEnv};

/// What a progress display shows: once when the run starts (it holds its directory; nothing
/// done yet in this invocation), then after each logged row.
#[derive(Clone, Copy, Debug, Default)]
pub struct Progress {
    /// Environment steps done.
    pub env_steps: u64,
    /// Environment steps the run will do.
    pub total_steps: u64,
    /// Environment steps per second over the last row.
    pub fps: f64,
    /// Means over the episodes of the last row that finished any (NaN before the first).
    pub ep_return: f64,
    /// Mean episode cost.
    pub ep_cost: f64,
    /// Mean episode violation.
    pub ep_violation: f64,
}

/// The outcome of a finished run.
#[derive(Clone, Debug)]
pub struct Summary {
    /// The run directory.
    pub dir: PathBuf,
    /// Environment steps done.
    pub env_steps: u64,
    /// Wall-clock seconds of this invocation.
    pub seconds: f64,
    /// The final evaluation, when the configuration asks for one.
    pub eval: Option<EvalReport>,
}

/// Keeps the learner's streams apart from the environments' episode streams, which hash the
/// same (seed, index, counter) triples (without it, stream 0's row r was env 0's episode r).
const LEARNER_DOMAIN: u64 = 0x6C65_6172_6E65_7200; // "learner"

/// The seed of the random choices of logged row `row` (and of a second stream, `stream`).
fn row_seed(seed: u64, row: u64, stream: u64) -> u64 {
    vigil_env::episode_seed(seed ^ LEARNER_DOMAIN, stream as usize, row)
}

/// The names of a task's observation values and actions, saved with the policy.
fn names(task: &NavEnv) -> vigil_nn::Metadata {
    vigil_nn::Metadata {
        input_names: task.observation_names(),
        output_names: task.action_names(),
        description: String::new(),
    }
}

/// The environment steps at which a run of `steps` steps seeded with `seed` keeps its `count`
/// snapshots: distinct steps drawn uniformly from 1..=steps, ascending (a snapshot is written
/// after the first logged row that reaches each).
pub fn snapshot_steps(seed: u64, steps: u64, count: usize) -> Vec<u64> {
    let mut rng = crate::seeded_rng(row_seed(seed, u64::MAX, 2));
    let mut drawn = std::collections::BTreeSet::new();
    while drawn.len() < count.min(steps as usize) {
        drawn.insert(
            1 + ((rand_core::Rng::next_u64(&mut rng) as u128 * steps as u128) >> 64) as u64,
        );
    }
    drawn.into_iter().collect()
}

/// Starts a run of a navigation task in the new directory `dir`.
pub fn train(
    config: &Config,
    dir: &Path,
    observer: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Summary, RlError> {
    let task = vigil_env::make_task(&config.env, config.continuous)?;
    let names = names(&task);
    train_env(config, vec![task; config.envs], dir, names, observer)
}

/// Continues the run in `dir` from its last checkpoint.
pub fn resume(
    dir: &Path,
    observer: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Summary, RlError> {
    let make = |config: &Config| {
        let task = vigil_env::make_task(&config.env, config.continuous)?;
        let names = names(&task);
        Ok((vec![task; config.envs], names))
    };
    resume_env(dir, make, observer)
}

/// [`resume`] on any environments: `make` builds the run's environments (and the names saved
/// with the policy) from its configuration, once the directory is known to hold a run that
/// can continue. The run holds the directory's [`RunLock`](crate::RunLock) throughout: a
/// second writer gets [`RlError::Busy`].
pub fn resume_env<E: Env>(
    dir: &Path,
    make: impl FnOnce(&Config) -> Result<(Vec<E>, vigil_nn::Metadata), RlError>,
    observer: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Summary, RlError> {
    let (dir, config) = RunDir::open(dir)?;
    let (envs, names) = make(&config)?;
    run(&config, envs, Start::Continue(dir), names, observer)
}

/// Starts a run on any environments (all with the same spaces) in the new directory `dir` —
/// the entry point for tasks from elsewhere. `names` (input and output names, possibly empty)
/// are saved with the policy. The directory is claimed once the configuration is known to be
/// good (a refused run leaves no directory behind), and the run holds its
/// [`RunLock`](crate::RunLock) from then on: a second writer gets [`RlError::Busy`].
pub fn train_env<E: Env>(
    config: &Config,
    envs: Vec<E>,
    dir: &Path,
    names: vigil_nn::Metadata,
    observer: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Summary, RlError> {
    run(config, envs, Start::New(dir), names, observer)
}

/// Where a run starts: a directory to claim for a new run, or a run directory reopened.
enum Start<'a> {
    New(&'a Path),
    Continue(RunDir),
}

/// The columns of `progress.csv` of a run of `config` by `learner`.
fn columns<E: Env>(config: &Config, learner: &dyn Learner<E>) -> Vec<Metric> {
    use Metric::*;
    let mut c = vec![Epoch, TotalEnvSteps, EpRet, EpCost, EpLen, EpSuccess, EpViolation];
    if config.penalty.kind == PenaltyKind::Violation {
        c.push(EpPenaltyViolation);
    }
    c.extend([EpActiveSteps, PropertiesActive, OnlineProperties]);
    c.extend(learner.columns(config));
    if let Some(loss) = &config.property_loss {
        c.extend([LossProperty, LossPropertyBound, PropertyBeta]);
        if loss.mode == PropertyLossMode::Certified {
            c.push(PropertyBoxesProven);
        }
    }
    c.extend([Fps, TotalSeconds]);
    c
}

fn run<E: Env>(
    config: &Config,
    envs: Vec<E>,
    start: Start<'_>,
    names: vigil_nn::Metadata,
    observer: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Summary, RlError> {
    let started = Instant::now();
    config
        .check_budget()
        .map_err(|message| RlError::Config { origin: config.env.clone(), message })?;
    let envs = VecEnv::new(envs, config.seed)?;
    let first = &envs.envs()[0];
    let (obs_space, act_space) = (first.observation_space().clone(), first.action_space().clone());
    let hard_coded = first.properties().to_vec();
    let mut learner = crate::registry::learner(config, &obs_space, &act_space, &hard_coded)?;
    let outputs = learner.outputs();
    let penalty = Penalty::new(&config.penalty, hard_coded, obs_space.dim(), outputs, config.seed)?;
    let mut collector = Collector::new(envs, penalty);
    let columns = columns(config, learner.as_ref());

    // A new run claims its directory; a continued one restores its state and cuts its logs
    // back to its checkpoint.
    let mut dir = match start {
        Start::New(path) => RunDir::create(path, config)?,
        Start::Continue(dir) => dir,
    };
    let checkpoint = dir.begin(config)?;
    let mut row = 0;
    if let Some(ck) = &checkpoint {
        row = ck.u64("run.row")?;
        learner.restore(ck)?;
        collector.restore(ck)?;
        let text = ck.str("online_properties")?;
        let online = if text.trim().is_empty() {
            Vec::new()
        } else {
            vigil_spec::toml_format::parse(text, &dir.checkpoint_path())?
        };
        collector.penalty.restore_online(online, ck.u64("online_created")?)?;
    }
    let names_of_columns: Vec<&str> = columns.iter().map(|c| c.name()).collect();
    let mut log = dir.log(&names_of_columns, checkpoint.as_deref())?;
    let elapsed_before = match &checkpoint {
        Some(ck) => ck.f64("run.seconds")?,
        None => 0.0,
    };

    // Episode metrics are means over the most recent episodes (a rolling window, as SB3's
    // `ep_info_buffer`, but of 20 episodes, not its 100),
    // so that every row has a value once a first episode has finished.
    let window = config.envs.max(EPISODE_WINDOW);
    let mut recent: std::collections::VecDeque<Episode> = match &checkpoint {
        Some(ck) => restore_recent(ck)?,
        None => Default::default(),
    };
    let mut progress = Progress { total_steps: config.steps, ..Progress::default() };
    let snapshots = snapshot_steps(config.seed, config.steps, config.snapshots);
    // Once before the first row: the run has its directory and its lock, and is starting.
    progress.env_steps = collector.env_steps;
    if observer(&progress).is_break() {
        dir.keep();
        let env_steps = collector.env_steps;
        return Err(RlError::Interrupted { dir: dir.path().to_path_buf(), env_steps });
    }
    while collector.env_steps < config.steps {
        let row_started = Instant::now();
        let steps_before = collector.env_steps;
        collector.penalty.reseed(row_seed(config.seed, row, 1))?;
        let seed = row_seed(config.seed, row, 0);
        let mut metrics = Metrics::default();
        let episodes = learner.iterate(&mut collector, seed, &mut metrics)?;
        let fps = (collector.env_steps - steps_before) as f64 / row_started.elapsed().as_secs_f64();
        for e in episodes {
            if recent.len() == window {
                recent.pop_front();
            }
            recent.push_back(e);
        }
        let means = mean_episode(recent.make_contiguous());
        metrics.set(Metric::Epoch, row as f64);
        metrics.set(Metric::TotalEnvSteps, collector.env_steps as f64);
        metrics.set(Metric::EpRet, means.ret);
        metrics.set(Metric::EpCost, means.cost);
        metrics.set(Metric::EpLen, means.length);
        metrics.set(Metric::EpSuccess, means.goals);
        metrics.set(Metric::EpViolation, means.violation);
        metrics.set(Metric::EpPenaltyViolation, means.penalty_violation);
        metrics.set(Metric::EpActiveSteps, means.active_steps);
        metrics.set(Metric::PropertiesActive, collector.take_active_mean());
        metrics.set(Metric::OnlineProperties, collector.penalty.online_count() as f64);
        metrics.set(Metric::Fps, fps);
        metrics.set(Metric::TotalSeconds, elapsed_before + started.elapsed().as_secs_f64());
        log.write(collector.env_steps, &metrics.values(&columns))?;
        // A snapshot after the row that reaches a drawn step (a resumed run rewrites the same).
        if snapshots.iter().any(|&s| steps_before < s && s <= collector.env_steps) {
            let mut snapshot = finite(learner.policy()?)?;
            snapshot.metadata = names.clone();
            dir.save_snapshot(&snapshot, collector.env_steps)?;
        }
        row += 1;
        progress.env_steps = collector.env_steps;
        progress.fps = fps;
        progress.ep_return = means.ret;
        progress.ep_cost = means.cost;
        progress.ep_violation = means.violation;
        let stop = observer(&progress).is_break();
        if row % config.checkpoint_every == 0 && collector.env_steps < config.steps {
            let seconds = elapsed_before + started.elapsed().as_secs_f64();
            let ck = checkpoint_of(row, seconds, learner.as_ref(), &collector, &recent)?;
            dir.save_checkpoint(ck, config, &log)?;
        }
        if stop {
            dir.keep(); // interrupted, not failed: --resume starts it over or continues it
            let env_steps = collector.env_steps;
            return Err(RlError::Interrupted { dir: dir.path().to_path_buf(), env_steps });
        }
    }

    let mut policy = finite(learner.policy()?)?;
    policy.metadata = names;
    policy.metadata.description = format!(
        "{} on {} (seed {}, {} environment steps), trained by vigil {}",
        config.name(),
        config.env,
        config.seed,
        collector.env_steps,
        env!("CARGO_PKG_VERSION")
    );
    let env_steps = collector.env_steps;
    let path = dir.path().to_path_buf();
    let eval = dir.finish(&policy, collector.penalty.online(), || {
        if config.eval.episodes == 0 {
            return Ok(None);
        }
        let mut env = collector.envs.into_envs().swap_remove(0);
        let (episodes, seed, samples) =
            (config.eval.episodes, config.eval.seed, config.penalty.samples);
        Ok(Some(evaluate(&mut env, &policy, episodes, seed, samples)?))
    })?;
    Ok(Summary {
        dir: path,
        env_steps,
        seconds: elapsed_before + started.elapsed().as_secs_f64(),
        eval,
    })
}

/// The state of a run after `row` logged rows and `seconds` of training: the learner's, the
/// environments', the online properties and the recent episodes.
fn checkpoint_of<E: Env>(
    row: u64,
    seconds: f64,
    learner: &dyn Learner<E>,
    collector: &Collector<E>,
    recent: &std::collections::VecDeque<Episode>,
) -> Result<Checkpoint, RlError> {
    finite(learner.policy()?)?;
    let mut ck = Checkpoint::default();
    let recent: Vec<Episode> = recent.iter().copied().collect();
    ck.set("run.recent", serde_json::to_value(recent).expect("episodes serialise"));
    ck.set("run.row", row);
    ck.set("run.seconds", seconds);
    learner.save(&mut ck);
    collector.save(&mut ck);
    ck.set("online_properties", vigil_spec::toml_format::to_string(collector.penalty.online()));
    ck.set("online_created", collector.penalty.created());
    Ok(ck)
}

/// Episodes in the window of the logged episode metrics (at least one per environment).
const EPISODE_WINDOW: usize = 20;

fn restore_recent(ck: &Checkpoint) -> Result<std::collections::VecDeque<Episode>, RlError> {
    let value = ck.meta.get("run.recent").cloned().unwrap_or_default();
    serde_json::from_value(value).map_err(|e| RlError::Resume(format!("run.recent: {e}")))
}

/// Means of the episodes' statistics (NaN when there are none).
fn mean_episode(episodes: &[Episode]) -> Episode {
    let n = episodes.len() as f64;
    let mean = |f: fn(&Episode) -> f64| {
        if episodes.is_empty() {
            f64::NAN
        } else {
            episodes.iter().map(f).sum::<f64>() / n
        }
    };
    Episode {
        ret: mean(|e| e.ret),
        cost: mean(|e| e.cost),
        violation: mean(|e| e.violation),
        penalty_violation: mean(|e| e.penalty_violation),
        goals: mean(|e| e.goals),
        length: mean(|e| e.length),
        active_steps: mean(|e| e.active_steps),
    }
}
