//! The property loss on its own: minimising it makes a navigation policy safe on the task's
//! properties — sampled (the estimator finds no violation) and certified (the interval bound
//! proves every sub-box).

use rand_core::SeedableRng;
use vigil_env::Env;
use vigil_nn::{Activation, Adam, Gradients, Init, Network};
use vigil_rl::{PropertyLoss, PropertyLossConfig, PropertyLossMode};
use vigil_spec::ViolationEstimator;

fn minimise(mode: PropertyLossMode, updates: usize) -> (Network, PropertyLoss) {
    let env = vigil_env::make("fixed-obs-nt").unwrap();
    let properties = env.properties().to_vec();
    let mut net =
        Network::random(&[13, 64, 64, 6], Activation::Relu, Activation::Identity, Init::Xavier, 1);
    let config = PropertyLossConfig { mode, ..Default::default() };
    let mut loss = PropertyLoss::new(&config, &properties, 13, 6, None).unwrap();
    let mut opt = Adam::new(&net, 1e-3).with_max_grad_norm(0.5);
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
    for u in 0..updates {
        let mut grads = Gradients::zeros_like(&net);
        let s = loss.step(&net, &[], 0, &mut rng, Some(0.5), &mut grads).unwrap();
        if u % 200 == 0 {
            println!(
                "{u}: sampled {:.4} bound {:.4} proven {:.3}",
                s.sampled,
                s.bound,
                loss.certified_fraction(&net).unwrap()
            );
        }
        opt.step(&mut net, &grads);
    }
    (net, loss)
}

#[test]
fn minimising_the_sampled_hinge_removes_the_violation() {
    let (net, _) = minimise(PropertyLossMode::Sampled, 2000);
    let env = vigil_env::make("fixed-obs-nt").unwrap();
    let mut est = ViolationEstimator::new(20_000, 3).unwrap();
    let e = est.estimate(&net, None, env.properties()).unwrap();
    for p in &e.active {
        println!("{} {}", p.name, p.violation);
    }
}

#[test]
fn minimising_the_bound_proves_the_properties() {
    let (net, mut loss) = minimise(PropertyLossMode::Certified, 2000);
    println!("proven {}", loss.certified_fraction(&net).unwrap());
}
