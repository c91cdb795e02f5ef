//! Recording an episode for drawing: every step's world, return, cost and active properties.

use super::{Episode, Frame, RenderError};
use crate::properties::{constrained_inputs, covering};
use crate::{Env, NavEnv, Policy};

impl Episode {
    /// An episode of one frame: `env`'s current state (call [`Env::reset`] first), with no
    /// trajectory and no goal reached yet. [`record`] starts from it after the reset.
    pub fn start(env: &NavEnv) -> Episode {
        let props = env.properties();
        let properties = props
            .iter()
            .map(|p| {
                let rays = constrained_inputs(p, env.observation_space())
                    .into_iter()
                    .filter(|&i| i < env.rays())
                    .collect();
                (p.name.clone(), rays)
            })
            .collect();
        Episode {
            task: env.name().to_string(),
            terminal: env.config().episode.terminal,
            properties,
            frames: vec![Frame {
                scene: env.scene(),
                active: covering(props, env.observation()).collect(),
                step: 0,
                ret: 0.0,
                cost: 0.0,
                goals: 0,
            }],
            trajectory: vec![(env.pose().x, env.pose().y, false)],
            reached: Vec::new(),
        }
    }
}

/// Resets `env` with `seed`, runs one episode with `policy` and records every step for
/// drawing. The episode ends when the task ends it (terminated or truncated) or after
/// `max_steps` steps; memory grows with the steps (about one scene per step), so bound long
/// tasks with `max_steps`.
///
/// The policy is any [`Policy`]: the network policy of `vigil_rl`, [`RandomPolicy`](crate::RandomPolicy),
/// [`GreedyPolicy`](crate::GreedyPolicy), or your own; its actions may borrow its own buffer.
///
/// # Errors
///
/// [`RenderError::Step`] if the task refuses an action (for example a non-finite continuous
/// command).
pub fn record(
    env: &mut NavEnv,
    policy: &mut dyn Policy,
    seed: u64,
    max_steps: Option<u32>,
) -> Result<Episode, RenderError> {
    env.reset(seed);
    let mut ep = Episode::start(env);
    // A copy: `covering` reads them while the steps borrow `env` mutably.
    let props = env.properties().to_vec();
    let (mut ret, mut cost) = (0.0, 0.0);
    loop {
        let g = env.goal();
        let action = policy.act(env.observation());
        let step = ep.frames.len();
        let s = env.step(action).map_err(|source| RenderError::Step { step, source })?;
        ret += s.reward as f64;
        cost += s.cost as f64;
        let (done, info, c) = (s.done(), s.info, s.cost);
        if info.goal_reached {
            ep.reached.push((step, g));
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
            active: covering(&props, env.observation()).collect(),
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
