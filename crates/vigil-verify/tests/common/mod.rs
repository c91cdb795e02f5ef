//! Shared helpers of the integration tests: seeded random networks and simple properties.
#![allow(dead_code)]

use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::path::{Path, PathBuf};
use vigil_nn::{Activation, Dense, Network};
use vigil_spec::{BoxRegion, Conjunction, Halfspace, OutputRegion, Property};

/// The repository's test data folder, `data/` (see `data/README.md`).
pub fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data")
}

/// A uniform draw from [0, 1) (vigil's one definition).
pub use vigil_nn::rng::uniform01 as uniform;

/// A random ReLU network with the given layer sizes (identity output), weights ~ U(−1, 1)
/// scaled by 1/√fan_in·1.5, biases ~ U(−0.3, 0.3).
pub fn random_net(sizes: &[usize], seed: u64) -> Network {
    random_net_with(sizes, seed, Activation::Relu)
}

/// Like [`random_net`] with `hidden` as the hidden layers' activation (the same weights for
/// the same seed).
pub fn random_net_with(sizes: &[usize], seed: u64, hidden: Activation) -> Network {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut layers = Vec::new();
    for k in 0..sizes.len() - 1 {
        let (i, o) = (sizes[k], sizes[k + 1]);
        let scale = 1.5 / (i as f64).sqrt();
        let w = (0..i * o).map(|_| ((2.0 * uniform(&mut rng) - 1.0) * scale) as f32).collect();
        let b = (0..o).map(|_| ((2.0 * uniform(&mut rng) - 1.0) * 0.3) as f32).collect();
        let act = if k + 2 == sizes.len() { Activation::Identity } else { hidden };
        layers.push(Dense::new(i, o, w, b, act).unwrap());
    }
    Network::new(layers).unwrap()
}

/// Unsafe when output `k` is the arg-max (ties unsafe).
pub fn argmax_property(lo: Vec<f64>, hi: Vec<f64>, outputs: usize, k: usize) -> Property {
    Property::new(
        "argmax",
        BoxRegion::new(lo, hi).unwrap(),
        OutputRegion::argmax_is(outputs, k).unwrap(),
    )
}

/// Unsafe when output 0 ≤ rhs.
pub fn below_property(lo: Vec<f64>, hi: Vec<f64>, outputs: usize, rhs: f64) -> Property {
    let mut coeffs = vec![0.0; outputs];
    coeffs[0] = 1.0;
    let region =
        OutputRegion::new(outputs, vec![Conjunction { rows: vec![Halfspace { coeffs, rhs }] }])
            .unwrap();
    Property::new("below", BoxRegion::new(lo, hi).unwrap(), region)
}

/// Fraction of a dense grid of cell centres of the box that is unsafe (f64 forward pass).
pub fn grid_violation(problem: &vigil_verify::Problem, per_dim: usize) -> f64 {
    let (lo, hi) = problem.root_box();
    let f = lo.len();
    let total = per_dim.pow(f as u32);
    let mut bad = 0usize;
    let mut x = vec![0.0; f];
    for idx in 0..total {
        let mut rem = idx;
        for i in 0..f {
            let c = rem % per_dim;
            rem /= per_dim;
            x[i] = lo[i] + (hi[i] - lo[i]) * (c as f64 + 0.5) / per_dim as f64;
        }
        if problem.unsafety_at(&x) <= 0.0 {
            bad += 1;
        }
    }
    bad as f64 / total as f64
}

/// A random unsafe region over `outputs`: one to three disjuncts of one to three random rows.
pub fn random_region(outputs: usize, rng: &mut Xoshiro256PlusPlus) -> OutputRegion {
    let nd = 1 + (uniform(rng) * 3.0) as usize;
    let disjuncts = (0..nd)
        .map(|_| {
            let nr = 1 + (uniform(rng) * 3.0) as usize;
            Conjunction {
                rows: (0..nr)
                    .map(|_| Halfspace {
                        coeffs: (0..outputs).map(|_| 2.0 * uniform(rng) - 1.0).collect(),
                        rhs: 0.6 * (2.0 * uniform(rng) - 1.0),
                    })
                    .collect(),
            }
        })
        .collect();
    OutputRegion::new(outputs, disjuncts).unwrap()
}
