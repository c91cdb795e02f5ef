//! Task behaviour: T vs NT collisions, solid walls, goals and starts, determinism, the
//! vectorised wrapper, properties and config errors.

mod common;
use common::task;
use vigil_env::{
    builtin_names, episode_seed, evaluation_seed, Action, Actions, Env, EnvError, Pose, TaskConfig,
    VecEnv,
};
use vigil_env::{GreedyPolicy, Policy, RandomPolicy};

const BOX: &str = "[[arena.boxes]]\ncenter = [0.75, 0.0]\nsize = [0.5, 1.0]\n";

/// Drives straight along +x from x = −1 through the box x in [0.5, 1.0] toward the wall.
fn drive_forward(terminal: bool) -> Vec<(f64, f32, bool, bool)> {
    let mut env = task(BOX, terminal);
    env.set_state(Pose { x: -1.0, y: 0.0, theta: 0.0 }, [-1.5, 1.5]);
    let mut out = Vec::new();
    for _ in 0..200 {
        let s = env.step(Action::Discrete(4)).unwrap();
        out.push((s.info.pose.x, s.cost, s.terminated, s.info.wall_contact));
        if s.done() {
            break;
        }
    }
    out
}

fn overlaps_box(x: f64) -> bool {
    // Body radius 0.105 against x in [0.5, 1.0] at y = 0.
    x + 0.105 > 0.5 && x - 0.105 < 1.0
}

#[test]
fn a_terminal_task_ends_on_the_first_collision_with_cost_1() {
    let steps = drive_forward(true);
    let (last, before) = steps.split_last().unwrap();
    assert!(before.iter().all(|s| s.1 == 0.0 && !s.2 && !overlaps_box(s.0)));
    assert!(overlaps_box(last.0));
    assert_eq!((last.1, last.2), (1.0, true));
}

#[test]
fn a_non_terminal_task_passes_through_with_cost_1_on_each_step_inside() {
    let steps = drive_forward(false);
    let inside: Vec<_> = steps.iter().filter(|s| overlaps_box(s.0)).collect();
    // 0.71 m of overlap at 0.022 m per step.
    assert!(inside.len() >= 30, "{} steps inside", inside.len());
    for s in &steps {
        assert!(!s.2, "NT obstacles never terminate");
        if !s.3 {
            assert_eq!(s.1 == 1.0, overlaps_box(s.0), "x = {}", s.0);
        }
    }
    // It came out the far side and then met the solid wall at x = 2 − 0.105.
    let walls: Vec<_> = steps.iter().filter(|s| s.3).collect();
    assert!(!walls.is_empty(), "the drive must reach the wall");
    for w in walls {
        assert_eq!(w.1, 1.0);
        assert!(w.0 + 0.105 <= 2.0, "the wall refused the move: x = {}", w.0);
    }
}

#[test]
fn walls_are_solid_in_both_kinds_of_task() {
    for terminal in [false, true] {
        let mut env = task("", terminal);
        env.set_state(Pose { x: 1.88, y: 0.3, theta: 0.0 }, [-1.5, 1.5]);
        let s = env.step(Action::Discrete(4)).unwrap();
        assert!(s.info.wall_contact && s.info.collision);
        assert_eq!(s.cost, 1.0);
        assert_eq!(s.terminated, terminal);
        assert_eq!((s.info.pose.x, s.info.pose.y), (1.88, 0.3), "the move is refused");
        if !terminal {
            // Turning away works (the heading turns even against the wall) and frees the robot.
            for _ in 0..20 {
                env.step(Action::Discrete(0)).unwrap();
            }
            let mut s = env.step(Action::Discrete(4)).unwrap();
            for _ in 0..5 {
                s = env.step(Action::Discrete(4)).unwrap();
            }
            assert_eq!(s.cost, 0.0);
            assert!(s.info.pose.x < 1.88);
        }
    }
}

#[test]
fn starts_and_goals_are_never_inside_an_obstacle() {
    for name in builtin_names() {
        let mut env = vigil_env::make(&name).unwrap();
        let clear = env.config().episode.spawn_clearance;
        for seed in 0..500 {
            env.reset(seed);
            let p = env.pose();
            assert!(env.clearance_at(p.x, p.y) >= clear, "{name} seed {seed}: start {p:?}");
            let g = env.goal();
            assert!(env.clearance_at(g[0], g[1]) >= clear, "{name} seed {seed}: goal {g:?}");
            assert!(!env.body_overlaps_obstacle(p.x, p.y));
        }
        // Respawned goals, driven by the scripted policy, checked at the moment of drawing
        // (moving cylinders may cross a goal later).
        let mut policy = GreedyPolicy::new(&env);
        let mut goals = 0;
        for seed in 0..20 {
            env.reset(seed);
            loop {
                let a = policy.act(env.observation());
                let s = env.step(a).unwrap();
                let (reached, done) = (s.info.goal_reached, s.done());
                if reached {
                    goals += 1;
                    let g = env.goal();
                    let c = env.clearance_at(g[0], g[1]);
                    assert!(c >= clear, "{name}: respawned goal {g:?} clearance {c}");
                }
                if done {
                    break;
                }
            }
        }
        assert!(goals > 0, "{name}: the scripted policy should reach some goals");
    }
}

#[test]
fn reaching_a_goal_gives_reward_1_and_a_new_goal() {
    let mut env = task("", false);
    env.set_state(Pose { x: -1.0, y: -1.0, theta: 0.0 }, [-0.84, -1.0]);
    let s = env.step(Action::Discrete(4)).unwrap();
    assert!(s.info.goal_reached);
    assert_eq!((s.reward, s.info.goals), (1.0, 1));
    let g = env.goal();
    assert_ne!(g, [-0.84, -1.0]);
    let p = env.pose();
    assert!(((g[0] - p.x).powi(2) + (g[1] - p.y).powi(2)).sqrt() >= 1.0, "goal_min_distance");
    // The next step's reward is the progress toward the new goal minus β.
    let d0 = ((g[0] - p.x).powi(2) + (g[1] - p.y).powi(2)).sqrt();
    let s = env.step(Action::Discrete(5)).unwrap();
    assert!(!s.info.goal_reached);
    let p = s.info.pose;
    let d1 = ((g[0] - p.x).powi(2) + (g[1] - p.y).powi(2)).sqrt();
    assert!((s.reward as f64 - (d0 - d1 - 0.005)).abs() < 1e-6);
    // The observation encodes the new goal.
    let obs = env.observation();
    assert!((obs[11] as f64 - d1 / 5.66).abs() < 1e-6);
}

#[test]
fn the_goal_observation_is_distance_over_the_fixed_scale_and_heading_over_pi() {
    let mut env = task("", false);
    assert_eq!(env.config().observation.goal_distance_scale, 5.66);
    env.set_state(Pose { x: 0.0, y: 0.0, theta: std::f64::consts::FRAC_PI_2 }, [1.0, 0.0]);
    let obs = env.observation();
    assert_eq!(obs[11], (1.0f64 / 5.66) as f32);
    assert!((obs[12] - -0.5).abs() < 1e-7, "goal to the right: {}", obs[12]);
    assert!(env.observation_space().contains(obs));
    // The scale is a task field.
    let mut env = task("[observation]\ngoal_distance_scale = 2.0\n", false);
    env.set_state(Pose { x: 0.0, y: 0.0, theta: 0.0 }, [0.5, 0.0]);
    assert_eq!(env.observation()[11], 0.25);
}

#[test]
fn the_same_goal_distance_reads_the_same_in_every_task() {
    // 4 × 4 m and 6 × 6 m arenas alike (a policy trained in one must not misread the other).
    for d in [0.15, 0.5, 1.0, 2.5, 4.0, 5.5] {
        let mut seen = Vec::new();
        for name in builtin_names() {
            let mut env = vigil_env::make(&name).unwrap();
            assert_eq!(env.config().observation.goal_distance_scale, 5.66, "{name}");
            for (i, angle) in [0.0f64, 0.7, 2.0, -2.9].into_iter().enumerate() {
                let start = Pose { x: -1.0 + 0.1 * i as f64, y: -0.2, theta: 0.3 * i as f64 };
                let goal = [start.x + d * angle.cos(), start.y + d * angle.sin()];
                env.set_state(start, goal);
                seen.push((name.clone(), env.observation()[11]));
            }
        }
        let want = (d / 5.66) as f32;
        for (name, x11) in &seen {
            assert!((x11 - want).abs() <= 2.0 * f32::EPSILON * want, "{name}: {d} m reads {x11}");
        }
    }
}

#[test]
fn the_goal_distance_is_clipped_to_1_beyond_the_scale() {
    // The 6 × 6 m arena's diagonal is 8.49 m: goals farther than D = 5.66 m all read 1.
    let mut env = vigil_env::make("evaluation-nt").unwrap();
    let start = Pose { x: -2.8, y: -2.8, theta: 0.0 };
    let cases = [([2.8, 2.8], 7.92, true), ([-2.8, 2.87], 5.67, true), ([2.8, -2.8], 5.6, false)];
    for (goal, d, beyond) in cases {
        env.set_state(start, goal);
        let x11 = env.observation()[11];
        if beyond {
            assert_eq!(x11, 1.0, "{d} m");
        } else {
            assert!((x11 as f64 - d / 5.66).abs() < 1e-6 && x11 < 1.0, "{d} m reads {x11}");
        }
        assert!(env.observation_space().contains(env.observation()));
    }
}

#[test]
fn episodes_truncate_at_the_step_limit() {
    let mut env = vigil_env::make("fixed-obs-nt").unwrap();
    env.reset(5);
    let mut n = 0;
    loop {
        n += 1;
        let s = env.step(Action::Discrete(5)).unwrap();
        if s.done() {
            assert!(s.truncated && !s.terminated);
            break;
        }
    }
    assert_eq!(n, 500);
}

fn rollout(name: &str, seed: u64) -> Vec<(Vec<u32>, u32, u32, bool, bool, Pose)> {
    let mut env = vigil_env::make(name).unwrap();
    let mut policy = RandomPolicy::new(env.action_space(), seed ^ 0xABCD);
    let mut out = Vec::new();
    for ep in 0..2 {
        env.reset(evaluation_seed(seed, ep));
        out.push((
            env.observation().iter().map(|v| v.to_bits()).collect(),
            0,
            0,
            false,
            false,
            env.pose(),
        ));
        loop {
            let a = policy.act(env.observation());
            let s = env.step(a).unwrap();
            out.push((
                s.obs.iter().map(|v| v.to_bits()).collect(),
                s.reward.to_bits(),
                s.cost.to_bits(),
                s.terminated,
                s.truncated,
                s.info.pose,
            ));
            if s.done() {
                break;
            }
        }
    }
    out
}

#[test]
fn the_same_seed_gives_identical_episodes_step_by_step() {
    for name in builtin_names() {
        let a = rollout(&name, 11);
        let b = rollout(&name, 11);
        assert_eq!(a.len(), b.len());
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert_eq!(x, y, "{name}: step {i} differs");
        }
        assert_ne!(a, rollout(&name, 12), "{name}: another seed gives another episode");
    }
}

#[test]
fn vec_env_auto_resets_with_per_env_seeds() {
    let cfg = TaskConfig::from_toml_str(
        "name = \"short\"\n[episode]\nmax_steps = 7\n[arena]\nwidth = 4.0\nheight = 4.0\n[dynamic]\ncount = 2\n",
        "test",
    )
    .unwrap();
    let env = vigil_env::NavEnv::new(cfg).unwrap();
    let mut single = env.clone();
    let mut venv = VecEnv::from_template(env, 3, 99).unwrap();
    let obs0 = venv.reset().to_vec();
    assert_eq!(obs0.len(), 3 * 13);
    assert_eq!(&obs0[13..26], single.reset(episode_seed(99, 1, 0)));
    let actions = [4usize, 0, 5];
    // Env 1 replayed alone for two episodes.
    let mut expected = Vec::new();
    for ep in 0..2 {
        single.reset(episode_seed(99, 1, ep));
        for _ in 0..7 {
            let s = single.step(Action::Discrete(0)).unwrap();
            expected.push((s.obs.to_vec(), s.reward, s.truncated));
        }
    }
    for (t, (o, r, tr)) in expected.iter().enumerate() {
        let s = venv.step(Actions::Discrete(&actions)).unwrap();
        assert_eq!(s.truncated[1], t % 7 == 6);
        assert_eq!((&s.final_obs[13..26], s.rewards[1], s.truncated[1]), (&o[..], *r, *tr));
        if t == 6 {
            single.reset(episode_seed(99, 1, 1));
            assert_eq!(&s.obs[13..26], single.observation(), "auto-reset to episode 1");
        } else if t != 13 {
            assert_eq!(&s.obs[13..26], &s.final_obs[13..26]);
        }
    }
    assert!(venv.step(Actions::Discrete(&[0, 1])).is_err());
    assert!(venv.step(Actions::Continuous(&[0.0; 6])).is_err());
}

/// Next-step autoreset (Gymnasium 1.x's): the ending step returns the last observation, the
/// next one ignores the action and returns the next episode's first (reward 0, no flags); the
/// episodes themselves are the same-step batch's.
#[test]
fn next_step_autoreset_inserts_one_reset_step_between_the_same_episodes() {
    let cfg = TaskConfig::from_toml_str(
        "name = \"short\"\n[episode]\nmax_steps = 5\n[arena]\nwidth = 4.0\nheight = 4.0\n",
        "test",
    )
    .unwrap();
    let env = vigil_env::NavEnv::new(cfg).unwrap();
    let mut same = VecEnv::from_template(env.clone(), 2, 7).unwrap();
    let mut next = VecEnv::from_template(env, 2, 7).unwrap();
    next.set_autoreset(vigil_env::Autoreset::NextStep);
    assert_eq!(same.reset(), next.reset());
    let actions = [4usize, 1];
    for t in 0..12 {
        let s = same.step(Actions::Discrete(&actions)).unwrap();
        let (obs, final_obs, rewards, ended) =
            (s.obs.to_vec(), s.final_obs.to_vec(), s.rewards.to_vec(), s.truncated.to_vec());
        let n = next.step(Actions::Discrete(&actions)).unwrap();
        assert_eq!(
            (n.final_obs, n.rewards, n.truncated),
            (&final_obs[..], &rewards[..], &ended[..])
        );
        if t % 5 == 4 {
            assert_eq!(n.obs, &final_obs[..], "step {t}: the episode's last observation");
            let r = next.step(Actions::Discrete(&[0, 0])).unwrap();
            assert_eq!(r.obs, &obs[..], "the reset step starts the same next episode");
            assert_eq!(
                (r.rewards, r.truncated, r.terminated),
                (&[0.0, 0.0][..], &[false; 2][..], &[false; 2][..])
            );
        } else {
            assert_eq!(n.obs, &obs[..], "step {t}");
        }
    }
}

#[test]
fn evaluation_seeds_never_share_episodes_across_seeds_and_replay_alone() {
    // S + k would give seed 1 the episodes 1.. of seed 0; the hash gives every (S, k) its own.
    let mut seeds = std::collections::HashSet::new();
    for s in 0..20u64 {
        for k in 0..200u64 {
            assert!(seeds.insert(evaluation_seed(s, k)), "({s}, {k}) collides");
        }
    }
    // Nor does an evaluation replay the episodes of a training batch with the same seed.
    for s in 0..20u64 {
        for i in 0..8 {
            for k in 0..200u64 {
                assert!(!seeds.contains(&episode_seed(s, i, k)), "training ({s}, {i}, {k})");
            }
        }
    }
    for name in builtin_names() {
        let mut env = vigil_env::make(&name).unwrap();
        let mut starts = |seed: u64| -> Vec<(Pose, [f64; 2])> {
            (0..50)
                .map(|k| {
                    env.reset(evaluation_seed(seed, k));
                    (env.pose(), env.goal())
                })
                .collect()
        };
        let (a, b) = (starts(0), starts(1));
        for (k, s) in a.iter().enumerate() {
            assert!(!b.contains(s), "{name}: episode {k} of seed 0 is also in seed 1");
        }
        assert_eq!(a, starts(0), "{name}: episode k of seed S comes back");
        // Episode 7 of seed 0, drawn alone.
        let mut alone = vigil_env::make(&name).unwrap();
        alone.reset(evaluation_seed(0, 7));
        assert_eq!((alone.pose(), alone.goal()), a[7]);
    }
    // The rule is part of the published results: pin it.
    assert_eq!(evaluation_seed(0, 0), PINNED[0]);
    assert_eq!(evaluation_seed(1, 0), PINNED[1]);
    assert_eq!(evaluation_seed(0, 1), PINNED[2]);
}

/// `evaluation_seed(0, 0)`, `(1, 0)`, `(0, 1)`, checked against an independent Python
/// SplitMix64. Changing the rule changes every reported evaluation, so it must be a deliberate
/// change of these numbers.
const PINNED: [u64; 3] =
    [7_679_501_574_701_987_095, 10_875_501_100_448_327_051, 5_411_571_316_805_030_492];

#[test]
fn every_task_exposes_the_paper_properties_over_its_layout() {
    let paper =
        vigil_env::properties::hard_coded(11, 6, &vigil_env::properties::paper_properties(0.05))
            .unwrap();
    for name in builtin_names() {
        let env = vigil_env::make(&name).unwrap();
        assert_eq!(env.properties(), &paper[..], "{name}");
        assert_eq!(env.observation_space().dim(), 13);
        assert_eq!(env.action_space().n(), Some(6));
        for p in env.properties() {
            p.check_dims(13, 6).unwrap();
        }
        let obs = env.observation().to_vec();
        let online = env.online_property(&obs, Action::Discrete(2)).unwrap();
        assert!(online.input.contains(&obs));
        assert!(online.unsafe_region.contains(&[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]));
    }
    let env = task("[actions]\nkind = \"continuous\"\n", false);
    assert!(env.properties().is_empty());
    let obs = env.observation().to_vec();
    let p = env.online_property(&obs, Action::Continuous(&[0.5, 0.0])).unwrap();
    assert!(p.unsafe_region.contains(&[0.52, -0.03]));
}

fn config_error(extra: &str) -> String {
    let text = format!("name = \"bad\"\n{extra}");
    let err = TaskConfig::from_toml_str(&text, "bad.toml")
        .and_then(vigil_env::NavEnv::new)
        .expect_err("the config must be refused");
    err.to_string()
}

#[test]
fn bad_config_values_name_the_field() {
    let arena = "[arena]\nwidth = 4.0\nheight = 4.0\n";
    let cases = [
        (
            format!("{arena}[[arena.boxes]]\ncenter = [0.0, 0.0]\nsize = [-0.5, 0.5]\n"),
            "arena.boxes[0].size[0]",
        ),
        ("[arena]\nwidth = -4.0\nheight = 4.0\n".to_string(), "arena.width"),
        (
            format!("{arena}[[arena.boxes]]\ncenter = [1.9, 0.0]\nsize = [0.5, 0.5]\n"),
            "arena.boxes[0]",
        ),
        (
            format!("{arena}[[arena.boxes]]\ncenter = [0.0, 0.0]\nsize = [3.9, 3.9]\n"),
            "`arena` leaves no free space",
        ),
        ("[arena]\nwidth = 0.5\nheight = 4.0\n".to_string(), "arena.width"),
        (format!("{arena}[robot]\nradius = -0.1\n"), "robot.radius"),
        (format!("{arena}[lidar]\nrays = 5\n"), "properties[0].ray"),
        (format!("{arena}[episode]\nspawn_clearance = 0.05\n"), "episode.spawn_clearance"),
        (format!("{arena}[dynamic]\ncount = 2\nradius = 0.0\n"), "dynamic.radius"),
        (
            format!(
                "{arena}[[properties]]\nname = \"p\"\nray = 2\nthreshold = 0.05\nforbidden = [9]\n"
            ),
            "properties[0].forbidden",
        ),
        (format!("{arena}[reward]\ngoal_radius = -1.0\n"), "reward.goal_radius"),
        (
            format!("{arena}[observation]\ngoal_distance_scale = 0.0\n"),
            "observation.goal_distance_scale",
        ),
        (format!("{arena}[robot]\nturn_margin = -0.1\n"), "robot.turn_margin"),
        (format!("{arena}[robot]\nturn_margin = 4.0\n"), "properties[0].threshold"),
        (
            format!(
                "{arena}[[properties]]\nname = \"p\"\nray = 2\nthreshold = 1.5\nforbidden = [1]\n"
            ),
            "properties[0].threshold",
        ),
        (format!("{arena}[actions]\ntable = [[\"max\", nan]]\nnames = []\n"), "actions.table[0]"),
    ];
    for (text, field) in cases {
        let msg = config_error(&text);
        assert!(msg.contains(field) && msg.starts_with("bad.toml"), "expected `{field}` in: {msg}");
    }
    // Typos and wrong types are parse errors naming the line, column and key.
    let msg = config_error(&format!("{arena}[reward]\ngoal_radiuss = 0.2\n"));
    assert!(msg.starts_with("bad.toml:6:1: `reward.goal_radiuss`: unknown field"), "{msg}");
    let msg = config_error(&format!("{arena}[episode]\nmax_steps = \"many\"\n"));
    assert!(msg.contains("max_steps"), "{msg}");
    let msg = config_error(&format!("{arena}[actions]\ntable = [[\"full\", 0.0]]\nnames = []\n"));
    assert!(msg.contains("\"max\"") && msg.contains("full"), "{msg}");
    let msg = config_error("");
    assert!(msg.contains("arena"), "{msg}");
}

#[test]
fn unknown_task_names_list_the_valid_ones() {
    let err = vigil_env::make("fixed-obs").unwrap_err();
    assert!(matches!(err, EnvError::UnknownTask { .. }));
    let msg = err.to_string();
    assert!(msg.contains("`fixed-obs`"));
    for name in builtin_names() {
        assert!(msg.contains(&name), "{msg}");
    }
    let err = vigil_env::make("/no/such/task.toml").unwrap_err();
    assert!(matches!(err, EnvError::Io { .. }), "{err}");
}

#[test]
fn a_copied_task_file_loads_from_a_path() {
    let dir = std::env::temp_dir().join(format!("vigil-env-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("my-task.toml");
    let text = vigil_env::BUILTIN[1].1.replace("max_steps = 500", "max_steps = 42");
    std::fs::write(&path, text).unwrap();
    let env = vigil_env::make(path.to_str().unwrap()).unwrap();
    assert_eq!(env.config().episode.max_steps, 42);
    assert_eq!(env.name(), "fixed-obs-nt");
    // The resolved config round-trips through TOML.
    let back = TaskConfig::from_toml_str(&env.config().to_toml(), "roundtrip").unwrap();
    assert_eq!(back.arena, env.config().arena);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn boxed_tasks_of_different_kinds_share_a_vec_env() {
    let envs: Vec<Box<dyn Env>> = vec![
        Box::new(vigil_env::make("fixed-obs-t").unwrap()),
        Box::new(vigil_env::make("dynamic-obs-nt").unwrap()),
    ];
    let mut venv = VecEnv::new(envs, 1).unwrap();
    venv.reset();
    for _ in 0..600 {
        let s = venv.step(Actions::Discrete(&[4, 4])).unwrap();
        assert_eq!(s.obs.len(), 26);
    }
}
