//! The network type: a stack of dense layers, with forward passes for one input and for
//! row-major batches.

use crate::linalg::{matmul, View};
use crate::NnError;
use std::collections::TryReserveError;

/// Element-wise activation applied after a layer's affine map.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `max(x, 0)`.
    Relu,
    /// `tanh(x)`.
    Tanh,
    /// `x`: no activation (output layers, value heads).
    Identity,
    /// `1 / (1 + exp(−x))`, the logistic function (ONNX `Sigmoid`). Declared last so that the
    /// discriminants of the older variants, and so their `Hash`, do not change.
    Sigmoid,
}

impl Activation {
    /// The lowercase name used in model files and messages (`relu`, `tanh`, `identity`,
    /// `sigmoid`).
    pub fn name(self) -> &'static str {
        match self {
            Activation::Relu => "relu",
            Activation::Tanh => "tanh",
            Activation::Identity => "identity",
            Activation::Sigmoid => "sigmoid",
        }
    }

    /// The activation of one pre-activation value.
    #[inline]
    pub fn apply(self, v: f32) -> f32 {
        match self {
            Activation::Relu => v.max(0.0),
            Activation::Tanh => libm::tanhf(v),
            Activation::Identity => v,
            Activation::Sigmoid => sigmoid(v),
        }
    }

    /// The activation of one pre-activation value in f64, the verifier's arithmetic (its
    /// sampled truth and the end points of its relaxations). `libm` here too, so that the
    /// value is the same on every CPU.
    #[inline]
    pub fn apply_f64(self, v: f64) -> f64 {
        match self {
            Activation::Relu => v.max(0.0),
            Activation::Tanh => libm::tanh(v),
            Activation::Identity => v,
            // exp(−v) overflows to +∞ for v < −709, and 1/(1 + ∞) = 0 is the right limit.
            Activation::Sigmoid => 1.0 / (1.0 + libm::exp(-v)),
        }
    }
}

/// `1 / (1 + exp(−v))` in f32; `expf(−v)` overflows to +∞ for very negative `v`, which gives
/// the right limit 0, and underflows to 0 for very positive `v`, which gives 1.
#[inline]
fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + libm::expf(-v))
}

/// `y = activation(W x + b)`, with `W` stored `outputs × inputs` row-major (PyTorch's layout).
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// `outputs × inputs` weights, row-major.
    pub weight: Vec<f32>,
    /// One bias per output.
    pub bias: Vec<f32>,
    /// Applied to `W x + b`.
    pub activation: Activation,
}

impl Dense {
    /// A layer, checked: non-zero sizes, `weight` of `outputs × inputs` values and `bias` of
    /// `outputs` (finiteness is checked when the layer joins a [`Network`]).
    pub fn new(
        inputs: usize,
        outputs: usize,
        weight: Vec<f32>,
        bias: Vec<f32>,
        activation: Activation,
    ) -> Result<Self, NnError> {
        if inputs == 0 || outputs == 0 {
            return Err(NnError::Shape(format!(
                "a layer needs at least one input and one output, got {inputs} -> {outputs}"
            )));
        }
        let Some(count) = inputs.checked_mul(outputs) else {
            return Err(NnError::Shape(format!(
                "a {inputs} -> {outputs} layer has more weights than fit in memory"
            )));
        };
        if weight.len() != count {
            return Err(NnError::Shape(format!(
                "weight of a {inputs} -> {outputs} layer must hold {count} values, got {}",
                weight.len()
            )));
        }
        if bias.len() != outputs {
            return Err(NnError::Shape(format!(
                "bias of a {inputs} -> {outputs} layer must hold {outputs} values, got {}",
                bias.len()
            )));
        }
        Ok(Dense { inputs, outputs, weight, bias, activation })
    }

    /// Row `o` of the weight matrix: the weights into output `o`.
    #[inline]
    pub fn row(&self, o: usize) -> &[f32] {
        &self.weight[o * self.inputs..(o + 1) * self.inputs]
    }

    /// `rows` inputs, row-major in `x`; writes `rows × outputs` into `y`.
    pub(crate) fn forward_rows(&self, x: &[f32], rows: usize, y: &mut [f32]) {
        debug_assert_eq!(x.len(), rows * self.inputs);
        debug_assert_eq!(y.len(), rows * self.outputs);
        // y = x · Wᵀ, with W stored outputs × inputs; then bias and activation in one pass.
        matmul(
            rows,
            self.outputs,
            self.inputs,
            y,
            false,
            View::rows(x, self.inputs),
            View::transposed(&self.weight, self.inputs),
        );
        let bias = self.bias.as_slice();
        match self.activation {
            Activation::Relu => {
                for row in y.chunks_exact_mut(self.outputs) {
                    row.iter_mut().zip(bias).for_each(|(v, b)| *v = (*v + b).max(0.0));
                }
            }
            Activation::Tanh => {
                for row in y.chunks_exact_mut(self.outputs) {
                    row.iter_mut().zip(bias).for_each(|(v, b)| *v = libm::tanhf(*v + b));
                }
            }
            Activation::Sigmoid => {
                for row in y.chunks_exact_mut(self.outputs) {
                    row.iter_mut().zip(bias).for_each(|(v, b)| *v = sigmoid(*v + b));
                }
            }
            Activation::Identity => {
                for row in y.chunks_exact_mut(self.outputs) {
                    row.iter_mut().zip(bias).for_each(|(v, b)| *v += b);
                }
            }
        }
    }
}

/// Per-input affine normalisation applied before the first layer: `x' = (x - mean) / std`.
#[derive(Clone, Debug, PartialEq)]
pub struct Normalization {
    /// Subtracted from each input.
    pub mean: Vec<f32>,
    /// Each centred input is divided by this (finite, non-zero).
    pub std: Vec<f32>,
}

impl Normalization {
    /// Writes the normalised `x` into `out` (both one row of `mean.len()` values).
    #[inline]
    pub fn apply(&self, x: &[f32], out: &mut [f32]) {
        for ((o, v), (m, s)) in out.iter_mut().zip(x).zip(self.mean.iter().zip(&self.std)) {
            *o = (v - m) / s;
        }
    }
}

/// Errors unless `norm` has one finite mean and one finite non-zero std per input.
fn check_normalization(norm: &Normalization, inputs: usize) -> Result<(), NnError> {
    if norm.mean.len() != inputs || norm.std.len() != inputs {
        return Err(NnError::Shape(format!(
            "normalisation has {} means and {} stds for {} inputs",
            norm.mean.len(),
            norm.std.len(),
            inputs
        )));
    }
    if let Some(i) = norm.mean.iter().position(|m| !m.is_finite()) {
        return Err(NnError::Parameter(format!(
            "normalisation mean of input {i} is {}, expected a finite number",
            norm.mean[i]
        )));
    }
    if let Some(i) = norm.std.iter().position(|s| !(s.is_finite() && *s != 0.0)) {
        return Err(NnError::Parameter(format!(
            "normalisation std of input {i} is {}, expected a finite non-zero number",
            norm.std[i]
        )));
    }
    Ok(())
}

/// Errors unless every weight and bias of every layer is finite, naming the first that is not.
fn check_parameters(layers: &[Dense]) -> Result<(), NnError> {
    for (k, layer) in layers.iter().enumerate() {
        if let Some(j) = layer.weight.iter().position(|v| !v.is_finite()) {
            let (o, i) = (j / layer.inputs.max(1), j % layer.inputs.max(1));
            return Err(NnError::Parameter(format!(
                "layer {k} weight [{o}, {i}] (output {o}, input {i}) is {}, expected a finite \
                 number",
                layer.weight[j]
            )));
        }
        if let Some(j) = layer.bias.iter().position(|v| !v.is_finite()) {
            return Err(NnError::Parameter(format!(
                "layer {k} bias [{j}] is {}, expected a finite number",
                layer.bias[j]
            )));
        }
    }
    Ok(())
}

/// Descriptive data carried with a model file.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Metadata {
    /// Name of each input (e.g. `lidar_0`, `goal_distance`); empty when unknown.
    #[serde(default)]
    pub input_names: Vec<String>,
    /// Name of each output (e.g. the action each logit stands for); empty when unknown.
    #[serde(default)]
    pub output_names: Vec<String>,
    /// Free text: where the network comes from, what it is for.
    #[serde(default)]
    pub description: String,
}

/// A dense feed-forward network. The one network type of vigil: the learner trains it, the
/// estimator samples it, the verifier bounds it.
#[derive(Clone, Debug, PartialEq)]
pub struct Network {
    layers: Vec<Dense>,
    normalization: Option<Normalization>,
    /// Input/output names and description, saved with the model.
    pub metadata: Metadata,
}

/// Rows per block of a batched forward pass: small enough that one block's activations stay in
/// L2 cache through all layers, large enough to keep the matrix kernels busy.
const BLOCK_ROWS: usize = 512;

/// Reusable buffers for forward passes, so that acting and estimating allocate nothing.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    normalized: Vec<f32>,
    ping: Vec<f32>,
    pong: Vec<f32>,
    output: Vec<f32>,
}

/// Grows `buf` to hold at least `len` values, fallibly (its length does not change).
fn reserve_values(buf: &mut Vec<f32>, len: usize) -> Result<(), TryReserveError> {
    buf.try_reserve_exact(len.saturating_sub(buf.len()))
}

impl Workspace {
    /// Allocates what a [`Network::forward_batch`] of `rows` rows through `net` needs, and
    /// reports an allocation that fails instead of aborting (network widths and batch sizes
    /// can come from outside). `forward_batch` calls it; a caller that wants to tell "out of
    /// memory" apart from other errors calls it first.
    pub fn try_reserve(&mut self, net: &Network, rows: usize) -> Result<(), TryReserveError> {
        let block = rows.min(BLOCK_ROWS);
        let width = net.max_width();
        let overflow = || Vec::<f32>::new().try_reserve_exact(usize::MAX).unwrap_err();
        let scratch = block.checked_mul(width).ok_or_else(overflow)?;
        let output = rows.checked_mul(net.outputs()).ok_or_else(overflow)?;
        reserve_values(&mut self.ping, scratch)?;
        reserve_values(&mut self.pong, scratch)?;
        reserve_values(&mut self.output, output)?;
        if net.normalization.is_some() {
            reserve_values(&mut self.normalized, block * net.inputs())?;
        }
        Ok(())
    }
}

impl Network {
    /// A network of `layers` without input normalisation (see [`Network::with_normalization`]).
    pub fn new(layers: Vec<Dense>) -> Result<Self, NnError> {
        Self::with_normalization(layers, None)
    }

    /// Every way of building or loading a network ends here, so this is where parameters are
    /// checked: shapes must chain, every weight, bias and normalisation mean must be finite and
    /// every normalisation std finite and non-zero. (A NaN parameter makes outputs NaN, and NaN
    /// compares false, so such a policy would look safe to every check downstream.)
    pub fn with_normalization(
        layers: Vec<Dense>,
        normalization: Option<Normalization>,
    ) -> Result<Self, NnError> {
        let Some(first) = layers.first() else {
            return Err(NnError::Shape("a network needs at least one layer".into()));
        };
        for (i, pair) in layers.windows(2).enumerate() {
            if pair[0].outputs != pair[1].inputs {
                return Err(NnError::Shape(format!(
                    "layer {i} has {} outputs but layer {} has {} inputs",
                    pair[0].outputs,
                    i + 1,
                    pair[1].inputs
                )));
            }
        }
        if let Some(norm) = &normalization {
            check_normalization(norm, first.inputs)?;
        }
        check_parameters(&layers)?;
        Ok(Network { layers, normalization, metadata: Metadata::default() })
    }

    /// The dense layers, input side first.
    pub fn layers(&self) -> &[Dense] {
        &self.layers
    }

    /// Mutable access to the parameters; the shapes cannot change through it.
    pub fn layers_mut(&mut self) -> impl Iterator<Item = (&mut [f32], &mut [f32])> {
        self.layers.iter_mut().map(|l| (l.weight.as_mut_slice(), l.bias.as_mut_slice()))
    }

    /// The input normalisation, if any.
    pub fn normalization(&self) -> Option<&Normalization> {
        self.normalization.as_ref()
    }

    /// Replaces the input normalisation (e.g. a learner's running observation statistics);
    /// checked as in [`Network::with_normalization`].
    pub fn set_normalization(
        &mut self,
        normalization: Option<Normalization>,
    ) -> Result<(), NnError> {
        if let Some(norm) = &normalization {
            check_normalization(norm, self.inputs())?;
        }
        self.normalization = normalization;
        Ok(())
    }

    /// Input width (of the first layer).
    pub fn inputs(&self) -> usize {
        self.layers[0].inputs
    }

    /// Output width (of the last layer).
    pub fn outputs(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs
    }

    /// Widest layer output: the size of one row of the scratch buffers.
    fn max_width(&self) -> usize {
        self.layers.iter().map(|l| l.outputs).max().unwrap_or(0)
    }

    /// Weights and biases in all (normalisation excluded).
    pub fn parameter_count(&self) -> usize {
        self.layers.iter().map(|l| l.weight.len() + l.bias.len()).sum()
    }

    /// Multiply-adds per input row (×2 for FLOPs).
    pub fn macs_per_row(&self) -> usize {
        self.layers.iter().map(|l| l.weight.len()).sum()
    }

    /// Layer sizes as `13 -> 64 -> 64 -> 6`.
    pub fn shape_string(&self) -> String {
        let mut s = self.inputs().to_string();
        for l in &self.layers {
            s.push_str(&format!(" -> {}", l.outputs));
        }
        s
    }

    /// The affine folding of the normalisation into the first layer: the same function with no
    /// separate normalisation step (what the verifier propagates bounds through).
    pub fn folded(&self) -> Network {
        let mut layers = self.layers.clone();
        if let Some(norm) = &self.normalization {
            let first = &mut layers[0];
            for o in 0..first.outputs {
                let row = &mut first.weight[o * first.inputs..(o + 1) * first.inputs];
                let mut shift = 0.0f64;
                for (i, w) in row.iter_mut().enumerate() {
                    *w /= norm.std[i];
                    shift += (*w as f64) * norm.mean[i] as f64;
                }
                first.bias[o] -= shift as f32;
            }
        }
        Network { layers, normalization: None, metadata: self.metadata.clone() }
    }

    fn check_input(&self, len: usize, rows: usize) -> Result<(), NnError> {
        if len != rows * self.inputs() {
            return Err(NnError::Shape(format!(
                "expected {rows} × {} input values, got {len}",
                self.inputs()
            )));
        }
        Ok(())
    }

    /// Forward pass for one input; allocates only the first time a workspace is used.
    ///
    /// Uses the same matrix kernels as batches (AVX2/FMA or AVX-512 picked at run time), so one
    /// input gives the same bits as the same row of a batch.
    pub fn forward_one<'w>(&self, x: &[f32], ws: &'w mut Workspace) -> Result<&'w [f32], NnError> {
        self.check_input(x.len(), 1)?;
        let width = self.max_width();
        ws.ping.resize(width.max(self.inputs()), 0.0);
        ws.pong.resize(width, 0.0);
        let mut input: &[f32] = x;
        if let Some(norm) = &self.normalization {
            ws.normalized.resize(self.inputs(), 0.0);
            norm.apply(x, &mut ws.normalized);
            input = &ws.normalized;
        }
        let (mut cur, mut next) = (&mut ws.ping, &mut ws.pong);
        for (i, layer) in self.layers.iter().enumerate() {
            let src: &[f32] = if i == 0 { input } else { &cur[..layer.inputs] };
            layer.forward_rows(src, 1, &mut next[..layer.outputs]);
            std::mem::swap(&mut cur, &mut next);
        }
        Ok(&cur[..self.outputs()])
    }

    /// Forward pass for `rows` inputs stored row-major in `x`; returns `rows × outputs`
    /// row-major. Processes the batch in cache-sized blocks through all layers.
    pub fn forward_batch<'w>(
        &self,
        x: &[f32],
        rows: usize,
        ws: &'w mut Workspace,
    ) -> Result<&'w [f32], NnError> {
        self.check_input(x.len(), rows)?;
        let (n_in, n_out) = (self.inputs(), self.outputs());
        let width = self.max_width();
        let block = rows.min(BLOCK_ROWS);
        // Sizes come from outside (a model file, numpy weights): a buffer that does not fit is
        // an error, not an abort.
        ws.try_reserve(self, rows).map_err(|_| {
            NnError::Shape(format!(
                "a batch of {rows} rows through {} needs {} work values, more than fit in memory",
                self.shape_string(),
                self.work_values(rows)
            ))
        })?;
        ws.ping.resize(block * width, 0.0);
        ws.pong.resize(block * width, 0.0);
        ws.output.resize(rows * n_out, 0.0);
        if self.normalization.is_some() {
            ws.normalized.resize(block * n_in, 0.0);
        }
        for start in (0..rows).step_by(BLOCK_ROWS.max(1)) {
            let r = (rows - start).min(BLOCK_ROWS);
            let mut input = &x[start * n_in..(start + r) * n_in];
            if let Some(norm) = &self.normalization {
                let normalized = &mut ws.normalized[..r * n_in];
                for (src, dst) in input.chunks_exact(n_in).zip(normalized.chunks_exact_mut(n_in)) {
                    norm.apply(src, dst);
                }
                input = &ws.normalized[..r * n_in];
            }
            let last = self.layers.len() - 1;
            let (mut cur, mut next) = (&mut ws.ping, &mut ws.pong);
            for (i, layer) in self.layers.iter().enumerate() {
                let src: &[f32] = if i == 0 { input } else { &cur[..r * layer.inputs] };
                if i == last {
                    let dst = &mut ws.output[start * n_out..(start + r) * n_out];
                    layer.forward_rows(src, r, dst);
                } else {
                    layer.forward_rows(src, r, &mut next[..r * layer.outputs]);
                    std::mem::swap(&mut cur, &mut next);
                }
            }
        }
        Ok(&ws.output[..rows * n_out])
    }

    /// The f32 values of the work buffers a [`Network::forward_batch`] of `rows` rows holds
    /// (saturating: a size past `usize` is `usize::MAX`).
    pub fn work_values(&self, rows: usize) -> usize {
        let block = rows.min(BLOCK_ROWS);
        let scratch = block.saturating_mul(self.max_width()).saturating_mul(2);
        let output = rows.saturating_mul(self.outputs());
        let normalized =
            if self.normalization.is_some() { block.saturating_mul(self.inputs()) } else { 0 };
        scratch.saturating_add(output).saturating_add(normalized)
    }

    /// Convenience forward for one input that allocates; prefer [`Network::forward_one`] in
    /// loops.
    pub fn forward(&self, x: &[f32]) -> Result<Vec<f32>, NnError> {
        let mut ws = Workspace::default();
        Ok(self.forward_one(x, &mut ws)?.to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Network {
        // 2 -> 2 (relu) -> 1
        let l1 =
            Dense::new(2, 2, vec![1.0, -1.0, 0.5, 0.5], vec![0.0, -1.0], Activation::Relu).unwrap();
        let l2 = Dense::new(2, 1, vec![2.0, 3.0], vec![0.25], Activation::Identity).unwrap();
        Network::new(vec![l1, l2]).unwrap()
    }

    #[test]
    fn forward_matches_hand_computation() {
        let net = tiny();
        // x = (3, 1): h = relu(2, 1) = (2, 1); y = 4 + 3 + 0.25
        assert_eq!(net.forward(&[3.0, 1.0]).unwrap(), vec![7.25]);
        // x = (0, 1): h = relu(-1, -0.5) = 0; y = 0.25
        assert_eq!(net.forward(&[0.0, 1.0]).unwrap(), vec![0.25]);
    }

    #[test]
    fn batch_rows_equal_single_inputs_bit_for_bit_across_block_boundaries() {
        let net = tiny();
        let rows = BLOCK_ROWS * 2 + 37;
        let x: Vec<f32> = (0..rows * 2).map(|i| ((i * 7919) % 113) as f32 / 50.0 - 1.0).collect();
        let mut ws = Workspace::default();
        let batch = net.forward_batch(&x, rows, &mut ws).unwrap().to_vec();
        for r in 0..rows {
            let one = net.forward(&x[r * 2..r * 2 + 2]).unwrap();
            assert_eq!(one[0].to_bits(), batch[r].to_bits(), "row {r}: {} vs {}", one[0], batch[r]);
        }
    }

    #[test]
    fn normalisation_and_its_folding_agree() {
        let l1 = tiny().layers().to_vec();
        let norm = Normalization { mean: vec![1.0, -2.0], std: vec![2.0, 0.5] };
        let net = Network::with_normalization(l1, Some(norm)).unwrap();
        let folded = net.folded();
        for x in [[0.3f32, 0.7], [3.0, -1.0], [-2.0, 2.0]] {
            let a = net.forward(&x).unwrap()[0];
            let b = folded.forward(&x).unwrap()[0];
            assert!((a - b).abs() < 1e-5);
        }
    }

    #[test]
    fn shape_errors_are_reported() {
        assert!(Dense::new(2, 2, vec![0.0; 3], vec![0.0; 2], Activation::Relu).is_err());
        let a = Dense::new(2, 3, vec![0.0; 6], vec![0.0; 3], Activation::Relu).unwrap();
        let b = Dense::new(2, 1, vec![0.0; 2], vec![0.0; 1], Activation::Relu).unwrap();
        let err = Network::new(vec![a, b]).unwrap_err().to_string();
        assert!(err.contains("layer 0 has 3 outputs but layer 1 has 2 inputs"), "{err}");
        assert!(tiny().forward(&[1.0]).is_err());
    }
}
