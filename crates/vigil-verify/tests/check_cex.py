#!/usr/bin/env python3
"""Checks VNN-COMP `sat` result files with onnxruntime, as the competition does.

usage: check_cex.py ONNX VNNLIB RESULT [ONNX VNNLIB RESULT ...]

For each triple: the assignment's X values must lie in the property's input box (one of its
boxes) within 1e-4, and onnxruntime's float32 outputs for them must satisfy the output
constraints within 1e-4 (and match the Y values written). Exits non-zero on any failure.
"""
import re
import sys

import numpy as np
import onnxruntime as ort

TOL = 1e-4


def tokens(text):
    text = re.sub(r";[^\n]*", "", text)
    return re.findall(r"\(|\)|[^\s()]+", text)


def parse_sexprs(toks):
    out, stack = [], [[]]
    for t in toks:
        if t == "(":
            stack.append([])
        elif t == ")":
            e = stack.pop()
            stack[-1].append(e)
        else:
            stack[-1].append(t)
    return stack[0]


def value(term, env):
    if isinstance(term, str):
        if term in env:
            return env[term]
        return float(term)
    raise ValueError(f"unsupported term {term}")


def holds(expr, env):
    op = expr[0]
    if op == "and":
        return all(holds(e, env) for e in expr[1:])
    if op == "or":
        return any(holds(e, env) for e in expr[1:])
    a, b = value(expr[1], env), value(expr[2], env)
    if op == "<=":
        return a <= b + TOL
    if op == ">=":
        return a + TOL >= b
    raise ValueError(f"unsupported operator {op}")


def check(onnx_path, vnnlib_path, result_path):
    lines = open(result_path).read().strip().splitlines()
    if lines[0].strip() != "sat":
        return f"{result_path}: not a sat result ({lines[0]})"
    assign = {}
    for name, v in re.findall(r"\((\w+)\s+([-+0-9.eE]+)\)", "\n".join(lines[1:])):
        assign[name] = float(v)
    n_x = len([k for k in assign if k.startswith("X_")])
    x = np.array([assign[f"X_{i}"] for i in range(n_x)], dtype=np.float32)
    sess = ort.InferenceSession(onnx_path, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    shape = [d if isinstance(d, int) else 1 for d in inp.shape]
    y = sess.run(None, {inp.name: x.reshape(shape)})[0].reshape(-1).astype(np.float64)
    env = {f"X_{i}": float(x[i]) for i in range(n_x)}
    env.update({f"Y_{j}": float(y[j]) for j in range(len(y))})
    for j in range(len(y)):
        if abs(assign.get(f"Y_{j}", y[j]) - y[j]) > TOL * max(1.0, abs(y[j])):
            return f"{result_path}: Y_{j} written {assign[f'Y_{j}']} but onnxruntime gives {y[j]}"
    asserts = [e[1] for e in parse_sexprs(tokens(open(vnnlib_path).read())) if e and e[0] == "assert"]
    for a in asserts:
        if not holds(a, env):
            return f"{result_path}: assertion {a} fails at x={x.tolist()}, y={y.tolist()}"
    return None


def main(argv):
    if len(argv) < 3 or len(argv) % 3:
        print(__doc__)
        return 2
    failures = []
    for i in range(0, len(argv), 3):
        err = check(*argv[i : i + 3])
        if err:
            failures.append(err)
        else:
            print(f"ok {argv[i + 2]}")
    for f in failures:
        print("FAIL", f)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
