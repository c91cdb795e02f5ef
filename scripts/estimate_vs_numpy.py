#!/usr/bin/env python3
"""One-shot `vigil estimate` against a warm, one-thread numpy Algorithm 1 (BENCHMARKS.md).

    OPENBLAS_NUM_THREADS=1 python3 scripts/estimate_vs_numpy.py [--vigil target/release/vigil]
        [--model examples/nav-policy.safetensors] [--property examples/properties/p_forward.vnnlib]
        [--samples 10000] [--processes 15]

numpy side: the model's safetensors weights (input normalisation included) and the
property's box and arg-max set read by this script; per call, `samples` uniform points of the
box in float32, the forward pass as float32 matrix products, the share whose arg-max is
forbidden — written plainly, and again with every buffer allocated once (numpy's best case).
Three calls warm each up; the figure is the median of `processes` further calls in the same
process (imported, caches warm).

vigil side: `processes` separate `vigil estimate --json` processes, each a cold start; the
figures are the medians of the estimate's own `seconds` (after loading the files) and of the
whole process's wall time. Both estimates must agree within their sampling error.
"""

import argparse
import json
import re
import statistics
import struct
import subprocess
import time

import numpy as np


def load_safetensors(path):
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    meta = json.loads(header.pop("__metadata__", {}).get("vigil", "{}"))
    tensors = {}
    for name, info in header.items():
        if info["dtype"] != "F32":
            raise SystemExit(f"{path}: tensor {name} is {info['dtype']}, expected F32")
        lo, hi = info["data_offsets"]
        tensors[name] = np.frombuffer(data[8 + n + lo : 8 + n + hi], np.float32).reshape(info["shape"])
    layers = []
    for k, spec in enumerate(meta["layers"]):
        layers.append((tensors[f"layers.{k}.weight"].T.copy(), tensors[f"layers.{k}.bias"], spec["activation"]))
    norm = None
    if meta.get("normalized_inputs"):
        norm = (tensors["normalization.mean"], tensors["normalization.std"])
    return layers, norm


def load_vnnlib_argmax(path):
    """The box of X and the arg-max output the Y assertions name (`Y_k >= Y_j` or `Y_j <= Y_k`)."""
    lo, hi, target = {}, {}, set()
    for line in open(path):
        m = re.match(r"\s*\(assert \((>=|<=) X_(\d+) ([-+0-9.eE]+)\)\)", line)
        if m:
            (lo if m.group(1) == ">=" else hi)[int(m.group(2))] = float(m.group(3))
            continue
        m = re.match(r"\s*\(assert \((>=|<=) Y_(\d+) Y_(\d+)\)\)", line)
        if m:
            target.add(int(m.group(2) if m.group(1) == ">=" else m.group(3)))
    if len(target) != 1:
        raise SystemExit(f"{path}: expected one arg-max output, found {sorted(target)}")
    n = len(lo)
    return np.array([lo[i] for i in range(n)], np.float32), np.array([hi[i] for i in range(n)], np.float32), target.pop()


def algorithm_1(layers, norm, lo, hi, target, samples, rng):
    x = lo + (hi - lo) * rng.random((samples, lo.size), dtype=np.float32)
    if norm is not None:
        x = (x - norm[0]) / norm[1]
    for w, b, act in layers:
        x = x @ w + b
        if act == "relu":
            np.maximum(x, 0.0, out=x)
        elif act == "tanh":
            np.tanh(x, out=x)
    return float(np.mean(np.argmax(x, axis=1) == target))


class InPlace:
    """Algorithm 1 with every buffer allocated once (numpy's best case: no temporaries, so no
    fresh pages to fault in on each call)."""

    def __init__(self, layers, norm, lo, hi, target, samples):
        self.layers, self.norm, self.lo, self.target = layers, norm, lo, target
        self.span = hi - lo
        self.x = np.empty((samples, lo.size), np.float32)
        self.h = [np.empty((samples, w.shape[1]), np.float32) for w, _, _ in layers]
        self.pick = np.empty(samples, np.intp)

    def __call__(self, rng):
        x = self.x
        rng.random(out=x, dtype=np.float32)
        np.multiply(x, self.span, out=x)
        np.add(x, self.lo, out=x)
        if self.norm is not None:
            np.subtract(x, self.norm[0], out=x)
            np.divide(x, self.norm[1], out=x)
        for (w, b, act), h in zip(self.layers, self.h):
            np.matmul(x, w, out=h)
            np.add(h, b, out=h)
            if act == "relu":
                np.maximum(h, 0.0, out=h)
            elif act == "tanh":
                np.tanh(h, out=h)
            x = h
        np.argmax(x, axis=1, out=self.pick)
        return float(np.count_nonzero(self.pick == self.target)) / self.pick.size


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vigil", default="target/release/vigil")
    ap.add_argument("--model", default="examples/nav-policy.safetensors")
    ap.add_argument("--property", default="examples/properties/p_forward.vnnlib")
    ap.add_argument("--samples", type=int, default=10_000)
    ap.add_argument("--processes", type=int, default=15)
    args = ap.parse_args()

    layers, norm = load_safetensors(args.model)
    lo, hi, target = load_vnnlib_argmax(args.property)
    rng = np.random.default_rng(0)
    for _ in range(3):
        algorithm_1(layers, norm, lo, hi, target, args.samples, rng)
    numpy_times, numpy_values = [], []
    for _ in range(args.processes):
        t = time.perf_counter()
        numpy_values.append(algorithm_1(layers, norm, lo, hi, target, args.samples, rng))
        numpy_times.append(time.perf_counter() - t)

    inplace = InPlace(layers, norm, lo, hi, target, args.samples)
    for _ in range(3):
        inplace(rng)
    inplace_times = []
    for _ in range(args.processes):
        t = time.perf_counter()
        numpy_values.append(inplace(rng))
        inplace_times.append(time.perf_counter() - t)

    vigil_seconds, vigil_wall, vigil_values = [], [], []
    for seed in range(args.processes):
        cmd = [args.vigil, "estimate", "--model", args.model, "--property", args.property,
               "--samples", str(args.samples), "--seed", str(seed), "--json"]
        t = time.perf_counter()
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        vigil_wall.append(time.perf_counter() - t)
        report = json.loads(out)
        vigil_seconds.append(report["seconds"])
        vigil_values.append(report["violation"])

    # Both are means of Bernoulli samples of the same violation: their means over the calls
    # must agree within five standard errors of the difference.
    p = statistics.mean(numpy_values + vigil_values)
    n_numpy, n_vigil = args.samples * len(numpy_values), args.samples * len(vigil_values)
    se = (p * (1 - p) * (1 / n_numpy + 1 / n_vigil)) ** 0.5
    diff = statistics.mean(numpy_values) - statistics.mean(vigil_values)
    if abs(diff) > 5 * se + 1e-12:
        raise SystemExit(f"the estimates disagree: numpy {statistics.mean(numpy_values):.4f}, "
                         f"vigil {statistics.mean(vigil_values):.4f} (5 se = {5 * se:.4f})")
    med = statistics.median
    print(f"violation: numpy {statistics.mean(numpy_values):.4f}, vigil {statistics.mean(vigil_values):.4f}")
    print(f"numpy Algorithm 1, warm, median of {args.processes} calls: {med(numpy_times) * 1e3:.3f} ms")
    print(f"numpy Algorithm 1, buffers allocated once, warm, median of {args.processes} calls: "
          f"{med(inplace_times) * 1e3:.3f} ms")
    print(f"vigil estimate, median of {args.processes} processes: estimate {med(vigil_seconds) * 1e3:.3f} ms "
          f"({med(vigil_seconds) / med(numpy_times):.2f}x numpy, {med(vigil_seconds) / med(inplace_times):.2f}x "
          f"in place), whole process {med(vigil_wall) * 1e3:.2f} ms ({med(vigil_wall) / med(numpy_times):.2f}x, "
          f"{med(vigil_wall) / med(inplace_times):.2f}x)")


if __name__ == "__main__":
    main()
