//! Fuzzing the task-file parser: thousands of mutated task TOML files built from the
//! built-in tasks and a compact task with every kind of obstacle; no input may panic or take
//! more than `fuzzing::LIMIT` bytes of memory, every error is one bounded line, and whatever
//! parses builds a world that resets and steps.

#[path = "../../vigil-nn/tests/fuzzing/mod.rs"]
mod fuzzing;

use fuzzing::{apply, check_case, config, mutated, Bounded, SERIAL};
use proptest::prelude::*;
use vigil_env::BUILTIN;
use vigil_env::{Action, Env, NavEnv, TaskConfig};

#[global_allocator]
static ALLOCATOR: Bounded = Bounded;

/// Short, so that mutations hit the interesting keys often: inline tables, cylinders, moving
/// cylinders, a property of its own and the continuous switch.
const COMPACT: &str = r#"name = "compact"
robot = { profile = "waffle-pi", dt = 0.1 }
lidar = { rays = 7, fov_deg = 270.0, max_range = 3.5 }
actions = { table = [[0.1, 1.0], ["max", 0.0], [0.0, "-max"]], names = ["l", "f", "r"] }
episode = { max_steps = 40, terminal = true, spawn_clearance = 0.3 }
arena = { width = 5.0, height = 3.0, boxes = [{ center = [1.0, 0.5], size = [0.4, 0.4] }], cylinders = [{ center = [-1.0, -0.5], radius = 0.2 }] }
dynamic = { count = 2, radius = 0.15, speed = 0.1 }
[[properties]]
name = "p_ahead"
ray = 3
threshold = 0.1
forbidden = [1]
"#;

/// Builds, resets and steps whatever parses, through the same path as `vigil_env::make`.
fn run(text: &str) -> Result<(), String> {
    let cfg = TaskConfig::from_toml_str(text, "fuzz.toml").map_err(|e| e.to_string())?;
    let mut env = NavEnv::new(cfg).map_err(|e| e.to_string())?;
    for seed in 0..2 {
        env.reset(seed);
        for t in 0..20 {
            let a = match env.action_space() {
                vigil_env::Space::Discrete { n } => Action::Discrete(t % n),
                _ => Action::Continuous(&[0.5, -0.5]),
            };
            let s = env.step(a).map_err(|e| e.to_string())?;
            assert!(s.obs.iter().all(|v| v.is_finite()), "non-finite observation");
            if s.done() {
                break;
            }
        }
    }
    Ok(())
}

#[test]
fn task_toml_text_never_panics_nor_blows_up() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (built, refused) = (std::cell::Cell::new(0u32), std::cell::Cell::new(0u32));
    let mut runner = proptest::test_runner::TestRunner::new(config(5000));
    runner
        .run(&mutated(BUILTIN.len() + 1), |(seed, mutations)| {
            let seed = if seed < BUILTIN.len() { BUILTIN[seed].1 } else { COMPACT };
            let text = String::from_utf8_lossy(&apply(seed.as_bytes(), &mutations)).into_owned();
            match check_case(|| run(&text))? {
                Ok(()) => built.set(built.get() + 1),
                Err(msg) => {
                    refused.set(refused.get() + 1);
                    prop_assert!(!msg.contains('\n'), "{}", msg);
                    prop_assert!(msg.chars().count() < 1000, "{}", msg);
                    prop_assert!(msg.starts_with("fuzz.toml"), "{}", msg);
                }
            }
            Ok(())
        })
        .unwrap();
    // Both paths are exercised: worlds are built and stepped, and errors are reported.
    let (built, refused) = (built.get(), refused.get());
    println!("{built} tasks built and stepped, {refused} refused");
    assert!(built >= 500 && refused >= 500, "{built} built, {refused} refused");
}

#[test]
fn the_seeds_themselves_build() {
    for text in BUILTIN.iter().map(|(_, t)| *t).chain([COMPACT]) {
        run(text).unwrap();
    }
}
