//! Kinematics: each action moves the robot along exactly the arc its (v, ω) gives in dt, and
//! speeds never exceed the robot's limits.

mod common;
use common::task;
use vigil_env::{Action, Env, Pose};

/// The closed-form unicycle arc, written the textbook way (independent of the simulator's
/// chord form).
fn textbook_arc(p: Pose, v: f64, w: f64, dt: f64) -> Pose {
    if w == 0.0 {
        return Pose {
            x: p.x + v * dt * p.theta.cos(),
            y: p.y + v * dt * p.theta.sin(),
            theta: p.theta,
        };
    }
    let th = p.theta + w * dt;
    Pose {
        x: p.x + v / w * (th.sin() - p.theta.sin()),
        y: p.y - v / w * (th.cos() - p.theta.cos()),
        theta: th,
    }
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(2.0 * std::f64::consts::PI);
    d.min(2.0 * std::f64::consts::PI - d)
}

#[test]
fn every_discrete_action_follows_its_arc() {
    let mut env = task("", false);
    let table = [(0.06, 2.0), (0.12, 1.0), (0.12, -1.0), (0.06, -2.0), (0.22, 0.0), (0.0, 0.0)];
    for (a, &(v, w)) in table.iter().enumerate() {
        assert_eq!(env.velocities(Action::Discrete(a)).unwrap(), (v, w));
        for k in 0..50 {
            let theta = -3.1 + 0.124 * k as f64;
            let start = Pose { x: 0.3, y: -0.4, theta };
            env.set_state(start, [1.5, 1.5]);
            let s = env.step(Action::Discrete(a)).unwrap();
            let want = textbook_arc(start, v, w, 0.1);
            let got = s.info.pose;
            assert!(
                (got.x - want.x).abs() < 1e-12 && (got.y - want.y).abs() < 1e-12,
                "action {a}: {got:?} vs {want:?}"
            );
            assert!(angle_diff(got.theta, want.theta) < 1e-12);
            assert!(got.theta > -std::f64::consts::PI && got.theta <= std::f64::consts::PI);
            // The arc length travelled is v·dt (a chord never exceeds it).
            let moved = ((got.x - start.x).powi(2) + (got.y - start.y).powi(2)).sqrt();
            assert!(moved <= v * 0.1 + 1e-15);
        }
    }
}

#[test]
fn continuous_actions_map_to_the_limits_and_never_exceed_them() {
    let mut env = task("[actions]\nkind = \"continuous\"\n", false);
    assert_eq!(env.action_space().dim(), 2);
    assert_eq!(env.velocities(Action::Continuous(&[1.0, 1.0])).unwrap(), (0.22, 2.84));
    assert_eq!(env.velocities(Action::Continuous(&[-1.0, -1.0])).unwrap(), (0.0, -2.84));
    let (v, w) = env.velocities(Action::Continuous(&[0.0, 0.5])).unwrap();
    assert!((v - 0.11).abs() < 1e-12 && (w - 1.42).abs() < 1e-12);
    // Finite values beyond [−1, 1] are clamped (non-finite ones are errors: tests/actions.rs).
    for a in [[5.0, -9.0], [-3.0, 1e30], [f32::MAX, f32::MIN]] {
        let (v, w) = env.velocities(Action::Continuous(&a)).unwrap();
        assert!((0.0..=0.22).contains(&v) && w.abs() <= 2.84, "{a:?} -> ({v}, {w})");
        let start = Pose { x: 0.0, y: 0.0, theta: 0.3 };
        env.set_state(start, [1.5, 1.5]);
        let p = env.step(Action::Continuous(&a)).unwrap().info.pose;
        let moved = ((p.x - start.x).powi(2) + (p.y - start.y).powi(2)).sqrt();
        assert!(moved <= 0.22 * 0.1 + 1e-15);
        assert!(angle_diff(p.theta, start.theta) <= 2.84 * 0.1 + 1e-12);
    }
}

#[test]
fn the_waffle_pi_profile_clamps_the_action_table_and_drives_forward_at_its_own_limit() {
    let mut env = task("[robot]\nprofile = \"waffle-pi\"\n", false);
    let lim = env.limits();
    assert_eq!((lim.max_linear_speed, lim.max_angular_speed, lim.radius), (0.26, 1.82, 0.22));
    assert_eq!(env.velocities(Action::Discrete(0)).unwrap(), (0.06, 1.82));
    assert_eq!(env.velocities(Action::Discrete(1)).unwrap(), (0.12, 1.0));
    assert_eq!(env.velocities(Action::Discrete(2)).unwrap(), (0.12, -1.0));
    assert_eq!(env.velocities(Action::Discrete(3)).unwrap(), (0.06, -1.82));
    assert_eq!(env.velocities(Action::Discrete(4)).unwrap(), (0.26, 0.0), "forward: full speed");
    assert_eq!(env.velocities(Action::Discrete(5)).unwrap(), (0.0, 0.0));
    assert_eq!(env.action_table()[4], (0.26, 0.0));
    // And the step moves it 0.026 m straight ahead.
    env.set_state(Pose { x: 0.0, y: 0.0, theta: 0.0 }, [1.5, 1.5]);
    let p = env.step(Action::Discrete(4)).unwrap().info.pose;
    assert!((p.x - 0.026).abs() < 1e-15 && p.y == 0.0, "{p:?}");
    // The built-in task files say "max" too: switching the profile is one line.
    let text = vigil_env::BUILTIN[1].1.replace("\"burger\"", "\"waffle-pi\"");
    let waffle = vigil_env::NavEnv::new(
        vigil_env::TaskConfig::from_toml_str(&text, "waffle fixed-obs-nt").unwrap(),
    )
    .unwrap();
    assert_eq!(waffle.velocities(Action::Discrete(4)).unwrap(), (0.26, 0.0));
    // An override of the profile's speed is the new full speed.
    let env = task("[robot]\nmax_linear_speed = 0.1\n", false);
    assert_eq!(env.velocities(Action::Discrete(4)).unwrap(), (0.1, 0.0));
    let env = task("[robot]\nprofile = \"waffle-pi\"\n[actions]\nkind = \"continuous\"\n", false);
    assert_eq!(env.velocities(Action::Continuous(&[1.0, -1.0])).unwrap(), (0.26, -1.82));
}

#[test]
fn moving_cylinders_move_at_their_speed() {
    let mut env = task("[dynamic]\ncount = 2\nspeed = 0.1\n", false);
    env.reset(3);
    env.set_moving_cylinder(0, [0.0, 0.0], [1.0, 0.0]);
    env.set_moving_cylinder(1, [-1.0, -1.0], [-1.0, -0.995]);
    env.set_state(Pose { x: 1.5, y: 1.5, theta: 0.0 }, [-1.5, 1.5]);
    env.step(Action::Discrete(5)).unwrap();
    let c = env.moving_cylinders();
    assert!((c[0][0] - 0.01).abs() < 1e-15 && c[0][1] == 0.0);
    // Arrival: the cylinder stops on its waypoint and heads for a new one.
    assert_eq!(c[1], [-1.0, -0.995]);
    for _ in 0..20 {
        let before = env.moving_cylinders();
        env.step(Action::Discrete(5)).unwrap();
        for (a, b) in before.iter().zip(env.moving_cylinders()) {
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            assert!(d <= 0.01 + 1e-12);
        }
    }
}
