"""Properties, the sampled estimator and the sound verifier.

``model`` is a path to a ``.safetensors`` / ``.onnx`` file, a :class:`vigil.Network`, or numpy
weights: a list of ``(W, b)`` pairs (``W`` of shape outputs × inputs, PyTorch's layout) with
ReLU between layers (``vigil.Network.from_layers`` takes other activations and an input
normalisation). ``properties`` is a path to a ``.toml`` or ``.vnnlib`` file, the text of
one (a string holding ``[[property]]`` is TOML, one holding ``(assert`` VNN-LIB), a
:class:`vigil.Property` or a list of them. Results are the dicts ``vigil estimate --json`` and
``vigil verify --json`` print (without paths and timings of loading).
"""

from __future__ import annotations

import os
from typing import Any, Sequence

import numpy as np

from vigil import _vigil


def _network(model: Any) -> Any:
    """A path or Network as it is; a list of (W, b) pairs as a Network."""
    if isinstance(model, (_vigil.Network, str, os.PathLike)):
        return model
    if isinstance(model, (list, tuple)):
        for k, layer in enumerate(model):
            if not (isinstance(layer, (list, tuple)) and len(layer) == 2):
                raise _vigil.VigilError(f"model layer {k}: expected a (W, b) pair")
        # from_layers checks each array (real numbers, 2-D W, 1-D b) and copies it once.
        return _vigil.Network.from_layers(list(model))
    raise _vigil.VigilError(
        "model: expected a path to a .safetensors or .onnx file, a vigil.Network or a list of "
        f"(W, b) numpy pairs, got {type(model).__name__}")


def load_properties(source: Any, inputs: int | None = None,
                    outputs: int | None = None) -> list[_vigil.Property]:
    """The properties of ``source`` (a path, TOML or VNN-LIB text, a Property or a list),
    checked against a network of ``inputs`` inputs and ``outputs`` outputs when given."""
    return _vigil.load_properties(source, inputs, outputs)


def estimate(model: Any, properties: Any, samples: int = 10_000, seed: int = 0,
             state: Sequence[float] | None = None) -> dict:
    """The sampled violation of each property (the paper's Algorithm 1): ``samples`` uniform
    samples of each property's input set, a 95% Clopper–Pearson interval per property and
    for their union. With ``state``, only the properties whose input set contains it are
    sampled (the others are reported inactive)."""
    if state is not None:
        state = [float(v) for v in np.asarray(state, dtype=np.float64).ravel()]
    return _vigil.estimate(_network(model), properties, samples, seed, state)


def verify(model: Any, properties: Any, timeout: float = 60.0, gap: float = 0.01,
           confidence: float | None = None, samples: int = 20_000,
           max_boxes: int | None = None, method: str = "linear", split: str = "influence",
           seed: int = 0, instance: bool | None = None) -> dict:
    """Sound bounds on the violation of each property: ``verdict`` (sat / unsat / unknown),
    per property ``violation.lower`` ≤ violation ≤ ``violation.upper``, a counterexample
    when sat. ``timeout`` is the budget per property (per instance for VNN-LIB, whose boxes
    form one instance unless ``instance=False``); ``max_boxes`` makes a run deterministic;
    ``confidence`` adds the hybrid interval (sound where decided, sampled elsewhere)."""
    return _vigil.verify(_network(model), properties, timeout, gap, confidence, samples,
                         max_boxes, method, split, seed, instance)
