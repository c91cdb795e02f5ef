"""vigil's learners on any Gymnasium environment.

:func:`train` runs the Rust learners (PPO, LPPO, Dueling Double DQN, each with no penalty, the
cost penalty or the violation penalty) on environments with a ``Box`` observation space and a
``Discrete`` (from 0) or bounded ``Box`` action space. The cost of a step is ``info["cost"]``
(the Safety-Gymnasium / Bullet-Safety-Gym convention; missing counts as 0), another info key, a
callable, or the third value of a six-value ``step`` (Safety-Gymnasium's native API). The run
directory is the one ``vigil train`` writes: ``config.toml``, ``progress.csv``, TensorBoard
events, checkpoints, ``final.safetensors`` / ``final.onnx`` and ``eval.json``; :func:`resume`
continues a killed run.

Reset seeds: episode ``k`` of environment ``i`` is reset with ``vigil.episode_seed(seed, i,
k) % 2**32`` (``reset(seed=...)``); with ``seed_numpy=True`` numpy's global generator is
seeded with it too, for environments that draw from it (Bullet-Safety-Gym does).
"""

from __future__ import annotations

import json
import os
import sys
import tomllib
from pathlib import Path
from typing import Any, Callable

import numpy as np
from gymnasium import spaces

from vigil import _vigil

#: The paper's algorithm names → (vigil's algorithm, penalty kind), from vigil's algorithm
#: registry (``_vigil.algorithms()``): ``PPO``, ``PPO_cost``, …, ``DuelDDQN_violation``.
ALGORITHMS = {
    a["name"]: (a["algorithm"], a["penalty"]) for a in _vigil.algorithms() if a["paper"]
}


class GymAdapter:
    """What the Rust learner calls: ``reset(seed)`` → float32 observation, ``step(action)``
    → ``(obs, reward, cost, terminated, truncated, goals)``; observations checked against the
    observation space (its shape, finite values inside its bounds: anything else is refused,
    naming the environment, the step and the value) and flattened, rewards and costs checked
    finite, continuous actions clipped to the action box and shaped as the space wants them;
    ``goals`` is ``info["goals"]`` when the environment reports it (vigil's tasks do; it is what
    ``Metrics/EpSuccess`` and the evaluation's success count), else 0."""

    def __init__(self, env: Any, cost: str | Callable = "cost", seed_numpy: bool = False,
                 index: int = 0):
        self.env = env
        self.cost = cost
        self.seed_numpy = seed_numpy
        self.index = index
        self._steps = 0
        obs = env.observation_space
        if not isinstance(obs, spaces.Box):
            raise _vigil.VigilError(
                f"observation space {obs}: vigil trains on Box observations only")
        self._obs_space = obs
        self._low = obs.low.astype(np.float32).ravel()
        self._high = obs.high.astype(np.float32).ravel()
        self.observation_space = ("box", self._low.tolist(), self._high.tolist())
        act = env.action_space
        if isinstance(act, spaces.Discrete):
            if int(getattr(act, "start", 0)) != 0:
                raise _vigil.VigilError(
                    f"action space {act}: a Discrete space must start at 0")
            self.action_space = ("discrete", int(act.n))
            self._box = None
        elif isinstance(act, spaces.Box):
            if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))):
                raise _vigil.VigilError(
                    f"action space {act}: a Box action space needs finite bounds")
            self.action_space = ("box", act.low.astype(np.float32).ravel().tolist(),
                                 act.high.astype(np.float32).ravel().tolist())
            self._box = act
        else:
            raise _vigil.VigilError(
                f"action space {act}: vigil trains on Discrete or Box actions only")

    def _where(self) -> str:
        if self._steps == 0:
            return f"environment {self.index}, reset"
        return f"environment {self.index}, step {self._steps} of its episode"

    def _observation(self, obs: Any) -> np.ndarray:
        """The observation as flat float32, or a VigilError when it is not one of the space:
        another shape (never reshaped), not real numbers, NaN or infinite, or outside the
        space's bounds (what Gymnasium's ``Box.contains`` refuses; vigil's learners would train
        on it silently)."""
        space, shape = self._obs_space, self._obs_space.shape
        if obs is None:
            raise _vigil.VigilError(
                f"{self._where()}: the environment returned None as the observation, expected "
                f"an array of shape {shape} for {space}")
        try:
            array = np.asarray(obs)
        except Exception:
            array = None
        if array is None or array.dtype.kind not in "biuf":
            kind = type(obs).__name__ if array is None else f"{type(obs).__name__} of dtype " \
                f"{array.dtype}"
            raise _vigil.VigilError(
                f"{self._where()}: the environment returned an observation of {kind}, expected "
                f"real numbers of shape {shape} for {space}")
        if array.shape != shape:
            raise _vigil.VigilError(
                f"{self._where()}: the environment returned an observation of shape "
                f"{array.shape}, its space {space} has shape {shape} (vigil does not reshape "
                f"observations)")
        flat = np.ascontiguousarray(array, dtype=np.float32).ravel()
        bad = ~np.isfinite(flat)
        outside = (flat < self._low) | (flat > self._high)
        if bad.any() or outside.any():
            i = int(np.flatnonzero(bad | outside)[0])
            index = i if len(shape) == 1 else tuple(int(j) for j in np.unravel_index(i, shape))
            value = array.ravel()[i].item()
            what = "is not a finite number" if bad[i] else "lies outside the space's bounds"
            raise _vigil.VigilError(
                f"{self._where()}: the observation's value {value!r} at index {index} {what} "
                f"[{self._low[i].item()!r}, {self._high[i].item()!r}] of {space}")
        return flat

    def _number(self, value: Any, what: str) -> float:
        """A reward or cost as a finite float, else a VigilError naming the step."""
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise _vigil.VigilError(
                f"{self._where()}: {what} is {_excerpt(value)} ({type(value).__name__}), "
                "expected a finite number") from None
        if not np.isfinite(number):
            raise _vigil.VigilError(
                f"{self._where()}: {what} is {number!r}, expected a finite number")
        return number

    def reset(self, seed: int) -> np.ndarray:
        seed = int(seed) % 2**32
        if self.seed_numpy:
            np.random.seed(seed)
        self._steps = 0
        obs, _info = self.env.reset(seed=seed)
        return self._observation(obs)

    def step(self, action: Any) -> tuple[np.ndarray, float, float, bool, bool, int]:
        if self._box is not None:
            action = np.clip(action, self._box.low.ravel(), self._box.high.ravel())
            action = action.reshape(self._box.shape).astype(self._box.dtype)
        out = self.env.step(action)
        self._steps += 1
        if len(out) == 6:  # Safety-Gymnasium: (obs, reward, cost, terminated, truncated, info)
            obs, reward, cost, terminated, truncated, info = out
            source = "the cost (the third value of the six-value step)"
        else:
            obs, reward, terminated, truncated, info = out
            if callable(self.cost):
                cost = self.cost(obs, action, reward, info)
                name = getattr(self.cost, "__name__", type(self.cost).__name__)
                source = f"the cost from the function {name}"
            else:
                cost = info.get(self.cost, 0.0)
                source = f"the cost info[{self.cost!r}]"
        obs = self._observation(obs)
        reward = self._number(reward, "the reward")
        cost = self._number(cost, source)
        goals = int(info.get("goals", 0)) if isinstance(info, dict) else 0
        return obs, reward, cost, bool(terminated), bool(truncated), goals


def _excerpt(value: Any) -> str:
    """``repr(value)`` with non-printable characters escaped, cut to 64 characters."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in repr(value))
    return text if len(text) <= 64 else text[:64] + "…"


def _env_factory(env: Any, kwargs: dict) -> tuple[Callable[[], Any], str]:
    """A function making one environment, and the label written as the run's ``env``."""
    import gymnasium

    if isinstance(env, str):
        return (lambda: gymnasium.make(env, **kwargs)), env
    if isinstance(env, gymnasium.Env):
        spec = getattr(env, "spec", None)
        label = spec.id if spec is not None else type(env.unwrapped).__name__
        used = []

        def only_one() -> Any:
            if used:
                raise _vigil.VigilError(
                    "an environment instance trains one environment: pass an id or a "
                    "function making environments to train on envs > 1")
            used.append(True)
            return env

        return only_one, label
    if callable(env):
        return (lambda: env(**kwargs)), getattr(env, "__name__", type(env).__name__)
    raise _vigil.VigilError(
        f"env: expected a Gymnasium id, an environment or a function making one, got "
        f"{type(env).__name__}")


def _native_task(env: Any, kwargs: dict, properties: Any, cost: Any) -> tuple[str, bool] | None:
    """The vigil task ``env`` names — a built-in name, a ``vigil/...-v0`` id (the
    ``Continuous`` ones on continuous actions) or a task ``.toml`` file — with whether it is
    the continuous variant, when :func:`train` can run it natively: with the task's own
    properties, cost and parameters (no ``properties``, ``cost`` or ``env_kwargs``)."""
    if not isinstance(env, (str, os.PathLike)) or kwargs or properties is not None or cost != "cost":
        return None
    from vigil.gym import ENV_IDS

    name = os.fspath(env)
    if name in _vigil.builtin_tasks():
        return name, False
    if name in ENV_IDS:
        return ENV_IDS[name], False
    continuous = {k[: -len("-v0")] + "Continuous-v0": t for k, t in ENV_IDS.items()}
    if name in continuous:
        return continuous[name], True
    if name.endswith(".toml") and os.path.isfile(name):
        return name, False
    return None


def _read_config(config: Any) -> dict:
    """A configuration dict from None, a dict, a TOML file path or TOML text."""
    if config is None:
        return {}
    if isinstance(config, dict):
        return json.loads(json.dumps(config))  # a deep copy of plain values
    if isinstance(config, (str, os.PathLike)):
        text = str(config)
        is_text = not os.path.exists(text) and ("\n" in text or "=" in text)
        try:
            if is_text:
                return tomllib.loads(text)
            with open(config, "rb") as f:
                return tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise _vigil.VigilError(f"{'config' if is_text else config}: {e}") from None
        except OSError as e:
            raise _vigil.VigilError(f"{config}: {e.strerror}") from None
    raise _vigil.VigilError(
        f"config: expected a dict, a TOML file path or TOML text, got {type(config).__name__}")


def _printer(progress: Any) -> Callable | None:
    """The progress callback: a line per twentieth of the run on stderr for True."""
    if progress is True:
        last = [-1]

        def show(p: dict) -> bool:
            step = max(p["total_steps"] // 20, 1)
            if p["env_steps"] // step > last[0] or p["env_steps"] >= p["total_steps"]:
                last[0] = p["env_steps"] // step
                print(f"[{100 * p['env_steps'] / max(p['total_steps'], 1):3.0f}%] "
                      f"{p['env_steps']}/{p['total_steps']} steps  {p['fps']:.0f} steps/s  "
                      f"return {p['ep_return']:.2f}  cost {p['ep_cost']:.2f}  "
                      f"violation {p['ep_violation']:.3f}", file=sys.stderr)
            return False

        return show
    if progress in (False, None):
        return None
    if callable(progress):
        return progress
    raise _vigil.VigilError("progress: expected True, False or a callable")


def train(env: Any, algo: str | None = "PPO", config: Any = None, *, steps: int | None = None,
          envs: int | None = None, seed: int | None = None, out: str | os.PathLike | None = None,
          properties: Any = None, cost: str | Callable = "cost", seed_numpy: bool = False,
          env_kwargs: dict | None = None, progress: Any = True) -> dict:
    """Trains ``algo`` (a name of :data:`ALGORITHMS`, or None to take the configuration's)
    on ``env`` — a Gymnasium id, a function making an environment, or one environment (then
    ``envs`` must be 1) — and returns the summary (``dir``, ``env_steps``, ``seconds``,
    ``eval``). ``config`` (a dict, a TOML file or text: the keys of ``vigil train``'s
    configurations) gives everything else; ``steps``, ``envs`` and ``seed`` override it.
    ``properties`` are the task's hard-coded properties (a path, text, Property objects) over
    the flattened observation and the network's outputs (one per discrete action, or the
    action's dimensions); PPO_violation also adds online properties on unsafe steps.
    ``out`` is the run directory (default ``runs/<env>/<algo>-seed<S>``), which must not hold
    a run. ``progress``: True prints a line per twentieth of the run, a callable gets a dict
    per logged row (return True to stop). One of vigil's own tasks — a built-in name, a
    ``vigil/...-v0`` id or a task ``.toml`` file — with its own properties, cost and
    parameters (no ``properties``, ``cost`` or ``env_kwargs``) trains natively: the loop of
    ``vigil train``, with the CLI's bits and speed and no Python per step."""
    cfg = _read_config(config)
    if algo is not None:
        if algo not in ALGORITHMS:
            raise _vigil.VigilError(
                f"algo {algo!r}: expected one of {', '.join(ALGORITHMS)} (or None)")
        cfg["algorithm"], kind = ALGORITHMS[algo]
        cfg.setdefault("penalty", {})["kind"] = kind
    native = _native_task(env, dict(env_kwargs or {}), properties, cost)
    if native is None:
        make, label = _env_factory(env, dict(env_kwargs or {}))
    else:
        label = native[0]
        if native[1]:
            cfg["continuous"] = True
    cfg["env"] = label  # what is trained, whatever task a configuration file names
    for key, value in (("steps", steps), ("envs", envs), ("seed", seed)):
        if value is not None:
            cfg[key] = value
    cfg.setdefault("envs", 16)
    if (isinstance(cfg["envs"], bool) or not isinstance(cfg["envs"], int)
            or not 1 <= cfg["envs"] <= 4096):
        raise _vigil.VigilError(f"envs = {cfg['envs']!r}: expected 1 to 4096 environments")
    if out is None:
        name = cfg["algorithm"] if "algorithm" in cfg else "run"
        out = Path("runs") / str(cfg["env"]).replace("/", "_") / f"{name}-seed{cfg.get('seed', 0)}"
    text = json.dumps(cfg)
    if native is not None:
        return _vigil.train_task(text, os.fspath(out), _printer(progress))
    adapters = [GymAdapter(make(), cost, seed_numpy, i) for i in range(cfg["envs"])]
    return _vigil.train(text, adapters, os.fspath(out), properties, _printer(progress))


def resume(dir: str | os.PathLike, env: Any = None, *, properties: Any = None,
           cost: str | Callable = "cost", seed_numpy: bool = False,
           env_kwargs: dict | None = None, progress: Any = True) -> dict:
    """Continues the run in ``dir`` from its last checkpoint on environments from ``env``
    (as :func:`train` takes it; the run's ``config.toml`` says how many), ending where an
    uninterrupted run would. The run's hard-coded properties are the ones :func:`train`
    stored in its ``properties.toml``: ``properties`` may be omitted (they are reused) and,
    when given, must be the same. A run of one of vigil's own tasks that :func:`train` ran
    natively (or ``vigil train`` ran) has no ``properties.toml``: it continues natively, with
    ``env`` omitted (or naming its task)."""
    if not (Path(dir) / "properties.toml").exists() and (
            env is None or _native_task(env, dict(env_kwargs or {}), properties, cost) is not None):
        return _vigil.resume_task(os.fspath(dir), _printer(progress))
    if env is None:
        raise _vigil.VigilError(
            f"{os.fspath(dir)}: the run trained on environments from Python: pass `env` to resume it")
    make, _ = _env_factory(env, dict(env_kwargs or {}))

    def factory(config: dict) -> list:
        return [GymAdapter(make(), cost, seed_numpy, i) for i in range(config["envs"])]

    return _vigil.resume(os.fspath(dir), factory, properties, _printer(progress))
