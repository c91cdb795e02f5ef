//! `vigil envs`, `vigil rollout`, `vigil render`: list the navigation tasks, run episodes of
//! one, and draw an episode as PNG, SVG or animated GIF.

mod draw;
mod raster;
mod svg;

use crate::output::{emit, name, outln};
use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use draw::{Canvas, Episode, Frame, View};
use std::path::{Path, PathBuf};
use std::time::Instant;
use vigil_env::nav::{builtin_names, ActionKind, TaskConfig};
use vigil_env::policy::{GreedyPolicy, Policy, RandomPolicy};
use vigil_env::{evaluation_seed, Action, Env, NavEnv, Pose, Space};
use vigil_nn::Network;
use vigil_rl::NetworkPolicy;

#[derive(clap::Args)]
pub struct EnvsArgs {
    /// Show only this task (a built-in name or a path to a task .toml file).
    #[arg(long)]
    env: Option<String>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Who picks the actions when no model is given.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PolicyKind {
    /// Uniform random actions (seeded).
    Random,
    /// Scripted: head for the goal, turn away from close obstacles.
    Greedy,
}

#[derive(clap::Args)]
pub struct RolloutArgs {
    /// Task: a built-in name (see `vigil envs`) or a path to a task .toml file.
    #[arg(long)]
    env: String,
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

#[derive(clap::Args)]
pub struct RenderArgs {
    /// Task: a built-in name (see `vigil envs`) or a path to a task .toml file.
    #[arg(long)]
    env: String,
    /// Policy network (.safetensors or .onnx); without one the `--policy` drives.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Policy without a model.
    #[arg(long, value_enum, default_value = "greedy")]
    policy: PolicyKind,
    /// Use the task's continuous-action variant.
    #[arg(long)]
    continuous: bool,
    /// With `--episode k`: draw episode k of `vigil rollout --seed S` (reset with
    /// vigil_env::evaluation_seed(S, k); the random policy is seeded from it too).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Which episode of the seed to draw (0 = the first).
    #[arg(long, default_value_t = 0)]
    episode: u64,
    /// Output file: .png or .svg (one frame) or .gif (the episode animated).
    #[arg(long)]
    out: PathBuf,
    /// Image size in pixels (the longer side).
    #[arg(long, default_value_t = 480)]
    size: usize,
    /// Stop the episode after this many steps (default: the task's limit); at most 10000 steps
    /// are drawn.
    #[arg(long)]
    max_steps: Option<u32>,
    /// PNG/SVG: draw the state after this step (default: the last step).
    #[arg(long)]
    step: Option<u32>,
    /// GIF: keep every k-th step.
    #[arg(long, default_value_t = 1)]
    frame_every: usize,
    /// GIF: frames per second.
    #[arg(long, default_value_t = 20.0)]
    fps: f64,
}

/// Most episodes `vigil rollout` runs: 10⁵ (its `--json` report is then about 20 MB).
pub const MAX_EPISODES: u64 = 100_000;

/// Most environment steps `vigil rollout` may be asked for: `--episodes` × the task's
/// `episode.max_steps` ≤ 10⁸, about two minutes with the shipped policy (700 000 steps/s). A
/// larger request would run for hours with nothing printed.
pub const MAX_ROLLOUT_STEPS: u64 = 100_000_000;

/// Most steps `vigil render` records and draws: 10⁴, twenty of the paper's 500-step episodes.
/// Every step is kept in memory until the file is written, and every GIF frame redraws the
/// trajectory so far.
pub const MAX_RENDER_STEPS: u32 = 10_000;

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

/// The steps `vigil render` records: `--max-steps` or the task's episode.max_steps, whichever
/// is smaller; an error if that is more than [`MAX_RENDER_STEPS`].
fn render_steps(task_max_steps: u32, max_steps: Option<u32>) -> Result<u32> {
    let steps = max_steps.map_or(task_max_steps, |m| m.min(task_max_steps));
    if steps > MAX_RENDER_STEPS {
        match max_steps {
            Some(m) => bail!("--max-steps {m}: render draws at most {MAX_RENDER_STEPS} steps"),
            None => bail!(
                "--max-steps: the task's episodes last up to {task_max_steps} steps but render draws at most {MAX_RENDER_STEPS}; pass --max-steps {MAX_RENDER_STEPS} or less"
            ),
        }
    }
    Ok(steps)
}

fn load_task(name: &str, continuous: bool) -> Result<NavEnv> {
    let mut cfg = TaskConfig::load(name)?;
    if continuous {
        cfg.actions.kind = ActionKind::Continuous;
    }
    Ok(NavEnv::new(cfg)?)
}

/// A network (the policy `vigil eval` and the ROS node use), a seeded random policy or the
/// scripted one.
enum Driver {
    Net(NetworkPolicy),
    Random(RandomPolicy),
    Greedy(GreedyPolicy),
}

impl Driver {
    fn new(env: &NavEnv, model: Option<&Network>, kind: PolicyKind, seed: u64) -> Driver {
        match (model, kind) {
            (Some(net), _) => Driver::Net(
                NetworkPolicy::new(net.clone(), env.observation_space(), env.action_space())
                    .expect("load_model checked the model against the task"),
            ),
            // A seed stream apart from the environment's.
            (None, PolicyKind::Random) => {
                Driver::Random(RandomPolicy::new(env.action_space(), seed ^ 0x5EED_F00D))
            }
            (None, PolicyKind::Greedy) => Driver::Greedy(GreedyPolicy::new(env)),
        }
    }

    fn name(model: Option<&Path>, kind: PolicyKind) -> String {
        match model {
            Some(p) => p.display().to_string(),
            None => format!("{kind:?}").to_lowercase(),
        }
    }
}

impl Policy for Driver {
    fn act(&mut self, obs: &[f32]) -> Action<'_> {
        match self {
            Driver::Net(p) => p.act(obs),
            Driver::Random(p) => p.act(obs),
            Driver::Greedy(p) => p.act(obs),
        }
    }
}

/// The network at `path` (.safetensors or .onnx), checked against the task's spaces.
fn load_model(path: &Path, env: &NavEnv) -> Result<Network> {
    let net =
        vigil_nn::load(path).with_context(|| format!("cannot load model {}", path.display()))?;
    let inputs = env.observation_space().dim();
    if net.inputs() != inputs {
        bail!(
            "model {} has {} inputs but task `{}` observes {inputs} values",
            path.display(),
            net.inputs(),
            env.name()
        );
    }
    let want = match env.action_space() {
        Space::Discrete { n } => *n,
        Space::Box { lo, .. } => lo.len(),
    };
    if net.outputs() != want {
        bail!(
            "model {} has {} outputs but task `{}` has action space {} (needs {want})",
            path.display(),
            net.outputs(),
            env.name(),
            env.action_space().describe()
        );
    }
    Ok(net)
}

fn property_json(p: &vigil_spec::Property, env: &NavEnv) -> serde_json::Value {
    let forbidden: Vec<String> = unsafe_actions(p, env);
    serde_json::json!({
        "name": p.name,
        "lo": p.input.bounds().lo,
        "hi": p.input.bounds().hi,
        "constrained_inputs": vigil_env::properties::constrained_inputs(p, env.observation_space()),
        "forbidden_argmax": forbidden,
    })
}

/// Names of the actions whose arg-max the property forbids (one per disjunct of an arg-max
/// region: the output whose coefficient is −1 in every row).
fn unsafe_actions(p: &vigil_spec::Property, env: &NavEnv) -> Vec<String> {
    let names = env.action_names();
    p.unsafe_region
        .disjuncts
        .iter()
        .filter_map(|c| {
            let first = c.rows.first()?;
            let k =
                (0..first.coeffs.len()).find(|&j| c.rows.iter().all(|r| r.coeffs[j] == -1.0))?;
            Some(names.get(k).cloned().unwrap_or_else(|| k.to_string()))
        })
        .collect()
}

fn describe_box(p: &vigil_spec::Property, env: &NavEnv) -> String {
    let names = env.observation_names();
    let dims = vigil_env::properties::constrained_inputs(p, env.observation_space());
    let tight: Vec<String> = dims
        .iter()
        .map(|&i| format!("x{i} ({}) in [{}, {}]", names[i], p.input.bounds().lo[i], p.input.bounds().hi[i]))
        .collect();
    tight.join(", ")
}

pub fn envs(args: EnvsArgs) -> Result<()> {
    let names = match &args.env {
        Some(e) => vec![e.clone()],
        None => builtin_names(),
    };
    let mut tasks = Vec::new();
    let mut text = String::new();
    for task in &names {
        let env = load_task(task, false)?;
        let c = env.config();
        let lim = env.limits();
        if args.json {
            tasks.push(serde_json::json!({
                "name": env.name(),
                "description": c.description,
                "arena": [c.arena.width, c.arena.height],
                "terminal": c.episode.terminal,
                "boxes": c.arena.boxes.len(),
                "cylinders": c.arena.cylinders.len(),
                "moving_cylinders": c.dynamic.count,
                "max_steps": c.episode.max_steps,
                "observation_space": env.observation_space().describe(),
                "observation_names": env.observation_names(),
                "action_space": env.action_space().describe(),
                "action_names": env.action_names(),
                "robot": {"radius": lim.radius, "max_linear_speed": lim.max_linear_speed, "max_angular_speed": lim.max_angular_speed, "dt": c.robot.dt},
                "properties": env.properties().iter().map(|p| property_json(p, &env)).collect::<Vec<_>>(),
            }));
            continue;
        }
        // Names and descriptions come from the task file: escaped so they print on one line.
        outln!(text, "{}", name(env.name()));
        if !c.description.is_empty() {
            outln!(text, "  {}", name(&c.description));
        }
        outln!(
            text,
            "  arena        {} × {} m, {} boxes, {} cylinders, {} moving cylinders, {}",
            c.arena.width,
            c.arena.height,
            c.arena.boxes.len(),
            c.arena.cylinders.len(),
            c.dynamic.count,
            if c.episode.terminal {
                "terminal (a collision ends the episode)"
            } else {
                "non-terminal (obstacles can be crossed at cost 1)"
            }
        );
        outln!(text, "  episode      {} steps of {} s", c.episode.max_steps, c.robot.dt);
        outln!(
            text,
            "  observation  {}  ({})",
            env.observation_space().describe(),
            env.observation_names().join(", ")
        );
        let actions: Vec<String> = match env.action_space() {
            Space::Discrete { .. } => env
                .action_table()
                .iter()
                .zip(env.action_names())
                .enumerate()
                .map(|(a, ((v, w), n))| format!("{a} {} ({v} m/s, {w} rad/s)", name(&n)))
                .collect(),
            Space::Box { .. } => vec!["(v, ω) in [−1, 1]²".into()],
        };
        outln!(text, "  actions      {}  {}", env.action_space().describe(), actions.join(", "));
        for p in env.properties() {
            outln!(
                text,
                "  property     {}: {} ⇒ arg-max not in {{{}}}",
                name(&p.name),
                describe_box(p, &env),
                name(&unsafe_actions(p, &env).join(", "))
            );
        }
        outln!(text);
    }
    if args.json {
        outln!(text, "{}", serde_json::to_string_pretty(&serde_json::json!({ "tasks": tasks }))?);
    }
    emit(&text)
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

pub fn rollout(args: RolloutArgs) -> Result<()> {
    let mut env = load_task(&args.env, args.continuous)?;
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

/// Runs one episode and records every step for drawing.
fn record(
    env: &mut NavEnv,
    policy: &mut Driver,
    seed: u64,
    max_steps: Option<u32>,
) -> Result<Episode> {
    let props = env.properties().to_vec();
    let highlight = props
        .iter()
        .map(|p| {
            let rays = vigil_env::properties::constrained_inputs(p, env.observation_space())
                .into_iter()
                .filter(|&i| i < env.rays())
                .collect();
            (p.name.clone(), rays)
        })
        .collect();
    env.reset(seed);
    let active = |obs: &[f32]| vigil_env::properties::covering(&props, obs).collect::<Vec<_>>();
    let mut ep = Episode {
        task: env.name().to_string(),
        terminal: env.config().episode.terminal,
        properties: highlight,
        frames: vec![Frame {
            scene: env.scene(),
            active: active(env.observation()),
            step: 0,
            ret: 0.0,
            cost: 0.0,
            goals: 0,
        }],
        trajectory: vec![(env.pose().x, env.pose().y, false)],
        reached: Vec::new(),
    };
    let (mut ret, mut cost) = (0.0, 0.0);
    let goal_before = |env: &NavEnv| env.goal();
    loop {
        let g = goal_before(env);
        let action = policy.act(env.observation());
        let step = ep.frames.len();
        let s = env.step(action).with_context(|| format!("step {step}"))?;
        ret += s.reward as f64;
        cost += s.cost as f64;
        let (done, info, c) = (s.done(), s.info, s.cost);
        let i = ep.frames.len();
        if info.goal_reached {
            ep.reached.push((i, g));
        }
        ep.trajectory.push((info.pose.x, info.pose.y, c > 0.0));
        // The static obstacles are drawn from the first frame: later frames keep only what
        // moves, so that memory grows with the steps, not with steps × obstacles.
        let mut scene = env.scene();
        scene.boxes = Vec::new();
        scene.cylinders.drain(..scene.moving_from);
        scene.moving_from = 0;
        ep.frames.push(Frame {
            scene,
            active: active(env.observation()),
            step: info.steps,
            ret,
            cost,
            goals: info.goals,
        });
        if done || max_steps.is_some_and(|m| info.steps >= m) {
            break;
        }
    }
    Ok(ep)
}

pub fn render(args: RenderArgs) -> Result<()> {
    let ext = args.out.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let Some(ext) = ext.filter(|e| ["png", "svg", "gif"].contains(&e.as_str())) else {
        bail!("--out {}: the file must end in .png, .svg or .gif", args.out.display());
    };
    if !(16..=4096).contains(&args.size) {
        bail!("--size {}: must lie in 16..=4096 pixels", args.size);
    }
    if args.frame_every == 0 {
        bail!("--frame-every must be at least 1");
    }
    if !(args.fps > 0.0 && args.fps <= 100.0) {
        bail!("--fps {}: must lie in (0, 100]", args.fps);
    }
    // A missing directory fails now, not after the episode is drawn.
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.is_dir() {
            bail!("--out {}: {} is not a directory", args.out.display(), dir.display());
        }
    }
    let mut env = load_task(&args.env, args.continuous)?;
    let max_steps = render_steps(env.config().episode.max_steps, args.max_steps)?;
    let model = args.model.as_deref().map(|p| load_model(p, &env)).transpose()?;
    // The same episode, and the same random policy, as episode `--episode` of `vigil rollout`.
    let seed = evaluation_seed(args.seed, args.episode);
    let mut policy = Driver::new(&env, model.as_ref(), args.policy, seed);
    let ep = record(&mut env, &mut policy, seed, Some(max_steps))
        .with_context(|| format!("episode {} of seed {}", args.episode, args.seed))?;
    let view = View::new(&ep.frames[0].scene, args.size);
    let last = ep.frames.len() - 1;
    let at = match args.step {
        Some(s) if s as usize > last => bail!("--step {s}: the episode has only {last} steps"),
        Some(s) => s as usize,
        None => last,
    };
    // Every format is written with write_output: atomically over a regular file (a failed or
    // killed render leaves the old file, never a torn one), directly into a device or FIFO.
    let written = match ext.as_str() {
        "png" => {
            let mut img = raster::Raster::new(view.width, view.height);
            draw::draw_frame(&mut img, &view, &ep, at);
            vigil_nn::write_output(&args.out, &raster::png_bytes(&img)?)
        }
        "svg" => {
            let mut img = svg::Svg::new(view.width, view.height);
            draw::draw_frame(&mut img as &mut dyn Canvas, &view, &ep, at);
            vigil_nn::write_output(&args.out, img.finish().as_bytes())
        }
        _ => {
            let mut indices: Vec<usize> = (0..=last).step_by(args.frame_every).collect();
            if indices.last() != Some(&last) {
                indices.push(last);
            }
            let delay = (100.0 / args.fps).round().max(1.0) as u16;
            let frames = indices.into_iter().map(|i| {
                let mut img = raster::Raster::new(view.width, view.height);
                draw::draw_frame(&mut img, &view, &ep, i);
                img
            });
            // Streamed frame by frame into the temporary file.
            vigil_nn::write_output_with(&args.out, |out| {
                raster::write_gif(out, frames, delay)
            })
        }
    };
    written.with_context(|| format!("cannot write {}", args.out.display()))?;
    let f = &ep.frames[at];
    crate::output::print_note(&format!(
        "wrote {} ({} × {} px): episode {} of seed {}, {} steps, return {:.3}, cost {}, goals {}",
        args.out.display(),
        view.width,
        view.height,
        args.episode,
        args.seed,
        f.step,
        f.ret,
        f.cost,
        f.goals
    ));
    Ok(())
}
