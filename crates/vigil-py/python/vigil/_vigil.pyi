"""Type stubs of the extension module ``vigil._vigil`` (the Rust core)."""

import os
from typing import Any, Callable, Sequence

import numpy as np
import numpy.typing as npt

__version__: str

class VigilError(ValueError):
    """An error vigil reports, with the message the command line prints."""

_Space = tuple[str, int] | tuple[str, npt.NDArray[np.float32], npt.NDArray[np.float32]]
_Path = str | os.PathLike[str]

class Task:
    """One navigation task: ``reset(seed)`` then ``step(action)``."""

    def __init__(self, task: str, continuous: bool = False) -> None: ...
    @property
    def name(self) -> str: ...
    @property
    def observation_space(self) -> _Space: ...
    @property
    def action_space(self) -> _Space: ...
    @property
    def max_steps(self) -> int: ...
    @property
    def terminal(self) -> bool: ...
    @property
    def observation_names(self) -> list[str]: ...
    @property
    def action_names(self) -> list[str]: ...
    def reset(self, seed: int) -> npt.NDArray[np.float32]: ...
    def step(
        self, action: int | Sequence[float]
    ) -> tuple[npt.NDArray[np.float32], float, float, bool, bool, dict[str, Any]]: ...
    def observation(self) -> npt.NDArray[np.float32]: ...
    def properties(self) -> list[Property]: ...
    def render(self, size: int = 480) -> npt.NDArray[np.uint8]: ...

class VecTask:
    """``n`` copies of a task stepped together, numpy in and out, the GIL released."""

    def __init__(
        self, task: str, n: int, seed: int = 0, continuous: bool = False, next_step: bool = False
    ) -> None: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def seed(self) -> int: ...
    @property
    def observation_space(self) -> _Space: ...
    @property
    def action_space(self) -> _Space: ...
    def reset(self, seed: int | None = None) -> npt.NDArray[np.float32]: ...
    def step(
        self, actions: npt.ArrayLike
    ) -> tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        npt.NDArray[np.float32],
        dict[str, npt.NDArray[Any]],
    ]: ...

class Network:
    """A feed-forward network of dense layers."""

    @staticmethod
    def load(path: _Path) -> Network: ...
    @staticmethod
    def from_layers(
        layers: Sequence[tuple[npt.ArrayLike, npt.ArrayLike]],
        activation: str = "relu",
        normalization: tuple[Sequence[float], Sequence[float]] | None = None,
    ) -> Network: ...
    def save(self, path: _Path) -> None: ...
    @property
    def inputs(self) -> int: ...
    @property
    def outputs(self) -> int: ...
    def layers(
        self,
    ) -> list[tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], str]]: ...
    def normalization(self) -> tuple[list[float], list[float]] | None: ...
    def forward(self, x: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]: ...

class Property:
    """A task-level property: an input set and the outputs that violate it there."""

    @property
    def name(self) -> str: ...
    @property
    def inputs(self) -> int: ...
    @property
    def outputs(self) -> int: ...
    @property
    def low(self) -> list[float]: ...
    @property
    def high(self) -> list[float]: ...
    def contains(self, x: Sequence[float]) -> bool: ...
    def to_toml(self) -> str: ...
    def to_vnnlib(self) -> str: ...

def builtin_tasks() -> list[str]: ...
def episode_seed(seed: int, env: int, episode: int) -> int: ...
def evaluation_seed(seed: int, episode: int) -> int: ...
def load_properties(
    source: Any, inputs: int | None = None, outputs: int | None = None
) -> list[Property]: ...
def estimate(
    model: Any,
    properties: Any,
    samples: int = 10_000,
    seed: int = 0,
    state: Sequence[float] | None = None,
) -> dict[str, Any]: ...
def verify(
    model: Any,
    properties: Any,
    timeout: float = 60.0,
    gap: float = 0.01,
    confidence: float | None = None,
    samples: int = 20_000,
    max_boxes: int | None = None,
    method: str = "linear",
    split: str = "influence",
    seed: int = 0,
    instance: bool | None = None,
) -> dict[str, Any]: ...
def train(
    config: str,
    adapters: list[Any],
    out: _Path,
    properties: Any = None,
    progress: Callable[[dict[str, Any]], bool] | None = None,
) -> dict[str, Any]: ...
def resume(
    dir: _Path,
    factory: Callable[[dict[str, Any]], list[Any]],
    properties: Any = None,
    progress: Callable[[dict[str, Any]], bool] | None = None,
) -> dict[str, Any]: ...
def train_task(
    config: str,
    out: _Path,
    progress: Callable[[dict[str, Any]], bool] | None = None,
) -> dict[str, Any]:
    """A run of one of vigil's own tasks (``config``'s ``env``) by the native loop of ``vigil
    train``: the CLI's bits at the CLI's speed."""
    ...

def resume_task(
    dir: _Path,
    progress: Callable[[dict[str, Any]], bool] | None = None,
) -> dict[str, Any]:
    """Continues a run of one of vigil's own tasks natively."""
    ...

def algorithms() -> list[dict[str, Any]]:
    """The algorithm registry: ``name``, ``algorithm``, ``penalty``, ``property_loss``,
    ``shielded``, ``config``, ``paper`` and ``continuous`` of each algorithm."""
    ...

def read_progress(path: str | os.PathLike) -> dict[str, list[float]]:
    """A run's ``progress.csv``: column name → values (NaN where a row has none), read and
    checked by vigil's one reader; a damaged file raises ``VigilError`` naming the line."""
    ...