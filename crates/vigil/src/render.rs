//! `vigil render`: draw an episode of a task as PNG, SVG or animated GIF.

mod draw;
mod raster;
mod svg;

use crate::driver::{load_model, load_task, Driver, PolicyKind, TaskArg};
use anyhow::{bail, Context, Result};
use draw::{Canvas, Episode, Frame, View};
use std::path::PathBuf;
use vigil_env::Policy;
use vigil_env::{evaluation_seed, Env, NavEnv};

#[derive(clap::Args)]
pub struct Args {
    // --env, first in the help as before.
    #[command(flatten)]
    task: TaskArg,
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

/// Most steps `vigil render` records and draws: 10⁴, twenty of the paper's 500-step episodes.
/// Every step is kept in memory until the file is written, and every GIF frame redraws the
/// trajectory so far.
pub const MAX_RENDER_STEPS: u32 = 10_000;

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

pub fn run(args: Args) -> Result<()> {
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
    let mut env = load_task(&args.task.env, args.continuous)?;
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
            vigil_nn::write_output_with(&args.out, |out| raster::write_gif(out, frames, delay))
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
