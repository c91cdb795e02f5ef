//! Reverse-mode gradients: a [`Tape`] records one batched forward pass, and
//! [`Network::backward`] turns output gradients into parameter (and input) gradients.

use crate::linalg::{matmul, View};
use crate::network::{Activation, Network};
use crate::NnError;

/// Gradients shaped like a network's parameters: `(weight, bias)` per layer.
#[derive(Clone, Debug, PartialEq)]
pub struct Gradients {
    /// `(weight, bias)` gradients of each layer, shaped like [`crate::Dense::weight`] and `bias`.
    pub layers: Vec<(Vec<f32>, Vec<f32>)>,
}

impl Gradients {
    /// Zero gradients with the shapes of `net`'s parameters.
    pub fn zeros_like(net: &Network) -> Self {
        let layers =
            net.layers().iter().map(|l| (vec![0.0; l.weight.len()], vec![0.0; l.bias.len()]));
        Gradients { layers: layers.collect() }
    }

    /// Sets every gradient to zero (before accumulating a new minibatch).
    pub fn zero(&mut self) {
        for (w, b) in &mut self.layers {
            w.iter_mut().chain(b.iter_mut()).for_each(|v| *v = 0.0);
        }
    }

    /// Every gradient, layer by layer, weights before biases (the order [`crate::Adam`] uses).
    pub fn values(&self) -> impl Iterator<Item = &f32> {
        self.layers.iter().flat_map(|(w, b)| w.iter().chain(b))
    }

    /// Euclidean norm over all parameters.
    pub fn norm(&self) -> f32 {
        self.values().map(|g| (*g as f64).powi(2)).sum::<f64>().sqrt() as f32
    }

    /// Multiplies every gradient by `factor` (gradient-norm clipping).
    pub fn scale(&mut self, factor: f32) {
        for (w, b) in &mut self.layers {
            w.iter_mut().chain(b.iter_mut()).for_each(|v| *v *= factor);
        }
    }
}

/// The activations of one batched forward pass, kept for [`Network::backward`]; reuse one tape
/// across steps to avoid allocation.
#[derive(Clone, Debug, Default)]
pub struct Tape {
    rows: usize,
    /// The (normalised) network input, rows × inputs.
    input: Vec<f32>,
    /// Post-activation output of every layer, rows × outputs each.
    outputs: Vec<Vec<f32>>,
    delta: Vec<f32>,
    delta_prev: Vec<f32>,
}

impl Tape {
    /// Rows of the recorded batch.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The network's output of the recorded pass.
    pub fn output(&self) -> &[f32] {
        self.outputs.last().map(Vec::as_slice).unwrap_or(&[])
    }
}

/// `delta *= act'(z)`, written from the post-activation value `a` without branches (a
/// branchy ReLU mask cost most of the backward pass in earlier measurements).
pub(crate) fn multiply_by_derivative(activation: Activation, a: &[f32], delta: &mut [f32]) {
    match activation {
        Activation::Relu => {
            for (d, &a) in delta.iter_mut().zip(a) {
                *d *= (a > 0.0) as u8 as f32;
            }
        }
        Activation::Tanh => {
            for (d, &a) in delta.iter_mut().zip(a) {
                *d *= 1.0 - a * a;
            }
        }
        // σ' = σ(1 − σ).
        Activation::Sigmoid => {
            for (d, &a) in delta.iter_mut().zip(a) {
                *d *= a * (1.0 - a);
            }
        }
        Activation::Identity => {}
    }
}

impl Network {
    /// Forward pass over `rows` inputs that records what [`Network::backward`] needs; returns
    /// the outputs (rows × outputs).
    pub fn forward_train<'t>(
        &self,
        x: &[f32],
        rows: usize,
        tape: &'t mut Tape,
    ) -> Result<&'t [f32], NnError> {
        if x.len() != rows * self.inputs() {
            return Err(NnError::Shape(format!(
                "expected {rows} × {} input values, got {}",
                self.inputs(),
                x.len()
            )));
        }
        tape.rows = rows;
        tape.input.resize(x.len(), 0.0);
        match self.normalization() {
            Some(norm) => {
                for (src, dst) in
                    x.chunks_exact(self.inputs()).zip(tape.input.chunks_exact_mut(self.inputs()))
                {
                    norm.apply(src, dst);
                }
            }
            None => tape.input.copy_from_slice(x),
        }
        tape.outputs.resize_with(self.layers().len(), Vec::new);
        for (i, layer) in self.layers().iter().enumerate() {
            let (before, rest) = tape.outputs.split_at_mut(i);
            let src: &[f32] = if i == 0 { &tape.input } else { &before[i - 1] };
            let dst = &mut rest[0];
            dst.resize(rows * layer.outputs, 0.0);
            layer.forward_rows(src, rows, dst);
        }
        Ok(tape.output())
    }

    /// Adds to `grads` the gradient of a loss whose gradient with respect to the recorded
    /// outputs is `grad_output` (rows × outputs). With `input_grad`, also writes the gradient
    /// with respect to the raw (unnormalised) inputs, rows × inputs.
    pub fn backward(
        &self,
        tape: &mut Tape,
        grad_output: &[f32],
        grads: &mut Gradients,
        input_grad: Option<&mut [f32]>,
    ) -> Result<(), NnError> {
        let rows = tape.rows;
        if grad_output.len() != rows * self.outputs() || tape.outputs.len() != self.layers().len() {
            return Err(NnError::Shape(format!(
                "backward expects {rows} × {} output gradients after a forward_train pass, got {}",
                self.outputs(),
                grad_output.len()
            )));
        }
        if grads.layers.len() != self.layers().len() {
            return Err(NnError::Shape("gradients were made for another network".into()));
        }
        if let Some(g) = &input_grad {
            if g.len() != rows * self.inputs() {
                return Err(NnError::Shape(format!(
                    "input gradient needs {rows} × {} values, got {}",
                    self.inputs(),
                    g.len()
                )));
            }
        }
        tape.delta.clear();
        tape.delta.extend_from_slice(grad_output);
        for (i, layer) in self.layers().iter().enumerate().rev() {
            multiply_by_derivative(layer.activation, &tape.outputs[i], &mut tape.delta);
            let prev: &[f32] = if i == 0 { &tape.input } else { &tape.outputs[i - 1] };
            let (gw, gb) = &mut grads.layers[i];
            // dW += deltaᵀ · prev   (outputs × inputs)
            matmul(
                layer.outputs,
                layer.inputs,
                rows,
                gw,
                true,
                View::transposed(&tape.delta, layer.outputs),
                View::rows(prev, layer.inputs),
            );
            for row in tape.delta.chunks_exact(layer.outputs) {
                gb.iter_mut().zip(row).for_each(|(g, d)| *g += d);
            }
            if i > 0 || input_grad.is_some() {
                // delta_prev = delta · W   (rows × inputs)
                tape.delta_prev.resize(rows * layer.inputs, 0.0);
                matmul(
                    rows,
                    layer.inputs,
                    layer.outputs,
                    &mut tape.delta_prev,
                    false,
                    View::rows(&tape.delta, layer.outputs),
                    View::rows(&layer.weight, layer.inputs),
                );
                std::mem::swap(&mut tape.delta, &mut tape.delta_prev);
            }
        }
        if let Some(g) = input_grad {
            g.copy_from_slice(&tape.delta);
            if let Some(norm) = self.normalization() {
                for row in g.chunks_exact_mut(self.inputs()) {
                    row.iter_mut().zip(&norm.std).for_each(|(v, s)| *v /= s);
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Init, Normalization};

    /// Loss = Σ c_ij · y_ij with fixed c, so dL/dy = c; compare with central differences in f64.
    fn check_gradients(net: Network) {
        let rows = 5;
        let n_in = net.inputs();
        let x: Vec<f32> = (0..rows * n_in).map(|i| ((i * 37 % 17) as f32 / 8.0) - 1.0).collect();
        let c: Vec<f32> =
            (0..rows * net.outputs()).map(|i| ((i * 11 % 7) as f32 - 3.0) / 3.0).collect();
        let loss = |n: &Network, x: &[f32]| -> f64 {
            let mut t = Tape::default();
            let y = n.forward_train(x, rows, &mut t).unwrap();
            y.iter().zip(&c).map(|(a, b)| *a as f64 * *b as f64).sum()
        };
        let mut tape = Tape::default();
        net.forward_train(&x, rows, &mut tape).unwrap();
        let mut grads = Gradients::zeros_like(&net);
        let mut gx = vec![0.0; x.len()];
        net.backward(&mut tape, &c, &mut grads, Some(&mut gx)).unwrap();

        let h = 1e-2f32;
        for layer in 0..net.layers().len() {
            for idx in [0, 3, net.layers()[layer].weight.len() - 1] {
                let mut plus = net.clone();
                let mut minus = net.clone();
                plus.layers_mut().nth(layer).unwrap().0[idx] += h;
                minus.layers_mut().nth(layer).unwrap().0[idx] -= h;
                let numeric = (loss(&plus, &x) - loss(&minus, &x)) / (2.0 * h as f64);
                let analytic = grads.layers[layer].0[idx] as f64;
                assert!(
                    (numeric - analytic).abs() < 2e-2 * (1.0 + numeric.abs()),
                    "layer {layer} w[{idx}]: {numeric} vs {analytic}"
                );
            }
            let mut plus = net.clone();
            let mut minus = net.clone();
            plus.layers_mut().nth(layer).unwrap().1[0] += h;
            minus.layers_mut().nth(layer).unwrap().1[0] -= h;
            let numeric = (loss(&plus, &x) - loss(&minus, &x)) / (2.0 * h as f64);
            assert!(
                (numeric - grads.layers[layer].1[0] as f64).abs() < 2e-2 * (1.0 + numeric.abs())
            );
        }
        for idx in [0, 1, x.len() - 1] {
            let mut xp = x.clone();
            let mut xm = x.clone();
            xp[idx] += h;
            xm[idx] -= h;
            let numeric = (loss(&net, &xp) - loss(&net, &xm)) / (2.0 * h as f64);
            assert!(
                (numeric - gx[idx] as f64).abs() < 2e-2 * (1.0 + numeric.abs()),
                "x[{idx}]: {numeric} vs {}",
                gx[idx]
            );
        }
    }

    #[test]
    fn tanh_gradients_match_finite_differences() {
        check_gradients(Network::random(
            &[4, 7, 5, 3],
            Activation::Tanh,
            Activation::Identity,
            Init::Xavier,
            1,
        ));
    }

    #[test]
    fn sigmoid_gradients_match_finite_differences() {
        check_gradients(Network::random(
            &[4, 7, 5, 3],
            Activation::Sigmoid,
            Activation::Sigmoid,
            Init::Xavier,
            5,
        ));
    }

    #[test]
    fn relu_gradients_with_normalisation_match_finite_differences() {
        let net = Network::random(
            &[3, 6, 2],
            Activation::Relu,
            Activation::Tanh,
            Init::Orthogonal { gain: 1.4 },
            2,
        );
        let layers = net.layers().to_vec();
        let norm = Normalization { mean: vec![0.1, -0.2, 0.3], std: vec![0.5, 2.0, 1.5] };
        // Bias away from the ReLU kinks so that finite differences are well defined.
        let mut net = Network::with_normalization(layers, Some(norm)).unwrap();
        for (_, b) in net.layers_mut() {
            b.iter_mut().for_each(|v| *v = 0.3);
        }
        check_gradients(net);
    }

    #[test]
    fn tape_output_equals_forward_batch() {
        let net = Network::random(
            &[13, 64, 64, 6],
            Activation::Relu,
            Activation::Identity,
            Init::Xavier,
            4,
        );
        let x: Vec<f32> = (0..13 * 9).map(|i| (i as f32 * 0.37).sin()).collect();
        let mut tape = Tape::default();
        let a = net.forward_train(&x, 9, &mut tape).unwrap().to_vec();
        let mut ws = crate::Workspace::default();
        assert_eq!(a, net.forward_batch(&x, 9, &mut ws).unwrap());
    }
}
