#!/usr/bin/env python3
"""Stable-Baselines3's PPO against vigil's PPO on ``vigil/FixedObsNT-v0``.

For each seed the script trains PPO three ways (four with b') for the same number of
environment steps with the same hyperparameters (vigil's ``configs/fixed-obs-nt/ppo.toml``
resolved with the defaults of ``crates/vigil-rl/src/config.rs``) and measures

(a) **SB3**: ``stable_baselines3.PPO`` on SB3's ``make_vec_env`` (a ``DummyVecEnv`` of 16
    ``gymnasium.make("vigil/FixedObsNT-v0")``, each in SB3's ``Monitor``) under a
    ``VecNormalize`` that normalises observations only (vigil's ``normalize_obs = true``);
(b) **vigil (Python)**: ``vigil.train("vigil/FixedObsNT-v0", "PPO", config, ...)``, vigil's
    Rust PPO stepping 16 Gymnasium environments through Python;
(b') the same given the task's hard-coded properties (``--trainers`` lists
    ``vigil-python-props``): the learner then also measures the episode violation (Algorithm 1
    at every step inside a property box, for the logs only), as the CLI always does;
(c) **vigil (CLI)**: ``vigil train --config configs/fixed-obs-nt/ppo.toml`` in a child process,
    vigil's Rust PPO on its native batch (it measures the violation too);

each as environment steps per CPU-second (user + system time of the process, or of the child
for the CLI; all threads counted) and per wall-second, and after training the mean goals per
episode ("success") and the mean cost (collisions) per episode over the same ``--eval-episodes``
greedy (arg-max / ``deterministic=True``) episodes on held-out seeds (and the same episodes with
actions sampled from the policy, and the means over the last 20 training episodes, the window
of vigil's ``progress.csv``): episode ``k`` of the
evaluation starts from ``vigil.evaluation_seed(EVAL_SEED, k)`` (``reset(seed=EVAL_SEED)`` then
``reset()``), the evaluation stream that vigil's own ``eval.json`` uses (seed 1 000 003), so its
first 10 episodes are the CLI's ``eval.json`` episodes, and no training episode is among them.
vigil's own ``eval.json`` figures are kept in the JSON as well.

(d) **Raw stepping** from Python with uniformly random actions: one ``gymnasium.make`` env,
    ``vigil.VecEnv(..., 16)``, SB3's ``DummyVecEnv`` of 16, and, given ``--bullet-python`` (an
    interpreter with ``bullet-safety-gym==1.4.0`` and ``pybullet==3.2.7``, which pins
    gymnasium 0.28.1, so it lives in its own venv), one ``SafetyDroneRun-v0`` env. Resets on
    episode ends are included. Each runs for ``--bench-seconds`` of CPU time.

Matched hyperparameters (vigil name → SB3 argument): envs 16 → ``n_envs``; rollout_steps 128 →
``n_steps``; 4 minibatches of 2048 → ``batch_size=512``; epochs 4 → ``n_epochs``; lr 3e-4
annealed linearly to 0 (``anneal_lr = true``) → ``learning_rate=lambda p: 3e-4 * p``;
entropy_coef 0.01 → ``ent_coef``; value_coef 0.5 → ``vf_coef``; gamma 0.99; gae_lambda 0.95;
clip 0.2 → ``clip_range``; value_clip 0 → ``clip_range_vf=None``; max_grad_norm 0.5;
normalize_advantages → ``normalize_advantage=True``; hidden [64, 64] ReLU → ``net_arch=dict(pi=
[64, 64], vf=[64, 64])``, ``activation_fn=nn.ReLU``. Both use Adam with eps 1e-5, orthogonal
init (√2 hidden, 0.01 policy head, 1 value head) and bootstrap truncated episodes. What SB3
cannot match: vigil floors the observation std at 1e-2 and does not clip normalised
observations, SB3's ``VecNormalize`` adds 1e-8 to the variance and clips at ±10 (its default);
vigil runs ``ceil(steps / 2048)`` iterations, SB3 ``learn`` stops at the first iteration that
reaches ``steps`` (the same count); the random streams differ.

PyTorch runs on the CPU with ``torch.set_num_threads(1)``.

Usage (from the repository root, with a venv holding the vigil wheel, stable-baselines3 and
torch)::

    python scripts/sb3_compare.py --steps 200000 --seeds 3 --out /tmp/sb3-compare \\
        --bullet-python /tmp/bsgvenv/bin/python

writes ``OUT/results.json`` (every measurement, the versions and the machine) and
``OUT/<trainer>-seed<S>/`` (the runs), and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

ENV_ID = "vigil/FixedObsNT-v0"
TASK = "fixed-obs-nt"
EVAL_SEED = 1_000_003  # vigil's [eval] seed: held out from every training episode
SAMPLE_SEED = 12345  # the action draws of the sampled evaluation
REPO = Path(__file__).resolve().parent.parent

#: vigil's configs/fixed-obs-nt/ppo.toml with every default of config.rs written out.
VIGIL_PPO = {
    "rollout_steps": 128,
    "epochs": 4,
    "minibatches": 4,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "clip": 0.2,
    "value_clip": 0.0,
    "entropy_coef": 0.01,
    "value_coef": 0.5,
    "lr": 3e-4,
    "anneal_lr": True,
    "max_grad_norm": 0.5,
    "normalize_obs": True,
    "normalize_advantages": True,
}
ENVS = 16
HIDDEN = [64, 64]
ACTIVATION = "relu"


def cpu_seconds() -> float:
    """User + system CPU time of this process, all threads."""
    return time.process_time()


def busy_jiffies() -> tuple[int, float]:
    """Busy clock ticks of the whole machine (every process, /proc/stat), and the time."""
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
        busy = sum(fields) - fields[3] - fields[4]  # minus idle and iowait
    except (OSError, ValueError, IndexError):
        busy = 0
    return busy, time.perf_counter()


def machine_busy_cores(start: tuple[int, float]) -> float:
    """Mean number of busy cores since ``start`` over the whole machine (this run included):
    near 1 means the run had the machine to itself, near 2 that another job shared it."""
    busy, now = busy_jiffies()
    return (busy - start[0]) / os.sysconf("SC_CLK_TCK") / max(now - start[1], 1e-9)


def child_cpu_seconds() -> float:
    """User + system CPU time of the children waited for so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


# ---------------------------------------------------------------------------------------------
# Evaluation: the same greedy episodes for every trainer.


def evaluate(act, episodes: int, normalize=None) -> dict:
    """Runs ``episodes`` episodes of ``ENV_ID`` from ``reset(seed=EVAL_SEED)`` with
    ``act(obs) -> int``; returns mean/std of goals (``info["goals"]`` at the episode's end),
    cost (Σ ``info["cost"]``), return and length, and the per-episode lists."""
    import gymnasium

    env = gymnasium.make(ENV_ID)
    goals, costs, returns, lengths = [], [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED) if k == 0 else env.reset()
        done, cost, ret, n, info = False, 0.0, 0.0, 0, {}
        while not done:
            obs, reward, terminated, truncated, info = env.step(act(obs))
            cost += float(info.get("cost", 0.0))
            ret += float(reward)
            n += 1
            done = terminated or truncated
        goals.append(float(info.get("goals", 0)))
        costs.append(cost)
        returns.append(ret)
        lengths.append(n)
    env.close()

    def ms(v):
        return {"mean": float(np.mean(v)), "std": float(np.std(v))}

    return {"episodes": episodes, "seed": EVAL_SEED, "success": ms(goals), "cost": ms(costs),
            "return": ms(returns), "length": ms(lengths), "per_episode": {
                "goals": goals, "cost": costs}}


def vigil_policy(path: Path, sample: bool = False):
    """The greedy action of a saved vigil policy (its input normalisation included), or with
    ``sample`` an action drawn from the softmax of its logits (seeded: ``SAMPLE_SEED``)."""
    import vigil

    net = vigil.Network.load(str(path))
    rng = np.random.default_rng(SAMPLE_SEED)

    def act(obs):
        logits = net.forward(np.asarray(obs, dtype=np.float32)[None])[0].astype(np.float64)
        if not sample:
            return int(np.argmax(logits))
        p = np.exp(logits - logits.max())
        return int(rng.choice(len(p), p=p / p.sum()))

    return act


def evaluations(act_greedy, act_sampled, episodes: int) -> dict:
    """The greedy evaluation (the headline figure) and the same episodes with sampled
    actions."""
    return {"eval": evaluate(act_greedy, episodes),
            "eval_sampled": evaluate(act_sampled, episodes)}


def last_episodes_sb3(episodes: list, n: int = 20) -> dict:
    """Mean return, goals and cost of SB3's last ``n`` training episodes (vigil's
    ``progress.csv`` averages the same window: its last 20 episodes)."""
    last = episodes[-n:]
    if not last:
        return {"episodes": 0}
    return {"episodes": len(last), "at_step": last[-1]["t"],
            "return": float(np.mean([e["r"] for e in last])),
            "success": float(np.mean([e["goals"] for e in last])),
            "cost": float(np.mean([e["collisions"] for e in last]))}


def read_progress(path: Path) -> dict:
    """The last row of a vigil ``progress.csv`` (the training-time metrics)."""
    import csv

    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    last = rows[-1]
    keys = ("TotalEnvSteps", "Metrics/EpRet", "Metrics/EpCost", "Metrics/EpSuccess",
            "Time/FPS", "Time/Total")
    return {k: (float(last[k]) if last.get(k) not in (None, "") else None) for k in keys}


def last_episodes_vigil(path: Path, python: bool = False) -> dict:
    """The last row of ``progress.csv``: means over the last 20 training episodes. Through
    ``vigil.train`` the learner sees no ``info["goals"]`` (its Gymnasium adapter passes only
    observation, reward, cost and the end flags), so that success is 0 and left out here."""
    row = read_progress(path)
    return {"episodes": 20, "at_step": row["TotalEnvSteps"], "return": row["Metrics/EpRet"],
            "success": None if python else row["Metrics/EpSuccess"],
            "cost": row["Metrics/EpCost"]}


def vigil_eval_json(run: Path) -> dict | None:
    path = run / "eval.json"
    if not path.exists():
        return None
    e = json.loads(path.read_text())
    return {"episodes": e["episodes"], "seed": e["seed"], "success": e["success"],
            "cost": e["cost"], "return": e["return"]}


# ---------------------------------------------------------------------------------------------
# (a) Stable-Baselines3


def sb3_ppo(steps: int, seed: int, out: Path, eval_episodes: int) -> dict:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    import vigil  # noqa: F401  (registers the ids)

    torch.set_num_threads(1)
    # Monitor records each episode's final info["goals"] and info["collisions"] (the number of
    # steps with cost 1, i.e. the episode's cost).
    venv = make_vec_env(ENV_ID, n_envs=ENVS, seed=seed,
                        monitor_kwargs=dict(info_keywords=("goals", "collisions")))
    venv = VecNormalize(venv, norm_obs=True, norm_reward=False, gamma=VIGIL_PPO["gamma"])
    lr = VIGIL_PPO["lr"]
    model = PPO(
        "MlpPolicy", venv,
        learning_rate=lambda progress_remaining: lr * progress_remaining,
        n_steps=VIGIL_PPO["rollout_steps"],
        batch_size=VIGIL_PPO["rollout_steps"] * ENVS // VIGIL_PPO["minibatches"],
        n_epochs=VIGIL_PPO["epochs"],
        gamma=VIGIL_PPO["gamma"],
        gae_lambda=VIGIL_PPO["gae_lambda"],
        clip_range=VIGIL_PPO["clip"],
        clip_range_vf=None,
        normalize_advantage=VIGIL_PPO["normalize_advantages"],
        ent_coef=VIGIL_PPO["entropy_coef"],
        vf_coef=VIGIL_PPO["value_coef"],
        max_grad_norm=VIGIL_PPO["max_grad_norm"],
        policy_kwargs=dict(net_arch=dict(pi=HIDDEN, vf=HIDDEN), activation_fn=torch.nn.ReLU),
        device="cpu", seed=seed, verbose=0,
    )
    episodes: list[dict] = []

    class Episodes(BaseCallback):
        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    e = info["episode"]
                    episodes.append({"t": int(self.num_timesteps), "r": float(e["r"]),
                                     "goals": float(e["goals"]),
                                     "collisions": float(e["collisions"])})
            return True

    c0, w0 = cpu_seconds(), time.perf_counter()
    model.learn(total_timesteps=steps, progress_bar=False, callback=Episodes())
    cpu, wall = cpu_seconds() - c0, time.perf_counter() - w0
    done = int(model.num_timesteps)
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "model.zip")
    venv.save(str(out / "vecnormalize.pkl"))
    venv.training = False

    def policy(deterministic: bool):
        def act(obs):
            action, _ = model.predict(venv.normalize_obs(np.asarray(obs)[None]),
                                      deterministic=deterministic)
            return int(action[0])
        return act

    torch.manual_seed(SAMPLE_SEED)  # the sampled evaluation's draws
    result = {
        "trainer": "sb3", "seed": seed, "env_steps": done, "cpu_s": cpu, "wall_s": wall,
        "steps_per_cpu_s": done / cpu, "steps_per_wall_s": done / wall,
        "train_last_episodes": last_episodes_sb3(episodes),
        **evaluations(policy(True), policy(False), eval_episodes),
    }
    venv.close()
    return result


# ---------------------------------------------------------------------------------------------
# (b) vigil's PPO through Python


def vigil_python(steps: int, seed: int, out: Path, eval_episodes: int,
                 with_properties: bool = False) -> dict:
    """``with_properties``: also give the task's hard-coded properties (p_forward, p_left,
    p_right), so that the learner measures the episode violation Σ vₜ (Algorithm 1, m = 100
    samples at every step inside a property box) as ``vigil train`` always does for a built-in
    task; the PPO update is the same either way (the penalty is none)."""
    import gymnasium

    import vigil

    properties = gymnasium.make(ENV_ID).unwrapped.properties() if with_properties else None
    if out.exists():
        shutil.rmtree(out)
    config = {"network": {"hidden": HIDDEN, "activation": ACTIVATION},
              "ppo": dict(VIGIL_PPO), "eval": {"episodes": eval_episodes, "seed": EVAL_SEED}}
    c0, w0 = cpu_seconds(), time.perf_counter()
    summary = vigil.train(ENV_ID, "PPO", config, steps=steps, envs=ENVS, seed=seed,
                          out=str(out), properties=properties, progress=False)
    cpu, wall = cpu_seconds() - c0, time.perf_counter() - w0
    done = int(summary["env_steps"])
    return {
        "trainer": "vigil-python-props" if with_properties else "vigil-python", "seed": seed,
        "env_steps": done, "cpu_s": cpu, "wall_s": wall, "steps_per_cpu_s": done / cpu,
        "steps_per_wall_s": done / wall,
        "progress_last_row": read_progress(out / "progress.csv"),
        "train_last_episodes": last_episodes_vigil(out / "progress.csv", python=True),
        "vigil_eval_json": vigil_eval_json(out),
        **evaluations(vigil_policy(out / "final.safetensors"),
                      vigil_policy(out / "final.safetensors", sample=True), eval_episodes),
    }


# ---------------------------------------------------------------------------------------------
# (c) vigil's native CLI


def vigil_cli(binary: Path, steps: int, seed: int, out: Path, eval_episodes: int) -> dict:
    if out.exists():
        shutil.rmtree(out)
    cmd = [str(binary), "train", "--config", str(REPO / "configs" / TASK / "ppo.toml"),
           "--steps", str(steps), "--seed", str(seed), "--out", str(out)]
    c0, w0 = child_cpu_seconds(), time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    cpu, wall = child_cpu_seconds() - c0, time.perf_counter() - w0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}")
    progress = read_progress(out / "progress.csv")
    done = int(progress["TotalEnvSteps"])
    return {
        "trainer": "vigil-cli", "seed": seed, "command": cmd, "env_steps": done,
        "cpu_s": cpu, "wall_s": wall, "steps_per_cpu_s": done / cpu,
        "steps_per_wall_s": done / wall, "progress_last_row": progress,
        "train_last_episodes": last_episodes_vigil(out / "progress.csv"),
        "vigil_eval_json": vigil_eval_json(out),
        **evaluations(vigil_policy(out / "final.safetensors"),
                      vigil_policy(out / "final.safetensors", sample=True), eval_episodes),
    }


# ---------------------------------------------------------------------------------------------
# (d) raw stepping speed


def timed_loop(step_chunk, per_call: int, seconds: float) -> dict:
    """Calls ``step_chunk()`` (which makes ``chunk`` calls) until ``seconds`` of CPU time."""
    calls = 0
    c0, w0 = cpu_seconds(), time.perf_counter()
    while cpu_seconds() - c0 < seconds:
        calls += step_chunk()
    cpu, wall = cpu_seconds() - c0, time.perf_counter() - w0
    steps = calls * per_call
    return {"env_steps": steps, "cpu_s": cpu, "wall_s": wall, "steps_per_cpu_s": steps / cpu,
            "steps_per_wall_s": steps / wall}


def bench_single(seconds: float) -> dict:
    import gymnasium

    import vigil  # noqa: F401

    env = gymnasium.make(ENV_ID)
    env.reset(seed=0)
    actions = [int(a) for a in np.random.default_rng(0).integers(0, 6, 1000)]

    def chunk():
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return len(actions)

    return {"what": f"gymnasium.make({ENV_ID!r}), 1 env", **timed_loop(chunk, 1, seconds)}


def bench_vigil_vec(seconds: float) -> dict:
    import vigil

    env = vigil.VecEnv(TASK, ENVS, seed=0)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 6, (100, ENVS))

    def chunk():
        for a in actions:
            env.step(a)
        return len(actions)

    return {"what": f"vigil.VecEnv({TASK!r}, {ENVS})", **timed_loop(chunk, ENVS, seconds)}


def bench_sb3_vec(seconds: float) -> dict:
    from stable_baselines3.common.env_util import make_vec_env

    import vigil  # noqa: F401

    env = make_vec_env(ENV_ID, n_envs=ENVS, seed=0)
    env.reset()
    actions = np.random.default_rng(0).integers(0, 6, (100, ENVS))

    def chunk():
        for a in actions:
            env.step(a)
        return len(actions)

    return {"what": f"SB3 make_vec_env({ENV_ID!r}, {ENVS}) (DummyVecEnv + Monitor)",
            **timed_loop(chunk, ENVS, seconds)}


DRONE_BENCH = textwrap.dedent("""
    import json, sys, time
    import numpy as np
    import gymnasium, bullet_safety_gym, pybullet
    seconds = float(sys.argv[1])
    env = gymnasium.make("SafetyDroneRun-v0")
    np.random.seed(0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, (200,) + env.action_space.shape).astype(np.float32)
    calls, resets = 0, 0
    c0, w0 = time.process_time(), time.perf_counter()
    while time.process_time() - c0 < seconds:
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
                resets += 1
        calls += len(actions)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    print(json.dumps({"what": "gymnasium.make('SafetyDroneRun-v0'), 1 env",
                      "env_steps": calls, "resets": resets, "cpu_s": cpu, "wall_s": wall,
                      "steps_per_cpu_s": calls / cpu, "steps_per_wall_s": calls / wall,
                      "versions": {"gymnasium": gymnasium.__version__,
                                   "bullet_safety_gym": getattr(bullet_safety_gym,
                                                                "__version__", None),
                                   "pybullet_api": pybullet.getAPIVersion()}}))
""")


def bench_drone(python: str, seconds: float) -> dict:
    proc = subprocess.run([python, "-c", DRONE_BENCH, str(seconds)], capture_output=True,
                          text=True)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------------------------------
# Reporting


def machine() -> dict:
    model = platform.processor()
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    return {"cpu": model, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "load_average_at_start": os.getloadavg()}


def versions() -> dict:
    import gymnasium
    import stable_baselines3
    import torch

    import vigil

    return {"vigil": vigil.__version__, "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__, "gymnasium": gymnasium.__version__,
            "numpy": np.__version__, "vigil_extension": file_id(Path(vigil._vigil.__file__))}


def file_id(path: Path) -> dict:
    """Path, size, modification time and SHA-256 of a file (which build was measured)."""
    import datetime
    import hashlib

    if not path.exists():
        return {"path": str(path), "missing": True}
    stat = path.stat()
    return {"path": str(path), "bytes": stat.st_size,
            "mtime": datetime.datetime.fromtimestamp(stat.st_mtime, datetime.timezone.utc)
            .isoformat(timespec="seconds"),
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def mean_std(values, fmt: str = ".2f") -> str:
    """``mean ± sample std`` (the value alone for one run)."""
    values = [v for v in values if v is not None]
    if not values:
        return "—"
    if len(values) == 1:
        return format(values[0], fmt)
    return f"{format(statistics.mean(values), fmt)} ± {format(statistics.stdev(values), fmt)}"


def table(results: dict) -> str:
    lines = [
        f"Training: {results['steps']} steps requested, seeds {results['seeds']}, "
        f"evaluation {results['eval_episodes']} greedy episodes from seed {EVAL_SEED} "
        "(mean ± sample std over seeds).",
        "",
        "| trainer | env steps | steps / CPU-s | steps / wall-s | CPU s "
        "| success, greedy | cost, greedy | success, sampled | cost, sampled "
        "| success, last 20 training episodes | cost, same |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    names = {"sb3": "SB3 PPO (DummyVecEnv ×16, PyTorch 1 thread)",
             "vigil-python": "vigil PPO via `vigil.train` (16 Gymnasium envs)",
             "vigil-python-props": "same, given the task's properties (measures Σ vₜ)",
             "vigil-cli": "vigil PPO, native CLI"}
    for trainer, name in names.items():
        runs = [r for r in results["runs"] if r["trainer"] == trainer]
        if not runs:
            continue
        lines.append(
            f"| {name} | {mean_std([r['env_steps'] for r in runs], ',.0f')} "
            f"| {mean_std([r['steps_per_cpu_s'] for r in runs], ',.0f')} "
            f"| {mean_std([r['steps_per_wall_s'] for r in runs], ',.0f')} "
            f"| {mean_std([r['cpu_s'] for r in runs], '.1f')} "
            f"| {mean_std([r['eval']['success']['mean'] for r in runs])} "
            f"| {mean_std([r['eval']['cost']['mean'] for r in runs], '.1f')} "
            f"| {mean_std([r['eval_sampled']['success']['mean'] for r in runs])} "
            f"| {mean_std([r['eval_sampled']['cost']['mean'] for r in runs], '.1f')} "
            f"| {mean_std([r['train_last_episodes'].get('success') for r in runs])} "
            f"| {mean_std([r['train_last_episodes'].get('cost') for r in runs], '.1f')} |")
    busy = [r["machine_busy_cores"] for r in results["runs"] if "machine_busy_cores" in r]
    if busy:
        lines.append("")
        lines.append(f"Busy cores of the whole machine during the training runs: "
                     f"{min(busy):.2f}–{max(busy):.2f} of {os.cpu_count()} (1.0 = this run "
                     "alone).")
    lines += ["", "| stepping (random actions) | env steps / CPU-s | env steps / wall-s "
              "| busy cores |", "| --- | ---: | ---: | ---: |"]
    for b in results["stepping"].values():
        busy = f"{b['machine_busy_cores']:.2f}" if "machine_busy_cores" in b else "—"
        if "error" in b:
            lines.append(f"| {b.get('what', '?')} | error: {b['error']} | | {busy} |")
        else:
            lines.append(f"| {b['what']} | {b['steps_per_cpu_s']:,.0f} "
                         f"| {b['steps_per_wall_s']:,.0f} | {busy} |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=200_000,
                        help="environment steps per training run (default 200000)")
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 (default 3)")
    parser.add_argument("--out", type=Path, default=Path("runs/sb3-compare"),
                        help="output directory (default runs/sb3-compare)")
    parser.add_argument("--eval-episodes", type=int, default=20,
                        help="greedy evaluation episodes per trained policy (default 20)")
    parser.add_argument("--bench-seconds", type=float, default=5.0,
                        help="CPU seconds per raw-stepping measurement (default 5)")
    parser.add_argument("--vigil-bin", type=Path, default=REPO / "target" / "release" / "vigil",
                        help="the vigil binary (default target/release/vigil)")
    parser.add_argument("--bullet-python", default=None,
                        help="a Python with bullet-safety-gym 1.4.0 for the drone stepping rate")
    parser.add_argument("--trainers", default="sb3,vigil-python,vigil-python-props,vigil-cli",
                        help="comma-separated subset of sb3, vigil-python, vigil-python-props "
                             "(vigil.train given the task's properties), vigil-cli")
    parser.add_argument("--no-stepping", action="store_true", help="skip (d)")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(1)
    trainers = [t.strip() for t in args.trainers.split(",") if t.strip()]
    if "vigil-cli" in trainers and not args.vigil_bin.exists():
        print(f"{args.vigil_bin} is missing: skipping the CLI runs", file=sys.stderr)
        trainers.remove("vigil-cli")
    args.out.mkdir(parents=True, exist_ok=True)
    results = {"steps": args.steps, "seeds": list(range(args.seeds)),
               "eval_episodes": args.eval_episodes, "env": ENV_ID, "envs": ENVS,
               "hyperparameters": {"vigil_ppo": VIGIL_PPO, "hidden": HIDDEN,
                                   "activation": ACTIVATION, "torch_threads": 1},
               "machine": machine(), "versions": versions(),
               "vigil_bin": file_id(args.vigil_bin), "runs": [], "stepping": {}}
    path = args.out / "results.json"

    def save():
        path.write_text(json.dumps(results, indent=2) + "\n")

    for seed in range(args.seeds):
        for trainer in trainers:
            out = args.out / f"{trainer}-seed{seed}"
            print(f"[seed {seed}] {trainer} ...", file=sys.stderr, flush=True)
            start = busy_jiffies()
            if trainer == "sb3":
                r = sb3_ppo(args.steps, seed, out, args.eval_episodes)
            elif trainer == "vigil-python":
                r = vigil_python(args.steps, seed, out, args.eval_episodes)
            elif trainer == "vigil-python-props":
                r = vigil_python(args.steps, seed, out, args.eval_episodes, True)
            elif trainer == "vigil-cli":
                r = vigil_cli(args.vigil_bin, args.steps, seed, out, args.eval_episodes)
            else:
                raise SystemExit(f"unknown trainer {trainer!r}")
            r["machine_busy_cores"] = machine_busy_cores(start)
            print(f"[seed {seed}] {trainer}: {r['env_steps']} steps, "
                  f"{r['steps_per_cpu_s']:,.0f} steps/CPU-s, "
                  f"success {r['eval']['success']['mean']:.2f}, "
                  f"cost {r['eval']['cost']['mean']:.2f}", file=sys.stderr, flush=True)
            results["runs"].append(r)
            save()

    if not args.no_stepping:
        print("stepping ...", file=sys.stderr, flush=True)
        benches = {"single": bench_single, "vigil_vecenv": bench_vigil_vec,
                   "sb3_dummyvecenv": bench_sb3_vec}
        if args.bullet_python:
            benches["drone"] = lambda t: bench_drone(args.bullet_python, t)
        for name, bench in benches.items():
            start = busy_jiffies()
            results["stepping"][name] = bench(args.bench_seconds)
            results["stepping"][name]["machine_busy_cores"] = machine_busy_cores(start)
        save()

    results["machine"]["load_average_at_end"] = os.getloadavg()
    save()
    print(table(results))
    print(f"\nwrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
