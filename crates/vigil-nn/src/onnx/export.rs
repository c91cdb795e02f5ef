//! ONNX export: the graph [`super::save`] writes (see the module documentation of `onnx`).

use super::proto::tensor_shape_proto::{dimension, Dimension};
use super::proto::{
    self, attribute_type, data_type, AttributeProto, GraphProto, ModelProto, NodeProto,
    OperatorSetIdProto, StringStringEntryProto, TensorProto, TensorShapeProto, TypeProto,
    ValueInfoProto,
};
use super::{INPUT_NAMES_KEY, OUTPUT_NAMES_KEY};
use crate::{Activation, Network};

pub(super) fn export(net: &Network) -> ModelProto {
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
            Activation::Sigmoid => Some("Sigmoid"),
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

pub(super) fn float_tensor(name: &str, dims: &[usize], values: &[f32]) -> TensorProto {
    TensorProto {
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: data_type::FLOAT,
        name: name.into(),
        raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

/// A float tensor of shape `[batch, features]`.
pub(super) fn value_info(name: &str, features: usize) -> ValueInfoProto {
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
