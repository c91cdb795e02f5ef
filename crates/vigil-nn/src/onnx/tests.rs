//! Importer cases built directly from the proto messages: every supported pattern, and every
//! error class with its message. (Agreement with onnxruntime is tested in
//! tests/onnx_roundtrip.rs.)

use super::export::{export, float_tensor};
use super::proto::tensor_shape_proto::{dimension, Dimension};
use super::proto::*;
use super::*;
use crate::{Activation, Dense, Metadata};

fn path() -> &'static Path {
    Path::new("model.onnx")
}

/// A float tensor stored in `float_data` (the exporter uses `raw_data`).
pub(super) fn float_data(name: &str, dims: &[i64], data: &[f32]) -> TensorProto {
    TensorProto {
        dims: dims.to_vec(),
        data_type: data_type::FLOAT,
        name: name.into(),
        float_data: data.to_vec(),
        ..Default::default()
    }
}

fn raw(name: &str, dims: &[usize], data: &[f32]) -> TensorProto {
    float_tensor(name, dims, data)
}

pub(super) fn node(op: &str, name: &str, inputs: &[&str], output: &str) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: name.into(),
        op_type: op.into(),
        ..Default::default()
    }
}

pub(super) fn with_attr(mut n: NodeProto, attr: AttributeProto) -> NodeProto {
    n.attribute.push(attr);
    n
}

pub(super) fn int_attr(name: &str, i: i64) -> AttributeProto {
    AttributeProto { name: name.into(), r#type: attribute_type::INT, i, ..Default::default() }
}

fn float_attr(name: &str, f: f32) -> AttributeProto {
    AttributeProto { name: name.into(), r#type: 1, f, ..Default::default() }
}

/// A float value; `None` dims are symbolic.
pub(super) fn value(name: &str, dims: &[Option<i64>]) -> ValueInfoProto {
    let dim = dims
        .iter()
        .map(|d| Dimension {
            value: Some(match d {
                Some(v) => dimension::Value::DimValue(*v),
                None => dimension::Value::DimParam("N".into()),
            }),
            denotation: String::new(),
        })
        .collect();
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(proto::type_proto::Tensor {
                elem_type: data_type::FLOAT,
                shape: Some(TensorShapeProto { dim }),
            }),
            denotation: String::new(),
        }),
        doc_string: String::new(),
    }
}

pub(super) fn model(
    nodes: Vec<NodeProto>,
    initializer: Vec<TensorProto>,
    input: ValueInfoProto,
    output: &str,
) -> ModelProto {
    ModelProto {
        ir_version: 7,
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: 13 }],
        graph: Some(GraphProto {
            node: nodes,
            initializer,
            input: vec![input],
            output: vec![value(output, &[None, None])],
            ..Default::default()
        }),
        ..Default::default()
    }
}

pub(super) fn read(m: &ModelProto) -> Result<Network, NnError> {
    from_bytes(&m.encode_to_vec(), path())
}

pub(super) fn format_message(result: Result<Network, NnError>) -> String {
    match result {
        Err(NnError::Format { path: p, message }) => {
            assert_eq!(p, path());
            message
        }
        other => panic!("expected a format error, got {other:?}"),
    }
}

fn close(a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() <= 1e-5 * (1.0 + y.abs()), "{a:?} vs {b:?}");
    }
}

/// 2 -> 3 (relu) -> 1 with `W1 = [[1, 2, 3], [4, 5, 6]]` in ONNX's [in, out] layout.
fn two_layer_nodes() -> (Vec<NodeProto>, Vec<TensorProto>) {
    let nodes = vec![
        node("MatMul", "mm1", &["x", "W1"], "h1"),
        node("Add", "add1", &["b1", "h1"], "h2"), // constant first: allowed for Add
        node("Relu", "", &["h2"], "h3"),
        node("MatMul", "mm2", &["h3", "W2"], "h4"),
        node("Add", "add2", &["h4", "b2"], "y"),
    ];
    let inits = vec![
        float_data("W1", &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
        float_data("b1", &[3], &[0.5, -20.0, 0.0]),
        raw("W2", &[3, 1], &[1.0, 10.0, -1.0]),
        raw("b2", &[1, 1], &[0.25]),
    ];
    (nodes, inits)
}

#[test]
fn matmul_add_relu_chain() {
    let (nodes, inits) = two_layer_nodes();
    let net = read(&model(nodes, inits, value("x", &[None, Some(2)]), "y")).unwrap();
    assert_eq!(net.layers().len(), 2);
    let l0 = &net.layers()[0];
    assert_eq!((l0.inputs, l0.outputs, l0.activation), (2, 3, Activation::Relu));
    assert_eq!(l0.weight, vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0]); // transposed to [out, in]
    assert_eq!(l0.bias, vec![0.5, -20.0, 0.0]);
    assert_eq!(net.layers()[1].activation, Activation::Identity);
    assert_eq!(net.layers()[1].bias, vec![0.25]);
    assert!(net.normalization().is_none());
    assert_eq!(net.metadata, Metadata::default());
    // x = (1, 1): h = relu(5.5, -13, 9) = (5.5, 0, 9); y = 5.5 - 9 + 0.25
    assert_eq!(net.forward(&[1.0, 1.0]).unwrap(), vec![-3.25]);
}

#[test]
fn gemm_attributes() {
    let w = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
    for trans_b in [0, 1] {
        let dims = if trans_b == 1 { [3, 2] } else { [2, 3] };
        let gemm = node("Gemm", "g", &["x", "B", "C"], "y");
        let gemm = with_attr(gemm, int_attr("transB", trans_b));
        let gemm = with_attr(gemm, float_attr("alpha", 2.0));
        let gemm = with_attr(gemm, float_attr("beta", 0.5));
        let inits = vec![float_data("B", &dims, &w), float_data("C", &[1, 3], &[2.0, 4.0, 6.0])];
        let net = read(&model(vec![gemm], inits, value("x", &[None, Some(2)]), "y")).unwrap();
        let l = &net.layers()[0];
        let expected: Vec<f32> = if trans_b == 1 {
            w.iter().map(|v| 2.0 * v).collect()
        } else {
            vec![2.0, 8.0, 4.0, 10.0, 6.0, 12.0]
        };
        assert_eq!(l.weight, expected, "transB = {trans_b}");
        assert_eq!(l.bias, vec![1.0, 2.0, 3.0]);
    }
    // Gemm without C, and transA = 1 refused
    let g = node("Gemm", "g", &["x", "B"], "y");
    let net = read(&model(
        vec![g.clone()],
        vec![float_data("B", &[2, 1], &[1.0, 1.0])],
        value("x", &[None, Some(2)]),
        "y",
    ))
    .unwrap();
    assert_eq!(net.layers()[0].bias, vec![0.0]);
    let bad = with_attr(g, int_attr("transA", 1));
    let message = format_message(read(&model(
        vec![bad],
        vec![float_data("B", &[2, 1], &[1.0, 1.0])],
        value("x", &[None, Some(2)]),
        "y",
    )));
    assert!(message.contains("node `g` (Gemm): transA"), "{message}");
}

#[test]
fn double_tensors_are_read_as_f32() {
    let from_data = TensorProto {
        dims: vec![2, 1],
        data_type: data_type::DOUBLE,
        name: "W".into(),
        double_data: vec![0.5, -1.5],
        ..Default::default()
    };
    let from_raw = TensorProto {
        dims: vec![1],
        data_type: data_type::DOUBLE,
        name: "b".into(),
        raw_data: 3.25f64.to_le_bytes().to_vec(),
        ..Default::default()
    };
    let nodes = vec![node("MatMul", "m", &["x", "W"], "h"), node("Add", "a", &["h", "b"], "y")];
    let net =
        read(&model(nodes, vec![from_data, from_raw], value("x", &[None, Some(2)]), "y")).unwrap();
    assert_eq!(net.layers()[0].weight, vec![0.5, -1.5]);
    assert_eq!(net.layers()[0].bias, vec![3.25]);
}

#[test]
fn constants_flatten_identity_and_reshape() {
    let weight = AttributeProto {
        name: "value".into(),
        r#type: 4,
        t: Some(raw("", &[4, 1], &[1.0, 2.0, 3.0, 4.0])),
        ..Default::default()
    };
    let shape = AttributeProto {
        name: "value_ints".into(),
        r#type: 7,
        ints: vec![0, -1],
        ..Default::default()
    };
    let nodes = vec![
        with_attr(node("Constant", "", &[], "shape"), shape),
        node("Reshape", "r", &["x", "shape"], "x2"),
        node("Identity", "i", &["x2"], "x3"),
        with_attr(node("Constant", "w", &[], "W"), weight),
        node("Identity", "wi", &["W"], "W_alias"),
        node("MatMul", "m", &["x3", "W_alias"], "y0"),
        node("Flatten", "f", &["y0"], "y"),
    ];
    let net = read(&model(nodes, vec![], value("x", &[None, Some(2), Some(2)]), "y")).unwrap();
    assert_eq!(net.inputs(), 4);
    assert_eq!(net.forward(&[1.0, 1.0, 1.0, 2.0]).unwrap(), vec![14.0]);

    // A Reshape that is not a flattening is refused.
    let shape = float_attr("unused", 0.0);
    let bad = vec![
        with_attr(
            node("Constant", "", &[], "shape"),
            AttributeProto {
                name: "value_ints".into(),
                r#type: 7,
                ints: vec![-1, 2, 2],
                ..Default::default()
            },
        ),
        with_attr(node("Reshape", "r", &["x", "shape"], "y"), shape),
    ];
    let message = format_message(read(&model(bad, vec![], value("x", &[None, Some(4)]), "y")));
    assert!(message.contains("Reshape to [-1, 2, 2]"), "{message}");
}

#[test]
fn sub_and_div_before_the_first_layer_compose_into_the_normalisation() {
    // ((x - c1) / d1 - c2) / d2 with per-feature and scalar constants; [1,1,2]-shaped like
    // MATLAB's mean images.
    let nodes = vec![
        node("Sub", "s1", &["x", "c1"], "a"),
        node("Div", "d1", &["a", "d1"], "b"),
        node("Flatten", "f", &["b"], "bf"),
        node("Sub", "s2", &["bf", "c2"], "c"),
        node("Div", "d2", &["c", "d2"], "d"),
        node("MatMul", "m", &["d", "W"], "y"),
    ];
    let inits = vec![
        float_data("c1", &[1, 1, 2], &[1.0, -2.0]),
        float_data("d1", &[2], &[2.0, 4.0]),
        float_data("c2", &[], &[0.5]),
        float_data("d2", &[1], &[0.25]),
        float_data("W", &[2, 1], &[1.0, 1.0]),
    ];
    let net = read(&model(nodes, inits, value("x", &[Some(1), Some(1), Some(2)]), "y")).unwrap();
    let norm = net.normalization().expect("normalisation");
    assert_eq!(norm.mean, vec![2.0, 0.0]); // c1 + c2 d1
    assert_eq!(norm.std, vec![0.5, 1.0]); // d1 d2
    let x = [3.0f32, 6.0];
    let expected = ((x[0] - 1.0) / 2.0 - 0.5) / 0.25 + ((x[1] + 2.0) / 4.0 - 0.5) / 0.25;
    close(&net.forward(&x).unwrap(), &[expected]);
}

#[test]
fn sub_and_div_after_a_layer_fold_into_affine_maps() {
    // Div after MatMul+Add folds into that layer; Sub after the Relu composes into the next.
    let nodes = vec![
        node("MatMul", "m1", &["x", "W1"], "h1"),
        node("Add", "a1", &["h1", "b1"], "h2"),
        node("Div", "d", &["h2", "two"], "h3"),
        node("Relu", "r", &["h3"], "h4"),
        node("Sub", "s", &["h4", "c"], "h5"),
        node("Div", "d2", &["h5", "four"], "h6"),
        node("MatMul", "m2", &["h6", "W2"], "h7"),
        node("Add", "a2", &["h7", "b2"], "h8"),
        node("Tanh", "t", &["h8"], "y"),
    ];
    let inits = vec![
        float_data("W1", &[2, 2], &[1.0, -1.0, 2.0, 3.0]),
        float_data("b1", &[2], &[1.0, -1.0]),
        float_data("two", &[], &[2.0]),
        float_data("c", &[2], &[0.5, 1.5]),
        float_data("four", &[1, 2], &[4.0, 4.0]),
        float_data("W2", &[2, 1], &[1.0, -2.0]),
        float_data("b2", &[1], &[0.125]),
    ];
    let net = read(&model(nodes, inits, value("x", &[None, Some(2)]), "y")).unwrap();
    assert_eq!(net.layers().len(), 2);
    assert_eq!(net.layers()[1].activation, Activation::Tanh);
    for x in [[0.3f32, -0.7], [1.0, 2.0], [-3.0, 0.5]] {
        let h = [
            ((x[0] + 2.0 * x[1] + 1.0) / 2.0).max(0.0),
            ((-x[0] + 3.0 * x[1] - 1.0) / 2.0).max(0.0),
        ];
        let y = ((h[0] - 0.5) / 4.0 - 2.0 * (h[1] - 1.5) / 4.0 + 0.125).tanh();
        close(&net.forward(&x).unwrap(), &[y]);
    }
}

#[test]
fn activation_glue() {
    // Relu on the input becomes an identity layer; Relu after Relu adds nothing; two MatMuls in
    // a row stay two layers.
    let nodes = vec![
        node("Relu", "r0", &["x"], "a"),
        node("MatMul", "m1", &["a", "W1"], "b"),
        node("Relu", "r1", &["b"], "c"),
        node("Relu", "r2", &["c"], "d"),
        node("MatMul", "m2", &["d", "W2"], "e"),
        node("MatMul", "m3", &["e", "W3"], "y"),
    ];
    let inits = vec![
        float_data("W1", &[2, 2], &[1.0, 0.0, 0.0, 1.0]),
        float_data("W2", &[2, 1], &[1.0, 1.0]),
        float_data("W3", &[1, 1], &[3.0]),
    ];
    let net = read(&model(nodes, inits, value("x", &[None, Some(2)]), "y")).unwrap();
    let acts: Vec<Activation> = net.layers().iter().map(|l| l.activation).collect();
    use Activation::*;
    assert_eq!(acts, vec![Relu, Relu, Identity, Identity]);
    assert_eq!(net.forward(&[-1.0, 2.0]).unwrap(), vec![6.0]);
}

#[test]
fn unsupported_operators_name_op_and_node() {
    for (name, output, expected_node) in [("soft", "y", "soft"), ("", "y", "y")] {
        let nodes =
            vec![node("MatMul", "m", &["x", "W"], "h"), node("Softplus", name, &["h"], output)];
        let inits = vec![float_data("W", &[2, 1], &[1.0, 1.0])];
        match read(&model(nodes, inits, value("x", &[None, Some(2)]), "y")) {
            Err(NnError::UnsupportedOnnx { op, node, .. }) => {
                assert_eq!((op.as_str(), node.as_str()), ("Softplus", expected_node));
            }
            other => panic!("expected UnsupportedOnnx, got {other:?}"),
        }
    }
    let mut fused = node("FusedGemm", "fg", &["x", "W"], "y");
    fused.domain = "com.microsoft".into();
    let err = read(&model(vec![fused], vec![], value("x", &[None, Some(2)]), "y")).unwrap_err();
    let text = err.to_string();
    assert!(text.contains("`com.microsoft.FusedGemm` in node `fg`"), "{text}");
}

#[test]
fn structural_errors_are_format_errors() {
    let x = || value("x", &[None, Some(2)]);
    let w = || float_data("W", &[2, 1], &[1.0, 1.0]);

    let missing = model(vec![node("MatMul", "m", &["x", "W"], "y")], vec![], x(), "y");
    let message = format_message(read(&missing));
    assert!(message.contains("node `m` (MatMul): reads `W`"), "{message}");

    let wrong = model(
        vec![node("MatMul", "m", &["x", "W"], "y")],
        vec![float_data("W", &[3, 1], &[1.0, 1.0, 1.0])],
        x(),
        "y",
    );
    let message = format_message(read(&wrong));
    assert!(message.contains("weight `W` of shape [3, 1] does not fit"), "{message}");

    let short = model(
        vec![node("MatMul", "m", &["x", "W"], "y")],
        vec![float_data("W", &[2, 1], &[1.0])],
        x(),
        "y",
    );
    let message = format_message(read(&short));
    assert!(message.contains("should hold 2 values but holds 1"), "{message}");

    let int_weight = TensorProto {
        dims: vec![2, 1],
        data_type: 6,
        name: "W".into(),
        int32_data: vec![1, 1],
        ..Default::default()
    };
    let ints = model(vec![node("MatMul", "m", &["x", "W"], "y")], vec![int_weight], x(), "y");
    let message = format_message(read(&ints));
    assert!(message.contains("data type int32"), "{message}");

    let not_end = model(
        vec![node("MatMul", "m", &["x", "W"], "h"), node("Relu", "r", &["h"], "y")],
        vec![w()],
        x(),
        "h",
    );
    let message = format_message(read(&not_end));
    assert!(message.contains("graph output `h` is not the end of the chain"), "{message}");

    let branch = model(
        vec![node("MatMul", "m", &["x", "W"], "h"), node("Relu", "r", &["x"], "y")],
        vec![w()],
        x(),
        "y",
    );
    let message = format_message(read(&branch));
    assert!(message.contains("node `r` (Relu): reads `x`"), "{message}");

    let residual = model(vec![node("Add", "a", &["x", "x"], "y")], vec![], x(), "y");
    assert!(format_message(read(&residual)).contains("itself"));

    let mut external = w();
    external.float_data.clear();
    external.data_location = 1;
    let ext = model(vec![node("MatMul", "m", &["x", "W"], "y")], vec![external], x(), "y");
    assert!(format_message(read(&ext)).contains("external file"));

    let zero = model(
        vec![node("Div", "d", &["x", "z"], "h"), node("MatMul", "m", &["h", "W"], "y")],
        vec![float_data("z", &[], &[0.0]), w()],
        x(),
        "y",
    );
    assert!(format_message(read(&zero)).contains("divides input 0 by 0"));

    let only_norm = model(
        vec![node("Sub", "s", &["x", "z"], "y")],
        vec![float_data("z", &[], &[1.0])],
        x(),
        "y",
    );
    assert!(format_message(read(&only_norm)).contains("no dense layer"));

    let symbolic = model(
        vec![node("MatMul", "m", &["x", "W"], "y")],
        vec![w()],
        value("x", &[None, None]),
        "y",
    );
    assert!(format_message(read(&symbolic)).contains("fixed positive feature sizes"));

    let mut out_shape = model(vec![node("MatMul", "m", &["x", "W"], "y")], vec![w()], x(), "y");
    out_shape.graph.as_mut().unwrap().output = vec![value("y", &[Some(1), Some(3)])];
    assert!(format_message(read(&out_shape)).contains("layers compute 1 values"));

    let mut two_inputs = model(vec![node("MatMul", "m", &["x", "W"], "y")], vec![w()], x(), "y");
    two_inputs.graph.as_mut().unwrap().input.push(value("z", &[None, Some(2)]));
    assert!(format_message(read(&two_inputs)).contains("2 non-constant inputs (x, z)"));

    assert!(format_message(from_bytes(&[], path())).contains("no graph"));
    assert!(format_message(from_bytes(&[0xff; 7], path())).contains("protobuf decoding failed"));
}

#[test]
fn weights_listed_as_inputs_are_constants() {
    let (nodes, inits) = two_layer_nodes();
    let mut m = model(nodes, inits, value("x", &[None, Some(2)]), "y");
    let graph = m.graph.as_mut().unwrap();
    for name in ["W1", "b1", "W2", "b2"] {
        graph.input.insert(0, value(name, &[Some(1)]));
    }
    assert_eq!(read(&m).unwrap().forward(&[1.0, 1.0]).unwrap(), vec![-3.25]);
}

#[test]
fn metadata_round_trips_and_is_validated() {
    let l = Dense::new(2, 1, vec![1.0, 2.0], vec![0.0], Activation::Identity).unwrap();
    let mut net = Network::new(vec![l]).unwrap();
    net.metadata = Metadata {
        input_names: vec!["a".into(), "b \"quoted\"".into()],
        output_names: vec!["y".into()],
        description: "a test network".into(),
    };
    let back = from_bytes(&to_bytes(&net), path()).unwrap();
    assert_eq!(back, net);

    let mut m = export(&net);
    m.metadata_props[0].value = r#"["only one"]"#.into();
    let message = format_message(read(&m));
    assert!(message.contains("metadata `vigil.input_names` has 1 names for 2 values"), "{message}");
    m.metadata_props[0].value = "not json".into();
    assert!(format_message(read(&m)).contains("not a JSON list of strings"));
}
