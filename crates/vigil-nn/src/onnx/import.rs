//! ONNX import: the walk over the graph's nodes, which must form one chain of values, and the
//! chain of dense layers assembled along it. The operators' handlers are in `ops`, the
//! decoding of constants in `tensor`.

use std::collections::HashMap;
use std::path::Path;

use super::ops::{activation, close_layer, flatten};
use super::proto::tensor_shape_proto::{dimension, Dimension};
use super::proto::{data_type, ModelProto, NodeProto, ValueInfoProto};
use super::tensor::{type_name, Constant};
use super::{
    format_error, INPUT_NAMES_KEY, MAX_FEATURES, MAX_PARAMETERS, OUTPUT_NAMES_KEY,
    PARAMETERS_BEYOND_FILE,
};
use crate::text::excerpt;
use crate::{Activation, Dense, Metadata, Network, NnError, Normalization};

/// The affine map of the layer being assembled, before its activation is known.
pub(super) enum Pending {
    /// No map since the last activation (or since the input).
    None,
    /// Element-wise `scale * x + shift` (from Sub/Div/Add after a layer's activation).
    Diagonal { scale: Vec<f64>, shift: Vec<f64> },
    /// `W x + b`, `W` outputs × inputs row-major.
    Full { inputs: usize, outputs: usize, weight: Vec<f64>, bias: Vec<f64> },
}

/// The single chain of computed values that the graph must be.
pub(super) struct Chain {
    /// Name of the value the next node must read.
    pub(super) current: String,
    /// Shape of the current value without its batch dimension; if `batched` is false, its
    /// whole shape.
    pub(super) features: Vec<usize>,
    /// Whether the current value has a leading batch dimension. A rank-1 graph input (`[n]`, as
    /// converters from `.nnet` write) is one sample without one, and so are the values computed
    /// from it (`[n, 1]` column vectors included).
    pub(super) batched: bool,
    /// Whether the graph input's batch dimension is fixed at 1 (then `Reshape` to `[1, -1]` is a
    /// no-op).
    pub(super) batch_is_one: bool,
    /// The graph input's batch dimension when it is fixed (an input `[n, 1]` may be a column
    /// vector of `n` features, read so if `MatMul(W, x)` is the first layer).
    pub(super) fixed_batch: Option<usize>,
    /// Input normalisation `(x - mean) / std` from Sub/Div/Add before the first layer.
    pub(super) normalization: Option<(Vec<f64>, Vec<f64>)>,
    pub(super) layers: Vec<Dense>,
    pub(super) pending: Pending,
    /// Parameters the import may still build (see [`PARAMETERS_BEYOND_FILE`]).
    pub(super) budget: usize,
    /// The budget the import started with, for messages.
    pub(super) limit: usize,
}

impl Chain {
    /// Takes `count` parameters from the budget before they are allocated.
    pub(super) fn charge(
        &mut self,
        count: Option<usize>,
        what: &str,
        ctx: &NodeCtx,
    ) -> Result<(), NnError> {
        match count {
            Some(n) if n <= self.budget => {
                self.budget -= n;
                Ok(())
            }
            _ => Err(ctx.error(format!(
                "{what} would take the network past {} parameters, the most this {}-byte file \
                 may build (at most {MAX_PARAMETERS}, and {PARAMETERS_BEYOND_FILE} plus one per \
                 byte of the file)",
                self.limit,
                self.file_bytes()
            ))),
        }
    }

    fn file_bytes(&self) -> usize {
        self.limit.saturating_sub(PARAMETERS_BEYOND_FILE)
    }

    pub(super) fn width(&self) -> usize {
        self.features.iter().product()
    }

    pub(super) fn started(&self) -> bool {
        !self.layers.is_empty() || !matches!(self.pending, Pending::None)
    }

    /// The current value's shape, for messages: `[batch, 4]`, or `[4]` without a batch.
    pub(super) fn shape_string(&self) -> String {
        let batch = self.batched.then(|| "batch".to_string());
        let dims: Vec<String> =
            batch.into_iter().chain(self.features.iter().map(|d| d.to_string())).collect();
        format!("[{}]", dims.join(", "))
    }
}

/// Which of a node's inputs is the chain's value, which a constant.
pub(super) enum Operand<'m> {
    Dynamic,
    Constant(&'m str),
    Absent,
}

/// The node being imported, for error messages.
pub(super) struct NodeCtx<'a> {
    pub(super) path: &'a Path,
    pub(super) op: &'a str,
    pub(super) label: String,
}

impl NodeCtx<'_> {
    pub(super) fn error(&self, message: impl std::fmt::Display) -> NnError {
        format_error(self.path, format!("node `{}` ({}): {message}", self.label, self.op))
    }

    pub(super) fn unsupported(&self) -> NnError {
        NnError::UnsupportedOnnx {
            path: self.path.to_path_buf(),
            op: self.op.to_string(),
            node: self.label.clone(),
        }
    }
}

pub(super) struct Importer<'m> {
    pub(super) path: &'m Path,
    pub(super) constants: HashMap<&'m str, Constant<'m>>,
    /// Every value name defined so far, with what defined it: ONNX graphs assign each value
    /// once (static single assignment), and a second assignment would silently shadow the first.
    pub(super) defined: HashMap<&'m str, String>,
}

pub(super) fn import(
    model: &ModelProto,
    path: &Path,
    file_bytes: usize,
) -> Result<Network, NnError> {
    let graph =
        model.graph.as_ref().ok_or_else(|| format_error(path, "not an ONNX model: no graph"))?;
    let mut imp = Importer { path, constants: HashMap::new(), defined: HashMap::new() };
    for tensor in &graph.initializer {
        if tensor.name.is_empty() {
            return Err(format_error(path, "an initializer has no name"));
        }
        if imp.constants.insert(&tensor.name, Constant::Tensor(tensor)).is_some() {
            return Err(format_error(
                path,
                format!("initializer `{}` is defined twice", excerpt(&tensor.name)),
            ));
        }
        imp.defined.insert(&tensor.name, "an initializer".into());
    }
    for input in &graph.input {
        // ACAS Xu lists its weights as graph inputs too: an input may share an initializer's
        // name (the initializer is its value), but not another input's.
        if !imp.constants.contains_key(input.name.as_str())
            && imp.defined.insert(&input.name, "a graph input".into()).is_some()
        {
            return Err(format_error(
                path,
                format!("graph input `{}` is declared twice", excerpt(&input.name)),
            ));
        }
    }

    let dynamic: Vec<&ValueInfoProto> =
        graph.input.iter().filter(|i| !imp.constants.contains_key(i.name.as_str())).collect();
    let input = match dynamic.as_slice() {
        [one] => *one,
        [] => return Err(format_error(path, "the graph has no input that is not a constant")),
        many => {
            let names: Vec<&str> = many.iter().map(|i| i.name.as_str()).collect();
            return Err(format_error(
                path,
                format!(
                    "the graph has {} non-constant inputs ({}); a vigil network has one",
                    many.len(),
                    names.join(", ")
                ),
            ));
        }
    };
    let shape = imp.input_shape(input)?;
    let mut chain = Chain {
        current: input.name.clone(),
        features: shape.features,
        batched: shape.batched,
        batch_is_one: shape.batch == Some(1),
        fixed_batch: shape.batch,
        normalization: None,
        layers: Vec::new(),
        pending: Pending::None,
        budget: 0,
        limit: 0,
    };
    chain.limit = MAX_PARAMETERS.min(PARAMETERS_BEYOND_FILE.saturating_add(file_bytes));
    chain.budget = chain.limit;
    for (index, node) in graph.node.iter().enumerate() {
        imp.node(&mut chain, node, index)?;
    }

    let output = match graph.output.as_slice() {
        [one] => one,
        outputs => {
            return Err(format_error(
                path,
                format!("the graph has {} outputs; a vigil network has one", outputs.len()),
            ))
        }
    };
    if output.name != chain.current {
        return Err(format_error(
            path,
            format!(
                "graph output `{}` is not the end of the chain of layers (the last node computes \
                 `{}`)",
                excerpt(&output.name),
                excerpt(&chain.current)
            ),
        ));
    }
    let end = NodeCtx { path, op: "graph output", label: output.name.clone() };
    imp.check_output_shape(output, &chain, &end)?;
    let mut net = finish(chain, &end)?;
    net.metadata = metadata(model, &net, path)?;
    Ok(net)
}

/// Turns the assembled chain into a network: the pending map becomes a last identity layer.
fn finish(mut chain: Chain, end: &NodeCtx) -> Result<Network, NnError> {
    if !matches!(chain.pending, Pending::None) {
        close_layer(&mut chain, Activation::Identity, end)?;
    }
    if chain.layers.is_empty() {
        return Err(format_error(end.path, "the graph contains no dense layer"));
    }
    let normalization = match chain.normalization.take() {
        None => None,
        Some((mean, std)) => {
            let mean: Vec<f32> = mean.iter().map(|&v| v as f32).collect();
            let std: Vec<f32> = std.iter().map(|&v| v as f32).collect();
            if let Some(i) = mean.iter().position(|v| !v.is_finite()) {
                return Err(format_error(
                    end.path,
                    format!("the input normalisation has a non-finite offset for input {i}"),
                ));
            }
            if let Some(i) = std.iter().position(|v| !(v.is_finite() && *v != 0.0)) {
                return Err(format_error(
                    end.path,
                    format!(
                        "the input normalisation divides input {i} by {} (needs a finite \
                         non-zero number)",
                        std[i]
                    ),
                ));
            }
            Some(Normalization { mean, std })
        }
    };
    Network::with_normalization(chain.layers, normalization)
        .map_err(|e| format_error(end.path, e.to_string()))
}

fn node_label(node: &NodeProto, index: usize) -> String {
    if !node.name.is_empty() {
        node.name.clone()
    } else if let Some(out) = node.output.first().filter(|o| !o.is_empty()) {
        out.clone()
    } else {
        format!("#{index}")
    }
}

fn shape_string(dims: &[Dimension]) -> String {
    let parts: Vec<String> = dims
        .iter()
        .map(|d| match &d.value {
            Some(dimension::Value::DimValue(v)) => v.to_string(),
            Some(dimension::Value::DimParam(p)) if !p.is_empty() => p.clone(),
            _ => "?".to_string(),
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

impl<'m> Importer<'m> {
    fn error(&self, message: impl Into<String>) -> NnError {
        format_error(self.path, message)
    }

    /// Feature dimensions of the graph input, and its batch dimension if any.
    fn input_shape(&self, input: &ValueInfoProto) -> Result<InputShape, NnError> {
        let name = &input.name;
        let tensor = input
            .r#type
            .as_ref()
            .and_then(|t| t.tensor_type.as_ref())
            .ok_or_else(|| self.error(format!("graph input `{name}` is not a tensor")))?;
        if !matches!(tensor.elem_type, 0 | data_type::FLOAT | data_type::DOUBLE) {
            return Err(self.error(format!(
                "graph input `{name}` has element type {}; vigil reads float tensors",
                type_name(tensor.elem_type)
            )));
        }
        let shape = tensor.shape.as_ref().ok_or_else(|| {
            self.error(format!("graph input `{name}` has no shape; vigil needs [batch, features]"))
        })?;
        let bad_shape = || {
            self.error(format!(
                "graph input `{name}` has shape {}; vigil needs [batch, features...] or one \
                 sample [features] with fixed positive feature sizes (at most {MAX_FEATURES} \
                 features)",
                shape_string(&shape.dim)
            ))
        };
        // A rank-1 input is one sample: its one dimension is the features.
        let batched = match shape.dim.len() {
            0 => return Err(bad_shape()),
            1 => false,
            _ => true,
        };
        let batch = match shape.dim[0].value {
            Some(dimension::Value::DimValue(v)) if batched && v > 0 => usize::try_from(v).ok(),
            _ => None,
        };
        let feature_dims = if batched { &shape.dim[1..] } else { &shape.dim[..] };
        let mut features = Vec::with_capacity(feature_dims.len());
        let mut width = 1usize;
        for d in feature_dims {
            let size = match d.value {
                Some(dimension::Value::DimValue(v)) if v > 0 => {
                    usize::try_from(v).map_err(|_| bad_shape())?
                }
                _ => return Err(bad_shape()),
            };
            width = width.checked_mul(size).filter(|&w| w <= MAX_FEATURES).ok_or_else(bad_shape)?;
            features.push(size);
        }
        Ok(InputShape { features, batched, batch })
    }

    /// If the graph output declares fixed feature sizes, they must match the network's.
    fn check_output_shape(
        &self,
        output: &ValueInfoProto,
        chain: &Chain,
        end: &NodeCtx,
    ) -> Result<(), NnError> {
        let width = chain.width();
        let Some(shape) = output
            .r#type
            .as_ref()
            .and_then(|t| t.tensor_type.as_ref())
            .and_then(|t| t.shape.as_ref())
        else {
            return Ok(());
        };
        // A batched value's output is declared [batch, features...]; an unbatched one's with
        // its features only.
        let skip = usize::from(chain.batched);
        let mut declared = 1u64;
        for d in shape.dim.iter().skip(skip) {
            match d.value {
                Some(dimension::Value::DimValue(v)) if v >= 0 => {
                    declared = declared.saturating_mul(v as u64)
                }
                _ => return Ok(()), // symbolic: nothing to check
            }
        }
        if shape.dim.len() > skip && declared != width as u64 {
            return Err(end.error(format!(
                "the graph output is declared with shape {} but the layers compute {width} values",
                shape_string(&shape.dim)
            )));
        }
        Ok(())
    }

    fn node(
        &mut self,
        chain: &mut Chain,
        node: &'m NodeProto,
        index: usize,
    ) -> Result<(), NnError> {
        let qualified;
        let op = if node.domain.is_empty() || node.domain == "ai.onnx" {
            node.op_type.as_str()
        } else {
            qualified = format!("{}.{}", node.domain, node.op_type);
            qualified.as_str()
        };
        let op_text = excerpt(op);
        let ctx =
            NodeCtx { path: self.path, op: &op_text, label: excerpt(&node_label(node, index)) };
        let known = matches!(
            op,
            "Constant"
                | "Identity"
                | "MatMul"
                | "Gemm"
                | "Add"
                | "Sub"
                | "Div"
                | "Relu"
                | "Tanh"
                | "Sigmoid"
                | "Flatten"
                | "Reshape"
                | "Squeeze"
                | "Unsqueeze"
        );
        if !known {
            return Err(ctx.unsupported());
        }
        let output = match node.output.as_slice() {
            [one] if !one.is_empty() => one.as_str(),
            _ => return Err(ctx.error("expected exactly one output")),
        };
        if let Some(by) = self.defined.get(output) {
            return Err(ctx.error(format!(
                "assigns `{}`, which {by} already defines (an ONNX graph assigns each value once)",
                excerpt(output)
            )));
        }
        self.defined.insert(output, format!("node `{}`", ctx.label));
        if op == "Constant" {
            let value = self.constant_node(node, &ctx)?;
            self.constants.insert(output, value);
            return Ok(());
        }

        let operands = node
            .input
            .iter()
            .map(|name| self.operand(chain, name, &ctx))
            .collect::<Result<Vec<_>, _>>()?;
        if op == "Identity" {
            match operands.as_slice() {
                [Operand::Dynamic] => chain.current = output.to_string(),
                [Operand::Constant(name)] => {
                    let value = self.constants[name].clone();
                    self.constants.insert(output, value);
                }
                _ => return Err(ctx.error("expected one input")),
            }
            return Ok(());
        }
        if !operands.iter().any(|o| matches!(o, Operand::Dynamic)) {
            return Err(
                ctx.error("computes on constants only; vigil does not evaluate constant subgraphs")
            );
        }

        match op {
            "MatMul" => self.matmul(chain, &operands, &ctx)?,
            "Gemm" => self.gemm(chain, node, &operands, &ctx)?,
            "Add" | "Sub" | "Div" => self.elementwise(chain, op, &operands, &ctx)?,
            "Relu" => activation(chain, Activation::Relu, &operands, &ctx)?,
            "Tanh" => activation(chain, Activation::Tanh, &operands, &ctx)?,
            "Sigmoid" => activation(chain, Activation::Sigmoid, &operands, &ctx)?,
            "Flatten" => flatten(chain, node, &operands, &ctx)?,
            "Reshape" => self.reshape(chain, node, &operands, &ctx)?,
            "Squeeze" | "Unsqueeze" => self.squeeze(chain, node, op, &operands, &ctx)?,
            _ => unreachable!("checked in `known` above"),
        }
        chain.current = output.to_string();
        Ok(())
    }

    fn operand(&self, chain: &Chain, name: &'m str, ctx: &NodeCtx) -> Result<Operand<'m>, NnError> {
        if name.is_empty() {
            Ok(Operand::Absent)
        } else if name == chain.current {
            Ok(Operand::Dynamic)
        } else if self.constants.contains_key(name) {
            Ok(Operand::Constant(name))
        } else {
            Err(ctx.error(format!(
                "reads `{}`, which is neither the previous value `{}` nor an initializer or \
                 constant (missing initializer, or a graph that is not one chain of layers)",
                excerpt(name),
                excerpt(&chain.current)
            )))
        }
    }
}

/// The graph input's shape: its features, whether it has a batch dimension, and that
/// dimension's size when it is fixed.
struct InputShape {
    features: Vec<usize>,
    batched: bool,
    batch: Option<usize>,
}

/// Per-feature names and the description, from `metadata_props` and `doc_string`.
fn metadata(model: &ModelProto, net: &Network, path: &Path) -> Result<Metadata, NnError> {
    let names = |key: &str, expected: usize| -> Result<Vec<String>, NnError> {
        let Some(entry) = model.metadata_props.iter().find(|p| p.key == key) else {
            return Ok(Vec::new());
        };
        let names: Vec<String> = serde_json::from_str(&entry.value).map_err(|e| {
            format_error(path, format!("metadata `{key}` is not a JSON list of strings: {e}"))
        })?;
        if !names.is_empty() && names.len() != expected {
            return Err(format_error(
                path,
                format!("metadata `{key}` has {} names for {expected} values", names.len()),
            ));
        }
        Ok(names)
    };
    Ok(Metadata {
        input_names: names(INPUT_NAMES_KEY, net.inputs())?,
        output_names: names(OUTPUT_NAMES_KEY, net.outputs())?,
        description: model.doc_string.clone(),
    })
}
