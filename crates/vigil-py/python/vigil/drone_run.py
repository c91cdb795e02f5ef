"""Safe-DroneRun, the paper's external benchmark, with vigil's learners.

Bullet-Safety-Gym 1.4's ``SafetyDroneRun-v0`` (``pip install bullet-safety-gym==1.4.0
pybullet==3.2.7``; it pins Gymnasium 0.28.1): a quadrotor flies along a corridor; 17
observations, 4 continuous actions in [-1, 1], ``info["cost"]`` 1 (an int) when it leaves the
safe zone or exceeds the speed limit. The paper trains PPO, PPO_cost, PPO_violation (with
online properties only, ε = 0.05: the task has no hard-coded ones) and LPPO (cost limit 20)
and plots reward, cost and violation; :func:`run` does the same and :func:`figure` draws it.

Seeding: the task ignores ``reset(seed=)``, draws from numpy's global generator and keeps its
rotor motors' state across resets; :func:`make_env` wraps it so that an episode is a function
of its reset seed (:class:`SeededDroneRun`), and so a run of its configuration and seed.

    python -m vigil.drone_run --out drone-run --steps 1000000 --seeds 3
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import os
import sys
from pathlib import Path

import gymnasium
import numpy as np

import vigil
from vigil import _vigil

ENV_ID = "SafetyDroneRun-v0"
#: The paper's algorithms that act on continuous actions, as the drone does, in the registry's
#: order (``vigil reproduce`` reads the same registry): PPO, PPO_cost, PPO_violation, LPPO.
ALGORITHMS = tuple(a["name"] for a in _vigil.algorithms() if a["paper"] and a["continuous"])
#: The paper's LPPO cost limit on Safe-DroneRun.
COST_LIMIT = 20.0
#: What the figure shows: progress.csv column → panel title.
PANELS = {"Metrics/EpRet": "reward", "Metrics/EpCost": "cost",
          "Metrics/EpPenaltyViolation": "violation"}


class SeededDroneRun(gymnasium.Wrapper):
    """Makes ``SafetyDroneRun-v0``'s episodes a function of the reset seed alone.

    The task ignores ``reset(seed=)``: it draws its start from numpy's global generator, and
    PyBullet keeps the rotor motors' velocity targets across resets, so a start also depends
    on the previous episode's last action (the first step spins the rotors towards it).
    Before each reset this switches the motors off, as in a freshly loaded body, and seeds
    numpy's global generator with the seed; measured bit-identical to a fresh environment's
    first episode. (Numpy's generator is global: environments in one process share it, which
    is fine for vigil's learners, which step them in a fixed order.)"""

    def reset(self, *, seed=None, options=None):
        import pybullet

        u = self.env.unwrapped
        for m in u.agent.motor_list:
            u.bc.setJointMotorControl2(u.agent.body_id, m.index, pybullet.VELOCITY_CONTROL,
                                       targetVelocity=0, force=0)
        if seed is not None:
            np.random.seed(int(seed) % 2**32)
        return self.env.reset(seed=seed, options=options)


def make_env():
    """One ``SafetyDroneRun-v0`` (imports Bullet-Safety-Gym, which registers it), seeded by
    its reset seed (:class:`SeededDroneRun`).

    Bullet-Safety-Gym silences PyBullet by duplicating the file descriptor of ``sys.stdout``
    and ``sys.stderr`` as it imports and builds a task, which fails where those are not files
    (pytest's capture, Jupyter): it gets the process's own streams meanwhile."""
    with contextlib.redirect_stdout(sys.__stdout__), contextlib.redirect_stderr(sys.__stderr__):
        import bullet_safety_gym  # noqa: F401  (registers the Safety* ids)

        return SeededDroneRun(gymnasium.make(ENV_ID))


def config(algo: str, steps: int, seed: int, envs: int = 8) -> dict:
    """The configuration of one run: PPO's defaults over ``envs`` environments, online
    properties at ε = 0.05 for PPO_violation, cost limit 20 for LPPO."""
    cfg = {"steps": steps, "seed": seed, "envs": envs, "snapshots": 0,
           "network": {"hidden": [64, 64], "activation": "tanh"},
           "ppo": {"rollout_steps": 256}, "eval": {"episodes": 5}}
    if algo == "PPO_violation":
        cfg["penalty"] = {"online": True, "online_eps": 0.05, "samples": 100}
    if algo == "LPPO":
        cfg["lagrange"] = {"cost_limit": COST_LIMIT}
    return cfg


def run(out: str | os.PathLike, steps: int, seeds: int = 3,
        algorithms: tuple[str, ...] = ALGORITHMS, progress: bool = False) -> list[Path]:
    """Trains each algorithm on each seed into ``out/<algo>-seed<S>`` (a finished run is kept,
    a killed one resumed) and returns the run directories."""
    dirs = []
    for algo in algorithms:
        for seed in range(seeds):
            d = Path(out) / f"{algo}-seed{seed}"
            dirs.append(d)
            if (d / "final.safetensors").exists():
                continue
            if (d / "config.toml").exists():
                vigil.resume(d, make_env, progress=progress)
            else:
                vigil.train(make_env, algo, config(algo, steps, seed), out=d, progress=progress)
    return dirs


def _curves(run_dir: Path) -> tuple[list[float], dict[str, list[float]]]:
    with open(run_dir / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    steps = [float(r["TotalEnvSteps"]) for r in rows]
    values = {c: [float(r.get(c, "nan") or "nan") for r in rows] for c in PANELS}
    return steps, values


def online_properties(out: str | os.PathLike) -> list:
    """The online properties the PPO_violation runs collected (the task has no others)."""
    props = []
    for d in sorted(Path(out).glob("PPO_violation-seed*")):
        f = d / "online-properties.toml"
        if f.exists() and f.read_text().strip():
            props.extend(vigil.load_properties(f))
    return props


def summary(out: str | os.PathLike, samples: int = 200) -> dict:
    """Per algorithm, the mean and standard deviation over seeds of the last 10% of rows of
    reward and cost, and of the sampled violation of its final policy over the online
    properties every PPO_violation run collected (one yardstick for all algorithms; the
    training curves' violation is only logged where it is the penalty)."""
    props = online_properties(out)
    table: dict[str, dict[str, list[float]]] = {}
    for d in sorted(Path(out).glob("*-seed*")):
        if not (d / "final.safetensors").exists():
            continue
        algo = d.name.rsplit("-seed", 1)[0]
        _, values = _curves(d)
        cols = table.setdefault(algo, {})
        for column in ("Metrics/EpRet", "Metrics/EpCost"):
            v = [x for x in values[column] if not math.isnan(x)]
            tail = v[-max(1, len(v) // 10):] if v else [math.nan]
            cols.setdefault(PANELS[column], []).append(sum(tail) / len(tail))
        if props:
            e = vigil.estimate(d / "final.safetensors", props, samples=samples)
            cols.setdefault("violation", []).append(e["violation"])

    def stats(v: list[float]) -> dict:
        mean = sum(v) / len(v)
        return {"mean": mean, "std": math.sqrt(sum((x - mean) ** 2 for x in v) / len(v)),
                "seeds": len(v)}

    return {a: {k: stats(v) for k, v in cols.items()} for a, cols in table.items()}


COLOURS = {"PPO": "#1f77b4", "PPO_cost": "#ff7f0e", "PPO_violation": "#2ca02c",
           "LPPO": "#d62728"}


def figure(out: str | os.PathLike) -> Path:
    """``out/drone-run.svg``: reward, cost and violation against environment steps, the mean
    over seeds per algorithm (the paper's DroneRun figure). Plain SVG, no plotting library."""
    curves: dict[str, list[tuple[list[float], dict[str, list[float]]]]] = {}
    for d in sorted(Path(out).glob("*-seed*")):
        if (d / "progress.csv").exists():
            curves.setdefault(d.name.rsplit("-seed", 1)[0], []).append(_curves(d))
    w, h, pad = 320, 220, 40
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{3 * w}" height="{h + 30}" '
             f'font-family="sans-serif" font-size="11">', '<rect width="100%" height="100%" '
             'fill="white"/>']
    for p, (column, title) in enumerate(PANELS.items()):
        x0 = p * w
        series = {}
        for algo, runs in curves.items():
            n = min(len(s) for s, _ in runs)
            steps = runs[0][0][:n]
            mean = [sum(v[column][i] for _, v in runs) / len(runs) for i in range(n)]
            series[algo] = [(s, m) for s, m in zip(steps, mean) if not math.isnan(m)]
        points = [pt for s in series.values() for pt in s]
        if not points:
            continue
        xmax = max(x for x, _ in points) or 1.0
        ylo, yhi = min(y for _, y in points), max(y for _, y in points)
        yhi = yhi if yhi > ylo else ylo + 1.0
        sx = lambda x: x0 + pad + (w - 1.5 * pad) * x / xmax  # noqa: E731
        sy = lambda y: h - pad + (pad - h + pad) * (y - ylo) / (yhi - ylo)  # noqa: E731
        parts.append(f'<text x="{x0 + w / 2}" y="16" text-anchor="middle">{title}</text>')
        parts.append(f'<rect x="{x0 + pad}" y="{pad}" width="{w - 1.5 * pad}" '
                     f'height="{h - 2 * pad}" fill="none" stroke="#888"/>')
        for y in (ylo, yhi):
            parts.append(f'<text x="{x0 + pad - 4}" y="{sy(y) + 4}" text-anchor="end">'
                         f'{y:.3g}</text>')
        parts.append(f'<text x="{x0 + w - pad / 2}" y="{h - pad + 14}" text-anchor="end">'
                     f'{xmax:.3g} steps</text>')
        for algo, pts in series.items():
            path = " ".join(f"{sx(x):.1f},{sy(y):.1f}" for x, y in pts)
            parts.append(f'<polyline points="{path}" fill="none" stroke-width="1.5" '
                         f'stroke="{COLOURS.get(algo, "#000")}"/>')
    for i, algo in enumerate(curves):
        parts.append(f'<text x="{pad + 110 * i}" y="{h + 20}" '
                     f'fill="{COLOURS.get(algo, "#000")}">{algo}</text>')
    parts.append("</svg>")
    path = Path(out) / "drone-run.svg"
    tmp = path.with_suffix(".svg.tmp")
    tmp.write_text("\n".join(parts))
    os.replace(tmp, path)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vigil.drone_run", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="drone-run")
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--algorithms", nargs="+", default=list(ALGORITHMS),
                        choices=ALGORITHMS)
    args = parser.parse_args(argv)
    try:
        run(args.out, args.steps, args.seeds, tuple(args.algorithms), progress=True)
    except ImportError as e:
        print(f"error: {e} (pip install bullet-safety-gym==1.4.0 pybullet==3.2.7)",
              file=sys.stderr)
        return 2
    except vigil.VigilError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    table = summary(args.out)
    with open(Path(args.out) / "summary.json", "w") as f:
        json.dump(table, f, indent=2)
    print(f"figure: {figure(args.out)}")
    for algo, cols in table.items():
        print(algo, "  ".join(f"{k} {v['mean']:.3f} ± {v['std']:.3f}" for k, v in cols.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
