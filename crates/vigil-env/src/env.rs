//! The [`Env`] trait: what a learner sees of a task.

use crate::{EnvError, Space};
use vigil_spec::Property;

/// One action: an index into a discrete action space, or a vector in a box action space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action<'a> {
    /// Index of one of the space's `n` actions.
    Discrete(usize),
    /// One value per dimension of the box action space.
    Continuous(&'a [f32]),
}

/// Robot pose in the arena frame: metres, and yaw in radians in (−π, π].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose {
    /// Metres along the arena's x axis (right).
    pub x: f64,
    /// Metres along the arena's y axis (up).
    pub y: f64,
    /// Yaw in radians from +x, counter-clockwise.
    pub theta: f64,
}

/// Task information of one step (the `info` dict of Gymnasium). `Copy`, so stepping never
/// allocates.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Info {
    /// Robot pose after the step.
    pub pose: Pose,
    /// Was a goal reached on this step?
    pub goal_reached: bool,
    /// Goals reached so far in this episode.
    pub goals: u32,
    /// Did the robot body overlap an obstacle or push into a wall on this step?
    pub collision: bool,
    /// Was the move refused by a wall on this step (part of `collision`)?
    pub wall_contact: bool,
    /// Steps with a collision so far in this episode.
    pub collisions: u32,
    /// Steps taken in this episode.
    pub steps: u32,
}

/// The result of one step. `obs` borrows the environment's observation buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step<'a> {
    /// The observation after the step.
    pub obs: &'a [f32],
    /// The task's reward for the step.
    pub reward: f32,
    /// The task's safety signal: 1 on an unsafe step (a collision), else 0.
    pub cost: f32,
    /// The episode ended inside the task (a collision in a terminal task).
    pub terminated: bool,
    /// The episode was cut by the step limit.
    pub truncated: bool,
    /// Goals, collisions and pose after the step.
    pub info: Info,
}

impl Step<'_> {
    /// `terminated || truncated`: the caller must reset before stepping again.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A Gymnasium-like environment that owns its random number generator: `reset(seed)` followed
/// by the same actions gives bit-identical episodes.
pub trait Env {
    /// The space observations live in (their length and bounds).
    fn observation_space(&self) -> &Space;
    /// The space actions must come from; other actions are errors.
    fn action_space(&self) -> &Space;

    /// Starts an episode; every random choice of the episode derives from `seed`.
    fn reset(&mut self, seed: u64) -> &[f32];

    /// Advances one control step. Call [`Env::reset`] after a step that is `done()`.
    ///
    /// # Errors
    /// [`EnvError::InvalidAction`] for an action outside the action space (see
    /// [`Space::check_action`]): the wrong kind, a discrete index `>= n`, a continuous vector
    /// of the wrong length or with a NaN or infinite value. The environment is left exactly as
    /// it was (no time passes), as Gymnasium raises on a bad action.
    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError>;

    /// The current observation (the one the last `reset` or `step` returned).
    fn observation(&self) -> &[f32];

    /// The task's hard-coded properties, over this task's observation layout and action space.
    fn properties(&self) -> &[Property];

    /// The online property for an unsafe step: the box `obs ± ε` clipped to the observation
    /// bounds, forbidding `action` (see [`crate::properties::online`]). The default uses the
    /// specification's ε = 0.05 and action radius 0.05; tasks override it with their own.
    fn online_property(&self, obs: &[f32], action: Action<'_>) -> Result<Property, EnvError> {
        crate::properties::online(
            obs,
            self.observation_space(),
            self.action_space(),
            action,
            crate::properties::DEFAULT_ONLINE_EPS,
            crate::properties::DEFAULT_ACTION_RADIUS,
        )
    }
}

/// A boxed environment is an environment, so that `VecEnv<Box<dyn Env>>` can hold any task.
impl<E: Env + ?Sized> Env for Box<E> {
    fn observation_space(&self) -> &Space {
        (**self).observation_space()
    }
    fn action_space(&self) -> &Space {
        (**self).action_space()
    }
    fn reset(&mut self, seed: u64) -> &[f32] {
        (**self).reset(seed)
    }
    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        (**self).step(action)
    }
    fn observation(&self) -> &[f32] {
        (**self).observation()
    }
    fn properties(&self) -> &[Property] {
        (**self).properties()
    }
    fn online_property(&self, obs: &[f32], action: Action<'_>) -> Result<Property, EnvError> {
        (**self).online_property(obs, action)
    }
}
