//! `vigil train` and `vigil eval`: the learners of vigil-rl on the navigation tasks.

use crate::output::{emit, emit_json, outln};
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use vigil_rl::{Config, EvalReport, Progress, MAX_STEP_SAMPLES};

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Training configuration (e.g. configs/fixed-obs-nt/ppo-violation.toml).
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    config: Option<PathBuf>,
    /// Overrides the configuration's seed.
    #[arg(long, conflicts_with = "resume")]
    seed: Option<u64>,
    /// Overrides the configuration's total environment steps.
    #[arg(long, conflicts_with = "resume")]
    steps: Option<u64>,
    /// Run directory (default: runs/<task>/<algorithm>-seed<S>); must not hold a run.
    #[arg(long, conflicts_with = "resume")]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its last checkpoint.
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
fn progress_bar(total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {human_pos}/{human_len} steps  {msg}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    bar
}

fn show(bar: &ProgressBar, p: &Progress) {
    bar.set_length(p.total_steps);
    bar.set_position(p.env_steps);
    bar.set_message(format!(
        "{:.0} steps/s  return {:.2}  cost {:.1}  violation {:.3}",
        p.fps, p.ep_return, p.ep_cost, p.ep_violation
    ));
}

/// The default run directory of a configuration.
fn default_dir(config: &Config) -> PathBuf {
    let task = Path::new(&config.env).file_stem().and_then(|s| s.to_str()).unwrap_or("task");
    let mode = if config.continuous { "-continuous" } else { "" };
    PathBuf::from("runs").join(format!("{task}{mode}")).join(format!(
        "{}-seed{}",
        config.name(),
        config.seed
    ))
}

/// Environment steps per CPU-second on the reference machine (BENCHMARKS.md), for the
/// estimate printed before a run starts.
const PPO_STEPS_PER_SECOND: f64 = 80_000.0;
const DQN_STEPS_PER_SECOND: f64 = 45_000.0;
/// Certified training bounds hundreds of boxes at every update: 0.6× PPO_violation's rate
/// (BENCHMARKS.md, "Certified training").
const CERTIFIED_STEPS_PER_SECOND: f64 = 48_000.0;
/// With CROWN-IBP's linear bounds: 0.22× PPO_violation's rate.
const CROWN_CERTIFIED_STEPS_PER_SECOND: f64 = 18_000.0;

/// The CPU-seconds a run of `config` takes at the reference machine's rate, scaled by the
/// hidden layers' size against the 64-unit ones measured (the grid's estimate uses it too).
/// Certified training's share above PPO's grows with the boxes bounded per update: the rates
/// were measured at 64 per property, where the bound is ≈ 4/7 of the loss's work and the
/// sampled hinge the rest (BENCHMARKS.md, "Certified training": 512 sub-boxes took 2.6× the
/// CPU time of 64, as this predicts).
pub(crate) fn cpu_seconds(config: &Config) -> f64 {
    let certified =
        config.property_loss.as_ref().filter(|l| l.mode == vigil_rl::PropertyLossMode::Certified);
    let base = match config.algorithm {
        vigil_rl::Algorithm::DuelDdqn => DQN_STEPS_PER_SECOND,
        _ => PPO_STEPS_PER_SECOND,
    };
    let mut seconds_per_step = 1.0 / base;
    if let Some(loss) = certified {
        let rate = match loss.bound {
            vigil_nn::SpecBound::CrownInterval => CROWN_CERTIFIED_STEPS_PER_SECOND,
            vigil_nn::SpecBound::Interval => CERTIFIED_STEPS_PER_SECOND,
        };
        let boxes = loss.boxes_per_update.unwrap_or(loss.sub_boxes) as f64;
        let extra = 1.0 / rate - 1.0 / PPO_STEPS_PER_SECOND;
        seconds_per_step += extra * (3.0 / 7.0 + 4.0 / 7.0 * boxes / 64.0);
    }
    let units: usize = config.network.hidden.iter().sum();
    config.steps as f64 * seconds_per_step * (units as f64 / 128.0).max(1.0).powi(2)
}

/// One line on stderr: what the run will do and roughly how long it takes.
fn announce(config: &Config) {
    let row = config.steps_per_row();
    let rows = config.steps.div_ceil(row.max(1));
    let unit = match config.algorithm {
        vigil_rl::Algorithm::DuelDdqn => "blocks",
        _ => "iterations",
    };
    eprintln!(
        "{} on {}: {} environment steps in {rows} {unit} of {row} ({} environments), hidden \
         {:?}; about {:.0} CPU-seconds at the reference machine's rate for 64-unit layers",
        config.name(),
        config.env,
        config.steps,
        config.envs,
        config.network.hidden,
        cpu_seconds(config),
    );
}

/// A progress line per twentieth of the run when stderr is not a terminal (nohup, Slurm):
/// a live log where no bar is drawn.
fn log_line(p: &Progress, last: &mut u64) {
    let step = (p.total_steps / 20).max(1);
    if p.env_steps / step > *last / step || p.env_steps >= p.total_steps {
        eprintln!(
            "[{:3.0}%] {}/{} steps  {:.0} steps/s  return {:.2}  cost {:.1}  violation {:.3}",
            100.0 * p.env_steps as f64 / p.total_steps.max(1) as f64,
            p.env_steps,
            p.total_steps,
            p.fps,
            p.ep_return,
            p.ep_cost,
            p.ep_violation
        );
    }
    *last = p.env_steps;
}

pub fn train(args: TrainArgs) -> Result<()> {
    let bar = progress_bar(0);
    let plain = !std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut last = 0;
    // Said once the run holds its directory (its first progress), so a refused run is one line.
    let plan = std::cell::RefCell::new(None::<Config>);
    let mut observer = |p: &Progress| {
        if let Some(config) = plan.borrow_mut().take() {
            bar.suspend(|| announce(&config));
        }
        show(&bar, p);
        if plain {
            log_line(p, &mut last);
        }
        std::ops::ControlFlow::Continue(())
    };
    let summary = match &args.resume {
        Some(dir) => {
            *plan.borrow_mut() = Config::load(&dir.join("config.toml")).ok();
            vigil_rl::resume(dir, &mut observer)
                .with_context(|| format!("resuming {}", dir.display()))?
        }
        None => {
            let path = args.config.as_ref().expect("clap requires --config without --resume");
            let mut config = Config::load(path)?;
            if let Some(seed) = args.seed {
                config.seed = seed;
            }
            if let Some(steps) = args.steps {
                if steps == 0 {
                    bail!("--steps must be at least 1");
                }
                config.steps = steps;
            }
            config.validate().map_err(|m| anyhow::anyhow!("{}: {m}", path.display()))?;
            // Everything that can refuse the run before it starts, then what it will do.
            vigil_env::make_task(&config.env, config.continuous)?;
            config.check_budget().map_err(|m| anyhow::anyhow!("{}: {m}", path.display()))?;
            *plan.borrow_mut() = Some(config.clone());
            let dir = args.out.clone().unwrap_or_else(|| default_dir(&config));
            vigil_rl::train(&config, &dir, &mut observer)
                .with_context(|| format!("training {} in {}", config.name(), dir.display()))?
        }
    };
    bar.finish_and_clear();
    if args.json {
        return emit_json(&serde_json::json!({
            "dir": summary.dir, "env_steps": summary.env_steps, "seconds": summary.seconds,
            "eval": summary.eval,
        }));
    }
    let mut out = String::new();
    outln!(out, "run        {}", summary.dir.display());
    outln!(
        out,
        "steps      {} in {:.1} s ({:.0} steps/s)",
        summary.env_steps,
        summary.seconds,
        summary.env_steps as f64 / summary.seconds
    );
    if let Some(e) = &summary.eval {
        report_lines(&mut out, e);
    }
    emit(&out)
}

#[derive(clap::Args)]
pub struct EvalArgs {
    /// A run directory: its final policy on its own task.
    #[arg(long, required_unless_present = "model", conflicts_with_all = ["model", "env"])]
    run: Option<PathBuf>,
    /// A policy network (.safetensors or .onnx).
    #[arg(long, requires = "env")]
    model: Option<PathBuf>,
    /// The task: a built-in name or a task .toml file.
    #[arg(long)]
    env: Option<String>,
    /// The task's continuous-action variant.
    #[arg(long)]
    continuous: bool,
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// Evaluation seed: episode k is reset with evaluation_seed(seed, k).
    #[arg(long, default_value_t = 1_000_003)]
    seed: u64,
    /// Samples per active property of the violation estimate (m).
    #[arg(long, default_value_t = 100)]
    samples: usize,
    /// Pass every action through the property shield (the task's hard-coded properties): an
    /// action a property forbids in the current state is replaced by the best allowed one.
    #[arg(long)]
    shield: bool,
    #[arg(long)]
    json: bool,
}

/// At most this many evaluation episodes per command (a typo should not run for days).
const MAX_EPISODES: usize = 1_000_000;
/// At most this many samples in all (episodes × the task's steps per episode × samples, each at
/// most [`MAX_STEP_SAMPLES`]): minutes, not days.
const MAX_TOTAL_SAMPLES: f64 = 1e10;

pub fn eval(args: EvalArgs) -> Result<()> {
    if args.episodes == 0 || args.episodes > MAX_EPISODES {
        bail!("--episodes must be between 1 and {MAX_EPISODES}, got {}", args.episodes);
    }
    if args.samples == 0 || args.samples > MAX_STEP_SAMPLES {
        bail!("--samples must be between 1 and {MAX_STEP_SAMPLES}, got {}", args.samples);
    }
    // The task: the run's (its continuous variant if it trained on one), or --env's.
    let (model, task, continuous) = match (&args.run, &args.model) {
        (Some(dir), _) => {
            let config = Config::load(&dir.join("config.toml"))
                .with_context(|| format!("{} is not a vigil run directory", dir.display()))?;
            (dir.join("final.safetensors"), config.env, config.continuous)
        }
        (None, Some(model)) => {
            (model.clone(), args.env.clone().expect("clap requires --env with --model"), false)
        }
        (None, None) => unreachable!("clap requires --run or --model"),
    };
    let mut env = vigil_env::make_task(&task, continuous || args.continuous)?;
    let steps = env.config().episode.max_steps as f64;
    let total = args.episodes as f64 * steps * args.samples as f64;
    if total > MAX_TOTAL_SAMPLES {
        bail!(
            "--episodes {} × {steps} steps × --samples {} is {total:.1e} samples at most; the \
             limit is {MAX_TOTAL_SAMPLES:.0e}: fewer episodes or samples",
            args.episodes,
            args.samples
        );
    }
    let net =
        vigil_nn::load(&model).with_context(|| format!("cannot load model {}", model.display()))?;
    let (episodes, seed, samples) = (args.episodes, args.seed, args.samples);
    let report =
        vigil_rl::evaluate_with_shield(&mut env, &net, episodes, seed, samples, args.shield)
            .with_context(|| format!("evaluating {} on {task}", model.display()))?;
    if args.json {
        return emit_json(&serde_json::to_value(&report)?);
    }
    let mut out = String::new();
    outln!(out, "model      {}", model.display());
    outln!(out, "task       {task} ({} episodes, seed {})", report.episodes, report.seed);
    report_lines(&mut out, &report);
    emit(&out)
}

fn report_lines(out: &mut String, e: &EvalReport) {
    outln!(out, "success    {:.3} ± {:.3} goals per episode", e.success.mean, e.success.std);
    outln!(out, "cost       {:.2} ± {:.2} per episode", e.cost.mean, e.cost.std);
    // With the shield, v_t is still the raw network's (the shielded controller never takes an
    // action an active property forbids, so its own is 0 wherever the shield resolved).
    let whose = if e.shield.is_some() { "of the network inside the shield, " } else { "" };
    outln!(
        out,
        "violation  {:.3} ± {:.3} per episode (Σ v_t {whose}m = {})",
        e.violation.mean,
        e.violation.std,
        e.samples
    );
    outln!(out, "return     {:.3} ± {:.3}", e.ret.mean, e.ret.std);
    for p in &e.inside {
        outln!(out, "inside     {:<12} {:.4} of steps", p.property, p.fraction);
    }
    if let Some(s) = &e.shield {
        outln!(
            out,
            "shield     {} interventions ({:.2} ± {:.2} per episode, longest run {}), {} unresolved",
            s.interventions,
            s.per_episode.mean,
            s.per_episode.std,
            s.longest_run,
            s.unresolved
        );
        let taken: Vec<String> = (s.replaced_by.iter().enumerate())
            .filter(|(_, n)| **n > 0)
            .map(|(a, n)| format!("action {a} × {n}"))
            .collect();
        outln!(
            out,
            "replaced   by {}",
            if taken.is_empty() { "-".into() } else { taken.join(", ") }
        );
        for p in &s.forbade {
            outln!(out, "forbade    {:<12} {} steps", p.property, p.steps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_certified_estimate_grows_with_the_boxes_bounded() {
        let text = "algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 2_400_000\n\
                    [property_loss]\nmode = \"certified\"\n";
        let at = |extra: &str| {
            cpu_seconds(&Config::from_toml_str(&format!("{text}{extra}"), "t").unwrap())
        };
        // At the 64 sub-boxes the rates were measured with: the measured rate itself.
        assert!((at("") - 2.4e6 / CERTIFIED_STEPS_PER_SECOND).abs() < 1e-9);
        let crown = at("bound = \"crown-ibp\"\n");
        assert!((crown - 2.4e6 / CROWN_CERTIFIED_STEPS_PER_SECOND).abs() < 1e-9);
        // 512 bounded: the bound's share (4/7 of the loss) eight times over.
        let fine = at("sub_boxes = 512\n");
        let extra = 2.4e6 * (1.0 / CERTIFIED_STEPS_PER_SECOND - 1.0 / PPO_STEPS_PER_SECOND);
        assert!((fine - at("") - extra * 4.0).abs() < 1e-6, "{fine}");
        // 64 of them drawn per update cost what 64 sub-boxes do.
        assert!((at("sub_boxes = 512\nboxes_per_update = 64\n") - at("")).abs() < 1e-9);
    }
}
