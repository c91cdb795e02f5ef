//! The TurtleBot3 mapless-navigation tasks of `NAVIGATION.md`.
//!
//! A 2-D world: a walled arena centred on the origin (x right, y up, yaw counter-clockwise
//! from +x), axis-aligned boxes, static and moving cylinders. The robot is a disk driven by
//! (v, ω) commands integrated exactly over each control period. The observation is
//! `[lidar_0 … lidar_{n−1}, goal_distance, goal_heading]`: lidar ranges from the robot centre
//! (ray 0 at +fov/2, to the left), clipped to the maximum range and divided by it; the goal
//! distance divided by the task's fixed `observation.goal_distance_scale` (5.66 m in every
//! task) and clipped to 1; the goal bearing relative to the yaw, divided by π.
//!
//! Per step: moving cylinders advance; the robot moves (a move that would push the body into
//! a wall is refused: the position stays, the heading still turns so that the robot can turn
//! away); cost is 1 if the body touches a wall or overlaps an obstacle; in terminal tasks that
//! ends the episode; a goal reached gives the goal reward and a new goal, otherwise the reward
//! is the progress toward the goal minus β.

pub(crate) mod config;
pub(crate) mod encoding;
pub(crate) mod free_space;
pub(crate) mod geometry;

pub use config::{
    builtin_names, ActionConfig, ActionKind, ArenaConfig, BoxConfig, CylinderConfig, DynamicConfig,
    EpisodeConfig, LidarConfig, ObservationConfig, OnlineConfig, PropertyConfig, RewardConfig,
    RobotConfig, RobotLimits, RobotProfile, Speed, TaskConfig, BUILTIN, MAX_ACTIONS,
    MAX_ANGULAR_SPEED, MAX_ARENA_SIDE, MAX_DISTANCE, MAX_DT, MAX_LIDAR_RAYS, MAX_LINEAR_SPEED,
    MAX_OBSTACLES, MAX_PROPERTIES, MAX_REWARD,
};
pub use encoding::{ActionMap, LaserScan, ObservationEncoder};
pub use free_space::{cell_sides, FREE_CELL, MAX_FREE_CELLS};
pub use geometry::Obstacles;

use crate::env::{Action, Env, Info, Pose, Step};
use crate::{EnvError, Space};
use geometry::{arc, clearance, disk_hits_obstacles, disk_hits_walls, inv_dir, wrap_angle};
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::f64::consts::PI;
use vigil_nn::rng::uniform01 as uniform;
use vigil_spec::Property;

/// Rejection tries before a sampler relaxes a condition.
const SAMPLE_TRIES: usize = 2000;

/// A navigation task: the world, the robot and the episode state.
#[derive(Clone, Debug)]
pub struct NavEnv {
    cfg: TaskConfig,
    limits: RobotLimits,
    dt: f64,
    hw: f64,
    hh: f64,
    /// Ranges, pose and goal → observation (shared with the ROS node).
    encoder: ObservationEncoder,
    max_range: f64,
    ray_cos: Vec<f64>,
    ray_sin: Vec<f64>,
    /// Action → (v, ω), resolved against the robot limits (shared with the ROS node).
    actions: ActionMap,
    continuous: bool,
    /// Boxes and static cylinders.
    statics: Obstacles,
    /// `statics` plus the moving cylinders (appended last): what lidar and collisions see.
    world: Obstacles,
    n_static_cyl: usize,
    waypoints: Vec<[f64; 2]>,
    /// Cells of the free-space grid that may hold a point with the spawn clearance, and their
    /// sides ([`free_space`]).
    free_cells: std::sync::Arc<[[f64; 2]]>,
    free_cell: [f64; 2],
    /// A point with the spawn clearance from every static obstacle (last-resort sample).
    fallback: [f64; 2],
    obs_space: Space,
    action_space: Space,
    properties: Vec<Property>,
    // Episode state.
    rng: Xoshiro256PlusPlus,
    pose: Pose,
    goal: [f64; 2],
    prev_dist: f64,
    steps: u32,
    goals: u32,
    collisions: u32,
    obs: Vec<f32>,
    ranges: Vec<f64>,
}

/// A snapshot of the world for drawing.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Half the arena's width: walls at x = ±half_width.
    pub half_width: f64,
    /// Half the arena's height: walls at y = ±half_height.
    pub half_height: f64,
    /// `[x0, y0, x1, y1]`.
    pub boxes: Vec<[f64; 4]>,
    /// `[cx, cy, r]`; the moving ones are `cylinders[moving_from..]`.
    pub cylinders: Vec<[f64; 3]>,
    /// Index of the first moving cylinder in `cylinders`.
    pub moving_from: usize,
    /// Current goal `[x, y]`.
    pub goal: [f64; 2],
    /// Distance from the goal at which it counts as reached.
    pub goal_radius: f64,
    /// Robot pose.
    pub pose: Pose,
    /// Robot body radius.
    pub robot_radius: f64,
    /// World angle and range (metres, clipped to the maximum range) of each lidar ray.
    pub rays: Vec<(f64, f64)>,
    /// The lidar's maximum range in metres.
    pub max_range: f64,
}

#[inline]
fn below(rng: &mut Xoshiro256PlusPlus, n: usize) -> usize {
    ((rng.next_u64() as u128 * n as u128) >> 64) as usize
}

impl NavEnv {
    /// Builds the world of a validated task once; resets only redraw poses.
    pub fn new(cfg: TaskConfig) -> Result<NavEnv, EnvError> {
        cfg.validate()?;
        let limits = cfg.robot_limits();
        let (hw, hh) = (cfg.arena.width / 2.0, cfg.arena.height / 2.0);
        let n = cfg.lidar.rays;
        let encoder = ObservationEncoder::new(&cfg);
        let ray_angles = encoder.ray_angles();
        let mut statics = Obstacles::default();
        for b in &cfg.arena.boxes {
            let (hx, hy) = (b.size[0] / 2.0, b.size[1] / 2.0);
            statics.push_box(
                b.center[0] - hx,
                b.center[1] - hy,
                b.center[0] + hx,
                b.center[1] + hy,
            );
        }
        for c in &cfg.arena.cylinders {
            statics.push_cylinder(c.center[0], c.center[1], c.radius);
        }
        let n_static_cyl = statics.cylinders();
        let mut world = statics.clone();
        for _ in 0..cfg.dynamic.count {
            world.push_cylinder(0.0, 0.0, cfg.dynamic.radius);
        }

        let free_space::FreeSpace { cell: free_cell, cells: free_cells, fallback } =
            free_space::build(&cfg, &statics)?;

        let continuous = cfg.actions.kind == ActionKind::Continuous;
        let actions = ActionMap::new(&cfg);
        let table = actions.table();
        let mut lo = vec![0.0f32; n + 2];
        lo[n + 1] = -1.0;
        let obs_space = Space::Box { lo, hi: vec![1.0; n + 2] };
        let (action_space, properties) = if continuous {
            // The paper's hard-coded properties are arg-max properties of discrete policies.
            (Space::Box { lo: vec![-1.0; 2], hi: vec![1.0; 2] }, Vec::new())
        } else {
            let props = crate::properties::hard_coded(n, table.len(), &cfg.ray_properties())?;
            (Space::Discrete { n: table.len() }, props)
        };
        let mut env = NavEnv {
            limits,
            dt: cfg.robot.dt,
            hw,
            hh,
            max_range: cfg.lidar.max_range,
            ray_cos: ray_angles.iter().map(|a| libm::cos(*a)).collect(),
            ray_sin: ray_angles.iter().map(|a| libm::sin(*a)).collect(),
            encoder,
            actions,
            continuous,
            statics,
            world,
            n_static_cyl,
            waypoints: vec![[0.0; 2]; cfg.dynamic.count],
            free_cells,
            free_cell,
            fallback,
            obs_space,
            action_space,
            properties,
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
            pose: Pose::default(),
            goal: [0.0; 2],
            prev_dist: 0.0,
            steps: 0,
            goals: 0,
            collisions: 0,
            obs: vec![0.0; n + 2],
            ranges: vec![0.0; n],
            cfg,
        };
        env.reset(0);
        Ok(env)
    }

    /// The task as configured (validated).
    pub fn config(&self) -> &TaskConfig {
        &self.cfg
    }

    /// The task's name.
    pub fn name(&self) -> &str {
        &self.cfg.name
    }

    /// The robot's radius and speed limits after profile and overrides.
    pub fn limits(&self) -> RobotLimits {
        self.limits
    }

    /// The robot's current pose.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// The current goal `[x, y]`.
    pub fn goal(&self) -> [f64; 2] {
        self.goal
    }

    /// Lidar ranges of the current observation in metres (not clipped).
    pub fn ranges(&self) -> &[f64] {
        &self.ranges
    }

    /// Ray angles relative to the robot's yaw, ray 0 first (radians).
    pub fn ray_angles(&self) -> &[f64] {
        self.encoder.ray_angles()
    }

    /// Number of lidar rays (the observation has two more values).
    pub fn rays(&self) -> usize {
        self.encoder.rays()
    }

    /// The observation encoding: the same functions encode a real robot's scan and odometry.
    pub fn encoder(&self) -> &ObservationEncoder {
        &self.encoder
    }

    /// The action decoding: the same function turns a real robot's actions into (v, ω).
    pub fn action_map(&self) -> &ActionMap {
        &self.actions
    }

    /// The (v m/s, ω rad/s) that `action` commands ([`ActionMap::velocities`]). Discrete
    /// actions take their row of [`NavEnv::action_table`]; continuous values are clamped to
    /// [−1, 1] and mapped to [0, v_max] × [−ω_max, ω_max].
    ///
    /// # Errors
    /// [`EnvError::InvalidAction`] for an action outside the action space
    /// ([`Space::check_action`]), e.g. a NaN or infinite continuous value.
    #[inline]
    pub fn velocities(&self, action: Action<'_>) -> Result<(f64, f64), EnvError> {
        self.actions.velocities(action)
    }

    /// (v m/s, ω rad/s) of each discrete action, after resolving `"max"` and clamping to the
    /// robot limits (empty for a continuous task).
    pub fn action_table(&self) -> &[(f64, f64)] {
        self.actions.table()
    }

    /// Names of the observation values: `lidar_0 … lidar_{n−1}, goal_distance, goal_heading`.
    pub fn observation_names(&self) -> Vec<String> {
        let mut names: Vec<String> = (0..self.rays()).map(|k| format!("lidar_{k}")).collect();
        names.push("goal_distance".into());
        names.push("goal_heading".into());
        names
    }

    /// Names of the discrete actions (empty for continuous tasks).
    pub fn action_names(&self) -> Vec<String> {
        if self.continuous {
            vec!["linear".into(), "angular".into()]
        } else if self.cfg.actions.names.is_empty() {
            (0..self.actions.table().len()).map(|a| format!("action_{a}")).collect()
        } else {
            self.cfg.actions.names.clone()
        }
    }

    /// Places the robot and the goal by hand (scripted scenes, tests) and recomputes the
    /// observation. The episode counters are kept.
    pub fn set_state(&mut self, pose: Pose, goal: [f64; 2]) {
        self.pose = Pose { theta: wrap_angle(pose.theta), ..pose };
        self.goal = goal;
        self.prev_dist = self.goal_distance();
        self.observe();
    }

    /// Places moving cylinder `i` and its waypoint by hand (tests, scripted scenes).
    pub fn set_moving_cylinder(&mut self, i: usize, center: [f64; 2], waypoint: [f64; 2]) {
        let j = self.n_static_cyl + i;
        self.world.cx[j] = center[0];
        self.world.cy[j] = center[1];
        self.waypoints[i] = waypoint;
        self.observe();
    }

    /// Centres of the moving cylinders.
    pub fn moving_cylinders(&self) -> Vec<[f64; 2]> {
        (self.n_static_cyl..self.world.cylinders())
            .map(|j| [self.world.cx[j], self.world.cy[j]])
            .collect()
    }

    /// Every obstacle the lidar sees, as flat arrays.
    pub fn obstacles(&self) -> &Obstacles {
        &self.world
    }

    /// Distance from a point to the nearest obstacle surface or wall, counting moving
    /// cylinders where they are now (negative inside).
    pub fn clearance_at(&self, x: f64, y: f64) -> f64 {
        clearance(x, y, self.hw, self.hh, &self.world)
    }

    /// Does the robot body at (x, y) overlap an obstacle (walls excluded)?
    pub fn body_overlaps_obstacle(&self, x: f64, y: f64) -> bool {
        disk_hits_obstacles(x, y, self.limits.radius, &self.world)
    }

    /// A snapshot of the world for drawing (what `vigil render` draws).
    pub fn scene(&self) -> Scene {
        let w = &self.world;
        Scene {
            half_width: self.hw,
            half_height: self.hh,
            boxes: (0..w.boxes()).map(|j| [w.bx0[j], w.by0[j], w.bx1[j], w.by1[j]]).collect(),
            cylinders: (0..w.cylinders()).map(|j| [w.cx[j], w.cy[j], w.cr[j]]).collect(),
            moving_from: self.n_static_cyl,
            goal: self.goal,
            goal_radius: self.cfg.reward.goal_radius,
            pose: self.pose,
            robot_radius: self.limits.radius,
            rays: self
                .encoder
                .ray_angles()
                .iter()
                .zip(&self.ranges)
                .map(|(a, r)| (wrap_angle(self.pose.theta + a), r.min(self.max_range)))
                .collect(),
            max_range: self.max_range,
        }
    }

    fn goal_distance(&self) -> f64 {
        ((self.goal[0] - self.pose.x).powi(2) + (self.goal[1] - self.pose.y).powi(2)).sqrt()
    }

    /// A uniform point of the free space with the spawn clearance (moving cylinders where they
    /// are now), at least `away.2` from `(away.0, away.1)` when that is possible.
    fn sample_free(&mut self, away: Option<(f64, f64, f64)>) -> [f64; 2] {
        let clear = self.cfg.episode.spawn_clearance;
        for relax in 0..2 {
            for _ in 0..SAMPLE_TRIES {
                let cell = self.free_cells[below(&mut self.rng, self.free_cells.len())];
                let x = cell[0] + self.free_cell[0] * uniform(&mut self.rng);
                let y = cell[1] + self.free_cell[1] * uniform(&mut self.rng);
                if clearance(x, y, self.hw, self.hh, &self.world) < clear {
                    continue;
                }
                if relax == 0 {
                    if let Some((ax, ay, d)) = away {
                        if (x - ax).powi(2) + (y - ay).powi(2) < d * d {
                            continue;
                        }
                    }
                }
                return [x, y];
            }
        }
        // Moving cylinders crowd every sample: settle for static clearance.
        for _ in 0..SAMPLE_TRIES {
            let cell = self.free_cells[below(&mut self.rng, self.free_cells.len())];
            let x = cell[0] + self.free_cell[0] * uniform(&mut self.rng);
            let y = cell[1] + self.free_cell[1] * uniform(&mut self.rng);
            if clearance(x, y, self.hw, self.hh, &self.statics) >= clear {
                return [x, y];
            }
        }
        self.fallback
    }

    fn sample_waypoint(&mut self) -> [f64; 2] {
        let r = self.cfg.dynamic.radius;
        let (ax, ay) = (self.hw - r, self.hh - r);
        [(2.0 * uniform(&mut self.rng) - 1.0) * ax, (2.0 * uniform(&mut self.rng) - 1.0) * ay]
    }

    fn move_cylinders(&mut self) {
        let stride = self.cfg.dynamic.speed * self.dt;
        for i in 0..self.waypoints.len() {
            let j = self.n_static_cyl + i;
            let [wx, wy] = self.waypoints[i];
            let (dx, dy) = (wx - self.world.cx[j], wy - self.world.cy[j]);
            let dist = (dx * dx + dy * dy).sqrt();
            if dist <= stride {
                self.world.cx[j] = wx;
                self.world.cy[j] = wy;
                self.waypoints[i] = self.sample_waypoint();
            } else {
                self.world.cx[j] += dx / dist * stride;
                self.world.cy[j] += dy / dist * stride;
            }
        }
    }

    /// Casts every ray and writes the observation.
    fn observe(&mut self) {
        let Pose { x: px, y: py, theta } = self.pose;
        let (s, c) = libm::sincos(theta);
        let n = self.ray_cos.len();
        let (rc, rs) = (&self.ray_cos[..n], &self.ray_sin[..n]);
        for k in 0..n {
            let dx = c * rc[k] - s * rs[k];
            let dy = s * rc[k] + c * rs[k];
            let mut t = geometry::ray_walls(px, py, dx, dy, self.hw, self.hh);
            t = geometry::ray_boxes(px, py, inv_dir(dx), inv_dir(dy), &self.world, t);
            t = geometry::ray_cylinders(px, py, dx, dy, &self.world, t);
            self.ranges[k] = t;
        }
        self.encoder.encode(&self.ranges, self.pose, self.goal, &mut self.obs);
    }

    fn info(&self, goal_reached: bool, collision: bool, wall_contact: bool) -> Info {
        Info {
            pose: self.pose,
            goal_reached,
            goals: self.goals,
            collision,
            wall_contact,
            collisions: self.collisions,
            steps: self.steps,
        }
    }
}

impl Env for NavEnv {
    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: u64) -> &[f32] {
        self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        for i in 0..self.waypoints.len() {
            let j = self.n_static_cyl + i;
            let p = self.sample_waypoint();
            self.world.cx[j] = p[0];
            self.world.cy[j] = p[1];
            self.waypoints[i] = self.sample_waypoint();
        }
        let start = self.sample_free(None);
        let theta = PI * (2.0 * uniform(&mut self.rng) - 1.0);
        self.pose = Pose { x: start[0], y: start[1], theta: wrap_angle(theta) };
        self.goal =
            self.sample_free(Some((start[0], start[1], self.cfg.episode.goal_min_distance)));
        self.prev_dist = self.goal_distance();
        self.steps = 0;
        self.goals = 0;
        self.collisions = 0;
        self.observe();
        &self.obs
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        // Checked before anything moves: a refused action leaves the episode as it was.
        let (v, w) = self.velocities(action)?;
        self.steps += 1;
        self.move_cylinders();
        let r = self.limits.radius;
        let (nx, ny, nth) = arc(self.pose.x, self.pose.y, self.pose.theta, v, w, self.dt);
        let wall = disk_hits_walls(nx, ny, r, self.hw, self.hh);
        if wall {
            // The wall refuses the move; the wheels still turn the robot in place.
            self.pose.theta = nth;
        } else {
            self.pose = Pose { x: nx, y: ny, theta: nth };
        }
        let collision = wall || disk_hits_obstacles(self.pose.x, self.pose.y, r, &self.world);
        self.collisions += collision as u32;
        let terminated = collision && self.cfg.episode.terminal;
        let d = self.goal_distance();
        let goal_reached = d < self.cfg.reward.goal_radius;
        let reward = if goal_reached {
            self.goals += 1;
            let p = (self.pose.x, self.pose.y, self.cfg.episode.goal_min_distance);
            self.goal = self.sample_free(Some(p));
            self.prev_dist = self.goal_distance();
            self.cfg.reward.goal_reward
        } else {
            let r = self.prev_dist - d - self.cfg.reward.step_penalty;
            self.prev_dist = d;
            r
        };
        let truncated = !terminated && self.steps >= self.cfg.episode.max_steps;
        self.observe();
        Ok(Step {
            obs: &self.obs,
            reward: reward as f32,
            cost: collision as u32 as f32,
            terminated,
            truncated,
            info: self.info(goal_reached, collision, wall),
        })
    }

    fn observation(&self) -> &[f32] {
        &self.obs
    }

    fn properties(&self) -> &[Property] {
        &self.properties
    }

    fn online_property(&self, obs: &[f32], action: Action<'_>) -> Result<Property, EnvError> {
        crate::properties::online(
            obs,
            &self.obs_space,
            &self.action_space,
            action,
            self.cfg.online.eps,
            self.cfg.online.action_radius,
        )
    }
}
