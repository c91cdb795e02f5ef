//! Task configuration: one TOML file per task. Every value `NAVIGATION.md` leaves open is a
//! named field here; omitted fields take the specification's values.

use crate::properties::RayProperty;
use crate::EnvError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The shipped tasks, embedded so that the names work from any directory.
pub const BUILTIN: [(&str, &str); 5] = [
    ("fixed-obs-t", include_str!("../../tasks/fixed-obs-t.toml")),
    ("fixed-obs-nt", include_str!("../../tasks/fixed-obs-nt.toml")),
    ("dynamic-obs-t", include_str!("../../tasks/dynamic-obs-t.toml")),
    ("dynamic-obs-nt", include_str!("../../tasks/dynamic-obs-nt.toml")),
    ("evaluation-nt", include_str!("../../tasks/evaluation-nt.toml")),
];

/// Most lidar rays a task may have (`lidar.rays`): 1024, about three times the LDS-01's 360.
/// Every step casts every ray against every obstacle, and every property box has one bound per
/// ray, so the count is bounded before anything is allocated for it.
pub const MAX_LIDAR_RAYS: usize = 1024;

/// Most obstacles a task may have: boxes, static cylinders and moving cylinders
/// (`dynamic.count`) together, 1024. A step casts every ray against every obstacle: at both
/// limits about a million ray tests (a millisecond) per step.
pub const MAX_OBSTACLES: usize = 1024;

/// Longest arena side (`arena.width`, `arena.height`): 10⁶ m. Arenas of any size up to it work
/// (starts and goals are drawn from a grid of at most 2¹⁶ cells whatever the area); f64
/// positions still resolve 10⁻¹⁰ m at the far wall, far below the smallest move of a step.
pub const MAX_ARENA_SIDE: f64 = 1e6;

/// Most discrete actions (`actions.table`): 64. A hard-coded property forbidding `k` actions
/// compiles to `k · (n − 1)` rows of `n` coefficients for `n` actions.
pub const MAX_ACTIONS: usize = 64;

/// Most hard-coded properties (`[[properties]]`): 64. Each one is checked on every step of
/// training with the violation penalty.
pub const MAX_PROPERTIES: usize = 64;
/// The longest control period, seconds: a robot integrated over minutes per step is no
/// longer a control loop (and `dt = 1e308` overflows every position to NaN).
pub const MAX_DT: f64 = 60.0;
/// The fastest linear speed of the robot or of a moving cylinder, m/s.
pub const MAX_LINEAR_SPEED: f64 = 100.0;
/// The fastest turn rate, rad/s.
pub const MAX_ANGULAR_SPEED: f64 = 1000.0;
/// The longest lidar range and goal-distance scale, m (twice the largest arena side).
pub const MAX_DISTANCE: f64 = 2.0 * MAX_ARENA_SIDE;
/// The largest |reward| of one step (goal reward, step penalty), so returns stay finite.
pub const MAX_REWARD: f64 = 1e6;

/// Names of the built-in tasks.
pub fn builtin_names() -> Vec<String> {
    BUILTIN.iter().map(|(n, _)| n.to_string()).collect()
}

/// A navigation task, as written in its TOML file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Task name (`fixed-obs-nt`, …): how `vigil` commands and run directories refer to it.
    pub name: String,
    /// Free text shown by `vigil envs`.
    #[serde(default)]
    pub description: String,
    /// The robot: profile, speed limits, control period.
    #[serde(default)]
    pub robot: RobotConfig,
    /// The lidar: ray count, field of view, range.
    #[serde(default)]
    pub lidar: LidarConfig,
    /// How the observation is scaled.
    #[serde(default)]
    pub observation: ObservationConfig,
    /// Discrete action table or continuous actions.
    #[serde(default)]
    pub actions: ActionConfig,
    /// Goal and step rewards.
    #[serde(default)]
    pub reward: RewardConfig,
    /// Episode length, terminal collisions, spawn rules.
    #[serde(default)]
    pub episode: EpisodeConfig,
    /// The walled arena and its static obstacles.
    pub arena: ArenaConfig,
    /// Moving cylinders.
    #[serde(default)]
    pub dynamic: DynamicConfig,
    /// The hard-coded properties (default: the paper's `p_forward`, `p_left`, `p_right`).
    #[serde(default = "default_properties")]
    pub properties: Vec<PropertyConfig>,
    /// Sizes of the online properties built around unsafe states.
    #[serde(default)]
    pub online: OnlineConfig,
    /// Where the config came from (`task fixed-obs-nt` or a file path), for error messages.
    #[serde(skip)]
    pub origin: String,
}

/// TurtleBot3 model whose limits are used unless overridden.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RobotProfile {
    /// 0.22 m/s, 2.84 rad/s, radius 0.105 m.
    #[default]
    Burger,
    /// 0.26 m/s, 1.82 rad/s, radius 0.22 m.
    WafflePi,
}

impl RobotProfile {
    /// (max linear speed m/s, max angular speed rad/s, body radius m).
    pub fn limits(self) -> (f64, f64, f64) {
        match self {
            RobotProfile::Burger => (0.22, 2.84, 0.105),
            RobotProfile::WafflePi => (0.26, 1.82, 0.22),
        }
    }
}

/// The robot of a task: a TurtleBot3 profile with optional overrides.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// The TurtleBot3 model whose limits apply unless overridden.
    #[serde(default)]
    pub profile: RobotProfile,
    /// Overrides of the profile's values.
    pub radius: Option<f64>,
    /// Override of the profile's maximum linear speed (m/s).
    pub max_linear_speed: Option<f64>,
    /// Override of the profile's maximum angular speed (rad/s).
    pub max_angular_speed: Option<f64>,
    /// Control period in seconds (ours: 0.1 s, 10 Hz).
    #[serde(default = "d_dt")]
    pub dt: f64,
    /// Free distance beyond the body, in metres, that the robot needs to turn away at full
    /// speed: the hard-coded properties fire when a ray reads at most `radius + turn_margin`
    /// from the centre (spec: 0.07 m, the paper's 0.175 m minus the Burger's 0.105 m radius).
    /// See [`TaskConfig::property_threshold`].
    #[serde(default = "d_turn_margin")]
    pub turn_margin: f64,
}

/// The simulated laser scanner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarConfig {
    /// Number of rays, evenly spaced from +fov/2 (left, x0) to −fov/2 (right).
    #[serde(default = "d_rays")]
    pub rays: usize,
    /// Field of view in degrees, centred on the heading.
    #[serde(default = "d_fov")]
    pub fov_deg: f64,
    /// Ranges are clipped to this and divided by it (LDS-01: 3.5 m).
    #[serde(default = "d_range")]
    pub max_range: f64,
}

/// How the goal is observed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationConfig {
    /// The goal distance input is `distance / goal_distance_scale`, clipped to [0, 1]. The same
    /// in every task (spec: 5.66 m, the diagonal of the 4 × 4 m training arena), so that a
    /// distance reads the same in training, in evaluation and on a robot.
    #[serde(default = "d_goal_scale")]
    pub goal_distance_scale: f64,
}

/// Whether the policy picks from the action table or outputs (v, ω).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ActionKind {
    /// An index into [`ActionConfig::table`].
    #[default]
    Discrete,
    /// (v, ω) given in [−1, 1]², mapped to [0, v_max] × [−ω_max, ω_max].
    Continuous,
}

/// The action space of a task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionConfig {
    /// Discrete (the table) or continuous.
    #[serde(default)]
    pub kind: ActionKind,
    /// (v m/s, ω rad/s) of each discrete action: numbers are clamped to the robot's limits,
    /// `"max"` / `"-max"` are the limits themselves (the forward action drives at the
    /// profile's full speed: 0.22 m/s for the Burger, 0.26 m/s for the Waffle Pi).
    #[serde(default = "d_table", deserialize_with = "pairs")]
    pub table: Vec<[Speed; 2]>,
    /// A name per discrete action (for listings and model metadata).
    #[serde(default = "d_names")]
    pub names: Vec<String>,
}

/// The reward of a task: progress toward the goal minus β, a bonus at the goal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardConfig {
    /// A goal is reached when the robot centre is closer than this (ours: 0.15 m).
    #[serde(default = "d_goal_radius")]
    pub goal_radius: f64,
    /// Reward of a step that reaches the goal (paper: 1).
    #[serde(default = "d_one")]
    pub goal_reward: f64,
    /// β in r = (d_{t−1} − d_t) − β (ours: 0.005).
    #[serde(default = "d_beta")]
    pub step_penalty: f64,
}

/// How episodes start and end.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeConfig {
    /// Truncation (paper: 500 steps).
    #[serde(default = "d_max_steps")]
    pub max_steps: u32,
    /// Terminal (T) task: any collision ends the episode.
    #[serde(default)]
    pub terminal: bool,
    /// Start pose and goals keep at least this distance from every obstacle surface and wall
    /// (ours: 0.3 m).
    #[serde(default = "d_clearance")]
    pub spawn_clearance: f64,
    /// A new goal is drawn at least this far from the robot when the free space allows it
    /// (ours: 1.0 m), so that a goal is never reached the moment it appears.
    #[serde(default = "d_goal_min")]
    pub goal_min_distance: f64,
}

/// The walled arena and its static obstacles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArenaConfig {
    /// Arena extent in metres, centred on the origin; walls bound it.
    pub width: f64,
    /// Arena extent along y, in metres.
    pub height: f64,
    /// Axis-aligned box obstacles.
    #[serde(default)]
    pub boxes: Vec<BoxConfig>,
    /// Static cylinder obstacles.
    #[serde(default)]
    pub cylinders: Vec<CylinderConfig>,
}

/// An axis-aligned box obstacle (a "parallelepiped" seen from above).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxConfig {
    /// Centre `[x, y]` in metres.
    #[serde(deserialize_with = "pair")]
    pub center: [f64; 2],
    /// Extent `[width, height]` in metres.
    #[serde(deserialize_with = "pair")]
    pub size: [f64; 2],
}

/// A static cylinder obstacle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderConfig {
    /// Centre `[x, y]` in metres.
    #[serde(deserialize_with = "pair")]
    pub center: [f64; 2],
    /// Radius in metres.
    pub radius: f64,
}

/// Moving cylinders: each heads at constant speed to a random waypoint and draws a new one on
/// arrival. They pass through boxes and the robot (they do not react), and may cross the goal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DynamicConfig {
    /// Number of moving cylinders (0: none).
    #[serde(default)]
    pub count: usize,
    /// Ours: 0.15 m.
    #[serde(default = "d_dyn_radius")]
    pub radius: f64,
    /// Ours: 0.1 m/s.
    #[serde(default = "d_dyn_speed")]
    pub speed: f64,
}

/// A hard-coded property: `ray` reads at most `threshold`, the arg-max must not be in
/// `forbidden`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PropertyConfig {
    /// Property name (`p_forward`, …), as reports and online properties refer to it.
    pub name: String,
    /// The lidar ray whose reading activates the property.
    pub ray: usize,
    /// Normalised lidar threshold; omitted, it is the robot's
    /// [`TaskConfig::property_threshold`] (0.05 for the Burger, 0.083 for the Waffle Pi).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub threshold: Option<f64>,
    /// Discrete actions the arg-max must not be while the property is active.
    pub forbidden: Vec<usize>,
}

/// One speed of the discrete action table: a number (m/s or rad/s; clamped to the robot's
/// limits), or, written `"max"` / `"-max"` in TOML, the robot's limit itself.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Speed {
    /// A speed in m/s or rad/s (clamped to the robot's limit).
    Value(f64),
    /// The robot's limit on this axis (`"max"`).
    Max,
    /// Minus the robot's limit (`"-max"`).
    NegMax,
}

impl Speed {
    /// The speed for a robot whose limit (on this axis) is `limit`.
    pub fn resolve(self, limit: f64) -> f64 {
        match self {
            Speed::Value(v) => v.clamp(-limit, limit),
            Speed::Max => limit,
            Speed::NegMax => -limit,
        }
    }
}

impl From<f64> for Speed {
    fn from(v: f64) -> Speed {
        Speed::Value(v)
    }
}

impl Serialize for Speed {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Speed::Value(v) => s.serialize_f64(*v),
            Speed::Max => s.serialize_str("max"),
            Speed::NegMax => s.serialize_str("-max"),
        }
    }
}

impl<'de> Deserialize<'de> for Speed {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Speed, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = Speed;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number, \"max\" or \"-max\"")
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Speed, E> {
                Ok(Speed::Value(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Speed, E> {
                Ok(Speed::Value(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Speed, E> {
                Ok(Speed::Value(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Speed, E> {
                match v {
                    "max" => Ok(Speed::Max),
                    "-max" => Ok(Speed::NegMax),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// The online property (paper): box s ± eps, forbidding the action taken.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnlineConfig {
    /// Ours: 0.05 per input.
    #[serde(default = "d_eps")]
    pub eps: f64,
    /// Continuous actions: outputs within this of the action taken are unsafe (0.05).
    #[serde(default = "d_eps")]
    pub action_radius: f64,
}

/// Exactly two values `[a, b]`: serde's arrays ignore extra elements, so `[1, 2, 3]` would
/// silently read as `[1, 2]`.
struct Pair<T>([T; 2]);

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Pair<T> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor<T>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>> serde::de::Visitor<'de> for Visitor<T> {
            type Value = Pair<T>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an array of exactly 2 values")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Pair<T>, A::Error> {
                use serde::de::Error;
                let a = seq.next_element()?.ok_or_else(|| A::Error::invalid_length(0, &self))?;
                let b = seq.next_element()?.ok_or_else(|| A::Error::invalid_length(1, &self))?;
                let mut n = 2;
                while seq.next_element::<serde::de::IgnoredAny>()?.is_some() {
                    n += 1;
                }
                if n != 2 {
                    return Err(A::Error::invalid_length(n, &self));
                }
                Ok(Pair([a, b]))
            }
        }
        d.deserialize_seq(Visitor(std::marker::PhantomData))
    }
}

fn pair<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    Pair::deserialize(d).map(|p| p.0)
}

fn pairs<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<[Speed; 2]>, D::Error> {
    Vec::<Pair<Speed>>::deserialize(d).map(|v| v.into_iter().map(|p| p.0).collect())
}

fn d_dt() -> f64 {
    0.1
}
fn d_rays() -> usize {
    11
}
fn d_fov() -> f64 {
    180.0
}
fn d_range() -> f64 {
    3.5
}
fn d_turn_margin() -> f64 {
    0.07
}
fn d_goal_scale() -> f64 {
    5.66
}
fn d_table() -> Vec<[Speed; 2]> {
    let v = |v: f64, w: f64| [Speed::Value(v), Speed::Value(w)];
    vec![
        v(0.06, 2.0),
        v(0.12, 1.0),
        v(0.12, -1.0),
        v(0.06, -2.0),
        [Speed::Max, Speed::Value(0.0)],
        v(0.0, 0.0),
    ]
}
fn d_names() -> Vec<String> {
    ["hard_left", "left", "right", "hard_right", "forward", "stop"].map(String::from).to_vec()
}
fn d_goal_radius() -> f64 {
    0.15
}
fn d_one() -> f64 {
    1.0
}
fn d_beta() -> f64 {
    0.005
}
fn d_max_steps() -> u32 {
    500
}
fn d_clearance() -> f64 {
    0.3
}
fn d_goal_min() -> f64 {
    1.0
}
fn d_dyn_radius() -> f64 {
    0.15
}
fn d_dyn_speed() -> f64 {
    0.1
}
fn d_eps() -> f64 {
    0.05
}
fn default_properties() -> Vec<PropertyConfig> {
    // The threshold is left to the robot profile.
    crate::properties::PAPER_PROPERTIES
        .iter()
        .map(|(name, ray, forbidden)| PropertyConfig {
            name: name.to_string(),
            ray: *ray,
            threshold: None,
            forbidden: forbidden.to_vec(),
        })
        .collect()
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            profile: RobotProfile::Burger,
            radius: None,
            max_linear_speed: None,
            max_angular_speed: None,
            dt: d_dt(),
            turn_margin: d_turn_margin(),
        }
    }
}
impl Default for ObservationConfig {
    fn default() -> Self {
        ObservationConfig { goal_distance_scale: d_goal_scale() }
    }
}
impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig { rays: d_rays(), fov_deg: d_fov(), max_range: d_range() }
    }
}
impl Default for ActionConfig {
    fn default() -> Self {
        ActionConfig { kind: ActionKind::Discrete, table: d_table(), names: d_names() }
    }
}
impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig { goal_radius: d_goal_radius(), goal_reward: d_one(), step_penalty: d_beta() }
    }
}
impl Default for EpisodeConfig {
    fn default() -> Self {
        EpisodeConfig {
            max_steps: d_max_steps(),
            terminal: false,
            spawn_clearance: d_clearance(),
            goal_min_distance: d_goal_min(),
        }
    }
}
impl Default for DynamicConfig {
    fn default() -> Self {
        DynamicConfig { count: 0, radius: d_dyn_radius(), speed: d_dyn_speed() }
    }
}
impl Default for OnlineConfig {
    fn default() -> Self {
        OnlineConfig { eps: d_eps(), action_radius: d_eps() }
    }
}

/// Robot values after applying the profile and the overrides.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotLimits {
    /// Body radius in metres.
    pub radius: f64,
    /// Maximum forward speed in m/s.
    pub max_linear_speed: f64,
    /// Maximum turn rate in rad/s.
    pub max_angular_speed: f64,
}

impl TaskConfig {
    /// A built-in task by name.
    pub fn builtin(name: &str) -> Result<TaskConfig, EnvError> {
        let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == name) else {
            return Err(EnvError::UnknownTask { name: name.to_string(), valid: builtin_names() });
        };
        Self::from_toml_str(text, &format!("task `{name}`"))
    }

    /// A task from a TOML file.
    pub fn from_path(path: &Path) -> Result<TaskConfig, EnvError> {
        let text = vigil_nn::read_text_limited(path, vigil_nn::CONFIG_LIMIT)
            .map_err(|source| EnvError::Io { path: path.to_path_buf(), source })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// A built-in name, or a path when the argument ends in `.toml` or names an existing file.
    pub fn load(name_or_path: &str) -> Result<TaskConfig, EnvError> {
        let path = Path::new(name_or_path);
        if name_or_path.ends_with(".toml") || (path.is_file() && !is_builtin(name_or_path)) {
            Self::from_path(path)
        } else {
            Self::builtin(name_or_path)
        }
    }

    /// Parses and validates a task; `origin` names the source in error messages. A UTF-8
    /// byte-order mark is skipped. Every error is one line: the origin, `line:column` where the
    /// file says it, the key (`arena.boxes[0].size`) and what was expected.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<TaskConfig, EnvError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut cfg: TaskConfig =
            toml::from_str(text).map_err(|e| locate::parse_error(text, origin, &e))?;
        cfg.origin = origin.to_string();
        cfg.validate().map_err(|e| locate::config_error(text, e))?;
        Ok(cfg)
    }

    /// The task as TOML (without comments), e.g. to record the resolved config of a run.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    fn err(&self, field: impl Into<String>, message: impl Into<String>) -> EnvError {
        EnvError::Config {
            origin: if self.origin.is_empty() { self.name.clone() } else { self.origin.clone() },
            line: 0,
            column: 0,
            field: field.into(),
            message: message.into(),
        }
    }

    /// Robot limits after applying the profile and overrides.
    pub fn robot_limits(&self) -> RobotLimits {
        let (v, w, r) = self.robot.profile.limits();
        RobotLimits {
            radius: self.robot.radius.unwrap_or(r),
            max_linear_speed: self.robot.max_linear_speed.unwrap_or(v),
            max_angular_speed: self.robot.max_angular_speed.unwrap_or(w),
        }
    }

    /// The lidar threshold of the hard-coded properties that give none of their own:
    /// `(radius + robot.turn_margin) / lidar.max_range` ([`crate::properties::ray_threshold`]),
    /// 0.05 for the Burger and 0.083 for the Waffle Pi. A property box entered by a robot
    /// whose body already overlaps an obstacle would be useless, so it belongs to the robot.
    pub fn property_threshold(&self) -> f64 {
        crate::properties::ray_threshold(
            self.robot_limits().radius,
            self.robot.turn_margin,
            self.lidar.max_range,
        )
    }

    /// The hard-coded properties as [`RayProperty`] values, thresholds resolved.
    pub fn ray_properties(&self) -> Vec<RayProperty> {
        let profile = self.property_threshold();
        self.properties
            .iter()
            .map(|p| RayProperty {
                name: p.name.clone(),
                ray: p.ray,
                threshold: p.threshold.unwrap_or(profile),
                forbidden: p.forbidden.clone(),
            })
            .collect()
    }

    /// The size limits ([`MAX_LIDAR_RAYS`], [`MAX_OBSTACLES`], [`MAX_ARENA_SIDE`],
    /// [`MAX_ACTIONS`], [`MAX_PROPERTIES`]): checked before anything is built from the sizes.
    fn check_sizes(&self) -> Result<(), EnvError> {
        if self.lidar.rays > MAX_LIDAR_RAYS {
            return Err(self.err(
                "lidar.rays",
                format!("is {}: a task has at most {MAX_LIDAR_RAYS} rays", self.lidar.rays),
            ));
        }
        for (field, side) in
            [("arena.width", self.arena.width), ("arena.height", self.arena.height)]
        {
            if side > MAX_ARENA_SIDE {
                return Err(self.err(
                    field,
                    format!("is {side} m: an arena side is at most {MAX_ARENA_SIDE:e} m"),
                ));
            }
        }
        let (boxes, cylinders, moving) =
            (self.arena.boxes.len(), self.arena.cylinders.len(), self.dynamic.count);
        let obstacles = boxes.saturating_add(cylinders).saturating_add(moving);
        if obstacles > MAX_OBSTACLES {
            let field = if moving > MAX_OBSTACLES {
                "dynamic.count"
            } else if boxes > MAX_OBSTACLES {
                "arena.boxes"
            } else if cylinders > MAX_OBSTACLES {
                "arena.cylinders"
            } else {
                "dynamic.count"
            };
            return Err(self.err(
                field,
                format!(
                    "makes {obstacles} obstacles ({boxes} boxes, {cylinders} cylinders, {moving} moving cylinders): a task has at most {MAX_OBSTACLES} in all"
                ),
            ));
        }
        if self.actions.kind == ActionKind::Discrete && self.actions.table.len() > MAX_ACTIONS {
            return Err(self.err(
                "actions.table",
                format!(
                    "has {} actions: a task has at most {MAX_ACTIONS}",
                    self.actions.table.len()
                ),
            ));
        }
        if self.properties.len() > MAX_PROPERTIES {
            return Err(self.err(
                "properties",
                format!(
                    "lists {} properties: a task has at most {MAX_PROPERTIES}",
                    self.properties.len()
                ),
            ));
        }
        Ok(())
    }

    /// Checks every value that can be checked without building the world (free space is
    /// checked by [`crate::NavEnv::new`]).
    pub fn validate(&self) -> Result<(), EnvError> {
        let positive = |field: &str, v: f64| -> Result<(), EnvError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(self.err(field, format!("must be a positive number, got {v}")))
            }
        };
        let non_negative = |field: &str, v: f64| -> Result<(), EnvError> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(self.err(field, format!("must be a non-negative number, got {v}")))
            }
        };
        let at_most = |field: &str, v: f64, max: f64| -> Result<(), EnvError> {
            if v.abs() <= max {
                Ok(())
            } else {
                Err(self.err(field, format!("{v} is beyond the limit of {max}")))
            }
        };
        if self.name.trim().is_empty() {
            return Err(self.err("name", "must not be empty"));
        }
        self.check_sizes()?;
        let lim = self.robot_limits();
        positive("robot.radius", lim.radius)?;
        positive("robot.max_linear_speed", lim.max_linear_speed)?;
        positive("robot.max_angular_speed", lim.max_angular_speed)?;
        positive("robot.dt", self.robot.dt)?;
        at_most("robot.dt", self.robot.dt, MAX_DT)?;
        at_most("robot.max_linear_speed", lim.max_linear_speed, MAX_LINEAR_SPEED)?;
        at_most("robot.max_angular_speed", lim.max_angular_speed, MAX_ANGULAR_SPEED)?;
        non_negative("robot.turn_margin", self.robot.turn_margin)?;
        if self.lidar.rays == 0 {
            return Err(self.err("lidar.rays", "must be at least 1"));
        }
        positive("lidar.fov_deg", self.lidar.fov_deg)?;
        if self.lidar.fov_deg > 360.0 {
            return Err(self
                .err("lidar.fov_deg", format!("must be at most 360, got {}", self.lidar.fov_deg)));
        }
        positive("lidar.max_range", self.lidar.max_range)?;
        at_most("lidar.max_range", self.lidar.max_range, MAX_DISTANCE)?;
        positive("observation.goal_distance_scale", self.observation.goal_distance_scale)?;
        at_most(
            "observation.goal_distance_scale",
            self.observation.goal_distance_scale,
            MAX_DISTANCE,
        )?;
        match self.actions.kind {
            ActionKind::Discrete => {
                if self.actions.table.is_empty() {
                    return Err(self.err("actions.table", "needs at least one (v, ω) pair"));
                }
                for (i, pair) in self.actions.table.iter().enumerate() {
                    if pair.iter().any(|s| matches!(s, Speed::Value(v) if !v.is_finite())) {
                        return Err(self.err(format!("actions.table[{i}]"), "must be finite"));
                    }
                }
                if !self.actions.names.is_empty()
                    && self.actions.names.len() != self.actions.table.len()
                {
                    return Err(self.err(
                        "actions.names",
                        format!(
                            "has {} names for {} actions",
                            self.actions.names.len(),
                            self.actions.table.len()
                        ),
                    ));
                }
            }
            ActionKind::Continuous => {}
        }
        positive("reward.goal_radius", self.reward.goal_radius)?;
        if !self.reward.goal_reward.is_finite() {
            return Err(self.err("reward.goal_reward", "must be finite"));
        }
        if !self.reward.step_penalty.is_finite() {
            return Err(self.err("reward.step_penalty", "must be finite"));
        }
        at_most("reward.goal_reward", self.reward.goal_reward, MAX_REWARD)?;
        at_most("reward.step_penalty", self.reward.step_penalty, MAX_REWARD)?;
        if self.episode.max_steps == 0 {
            return Err(self.err("episode.max_steps", "must be at least 1"));
        }
        non_negative("episode.spawn_clearance", self.episode.spawn_clearance)?;
        if self.episode.spawn_clearance < lim.radius {
            return Err(self.err(
                "episode.spawn_clearance",
                format!(
                    "({} m) must be at least the robot radius ({} m), or the robot could start inside an obstacle",
                    self.episode.spawn_clearance, lim.radius
                ),
            ));
        }
        non_negative("episode.goal_min_distance", self.episode.goal_min_distance)?;
        positive("arena.width", self.arena.width)?;
        positive("arena.height", self.arena.height)?;
        let (hw, hh) = (self.arena.width / 2.0, self.arena.height / 2.0);
        let need = 2.0 * (lim.radius.max(self.episode.spawn_clearance));
        if self.arena.width <= need || self.arena.height <= need {
            return Err(self.err(
                "arena.width",
                format!(
                    "the {} × {} m arena is too small for a robot with {} m clearance",
                    self.arena.width, self.arena.height, self.episode.spawn_clearance
                ),
            ));
        }
        for (i, b) in self.arena.boxes.iter().enumerate() {
            let f = format!("arena.boxes[{i}]");
            positive(&format!("{f}.size[0]"), b.size[0])?;
            positive(&format!("{f}.size[1]"), b.size[1])?;
            if !(b.center[0].is_finite() && b.center[1].is_finite()) {
                return Err(self.err(format!("{f}.center"), "must be finite"));
            }
            let (x0, x1) = (b.center[0] - b.size[0] / 2.0, b.center[0] + b.size[0] / 2.0);
            let (y0, y1) = (b.center[1] - b.size[1] / 2.0, b.center[1] + b.size[1] / 2.0);
            if x0 < -hw || x1 > hw || y0 < -hh || y1 > hh {
                return Err(self.err(
                    f,
                    format!(
                        "spans x in [{x0}, {x1}], y in [{y0}, {y1}]: outside the arena x in [{}, {hw}], y in [{}, {hh}] (arena too small for its obstacles?)",
                        -hw, -hh
                    ),
                ));
            }
        }
        for (i, c) in self.arena.cylinders.iter().enumerate() {
            let f = format!("arena.cylinders[{i}]");
            positive(&format!("{f}.radius"), c.radius)?;
            if !(c.center[0].is_finite() && c.center[1].is_finite()) {
                return Err(self.err(format!("{f}.center"), "must be finite"));
            }
            if c.center[0].abs() + c.radius > hw || c.center[1].abs() + c.radius > hh {
                return Err(self.err(
                    f,
                    format!(
                        "centre {:?} radius {} is outside the arena x in [{}, {hw}], y in [{}, {hh}]",
                        c.center, c.radius, -hw, -hh
                    ),
                ));
            }
        }
        if self.dynamic.count > 0 {
            positive("dynamic.radius", self.dynamic.radius)?;
            non_negative("dynamic.speed", self.dynamic.speed)?;
            at_most("dynamic.speed", self.dynamic.speed, MAX_LINEAR_SPEED)?;
            if 2.0 * self.dynamic.radius >= self.arena.width.min(self.arena.height) {
                return Err(self.err(
                    "dynamic.radius",
                    format!("{} m cylinders do not fit in the arena", self.dynamic.radius),
                ));
            }
        }
        let n_actions = match self.actions.kind {
            ActionKind::Discrete => self.actions.table.len(),
            ActionKind::Continuous => 2,
        };
        for (i, p) in self.properties.iter().enumerate() {
            let f = format!("properties[{i}]");
            if let Some(j) = self.properties[..i].iter().position(|q| q.name == p.name) {
                return Err(self.err(
                    format!("{f}.name"),
                    format!(
                        "`{}` is already the name of properties[{j}]",
                        vigil_nn::text::excerpt(&p.name)
                    ),
                ));
            }
            if p.ray >= self.lidar.rays {
                return Err(self.err(
                    format!("{f}.ray"),
                    format!(
                        "is {} but the lidar has {} rays (0..{})",
                        p.ray,
                        self.lidar.rays,
                        self.lidar.rays - 1
                    ),
                ));
            }
            match p.threshold {
                Some(t) if !(0.0..=1.0).contains(&t) => {
                    return Err(
                        self.err(format!("{f}.threshold"), format!("must lie in [0, 1], got {t}"))
                    );
                }
                None if !(0.0..=1.0).contains(&self.property_threshold()) => {
                    return Err(self.err(
                        format!("{f}.threshold"),
                        format!(
                            "is the robot's (radius {} m + robot.turn_margin {} m) / lidar.max_range {} m = {}, which must lie in [0, 1]; give the property a threshold or change these",
                            lim.radius,
                            self.robot.turn_margin,
                            self.lidar.max_range,
                            self.property_threshold()
                        ),
                    ));
                }
                _ => {}
            }
            if self.actions.kind == ActionKind::Discrete {
                if p.forbidden.is_empty() {
                    return Err(self.err(format!("{f}.forbidden"), "must list at least one action"));
                }
                if let Some(a) = p.forbidden.iter().find(|&&a| a >= n_actions) {
                    return Err(self.err(
                        format!("{f}.forbidden"),
                        format!("names action {a} but the task has {n_actions} actions"),
                    ));
                }
                let mut seen = vec![false; n_actions];
                for (k, &a) in p.forbidden.iter().enumerate() {
                    if std::mem::replace(&mut seen[a], true) {
                        return Err(self.err(
                            format!("{f}.forbidden[{k}]"),
                            format!("lists action {a} twice"),
                        ));
                    }
                }
            }
        }
        non_negative("online.eps", self.online.eps)?;
        non_negative("online.action_radius", self.online.action_radius)?;
        Ok(())
    }
}

fn is_builtin(name: &str) -> bool {
    BUILTIN.iter().any(|(n, _)| *n == name)
}

/// Error locations in a task file: `line:column` from a byte offset, the dotted key at an
/// offset (`arena.boxes[0].size`), and the offset of a key path named by a validation error.
mod locate {
    use crate::EnvError;
    use toml::de::{DeTable, DeValue};
    use toml::Spanned;
    use vigil_nn::text::{excerpt, line_column, one_line};

    type Span = std::ops::Range<usize>;

    /// Longest reason quoted from the TOML parser, in characters.
    const MAX_REASON_CHARS: usize = 300;

    /// serde's type names, in the words of the task file.
    fn plain(message: &str) -> String {
        message
            .replace("expected f64", "expected a number")
            .replace("expected usize", "expected a non-negative integer")
            .replace("expected u32", "expected an integer in 0..=4294967295")
    }

    /// A parse or schema error of the task file `text` as one line.
    pub(super) fn parse_error(text: &str, origin: &str, e: &toml::de::Error) -> EnvError {
        let mut message = one_line(&plain(e.message().trim()), MAX_REASON_CHARS);
        let (line, column, key) = match e.span() {
            // The empty span at 0 is the whole document (a missing top-level key).
            Some(span) if span != (0..0) => {
                let (line, column) = line_column(text, span.start);
                // A syntax error leaves a partial document, enough to name the key.
                let (doc, _) = DeTable::parse_recoverable(text);
                let key = key_at(doc.get_ref(), &span);
                if key.is_empty() {
                    // No key to name (a duplicate key, a stray token): quote the text instead.
                    let quoted = text.get(span.clone()).map(str::trim).unwrap_or_default();
                    if !quoted.is_empty() {
                        message = format!("{message}: `{}`", excerpt(quoted));
                    }
                }
                (line, column, excerpt(&key))
            }
            _ => (0, 0, String::new()),
        };
        EnvError::Parse { origin: origin.to_string(), line, column, key, message }
    }

    /// A validation error, located at its field (or the nearest enclosing key the file writes).
    pub(super) fn config_error(text: &str, e: EnvError) -> EnvError {
        match e {
            EnvError::Config { origin, field, message, .. } => {
                let (line, column) = match DeTable::parse(text) {
                    Ok(doc) => offset_of(doc.get_ref(), &field)
                        .map_or((0, 0), |offset| line_column(text, offset)),
                    Err(_) => (0, 0),
                };
                EnvError::Config { origin, line, column, field, message }
            }
            other => other,
        }
    }

    /// Does the span of a key or value cover the whole span of an error?
    fn covers(node: &Span, error: &Span) -> bool {
        node.start <= error.start && error.end <= node.end
    }

    /// A key as written in a dotted path: bare when it can be, quoted otherwise.
    fn key_text(key: &str) -> String {
        if !key.is_empty() && key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            key.to_string()
        } else {
            format!("{key:?}")
        }
    }

    /// The dotted path of the deepest key or value whose span covers the error's `span` (none
    /// for an error about the whole document, such as a missing top-level key).
    fn key_at(doc: &DeTable<'_>, offset: &Span) -> String {
        let mut best = (0, String::new());
        walk_table(doc, offset, "", 0, &mut best);
        best.1
    }

    fn walk_table(
        table: &DeTable<'_>,
        offset: &Span,
        prefix: &str,
        depth: usize,
        best: &mut (usize, String),
    ) {
        for (key, value) in table.iter() {
            let name = key_text(key.get_ref());
            let path = if prefix.is_empty() { name } else { format!("{prefix}.{name}") };
            if (covers(&key.span(), offset) || covers(&value.span(), offset)) && depth + 1 > best.0
            {
                *best = (depth + 1, path.clone());
            }
            walk_value(value, offset, &path, depth + 1, best);
        }
    }

    fn walk_value(
        value: &Spanned<DeValue<'_>>,
        offset: &Span,
        path: &str,
        depth: usize,
        best: &mut (usize, String),
    ) {
        match value.get_ref() {
            DeValue::Table(t) => walk_table(t, offset, path, depth, best),
            DeValue::Array(items) => {
                for (i, item) in items.iter().enumerate() {
                    let path = format!("{path}[{i}]");
                    if covers(&item.span(), offset) && depth + 1 > best.0 {
                        *best = (depth + 1, path.clone());
                    }
                    walk_value(item, offset, &path, depth + 1, best);
                }
            }
            _ => {}
        }
    }

    /// Byte offset of the value at a validation error's field (`arena.boxes[0].size[1]`), or
    /// of the deepest part of the path that the file writes; `None` when it writes none.
    fn offset_of(doc: &DeTable<'_>, field: &str) -> Option<usize> {
        let mut table = Some(doc);
        let mut found = None;
        for part in field.split('.') {
            let (name, indices) = match part.find('[') {
                Some(i) => (&part[..i], &part[i..]),
                None => (part, ""),
            };
            let Some(t) = table else { break };
            let Some((_, mut value)) = t.iter().find(|(k, _)| k.get_ref().as_ref() == name) else {
                break;
            };
            found = Some(value.span().start);
            for index in indices.split(['[', ']']).filter(|s| !s.is_empty()) {
                let item = match (value.get_ref(), index.parse::<usize>()) {
                    (DeValue::Array(items), Ok(i)) => items.get(i),
                    _ => None,
                };
                let Some(item) = item else { return found };
                value = item;
                found = Some(item.span().start);
            }
            table = match value.get_ref() {
                DeValue::Table(t) => Some(t),
                _ => None,
            };
        }
        found
    }
}
