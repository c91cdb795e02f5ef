//! ONNX import and export of dense feed-forward networks.
//!
//! **Import** ([`load`], [`from_bytes`]) walks the graph's nodes in order and pattern-matches one
//! chain of dense layers: `MatMul` (value × constant `[in, out]`), `Gemm`, `Add` of a constant
//! bias, `Relu`, `Tanh`, plus the glue exporters put around them (`Flatten`, `Identity`, a no-op
//! `Reshape` to `[batch, features]`, `Constant`). `Sub`/`Div`/`Add` by a constant before the
//! first layer become the network's [`Normalization`]; after a layer has started they fold into
//! its affine map. Graph inputs that have an initializer of the same name are constants (ACAS Xu
//! lists its weights as inputs). Anything else is an [`NnError::UnsupportedOnnx`] naming the
//! operator and the node; a malformed file, a missing initializer, a wrong shape or a non-float
//! tensor is an [`NnError::Format`]. No input bytes make the importer panic.
//!
//! **Export** ([`save`], [`to_bytes`]) writes opset 13, IR version 7: input `input` of shape
//! `[batch, n_in]`, `Sub(mean)` and `Div(std)` for the normalisation, one `Gemm` (transB = 1,
//! weight `[out, in]`) per layer followed by `Relu`/`Tanh`, output `output` of shape
//! `[batch, n_out]`. The metadata (input and output names, description) goes into
//! `metadata_props` and `doc_string`, so that import restores it.

mod proto;

use std::collections::HashMap;
use std::path::Path;

use prost::Message;

use crate::text::excerpt;
use crate::{Activation, Dense, Metadata, Network, NnError, Normalization};
use proto::tensor_shape_proto::{dimension, Dimension};
use proto::{
    attribute_type, data_type, AttributeProto, GraphProto, ModelProto, NodeProto,
    OperatorSetIdProto, StringStringEntryProto, TensorProto, TensorShapeProto, TypeProto,
    ValueInfoProto,
};

/// `metadata_props` key of the JSON array of per-input names.
const INPUT_NAMES_KEY: &str = "vigil.input_names";
/// `metadata_props` key of the JSON array of per-output names.
const OUTPUT_NAMES_KEY: &str = "vigil.output_names";
/// Largest input width accepted: vigil's networks are small dense policies, and a corrupt shape
/// must not make the importer allocate gigabytes.
const MAX_FEATURES: usize = 1 << 20;
/// Largest width of an identity layer synthesised for an activation that follows no affine map
/// (the layer is width × width).
const MAX_IDENTITY_WIDTH: usize = 4096;
/// Most parameters (weights and biases) an imported network may have, whatever the file.
pub const MAX_PARAMETERS: usize = 1 << 26;
/// Parameters an import may build beyond one per byte of the file. A file's own weights take at
/// least 4 bytes each, so a network built from a file of `n` bytes has at most `n / 4`
/// parameters read from it; the rest of the budget, `(1 << 20) + n` parameters in all, is for
/// the layers the importer synthesises (an identity layer for an activation that follows no
/// affine map, e.g. `Tanh` after `Tanh`) and for weights used by several nodes. A 4 KB file
/// cannot make the importer build gigabytes of layers.
pub const PARAMETERS_BEYOND_FILE: usize = 1 << 20;

/// Reads an ONNX model file.
pub fn load(path: &Path) -> Result<Network, NnError> {
    let bytes =
        std::fs::read(path).map_err(|source| NnError::Io { path: path.to_path_buf(), source })?;
    from_bytes(&bytes, path)
}

/// Reads an ONNX model from memory; `path` only names the model in error messages.
pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Network, NnError> {
    let model = ModelProto::decode(bytes).map_err(|e| {
        format_error(path, format!("not an ONNX model: protobuf decoding failed ({e})"))
    })?;
    import(&model, path, bytes.len())
}

/// Writes `net` as an ONNX model, atomically: a temporary file in the same directory, then a
/// rename, so that a killed job never leaves a torn model behind.
pub fn save(net: &Network, path: &Path) -> Result<(), NnError> {
    crate::model::write_atomic(path, &to_bytes(net))
}

/// Encodes `net` as an ONNX model (see the module documentation for the graph it builds).
pub fn to_bytes(net: &Network) -> Vec<u8> {
    export(net).encode_to_vec()
}

fn format_error(path: &Path, message: impl Into<String>) -> NnError {
    NnError::Format { path: path.to_path_buf(), message: message.into() }
}

// ---------------------------------------------------------------------------------------------
// Export
// ---------------------------------------------------------------------------------------------

fn export(net: &Network) -> ModelProto {
    let mut initializer = Vec::new();
    let mut nodes = Vec::new();
    let mut current = "input".to_string();

    if let Some(norm) = net.normalization() {
        initializer.push(float_tensor("normalization.mean", &[norm.mean.len()], &norm.mean));
        initializer.push(float_tensor("normalization.std", &[norm.std.len()], &norm.std));
        current = push_node(
            &mut nodes,
            "normalization.sub",
            "Sub",
            [current, "normalization.mean".into()].into(),
            "normalization.centered".into(),
            vec![],
        );
        current = push_node(
            &mut nodes,
            "normalization.div",
            "Div",
            [current, "normalization.std".into()].into(),
            "normalization.scaled".into(),
            vec![],
        );
    }

    let last = net.layers().len() - 1;
    for (i, layer) in net.layers().iter().enumerate() {
        let (weight, bias) = (format!("layer{i}.weight"), format!("layer{i}.bias"));
        initializer.push(float_tensor(&weight, &[layer.outputs, layer.inputs], &layer.weight));
        initializer.push(float_tensor(&bias, &[layer.outputs], &layer.bias));
        let activation = match layer.activation {
            Activation::Relu => Some("Relu"),
            Activation::Tanh => Some("Tanh"),
            Activation::Identity => None,
        };
        let value_name = |suffix: &str, is_output: bool| {
            if is_output {
                "output".to_string()
            } else {
                format!("layer{i}.{suffix}")
            }
        };
        let trans_b = AttributeProto {
            name: "transB".into(),
            r#type: attribute_type::INT,
            i: 1,
            ..Default::default()
        };
        current = push_node(
            &mut nodes,
            &format!("layer{i}.gemm"),
            "Gemm",
            [current, weight, bias].into(),
            value_name("linear", i == last && activation.is_none()),
            vec![trans_b],
        );
        if let Some(op) = activation {
            let suffix = op.to_lowercase();
            current = push_node(
                &mut nodes,
                &format!("layer{i}.{suffix}"),
                op,
                [current].into(),
                value_name(&suffix, i == last),
                vec![],
            );
        }
    }

    let mut metadata_props = Vec::new();
    for (key, names) in [
        (INPUT_NAMES_KEY, &net.metadata.input_names),
        (OUTPUT_NAMES_KEY, &net.metadata.output_names),
    ] {
        if !names.is_empty() {
            let value = serde_json::to_string(names).expect("a list of strings serialises");
            metadata_props.push(StringStringEntryProto { key: key.into(), value });
        }
    }

    ModelProto {
        ir_version: 7,
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: 13 }],
        producer_name: "vigil".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: net.metadata.description.clone(),
        graph: Some(GraphProto {
            node: nodes,
            name: "vigil".into(),
            initializer,
            input: vec![value_info("input", net.inputs())],
            output: vec![value_info("output", net.outputs())],
            ..Default::default()
        }),
        metadata_props,
        ..Default::default()
    }
}

/// Appends a node and returns the name of its output.
fn push_node(
    nodes: &mut Vec<NodeProto>,
    name: &str,
    op: &str,
    input: Vec<String>,
    output: String,
    attribute: Vec<AttributeProto>,
) -> String {
    nodes.push(NodeProto {
        input,
        output: vec![output.clone()],
        name: name.into(),
        op_type: op.into(),
        attribute,
        ..Default::default()
    });
    output
}

fn float_tensor(name: &str, dims: &[usize], values: &[f32]) -> TensorProto {
    TensorProto {
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: data_type::FLOAT,
        name: name.into(),
        raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

/// A float tensor of shape `[batch, features]`.
fn value_info(name: &str, features: usize) -> ValueInfoProto {
    let dim = |value| Dimension { value: Some(value), denotation: String::new() };
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(proto::type_proto::Tensor {
                elem_type: data_type::FLOAT,
                shape: Some(TensorShapeProto {
                    dim: vec![
                        dim(dimension::Value::DimParam("batch".into())),
                        dim(dimension::Value::DimValue(features as i64)),
                    ],
                }),
            }),
            denotation: String::new(),
        }),
        doc_string: String::new(),
    }
}

// ---------------------------------------------------------------------------------------------
// Import
// ---------------------------------------------------------------------------------------------

/// A constant value: an initializer, or the value of a `Constant` node.
#[derive(Clone)]
enum Constant<'m> {
    Tensor(&'m TensorProto),
    Floats { dims: Vec<usize>, data: Vec<f32> },
    Ints(Vec<i64>),
}

/// A decoded float constant.
struct Floats {
    dims: Vec<usize>,
    data: Vec<f32>,
}

/// The affine map of the layer being assembled, before its activation is known.
enum Pending {
    /// No map since the last activation (or since the input).
    None,
    /// Element-wise `scale * x + shift` (from Sub/Div/Add after a layer's activation).
    Diagonal { scale: Vec<f64>, shift: Vec<f64> },
    /// `W x + b`, `W` outputs × inputs row-major.
    Full { inputs: usize, outputs: usize, weight: Vec<f64>, bias: Vec<f64> },
}

/// The single chain of computed values that the graph must be.
struct Chain {
    /// Name of the value the next node must read.
    current: String,
    /// Shape of the current value without its batch dimension.
    features: Vec<usize>,
    /// Whether the graph input's batch dimension is fixed at 1 (then `Reshape` to `[1, -1]` is a
    /// no-op).
    batch_is_one: bool,
    /// Input normalisation `(x - mean) / std` from Sub/Div/Add before the first layer.
    normalization: Option<(Vec<f64>, Vec<f64>)>,
    layers: Vec<Dense>,
    pending: Pending,
    /// Parameters the import may still build (see [`PARAMETERS_BEYOND_FILE`]).
    budget: usize,
    /// The budget the import started with, for messages.
    limit: usize,
}

impl Chain {
    /// Takes `count` parameters from the budget before they are allocated.
    fn charge(&mut self, count: Option<usize>, what: &str, ctx: &NodeCtx) -> Result<(), NnError> {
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

    fn width(&self) -> usize {
        self.features.iter().product()
    }

    fn started(&self) -> bool {
        !self.layers.is_empty() || !matches!(self.pending, Pending::None)
    }
}

/// Which of a node's inputs is the chain's value, which a constant.
enum Operand<'m> {
    Dynamic,
    Constant(&'m str),
    Absent,
}

/// The node being imported, for error messages.
struct NodeCtx<'a> {
    path: &'a Path,
    op: &'a str,
    label: String,
}

impl NodeCtx<'_> {
    fn error(&self, message: impl std::fmt::Display) -> NnError {
        format_error(self.path, format!("node `{}` ({}): {message}", self.label, self.op))
    }

    fn unsupported(&self) -> NnError {
        NnError::UnsupportedOnnx {
            path: self.path.to_path_buf(),
            op: self.op.to_string(),
            node: self.label.clone(),
        }
    }
}

struct Importer<'m> {
    path: &'m Path,
    constants: HashMap<&'m str, Constant<'m>>,
    /// Every value name defined so far, with what defined it: ONNX graphs assign each value
    /// once (static single assignment), and a second assignment would silently shadow the first.
    defined: HashMap<&'m str, String>,
}

fn import(model: &ModelProto, path: &Path, file_bytes: usize) -> Result<Network, NnError> {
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
    let (features, batch_is_one) = imp.input_shape(input)?;
    let mut chain = Chain {
        current: input.name.clone(),
        features,
        batch_is_one,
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
    imp.check_output_shape(output, chain.width(), &end)?;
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

/// Ends the pending affine map with `activation`, appending a dense layer.
fn close_layer(chain: &mut Chain, activation: Activation, ctx: &NodeCtx) -> Result<(), NnError> {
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

fn node_label(node: &NodeProto, index: usize) -> String {
    if !node.name.is_empty() {
        node.name.clone()
    } else if let Some(out) = node.output.first().filter(|o| !o.is_empty()) {
        out.clone()
    } else {
        format!("#{index}")
    }
}

fn dims_string(dims: &[usize]) -> String {
    let parts: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
    format!("[{}]", parts.join(", "))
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

fn type_name(t: i32) -> String {
    let name = match t {
        0 => "undefined",
        1 => "float",
        2 => "uint8",
        3 => "int8",
        4 => "uint16",
        5 => "int16",
        6 => "int32",
        7 => "int64",
        8 => "string",
        9 => "bool",
        10 => "float16",
        11 => "double",
        12 => "uint32",
        13 => "uint64",
        16 => "bfloat16",
        _ => return format!("type {t}"),
    };
    name.to_string()
}

/// Drops leading 1s, which do not change how a tensor broadcasts against features.
fn strip_ones(dims: &[usize]) -> &[usize] {
    let first = dims.iter().position(|&d| d != 1).unwrap_or(dims.len());
    &dims[first..]
}

fn attribute<'n>(node: &'n NodeProto, name: &str) -> Option<&'n AttributeProto> {
    node.attribute.iter().find(|a| a.name == name)
}

fn attr_int(node: &NodeProto, name: &str, default: i64) -> i64 {
    attribute(node, name).map_or(default, |a| a.i)
}

fn attr_float(node: &NodeProto, name: &str, default: f32) -> f32 {
    attribute(node, name).map_or(default, |a| a.f)
}

impl<'m> Importer<'m> {
    fn error(&self, message: impl Into<String>) -> NnError {
        format_error(self.path, message)
    }

    /// Feature dimensions of the graph input, and whether its batch dimension is fixed at 1.
    fn input_shape(&self, input: &ValueInfoProto) -> Result<(Vec<usize>, bool), NnError> {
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
                "graph input `{name}` has shape {}; vigil needs [batch, features...] with fixed \
                 positive feature sizes (at most {MAX_FEATURES} features)",
                shape_string(&shape.dim)
            ))
        };
        if shape.dim.len() < 2 {
            return Err(bad_shape());
        }
        let batch_is_one = matches!(shape.dim[0].value, Some(dimension::Value::DimValue(1)));
        let mut features = Vec::with_capacity(shape.dim.len() - 1);
        let mut width = 1usize;
        for d in &shape.dim[1..] {
            let size = match d.value {
                Some(dimension::Value::DimValue(v)) if v > 0 => {
                    usize::try_from(v).map_err(|_| bad_shape())?
                }
                _ => return Err(bad_shape()),
            };
            width = width.checked_mul(size).filter(|&w| w <= MAX_FEATURES).ok_or_else(bad_shape)?;
            features.push(size);
        }
        Ok((features, batch_is_one))
    }

    /// If the graph output declares fixed feature sizes, they must match the network's.
    fn check_output_shape(
        &self,
        output: &ValueInfoProto,
        width: usize,
        end: &NodeCtx,
    ) -> Result<(), NnError> {
        let Some(shape) = output
            .r#type
            .as_ref()
            .and_then(|t| t.tensor_type.as_ref())
            .and_then(|t| t.shape.as_ref())
        else {
            return Ok(());
        };
        let mut declared = 1u64;
        for d in shape.dim.iter().skip(1) {
            match d.value {
                Some(dimension::Value::DimValue(v)) if v >= 0 => {
                    declared = declared.saturating_mul(v as u64)
                }
                _ => return Ok(()), // symbolic: nothing to check
            }
        }
        if shape.dim.len() >= 2 && declared != width as u64 {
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
                | "Flatten"
                | "Reshape"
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
            "Relu" | "Tanh" => {
                let [Operand::Dynamic] = operands.as_slice() else {
                    return Err(ctx.error("expected one input"));
                };
                let activation = if op == "Relu" { Activation::Relu } else { Activation::Tanh };
                let after_relu =
                    chain.layers.last().map(|l| l.activation) == Some(Activation::Relu);
                // relu(relu(x)) = relu(x): no need for an identity layer.
                if !(activation == Activation::Relu
                    && after_relu
                    && matches!(chain.pending, Pending::None))
                {
                    close_layer(chain, activation, &ctx)?;
                }
            }
            "Flatten" => {
                let [Operand::Dynamic] = operands.as_slice() else {
                    return Err(ctx.error("expected one input"));
                };
                let rank = chain.features.len() as i64 + 1;
                let axis = attr_int(node, "axis", 1);
                let axis = if axis < 0 { axis + rank } else { axis };
                if axis != 1 {
                    return Err(ctx.error(format!(
                        "Flatten with axis {axis} on a value of rank {rank}; vigil supports \
                         flattening to [batch, features] (axis 1)"
                    )));
                }
                chain.features = vec![chain.width()];
            }
            "Reshape" => self.reshape(chain, node, &operands, &ctx)?,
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

    fn constant_node(&self, node: &'m NodeProto, ctx: &NodeCtx) -> Result<Constant<'m>, NnError> {
        for attr in &node.attribute {
            match attr.name.as_str() {
                "value" => {
                    return attr
                        .t
                        .as_ref()
                        .map(Constant::Tensor)
                        .ok_or_else(|| ctx.error("attribute `value` holds no tensor"))
                }
                "value_float" => return Ok(Constant::Floats { dims: vec![], data: vec![attr.f] }),
                "value_floats" => {
                    return Ok(Constant::Floats {
                        dims: vec![attr.floats.len()],
                        data: attr.floats.clone(),
                    })
                }
                "value_int" => return Ok(Constant::Ints(vec![attr.i])),
                "value_ints" => return Ok(Constant::Ints(attr.ints.clone())),
                _ => {}
            }
        }
        Err(ctx.error("expected a `value`, `value_float(s)` or `value_int(s)` attribute"))
    }

    /// Shape of a tensor, with the element count (checked against overflow).
    fn tensor_dims(&self, t: &TensorProto, ctx: &NodeCtx) -> Result<(Vec<usize>, usize), NnError> {
        let bad = || ctx.error(format!("tensor `{}` has invalid dimensions {:?}", t.name, t.dims));
        let mut dims = Vec::with_capacity(t.dims.len());
        let mut count = 1usize;
        for &d in &t.dims {
            let d = usize::try_from(d).map_err(|_| bad())?;
            count = count.checked_mul(d).ok_or_else(bad)?;
            dims.push(d);
        }
        if t.data_location == 1 || !t.external_data.is_empty() {
            return Err(ctx.error(format!(
                "tensor `{}` keeps its data in an external file, which vigil does not read",
                t.name
            )));
        }
        Ok((dims, count))
    }

    fn floats(&self, name: &str, ctx: &NodeCtx) -> Result<Floats, NnError> {
        let t = match &self.constants[name] {
            Constant::Tensor(t) => *t,
            Constant::Floats { dims, data } => {
                return Ok(Floats { dims: dims.clone(), data: data.clone() })
            }
            Constant::Ints(_) => {
                return Err(ctx.error(format!(
                    "constant `{name}` holds integers; vigil reads float and double tensors"
                )))
            }
        };
        let (dims, count) = self.tensor_dims(t, ctx)?;
        let count_error = |found: usize| {
            ctx.error(format!(
                "tensor `{name}` of shape {} should hold {count} values but holds {found}",
                dims_string(&dims)
            ))
        };
        let raw_error = |width: usize| {
            let expected = count.checked_mul(width).map_or("more".to_string(), |b| b.to_string());
            ctx.error(format!(
                "tensor `{}` of shape {} should hold {expected} bytes of raw data ({count} values \
                 of {width} bytes) but holds {} bytes",
                excerpt(name),
                dims_string(&dims),
                t.raw_data.len()
            ))
        };
        let data: Vec<f32> = match t.data_type {
            data_type::FLOAT if !t.raw_data.is_empty() => {
                if count.checked_mul(4) != Some(t.raw_data.len()) {
                    return Err(raw_error(4));
                }
                t.raw_data
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect()
            }
            data_type::FLOAT => {
                if t.float_data.len() != count {
                    return Err(count_error(t.float_data.len()));
                }
                t.float_data.clone()
            }
            data_type::DOUBLE if !t.raw_data.is_empty() => {
                if count.checked_mul(8) != Some(t.raw_data.len()) {
                    return Err(raw_error(8));
                }
                t.raw_data
                    .chunks_exact(8)
                    .map(|b| {
                        f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32
                    })
                    .collect()
            }
            data_type::DOUBLE => {
                if t.double_data.len() != count {
                    return Err(count_error(t.double_data.len()));
                }
                t.double_data.iter().map(|&v| v as f32).collect()
            }
            other => {
                return Err(ctx.error(format!(
                    "tensor `{name}` has data type {}; vigil reads float and double tensors",
                    type_name(other)
                )))
            }
        };
        Ok(Floats { dims, data })
    }

    fn ints(&self, name: &str, ctx: &NodeCtx) -> Result<Vec<i64>, NnError> {
        let t = match &self.constants[name] {
            Constant::Tensor(t) => *t,
            Constant::Ints(v) => return Ok(v.clone()),
            Constant::Floats { .. } => {
                return Err(ctx.error(format!("constant `{name}` should hold int64 values")))
            }
        };
        let (dims, count) = self.tensor_dims(t, ctx)?;
        if t.data_type != data_type::INT64 || dims.len() != 1 {
            return Err(ctx.error(format!(
                "tensor `{name}` should be a 1-D int64 tensor, found {} of shape {}",
                type_name(t.data_type),
                dims_string(&dims)
            )));
        }
        let values: Vec<i64> = if t.raw_data.is_empty() {
            t.int64_data.clone()
        } else {
            t.raw_data
                .chunks_exact(8)
                .map(|b| i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
                .collect()
        };
        if values.len() != count || t.raw_data.len() % 8 != 0 {
            return Err(ctx.error(format!(
                "tensor `{}` should hold {count} int64 values ({} bytes of raw data), found {} \
                 values in {} bytes",
                excerpt(name),
                count.saturating_mul(8),
                values.len(),
                t.raw_data.len()
            )));
        }
        Ok(values)
    }

    /// A constant that is either a scalar or one value per feature of the chain's value.
    fn per_feature(
        &self,
        name: &str,
        features: &[usize],
        ctx: &NodeCtx,
    ) -> Result<Vec<f64>, NnError> {
        let c = self.floats(name, ctx)?;
        let width: usize = features.iter().product();
        let (cs, fs) = (strip_ones(&c.dims), strip_ones(features));
        if cs.is_empty() && c.data.len() == 1 {
            Ok(vec![c.data[0] as f64; width])
        } else if cs == fs && c.data.len() == width {
            Ok(c.data.iter().map(|&v| v as f64).collect())
        } else {
            Err(ctx.error(format!(
                "constant `{name}` of shape {} does not match values of shape [batch, {}] (vigil \
                 needs a scalar or one value per feature)",
                dims_string(&c.dims),
                features.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")
            )))
        }
    }

    fn matmul(
        &self,
        chain: &mut Chain,
        operands: &[Operand],
        ctx: &NodeCtx,
    ) -> Result<(), NnError> {
        let name = match operands {
            [Operand::Dynamic, Operand::Constant(name)] => *name,
            [Operand::Constant(_), Operand::Dynamic] => {
                return Err(ctx.error(
                    "the constant is the left operand; vigil reads `value × weight[in, out]`",
                ))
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
        self.check_layer_input(chain, inputs, name, &w.dims, ctx)?;
        let count = inputs.checked_mul(outputs).and_then(|n| n.checked_add(outputs));
        chain.charge(count, &format!("a {inputs} -> {outputs} layer"), ctx)?;
        // ONNX stores [in, out]; vigil keeps [out, in].
        let mut weight = vec![0.0; inputs * outputs];
        for i in 0..inputs {
            for o in 0..outputs {
                weight[o * inputs + i] = w.data[i * outputs + o] as f64;
            }
        }
        let features = chain.features.len();
        chain.features[features - 1] = outputs;
        start_layer(chain, inputs, outputs, weight, vec![0.0; outputs], ctx)
    }

    /// A layer with `inputs` inputs must read a flat vector of that many features (leading
    /// dimensions of size 1 are fine: MatMul acts on the last one).
    fn check_layer_input(
        &self,
        chain: &Chain,
        inputs: usize,
        name: &str,
        dims: &[usize],
        ctx: &NodeCtx,
    ) -> Result<(), NnError> {
        let last = chain.features.last().copied().unwrap_or(0);
        if last != inputs || chain.width() != inputs || inputs == 0 {
            return Err(ctx.error(format!(
                "weight `{name}` of shape {} does not fit values of shape [batch, {}]",
                dims_string(dims),
                chain.features.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")
            )));
        }
        Ok(())
    }

    fn gemm(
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
        self.check_layer_input(chain, inputs, b_name, &b.dims, ctx)?;
        let count = inputs.checked_mul(outputs).and_then(|n| n.checked_add(outputs));
        chain.charge(count, &format!("a {inputs} -> {outputs} layer"), ctx)?;
        let mut weight = vec![0.0; inputs * outputs];
        for o in 0..outputs {
            for i in 0..inputs {
                let w = if trans_b { b.data[o * inputs + i] } else { b.data[i * outputs + o] };
                weight[o * inputs + i] = alpha * w as f64;
            }
        }
        let bias = match c_name {
            None => vec![0.0; outputs],
            Some(c) => {
                self.per_feature(c, &[outputs], ctx)?.into_iter().map(|v| beta * v).collect()
            }
        };
        chain.features = vec![outputs];
        start_layer(chain, inputs, outputs, weight, bias, ctx)
    }

    fn elementwise(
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
        let c = self.per_feature(name, &chain.features, ctx)?;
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

    fn reshape(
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
        if !flat {
            return Err(ctx.error(format!(
                "Reshape to {shape:?} is not a flattening to [batch, {width}]; vigil supports \
                 only that"
            )));
        }
        chain.features = vec![chain.width()];
        Ok(())
    }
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

#[cfg(test)]
mod tests;

#[cfg(test)]
mod hardening_tests;
