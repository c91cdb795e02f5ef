//! `vigil envs`: list the navigation tasks with their spaces and properties.

use crate::output::{emit, name, outln};
use anyhow::Result;
use vigil_env::builtin_names;
use vigil_env::{Env, NavEnv, Space};

#[derive(clap::Args)]
pub struct Args {
    /// Show only this task (a built-in name or a path to a task .toml file).
    #[arg(long)]
    env: Option<String>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

fn property_json(p: &vigil_spec::Property, env: &NavEnv) -> serde_json::Value {
    let forbidden: Vec<String> = unsafe_actions(p, env);
    serde_json::json!({
        "name": p.name,
        "lo": p.input.bounds().lo(),
        "hi": p.input.bounds().hi(),
        "constrained_inputs": vigil_env::properties::constrained_inputs(p, env.observation_space()),
        "forbidden_argmax": forbidden,
    })
}

/// Names of the actions whose arg-max the property forbids (one per disjunct of an arg-max
/// region: the output whose coefficient is −1 in every row).
fn unsafe_actions(p: &vigil_spec::Property, env: &NavEnv) -> Vec<String> {
    let names = env.action_names();
    p.unsafe_region
        .disjuncts()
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
        .map(|&i| {
            format!(
                "x{i} ({}) in [{}, {}]",
                names[i],
                p.input.bounds().lo()[i],
                p.input.bounds().hi()[i]
            )
        })
        .collect();
    tight.join(", ")
}

pub fn run(args: Args) -> Result<()> {
    let names = match &args.env {
        Some(e) => vec![e.clone()],
        None => builtin_names(),
    };
    let mut tasks = Vec::new();
    let mut text = String::new();
    for task in &names {
        let env = vigil_env::make(task)?;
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
