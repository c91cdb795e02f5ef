//! `vigil render`: draw an episode of a task as PNG, SVG or animated GIF. The drawing and the
//! encoders are `vigil_env::render`'s; this is the command line around them.

use crate::driver::{load_model, Driver, PolicyKind, TaskArg};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use vigil_env::evaluation_seed;
use vigil_env::render::{self, View, MAX_SIZE, MIN_SIZE};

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

pub fn run(args: Args) -> Result<()> {
    let ext = args.out.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let Some(ext) = ext.filter(|e| ["png", "svg", "gif"].contains(&e.as_str())) else {
        bail!("--out {}: the file must end in .png, .svg or .gif", args.out.display());
    };
    if !(MIN_SIZE..=MAX_SIZE).contains(&args.size) {
        bail!("--size {}: must lie in {MIN_SIZE}..={MAX_SIZE} pixels", args.size);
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
    let mut env = vigil_env::make_task(&args.task.env, args.continuous)?;
    let max_steps = render_steps(env.config().episode.max_steps, args.max_steps)?;
    let model = args.model.as_deref().map(|p| load_model(p, &env)).transpose()?;
    // The same episode, and the same random policy, as episode `--episode` of `vigil rollout`.
    let seed = evaluation_seed(args.seed, args.episode);
    let mut policy = Driver::new(&env, model.as_ref(), args.policy, seed);
    let ep = render::record(&mut env, &mut policy, seed, Some(max_steps))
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
            let png = render::png_bytes(&ep.raster(&view, at)).context("encoding the PNG")?;
            vigil_nn::write_output(&args.out, &png)
        }
        "svg" => vigil_nn::write_output(&args.out, ep.svg(&view, at).as_bytes()),
        _ => {
            let delay = (100.0 / args.fps).round().max(1.0) as u16;
            // Streamed frame by frame into the temporary file.
            vigil_nn::write_output_with(&args.out, |out| {
                render::write_episode_gif(out, &ep, &view, args.frame_every, delay)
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
