"""vigil's navigation tasks as Gymnasium environments.

Seeding follows vigil's evaluations: after ``reset(seed=S)`` the ``k``-th episode (``k = 0``
for that reset, then one more per ``reset()`` without a seed) starts from
``vigil.evaluation_seed(S, k)``, so episode ``k`` is the one ``vigil rollout --seed S`` and
``vigil render --seed S --episode k`` show. Without any seed the first reset draws ``S`` from
the environment's ``np_random`` (fresh entropy, as Gymnasium does).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from vigil import _vigil

#: Gymnasium id → vigil task name.
ENV_IDS = {
    "vigil/FixedObsNT-v0": "fixed-obs-nt",
    "vigil/FixedObsT-v0": "fixed-obs-t",
    "vigil/DynamicObsNT-v0": "dynamic-obs-nt",
    "vigil/DynamicObsT-v0": "dynamic-obs-t",
    "vigil/EvaluationNT-v0": "evaluation-nt",
}


#: The largest seed: vigil's seeds are 64-bit (a larger one would wrap onto another's streams).
MAX_SEED = 2**64 - 1


def integer(name: str, value: Any, low: int, high: int, high_text: str | None = None) -> int:
    """``value`` as an ``int`` when it is a Python or numpy integer in ``[low, high]``;
    anything else (a bool, a float, a string, an integer out of range) is a VigilError, never
    converted."""
    bounds = f"an integer from {low} to {high_text or high}"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise _vigil.VigilError(
            f"{name} = {_vigil_repr(value)}: expected {bounds}, got {type(value).__name__}")
    if not low <= int(value) <= high:
        raise _vigil.VigilError(f"{name} = {int(value)}: expected {bounds}")
    return int(value)


def seed_value(name: str, seed: Any) -> int:
    """A reset seed: a non-negative integer below 2**64 (Gymnasium's convention for
    ``reset(seed=...)``, bounded by vigil's 64-bit seeds); numpy integers are taken too."""
    return integer(name, seed, 0, MAX_SEED, "2**64 - 1")


def _vigil_repr(value: Any) -> str:
    """``repr(value)``, non-printable characters escaped and cut to a short excerpt."""
    text = repr(value)
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    return text if len(text) <= 64 else text[:64] + "…"


def space_of(description: tuple) -> spaces.Space:
    """A Gymnasium space from the core's ``("discrete", n)`` / ``("box", low, high)``."""
    if description[0] == "discrete":
        return spaces.Discrete(int(description[1]))
    low, high = (np.asarray(v, dtype=np.float32) for v in description[1:])
    return spaces.Box(low, high, dtype=np.float32)


class NavEnv(gymnasium.Env):
    """A vigil navigation task: 13 observations (lidar rays, goal distance and heading),
    6 discrete actions or 2 continuous ones (``continuous=True``), ``info["cost"]`` = 1 on a
    collision. ``task`` is a built-in name or the path of a task ``.toml`` file.
    ``render_mode="rgb_array"`` draws the arena, ``render_size`` pixels on its longer side."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str = "fixed-obs-nt", continuous: bool = False,
                 render_mode: str | None = None, render_size: int = 480):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise _vigil.VigilError(
                f"render_mode {render_mode!r}: expected None or 'rgb_array'")
        self._task = _vigil.Task(str(task), continuous)
        self.task = self._task.name
        self.observation_space = space_of(self._task.observation_space)
        self.action_space = space_of(self._task.action_space)
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self._base: int | None = None
        self._episode = 0

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        if seed is not None:
            seed = seed_value("seed", seed)
        super().reset(seed=seed)
        if seed is not None:
            self._base, self._episode = seed, 0
        elif self._base is None:
            self._base, self._episode = int(self.np_random.integers(0, 2**63)), 0
        obs = self._task.reset(_vigil.evaluation_seed(self._base, self._episode))
        self._episode += 1
        return obs, {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        # The core checks the action: an index, or real numbers of the Box's shape exactly.
        obs, reward, _cost, terminated, truncated, info = self._task.step(action)
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return self._task.render(self.render_size)
        return None

    def properties(self) -> list[_vigil.Property]:
        """The task's hard-coded properties (p_forward, p_left, p_right)."""
        return self._task.properties()


def register_envs() -> None:
    """Registers the ``vigil/...-v0`` ids (discrete) and ``vigil/...Continuous-v0`` ids
    (continuous) with Gymnasium; ``import vigil`` calls it."""
    registry = gymnasium.envs.registration.registry
    for env_id, task in ENV_IDS.items():
        name = env_id[: -len("-v0")]
        for suffix, continuous in (("-v0", False), ("Continuous-v0", True)):
            full = name + suffix
            if full in registry:
                continue
            gymnasium.register(
                id=full,
                entry_point="vigil.gym:NavEnv",
                kwargs={"task": task, "continuous": continuous},
                max_episode_steps=None,
            )
