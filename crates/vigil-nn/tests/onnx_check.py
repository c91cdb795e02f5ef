#!/usr/bin/env python3
"""Reference side of vigil-nn's ONNX tests (run by tests/onnx_roundtrip.rs): onnxruntime and
onnx.checker judge the models vigil writes, and hand-built models judge vigil's importer.

  onnx_check.py eval MANIFEST.json
      MANIFEST = {"models": [{"model": path, "input": path, "rows": n, "output": path,
                              "row_shape": [1, 1, 1, 5] | null, "check": bool}]}
      Inputs and outputs are raw little-endian float32, row-major. With "row_shape" each row is
      run on its own, reshaped to it (for models with a fixed batch of 1); otherwise all rows
      run as one batch. "check" runs onnx.checker.check_model(full_check=True) first.

  onnx_check.py zoo DIR
      Writes models built with onnx.helper that use every pattern the importer supports, plus
      some it must refuse, evaluates the supported ones with onnxruntime on seeded random
      inputs, and writes DIR/manifest.json describing them.

Needs numpy, onnx and onnxruntime (pip install onnxruntime onnx numpy).
"""

import json
import os
import sys

try:
    import numpy as np
    import onnx
    import onnxruntime as ort
    from onnx import TensorProto, helper, numpy_helper
except ImportError as e:  # the Rust test turns this exit code into a clear failure
    print(f"missing Python package ({e}); install with: pip install onnxruntime onnx numpy",
          file=sys.stderr)
    sys.exit(3)


def session(path):
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1  # the test machine's cores are shared
    options.inter_op_num_threads = 1
    return ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])


def run(sess, x, row_shape, feature_shape=None):
    """Outputs for the rows of `x`: one run per row reshaped to `row_shape` if given, else one
    batched run on `x` reshaped to [rows, *feature_shape]."""
    name = sess.get_inputs()[0].name
    if row_shape is None:
        batch = x.reshape(x.shape[0], *(feature_shape or [-1]))
        return sess.run(None, {name: batch})[0].reshape(x.shape[0], -1)
    rows = [sess.run(None, {name: row.reshape(row_shape)})[0].reshape(-1) for row in x]
    return np.stack(rows)


def evaluate(manifest_path):
    with open(manifest_path) as f:
        manifest = json.load(f)
    for entry in manifest["models"]:
        if entry.get("check"):
            onnx.checker.check_model(onnx.load(entry["model"]), full_check=True)
        x = np.fromfile(entry["input"], dtype="<f4").reshape(entry["rows"], -1)
        y = run(session(entry["model"]), x, entry.get("row_shape"))
        y.astype("<f4").tofile(entry["output"])
    print(f"evaluated {len(manifest['models'])} models")


def tensor(name, array, raw=True):
    array = np.asarray(array, dtype=np.float32)
    if raw:
        return numpy_helper.from_array(array, name)
    return helper.make_tensor(name, TensorProto.FLOAT, array.shape, array.reshape(-1).tolist())


def value(name, shape):
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, shape)


def zoo(directory):
    rng = np.random.default_rng(20230529)

    def w(*shape):
        return rng.normal(0.0, 0.5, size=shape).astype(np.float32)

    models = []

    def add(name, nodes, inits, input_shape, output_shape, opset=13, ir=7, inputs_extra=(),
            expect=None):
        graph = helper.make_graph(nodes, name, [value("x", input_shape), *inputs_extra],
                                  [value("y", output_shape)], inits)
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)])
        model.ir_version = ir
        path = os.path.join(directory, f"{name}.onnx")
        onnx.save(model, path)
        entry = {"name": name, "model": path}
        if expect is not None:
            entry["unsupported"] = expect
        else:
            onnx.checker.check_model(model, full_check=True)
            features = int(np.prod(input_shape[1:]))
            rows = 50
            batch_one = input_shape[0] == 1
            x = rng.uniform(-2.0, 2.0, size=(rows, features)).astype(np.float32)
            y = run(session(path), x, input_shape if batch_one else None, input_shape[1:])
            entry.update(input=path + ".x.f32", output=path + ".y.f32", rows=rows,
                         inputs=features, outputs=y.shape[1])
            x.astype("<f4").tofile(entry["input"])
            y.astype("<f4").tofile(entry["output"])
        models.append(entry)

    # MatMul + Add with the bias as the first operand, float_data tensors, Identity at the end.
    add("matmul_add_float_data", [
        helper.make_node("MatMul", ["x", "W1"], ["h1"], name="mm1"),
        helper.make_node("Add", ["b1", "h1"], ["h2"], name="add1"),
        helper.make_node("Relu", ["h2"], ["h3"]),
        helper.make_node("MatMul", ["h3", "W2"], ["h4"], name="mm2"),
        helper.make_node("Add", ["h4", "b2"], ["h5"], name="add2"),
        helper.make_node("Identity", ["h5"], ["y"]),
    ], [tensor("W1", w(6, 16), raw=False), tensor("b1", w(16), raw=False),
        tensor("W2", w(16, 3), raw=False), tensor("b2", w(1, 3), raw=False)],
        ["N", 6], ["N", 3])

    # Gemm with alpha, beta and both transB, Tanh activations.
    add("gemm_alpha_beta", [
        helper.make_node("Gemm", ["x", "B1", "C1"], ["h1"], name="g1", alpha=0.5, beta=2.0),
        helper.make_node("Tanh", ["h1"], ["h2"], name="t1"),
        helper.make_node("Gemm", ["h2", "B2", "C2"], ["h3"], name="g2", transB=1, alpha=1.5),
        helper.make_node("Tanh", ["h3"], ["h4"], name="t2"),
        helper.make_node("Gemm", ["h4", "B3"], ["y"], name="g3", transB=1),
    ], [tensor("B1", w(5, 12)), tensor("C1", w(12)), tensor("B2", w(7, 12)),
        tensor("C2", w(1, 7)), tensor("B3", w(2, 7))],
        ["batch", 5], ["batch", 2])

    # Repeated Sub/Div before the first layer (a normalisation, partly before a Flatten), then
    # Div after a layer and Sub/Add/Div after an activation.
    add("sub_div_chain", [
        helper.make_node("Sub", ["x", "mean_image"], ["a"], name="sub_mean"),
        helper.make_node("Div", ["a", "two"], ["b"], name="div_two"),
        helper.make_node("Flatten", ["b"], ["c"], name="flatten"),
        helper.make_node("Sub", ["c", "shift"], ["d"], name="sub_shift"),
        helper.make_node("Div", ["d", "scale"], ["e"], name="div_scale"),
        helper.make_node("MatMul", ["e", "W1"], ["f"], name="mm1"),
        helper.make_node("Add", ["f", "b1"], ["g"], name="add1"),
        helper.make_node("Div", ["g", "temp"], ["h"], name="div_temp"),
        helper.make_node("Relu", ["h"], ["i"], name="relu1"),
        helper.make_node("Sub", ["i", "c2"], ["j"], name="sub2"),
        helper.make_node("Add", ["j", "c3"], ["k"], name="add3"),
        helper.make_node("Div", ["k", "d2"], ["l"], name="div2"),
        helper.make_node("MatMul", ["l", "W2"], ["m"], name="mm2"),
        helper.make_node("Add", ["m", "b2"], ["y"], name="add2"),
    ], [tensor("mean_image", w(1, 1, 1, 4)), tensor("two", np.float32(2.0)),
        tensor("shift", w(4)), tensor("scale", rng.uniform(0.5, 2.0, size=4)),
        tensor("W1", w(4, 8)), tensor("b1", w(8)), tensor("temp", rng.uniform(0.5, 2.0, size=8)),
        tensor("c2", w(8)), tensor("c3", np.float32(0.25)), tensor("d2", rng.uniform(0.5, 2.0, 8)),
        tensor("W2", w(8, 3)), tensor("b2", w(3))],
        ["N", 1, 1, 4], ["N", 3])

    # Constant nodes for weights and shapes, a flattening Reshape, Identity on a constant.
    w1, b1 = w(6, 4), w(4)
    add("constants_reshape", [
        helper.make_node("Constant", [], ["shape"], name="shape_const",
                         value=numpy_helper.from_array(np.array([-1, 6], dtype=np.int64))),
        helper.make_node("Reshape", ["x", "shape"], ["flat"], name="reshape"),
        helper.make_node("Constant", [], ["W"], name="w_const", value=tensor("Wc", w1)),
        helper.make_node("Identity", ["W"], ["W_alias"], name="w_identity"),
        helper.make_node("Constant", [], ["b"], name="b_const", value_floats=b1.tolist()),
        helper.make_node("MatMul", ["flat", "W_alias"], ["h"], name="mm"),
        helper.make_node("Add", ["h", "b"], ["y"], name="add"),
    ], [], ["N", 2, 3], ["N", 4])

    # ACAS Xu style: IR 3, opset 8, a fixed batch of 1, weights also listed as graph inputs.
    inits = [tensor("avg", w(1, 1, 1, 5)), tensor("W1", w(5, 10)), tensor("B1", w(10)),
             tensor("W2", w(10, 5)), tensor("B2", w(5))]
    add("weights_as_inputs", [
        helper.make_node("Sub", ["x", "avg"], ["s"], name="x_Sub"),
        helper.make_node("Flatten", ["s"], ["f"], name="Operation_1_Flatten", axis=1),
        helper.make_node("MatMul", ["f", "W1"], ["m1"], name="Operation_1_MatMul"),
        helper.make_node("Add", ["m1", "B1"], ["a1"], name="Operation_1_Add"),
        helper.make_node("Relu", ["a1"], ["r1"], name="relu_1"),
        helper.make_node("MatMul", ["r1", "W2"], ["m2"], name="linear_2_MatMul"),
        helper.make_node("Add", ["m2", "B2"], ["y"], name="linear_2_Add"),
    ], inits, [1, 1, 1, 5], [1, 5], opset=8, ir=3,
        inputs_extra=[value(t.name, list(t.dims)) for t in inits])

    # Sigmoid hidden and output layers (VNN-COMP's sigmoid benchmarks look like this).
    add("sigmoid", [
        helper.make_node("MatMul", ["x", "W1"], ["h1"], name="mm1"),
        helper.make_node("Add", ["h1", "b1"], ["h2"], name="add1"),
        helper.make_node("Sigmoid", ["h2"], ["h3"], name="s1"),
        helper.make_node("Gemm", ["h3", "W2", "b2"], ["h4"], name="g2"),
        helper.make_node("Sigmoid", ["h4"], ["y"]),
    ], [tensor("W1", w(4, 9)), tensor("b1", w(9)), tensor("W2", w(9, 3)), tensor("b2", w(3))],
        ["N", 4], ["N", 3])

    # Models the importer must refuse, naming the operator and the node.
    add("conv", [
        helper.make_node("Conv", ["x", "K"], ["y"], name="conv_node", kernel_shape=[3, 3]),
    ], [tensor("K", w(1, 1, 3, 3))], ["N", 1, 8, 8], ["N", 1, 6, 6],
        expect={"op": "Conv", "node": "conv_node"})
    add("softplus", [
        helper.make_node("MatMul", ["x", "W"], ["h"], name="mm"),
        helper.make_node("Softplus", ["h"], ["y"]),  # unnamed: known by its output
    ], [tensor("W", w(3, 2))], ["N", 3], ["N", 2], expect={"op": "Softplus", "node": "y"})

    with open(os.path.join(directory, "manifest.json"), "w") as f:
        json.dump({"models": models}, f, indent=1)
    print(f"wrote {len(models)} models")


def main():
    if len(sys.argv) != 3 or sys.argv[1] not in ("eval", "zoo"):
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    if sys.argv[1] == "eval":
        evaluate(sys.argv[2])
    else:
        zoo(sys.argv[2])


if __name__ == "__main__":
    main()
