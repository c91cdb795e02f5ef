//! The hard-coded properties' lidar threshold belongs to the robot: (radius + 0.07 m) / 3.5,
//! 0.05 for the Burger and 0.083 for the Waffle Pi, whose 0.22 m body would otherwise overlap
//! an obstacle whenever a 0.05 box is entered.

mod common;
use common::task;
use vigil_env::properties::{hard_coded, paper_properties};
use vigil_env::{builtin_names, Env, NavEnv, Pose, TaskConfig};

const WAFFLE: &str = "[robot]\nprofile = \"waffle-pi\"\n";

/// (ray, upper bound) of each property's constrained lidar input.
fn thresholds(env: &NavEnv) -> Vec<(String, usize, f64)> {
    env.properties()
        .iter()
        .map(|p| {
            let ray = vigil_env::properties::constrained_inputs(p, env.observation_space());
            assert_eq!(ray.len(), 1, "{}: one constrained ray", p.name);
            (p.name.clone(), ray[0], p.input.bounds().hi()[ray[0]])
        })
        .collect()
}

#[test]
fn the_burger_keeps_the_papers_005_and_the_waffle_pi_gets_0083() {
    let burger = task("", false);
    assert_eq!(burger.config().property_threshold(), 0.05);
    assert_eq!(burger.properties(), &hard_coded(11, 6, &paper_properties(0.05)).unwrap()[..]);
    let waffle = task(WAFFLE, false);
    let t = waffle.config().property_threshold();
    assert!((t - (0.22 + 0.07) / 3.5).abs() < 1e-12, "{t}");
    assert_eq!(format!("{t:.3}"), "0.083");
    let want = [("p_forward", 5), ("p_left", 3), ("p_right", 7)];
    let got = thresholds(&waffle);
    for ((name, ray), (gname, gray, hi)) in want.iter().zip(&got) {
        assert_eq!((*name, *ray), (gname.as_str(), *gray));
        assert_eq!(*hi, t, "{name}");
    }
    // Only the threshold differs from the paper's boxes.
    assert_eq!(waffle.properties(), &hard_coded(11, 6, &paper_properties(t)).unwrap()[..]);
}

#[test]
fn every_built_in_task_switched_to_the_waffle_pi_gets_its_thresholds() {
    for (name, text) in vigil_env::BUILTIN {
        assert!(builtin_names().contains(&name.to_string()));
        let text = text.replace("profile = \"burger\"", "profile = \"waffle-pi\"");
        let env = NavEnv::new(TaskConfig::from_toml_str(&text, name).unwrap()).unwrap();
        for (p, _, hi) in thresholds(&env) {
            assert!((hi - 0.29 / 3.5).abs() < 1e-12, "{name} {p}: {hi}");
        }
    }
}

#[test]
fn the_threshold_follows_radius_margin_and_range_and_a_property_may_set_its_own() {
    let t = |extra: &str| task(extra, false).config().property_threshold();
    assert_eq!(t("[robot]\nturn_margin = 0.105\n"), 0.06);
    assert_eq!(t("[robot]\nradius = 0.2\n"), 0.077142857143);
    assert_eq!(t("[lidar]\nmax_range = 1.75\n"), 0.1);
    let own = "[[properties]]\nname = \"p\"\nray = 5\nthreshold = 0.2\nforbidden = [4]\n";
    for profile in ["", WAFFLE] {
        let env = task(&format!("{profile}{own}"), false);
        assert_eq!(thresholds(&env), vec![("p".to_string(), 5, 0.2)]);
    }
}

/// A Waffle Pi facing a box face at `face` metres from its centre, straight ahead.
fn facing(face: f64, robot: &str) -> NavEnv {
    let wall = format!("[[arena.boxes]]\ncenter = [{}, 0.0]\nsize = [0.5, 1.0]\n", face + 0.25);
    let mut env = task(&format!("{robot}{wall}"), false);
    env.set_state(Pose { x: 0.0, y: 0.0, theta: 0.0 }, [-1.5, 1.5]);
    env
}

#[test]
fn p_forward_holds_exactly_when_the_front_ray_reads_at_most_radius_plus_007() {
    for (robot, radius) in [(WAFFLE, 0.22), ("", 0.105)] {
        let edge = radius + 0.07;
        for (face, inside) in
            [(edge - 0.01, true), (edge - 0.001, true), (edge + 0.001, false), (edge + 0.01, false)]
        {
            let env = facing(face, robot);
            assert!((env.ranges()[5] - face).abs() < 1e-12, "ray 5 sees the face");
            let obs = env.observation();
            let p_forward = &env.properties()[0];
            assert_eq!(p_forward.name, "p_forward");
            assert_eq!(
                p_forward.input.contains(obs),
                inside,
                "radius {radius}: face at {face} m, x5 = {}",
                obs[5]
            );
            // The side properties watch the ±36° rays, which see the face farther away.
            assert!(!env.properties()[1].input.contains(obs));
            assert!(!env.properties()[2].input.contains(obs));
        }
    }
    // A Waffle Pi entering its box is not yet touching the obstacle (the old 0.05 box, 0.175
    // m from the centre, lay inside its 0.22 m body).
    let env = facing(0.22 + 0.07 - 0.001, WAFFLE);
    assert!(env.properties()[0].input.contains(env.observation()));
    assert!(!env.body_overlaps_obstacle(0.0, 0.0));
}
