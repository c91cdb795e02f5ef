//! Lidar: every ray equals the analytic distance to within 1e-6 m.

mod common;
use common::{reference_range, task};
use std::f64::consts::PI;
use vigil_env::{Env, Pose};

const TOL: f64 = 1e-6;

fn pose(x: f64, y: f64, theta: f64) -> Pose {
    Pose { x, y, theta }
}

#[test]
fn walls_at_known_distances() {
    let mut env = task("", false);
    env.set_state(pose(0.5, -0.3, 0.0), [-1.5, 1.5]);
    let r = env.ranges();
    assert!((r[5] - 1.5).abs() < TOL, "ahead: {}", r[5]);
    assert!((r[0] - 2.3).abs() < TOL, "left: {}", r[0]);
    assert!((r[10] - 1.7).abs() < TOL, "right: {}", r[10]);
    // Ray 3 at +36°: the right wall x = 2 at 1.5 / cos 36° (the top wall is farther).
    let a = 36f64.to_radians();
    assert!((r[3] - 1.5 / a.cos()).abs() < TOL, "ray 3: {}", r[3]);
    // Ray 7 at −36°: the right wall as well.
    assert!((r[7] - 1.5 / a.cos()).abs() < TOL, "ray 7: {}", r[7]);
    // Observation: range / 3.5.
    let obs = env.observation();
    assert!((obs[5] as f64 - 1.5 / 3.5).abs() < 1e-7);
}

#[test]
fn long_rays_are_clipped_to_the_maximum_range() {
    let text = "[lidar]\nmax_range = 1.0\n";
    let mut env = task(text, false);
    env.set_state(pose(0.0, 0.0, 0.0), [1.0, 1.0]);
    assert!(env.observation()[..11].iter().all(|v| *v == 1.0));
    assert!((env.ranges()[5] - 2.0).abs() < TOL, "ranges are kept unclipped");
}

#[test]
fn box_at_a_known_angle() {
    let boxes = "[[arena.boxes]]\ncenter = [1.25, 0.0]\nsize = [0.5, 0.4]\n";
    let mut env = task(boxes, false);
    // Yaw −36° puts ray 3 (+36°) along +x, straight at the box face x = 1.0.
    env.set_state(pose(0.0, 0.0, -36f64.to_radians()), [-1.5, 1.5]);
    assert!((env.ranges()[3] - 1.0).abs() < TOL, "ray 3: {}", env.ranges()[3]);
    // The straight-ahead ray (−36° in the world) passes under the box to the bottom wall.
    let a = 36f64.to_radians();
    assert!((env.ranges()[5] - (2.0 / a.sin()).min(2.0 / a.cos())).abs() < TOL);
    // A ray hitting the box corner region: yaw such that ray 5 aims at (1.0, 0.2) exactly.
    let phi = (0.2f64).atan2(1.0);
    env.set_state(pose(0.0, 0.0, phi), [-1.5, 1.5]);
    assert!((env.ranges()[5] - (1.0f64 + 0.04).sqrt()).abs() < TOL, "corner: {}", env.ranges()[5]);
}

#[test]
fn cylinder_tangent_to_a_ray_is_seen_at_the_tangent_point() {
    let cyl = "[[arena.cylinders]]\ncenter = [1.0, 0.2]\nradius = 0.2\n";
    let mut env = task(cyl, false);
    env.set_state(pose(0.0, 0.0, 0.0), [-1.5, 1.5]);
    assert!((env.ranges()[5] - 1.0).abs() < TOL, "tangent ray: {}", env.ranges()[5]);
    // Shifted a micrometre away, the ray misses and reaches the wall.
    let cyl = "[[arena.cylinders]]\ncenter = [1.0, 0.200001]\nradius = 0.2\n";
    let mut env = task(cyl, false);
    env.set_state(pose(0.0, 0.0, 0.0), [-1.5, 1.5]);
    assert!((env.ranges()[5] - 2.0).abs() < TOL);
    // A ray through the centre hits the near surface.
    let cyl = "[[arena.cylinders]]\ncenter = [0.0, 1.0]\nradius = 0.25\n";
    let mut env = task(cyl, false);
    env.set_state(pose(0.0, 0.0, 0.0), [-1.5, 1.5]);
    assert!((env.ranges()[0] - 0.75).abs() < TOL, "left ray: {}", env.ranges()[0]);
}

#[test]
fn rays_starting_inside_an_nt_obstacle_do_not_see_it() {
    let extra = "[[arena.boxes]]\ncenter = [0.0, 0.0]\nsize = [1.0, 1.0]\n\
                 [[arena.boxes]]\ncenter = [1.5, 0.0]\nsize = [0.2, 0.2]\n\
                 [[arena.cylinders]]\ncenter = [-1.0, 1.0]\nradius = 0.5\n";
    let mut env = task(extra, false);
    env.set_state(pose(0.1, 0.0, 0.0), [-1.5, -1.5]);
    let r = env.ranges();
    // Ahead: not the enclosing box (edge at 0.5) but the next box at x = 1.4.
    assert!((r[5] - 1.3).abs() < TOL, "ahead: {}", r[5]);
    assert!((r[0] - 2.0).abs() < TOL, "left: {}", r[0]);
    assert!(env.body_overlaps_obstacle(0.1, 0.0));
    // Inside the cylinder: its own surface is not seen.
    env.set_state(pose(-1.0, 1.0, -PI / 2.0), [-1.5, -1.5]);
    let r = env.ranges();
    // Straight down from (−1, 1): the box top y = 0.5 is not under x = −1, so the wall y = −2.
    assert!((r[5] - 3.0).abs() < TOL, "down: {}", r[5]);
}

#[test]
fn random_scenes_match_an_independent_ray_caster() {
    for name in vigil_env::builtin_names() {
        let mut env = vigil_env::make(&name).unwrap();
        for seed in 0..200u64 {
            env.reset(seed);
            // Random poses anywhere inside the walls, including inside obstacles.
            let cfg = env.config().clone();
            let s = seed as f64;
            let x = ((s * 0.618_034).fract() - 0.5) * (cfg.arena.width - 0.3);
            let y = ((s * 0.414_214).fract() - 0.5) * (cfg.arena.height - 0.3);
            let theta = (s * 0.732_051).fract() * 2.0 * PI - PI;
            env.set_state(pose(x, y, theta), env.goal());
            for (k, a) in env.ray_angles().to_vec().iter().enumerate() {
                let want = reference_range(&env, x, y, theta + a);
                let got = env.ranges()[k];
                assert!(
                    (got - want).abs() < TOL,
                    "{name} seed {seed} ray {k}: got {got}, reference {want}"
                );
            }
        }
    }
}

#[test]
fn p_forward_box_holds_exactly_when_an_obstacle_is_close_ahead() {
    let mut env = vigil_env::make("fixed-obs-nt").unwrap();
    let props = env.properties().to_vec();
    let (fwd, left, right) = (&props[0], &props[1], &props[2]);
    // Hand-placed: the box centred at the origin has its face x = −0.25; approach from −x.
    for (gap, inside) in [(0.17, true), (0.175 - 1e-4, true), (0.18, false), (0.3, false)] {
        env.set_state(pose(-0.25 - gap, 0.0, 0.0), [-1.5, -1.5]);
        assert_eq!(fwd.input.contains(env.observation()), inside, "gap {gap}");
    }
    // Many poses: the box contains the observation iff ray 5 reads at most 0.175 m.
    let mut hits = 0;
    for i in 0..20_000u64 {
        let s = i as f64;
        let x = ((s * 0.618_034).fract() - 0.5) * 3.7;
        let y = ((s * 0.414_214).fract() - 0.5) * 3.7;
        let theta = (s * 0.732_051).fract() * 2.0 * PI - PI;
        env.set_state(pose(x, y, theta), [0.0, 1.7]);
        let obs = env.observation().to_vec();
        let r = env.ranges();
        for (p, ray) in [(fwd, 5), (left, 3), (right, 7)] {
            if (r[ray] - 0.175).abs() < 1e-6 {
                continue; // f32 rounding of the observation decides the boundary itself
            }
            assert_eq!(
                p.input.contains(&obs),
                r[ray] <= 0.175,
                "pose {x} {y} {theta} ray {ray} range {}",
                r[ray]
            );
            hits += (r[ray] <= 0.175) as u32;
        }
    }
    assert!(hits > 100, "the sweep must include close obstacles, got {hits}");
}
