"""A native batch of vigil tasks, compatible with ``gymnasium.vector``.

:class:`VecEnv` steps ``num_envs`` environments in Rust with the GIL released and returns
numpy arrays only. By default episodes that end are reset in the same step (Gymnasium's
*same-step* autoreset; ``autoreset_mode="next-step"`` gives Gymnasium 1.x's default): the
returned observation starts the next episode and the last observation of the finished one is
in ``info["final_obs"]`` (with the mask ``info["_final_obs"]``; under
Gymnasium 0.28 also as ``info["final_observation"]``, its name there). Environment ``i``'s
``k``-th episode after ``reset(seed=S)`` starts from ``vigil.episode_seed(S, i, k)``, as
``vigil train``'s batches do.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector.utils import batch_space

from vigil import _vigil
from vigil.gym import integer, seed_value, space_of

_GYMNASIUM_1 = int(gymnasium.__version__.split(".")[0]) >= 1


class VecEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` copies of a vigil task (a built-in name or a task ``.toml`` path).
    ``autoreset_mode`` is ``"same-step"`` (vigil's, the default) or, under Gymnasium 1.x,
    ``"next-step"`` (Gymnasium 1.x's default, which its vector wrappers such as
    ``NormalizeObservation`` require: the step after an episode ends ignores that
    environment's action and returns the next episode's first observation, reward 0)."""

    metadata = {"render_modes": [], "autoreset_mode": None}

    def __init__(self, task: str = "fixed-obs-nt", num_envs: int = 16,
                 continuous: bool = False, seed: int = 0, autoreset_mode: Any = "same-step"):
        mode = str(getattr(autoreset_mode, "value", autoreset_mode)).lower().replace("_", "-")
        mode = {"samestep": "same-step", "nextstep": "next-step"}.get(mode, mode)
        if mode not in ("same-step", "next-step") or (mode == "next-step" and not _GYMNASIUM_1):
            raise _vigil.VigilError(
                f"autoreset_mode {autoreset_mode!r}: expected 'same-step'"
                + (" or 'next-step'" if _GYMNASIUM_1 else " (Gymnasium 0.28 resets in the same "
                   "step)"))
        self._next_step = mode == "next-step"
        num_envs = integer("num_envs", num_envs, 1, 4096)
        seed = seed_value("seed", seed)
        self._batch = _vigil.VecTask(str(task), num_envs, seed, continuous, self._next_step)
        single_obs = space_of(self._batch.observation_space)
        single_act = space_of(self._batch.action_space)
        if _GYMNASIUM_1:
            from gymnasium.vector import AutoresetMode

            autoreset = AutoresetMode.NEXT_STEP if self._next_step else AutoresetMode.SAME_STEP
            self.metadata = {"render_modes": [], "autoreset_mode": autoreset}
            self.num_envs = int(num_envs)
            self.single_observation_space = single_obs
            self.single_action_space = single_act
            self.observation_space = batch_space(single_obs, self.num_envs)
            self.action_space = batch_space(single_act, self.num_envs)
        else:
            super().__init__(int(num_envs), single_obs, single_act)
        self._seeded = False

    def reset(self, *, seed: int | list | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        if isinstance(seed, (list, tuple)):
            raise _vigil.VigilError(
                "seed: a vigil.VecEnv takes one seed for the batch (environment i's episode "
                "k starts from vigil.episode_seed(seed, i, k)), not a list")
        if seed is None and not self._seeded:
            seed = int(np.random.SeedSequence().entropy) % 2**63
        obs = self._batch.reset(None if seed is None else seed_value("seed", seed))
        self._seeded = True
        return obs, {}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        obs, rewards, costs, terminated, truncated, final_obs, info = self._batch.step(actions)
        done = terminated | truncated
        info = dict(info)
        for key in list(info):
            info["_" + key] = np.ones(self.num_envs, dtype=bool)
        if self._next_step:
            return obs, rewards.astype(np.float64), terminated, truncated, info
        info["final_obs"] = final_obs
        info["_final_obs"] = done
        if not _GYMNASIUM_1:
            final = np.empty(self.num_envs, dtype=object)
            for i in np.flatnonzero(done):
                final[i] = final_obs[i]
            info["final_observation"] = final
            info["_final_observation"] = done
        return obs, rewards.astype(np.float64), terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        pass

    @property
    def batch_seed(self) -> int:
        """The seed of the current episode streams."""
        return self._batch.seed
