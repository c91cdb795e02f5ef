//! Hardening of the task files: sizes are checked before anything is allocated for
//! them, arenas of any size up to the limit work without an area-sized grid, and every task-file
//! error is one line naming the file, the line and column, the key and what was expected. Each
//! crafted input is built here.

use std::time::Instant;
use vigil_env::{builtin_names, Action, Env, NavEnv, TaskConfig};
use vigil_env::{cell_sides, FREE_CELL, MAX_FREE_CELLS};
use vigil_env::{MAX_ACTIONS, MAX_ARENA_SIDE, MAX_LIDAR_RAYS, MAX_OBSTACLES, MAX_PROPERTIES};

/// A task text with the given arena side(s) and extra TOML.
fn task_text(width: &str, height: &str, extra: &str) -> String {
    format!("name = \"t\"\n[arena]\nwidth = {width}\nheight = {height}\n{extra}")
}

fn build(text: &str) -> Result<NavEnv, String> {
    TaskConfig::from_toml_str(text, "t.toml").and_then(NavEnv::new).map_err(|e| e.to_string())
}

/// The error of a task that must be refused: one line, starting with the file name.
fn refused(text: &str) -> String {
    let Err(msg) = build(text) else { panic!("the task must be refused") };
    assert!(!msg.contains('\n') && msg.starts_with("t.toml"), "{msg}");
    assert!(msg.chars().count() < 600, "{msg}");
    msg
}

#[test]
fn large_arenas_build_fast_and_draw_starts_and_goals_in_free_space() {
    for (w, h) in [("1000", "1000"), ("1e6", "1e6"), ("1e6", "0.7"), ("0.7", "1e6"), ("100", "3")] {
        // A box in a corner and a cylinder, so that clearance is tested against obstacles.
        let (wf, hf): (f64, f64) = (w.parse().unwrap(), h.parse().unwrap());
        let extra = format!(
            "[[arena.cylinders]]\ncenter = [{}, 0.0]\nradius = {}\n[dynamic]\ncount = 3\n",
            wf / 4.0,
            (hf / 8.0).min(wf / 8.0)
        );
        let start = Instant::now();
        let mut env = build(&task_text(w, h, &extra)).unwrap();
        let built = start.elapsed();
        // Far below the seconds an area-sized grid took (or the abort); not a timing test.
        assert!(built.as_secs_f64() < 5.0, "{w} × {h}: built in {built:?}");
        let clear = env.config().episode.spawn_clearance;
        let (mut sx, mut sy) = (0.0f64, 0.0f64);
        let n = 400;
        for seed in 0..n {
            env.reset(seed);
            let p = env.pose();
            let g = env.goal();
            for (x, y) in [(p.x, p.y), (g[0], g[1])] {
                assert!(
                    x.abs() <= wf / 2.0 && y.abs() <= hf / 2.0,
                    "{w} × {h}: ({x}, {y}) outside"
                );
            }
            // Moving cylinders may crowd a sample out (the sampler then settles for static
            // clearance), but nothing static is ever closer than the clearance.
            let statics = env.config().arena.cylinders[0].clone();
            let d = ((p.x - statics.center[0]).powi(2) + (p.y - statics.center[1]).powi(2)).sqrt();
            assert!(d - statics.radius >= clear - 1e-9, "{w} × {h}: start too close");
            sx += p.x.abs();
            sy += p.y.abs();
            for _ in 0..5 {
                let s = env.step(Action::Discrete(4)).unwrap();
                assert!(s.obs.iter().all(|v| v.is_finite()));
            }
        }
        // Uniform over the free space: the mean |x| is about a quarter of the width (a grid
        // stuck in a corner, or the last-resort point, would give a very different one).
        let (mx, my) = (sx / n as f64, sy / n as f64);
        let ok = |m: f64, side: f64| (m - side / 4.0).abs() <= 0.2 * side / 4.0 + 0.2;
        assert!(ok(mx, wf) && ok(my, hf), "{w} × {h}: mean |x| {mx}, |y| {my}");
    }
}

#[test]
fn free_space_missed_by_every_coarse_cell_centre_is_still_found() {
    // A 10⁶ m arena filled by one box but for a 1 m strip along the left wall: no centre of the
    // ~4 km cells has the clearance, yet the strip does; the grid is refined to find it.
    let extra = "[[arena.boxes]]\ncenter = [0.5, 0.0]\nsize = [999999.0, 1000000.0]\n";
    let mut env = build(&task_text("1e6", "1e6", extra)).unwrap();
    for seed in 0..20 {
        env.reset(seed);
        let p = env.pose();
        assert!(env.clearance_at(p.x, p.y) >= 0.3 - 1e-9, "({}, {})", p.x, p.y);
        assert!((-499_999.7..=-499_999.3).contains(&p.x), "{}", p.x);
    }
    // With no free point at all, the error names the arena.
    let full = "[[arena.boxes]]\ncenter = [0.0, 0.0]\nsize = [999999.5, 1000000.0]\n";
    let msg = refused(&task_text("1e6", "1e6", full));
    assert!(msg.contains("`arena` leaves no free space"), "{msg}");
}

#[test]
fn the_free_space_grid_is_bounded_and_unchanged_for_small_arenas() {
    // The built-in arenas (4 m and 6 m) keep the 0.05 m grid: their episodes are unchanged.
    for side in [4.0, 6.0, 12.8] {
        assert_eq!(cell_sides(side, side), [FREE_CELL; 2]);
    }
    for (w, h) in [(1e3, 1e3), (MAX_ARENA_SIDE, MAX_ARENA_SIDE), (MAX_ARENA_SIDE, 0.7)] {
        let c = cell_sides(w, h);
        assert!((w / c[0]).ceil() * (h / c[1]).ceil() <= MAX_FREE_CELLS as f64, "{w} × {h}");
    }
}

/// Resets of every built-in task, pinned: the free-space change must not move one start, goal
/// or heading (the shipped policy is regenerated from a deterministic training run).
#[test]
fn built_in_resets_are_pinned_bit_for_bit() {
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    let mut mix = |v: f64| {
        for b in v.to_bits().to_le_bytes() {
            hash = (hash ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
    };
    for name in builtin_names() {
        let mut env = vigil_env::make(&name).unwrap();
        for seed in 0..500 {
            env.reset(seed);
            let p = env.pose();
            mix(p.x);
            mix(p.y);
            mix(p.theta);
            mix(env.goal()[0]);
            mix(env.goal()[1]);
            for c in env.moving_cylinders() {
                mix(c[0]);
                mix(c[1]);
            }
        }
    }
    assert_eq!(hash, PINNED_RESETS, "built-in resets changed: {hash:#018x}");
}

/// [`built_in_resets_are_pinned_bit_for_bit`]'s hash, from the simulator before the
/// free-space grid was bounded (computed at commit d3cd0a0).
const PINNED_RESETS: u64 = 0xe00f_49ed_7bc9_ad70;

#[test]
fn arena_sides_above_the_limit_are_refused_by_name() {
    let msg = refused(&task_text("1e9", "4", ""));
    assert!(msg.starts_with("t.toml:3:9: `arena.width`") && msg.contains("1e6"), "{msg}");
    let msg = refused(&task_text("4", "1e12", ""));
    assert!(msg.starts_with("t.toml:4:10: `arena.height`"), "{msg}");
    let msg = refused(&task_text("1000", "1000", "").replace("width = 1000", "width = 1e999"));
    assert!(msg.contains("arena.width"), "{msg}");
    assert!(build(&task_text("1e6", "1e6", "")).is_ok());
}

#[test]
fn lidar_rays_above_the_limit_are_refused_before_allocating() {
    for rays in ["100000000", "1000000000000", "18446744073709551615"] {
        let msg = refused(&task_text("4", "4", &format!("[lidar]\nrays = {rays}\n")));
        assert!(msg.starts_with("t.toml:6:8: `lidar.rays`"), "{msg}");
        assert!(msg.contains(&MAX_LIDAR_RAYS.to_string()), "{msg}");
    }
    let msg = refused(&task_text("4", "4", "[lidar]\nrays = 1e12\n"));
    assert!(msg.contains("`lidar.rays`") && msg.contains("non-negative integer"), "{msg}");
    let env = build(&task_text("4", "4", &format!("[lidar]\nrays = {MAX_LIDAR_RAYS}\n"))).unwrap();
    assert_eq!(env.observation().len(), MAX_LIDAR_RAYS + 2);
}

#[test]
fn obstacle_counts_above_the_limit_are_refused_before_allocating() {
    let msg = refused(&task_text("4", "4", "[dynamic]\ncount = 1000000000000\n"));
    assert!(msg.starts_with("t.toml:6:9: `dynamic.count`"), "{msg}");
    assert!(msg.contains(&MAX_OBSTACLES.to_string()), "{msg}");
    // The limit counts boxes, cylinders and moving cylinders together.
    let boxes = "[[arena.cylinders]]\ncenter = [1.5, 1.5]\nradius = 0.01\n".repeat(1000);
    let msg = refused(&task_text("4", "4", &format!("{boxes}[dynamic]\ncount = 25\n")));
    assert!(msg.contains("`dynamic.count`") && msg.contains("1025 obstacles"), "{msg}");
    let env = build(&task_text("4", "4", &format!("{boxes}[dynamic]\ncount = 24\n"))).unwrap();
    assert_eq!(env.obstacles().cylinders(), MAX_OBSTACLES);
}

#[test]
fn action_and_property_counts_are_bounded_and_duplicates_refused() {
    let table = vec!["[0.1, 0.0]"; MAX_ACTIONS + 1].join(", ");
    let msg = refused(&task_text("4", "4", &format!("[actions]\ntable = [{table}]\nnames = []\n")));
    assert!(msg.contains("`actions.table`") && msg.contains("at most 64"), "{msg}");
    let one = |i: usize| format!("[[properties]]\nname = \"p{i}\"\nray = 5\nforbidden = [4]\n");
    let many: String = (0..=MAX_PROPERTIES).map(one).collect();
    let msg = refused(&task_text("4", "4", &many));
    assert!(msg.contains("`properties`") && msg.contains("at most 64"), "{msg}");
    // Silently accepted before: a name used twice, an action forbidden twice.
    let msg = refused(&task_text("4", "4", &format!("{}{}", one(1), one(1))));
    assert!(msg.contains("`properties[1].name`") && msg.contains("already"), "{msg}");
    let twice = "[[properties]]\nname = \"p\"\nray = 5\nforbidden = [4, 4]\n";
    let msg = refused(&task_text("4", "4", twice));
    assert!(msg.starts_with("t.toml:8:17: `properties[0].forbidden[1]` lists action 4"), "{msg}");
    // A long forbidden list is refused in one pass, not compared pairwise.
    let zeros = vec!["0"; 1_000_000].join(",");
    let long = format!("[[properties]]\nname = \"p\"\nray = 5\nforbidden = [{zeros}]\n");
    let start = Instant::now();
    let msg = refused(&task_text("4", "4", &long));
    assert!(msg.contains("forbidden[1]") && start.elapsed().as_secs_f64() < 10.0, "{msg}");
}

#[test]
fn pairs_hold_exactly_two_values() {
    let msg = refused(&task_text(
        "4",
        "4",
        "[[arena.boxes]]\ncenter = [0.0, 0.0, 7.0]\nsize = [0.5, 0.5]\n",
    ));
    assert!(
        msg.starts_with("t.toml:6:10: `arena.boxes[0].center`: invalid length 3, expected an array of exactly 2 values"),
        "{msg}"
    );
    let msg = refused(&task_text("4", "4", "[[arena.cylinders]]\ncenter = [1.0]\nradius = 0.2\n"));
    assert!(msg.contains("`arena.cylinders[0].center`: invalid length 1"), "{msg}");
    let msg = refused(&task_text("4", "4", "[actions]\ntable = [[0.1, 0.0, 9.0]]\nnames = []\n"));
    assert!(msg.contains("`actions.table[0]`: invalid length 3"), "{msg}");
}

#[test]
fn every_task_file_error_is_one_line_with_position_key_and_expectation() {
    let arena = "[arena]\nwidth = 4.0\nheight = 4.0\n";
    let cases: Vec<(String, &str)> = vec![
        // Wrong types and values: the key and what was expected.
        (
            format!("{arena}[reward]\ngoal_radius = \"x\"\n"),
            "t.toml:6:15: `reward.goal_radius`: invalid type: string \"x\", expected a number",
        ),
        (
            format!("{arena}[[properties]]\nname = \"p\"\nray = -1\nforbidden = [1]\n"),
            "t.toml:7:7: `properties[0].ray`: invalid value: integer `-1`, expected a non-negative integer",
        ),
        (
            format!("{arena}[episode]\nmax_steps = 5000000000\n"),
            "t.toml:6:13: `episode.max_steps`: invalid value: integer `5000000000`, expected an integer in 0..=4294967295",
        ),
        (
            format!("{arena}[actions]\ntable = [\n  [0.1, 0.0],\n  [\"mx\", 1.0],\n]\n"),
            "t.toml:8:4: `actions.table[1][0]`: invalid value: string \"mx\", expected a number, \"max\" or \"-max\"",
        ),
        (
            format!("{arena}[robot]\nprofile = \"waffle\"\n"),
            "t.toml:6:11: `robot.profile`: unknown variant `waffle`, expected `burger` or `waffle-pi`",
        ),
        // Unknown and missing keys.
        (
            format!("{arena}[reward]\ngoal_radiuss = 0.2\n"),
            "t.toml:6:1: `reward.goal_radiuss`: unknown field `goal_radiuss`, expected one of",
        ),
        ("[arena]\nwidth = 4.0\n".to_string(), "t.toml:2:1: `arena`: missing field `height`"),
        ("[robot]\n".to_string(), "t.toml: missing field `arena`"),
        (
            format!("{arena}[[arena.boxes]]\ncenter = [0.0, 0.0]\n"),
            "t.toml:5:1: `arena.boxes[0]`: missing field `size`",
        ),
        // Syntax errors.
        ("[arena\nwidth = 4.0\n".to_string(), "t.toml:2:7: unclosed table, expected `]`"),
        (format!("{arena}width = 5.0\n"), "t.toml:5:1: duplicate key: `width`"),
        // Values that parse but make no sense: located at the key that the file writes.
        (
            format!("{arena}[[arena.boxes]]\ncenter = [0.0, 0.0]\nsize = [1.0, -1.0]\n"),
            "t.toml:7:14: `arena.boxes[0].size[1]` must be a positive number, got -1",
        ),
        (format!("{arena}[lidar]\nrays = 0\n"), "t.toml:6:8: `lidar.rays` must be at least 1"),
        (
            format!("{arena}[[properties]]\nname = \"p\"\nray = 2\nforbidden = [9]\n"),
            "t.toml:8:13: `properties[0].forbidden` names action 9 but the task has 6 actions",
        ),
    ];
    for (body, expected) in cases {
        let text = format!("name = \"t\"\n{body}");
        let msg = TaskConfig::from_toml_str(&text, "t.toml")
            .and_then(NavEnv::new)
            .expect_err("refused")
            .to_string();
        assert!(!msg.contains('\n'), "{msg}");
        assert!(msg.starts_with(expected), "expected {expected:?}, got: {msg}");
    }
    let msg = TaskConfig::from_toml_str("", "t.toml").unwrap_err().to_string();
    assert_eq!(msg, "t.toml: missing field `name`");
    // A UTF-8 byte-order mark is skipped (as in every other vigil text format), and the
    // positions count from after it.
    let text = format!("\u{feff}name = \"t\"\n{arena}[lidar]\nrays = 0\n");
    let msg = TaskConfig::from_toml_str(&text, "t.toml").unwrap_err().to_string();
    assert!(msg.starts_with("t.toml:6:8: `lidar.rays`"), "{msg}");
    // A long or escaping key is quoted escaped and cut.
    let key = format!("\"{}\u{1b}[31m\"", "k".repeat(500));
    let msg = refused(&format!("name = \"t\"\n{arena}{key} = 1\n"));
    assert!(!msg.contains('\u{1b}') && msg.chars().count() < 400, "{msg}");
}

#[test]
fn deeply_nested_and_huge_values_are_errors_not_crashes() {
    let arena = "[arena]\nwidth = 4.0\nheight = 4.0\n";
    for body in [
        format!("{arena}[lidar]\nrays = {}1{}\n", "[".repeat(100_000), "]".repeat(100_000)),
        format!("{arena}x = {}\n", "{ a = ".repeat(50_000)),
        format!(
            "{arena}[[arena.boxes]]\ncenter = [{}]\nsize = [1, 1]\n",
            vec!["0.5"; 200_000].join(",")
        ),
    ] {
        let msg = refused(&format!("name = \"t\"\n{body}"));
        assert!(msg.chars().count() < 600, "{msg}");
    }
    // A long name is no error (names are escaped and cut where they are printed).
    let long =
        format!("[[properties]]\nname = \"{}\"\nray = 1\nforbidden = [1]\n", "n".repeat(1 << 20));
    assert!(build(&format!("name = \"t\"\n{arena}{long}")).is_ok());
}

/// Found by the task-file fuzz test: `dt = 1.8e308` (and speeds or ranges like it) built a world
/// whose first step overflowed every position to NaN. Physical magnitudes have limits.
#[test]
fn physical_magnitudes_beyond_their_limits_are_refused() {
    let base = vigil_env::BUILTIN[3].1;
    for (from, to, field) in [
        ("dt = 0.1", "dt = 1.7976931348623157e308", "robot.dt"),
        ("dt = 0.1", "dt = 61.0", "robot.dt"),
    ] {
        assert!(base.contains(from), "the seed task has `{from}`");
        let text = base.replacen(from, to, 1);
        let e = vigil_env::TaskConfig::from_toml_str(&text, "t.toml").unwrap_err().to_string();
        assert!(e.contains(field) && e.contains("limit"), "{e}");
    }
    let ok = base.replacen("dt = 0.1", "dt = 60.0", 1);
    vigil_env::TaskConfig::from_toml_str(&ok, "t.toml").unwrap();
}
