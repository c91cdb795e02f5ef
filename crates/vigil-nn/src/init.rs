//! Weight initialisation: orthogonal (the PPO default) and Xavier/Glorot uniform.

use crate::network::{Activation, Dense, Network};
use crate::rng::{standard_normal as normal, uniform01 as uniform};
use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// How to draw a layer's weights; biases always start at zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// A (semi-)orthogonal matrix scaled by `gain` (Saxe et al. 2014), as PyTorch's
    /// `orthogonal_`: the usual choice for PPO (gain √2 for hidden layers).
    Orthogonal {
        /// Scale of the orthogonal matrix (√2 for ReLU hidden layers, 0.01 for policy heads).
        gain: f32,
    },
    /// Uniform in ±√(6 / (fan_in + fan_out)) (Glorot & Bengio 2010).
    Xavier,
}

/// An `rows × cols` matrix (row-major) with orthonormal rows if rows <= cols, else orthonormal
/// columns: modified Gram–Schmidt on a Gaussian matrix, with the sign fix that makes the
/// result uniformly (Haar) distributed.
fn orthogonal(rows: usize, cols: usize, rng: &mut Xoshiro256PlusPlus) -> Vec<f64> {
    // Orthonormalise the `k` vectors of length `n` (the shorter side), then lay them out.
    let (k, n) = if rows <= cols { (rows, cols) } else { (cols, rows) };
    let mut q: Vec<f64> = (0..k * n).map(|_| normal(rng)).collect();
    for i in 0..k {
        for j in 0..i {
            let dot: f64 = (0..n).map(|t| q[i * n + t] * q[j * n + t]).sum();
            for t in 0..n {
                q[i * n + t] -= dot * q[j * n + t];
            }
        }
        let norm = (0..n).map(|t| q[i * n + t].powi(2)).sum::<f64>().sqrt();
        // Gaussian vectors are linearly independent with probability 1.
        for t in 0..n {
            q[i * n + t] /= norm;
        }
    }
    if rows <= cols {
        q
    } else {
        (0..rows * cols).map(|idx| q[(idx % cols) * n + idx / cols]).collect()
    }
}

impl Network {
    /// A network with layer sizes `sizes` (inputs first), `hidden` activations between layers
    /// and `output` after the last, weights drawn by `init` from `seed`.
    ///
    /// # Panics
    /// When `sizes` has fewer than two entries or a zero size: the sizes are the program's own
    /// choice, not user input (a caller bug by design).
    pub fn random(
        sizes: &[usize],
        hidden: Activation,
        output: Activation,
        init: Init,
        seed: u64,
    ) -> Network {
        assert!(sizes.len() >= 2, "a network needs at least an input and an output size");
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let last = sizes.len() - 2;
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(i, pair)| {
                let (fan_in, fan_out) = (pair[0], pair[1]);
                let weight: Vec<f32> = match init {
                    Init::Orthogonal { gain } => orthogonal(fan_out, fan_in, &mut rng)
                        .into_iter()
                        .map(|w| (w * gain as f64) as f32)
                        .collect(),
                    Init::Xavier => {
                        let limit = (6.0 / (fan_in + fan_out) as f64).sqrt();
                        (0..fan_in * fan_out)
                            .map(|_| ((2.0 * uniform(&mut rng) - 1.0) * limit) as f32)
                            .collect()
                    }
                };
                let act = if i == last { output } else { hidden };
                Dense::new(fan_in, fan_out, weight, vec![0.0; fan_out], act)
                    .expect("sizes are non-zero")
            })
            .collect();
        Network::new(layers).expect("consecutive sizes match")
    }

    /// Re-draws the weights of layer `index` orthogonally with `gain` and zeroes its bias (e.g.
    /// gain 0.01 for a policy head, as CleanRL does).
    ///
    /// # Panics
    /// When `index` is not a layer of the network (a caller bug: the index is the program's).
    pub fn reinit_layer(&mut self, index: usize, gain: f32, seed: u64) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let (weight, bias) = self.layers_mut().nth(index).expect("layer index in range");
        let outputs = bias.len();
        let inputs = weight.len() / outputs;
        for (w, v) in weight.iter_mut().zip(orthogonal(outputs, inputs, &mut rng)) {
            *w = (v * gain as f64) as f32;
        }
        bias.iter_mut().for_each(|b| *b = 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gram(w: &[f32], rows: usize, cols: usize, by_rows: bool) -> Vec<f64> {
        let (k, n) = if by_rows { (rows, cols) } else { (cols, rows) };
        let at = |a: usize, t: usize| {
            if by_rows {
                w[a * cols + t] as f64
            } else {
                w[t * cols + a] as f64
            }
        };
        let mut g = vec![0.0; k * k];
        for a in 0..k {
            for b in 0..k {
                g[a * k + b] = (0..n).map(|t| at(a, t) * at(b, t)).sum();
            }
        }
        g
    }

    #[test]
    fn orthogonal_layers_have_orthonormal_rows_or_columns() {
        let net = Network::random(
            &[13, 64, 6],
            Activation::Relu,
            Activation::Identity,
            Init::Orthogonal { gain: 1.0 },
            3,
        );
        // 13 -> 64: weight is 64 × 13, so its 13 columns are orthonormal.
        let l0 = &net.layers()[0];
        let g = gram(&l0.weight, 64, 13, false);
        // 64 -> 6: weight is 6 × 64, so its 6 rows are orthonormal.
        let l1 = &net.layers()[1];
        let h = gram(&l1.weight, 6, 64, true);
        for (g, k) in [(g, 13), (h, 6)] {
            for a in 0..k {
                for b in 0..k {
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!((g[a * k + b] - want).abs() < 1e-5, "gram[{a},{b}] = {}", g[a * k + b]);
                }
            }
        }
    }

    #[test]
    fn xavier_stays_within_its_limit_and_fills_it() {
        let net =
            Network::random(&[20, 30], Activation::Relu, Activation::Identity, Init::Xavier, 1);
        let limit = (6.0f32 / 50.0).sqrt();
        let w = &net.layers()[0].weight;
        assert!(w.iter().all(|v| v.abs() <= limit));
        assert!(w.iter().any(|v| v.abs() > 0.9 * limit));
        let mean: f32 = w.iter().sum::<f32>() / w.len() as f32;
        assert!(mean.abs() < 0.05);
    }

    #[test]
    fn same_seed_same_network() {
        let a =
            Network::random(&[4, 8, 2], Activation::Tanh, Activation::Identity, Init::Xavier, 9);
        let b =
            Network::random(&[4, 8, 2], Activation::Tanh, Activation::Identity, Init::Xavier, 9);
        let c =
            Network::random(&[4, 8, 2], Activation::Tanh, Activation::Identity, Init::Xavier, 10);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}
