//! Graphs of one sample without a batch dimension: a rank-1 input `[4]` and
//! `MatMul(W, x)` with the weight `[out, in]` first, as `.nnet` converters write them, read as
//! the same network as their batched twins; column vectors `[n, 1]`; and what is refused.
//! (Agreement with onnxruntime is tested in tests/onnx_roundtrip.rs.)

use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use super::proto::*;
use super::tests::{float_data, format_message, int_attr, model, node, read, value, with_attr};
use super::*;
use crate::Activation;

const IN: usize = 4;
const HIDDEN: usize = 8;
const OUT: usize = 3;

/// Random weights `W0 [8, 4]`, `B0 [8]`, `W1 [3, 8]`, `B1 [3]` (weights `[out, in]`).
struct Weights {
    w0: Vec<f32>,
    b0: Vec<f32>,
    w1: Vec<f32>,
    b1: Vec<f32>,
}

fn uniform(rng: &mut Xoshiro256PlusPlus) -> f32 {
    (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
}

fn weights(seed: u64) -> Weights {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut v = |n: usize| (0..n).map(|_| uniform(&mut rng)).collect::<Vec<f32>>();
    Weights { w0: v(HIDDEN * IN), b0: v(HIDDEN), w1: v(OUT * HIDDEN), b1: v(OUT) }
}

/// `[rows, cols]` row-major, transposed.
fn transpose(m: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    (0..cols).flat_map(|c| (0..rows).map(move |r| m[r * cols + c])).collect()
}

fn dims(d: &[usize]) -> Vec<i64> {
    d.iter().map(|&v| v as i64).collect()
}

fn int64s(name: &str, values: &[i64]) -> TensorProto {
    TensorProto {
        dims: vec![values.len() as i64],
        data_type: data_type::INT64,
        name: name.into(),
        int64_data: values.to_vec(),
        ..Default::default()
    }
}

/// The `.nnet`-converter graph: `X [4]`, `MatMul(W0, X) + B0`, `Relu`, `MatMul(W1, h) + B1`,
/// output `[3]`.
fn nnet_style(w: &Weights) -> ModelProto {
    let nodes = vec![
        node("MatMul", "mm0", &["W0", "X"], "M0"),
        node("Add", "add0", &["M0", "B0"], "H0"),
        node("Relu", "relu0", &["H0"], "R0"),
        node("MatMul", "mm1", &["W1", "R0"], "M1"),
        node("Add", "add1", &["M1", "B1"], "y_out"),
    ];
    let inits = vec![
        float_data("W0", &dims(&[HIDDEN, IN]), &w.w0),
        float_data("B0", &dims(&[HIDDEN]), &w.b0),
        float_data("W1", &dims(&[OUT, HIDDEN]), &w.w1),
        float_data("B1", &dims(&[OUT]), &w.b1),
    ];
    let mut m = model(nodes, inits, value("X", &[Some(IN as i64)]), "y_out");
    m.graph.as_mut().unwrap().output = vec![value("y_out", &[Some(OUT as i64)])];
    m
}

/// The batched twin: `x [1, 4]`, `MatMul(x, W0ᵀ) + B0`, `Relu`, `Gemm(h, W1, B1, transB = 1)`.
fn batched_twin(w: &Weights) -> ModelProto {
    let nodes = vec![
        node("MatMul", "mm0", &["x", "W0t"], "m0"),
        node("Add", "add0", &["m0", "B0"], "h0"),
        node("Relu", "relu0", &["h0"], "r0"),
        with_attr(node("Gemm", "g1", &["r0", "W1", "B1"], "y"), int_attr("transB", 1)),
    ];
    let inits = vec![
        float_data("W0t", &dims(&[IN, HIDDEN]), &transpose(&w.w0, HIDDEN, IN)),
        float_data("B0", &dims(&[1, HIDDEN]), &w.b0),
        float_data("W1", &dims(&[OUT, HIDDEN]), &w.w1),
        float_data("B1", &dims(&[OUT]), &w.b1),
    ];
    model(nodes, inits, value("x", &[Some(1), Some(IN as i64)]), "y")
}

/// `y = W1 relu(W0 x + B0) + B1` in f64, independently of the importer.
fn reference(w: &Weights, x: &[f32]) -> Vec<f64> {
    let affine = |m: &[f32], b: &[f32], x: &[f64], out: usize| -> Vec<f64> {
        (0..out)
            .map(|o| {
                let row = &m[o * x.len()..(o + 1) * x.len()];
                b[o] as f64 + row.iter().zip(x).map(|(&w, &v)| w as f64 * v).sum::<f64>()
            })
            .collect()
    };
    let x: Vec<f64> = x.iter().map(|&v| v as f64).collect();
    let h: Vec<f64> = affine(&w.w0, &w.b0, &x, HIDDEN).into_iter().map(|v| v.max(0.0)).collect();
    affine(&w.w1, &w.b1, &h, OUT)
}

/// `net` equals the batched twin's network and computes the same outputs on random inputs,
/// which also agree with the f64 reference.
fn assert_same_as_twin(net: &Network, w: &Weights, label: &str) {
    let twin = read(&batched_twin(w)).unwrap();
    assert_eq!(net, &twin, "{label}: network");
    assert_eq!(net.shape_string(), "4 -> 8 -> 3", "{label}");
    let acts: Vec<Activation> = net.layers().iter().map(|l| l.activation).collect();
    assert_eq!(acts, [Activation::Relu, Activation::Identity], "{label}");
    // vigil keeps [out, in]: the nnet-style weight is the layer's weight as written.
    assert_eq!(net.layers()[0].weight, w.w0, "{label}");
    assert_eq!(net.layers()[1].bias, w.b1, "{label}");
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(34);
    for _ in 0..200 {
        let x: Vec<f32> = (0..IN).map(|_| 3.0 * uniform(&mut rng)).collect();
        let ours = net.forward(&x).unwrap();
        assert_eq!(ours, twin.forward(&x).unwrap(), "{label}: x = {x:?}");
        for (a, b) in ours.iter().zip(reference(w, &x)) {
            assert!((*a as f64 - b).abs() <= 1e-5 * (1.0 + b.abs()), "{label}: {a} vs {b}");
        }
    }
}

#[test]
fn rank_one_input_with_the_weight_first_is_the_batched_twin() {
    for seed in [1, 2, 3] {
        let w = weights(seed);
        let net = read(&nnet_style(&w)).unwrap();
        assert!(net.normalization().is_none());
        assert_same_as_twin(&net, &w, &format!("nnet style, seed {seed}"));
    }
}

#[test]
fn rank_one_input_with_bias_first_and_value_first_matmul() {
    // Add(B, M) with the constant first, and `MatMul(x, W [in, out])` on the vector (numpy's
    // 1-D left operand), mixed with the weight-first form.
    let w = weights(4);
    let nodes = vec![
        node("MatMul", "mm0", &["X", "W0t"], "M0"),
        node("Add", "add0", &["B0", "M0"], "H0"),
        node("Relu", "relu0", &["H0"], "R0"),
        node("MatMul", "mm1", &["W1", "R0"], "M1"),
        node("Add", "add1", &["M1", "B1"], "y"),
    ];
    let inits = vec![
        float_data("W0t", &dims(&[IN, HIDDEN]), &transpose(&w.w0, HIDDEN, IN)),
        float_data("B0", &dims(&[HIDDEN]), &w.b0),
        float_data("W1", &dims(&[OUT, HIDDEN]), &w.w1),
        float_data("B1", &dims(&[OUT]), &w.b1),
    ];
    let net = read(&model(nodes, inits, value("X", &[Some(IN as i64)]), "y")).unwrap();
    assert_same_as_twin(&net, &w, "value-first MatMul on a vector");
}

/// The column-vector graph: `X [4]` made `[4, 1]` by `reshape`, `MatMul(W, ·) + B [n, 1]`
/// twice, and `[3, 1]` made `[3]` by `back`.
fn column_graph(
    w: &Weights,
    reshape: NodeProto,
    back: NodeProto,
    extra: Vec<TensorProto>,
) -> ModelProto {
    let nodes = vec![
        reshape,
        node("MatMul", "mm0", &["W0", "Xc"], "M0"),
        node("Add", "add0", &["M0", "B0"], "H0"),
        node("Relu", "relu0", &["H0"], "R0"),
        node("MatMul", "mm1", &["W1", "R0"], "M1"),
        node("Add", "add1", &["M1", "B1"], "Yc"),
        back,
    ];
    let mut inits = vec![
        float_data("W0", &dims(&[HIDDEN, IN]), &w.w0),
        float_data("B0", &dims(&[HIDDEN, 1]), &w.b0),
        float_data("W1", &dims(&[OUT, HIDDEN]), &w.w1),
        float_data("B1", &dims(&[OUT, 1]), &w.b1),
    ];
    inits.extend(extra);
    let mut m = model(nodes, inits, value("X", &[Some(IN as i64)]), "y");
    m.graph.as_mut().unwrap().output = vec![value("y", &[Some(OUT as i64)])];
    m
}

#[test]
fn column_vectors_are_read_too() {
    let w = weights(5);
    let axes = |name: &str, a: i64| int64s(name, &[a]);
    let cases = vec![
        (
            "Reshape [4, 1] / Reshape [-1]",
            node("Reshape", "r", &["X", "col"], "Xc"),
            node("Reshape", "r2", &["Yc", "flat"], "y"),
            vec![int64s("col", &[IN as i64, 1]), int64s("flat", &[-1])],
        ),
        (
            "Unsqueeze axes input / Squeeze axes input",
            node("Unsqueeze", "u", &["X", "ax"], "Xc"),
            node("Squeeze", "s", &["Yc", "ax"], "y"),
            vec![axes("ax", 1)],
        ),
        (
            "Unsqueeze axes attribute / Squeeze without axes",
            with_attr(
                node("Unsqueeze", "u", &["X"], "Xc"),
                AttributeProto {
                    name: "axes".into(),
                    r#type: 7,
                    ints: vec![-1],
                    ..Default::default()
                },
            ),
            node("Squeeze", "s", &["Yc"], "y"),
            vec![],
        ),
        (
            "Flatten (axis 1 gives [4, 1]) / Reshape [0] with -1",
            node("Flatten", "f", &["X"], "Xc"),
            node("Reshape", "r2", &["Yc", "flat"], "y"),
            vec![int64s("flat", &[-1])],
        ),
    ];
    for (label, reshape, back, extra) in cases {
        let net = read(&column_graph(&w, reshape, back, extra))
            .unwrap_or_else(|e| panic!("{label}: {e}"));
        assert_same_as_twin(&net, &w, label);
    }

    // Flatten at axis 0 of the [3, 1] result gives [1, 3]: the output may be declared so.
    let mut m = column_graph(
        &w,
        node("Reshape", "r", &["X", "col"], "Xc"),
        with_attr(node("Flatten", "f", &["Yc"], "y"), int_attr("axis", 0)),
        vec![int64s("col", &[IN as i64, 1])],
    );
    m.graph.as_mut().unwrap().output = vec![value("y", &[Some(1), Some(OUT as i64)])];
    assert_same_as_twin(&read(&m).unwrap(), &w, "Flatten axis 0");
}

#[test]
fn column_input_and_batch_of_one_inputs() {
    let w = weights(6);
    // A graph input [4, 1] whose first layer is `MatMul(W, X)` is a column vector.
    let mut m = column_graph(
        &w,
        node("Identity", "i", &["X"], "Xc"),
        node("Identity", "i2", &["Yc"], "y"),
        vec![],
    );
    let graph = m.graph.as_mut().unwrap();
    graph.input = vec![value("X", &[Some(IN as i64), Some(1)])];
    graph.output = vec![value("y", &[Some(OUT as i64), Some(1)])];
    assert_same_as_twin(&read(&m).unwrap(), &w, "input [4, 1]");

    // A batch of one, [1, 1, 1, 4] as MATLAB writes, reshaped to a column or squeezed to a
    // vector.
    let col = || vec![int64s("col", &[IN as i64, 1])];
    for (label, first, extra) in [
        ("Reshape [4, 1]", node("Reshape", "r", &["X", "col"], "Xc"), col()),
        (
            "Squeeze [0, 1, 2] then Unsqueeze [1]",
            node("Squeeze", "s0", &["X", "ax012"], "Xc"),
            vec![int64s("ax012", &[0, 1, 2])],
        ),
    ] {
        let squeezed = label.starts_with("Squeeze");
        let mut nodes = vec![first];
        if squeezed {
            nodes[0].output = vec!["Xv".into()];
            nodes.push(node("Unsqueeze", "u", &["Xv", "ax1"], "Xc"));
        }
        let mut m = column_graph(&w, nodes.remove(0), node("Flatten", "f", &["Yc"], "y"), extra);
        let graph = m.graph.as_mut().unwrap();
        graph.node.splice(1..1, nodes);
        graph.initializer.push(int64s("ax1", &[1]));
        graph.input = vec![value("X", &[Some(1), Some(1), Some(1), Some(IN as i64)])];
        graph.output = vec![value("y", &[Some(OUT as i64), Some(1)])];
        assert_same_as_twin(&read(&m).unwrap_or_else(|e| panic!("{label}: {e}")), &w, label);
    }
}

#[test]
fn malformed_rank_one_graphs_name_the_node() {
    let w = weights(7);
    let message = |m: &ModelProto| format_message(read(m));

    // W0's inner dimension (5) does not match X [4].
    let mut m = nnet_style(&w);
    let w0 = &mut m.graph.as_mut().unwrap().initializer[0];
    w0.dims = vec![HIDDEN as i64 / 2, IN as i64 + 4];
    let text = message(&m);
    assert!(
        text.contains(
            "node `mm0` (MatMul): weight `W0` of shape [4, 8] (the left operand, \
                       [outputs, inputs]) does not fit values of shape [4]"
        ),
        "{text}"
    );
    assert!(text.contains("a vector [8] or a column [8, 1]"), "{text}");

    // The second layer's weight mismatches the hidden width.
    let mut m = nnet_style(&w);
    m.graph.as_mut().unwrap().initializer[2] = float_data("W1", &dims(&[HIDDEN, OUT]), &w.w1);
    let text = message(&m);
    assert!(text.contains("node `mm1` (MatMul): weight `W1` of shape [8, 3]"), "{text}");
    assert!(text.contains("values of shape [8]"), "{text}");

    // A weight that is not a matrix.
    let mut m = nnet_style(&w);
    m.graph.as_mut().unwrap().initializer[0] = float_data("W0", &dims(&[HIDDEN * IN]), &w.w0);
    let text = message(&m);
    assert!(
        text.contains("node `mm0` (MatMul): weight `W0` (the left operand) has shape [32]"),
        "{text}"
    );

    // A column bias [8, 1] on a vector [8] would broadcast to [8, 8].
    let mut m = nnet_style(&w);
    m.graph.as_mut().unwrap().initializer[1] = float_data("B0", &dims(&[HIDDEN, 1]), &w.b0);
    let text = message(&m);
    assert!(
        text.contains(
            "node `add0` (Add): constant `B0` of shape [8, 1] does not match values of \
                       shape [8]"
        ),
        "{text}"
    );

    // A vector bias [8] on a column [8, 1] likewise.
    let m = column_graph(
        &w,
        node("Reshape", "r", &["X", "col"], "Xc"),
        node("Flatten", "f", &["Yc"], "y"),
        vec![int64s("col", &[IN as i64, 1])],
    );
    let mut m2 = m.clone();
    m2.graph.as_mut().unwrap().initializer[1] = float_data("B0", &dims(&[HIDDEN]), &w.b0);
    let text = message(&m2);
    assert!(text.contains("node `add0` (Add): constant `B0` of shape [8]"), "{text}");
    assert!(text.contains("values of shape [8, 1]"), "{text}");

    // A Reshape to a shape of another size.
    let mut m3 = m.clone();
    m3.graph.as_mut().unwrap().initializer[4] = int64s("col", &[IN as i64, 2]);
    let text = message(&m3);
    assert!(
        text.contains("node `r` (Reshape): Reshape of a value of shape [4] to [4, 2]"),
        "{text}"
    );

    // Weight-first MatMul on a batch: the batch would be contracted.
    let nodes = vec![node("MatMul", "mm", &["W", "x"], "y")];
    let inits = vec![float_data("W", &[2, 4], &[1.0; 8])];
    let text = message(&model(nodes.clone(), inits.clone(), value("x", &[None, Some(4)]), "y"));
    assert!(text.contains("node `mm` (MatMul): weight `W` of shape [2, 4]"), "{text}");
    assert!(text.contains("values of shape [batch, 4]"), "{text}");
    // ... and a [4, 1] input after a normalisation is not re-read as a column.
    let mut pre = vec![node("Sub", "s", &["x", "m"], "x0")];
    pre.push(node("MatMul", "mm", &["W", "x0"], "y"));
    let mut inits2 = inits.clone();
    inits2.push(float_data("m", &[], &[0.5]));
    let text = message(&model(pre, inits2, value("x", &[Some(4), Some(1)]), "y"));
    assert!(text.contains("values of shape [batch, 1]"), "{text}");

    // A symbolic rank-1 input, and a rank-0 one.
    for shape in [vec![None], vec![]] {
        let text = message(&model(nodes.clone(), inits.clone(), value("x", &shape), "y"));
        assert!(text.contains("graph input `x` has shape"), "{text}");
        assert!(text.contains("or one sample [features]"), "{text}");
    }

    // Gemm needs a matrix: a vector [4] is not one.
    let nodes = vec![node("Gemm", "g", &["x", "W"], "y")];
    let text = message(&model(nodes, inits.clone(), value("x", &[Some(4)]), "y"));
    assert!(text.contains("node `g` (Gemm): Gemm needs a matrix [1, inputs]"), "{text}");

    // Squeeze of a batch dimension that is not fixed at 1.
    let nodes =
        vec![node("Squeeze", "sq", &["x", "ax"], "x1"), node("MatMul", "mm", &["W", "x1"], "y")];
    let sq_inits = vec![inits[0].clone(), int64s("ax", &[0])];
    let text = message(&model(nodes.clone(), sq_inits, value("x", &[None, Some(4)]), "y"));
    assert!(text.contains("node `sq` (Squeeze): Squeeze with axes [0]"), "{text}");
    assert!(text.contains("the batch dimension is not fixed at 1"), "{text}");
    let text = message(&model(
        vec![node("Squeeze", "sq", &["x"], "x1"), nodes[1].clone()],
        inits.clone(),
        value("x", &[None, Some(4)]),
        "y",
    ));
    assert!(text.contains("would depend on the batch size"), "{text}");

    // A declared output of the wrong size.
    let mut m = nnet_style(&w);
    m.graph.as_mut().unwrap().output = vec![value("y_out", &[Some(5)])];
    let text = message(&m);
    assert!(text.contains("declared with shape [5] but the layers compute 3 values"), "{text}");
}

#[test]
fn batched_graphs_read_as_before() {
    // A batched Reshape that is not a flattening is still refused as before.
    let nodes =
        vec![node("Reshape", "r", &["x", "shape"], "x1"), node("MatMul", "m", &["x1", "W"], "y")];
    let inits = vec![int64s("shape", &[-1, 2, 2]), float_data("W", &[2, 1], &[1.0, 1.0])];
    let text = format_message(read(&model(nodes, inits, value("x", &[None, Some(4)]), "y")));
    assert!(text.contains("Reshape to [-1, 2, 2] is not a flattening to [batch, 4]"), "{text}");
}
