"""vigil.estimate and vigil.verify: the command line's numbers, from files, text and numpy."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import vigil

REPO = Path(__file__).resolve().parents[3]
MODEL = REPO / "examples" / "nav-policy.safetensors"
TOML = REPO / "examples" / "properties" / "closer_left.toml"
VNNLIB = REPO / "examples" / "properties" / "closer_left.vnnlib"
ACAS = REPO / "data" / "acasxu"


def cli(*args):
    """The `vigil` command line's JSON output (VIGIL_BIN, default target/release/vigil)."""
    binary = os.environ.get("VIGIL_BIN", str(REPO / "target" / "release" / "vigil"))
    out = subprocess.run([binary, *map(str, args), "--json"], capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout)


def test_estimate_equals_the_command_line():
    ours = vigil.estimate(MODEL, TOML, samples=5000, seed=4)
    theirs = cli("estimate", "--model", MODEL, "--property", TOML, "--samples", 5000,
                 "--seed", 4)
    for key in ("samples", "violations", "violation", "ci95", "active_properties"):
        assert ours[key] == theirs[key], key
    assert ours["properties"] == theirs["properties"]


def test_estimate_at_a_state_samples_only_the_properties_that_contain_it():
    props = vigil.NavEnv("fixed-obs-nt").properties()
    state = [1.0] * 11 + [0.0, 0.0]  # nothing near: no property is active
    r = vigil.estimate(MODEL, props, state=state)
    assert r["active_properties"] == 0 and r["violations"] == 0
    near = [1.0] * 5 + [0.01] + [1.0] * 5 + [0.5, 0.0]  # an obstacle straight ahead
    r = vigil.estimate(MODEL, props, state=near)
    active = [p["property"] for p in r["properties"] if p["active"]]
    assert "p_forward" in active


def test_a_file_its_text_and_the_network_as_numpy_give_the_same_estimate():
    from_file = vigil.estimate(MODEL, VNNLIB, samples=2000)
    text = VNNLIB.read_text()
    from_text = vigil.estimate(MODEL, text, samples=2000)
    net = vigil.Network.load(MODEL)
    layers = [(w, b) for w, b, _ in net.layers()]
    rebuilt = vigil.Network.from_layers(layers, normalization=net.normalization())
    x = np.random.default_rng(0).random((64, 13), dtype=np.float32)
    assert np.array_equal(rebuilt.forward(x), net.forward(x))
    from_numpy = vigil.estimate(rebuilt, vigil.load_properties(text), samples=2000)
    assert from_file["violations"] == from_text["violations"] == from_numpy["violations"]


def test_numpy_weights_give_an_analytic_violation():
    # y = (x0, 1 - x0) on [0, 1]: output 0 is the arg-max for x0 >= 1/2, half the box.
    w = np.array([[1.0], [-1.0]], dtype=np.float32)
    b = np.array([0.0, 1.0], dtype=np.float32)
    prop = '[[property]]\nname = "half"\ninputs = 1\noutputs = 2\ninput.lo = [0.0]\n' \
           'input.hi = [1.0]\nunsafe.argmax = 0\n'
    r = vigil.estimate([(w, b)], prop, samples=100_000)
    assert abs(r["violation"] - 0.5) < 0.01
    v = vigil.verify([(w, b)], prop, timeout=10, gap=1e-3)
    lo, hi = v["properties"][0]["violation"]["lower"], v["properties"][0]["violation"]["upper"]
    assert lo <= 0.5 <= hi and hi - lo <= 1e-3 and v["verdict"] == "sat"


def test_verify_equals_the_command_line_with_a_box_budget():
    ours = vigil.verify(MODEL, TOML, timeout=60, max_boxes=300)
    theirs = cli("verify", "--model", MODEL, "--property", TOML, "--timeout", 60,
                 "--max-boxes", 300)
    mine = ours["properties"][0]
    assert mine["verdict"] == theirs["verdict"]
    assert mine["violation"] == theirs["violation"]
    assert mine["boxes"] == theirs["boxes"]


def test_an_acas_xu_instance_is_answered_as_vnncomp_expects():
    model = ACAS / "onnx" / "ACASXU_run2a_1_2_batch_2000.onnx"
    prop = ACAS / "vnnlib" / "prop_2.vnnlib"
    if not model.exists() or not prop.exists():
        pytest.skip("ACAS Xu data not in the repository")
    r = vigil.verify(model, prop, timeout=60, gap=1.0)
    assert r["verdict"] == "sat" and r["counterexample"] is not None


def test_bad_inputs_raise_vigil_errors_with_the_command_lines_messages():
    with pytest.raises(vigil.VigilError, match="No such file"):
        vigil.estimate("/nonexistent.safetensors", TOML)
    with pytest.raises(vigil.VigilError, match="unknown property format"):
        vigil.estimate(MODEL, REPO / "README.md")
    with pytest.raises(vigil.VigilError, match=r"<TOML string>:\d+:\d+"):
        vigil.estimate(MODEL, "[[property]]\nname = 1\n")
    with pytest.raises(vigil.VigilError, match="has 2 inputs but the network has 13"):
        vigil.estimate(MODEL, '[[property]]\nname = "p"\ninputs = 2\noutputs = 6\n'
                       'input.lo = [0, 0]\ninput.hi = [1, 1]\nunsafe.argmax = 0\n')
    with pytest.raises(vigil.VigilError, match="samples"):
        vigil.estimate(MODEL, TOML, samples=0)
    with pytest.raises(vigil.VigilError, match="state has 2 values"):
        vigil.estimate(MODEL, TOML, state=[0.0, 1.0])
    with pytest.raises(vigil.VigilError, match="timeout"):
        vigil.verify(MODEL, TOML, timeout=float("nan"))
    with pytest.raises(vigil.VigilError, match="method"):
        vigil.verify(MODEL, TOML, method="magic")
    with pytest.raises(vigil.VigilError, match=r"\(W, b\)"):
        vigil.estimate([np.zeros((2, 2))], TOML)
    with pytest.raises(vigil.VigilError, match="vigil.Property"):
        vigil.estimate(MODEL, [1, 2])


def test_a_property_round_trips_through_both_formats():
    (p,) = vigil.load_properties(TOML)
    (q,) = vigil.load_properties(p.to_toml())
    assert (q.name, q.low, q.high) == (p.name, p.low, p.high)
    r = vigil.load_properties(p.to_vnnlib())
    assert r[0].low == p.low and r[0].high == p.high
    assert p.contains([0.0] * 3 + [0.1] + [0.0] * 3 + [0.9] + [0.0] * 5)
