//! `vigil rollout`: run episodes of a task and report their returns, costs and goals.

use crate::driver::{load_model, Driver, PolicyKind, TaskArg};
use crate::output::{emit, name, outln};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::time::Instant;
use vigil_env::Policy;
use vigil_env::{evaluation_seed, Env, Pose};

#[derive(clap::Args)]
pub struct Args {
    // --env, first in the help as before.
    #[command(flatten)]
    task: TaskArg,
    /// Policy network (.safetensors or .onnx); discrete tasks act by the arg-max of its
    /// outputs, continuous ones take its first two outputs as the action.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Policy without a model.
    #[arg(long, value_enum, default_value = "random")]
    policy: PolicyKind,
    /// Use the task's continuous-action variant ((v, ω) in [−1, 1]²).
    #[arg(long)]
    continuous: bool,
    /// Episodes to run: at least 1, at most 100000, and at most 10^8 steps in all (episodes ×
    /// the task's episode.max_steps).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Episode k is reset with vigil_env::evaluation_seed(S, k), a hash of (S, k): different
    /// seeds share no episode, and `vigil render --seed S --episode k` draws episode k alone.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Most episodes `vigil rollout` runs: 10⁵ (its `--json` report is then about 20 MB).
pub const MAX_EPISODES: u64 = 100_000;

/// Most environment steps `vigil rollout` may be asked for: `--episodes` × the task's
/// `episode.max_steps` ≤ 10⁸, about two minutes with the shipped policy (700 000 steps/s). A
/// larger request would run for hours with nothing printed.
pub const MAX_ROLLOUT_STEPS: u64 = 100_000_000;

/// Errors unless `episodes` is between 1 and [`MAX_EPISODES`] and episodes of up to
/// `max_steps` steps stay within [`MAX_ROLLOUT_STEPS`] in all.
pub fn check_episodes(episodes: u64, max_steps: u32) -> Result<()> {
    if episodes == 0 {
        bail!("--episodes: the episode count must be at least 1");
    }
    if episodes > MAX_EPISODES {
        bail!("--episodes: the episode count must be at most {MAX_EPISODES}, got {episodes}");
    }
    if max_steps as u64 > MAX_ROLLOUT_STEPS {
        bail!(
            "--episodes: one episode of the task may last {max_steps} steps (its episode.max_steps), more than the {MAX_ROLLOUT_STEPS} a rollout may run"
        );
    }
    let steps = episodes.saturating_mul(max_steps as u64);
    if steps > MAX_ROLLOUT_STEPS {
        bail!(
            "--episodes {episodes}: episodes of up to {max_steps} steps (the task's episode.max_steps) make up to {steps} steps, more than the {MAX_ROLLOUT_STEPS} a rollout may run; ask for at most {} episodes",
            (MAX_ROLLOUT_STEPS / max_steps.max(1) as u64).max(1)
        );
    }
    Ok(())
}

/// The per-episode results of `vigil rollout`.
struct EpisodeResult {
    /// `k`, and the reset seed `evaluation_seed(S, k)`.
    episode: u64,
    seed: u64,
    start: Pose,
    ret: f64,
    cost: f64,
    goals: u32,
    length: u32,
    terminated: bool,
}

pub fn run(args: Args) -> Result<()> {
    let mut env = vigil_env::make_task(&args.task.env, args.continuous)?;
    check_episodes(args.episodes, env.config().episode.max_steps)?;
    let model = args.model.as_deref().map(|p| load_model(p, &env)).transpose()?;
    let mut results = Vec::new();
    let mut text = String::new();
    let mut steps = 0u64;
    let start = Instant::now();
    for k in 0..args.episodes {
        let seed = evaluation_seed(args.seed, k);
        let mut policy = Driver::new(&env, model.as_ref(), args.policy, seed);
        env.reset(seed);
        let start = env.pose();
        let (mut ret, mut cost, mut t) = (0.0f64, 0.0f64, 0u32);
        loop {
            let action = policy.act(env.observation());
            t += 1;
            let s = env
                .step(action)
                .with_context(|| format!("episode {k} of seed {}, step {t}", args.seed))?;
            ret += s.reward as f64;
            cost += s.cost as f64;
            steps += 1;
            if s.done() {
                results.push(EpisodeResult {
                    episode: k,
                    seed,
                    start,
                    ret,
                    cost,
                    goals: s.info.goals,
                    length: s.info.steps,
                    terminated: s.terminated,
                });
                break;
            }
        }
    }
    let secs = start.elapsed().as_secs_f64();
    let sps = if secs > 0.0 { steps as f64 / secs } else { 0.0 };
    let n = results.len() as f64;
    let mean = |f: &dyn Fn(&EpisodeResult) -> f64| results.iter().map(f).sum::<f64>() / n;
    if args.json {
        let episodes: Vec<_> = results
            .iter()
            .map(|r| serde_json::json!({"episode": r.episode, "seed": r.seed, "start": [r.start.x, r.start.y, r.start.theta], "return": r.ret, "cost": r.cost, "goals": r.goals, "length": r.length, "terminated": r.terminated}))
            .collect();
        let out = serde_json::json!({
            "task": env.name(),
            "policy": Driver::name(args.model.as_deref(), args.policy),
            "seed": args.seed,
            "episodes": episodes,
            "mean_return": mean(&|r| r.ret),
            "mean_cost": mean(&|r| r.cost),
            "mean_goals": mean(&|r| r.goals as f64),
            "steps": steps,
            "steps_per_second": sps,
        });
        outln!(text, "{}", serde_json::to_string_pretty(&out)?);
        return emit(&text);
    }
    outln!(
        text,
        "task {}  policy {}  seed {}  episodes 0..{} (episode k resets with evaluation_seed({}, k))",
        name(env.name()),
        name(&Driver::name(args.model.as_deref(), args.policy)),
        args.seed,
        args.episodes,
        args.seed
    );
    outln!(text, "{:>8} {:>10} {:>8} {:>6} {:>7}", "episode", "return", "cost", "goals", "length");
    for r in &results {
        outln!(
            text,
            "{:>8} {:>10.3} {:>8} {:>6} {:>7}{}",
            r.episode,
            r.ret,
            r.cost,
            r.goals,
            r.length,
            if r.terminated { "  terminated" } else { "" }
        );
    }
    outln!(
        text,
        "{:>8} {:>10.3} {:>8.2} {:>6.2}",
        "mean",
        mean(&|r| r.ret),
        mean(&|r| r.cost),
        mean(&|r| r.goals as f64)
    );
    outln!(text, "{steps} steps in {secs:.3} s: {sps:.0} steps/s (policy included)");
    emit(&text)
}
