//! Adam (Kingma & Ba 2015) with optional clipping of the global gradient norm, as PPO uses.

use crate::backward::Gradients;
use crate::network::Network;
use crate::NnError;

/// Adam state for one network (or one parameter vector): moments and step count, which a
/// checkpoint saves with [`Adam::state`] so that resumed training continues exactly.
#[derive(Clone, Debug)]
pub struct Adam {
    /// Learning rate.
    pub lr: f32,
    /// Decay of the first-moment (mean) estimate.
    pub beta1: f32,
    /// Decay of the second-moment (uncentred variance) estimate.
    pub beta2: f32,
    /// Added to the root of the second moment, against division by zero.
    pub eps: f32,
    /// Rescale the whole gradient to this norm when it is larger (`None`: no clipping).
    pub max_grad_norm: Option<f32>,
    step: u32,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam {
    /// PyTorch's defaults (β = (0.9, 0.999)) with CleanRL's PPO epsilon 1e-5.
    pub fn new(net: &Network, lr: f32) -> Self {
        Self::for_parameters(net.parameter_count(), lr)
    }

    /// An optimiser for `n` plain parameters (e.g. a Gaussian policy's log standard deviations),
    /// stepped with [`Adam::step_slice`].
    pub fn for_parameters(n: usize, lr: f32) -> Self {
        Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-5,
            max_grad_norm: None,
            step: 0,
            m: vec![0.0; n],
            v: vec![0.0; n],
        }
    }

    /// Clips the global gradient norm to `max_norm` before each step.
    pub fn with_max_grad_norm(mut self, max_norm: f32) -> Self {
        self.max_grad_norm = Some(max_norm);
        self
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u32 {
        self.step
    }

    /// The optimiser's state — step count, first and second moments — for checkpoints.
    pub fn state(&self) -> (u32, &[f32], &[f32]) {
        (self.step, &self.m, &self.v)
    }

    /// Restores a state saved by [`Adam::state`].
    pub fn restore_state(&mut self, step: u32, m: &[f32], v: &[f32]) -> Result<(), NnError> {
        if m.len() != self.m.len() || v.len() != self.v.len() {
            return Err(NnError::Shape(format!(
                "optimiser state holds {} and {} moments, expected {} each",
                m.len(),
                v.len(),
                self.m.len()
            )));
        }
        self.step = step;
        self.m.copy_from_slice(m);
        self.v.copy_from_slice(v);
        Ok(())
    }

    /// One update of `net` from `grads` (the gradient of the loss to minimise). Returns the
    /// gradient norm before clipping.
    ///
    /// # Panics
    /// When the optimiser was made for a network with another parameter count (a caller bug:
    /// one optimiser belongs to one network).
    pub fn step(&mut self, net: &mut Network, grads: &Gradients) -> f32 {
        assert_eq!(self.m.len(), net.parameter_count(), "optimiser was made for another network");
        let norm = grads.norm();
        let c = self.begin(norm);
        let mut offset = 0;
        for ((w, b), (gw, gb)) in net.layers_mut().zip(&grads.layers) {
            for (params, g) in [(w, gw.as_slice()), (b, gb.as_slice())] {
                let len = params.len();
                let (m, v) = (&mut self.m[offset..offset + len], &mut self.v[offset..offset + len]);
                update(params, g, m, v, c);
                offset += len;
            }
        }
        norm
    }

    /// One update of plain parameters from their gradients; returns the gradient norm.
    ///
    /// # Panics
    /// When `params` does not have the optimiser's parameter count or `grads` is not one
    /// gradient per parameter (caller bugs, as for [`Adam::step`]).
    pub fn step_slice(&mut self, params: &mut [f32], grads: &[f32]) -> f32 {
        assert_eq!(self.m.len(), params.len(), "optimiser was made for another parameter count");
        assert_eq!(params.len(), grads.len(), "one gradient per parameter");
        let norm = grads.iter().map(|g| (*g as f64).powi(2)).sum::<f64>().sqrt() as f32;
        let c = self.begin(norm);
        update(params, grads, &mut self.m, &mut self.v, c);
        norm
    }

    /// Counts a step and returns its coefficients.
    fn begin(&mut self, norm: f32) -> Coefficients {
        let clip = match self.max_grad_norm {
            Some(max) if norm > max => max / (norm + 1e-6),
            _ => 1.0,
        };
        self.step += 1;
        let t = self.step as i32;
        let correction1 = 1.0 - self.beta1.powi(t);
        let correction2 = 1.0 - self.beta2.powi(t);
        let step_size = self.lr / correction1;
        Coefficients { clip, step_size, correction2, b1: self.beta1, b2: self.beta2, eps: self.eps }
    }
}

/// What one step applies to every parameter.
#[derive(Clone, Copy)]
struct Coefficients {
    clip: f32,
    step_size: f32,
    correction2: f32,
    b1: f32,
    b2: f32,
    eps: f32,
}

/// One step of Adam over contiguous slices (one layer's weights or biases), element by element
/// with the same operations in the same order for each: the compiler vectorises it, and every
/// lane rounds as the scalar code would.
///
/// # Panics
/// When the slices differ in length (gradients made for another network).
fn update(params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32], c: Coefficients) {
    assert!(
        grads.len() == params.len() && m.len() == params.len() && v.len() == params.len(),
        "gradients were made for another network"
    );
    let Coefficients { clip, step_size, correction2, b1, b2, eps } = c;
    for (((p, g), m), v) in params.iter_mut().zip(grads).zip(m.iter_mut()).zip(v.iter_mut()) {
        let g = g * clip;
        *m = b1 * *m + (1.0 - b1) * g;
        *v = b2 * *v + (1.0 - b2) * g * g;
        *p -= step_size * *m / ((*v / correction2).sqrt() + eps);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Activation, Init, Tape};

    #[test]
    fn adam_fits_a_linear_target() {
        // y = 2 x0 - x1 + 0.5 on a linear network: mean squared error must go to ~0.
        let mut net =
            Network::random(&[2, 1], Activation::Identity, Activation::Identity, Init::Xavier, 5);
        let mut adam = Adam::new(&net, 0.05).with_max_grad_norm(10.0);
        let rows = 16;
        let x: Vec<f32> = (0..rows * 2).map(|i| ((i * 7 % 13) as f32 / 6.0) - 1.0).collect();
        let target: Vec<f32> = x.chunks(2).map(|p| 2.0 * p[0] - p[1] + 0.5).collect();
        let mut tape = Tape::default();
        let mut grads = Gradients::zeros_like(&net);
        let mut mse = f32::INFINITY;
        for _ in 0..800 {
            let y = net.forward_train(&x, rows, &mut tape).unwrap().to_vec();
            mse = y.iter().zip(&target).map(|(a, b)| (a - b).powi(2)).sum::<f32>() / rows as f32;
            let g: Vec<f32> =
                y.iter().zip(&target).map(|(a, b)| 2.0 * (a - b) / rows as f32).collect();
            grads.zero();
            net.backward(&mut tape, &g, &mut grads, None).unwrap();
            adam.step(&mut net, &grads);
        }
        assert!(mse < 1e-6, "mse {mse}");
        let l = &net.layers()[0];
        assert!(
            (l.weight[0] - 2.0).abs() < 1e-3
                && (l.weight[1] + 1.0).abs() < 1e-3
                && (l.bias[0] - 0.5).abs() < 1e-3
        );
    }

    #[test]
    fn clipping_bounds_the_first_step() {
        // Adam's first step moves each parameter by at most lr regardless; with clipping the
        // step uses the clipped gradient, and the reported norm is the unclipped one.
        let mut net =
            Network::random(&[3, 2], Activation::Identity, Activation::Identity, Init::Xavier, 6);
        let before = net.clone();
        let mut grads = Gradients::zeros_like(&net);
        grads.layers[0].0.iter_mut().for_each(|g| *g = 100.0);
        let mut adam = Adam::new(&net, 0.01).with_max_grad_norm(0.5);
        let norm = adam.step(&mut net, &grads);
        assert!((norm - (6.0f32 * 1e4).sqrt()).abs() < 1e-2);
        for (a, b) in net.layers()[0].weight.iter().zip(&before.layers()[0].weight) {
            assert!((a - b).abs() <= 0.01 + 1e-6);
        }
    }
}
