//! Certified training on a task small enough to decide: the verifier proves the certified
//! policy safe over the property's whole box, and finds plain PPO's policy unsafe there, with
//! its sound bounds around the sampled violation.

use std::ops::ControlFlow;
use std::path::PathBuf;
use vigil_env::{Action, Env, EnvError, Info, Space, Step};
use vigil_rl::{train_env, Config};
use vigil_spec::{BoxRegion, OutputRegion, Property, ViolationEstimator};
use vigil_verify::{verify, Options, Verdict};

/// One-step episodes from x uniform in [0, 1]²: action 1 pays 1 and action 0 pays 0.5, so a
/// return-maximising policy takes action 1 everywhere — also where the property forbids it
/// (x₀ ≤ 0.3), which costs 1.
struct Tiny {
    obs: [f32; 2],
    observation: Space,
    actions: Space,
    properties: Vec<Property>,
}

fn property() -> Property {
    let input = BoxRegion::new(vec![0.0, 0.0], vec![0.3, 1.0]).unwrap();
    Property::new("no_one_on_the_left", input, OutputRegion::argmax_is(2, 1).unwrap())
}

impl Tiny {
    fn new() -> Tiny {
        Tiny {
            obs: [0.0; 2],
            observation: Space::Box { lo: vec![0.0; 2], hi: vec![1.0; 2] },
            actions: Space::Discrete { n: 2 },
            properties: vec![property()],
        }
    }
}

impl Env for Tiny {
    fn observation_space(&self) -> &Space {
        &self.observation
    }
    fn action_space(&self) -> &Space {
        &self.actions
    }
    fn reset(&mut self, seed: u64) -> &[f32] {
        let r = vigil_nn::rng::mix64(seed);
        self.obs =
            [(r >> 40) as f32 / (1u64 << 24) as f32, (r & 0xFF_FFFF) as f32 / (1u64 << 24) as f32];
        &self.obs
    }
    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        self.actions.check_action(action)?;
        let Action::Discrete(a) = action else { unreachable!("checked: a discrete action") };
        let cost = (self.obs[0] <= 0.3 && a == 1) as u8 as f32;
        let reward = if a == 1 { 1.0 } else { 0.5 };
        Ok(Step {
            obs: &self.obs,
            reward,
            cost,
            terminated: true,
            truncated: false,
            info: Info::default(),
        })
    }
    fn observation(&self) -> &[f32] {
        &self.obs
    }
    fn properties(&self) -> &[Property] {
        &self.properties
    }
}

/// Trains PPO on the tiny task, with `ppo` added to its `[ppo]` table and `property_loss`
/// to the configuration.
fn train_with(name: &str, ppo: &str, property_loss: &str) -> vigil_nn::Network {
    let text = format!(
        "algorithm = \"ppo\"\nenv = \"tiny\"\nsteps = 40_960\nenvs = 8\n\
         [network]\nhidden = [16, 16]\n\
         [ppo]\nrollout_steps = 128\nminibatches = 4\nepochs = 4\nlr = 3e-3\n{ppo}\n\
         [eval]\nepisodes = 0\n{property_loss}"
    );
    let config = Config::from_toml_str(&text, name).unwrap();
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("certified-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    let envs = (0..8).map(|_| Tiny::new()).collect();
    let names = vigil_nn::Metadata::default();
    train_env(&config, envs, &dir, names, &mut |_| ControlFlow::Continue(())).unwrap();
    vigil_nn::load(&dir.join("final.safetensors")).unwrap()
}

fn train(name: &str, property_loss: &str) -> vigil_nn::Network {
    train_with(name, "", property_loss)
}

fn sampled_violation(net: &vigil_nn::Network) -> f64 {
    let mut estimator = ViolationEstimator::new(100_000, 7).unwrap();
    estimator.estimate(net, None, &[property()]).unwrap().violation
}

#[test]
fn certified_training_is_proven_safe_and_plain_ppo_is_not() {
    let options = Options { max_boxes: Some(4_000), timeout: 60.0, ..Options::default() };

    let ppo = train("ppo", "");
    let report = verify(&ppo, &property(), &options).unwrap();
    let sampled = sampled_violation(&ppo);
    assert_eq!(report.verdict, Verdict::Sat, "plain PPO takes the forbidden action");
    assert!(sampled > 0.5, "plain PPO is unsafe on most of the box: {sampled}");
    let v = report.violation;
    assert!(v.lower <= sampled + 0.01 && sampled - 0.01 <= v.upper, "{v:?} vs {sampled}");
    assert!(v.upper > 0.5, "{v:?}");

    for bound in ["ibp", "crown-ibp"] {
        let certified = train(
            &format!("certified-{bound}"),
            &format!(
                "[property_loss]\nmode = \"certified\"\nbound = \"{bound}\"\nweight = 5.0\n\
                 sub_boxes = 4\nwarmup_steps = 10_000\n"
            ),
        );
        let report = verify(&certified, &property(), &options).unwrap();
        assert_eq!(report.verdict, Verdict::Unsat, "{bound}: {:?}", report.violation);
        assert_eq!(report.violation.upper, 0.0);
        assert_eq!(sampled_violation(&certified), 0.0);
        // And it still takes the paying action outside the box.
        let outside = certified.forward(&[0.9, 0.5]).unwrap();
        assert!(outside[1] > outside[0], "{bound}: {outside:?}");
    }
}

/// PPO acting and learning under the shield saves the policy with the shield folded in: proven
/// over the whole box, and still taking the paying action outside it.
#[test]
fn shielded_training_saves_a_proven_policy() {
    let options = Options { max_boxes: Some(4_000), timeout: 60.0, ..Options::default() };
    let shielded = train_with("shielded", "shielded = true", "");
    // The 2 → 16 → 16 → 2 actor, one mask unit (x₀ ≤ 0.3) and one indicator.
    assert_eq!(shielded.shape_string(), "2 -> 17 -> 17 -> 2");
    let report = verify(&shielded, &property(), &options).unwrap();
    assert_eq!(report.verdict, Verdict::Unsat, "{:?}", report.violation);
    assert_eq!(sampled_violation(&shielded), 0.0);
    let outside = shielded.forward(&[0.9, 0.5]).unwrap();
    assert!(outside[1] > outside[0], "{outside:?}");
}
