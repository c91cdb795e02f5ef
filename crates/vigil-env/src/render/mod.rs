//! Pictures of the navigation tasks, shared by `vigil render`, the Python binding and the ROS
//! node: one frame of a task's current state as an RGB buffer ([`rgb_array`], Gymnasium's
//! `render_mode="rgb_array"`), or a whole episode ([`record`]) drawn frame by frame onto any
//! [`Canvas`] — an RGB [`Raster`] or an [`Svg`] document.
//!
//! A frame shows the arena, the obstacles (terminal ones darker), moving cylinders, the goal
//! and the goals reached earlier, the trajectory so far (orange where a step cost something),
//! the lidar rays (red for the rays of properties whose box contains the observation) and the
//! robot with its heading; SVG adds a caption.
//!
//! With the `encode` feature (off by default; it adds the `png` and `gif` crates), rasters
//! are also written as indexed-colour PNG (`png_bytes`) and episodes as animated GIF streamed
//! frame by frame (`write_gif`, `write_episode_gif`).
//!
//! ```
//! use vigil_env::render::{self, View};
//! use vigil_env::{Env, GreedyPolicy};
//! let mut env = vigil_env::make("fixed-obs-nt").unwrap();
//! env.reset(7);
//! let img = render::rgb_array(&env, 240).unwrap();
//! assert_eq!(img.shape(), [240, 240, 3]); // the arena is square
//!
//! let mut policy = GreedyPolicy::new(&env);
//! let ep = render::record(&mut env, &mut policy, 7, Some(20)).unwrap();
//! let view = View::new(&ep.frames[0].scene, 240);
//! let last = ep.frames.len() - 1;
//! assert!(ep.svg(&view, last).contains("step 20"));
//! ```

mod draw;
#[cfg(feature = "encode")]
mod encode;
mod raster;
mod record;
mod svg;

pub use draw::{draw_frame, Canvas, Color, Episode, Frame, View, PALETTE};
#[cfg(feature = "encode")]
pub use encode::{png_bytes, write_episode_gif, write_gif};
pub use raster::Raster;
pub use record::record;
pub use svg::Svg;

use crate::{EnvError, NavEnv};

/// Smallest image size [`rgb_array`] draws (pixels, the longer side); below it the margin
/// leaves no room for the arena.
pub const MIN_SIZE: usize = 16;

/// Largest image size [`rgb_array`] draws (pixels, the longer side): 4096² × 3 bytes is 48 MiB.
pub const MAX_SIZE: usize = 4096;

/// What can go wrong drawing a task.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// An image size outside [`MIN_SIZE`]`..=`[`MAX_SIZE`].
    #[error("image size {0}: must lie in {MIN_SIZE}..={MAX_SIZE} pixels")]
    Size(usize),
    /// The task refused the action of step `step` (1-based: the first step is 1).
    #[error("step {step}: {source}")]
    Step {
        /// The step that failed.
        step: usize,
        /// Why the task refused the action.
        #[source]
        source: EnvError,
    },
}

/// The current state of `env` as an RGB image whose longer side is `size` pixels (as
/// `vigil render --size`; a square arena gives `size × size`, see [`View::new`]): arena,
/// obstacles, goal, robot and lidar rays, with the rays of active properties in red — what
/// `vigil render --step 0` draws after the same reset, without a trajectory or the goals
/// reached before. Call [`Env::reset`](crate::Env::reset) first.
///
/// # Errors
///
/// [`RenderError::Size`] if `size` is outside [`MIN_SIZE`]`..=`[`MAX_SIZE`].
pub fn rgb_array(env: &NavEnv, size: usize) -> Result<Raster, RenderError> {
    if !(MIN_SIZE..=MAX_SIZE).contains(&size) {
        return Err(RenderError::Size(size));
    }
    let ep = Episode::start(env);
    let view = View::new(&ep.frames[0].scene, size);
    Ok(ep.raster(&view, 0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Env, RandomPolicy};

    /// `task` just after `reset(seed)`.
    fn fresh(task: &str, seed: u64) -> NavEnv {
        let mut env = crate::make(task).unwrap();
        env.reset(seed);
        env
    }

    fn has(img: &Raster, c: Color) -> bool {
        img.as_bytes().chunks_exact(3).any(|p| p == c.rgb())
    }

    #[test]
    fn rgb_array_has_the_documented_shape_and_shows_the_task() {
        let env = fresh("fixed-obs-nt", 3);
        for size in [MIN_SIZE, 97, 480] {
            let img = rgb_array(&env, size).unwrap();
            // fixed-obs-nt is 4 × 4 m: square.
            assert_eq!((img.width(), img.height()), (size, size));
            assert_eq!(img.shape(), [size, size, 3]);
            assert_eq!(img.as_bytes().len(), size * size * 3);
        }
        let img = rgb_array(&env, 200).unwrap();
        for c in [Color::Floor, Color::Wall, Color::Obstacle, Color::Goal, Color::Robot, Color::Ray]
        {
            assert!(has(&img, c), "{c:?} is drawn");
        }
        // Non-terminal obstacles; no trajectory before the first step.
        assert!(!has(&img, Color::ObstacleTerminal) && !has(&img, Color::Trajectory));
    }

    #[test]
    fn rgb_array_is_deterministic_per_seed() {
        let a = rgb_array(&fresh("fixed-obs-nt", 11), 160).unwrap();
        assert_eq!(a, rgb_array(&fresh("fixed-obs-nt", 11), 160).unwrap());
        assert_ne!(
            a,
            rgb_array(&fresh("fixed-obs-nt", 12), 160).unwrap(),
            "another seed, another start"
        );
    }

    #[test]
    fn rgb_array_refuses_sizes_outside_the_range() {
        let env = fresh("fixed-obs-nt", 0);
        for size in [0, MIN_SIZE - 1, MAX_SIZE + 1] {
            let e = rgb_array(&env, size).unwrap_err();
            assert!(matches!(e, RenderError::Size(s) if s == size), "{e}");
            assert!(e.to_string().contains("16..=4096"), "{e}");
        }
    }

    #[test]
    fn rgb_array_draws_the_first_frame_of_a_recorded_episode() {
        let mut env = crate::make("dynamic-obs-nt").unwrap();
        let mut policy = RandomPolicy::new(env.action_space(), 5);
        let ep = record(&mut env, &mut policy, 5, Some(30)).unwrap();
        assert_eq!(ep.frames.len(), 31);
        assert_eq!(ep.trajectory.len(), 31);
        assert_eq!(ep.frames[30].step, 30);
        let view = View::new(&ep.frames[0].scene, 128);
        let img = rgb_array(&fresh("dynamic-obs-nt", 5), 128).unwrap();
        assert_eq!(img, ep.raster(&view, 0));
        // Later frames keep only what moves; they are drawn with the first frame's obstacles.
        assert!(ep.frames[1..]
            .iter()
            .all(|f| f.scene.boxes.is_empty() && f.scene.moving_from == 0));
    }

    #[test]
    fn record_names_the_step_a_bad_action_fails_at() {
        struct Nan;
        impl crate::Policy for Nan {
            fn act(&mut self, _obs: &[f32]) -> crate::Action<'_> {
                crate::Action::Continuous(&[f32::NAN, 0.0])
            }
        }
        let mut cfg = crate::TaskConfig::load("fixed-obs-nt").unwrap();
        cfg.actions.kind = crate::ActionKind::Continuous;
        let mut env = NavEnv::new(cfg).unwrap();
        let e = record(&mut env, &mut Nan, 0, None).unwrap_err();
        assert!(matches!(e, RenderError::Step { step: 1, source: EnvError::InvalidAction(_) }));
        assert!(e.to_string().starts_with("step 1: invalid action"), "{e}");
    }
}
