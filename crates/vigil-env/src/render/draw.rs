//! What a picture of an episode shows, independent of the file format: the arena, obstacles
//! (terminal ones darker), moving cylinders, the goal and the goals already reached, the
//! trajectory (orange where the step cost 1), the lidar rays (red for the rays of properties
//! that are active at this step) and the robot with its heading.

use super::{Raster, Svg};
use crate::Scene;

/// The colours of a picture; the discriminant is the colour's index in [`PALETTE`] (and in the
/// palette of indexed PNG and GIF files).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Color {
    /// Around the arena.
    Margin = 0,
    /// The arena's floor.
    Floor,
    /// The arena's walls.
    Wall,
    /// A static obstacle the robot can cross (at a cost).
    Obstacle,
    /// A static obstacle that ends the episode when touched.
    ObstacleTerminal,
    /// A moving cylinder.
    Moving,
    /// The current goal.
    Goal,
    /// A goal reached earlier in the episode.
    GoalReached,
    /// The robot's body.
    Robot,
    /// The robot's heading mark.
    Heading,
    /// A lidar ray.
    Ray,
    /// A lidar ray that an active property constrains.
    RayActive,
    /// Where a lidar ray hits something within its range.
    Hit,
    /// The path driven so far.
    Trajectory,
    /// The path where the step cost 1.
    TrajectoryCost,
}

/// RGB of every [`Color`], in discriminant order; all different, so a pixel's RGB names its
/// colour.
pub const PALETTE: [[u8; 3]; 15] = [
    [55, 58, 64],    // margin
    [246, 245, 240], // floor
    [30, 30, 34],    // wall
    [168, 170, 186], // obstacle (non-terminal)
    [92, 94, 110],   // obstacle (terminal)
    [236, 150, 70],  // moving cylinder
    [40, 170, 70],   // goal
    [170, 225, 180], // goal reached earlier
    [45, 95, 200],   // robot
    [255, 255, 255], // heading mark
    [150, 185, 235], // ray
    [225, 30, 40],   // ray of an active property
    [25, 55, 140],   // ray hit point
    [80, 90, 210],   // trajectory
    [240, 110, 0],   // trajectory where the step cost 1
];

impl Color {
    /// Red, green and blue.
    #[inline]
    pub fn rgb(self) -> [u8; 3] {
        PALETTE[self as usize]
    }

    /// `#rrggbb`, as SVG and CSS write it.
    pub fn hex(self) -> String {
        let [r, g, b] = self.rgb();
        format!("#{r:02x}{g:02x}{b:02x}")
    }
}

/// A drawing surface in pixel coordinates (x right, y down, `(0, 0)` the top-left corner of
/// the top-left pixel).
pub trait Canvas {
    /// Fills the axis-aligned rectangle from `(x0, y0)` to `(x1, y1)` (`x0 ≤ x1`, `y0 ≤ y1`).
    fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: Color);
    /// Fills the disk of radius `r` around `(cx, cy)`.
    fn disk(&mut self, cx: f64, cy: f64, r: f64, c: Color);
    /// Strokes the circle of radius `r` around `(cx, cy)` with a line `width` wide.
    fn ring(&mut self, cx: f64, cy: f64, r: f64, width: f64, c: Color);
    /// Strokes the segment from `(x0, y0)` to `(x1, y1)`, `width` wide with round ends.
    fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, width: f64, c: Color);
    /// Writes `s` with its baseline starting at `(x, y)`, `size` pixels high, where the format
    /// can carry text (SVG); rasters skip it.
    fn text(&mut self, _x: f64, _y: f64, _size: f64, _s: &str) {}
}

/// One recorded step of an episode.
#[derive(Clone, Debug)]
pub struct Frame {
    /// The world at this step. Only the first frame needs the static obstacles (boxes and
    /// `cylinders[..moving_from]`): every frame is drawn with those of the first.
    pub scene: Scene,
    /// Indices into [`Episode::properties`] of the properties whose box contains this step's
    /// observation.
    pub active: Vec<usize>,
    /// Steps taken so far (0 for the state after reset).
    pub step: u32,
    /// Sum of the rewards so far.
    pub ret: f64,
    /// Sum of the costs so far.
    pub cost: f64,
    /// Goals reached so far.
    pub goals: u32,
}

/// An episode to draw: what [`record`](super::record) gives, or the current state of a task
/// alone ([`Episode::start`]).
#[derive(Clone, Debug)]
pub struct Episode {
    /// The task's name (written in the caption).
    pub task: String,
    /// Whether touching an obstacle ends the episode (such obstacles are drawn darker).
    pub terminal: bool,
    /// Name and highlighted rays (lidar indices the property's box constrains) of each property.
    pub properties: Vec<(String, Vec<usize>)>,
    /// The state after reset, then one frame per step.
    pub frames: Vec<Frame>,
    /// Robot position and whether the step that led there cost something, one per frame.
    pub trajectory: Vec<(f64, f64, bool)>,
    /// Where goals were reached, with the index of the frame that reached them.
    pub reached: Vec<(usize, [f64; 2])>,
}

impl Episode {
    /// Frame `i` drawn onto a new raster of `view`'s size.
    ///
    /// # Panics
    ///
    /// If `i` is not a frame index (`i ≥ frames.len()`).
    pub fn raster(&self, view: &View, i: usize) -> Raster {
        let mut img = Raster::new(view.width, view.height);
        draw_frame(&mut img, view, self, i);
        img
    }

    /// Frame `i` as an SVG document of `view`'s size, with a caption (task, step, return,
    /// cost, goals and active properties).
    ///
    /// # Panics
    ///
    /// If `i` is not a frame index (`i ≥ frames.len()`).
    pub fn svg(&self, view: &View, i: usize) -> String {
        let mut img = Svg::new(view.width, view.height);
        draw_frame(&mut img, view, self, i);
        img.finish()
    }
}

/// World (metres, y up) to pixels (y down), with a margin for the walls.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// Pixels per metre.
    pub scale: f64,
    /// Pixels between the image's border and the arena's inner wall face.
    pub margin: f64,
    /// Half the arena's width in metres.
    pub hw: f64,
    /// Half the arena's height in metres.
    pub hh: f64,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
}

impl View {
    /// The view of `scene`'s arena whose longer side is `size` pixels; the shorter side is
    /// scaled alike and rounded (a square arena gives `size × size`). Meant for `size` in
    /// [`MIN_SIZE`](super::MIN_SIZE)`..=`[`MAX_SIZE`](super::MAX_SIZE): smaller sizes leave
    /// no room for the arena, larger ones take memory in proportion to `size²`.
    pub fn new(scene: &Scene, size: usize) -> View {
        let margin = (size as f64 * 0.03).max(4.0).round();
        let long = scene.half_width.max(scene.half_height) * 2.0;
        let scale = (size as f64 - 2.0 * margin) / long;
        let width = (2.0 * scene.half_width * scale + 2.0 * margin).round() as usize;
        let height = (2.0 * scene.half_height * scale + 2.0 * margin).round() as usize;
        View { scale, margin, hw: scene.half_width, hh: scene.half_height, width, height }
    }

    /// The pixel position of world point `(x, y)`.
    #[inline]
    pub fn px(&self, x: f64, y: f64) -> (f64, f64) {
        (self.margin + (x + self.hw) * self.scale, self.margin + (self.hh - y) * self.scale)
    }
}

/// Draws frame `i` of the episode with the trajectory up to it.
///
/// # Panics
///
/// If `i` is not a frame index (`i ≥ ep.frames.len()`).
pub fn draw_frame(canvas: &mut dyn Canvas, view: &View, ep: &Episode, i: usize) {
    let frame = &ep.frames[i];
    let s = &frame.scene;
    let k = view.scale;
    canvas.rect(0.0, 0.0, view.width as f64, view.height as f64, Color::Margin);
    let (ax0, ay0) = view.px(-s.half_width, s.half_height);
    let (ax1, ay1) = view.px(s.half_width, -s.half_height);
    let wall = (view.margin * 0.4).max(2.0);
    canvas.rect(ax0 - wall, ay0 - wall, ax1 + wall, ay1 + wall, Color::Wall);
    canvas.rect(ax0, ay0, ax1, ay1, Color::Floor);
    let obstacle = if ep.terminal { Color::ObstacleTerminal } else { Color::Obstacle };
    let statics = &ep.frames[0].scene;
    for b in &statics.boxes {
        let (x0, y0) = view.px(b[0], b[3]);
        let (x1, y1) = view.px(b[2], b[1]);
        canvas.rect(x0, y0, x1, y1, obstacle);
    }
    for c in &statics.cylinders[..statics.moving_from] {
        let (x, y) = view.px(c[0], c[1]);
        canvas.disk(x, y, c[2] * k, obstacle);
    }
    // Goals reached so far, then the current goal.
    for (_, g) in ep.reached.iter().filter(|(f, _)| *f <= i) {
        let (x, y) = view.px(g[0], g[1]);
        canvas.disk(x, y, s.goal_radius * k, Color::GoalReached);
    }
    let (gx, gy) = view.px(s.goal[0], s.goal[1]);
    canvas.disk(gx, gy, s.goal_radius * k, Color::Goal);
    canvas.disk(gx, gy, (0.3 * s.goal_radius * k).max(1.5), Color::Floor);
    // Trajectory.
    let tw = (k * 0.012).max(1.0);
    for w in ep.trajectory[..=i].windows(2) {
        let (x0, y0) = view.px(w[0].0, w[0].1);
        let (x1, y1) = view.px(w[1].0, w[1].1);
        canvas.line(
            x0,
            y0,
            x1,
            y1,
            tw,
            if w[1].2 { Color::TrajectoryCost } else { Color::Trajectory },
        );
    }
    for c in &s.cylinders[s.moving_from..] {
        let (x, y) = view.px(c[0], c[1]);
        canvas.disk(x, y, c[2] * k, Color::Moving);
    }
    // Lidar rays, the robot, then the rays of active properties in red on top of it.
    let hot: Vec<usize> =
        frame.active.iter().flat_map(|&p| ep.properties[p].1.iter().copied()).collect();
    let (rx, ry) = view.px(s.pose.x, s.pose.y);
    let r = s.robot_radius * k;
    for pass in [false, true] {
        if pass {
            canvas.disk(rx, ry, r, Color::Robot);
            let (hx, hy) = (rx + 0.8 * r * s.pose.theta.cos(), ry - 0.8 * r * s.pose.theta.sin());
            canvas.line(rx, ry, hx, hy, (r * 0.25).max(1.5), Color::Heading);
            if !hot.is_empty() {
                canvas.ring(
                    rx,
                    ry,
                    r + (k * 0.012).max(1.5),
                    (k * 0.012).max(1.5),
                    Color::RayActive,
                );
            }
        }
        for (j, &(angle, range)) in s.rays.iter().enumerate() {
            let active = hot.contains(&j);
            if active != pass {
                continue;
            }
            let (ex, ey) = view.px(s.pose.x + range * angle.cos(), s.pose.y + range * angle.sin());
            let (c, w) = if active {
                (Color::RayActive, (k * 0.015).max(2.0))
            } else {
                (Color::Ray, (k * 0.006).max(1.0))
            };
            canvas.line(rx, ry, ex, ey, w, c);
            if range < s.max_range {
                canvas.disk(
                    ex,
                    ey,
                    (k * 0.015).max(1.5),
                    if active { Color::RayActive } else { Color::Hit },
                );
            }
        }
    }
    // Caption (vector formats only).
    let active: Vec<&str> = frame.active.iter().map(|&p| ep.properties[p].0.as_str()).collect();
    let caption = format!(
        "{}  step {}  return {:.2}  cost {}  goals {}{}",
        ep.task,
        frame.step,
        frame.ret,
        frame.cost,
        frame.goals,
        if active.is_empty() { String::new() } else { format!("  active: {}", active.join(", ")) }
    );
    canvas.text(view.margin, view.margin * 0.75, view.margin * 0.6, &caption);
}
