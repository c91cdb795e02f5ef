//! Hostile ONNX graphs built from the proto messages: work bounded by the file,
//! values assigned once, byte counts in messages, names escaped.

use super::export::{float_tensor, value_info};
use super::proto::*;
use super::tests::node;
use super::*;

fn path() -> &'static Path {
    Path::new("hostile.onnx")
}

fn graph_model(nodes: Vec<NodeProto>, init: Vec<TensorProto>, width: usize, out: &str) -> Vec<u8> {
    ModelProto {
        ir_version: 7,
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: 13 }],
        graph: Some(GraphProto {
            node: nodes,
            initializer: init,
            input: vec![value_info("x", width)],
            output: vec![value_info(out, 1)],
            ..Default::default()
        }),
        ..Default::default()
    }
    .encode_to_vec()
}

fn message(bytes: &[u8]) -> String {
    match from_bytes(bytes, path()) {
        Err(e) => e.to_string(),
        Ok(net) => panic!("expected an error, got a {} network", net.shape_string()),
    }
}

#[test]
fn a_chain_of_activations_on_a_wide_input_is_refused_before_it_is_built() {
    // 201 Tanh nodes on a 4096-wide input: each would need a 4096 × 4096 identity layer
    // (3.4e9 parameters in all) from a file of a few KB.
    let nodes: Vec<NodeProto> = (0..201)
        .map(|i| {
            let input = if i == 0 { "x".to_string() } else { format!("t{}", i - 1) };
            node("Tanh", &format!("tanh{i}"), &[input.as_str()], &format!("t{i}"))
        })
        .collect();
    let bytes = graph_model(nodes, vec![], 4096, "t200");
    assert!(bytes.len() < 8192, "{} bytes", bytes.len());
    let msg = message(&bytes);
    assert!(msg.contains("node `tanh0` (Tanh)"), "{msg}");
    assert!(msg.contains("an element-wise layer of width 4096"), "{msg}");
    assert!(msg.contains("parameters"), "{msg}");

    // The same chain on a narrow input is fine: 3 identity layers of 8 × 8.
    let nodes: Vec<NodeProto> = (0..3)
        .map(|i| {
            let input = if i == 0 { "x".to_string() } else { format!("t{}", i - 1) };
            node("Tanh", &format!("tanh{i}"), &[input.as_str()], &format!("t{i}"))
        })
        .collect();
    let bytes = graph_model(nodes, vec![], 8, "t2");
    // (The declared output width 1 does not match 8: only the layers matter here.)
    let msg = message(&bytes);
    assert!(msg.contains("declared with shape"), "{msg}");
}

#[test]
fn one_weight_used_by_many_layers_is_bounded_by_the_file() {
    // A 512 × 512 weight (1 MB) used by 400 MatMul nodes would build 105M parameters.
    let w = float_tensor("W", &[512, 512], &vec![0.5; 512 * 512]);
    let nodes: Vec<NodeProto> = (0..400)
        .map(|i| {
            let input = if i == 0 { "x".to_string() } else { format!("h{}", i - 1) };
            node("MatMul", &format!("mm{i}"), &[input.as_str(), "W"], &format!("h{i}"))
        })
        .collect();
    let msg = message(&graph_model(nodes, vec![w], 512, "h399"));
    assert!(msg.contains("a 512 -> 512 layer would take the network past"), "{msg}");
}

#[test]
fn a_value_assigned_twice_is_an_error() {
    let w = float_tensor("W", &[2, 2], &[1.0, 0.0, 0.0, 1.0]);
    let nodes =
        vec![node("MatMul", "first", &["x", "W"], "h"), node("Relu", "second", &["h"], "h")];
    let msg = message(&graph_model(nodes, vec![w.clone()], 2, "h"));
    assert!(
        msg.contains("node `second` (Relu): assigns `h`, which node `first` already defines"),
        "{msg}"
    );

    // Overwriting an initializer with a Constant node.
    let constant = NodeProto {
        output: vec!["W".into()],
        name: "c".into(),
        op_type: "Constant".into(),
        attribute: vec![AttributeProto {
            name: "value_floats".into(),
            r#type: 6, // FLOATS
            floats: vec![9.0; 4],
            ..Default::default()
        }],
        ..Default::default()
    };
    let nodes = vec![constant, node("MatMul", "m", &["x", "W"], "y")];
    let msg = message(&graph_model(nodes, vec![w.clone()], 2, "y"));
    assert!(msg.contains("assigns `W`, which an initializer already defines"), "{msg}");

    // Writing over the graph input.
    let nodes = vec![node("MatMul", "m", &["x", "W"], "x")];
    let msg = message(&graph_model(nodes, vec![w.clone()], 2, "x"));
    assert!(msg.contains("assigns `x`, which a graph input already defines"), "{msg}");

    // Two initializers of one name.
    let nodes = vec![node("MatMul", "m", &["x", "W"], "y")];
    let msg = message(&graph_model(nodes, vec![w.clone(), w], 2, "y"));
    assert!(msg.contains("initializer `W` is defined twice"), "{msg}");
}

#[test]
fn raw_data_of_the_wrong_length_is_reported_in_bytes() {
    let mut w = float_tensor("W", &[2, 1], &[1.0, 2.0]);
    w.raw_data.push(0); // 9 bytes for 2 floats
    let nodes = vec![node("MatMul", "m", &["x", "W"], "y")];
    let msg = message(&graph_model(nodes, vec![w], 2, "y"));
    assert!(
        msg.contains("should hold 8 bytes of raw data (2 values of 4 bytes) but holds 9 bytes"),
        "{msg}"
    );
}

#[test]
fn names_in_messages_are_escaped_and_bounded() {
    let evil = format!("a\nb\u{1b}[31m{}", "z".repeat(10_000));
    let nodes = vec![node("Softplus", &evil, &["x"], "y")];
    let msg = message(&graph_model(nodes, vec![], 2, "y"));
    assert!(!msg.contains('\n') && !msg.contains('\u{1b}'), "{msg}");
    assert!(msg.contains("a\\nb\\u{1b}[31m"), "{msg}");
    assert!(msg.len() < 600, "{} bytes: {msg}", msg.len());
}

#[test]
fn non_finite_parameters_are_refused_in_onnx_too() {
    let w = float_tensor("W", &[2, 1], &[1.0, f32::NAN]);
    let nodes = vec![node("MatMul", "m", &["x", "W"], "y")];
    let msg = message(&graph_model(nodes, vec![w], 2, "y"));
    assert!(msg.contains("NaN or infinite"), "{msg}");
}
