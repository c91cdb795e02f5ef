//! `examples/escape/`: the variant of fixed-obs-nt whose p_left / p_right forbid only the hard
//! turns (BENCHMARKS.md, "Certified training"). It must stay fixed-obs-nt in everything else,
//! and its property file must be what its task trains and checks, as `examples/properties/
//! nav.toml` is for the built-in tasks.

use std::path::{Path, PathBuf};
use vigil_env::{Env, TaskConfig};
use vigil_rl::Config;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

const TASK: &str = "examples/escape/fixed-obs-nt-escape.toml";

#[test]
fn each_task_file_and_its_property_file_say_the_same() {
    for (task, file) in [
        ("fixed-obs-nt".to_string(), "examples/properties/nav.toml"),
        (repo().join(TASK).display().to_string(), "examples/escape/properties.toml"),
    ] {
        let env = vigil_env::make(&task).unwrap();
        let written = vigil_spec::load_properties(&repo().join(file)).unwrap();
        assert_eq!(env.properties(), &written[..], "{task} against {file}");
    }
}

#[test]
fn the_escape_task_is_fixed_obs_nt_but_for_the_side_properties() {
    let base = TaskConfig::load("fixed-obs-nt").unwrap();
    let mut escape = TaskConfig::load(&repo().join(TASK).display().to_string()).unwrap();
    assert_eq!(escape.name, "fixed-obs-nt-escape");
    let forbidden: Vec<Vec<usize>> =
        escape.properties.iter().map(|p| p.forbidden.clone()).collect();
    assert_eq!(forbidden, [vec![4], vec![0], vec![3]]);
    escape.name = base.name.clone();
    escape.description = base.description.clone();
    escape.properties = base.properties.clone();
    escape.origin = base.origin.clone();
    assert_eq!(escape, base);
}

#[test]
fn the_escape_configs_are_the_shipped_ones_on_the_escape_task() {
    for algo in ["ppo-violation", "ppo-violation-certified"] {
        let mut escape =
            Config::load(&repo().join(format!("examples/escape/{algo}.toml"))).unwrap();
        assert_eq!(escape.env, TASK, "{algo}");
        escape.env = "fixed-obs-nt".into();
        let shipped = Config::load(&repo().join(format!("configs/fixed-obs-nt/{algo}.toml")));
        assert_eq!(escape, shipped.unwrap(), "{algo}");
    }
}
