//! Actions outside the action space are errors, never panics or silent defaults (a NaN speed
//! used to drive at 0.11 m/s), and a refused action changes nothing.

mod common;
use common::task;
use vigil_env::{Action, Actions, Env, EnvError, NavEnv, Pose, VecEnv};

/// The episode state a refused action must leave untouched.
fn state(env: &NavEnv) -> (Pose, [f64; 2], Vec<f32>) {
    (env.pose(), env.goal(), env.observation().to_vec())
}

fn refused(env: &mut dyn Env, action: Action<'_>, needle: &str) {
    let e = env.step(action).expect_err("the action must be refused");
    assert!(matches!(e, EnvError::InvalidAction(_)), "{action:?}: {e:?}");
    let msg = e.to_string();
    assert!(msg.starts_with("invalid action") && msg.contains(needle), "{action:?}: {msg}");
}

#[test]
fn non_finite_and_misshapen_continuous_actions_are_errors() {
    let mut env = task("[actions]\nkind = \"continuous\"\n[dynamic]\ncount = 2\n", false);
    env.reset(4);
    let before = state(&env);
    let cases: [(&[f32], &str); 8] = [
        (&[f32::NAN, 0.0], "NaN"),
        (&[0.0, f32::NAN], "NaN"),
        (&[f32::INFINITY, 0.0], "inf"),
        (&[0.5, f32::NEG_INFINITY], "-inf"),
        (&[0.5], "needs 2"),
        (&[0.5, 0.0, 0.0], "needs 2"),
        (&[], "needs 2"),
        (&[f32::NAN], "needs 2"),
    ];
    for (a, needle) in cases {
        assert!(env.velocities(Action::Continuous(a)).is_err(), "{a:?}");
        refused(&mut env, Action::Continuous(a), needle);
    }
    refused(&mut env, Action::Discrete(4), "discrete action");
    assert_eq!(state(&env), before, "refused actions change nothing (no time passes)");
    // The episode goes on normally: the next valid step is step 1.
    let s = env.step(Action::Continuous(&[1.0, 0.0])).unwrap();
    assert_eq!(s.info.steps, 1);
}

#[test]
fn out_of_range_and_wrong_kind_discrete_actions_are_errors() {
    let mut env = vigil_env::make("dynamic-obs-t").unwrap();
    env.reset(2);
    let before = state(&env);
    for a in [6, 7, usize::MAX] {
        assert!(env.velocities(Action::Discrete(a)).is_err());
        refused(&mut env, Action::Discrete(a), "out of range for Discrete(6) (actions 0 to 5)");
    }
    refused(&mut env, Action::Continuous(&[0.0, 0.0]), "continuous action");
    refused(&mut env, Action::Continuous(&[f32::NAN, 0.0]), "Discrete(6)");
    assert_eq!(state(&env), before);
    // Through a Box<dyn Env> too.
    let mut boxed: Box<dyn Env> = Box::new(env);
    refused(&mut boxed, Action::Discrete(6), "out of range");
    assert_eq!(boxed.step(Action::Discrete(5)).unwrap().info.steps, 1);
}

#[test]
fn a_vec_env_refuses_a_batch_with_one_bad_action_before_stepping_any() {
    let env = task("[actions]\nkind = \"continuous\"\n", false);
    let mut venv = VecEnv::from_template(env, 3, 5).unwrap();
    let obs = venv.reset().to_vec();
    let bad = [0.1, 0.0, f32::NAN, 0.2, 0.0, 0.0];
    let e = venv.step(Actions::Continuous(&bad)).unwrap_err();
    assert!(matches!(e, EnvError::InvalidAction(_)));
    assert!(e.to_string().contains("environment 1") && e.to_string().contains("NaN"), "{e}");
    assert_eq!(venv.observations(), &obs[..], "no environment stepped");
    let s = venv.step(Actions::Continuous(&[0.1, 0.0, 0.3, 0.2, 0.0, 0.0])).unwrap();
    assert!(s.infos.iter().all(|i| i.steps == 1));

    let mut venv = VecEnv::from_template(vigil_env::make("fixed-obs-nt").unwrap(), 2, 5).unwrap();
    venv.reset();
    let e = venv.step(Actions::Discrete(&[0, 6])).unwrap_err();
    assert!(e.to_string().contains("environment 1") && e.to_string().contains("out of range"));
    assert!(matches!(venv.step(Actions::Discrete(&[0])), Err(EnvError::Mismatch(_))));
    assert!(venv.step(Actions::Continuous(&[0.0; 2])).is_err());
}

#[test]
fn replaying_a_refused_action_is_an_error() {
    let mut venv = VecEnv::from_template(vigil_env::make("fixed-obs-nt").unwrap(), 2, 5).unwrap();
    venv.reset();
    let e = venv.restore(0, 3, Actions::Discrete(&[4, 9])).unwrap_err();
    assert!(matches!(e, EnvError::InvalidAction(_)), "{e}");
}
