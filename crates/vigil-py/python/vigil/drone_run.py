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
    python -m vigil.drone_run --out drone-run --steps 1000000 --seed-list 4 7   # some seeds

Each finished run gets ``violation.json``: its final policy's sampled violation over the online
properties the same seed's PPO_violation run collected (one yardstick per seed, for every
algorithm), so seeds trained apart — a grid's slices — summarise as one.
"""

from __future__ import annotations

import argparse
import contextlib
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
        algorithms: tuple[str, ...] = ALGORITHMS, progress: bool = False,
        seed_list: list[int] | None = None) -> list[Path]:
    """Trains each algorithm on each seed (``seed_list``, else 0 to ``seeds`` − 1) into
    ``out/<algo>-seed<S>`` (a finished run is kept, a killed one resumed), writes each run's
    ``violation.json`` once its seed's runs are all trained, and returns the run directories."""
    dirs = []
    for seed in (range(seeds) if seed_list is None else seed_list):
        runs = []
        for algo in algorithms:
            d = Path(out) / f"{algo}-seed{seed}"
            runs.append(d)
            if (d / "final.safetensors").exists():
                continue
            if (d / "config.toml").exists():
                vigil.resume(d, make_env, progress=progress)
            else:
                vigil.train(make_env, algo, config(algo, steps, seed), out=d, progress=progress)
        evaluate(out, seed, runs)
        dirs.extend(runs)
    # The directories by algorithm, then seed (as the summary and the figure read them).
    return sorted(dirs, key=lambda d: (algorithms.index(d.name.rsplit("-seed", 1)[0]),
                                       int(d.name.rsplit("-seed", 1)[1])))


#: Samples per property of a final policy's violation (``violation.json``), and their seed.
EVAL_SAMPLES = 200
EVAL_SEED = 0


def evaluate(out: str | os.PathLike, seed: int, runs: list[Path]) -> None:
    """Writes ``violation.json`` into each of one seed's finished runs that lacks it: the
    sampled violation of its final policy over the online properties that seed's PPO_violation
    run collected (null when it collected none, or did not run)."""
    f = Path(out) / f"PPO_violation-seed{seed}" / "online-properties.toml"
    props = vigil.load_properties(f) if f.exists() and f.read_text().strip() else []
    for d in runs:
        target = d / "violation.json"
        if target.exists() or not (d / "final.safetensors").exists():
            continue
        v = None
        if props:
            e = vigil.estimate(d / "final.safetensors", props, samples=EVAL_SAMPLES,
                               seed=EVAL_SEED)
            v = e["violation"]
        tmp = target.with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"violation": v, "properties": len(props),
                                   "samples": EVAL_SAMPLES,
                                   "yardstick": f"PPO_violation-seed{seed}"}, indent=2))
        os.replace(tmp, target)


def _curves(run_dir: Path) -> tuple[list[float], dict[str, list[float]]]:
    """A run's steps and the figure's columns (NaN for a column it does not log), read by
    vigil's one progress.csv reader."""
    log = _vigil.read_progress(run_dir / "progress.csv")
    steps = log["TotalEnvSteps"]
    return steps, {c: log.get(c, [math.nan] * len(steps)) for c in PANELS}


def summary(out: str | os.PathLike) -> dict:
    """Per algorithm, the mean and (population) standard deviation over seeds of reward and
    cost over each run's last 10 % of steps, and of its final policy's violation
    (``violation.json``; the training curves' violation is only logged where it is the
    penalty). ``vigil reproduce`` computes its table from the same files the same way."""
    table: dict[str, dict[str, list[float]]] = {}
    for d in sorted(Path(out).glob("*-seed*")):
        if not (d / "final.safetensors").exists():
            continue
        algo = d.name.rsplit("-seed", 1)[0]
        steps, values = _curves(d)
        cols = table.setdefault(algo, {})
        end = steps[-1] if steps else 0.0
        for column in ("Metrics/EpRet", "Metrics/EpCost"):
            tail = [x for s, x in zip(steps, values[column])
                    if s > (1.0 - 0.1) * end and not math.isnan(x)] or [math.nan]
            cols.setdefault(PANELS[column], []).append(sum(tail) / len(tail))
        f = d / "violation.json"
        v = json.loads(f.read_text())["violation"] if f.exists() else None
        if v is not None:
            cols.setdefault("violation", []).append(v)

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
    parser.add_argument("--seed-list", type=int, nargs="+", metavar="SEED",
                        help="train these seeds only (instead of 0 to --seeds - 1)")
    parser.add_argument("--algorithms", nargs="+", default=list(ALGORITHMS),
                        choices=ALGORITHMS)
    args = parser.parse_args(argv)
    try:
        run(args.out, args.steps, args.seeds, tuple(args.algorithms), progress=True,
            seed_list=args.seed_list)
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
