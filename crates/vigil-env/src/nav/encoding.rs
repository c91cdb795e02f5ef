//! What a navigation policy sees and what its actions command, as functions of the task alone:
//! the simulator ([`crate::NavEnv`]) and a real robot (the `vigil-ros` node) call the same code,
//! so a policy reads the same numbers for the same scene in both.
//!
//! - [`ObservationEncoder`]: lidar ranges at the task's ray angles, the robot pose and the goal
//!   → the observation `[lidar_0 … lidar_{n−1}, goal_distance, goal_heading]`; and the pick of
//!   those rays from a real scan of any beam count and angle range ([`LaserScan`]).
//! - [`ActionMap`]: a policy action → (v m/s, ω rad/s), always within the robot's limits.
//!
//! ```
//! use vigil_env::{ActionMap, LaserScan, ObservationEncoder, TaskConfig};
//! use vigil_env::{Action, Pose};
//! let task = TaskConfig::builtin("fixed-obs-nt").unwrap();
//! let enc = ObservationEncoder::new(&task);
//! // A TurtleBot3 LDS-01 scan: 360 beams counter-clockwise from 0 rad (straight ahead).
//! let mut ranges = vec![2.0f32; 360];
//! ranges[90] = 0.0; // no return to the left: counts as nothing in range
//! let scan = LaserScan {
//!     angle_min: 0.0,
//!     angle_increment: std::f64::consts::TAU / 360.0,
//!     range_min: 0.12,
//!     range_max: 3.5,
//!     ranges: &ranges,
//! };
//! let mut picked = vec![0.0; enc.rays()];
//! enc.ranges_from_scan(&scan, &mut picked).unwrap();
//! let mut obs = vec![0.0f32; enc.dim()];
//! enc.encode(&picked, Pose { x: 0.0, y: 0.0, theta: 0.0 }, [1.0, 0.0], &mut obs);
//! assert_eq!(obs[0], 1.0); // x0 (+90°): beam 90, no return = maximum range
//! assert!((obs[5] - 2.0 / 3.5).abs() < 1e-6); // x5, straight ahead
//! assert!((obs[11] - 1.0 / 5.66).abs() < 1e-6 && obs[12] == 0.0); // goal 1 m ahead
//! let actions = ActionMap::new(&task);
//! assert_eq!(actions.velocities(Action::Discrete(4)).unwrap(), (0.22, 0.0)); // forward
//! ```

use super::config::{ActionKind, TaskConfig};
use super::geometry::wrap_angle;
use crate::env::{Action, Pose};
use crate::{EnvError, Space};
use std::f64::consts::{PI, TAU};

/// Observation encoding of a task: the ray angles, the lidar's maximum range and the
/// goal-distance scale.
#[derive(Clone, Debug, PartialEq)]
pub struct ObservationEncoder {
    ray_angles: Vec<f64>,
    max_range: f64,
    inv_range: f64,
    goal_scale: f64,
}

/// A planar laser scan as ROS's `sensor_msgs/LaserScan` carries it: beam `i` points at
/// `angle_min + i · angle_increment` radians from the sensor's forward axis, counter-clockwise
/// positive (a negative increment is a clockwise scan).
#[derive(Clone, Copy, Debug)]
pub struct LaserScan<'a> {
    /// Angle of beam 0 in radians from the sensor's forward axis.
    pub angle_min: f64,
    /// Angle between consecutive beams in radians (negative: clockwise).
    pub angle_increment: f64,
    /// Readings below this are not measurements (LDS-01: 0.12 m).
    pub range_min: f64,
    /// Readings above this are not measurements (LDS-01: 3.5 m).
    pub range_max: f64,
    /// One reading per beam, in metres (NaN, ±inf and out-of-range values allowed).
    pub ranges: &'a [f32],
}

impl ObservationEncoder {
    /// The encoding of a (validated) task.
    pub fn new(cfg: &TaskConfig) -> ObservationEncoder {
        let n = cfg.lidar.rays;
        let fov = cfg.lidar.fov_deg.to_radians();
        let ray_angles = (0..n)
            .map(|k| if n == 1 { 0.0 } else { fov / 2.0 - fov * k as f64 / (n - 1) as f64 })
            .collect();
        ObservationEncoder {
            ray_angles,
            max_range: cfg.lidar.max_range,
            inv_range: 1.0 / cfg.lidar.max_range,
            goal_scale: cfg.observation.goal_distance_scale,
        }
    }

    /// Ray angles relative to the robot's yaw, ray 0 first (radians, from +fov/2 on the left
    /// to −fov/2 on the right).
    pub fn ray_angles(&self) -> &[f64] {
        &self.ray_angles
    }

    /// Number of lidar rays.
    pub fn rays(&self) -> usize {
        self.ray_angles.len()
    }

    /// Length of an observation: the rays, the goal distance and the goal heading.
    pub fn dim(&self) -> usize {
        self.ray_angles.len() + 2
    }

    /// The lidar's maximum range in metres: ranges are clipped to it and divided by it.
    pub fn max_range(&self) -> f64 {
        self.max_range
    }

    /// The goal distance is observed as distance / this, clipped to 1.
    pub fn goal_distance_scale(&self) -> f64 {
        self.goal_scale
    }

    /// One lidar value: `range` (metres, from the robot centre) clipped to the maximum range
    /// and divided by it.
    #[inline]
    pub fn lidar(&self, range: f64) -> f32 {
        (range.min(self.max_range) * self.inv_range) as f32
    }

    /// The two goal values: distance / scale clipped to [0, 1], and the bearing of the goal
    /// relative to the robot's yaw divided by π, in [−1, 1].
    #[inline]
    pub fn goal(&self, pose: Pose, goal: [f64; 2]) -> [f32; 2] {
        let (gx, gy) = (goal[0] - pose.x, goal[1] - pose.y);
        let d = (gx * gx + gy * gy).sqrt();
        [
            (d / self.goal_scale).min(1.0) as f32,
            (wrap_angle(libm::atan2(gy, gx) - pose.theta) / PI) as f32,
        ]
    }

    /// Writes the observation of `ranges` (metres, one per ray in [`Self::ray_angles`] order),
    /// the robot `pose` and the `goal` into `obs`.
    ///
    /// # Panics
    /// When `ranges` does not have [`Self::rays`] values or `obs` does not have [`Self::dim`].
    #[inline]
    pub fn encode(&self, ranges: &[f64], pose: Pose, goal: [f64; 2], obs: &mut [f32]) {
        let n = self.ray_angles.len();
        assert!(ranges.len() == n && obs.len() == n + 2, "observation sizes");
        for (o, r) in obs.iter_mut().zip(ranges) {
            *o = self.lidar(*r);
        }
        let [d, h] = self.goal(pose, goal);
        obs[n] = d;
        obs[n + 1] = h;
    }

    /// Picks, for every ray of the task, the scan's beam nearest to the ray's angle and writes
    /// its range in metres to `out` (one value per ray). A reading that is not a measurement —
    /// outside `[range_min, range_max]`, 0, NaN or ±∞ — counts as the maximum range: the
    /// lidar saw nothing there.
    ///
    /// On a TurtleBot3's LDS-01 (range_min 0.12 m, range_max 3.5 m, no return reported as 0)
    /// that means an obstacle closer than 0.12 m to the sensor reads as *nothing in range*
    /// (1.0). For the Burger (radius 0.105 m) such an obstacle already touches the body; the
    /// hard-coded properties' band, 0.175 m from the centre (lidar value 0.05), is seen from
    /// 0.12 m to 0.175 m only. For the Waffle Pi (radius 0.22 m, properties at 0.29 m) a reading
    /// under 0.12 m can only be inside the body. The sensor is taken to sit at the robot centre
    /// (the Burger's LDS-01 is 3 cm behind it, the Waffle Pi's 6 cm).
    ///
    /// # Errors
    /// [`EnvError::Mismatch`] when `out` does not have one value per ray, when the scan has no
    /// beams or a zero or non-finite increment or start angle, or when a ray's angle lies
    /// more than half an increment outside the scan (the scan does not look there: reading it
    /// as free space would be unsafe).
    pub fn ranges_from_scan(&self, scan: &LaserScan<'_>, out: &mut [f64]) -> Result<(), EnvError> {
        if out.len() != self.ray_angles.len() {
            return Err(EnvError::Mismatch(format!(
                "{} ranges wanted for {} rays",
                out.len(),
                self.ray_angles.len()
            )));
        }
        let n = scan.ranges.len();
        let inc = scan.angle_increment;
        if n == 0 || !inc.is_finite() || inc == 0.0 || !scan.angle_min.is_finite() {
            return Err(EnvError::Mismatch(format!(
                "a scan needs beams, a finite start angle and a non-zero finite increment (got {n} beams, angle_min {}, angle_increment {inc})",
                scan.angle_min
            )));
        }
        for (k, (o, &angle)) in out.iter_mut().zip(&self.ray_angles).enumerate() {
            let i = beam_at(scan.angle_min, inc, n, angle).ok_or_else(|| {
                EnvError::Mismatch(format!(
                    "ray {k} at {:.1}° is outside the scan ({} beams from {:.1}° by {:.3}°)",
                    angle.to_degrees(),
                    n,
                    scan.angle_min.to_degrees(),
                    inc.to_degrees()
                ))
            })?;
            let r = scan.ranges[i] as f64;
            let valid = r.is_finite() && r > 0.0 && r >= scan.range_min && r <= scan.range_max;
            *o = if valid { r } else { self.max_range };
        }
        Ok(())
    }
}

/// Index of the beam nearest to `angle` (within half an increment, angles compared modulo a
/// full turn), if any.
fn beam_at(angle_min: f64, inc: f64, n: usize, angle: f64) -> Option<usize> {
    // Offset from the first beam in the scan's own direction, in [0, 2π) turns of |inc|.
    let offset = (angle - angle_min) * inc.signum();
    let offset = offset.rem_euclid(TAU);
    let step = inc.abs();
    let last = (n - 1) as f64;
    let i = (offset / step).round().min(last);
    let mut best = (wrap_angle(offset - i * step).abs(), i as usize);
    // Just below a full turn, the first beam may be the nearest.
    let to_first = wrap_angle(offset).abs();
    if to_first < best.0 {
        best = (to_first, 0);
    }
    (best.0 <= 0.5 * step * (1.0 + 1e-9)).then_some(best.1)
}

/// A task's action decoding: discrete actions take their row of the action table (resolved
/// against the robot limits), continuous ones are mapped from [−1, 1]² to
/// [0, v_max] × [−ω_max, ω_max]. Every command lies within the robot's limits.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionMap {
    space: Space,
    table: Vec<(f64, f64)>,
    max_linear: f64,
    max_angular: f64,
}

impl ActionMap {
    /// The action decoding of a (validated) task.
    pub fn new(cfg: &TaskConfig) -> ActionMap {
        let limits = cfg.robot_limits();
        let (max_linear, max_angular) = (limits.max_linear_speed, limits.max_angular_speed);
        let (space, table) = match cfg.actions.kind {
            ActionKind::Continuous => {
                (Space::Box { lo: vec![-1.0; 2], hi: vec![1.0; 2] }, Vec::new())
            }
            ActionKind::Discrete => {
                let table: Vec<(f64, f64)> = cfg
                    .actions
                    .table
                    .iter()
                    .map(|[v, w]| (v.resolve(max_linear), w.resolve(max_angular)))
                    .collect();
                (Space::Discrete { n: table.len() }, table)
            }
        };
        ActionMap { space, table, max_linear, max_angular }
    }

    /// The action space: `Discrete { n }` (one per table row) or the box [−1, 1]².
    pub fn space(&self) -> &Space {
        &self.space
    }

    /// (v m/s, ω rad/s) of each discrete action, after resolving `"max"` and clamping to the
    /// robot limits (empty for a continuous task).
    pub fn table(&self) -> &[(f64, f64)] {
        &self.table
    }

    /// (max linear speed m/s, max angular speed rad/s).
    pub fn limits(&self) -> (f64, f64) {
        (self.max_linear, self.max_angular)
    }

    /// The (v m/s, ω rad/s) that `action` commands: |v| ≤ v_max and |ω| ≤ ω_max.
    ///
    /// # Errors
    /// [`EnvError::InvalidAction`] for an action outside the action space
    /// ([`Space::check_action`]), e.g. a NaN or infinite continuous value.
    #[inline]
    pub fn velocities(&self, action: Action<'_>) -> Result<(f64, f64), EnvError> {
        self.space.check_action(action)?;
        Ok(match action {
            Action::Discrete(a) => self.table[a],
            Action::Continuous(a) => {
                let unit = |x: f32| x.clamp(-1.0, 1.0) as f64;
                (0.5 * (unit(a[0]) + 1.0) * self.max_linear, unit(a[1]) * self.max_angular)
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::RobotProfile;

    fn scan(angle_min: f64, inc: f64, ranges: &[f32]) -> LaserScan<'_> {
        // As a ROS message carries them: in f32.
        let (range_min, range_max) = (0.12f32 as f64, 3.5f32 as f64);
        LaserScan { angle_min, angle_increment: inc, range_min, range_max, ranges }
    }

    fn enc() -> ObservationEncoder {
        ObservationEncoder::new(&TaskConfig::builtin("fixed-obs-nt").unwrap())
    }

    /// Each beam reads its own index, so the picked value names the beam.
    fn indexed(n: usize) -> Vec<f32> {
        (0..n).map(|i| 0.2 + 0.001 * i as f32).collect()
    }

    fn picked(e: &ObservationEncoder, s: &LaserScan<'_>) -> Vec<usize> {
        let mut out = vec![0.0; e.rays()];
        e.ranges_from_scan(s, &mut out).unwrap();
        out.iter().map(|r| ((r - 0.2) / 0.001).round() as usize).collect()
    }

    #[test]
    fn lds01_beams_are_picked_counter_clockwise_from_the_left() {
        let e = enc();
        let r = indexed(360);
        let s = scan(0.0, TAU / 360.0, &r);
        // x0 = +90° (beam 90) … x5 = 0° (beam 0) … x10 = −90° (beam 270).
        assert_eq!(picked(&e, &s), vec![90, 72, 54, 36, 18, 0, 342, 324, 306, 288, 270]);
        // The same scan as an f32 increment, as the message carries it.
        let s = scan(0.0, (TAU / 360.0) as f32 as f64, &r);
        assert_eq!(picked(&e, &s)[10], 270);
    }

    #[test]
    fn other_layouts_pick_the_nearest_beam() {
        let e = enc();
        // A half scan from −90° to +90° in 1° steps (181 beams): x0 is the last beam.
        let r = indexed(181);
        let s = scan(-PI / 2.0, PI / 180.0, &r);
        assert_eq!(picked(&e, &s), vec![180, 162, 144, 126, 108, 90, 72, 54, 36, 18, 0]);
        // From −π (hokuyo style), 720 beams of 0.5°.
        let r = indexed(720);
        let s = scan(-PI, PI / 360.0, &r);
        assert_eq!(picked(&e, &s)[5], 360);
        assert_eq!(picked(&e, &s)[0], 540);
        assert_eq!(picked(&e, &s)[10], 180);
        // Clockwise from +90°.
        let r = indexed(181);
        let s = scan(PI / 2.0, -PI / 180.0, &r);
        assert_eq!(picked(&e, &s), vec![0, 18, 36, 54, 72, 90, 108, 126, 144, 162, 180]);
        // 230 beams over a full turn: nearest, not truncated.
        let r = indexed(230);
        let s = scan(0.0, TAU / 230.0, &r);
        let want: Vec<usize> = e
            .ray_angles()
            .iter()
            .map(|a| ((a.rem_euclid(TAU)) / (TAU / 230.0)).round() as usize % 230)
            .collect();
        assert_eq!(picked(&e, &s), want);
    }

    #[test]
    fn a_ray_outside_the_scan_is_an_error() {
        let e = enc();
        let r = indexed(91);
        // Only 0°..90°: the right half is not seen.
        let s = scan(0.0, PI / 180.0, &r);
        let mut out = vec![0.0; e.rays()];
        let err = e.ranges_from_scan(&s, &mut out).unwrap_err().to_string();
        assert!(err.contains("outside the scan"), "{err}");
        for bad in [scan(0.0, 0.0, &r), scan(f64::NAN, 0.1, &r), scan(0.0, 0.1, &[])] {
            assert!(e.ranges_from_scan(&bad, &mut out).is_err());
        }
        assert!(e.ranges_from_scan(&scan(0.0, TAU / 360.0, &indexed(360)), &mut [0.0; 3]).is_err());
    }

    #[test]
    fn readings_that_are_not_measurements_count_as_maximum_range() {
        let e = enc();
        let mut r = vec![1.0f32; 360];
        for (i, v) in
            [(90, 0.0), (72, f32::NAN), (54, f32::INFINITY), (36, 0.1), (18, 3.6), (0, 0.12)]
        {
            r[i] = v;
        }
        r[342] = f32::NEG_INFINITY;
        r[324] = 3.5;
        let mut out = vec![0.0; e.rays()];
        e.ranges_from_scan(&scan(0.0, TAU / 360.0, &r), &mut out).unwrap();
        assert_eq!(out[..7], [3.5, 3.5, 3.5, 3.5, 3.5, 0.12f32 as f64, 3.5]);
        assert_eq!(out[7], 3.5);
        assert_eq!(out[8], 1.0);
        let mut obs = vec![0.0f32; e.dim()];
        e.encode(&out, Pose::default(), [0.0, 0.0], &mut obs);
        assert!(obs[..5].iter().all(|v| *v == 1.0));
    }

    #[test]
    fn actions_stay_within_the_robot_limits() {
        for profile in [RobotProfile::Burger, RobotProfile::WafflePi] {
            let mut cfg = TaskConfig::builtin("fixed-obs-nt").unwrap();
            cfg.robot.profile = profile;
            let m = ActionMap::new(&cfg);
            let (vmax, wmax) = m.limits();
            for a in 0..m.table().len() {
                let (v, w) = m.velocities(Action::Discrete(a)).unwrap();
                assert!(v.abs() <= vmax && w.abs() <= wmax);
            }
            assert_eq!(m.velocities(Action::Discrete(4)).unwrap(), (vmax, 0.0));
            cfg.actions.kind = ActionKind::Continuous;
            let m = ActionMap::new(&cfg);
            for a in [[-5.0, 9.0], [1.0, -1.0], [0.3, 0.2], [2.0, -7.0]] {
                let (v, w) = m.velocities(Action::Continuous(&a)).unwrap();
                assert!((0.0..=vmax).contains(&v) && w.abs() <= wmax);
            }
            assert!(m.velocities(Action::Continuous(&[f32::NAN, 0.0])).is_err());
        }
    }
}
