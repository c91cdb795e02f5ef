//! One handler per supported operator: how each node changes the chain of layers being
//! assembled (see the module documentation of `onnx` for the patterns read).

use super::import::{Chain, Importer, NodeCtx, Operand, Pending};
use super::proto::NodeProto;
use super::tensor::{attr_float, attr_int, attribute, dims_string, strip_ones};
use super::MAX_IDENTITY_WIDTH;
use crate::{Activation, Dense, NnError};

impl Importer<'_> {
    /// A constant that is either a scalar or one value per feature of values of shape
    /// `features` (`shape` names that shape in messages), and the constant's rank.
    fn per_feature(
        &self,
        name: &str,
        features: &[usize],
        shape: &str,
        ctx: &NodeCtx,
    ) -> Result<(Vec<f64>, usize), NnError> {
        let c = self.floats(name, ctx)?;
        let width: usize = features.iter().product();
        let (cs, fs) = (strip_ones(&c.dims), strip_ones(features));
        if cs.is_empty() && c.data.len() == 1 {
            Ok((vec![c.data[0] as f64; width], c.dims.len()))
        } else if cs == fs && c.data.len() == width {
            Ok((c.data.iter().map(|&v| v as f64).collect(), c.dims.len()))
        } else {
            Err(ctx.error(format!(
                "constant `{name}` of shape {} does not match values of shape {shape} (vigil \
                 needs a scalar or one value per feature)",
                dims_string(&c.dims)
            )))
        }
    }

    pub(super) fn matmul(
        &self,
        chain: &mut Chain,
        operands: &[Operand],
        ctx: &NodeCtx,
    ) -> Result<(), NnError> {
        let name = match operands {
            [Operand::Dynamic, Operand::Constant(name)] => *name,
            [Operand::Constant(name), Operand::Dynamic] => {
                return self.matmul_weight_first(chain, name, ctx)
            }
            _ => return Err(ctx.error("expected two inputs: the value and a constant weight")),
        };
        let w = self.floats(name, ctx)?;
        let [inputs, outputs] = w.dims[..] else {
            return Err(ctx.error(format!(
                "weight `{name}` has shape {}; expected [inputs, outputs]",
                dims_string(&w.dims)
            )));
        };
        // ONNX stores [in, out]; vigil keeps [out, in].
        let weight = layer_weight(chain, (inputs, outputs), name, &w.dims, ctx, |o, i| {
            w.data[i * outputs + o] as f64
        })?;
        let features = chain.features.len();
        chain.features[features - 1] = outputs;
        start_layer(chain, inputs, outputs, weight, vec![0.0; outputs], ctx)
    }

    /// `MatMul(W, x)` with the weight `[out, in]` first, as converters from `.nnet` write it:
    /// `x` is one sample, a vector `[in]` (then `y` is `[out]`) or a column `[in, 1]` (then `y`
    /// is `[out, 1]`); the layer's weight is `W` itself.
    fn matmul_weight_first(
        &self,
        chain: &mut Chain,
        name: &str,
        ctx: &NodeCtx,
    ) -> Result<(), NnError> {
        let w = self.floats(name, ctx)?;
        let [outputs, inputs] = w.dims[..] else {
            return Err(ctx.error(format!(
                "weight `{name}` (the left operand) has shape {}; expected [outputs, inputs]",
                dims_string(&w.dims)
            )));
        };
        // An input [in, 1] is read as a batch of `in` values of one feature until a layer
        // shows it is a column vector: nothing before this layer depended on the reading.
        if chain.batched
            && chain.features == [1]
            && chain.fixed_batch == Some(inputs)
            && !chain.started()
            && chain.normalization.is_none()
        {
            chain.batched = false;
            chain.features = vec![inputs, 1];
        }
        let f = &chain.features;
        let rank = f.len();
        let vector = !chain.batched && f[..] == [inputs];
        let column = rank >= 2
            && f[rank - 1] == 1
            && f[rank - 2] == inputs
            && f[..rank - 2].iter().all(|&d| d == 1);
        if !(vector || column) || inputs == 0 {
            return Err(ctx.error(format!(
                "weight `{name}` of shape {} (the left operand, [outputs, inputs]) does not fit \
                 values of shape {}; vigil reads `weight[out, in] × value` on one sample, a \
                 vector [{inputs}] or a column [{inputs}, 1]",
                dims_string(&w.dims),
                chain.shape_string()
            )));
        }
        let count = inputs.checked_mul(outputs).and_then(|n| n.checked_add(outputs));
        chain.charge(count, &format!("a {inputs} -> {outputs} layer"), ctx)?;
        // ONNX's [out, in] is vigil's layout already.
        let weight: Vec<f64> = w.data.iter().map(|&v| v as f64).collect();
        if vector {
            chain.features = vec![outputs];
        } else {
            chain.features[rank - 2] = outputs;
        }
        start_layer(chain, inputs, outputs, weight, vec![0.0; outputs], ctx)
    }

    pub(super) fn gemm(
        &self,
        chain: &mut Chain,
        node: &NodeProto,
        operands: &[Operand],
        ctx: &NodeCtx,
    ) -> Result<(), NnError> {
        let (b_name, c_name) = match operands {
            [Operand::Dynamic, Operand::Constant(b)] => (*b, None),
            [Operand::Dynamic, Operand::Constant(b), Operand::Absent] => (*b, None),
            [Operand::Dynamic, Operand::Constant(b), Operand::Constant(c)] => (*b, Some(*c)),
            _ => {
                return Err(
                    ctx.error("vigil reads Gemm(value, constant weight, optional constant bias)")
                )
            }
        };
        if attr_int(node, "transA", 0) != 0 {
            return Err(ctx.error("transA = 1 is not supported"));
        }
        if !chain.batched && (chain.features.len() != 2 || chain.features[0] != 1) {
            return Err(ctx.error(format!(
                "Gemm needs a matrix [1, inputs] as its first operand, and the value has shape {}",
                chain.shape_string()
            )));
        }
        let trans_b = attr_int(node, "transB", 0) != 0;
        let alpha = attr_float(node, "alpha", 1.0) as f64;
        let beta = attr_float(node, "beta", 1.0) as f64;
        let b = self.floats(b_name, ctx)?;
        let [d0, d1] = b.dims[..] else {
            return Err(ctx.error(format!(
                "weight `{b_name}` has shape {}; expected a matrix",
                dims_string(&b.dims)
            )));
        };
        let (inputs, outputs) = if trans_b { (d1, d0) } else { (d0, d1) };
        let weight = layer_weight(chain, (inputs, outputs), b_name, &b.dims, ctx, |o, i| {
            let w = if trans_b { b.data[o * inputs + i] } else { b.data[i * outputs + o] };
            alpha * w as f64
        })?;
        let bias = match c_name {
            None => vec![0.0; outputs],
            Some(c) => {
                let shape = format!("[{}{outputs}]", if chain.batched { "batch, " } else { "1, " });
                let (c, _) = self.per_feature(c, &[outputs], &shape, ctx)?;
                c.into_iter().map(|v| beta * v).collect()
            }
        };
        chain.features = if chain.batched { vec![outputs] } else { vec![1, outputs] };
        start_layer(chain, inputs, outputs, weight, bias, ctx)
    }

    pub(super) fn elementwise(
        &self,
        chain: &mut Chain,
        op: &str,
        operands: &[Operand],
        ctx: &NodeCtx,
    ) -> Result<(), NnError> {
        let name = match (op, operands) {
            (_, [Operand::Dynamic, Operand::Constant(c)]) => *c,
            ("Add", [Operand::Constant(c), Operand::Dynamic]) => *c,
            (_, [Operand::Constant(_), Operand::Dynamic]) => {
                return Err(ctx.error(format!(
                    "vigil reads {op}(value, constant), not {op}(constant, value)"
                )))
            }
            (_, [Operand::Dynamic, Operand::Dynamic]) => {
                return Err(ctx.error("combines the value with itself; vigil reads one chain"))
            }
            _ => return Err(ctx.error("expected two inputs: the value and a constant")),
        };
        let (c, rank) = self.per_feature(name, &chain.features, &chain.shape_string(), ctx)?;
        if !chain.batched && rank > chain.features.len() {
            // Broadcasting against a constant of higher rank adds leading 1s to one sample.
            let ones = rank - chain.features.len();
            chain.features.splice(0..0, std::iter::repeat_n(1, ones));
        }
        if !chain.started() {
            // Before the first layer: the input normalisation (x - mean) / std.
            let width = chain.width();
            let (mean, std) =
                chain.normalization.get_or_insert_with(|| (vec![0.0; width], vec![1.0; width]));
            for ((m, s), c) in mean.iter_mut().zip(std.iter_mut()).zip(&c) {
                match op {
                    // (x - m)/s - c = (x - (m + c s))/s
                    "Sub" => *m += c * *s,
                    "Add" => *m -= c * *s,
                    // (x - m)/s / c = (x - m)/(s c)
                    _ => *s *= c,
                }
            }
            return Ok(());
        }
        if matches!(chain.pending, Pending::None) {
            let width = chain.width();
            chain.pending = Pending::Diagonal { scale: vec![1.0; width], shift: vec![0.0; width] };
        }
        match &mut chain.pending {
            Pending::Diagonal { scale, shift } => {
                for ((s, t), c) in scale.iter_mut().zip(shift.iter_mut()).zip(&c) {
                    match op {
                        "Sub" => *t -= c,
                        "Add" => *t += c,
                        _ => {
                            *s /= c;
                            *t /= c;
                        }
                    }
                }
            }
            Pending::Full { inputs, weight, bias, .. } => {
                for (o, (b, c)) in bias.iter_mut().zip(&c).enumerate() {
                    match op {
                        "Sub" => *b -= c,
                        "Add" => *b += c,
                        _ => {
                            *b /= c;
                            weight[o * *inputs..(o + 1) * *inputs].iter_mut().for_each(|w| *w /= c);
                        }
                    }
                }
            }
            Pending::None => unreachable!("set above"),
        }
        Ok(())
    }

    pub(super) fn reshape(
        &self,
        chain: &mut Chain,
        node: &NodeProto,
        operands: &[Operand],
        ctx: &NodeCtx,
    ) -> Result<(), NnError> {
        let [Operand::Dynamic, Operand::Constant(name)] = operands else {
            return Err(ctx.error("expected the value and a constant shape"));
        };
        let shape = self.ints(name, ctx)?;
        let width = chain.width() as i64;
        let keep_batch = |d: i64| {
            d == -1
                || (d == 0 && attr_int(node, "allowzero", 0) == 0)
                || (d == 1 && chain.batch_is_one)
        };
        let flat = match shape[..] {
            [a, b] => keep_batch(a) && (b == width || (b == -1 && a != -1)),
            _ => false,
        };
        if flat && chain.batched {
            chain.features = vec![chain.width()];
            return Ok(());
        }
        if !chain.batched || chain.batch_is_one {
            // One sample: any shape of the same size keeps its values in order (a batch fixed at
            // 1 may be dropped, e.g. [1, 5] to [5, 1] for `MatMul(W, x)`).
            let full: Vec<usize> = if chain.batched {
                std::iter::once(1).chain(chain.features.iter().copied()).collect()
            } else {
                chain.features.clone()
            };
            let zero_copies = attr_int(node, "allowzero", 0) == 0;
            let target = reshaped(&full, &shape, zero_copies).ok_or_else(|| {
                ctx.error(format!(
                    "Reshape of a value of shape {} to {shape:?}: not a shape of {width} values",
                    chain.shape_string()
                ))
            })?;
            match target.first() {
                // A leading 1 stays the batch dimension if there was one.
                Some(1) if chain.batched => chain.features = target[1..].to_vec(),
                _ => {
                    chain.batched = false;
                    chain.features = target;
                }
            }
            return Ok(());
        }
        if !flat {
            return Err(ctx.error(format!(
                "Reshape to {shape:?} is not a flattening to [batch, {width}]; vigil supports \
                 only that"
            )));
        }
        chain.features = vec![chain.width()];
        Ok(())
    }

    /// `Squeeze` or `Unsqueeze` (axes from the second input, opset 13, or the `axes`
    /// attribute): drops or inserts dimensions of size 1, which keeps one sample's values in
    /// order. The batch dimension may be dropped only when it is fixed at 1, and nothing may be
    /// inserted before it.
    pub(super) fn squeeze(
        &self,
        chain: &mut Chain,
        node: &NodeProto,
        op: &str,
        operands: &[Operand],
        ctx: &NodeCtx,
    ) -> Result<(), NnError> {
        let axes = match operands {
            [Operand::Dynamic] | [Operand::Dynamic, Operand::Absent] => {
                attribute(node, "axes").map(|a| a.ints.clone())
            }
            [Operand::Dynamic, Operand::Constant(name)] => Some(self.ints(name, ctx)?),
            _ => return Err(ctx.error("expected the value and optional constant axes")),
        };
        let batch = chain.batched.then_some(chain.batch_is_one);
        // The value's whole shape, the batch dimension as 0 if it is not fixed at 1.
        let full: Vec<usize> = match batch {
            Some(one) => {
                std::iter::once(usize::from(one)).chain(chain.features.iter().copied()).collect()
            }
            None => chain.features.clone(),
        };
        let axes_text = axes.as_ref().map_or("none".to_string(), |a| format!("{a:?}"));
        let fail = |why: &str| {
            ctx.error(format!(
                "{op} with axes {axes_text} on a value of shape {}: {why}",
                chain.shape_string()
            ))
        };
        let shape: Vec<usize>;
        if op == "Squeeze" {
            let mut drop = vec![false; full.len()];
            match &axes {
                None if batch == Some(false) => {
                    return Err(fail("without axes, the result would depend on the batch size"))
                }
                None => full.iter().zip(&mut drop).for_each(|(&d, x)| *x = d == 1),
                Some(axes) => {
                    for &a in axes {
                        let i =
                            axis_index(a, full.len()).ok_or_else(|| fail("axis out of range"))?;
                        if i == 0 && batch == Some(false) {
                            return Err(fail("the batch dimension is not fixed at 1"));
                        }
                        if full[i] != 1 {
                            return Err(fail("only dimensions of size 1 can be squeezed"));
                        }
                        drop[i] = true;
                    }
                }
            }
            shape = full.iter().zip(&drop).filter(|(_, &x)| !x).map(|(&d, _)| d).collect();
            if batch.is_some() && !drop[0] {
                // The batch dimension is kept.
                chain.features = shape[1..].to_vec();
                return Ok(());
            }
        } else {
            let axes = axes.ok_or_else(|| fail("Unsqueeze needs axes"))?;
            let rank = full.len() + axes.len();
            let mut insert = vec![false; rank];
            for &a in &axes {
                let i = axis_index(a, rank).ok_or_else(|| fail("axis out of range"))?;
                if insert[i] {
                    return Err(fail("an axis is repeated"));
                }
                insert[i] = true;
            }
            if batch == Some(false) && insert[0] {
                return Err(fail("vigil keeps the batch dimension first"));
            }
            let mut dims = full.iter();
            shape =
                insert.iter().map(|&x| if x { 1 } else { *dims.next().unwrap_or(&1) }).collect();
            if batch == Some(false) {
                chain.features = shape[1..].to_vec();
                return Ok(());
            }
        }
        if batch == Some(true) && shape.first() == Some(&1) && op == "Unsqueeze" {
            // [1, f] stays batched with a batch of one.
            chain.features = shape[1..].to_vec();
        } else {
            chain.batched = false;
            chain.features = shape;
        }
        Ok(())
    }
}

/// Index of `axis` (negative counts from the end) in a shape of rank `rank`.
fn axis_index(axis: i64, rank: usize) -> Option<usize> {
    let rank = i64::try_from(rank).ok()?;
    let a = if axis < 0 { axis + rank } else { axis };
    (0..rank).contains(&a).then_some(a as usize)
}

/// The shape `target` (ONNX Reshape: one -1 inferred, 0 copies the dimension of `full` if
/// `zero_copies`) of a value of shape `full`, if it has as many values.
fn reshaped(full: &[usize], target: &[i64], zero_copies: bool) -> Option<Vec<usize>> {
    let width: usize = full.iter().product();
    let mut dims = Vec::with_capacity(target.len());
    let mut infer = None;
    let mut known = 1usize;
    for (i, &d) in target.iter().enumerate() {
        let size = match d {
            -1 if infer.is_none() => {
                infer = Some(i);
                1
            }
            0 if zero_copies => *full.get(i)?,
            d => usize::try_from(d).ok()?,
        };
        known = known.checked_mul(size)?;
        dims.push(size);
    }
    if let Some(i) = infer {
        if known == 0 || !width.is_multiple_of(known) {
            return None;
        }
        dims[i] = width / known;
    } else if known != width {
        return None;
    }
    Some(dims)
}

/// The `outputs × inputs` weight of a layer read from constant `name` (of shape `dims`), with
/// entry `(o, i)` from `value`: checked to fit the chain's value and charged to its budget
/// before it is allocated. A layer with `inputs` inputs must read a flat vector of that many
/// features (leading dimensions of size 1 are fine: MatMul acts on the last one).
fn layer_weight(
    chain: &mut Chain,
    (inputs, outputs): (usize, usize),
    name: &str,
    dims: &[usize],
    ctx: &NodeCtx,
    value: impl Fn(usize, usize) -> f64,
) -> Result<Vec<f64>, NnError> {
    let last = chain.features.last().copied().unwrap_or(0);
    if last != inputs || chain.width() != inputs || inputs == 0 {
        return Err(ctx.error(format!(
            "weight `{name}` of shape {} does not fit values of shape [batch, {}]",
            dims_string(dims),
            chain.features.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")
        )));
    }
    let count = inputs.checked_mul(outputs).and_then(|n| n.checked_add(outputs));
    chain.charge(count, &format!("a {inputs} -> {outputs} layer"), ctx)?;
    let mut weight = vec![0.0; inputs * outputs];
    for o in 0..outputs {
        for i in 0..inputs {
            weight[o * inputs + i] = value(o, i);
        }
    }
    Ok(weight)
}

/// `Relu`, `Tanh` or `Sigmoid`: ends the pending affine map with `activation`.
pub(super) fn activation(
    chain: &mut Chain,
    activation: Activation,
    operands: &[Operand],
    ctx: &NodeCtx,
) -> Result<(), NnError> {
    let [Operand::Dynamic] = operands else {
        return Err(ctx.error("expected one input"));
    };
    let after_relu = chain.layers.last().map(|l| l.activation) == Some(Activation::Relu);
    // relu(relu(x)) = relu(x): no need for an identity layer.
    if !(activation == Activation::Relu && after_relu && matches!(chain.pending, Pending::None)) {
        close_layer(chain, activation, ctx)?;
    }
    Ok(())
}

/// `Flatten` to `[batch, features]` (axis 1): the chain's features become one flat vector. One
/// sample without a batch dimension may be flattened at any axis (ONNX's `[d0 ⋯ d(axis-1),
/// d(axis) ⋯]` keeps its values in order).
pub(super) fn flatten(
    chain: &mut Chain,
    node: &NodeProto,
    operands: &[Operand],
    ctx: &NodeCtx,
) -> Result<(), NnError> {
    let [Operand::Dynamic] = operands else {
        return Err(ctx.error("expected one input"));
    };
    let axis = attr_int(node, "axis", 1);
    if !chain.batched {
        let rank = chain.features.len() as i64;
        let at = if axis < 0 { axis + rank } else { axis };
        if !(0..=rank).contains(&at) {
            return Err(ctx.error(format!(
                "Flatten with axis {axis} on a value of shape {} (rank {rank})",
                chain.shape_string()
            )));
        }
        let (outer, inner) = chain.features.split_at(at as usize);
        chain.features = vec![outer.iter().product(), inner.iter().product()];
        return Ok(());
    }
    let rank = chain.features.len() as i64 + 1;
    let axis = if axis < 0 { axis + rank } else { axis };
    if axis != 1 {
        return Err(ctx.error(format!(
            "Flatten with axis {axis} on a value of rank {rank}; vigil supports \
             flattening to [batch, features] (axis 1)"
        )));
    }
    chain.features = vec![chain.width()];
    Ok(())
}

/// Starts a new affine map `W x + b` (`W` outputs × inputs), composing it with a pending
/// element-wise map, or closing a pending full map as an identity-activation layer.
fn start_layer(
    chain: &mut Chain,
    inputs: usize,
    outputs: usize,
    mut weight: Vec<f64>,
    mut bias: Vec<f64>,
    ctx: &NodeCtx,
) -> Result<(), NnError> {
    match std::mem::replace(&mut chain.pending, Pending::None) {
        Pending::None => {}
        Pending::Diagonal { scale, shift } => {
            // W (s ⊙ x + t) + b = (W diag s) x + (W t + b)
            for o in 0..outputs {
                let row = &mut weight[o * inputs..(o + 1) * inputs];
                bias[o] += row.iter().zip(&shift).map(|(w, t)| w * t).sum::<f64>();
                row.iter_mut().zip(&scale).for_each(|(w, s)| *w *= s);
            }
        }
        full @ Pending::Full { .. } => {
            // Two affine maps in a row: keep them as two layers so that the weights stay the
            // file's own.
            chain.pending = full;
            close_layer(chain, Activation::Identity, ctx)?;
        }
    }
    chain.pending = Pending::Full { inputs, outputs, weight, bias };
    Ok(())
}

/// Ends the pending affine map with `activation`, appending a dense layer.
pub(super) fn close_layer(
    chain: &mut Chain,
    activation: Activation,
    ctx: &NodeCtx,
) -> Result<(), NnError> {
    let width = chain.width();
    if !matches!(chain.pending, Pending::Full { .. }) {
        // The identity (or diagonal) layer is synthesised: it is charged here, file-backed
        // layers when their map starts.
        let count = width.checked_mul(width).and_then(|n| n.checked_add(width));
        chain.charge(count, &format!("an element-wise layer of width {width}"), ctx)?;
    }
    let pending = std::mem::replace(&mut chain.pending, Pending::None);
    let (inputs, outputs, weight, bias) = match pending {
        Pending::Full { inputs, outputs, weight, bias } => (inputs, outputs, weight, bias),
        Pending::Diagonal { scale, shift } => (width, width, diagonal(&scale, width, ctx)?, shift),
        Pending::None => (width, width, diagonal(&vec![1.0; width], width, ctx)?, vec![0.0; width]),
    };
    let weight: Vec<f32> = weight.iter().map(|&v| v as f32).collect();
    let bias: Vec<f32> = bias.iter().map(|&v| v as f32).collect();
    if weight.iter().chain(&bias).any(|v| !v.is_finite()) {
        return Err(ctx.error(format!(
            "layer {} has a weight or bias that is NaN or infinite",
            chain.layers.len()
        )));
    }
    let layer = Dense::new(inputs, outputs, weight, bias, activation).map_err(|e| ctx.error(e))?;
    chain.layers.push(layer);
    Ok(())
}

/// The `width × width` matrix with `scale` on its diagonal.
fn diagonal(scale: &[f64], width: usize, ctx: &NodeCtx) -> Result<Vec<f64>, NnError> {
    if width > MAX_IDENTITY_WIDTH {
        return Err(ctx.error(format!(
            "this would need an element-wise layer of width {width} (at most \
             {MAX_IDENTITY_WIDTH} supported)"
        )));
    }
    let mut weight = vec![0.0; width * width];
    for (i, s) in scale.iter().enumerate() {
        weight[i * width + i] = *s;
    }
    Ok(weight)
}
