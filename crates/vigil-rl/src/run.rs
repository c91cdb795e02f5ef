//! A training run and its directory: `config.toml` (resolved), `progress.csv`, TensorBoard
//! events, `checkpoints/last.safetensors` (atomic), and at the end `final.safetensors`,
//! `final.onnx`, `online-properties.toml` and `eval.json`.
//!
//! Determinism: every random choice of logged row `r` (a PPO iteration, a DQN block) derives from
//! (seed, r), and the environments of a checkpoint are rebuilt by replaying their running
//! episodes, so a run killed and resumed from its last checkpoint ends bit for bit where an
//! uninterrupted one does.

use crate::checkpoint::Checkpoint;
use crate::collect::{Collector, Episode, Segment};
use crate::config::{Algorithm, Config, PenaltyKind, PropertyLossMode};
use crate::dqn::Dqn;
use crate::eval::{evaluate, EvalReport};
use crate::lock::RunLock;
use crate::logger::RunLog;
use crate::penalty::Penalty;
use crate::ppo::Ppo;
use crate::property_loss::PropertyLoss;
use crate::{RlError, ShieldMask, DEFAULT_BAND};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;
use vigil_env::{Env, NavEnv, VecEnv};
use vigil_nn::Network;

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

enum Learner {
    Ppo(Box<Ppo>),
    Dqn(Box<Dqn>),
}

impl Learner {
    /// Trains the policy on `loss` beside the learner's own.
    fn attach(&mut self, loss: PropertyLoss) {
        match self {
            Learner::Ppo(p) => p.property_loss = Some(loss),
            Learner::Dqn(d) => d.property_loss = Some(loss),
        }
    }

    fn policy(&self) -> Result<Network, RlError> {
        match self {
            // A diverged actor is reported as such, before folding a shield into it.
            Learner::Ppo(p) => finite(p.actor.clone()).and_then(|_| p.policy_network()),
            Learner::Dqn(d) => Ok(d.policy_network()),
        }
    }

    fn columns(&self, config: &Config) -> Vec<&'static str> {
        let mut c = vec![
            "Train/Epoch",
            "TotalEnvSteps",
            "Metrics/EpRet",
            "Metrics/EpCost",
            "Metrics/EpLen",
            "Metrics/EpSuccess",
            "Metrics/EpViolation",
        ];
        if config.penalty.kind == PenaltyKind::Violation {
            c.push("Metrics/EpPenaltyViolation");
        }
        c.extend(["Metrics/EpActiveSteps", "Metrics/PropertiesActive", "Metrics/OnlineProperties"]);
        match self {
            Learner::Ppo(_) => {
                if config.algorithm == Algorithm::Lppo {
                    c.extend(["Metrics/LagrangeMultiplier", "Loss/Loss_cost_critic"]);
                }
                c.extend([
                    "Train/KL",
                    "Train/Entropy",
                    "Loss/Loss_pi",
                    "Loss/Loss_reward_critic",
                    "Train/ClipFraction",
                    "Train/StopIter",
                    "Train/LR",
                ]);
                if config.continuous {
                    c.push("Train/PolicyStd");
                }
            }
            Learner::Dqn(_) => c.extend(["Train/Epsilon", "Loss/Loss_q", "Train/QMean"]),
        }
        if let Some(loss) = &config.property_loss {
            c.extend(["Loss/Loss_property", "Loss/Loss_property_bound", "Train/PropertyBeta"]);
            if loss.mode == PropertyLossMode::Certified {
                c.push("Metrics/PropertyBoxesProven");
            }
        }
        c.extend(["Time/FPS", "Time/Total"]);
        c
    }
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

const CHECKPOINT: &str = "checkpoints/last.safetensors";
/// The directory of a run's policy snapshots (`step-<N>.safetensors`).
pub const SNAPSHOTS: &str = "snapshots";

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

/// How a run starts.
pub enum Start {
    /// A new run in a directory that holds none.
    New,
    /// A run killed before its first checkpoint, started over in its own directory.
    Over,
    /// A run continued from its last checkpoint.
    Resume(Box<Checkpoint>),
}

/// Starts a run of a navigation task in the new directory `dir`.
pub fn train(
    config: &Config,
    dir: &Path,
    observer: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Summary, RlError> {
    let task = vigil_env::make_task(&config.env, config.continuous)?;
    let names = names(&task);
    train_env(config, vec![task; config.envs], dir, Start::New, names, observer)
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
/// can continue.
pub fn resume_env<E: Env>(
    dir: &Path,
    make: impl FnOnce(&Config) -> Result<(Vec<E>, vigil_nn::Metadata), RlError>,
    observer: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Summary, RlError> {
    let config_path = dir.join("config.toml");
    if !config_path.is_file() {
        return Err(RlError::Format {
            path: dir.to_path_buf(),
            message: "not a vigil run directory (no config.toml)".into(),
        });
    }
    let _lock = RunLock::acquire(dir)?;
    let config = Config::load(&config_path)?;
    if dir.join("final.safetensors").exists() {
        return Err(RlError::Format {
            path: dir.to_path_buf(),
            message: "this run is already complete (final.safetensors exists)".into(),
        });
    }
    let ck_path = dir.join(CHECKPOINT);
    let start = if ck_path.exists() {
        Start::Resume(Box::new(Checkpoint::load(&ck_path)?))
    } else {
        Start::Over
    };
    let (envs, names) = make(&config)?;
    run(&config, envs, dir, start, names, observer)
}

/// Trains on any environments (all with the same spaces) — the entry point for tasks from
/// elsewhere. `names` (input and output names, possibly empty) are saved with the policy. The
/// run holds the directory's [`RunLock`] throughout: a second writer gets [`RlError::Busy`].
pub fn train_env<E: Env>(
    config: &Config,
    envs: Vec<E>,
    dir: &Path,
    start: Start,
    names: vigil_nn::Metadata,
    observer: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Summary, RlError> {
    // A new run takes the lock when it claims the directory, after its configuration is known
    // to be good (so a refused run leaves no directory behind).
    let _lock = match start {
        Start::New => None,
        Start::Over | Start::Resume(_) => Some(RunLock::acquire(dir)?),
    };
    run(config, envs, dir, start, names, observer)
}

/// [`train_env`] once the caller holds the directory's [`RunLock`] (a new run takes it here).
fn run<E: Env>(
    config: &Config,
    envs: Vec<E>,
    dir: &Path,
    start: Start,
    names: vigil_nn::Metadata,
    observer: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Summary, RlError> {
    let started = Instant::now();
    let io = |path: PathBuf| move |source| RlError::Io { path, source };
    config
        .check_budget()
        .map_err(|message| RlError::Config { origin: config.env.clone(), message })?;
    let envs = VecEnv::new(envs, config.seed)?;
    let first = &envs.envs()[0];
    let (obs_space, act_space) = (first.observation_space().clone(), first.action_space().clone());
    let hard_coded = first.properties().to_vec();
    let mut learner = match config.algorithm {
        Algorithm::Ppo | Algorithm::Lppo => {
            Learner::Ppo(Box::new(Ppo::new(config, &obs_space, &act_space, config.seed)?))
        }
        Algorithm::DuelDdqn => {
            Learner::Dqn(Box::new(Dqn::new(config, &obs_space, &act_space, config.seed)?))
        }
    };
    if let Learner::Ppo(p) = &mut learner {
        if config.ppo.as_ref().is_some_and(|c| c.shielded) {
            let domain = obs_space.bounds();
            let outputs = p.actor.outputs();
            let shield =
                ShieldMask::new(&hard_coded, obs_space.dim(), outputs, domain, DEFAULT_BAND)
                    .map_err(|e| RlError::Config {
                        origin: config.env.clone(),
                        message: format!("`ppo.shielded`: {e}"),
                    })?;
            p.shield = Some(shield);
        }
    }
    let outputs = learner.policy()?.outputs();
    if let Some(loss) = &config.property_loss {
        // DQN trains the dueling network [V, A]; the properties speak of its Q-values.
        let (trained_outputs, head) = match learner {
            Learner::Ppo(_) => (outputs, None),
            Learner::Dqn(_) => (outputs + 1, Some(crate::dqn::dueling_head(outputs))),
        };
        let d = obs_space.dim();
        learner.attach(PropertyLoss::new(loss, &hard_coded, d, trained_outputs, head)?);
    }
    let penalty = Penalty::new(&config.penalty, hard_coded, obs_space.dim(), outputs, config.seed)?;
    let mut collector = Collector::new(envs, penalty);
    let columns = learner.columns(config);

    // A new run claims its directory; a resumed one restores its state and truncates its logs.
    if !matches!(start, Start::New) {
        remove_stale_temporaries(dir)?;
    }
    let mut _new_run_lock = None;
    // Dropped before the lock: a new run that fails before its first checkpoint removes what
    // it wrote, so the same command can run again once the cause is fixed.
    let mut new_run = None;
    let (mut log, mut row) = match &start {
        Start::New | Start::Over => {
            if matches!(start, Start::New) {
                claim(dir)?;
                _new_run_lock = Some(RunLock::acquire(dir)?);
                claim(dir)?; // again under the lock: another run may have claimed it meanwhile
                new_run = Some(NewRun { dir, done: false });
                vigil_nn::write_atomic(&dir.join("config.toml"), config.to_toml().as_bytes())?;
            } else {
                for entry in std::fs::read_dir(dir).map_err(io(dir.to_path_buf()))? {
                    let path = entry.map_err(io(dir.to_path_buf()))?.path();
                    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
                    if name == "progress.csv" || name.contains("tfevents") {
                        std::fs::remove_file(&path).map_err(io(path.clone()))?;
                    }
                }
            }
            std::fs::create_dir_all(dir.join("checkpoints"))
                .map_err(io(dir.join("checkpoints")))?;
            (RunLog::create(dir, &columns)?, 0u64)
        }
        Start::Resume(ck) => {
            if ck.str("run.config")? != config_hash(config) {
                return Err(RlError::Format {
                    path: dir.join("config.toml"),
                    message: "was edited after the last checkpoint: it no longer describes this \
                              run; restore it, or start a new run with the new configuration"
                        .into(),
                });
            }
            let row = ck.u64("run.row")?;
            match &mut learner {
                Learner::Ppo(p) => p.restore(ck)?,
                Learner::Dqn(d) => d.restore(ck)?,
            }
            collector.restore(ck)?;
            let text = ck.str("online_properties")?;
            let online = if text.trim().is_empty() {
                Vec::new()
            } else {
                vigil_spec::toml_format::parse(text, &dir.join(CHECKPOINT))?
            };
            collector.penalty.restore_online(online, ck.u64("online_created")?)?;
            let (csv, events) = (ck.u64("log.csv_bytes")?, ck.u64("log.event_bytes")?);
            (RunLog::resume(dir, &columns, csv, events)?, row)
        }
    };
    let elapsed_before = match &start {
        Start::Resume(ck) => ck.f64("run.seconds")?,
        _ => 0.0,
    };

    // Episode metrics are means over the most recent episodes (a rolling window, as SB3's
    // `ep_info_buffer`, but of 20 episodes, not its 100),
    // so that every row has a value once a first episode has finished.
    let window = config.envs.max(EPISODE_WINDOW);
    let mut recent: std::collections::VecDeque<Episode> = match &start {
        Start::Resume(ck) => restore_recent(ck)?,
        _ => Default::default(),
    };
    let mut progress = Progress { total_steps: config.steps, ..Progress::default() };
    let snapshots = snapshot_steps(config.seed, config.steps, config.snapshots);
    // Once before the first row: the run has its directory and its lock, and is starting.
    progress.env_steps = collector.env_steps;
    if observer(&progress).is_break() {
        if let Some(n) = &mut new_run {
            n.done = true;
        }
        return Err(RlError::Interrupted {
            dir: dir.to_path_buf(),
            env_steps: collector.env_steps,
        });
    }
    while collector.env_steps < config.steps {
        let row_started = Instant::now();
        let steps_before = collector.env_steps;
        collector.penalty.reseed(row_seed(config.seed, row, 1))?;
        let seed = row_seed(config.seed, row, 0);
        let Segment { episodes, stats } = match &mut learner {
            Learner::Ppo(p) => p.iterate(&mut collector, seed)?,
            Learner::Dqn(d) => d.block(&mut collector, seed)?,
        };
        let fps = (collector.env_steps - steps_before) as f64 / row_started.elapsed().as_secs_f64();
        for e in episodes {
            if recent.len() == window {
                recent.pop_front();
            }
            recent.push_back(e);
        }
        let means = mean_episode(recent.make_contiguous());
        let mut values = Vec::with_capacity(columns.len());
        for column in &columns {
            values.push(match *column {
                "Train/Epoch" => row as f64,
                "TotalEnvSteps" => collector.env_steps as f64,
                "Metrics/EpRet" => means.ret,
                "Metrics/EpCost" => means.cost,
                "Metrics/EpLen" => means.length,
                "Metrics/EpSuccess" => means.goals,
                "Metrics/EpViolation" => means.violation,
                "Metrics/EpPenaltyViolation" => means.penalty_violation,
                "Metrics/EpActiveSteps" => means.active_steps,
                "Metrics/PropertiesActive" => collector.take_active_mean(),
                "Metrics/OnlineProperties" => collector.penalty.online_count() as f64,
                "Time/FPS" => fps,
                "Time/Total" => elapsed_before + started.elapsed().as_secs_f64(),
                name => stats.iter().find(|(k, _)| *k == name).map_or(f64::NAN, |(_, v)| *v),
            });
        }
        log.write(collector.env_steps, &values)?;
        // A snapshot after the row that reaches a drawn step (a resumed run rewrites the same).
        if snapshots.iter().any(|&s| steps_before < s && s <= collector.env_steps) {
            let mut snapshot = finite(learner.policy()?)?;
            snapshot.metadata = names.clone();
            let name = format!("{SNAPSHOTS}/step-{}.safetensors", collector.env_steps);
            std::fs::create_dir_all(dir.join(SNAPSHOTS)).map_err(io(dir.join(SNAPSHOTS)))?;
            vigil_nn::save(&snapshot, &dir.join(name))?;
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
            let run = RunPosition { config, row, seconds };
            save_checkpoint(dir, &run, &learner, &collector, &log, &recent)?;
        }
        if stop {
            if let Some(n) = &mut new_run {
                n.done = true; // interrupted, not failed: --resume starts it over
            }
            return Err(RlError::Interrupted {
                dir: dir.to_path_buf(),
                env_steps: collector.env_steps,
            });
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
    let online = vigil_spec::toml_format::to_string(collector.penalty.online());
    vigil_nn::write_atomic(&dir.join("online-properties.toml"), online.as_bytes())?;
    let env_steps = collector.env_steps;
    let eval = if config.eval.episodes > 0 {
        let mut env = collector.envs.into_envs().swap_remove(0);
        let report = evaluate(
            &mut env,
            &policy,
            config.eval.episodes,
            config.eval.seed,
            config.penalty.samples,
        )?;
        let json = serde_json::to_string_pretty(&report).expect("a report serialises");
        vigil_nn::write_atomic(&dir.join("eval.json"), json.as_bytes())?;
        Some(report)
    } else {
        None
    };
    vigil_nn::save(&policy, &dir.join("final.onnx"))?;
    // Written last: its presence marks the run as complete.
    vigil_nn::save(&policy, &dir.join("final.safetensors"))?;
    if let Some(n) = &mut new_run {
        n.done = true;
    }
    Ok(Summary {
        dir: dir.to_path_buf(),
        env_steps,
        seconds: elapsed_before + started.elapsed().as_secs_f64(),
        eval,
    })
}

/// Errors unless every parameter is finite (a diverged run must not be saved as final).
fn finite(net: Network) -> Result<Network, RlError> {
    let bad = net.layers().iter().any(|l| l.weight.iter().chain(&l.bias).any(|v| !v.is_finite()));
    if bad {
        Err(RlError::Diverged("the policy's parameters are not finite".into()))
    } else {
        Ok(net)
    }
}

/// The identity of a configuration: CRC-32C of its resolved TOML (whitespace and comments in
/// config.toml do not change it; any value does).
fn config_hash(config: &Config) -> String {
    format!("{:08x}", crc32c::crc32c(config.to_toml().as_bytes()))
}

/// Where a run stands at a checkpoint: its configuration, rows logged, seconds trained.
struct RunPosition<'a> {
    config: &'a Config,
    row: u64,
    seconds: f64,
}

fn save_checkpoint<E: Env>(
    dir: &Path,
    run: &RunPosition<'_>,
    learner: &Learner,
    collector: &Collector<E>,
    log: &RunLog,
    recent: &std::collections::VecDeque<Episode>,
) -> Result<(), RlError> {
    finite(learner.policy()?)?;
    let mut ck = Checkpoint::default();
    let recent: Vec<Episode> = recent.iter().copied().collect();
    ck.set("run.recent", serde_json::to_value(recent).expect("episodes serialise"));
    ck.set("run.row", run.row);
    ck.set("run.config", config_hash(run.config));
    ck.set("run.seconds", run.seconds);
    match learner {
        Learner::Ppo(p) => p.save(&mut ck),
        Learner::Dqn(d) => d.save(&mut ck),
    }
    collector.save(&mut ck);
    ck.set("online_properties", vigil_spec::toml_format::to_string(collector.penalty.online()));
    ck.set("online_created", collector.penalty.created());
    let (csv, events) = log.sizes();
    ck.set("log.csv_bytes", csv);
    ck.set("log.event_bytes", events);
    ck.save(&dir.join(CHECKPOINT))
}

/// A new run's directory while it has no checkpoint: if the run fails (the guard is dropped
/// without `done`), the files it wrote are removed.
struct NewRun<'a> {
    dir: &'a Path,
    done: bool,
}

impl Drop for NewRun<'_> {
    fn drop(&mut self) {
        if self.done || self.dir.join(CHECKPOINT).exists() {
            return;
        }
        for name in ["config.toml", "progress.csv"] {
            let _ = std::fs::remove_file(self.dir.join(name));
        }
        for name in ["checkpoints", SNAPSHOTS] {
            let _ = std::fs::remove_dir_all(self.dir.join(name));
        }
        for entry in std::fs::read_dir(self.dir).into_iter().flatten().flatten() {
            if entry.file_name().to_string_lossy().contains("tfevents") {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
}

/// Removes what a killed writer of the run left half-written: `vigil_nn::write_atomic`'s
/// temporaries (`.<name>.tmp<pid>-<n>`) in the run directory, `checkpoints/` and `snapshots/`.
/// Called under the run's lock, so no live writer owns them.
fn remove_stale_temporaries(dir: &Path) -> Result<(), RlError> {
    for folder in [dir.to_path_buf(), dir.join("checkpoints"), dir.join(SNAPSHOTS)] {
        let Ok(entries) = std::fs::read_dir(&folder) else { continue };
        for entry in entries.flatten() {
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if name.starts_with('.') && name.contains(".tmp") && entry.path().is_file() {
                std::fs::remove_file(entry.path())
                    .map_err(|source| RlError::Io { path: entry.path(), source })?;
            }
        }
    }
    Ok(())
}

/// Episodes in the window of the logged episode metrics (at least one per environment).
const EPISODE_WINDOW: usize = 20;

fn restore_recent(ck: &Checkpoint) -> Result<std::collections::VecDeque<Episode>, RlError> {
    let value = ck.meta.get("run.recent").cloned().unwrap_or_default();
    serde_json::from_value(value).map_err(|e| RlError::Resume(format!("run.recent: {e}")))
}

/// Creates `dir` for a new run; a directory that holds a run is never overwritten. Called
/// before the lock is taken (so a refused run creates nothing) and again under it (so two new
/// runs racing for one directory cannot both start).
fn claim(dir: &Path) -> Result<(), RlError> {
    if dir.exists() && !dir.is_dir() {
        return Err(RlError::Format {
            path: dir.to_path_buf(),
            message: "is a file, not a directory: choose another --out".into(),
        });
    }
    if dir.join("config.toml").exists() || dir.join("progress.csv").exists() {
        return Err(RlError::Format {
            path: dir.to_path_buf(),
            message: "already holds a run; continue it with --resume or choose another --out"
                .into(),
        });
    }
    std::fs::create_dir_all(dir).map_err(|source| RlError::Io { path: dir.to_path_buf(), source })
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
