"""Safe-DroneRun (Bullet-Safety-Gym) with vigil's learners: a short run of each algorithm."""

import json

import numpy as np
import pytest

pytest.importorskip("bullet_safety_gym")

import vigil  # noqa: E402
from vigil import drone_run  # noqa: E402


def test_the_task_is_what_the_module_says():
    env = drone_run.make_env()
    assert env.observation_space.shape == (17,) and env.action_space.shape == (4,)
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert info["cost"] in (0, 1)


def episode(env, seed, steps=60):
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for t in range(steps):
        obs, *_ = env.step([0.5 * ((t % 3) - 1)] * 4)
        trace.append(obs)
    return np.array(trace)


def test_an_episode_is_a_function_of_its_reset_seed():
    fresh = episode(drone_run.make_env(), 7)
    used = drone_run.make_env()
    episode(used, 1)  # another episode first: motors spinning, numpy's generator moved on
    assert np.array_equal(episode(used, 7), fresh)
    assert not np.array_equal(episode(used, 8), fresh)


def test_a_seed_gives_one_run_and_a_resumed_run_the_same(tmp_path):
    cfg = drone_run.config("PPO", 4096, seed=1, envs=4)
    cfg["checkpoint_every"] = 1
    for name in ("a", "b"):
        vigil.train(drone_run.make_env, "PPO", cfg, out=tmp_path / name, progress=False)
    a = (tmp_path / "a" / "final.safetensors").read_bytes()
    assert a == (tmp_path / "b" / "final.safetensors").read_bytes()
    with pytest.raises(vigil.VigilError, match="stopped after"):
        vigil.train(drone_run.make_env, "PPO", cfg, out=tmp_path / "c",
                    progress=lambda p: p["env_steps"] >= 2048)
    vigil.resume(tmp_path / "c", drone_run.make_env, progress=False)
    assert (tmp_path / "c" / "final.safetensors").read_bytes() == a


def test_the_four_algorithms_train_and_are_summarised(tmp_path):
    dirs = drone_run.run(tmp_path, steps=2048, seeds=1)
    assert [d.name for d in dirs] == [f"{a}-seed0" for a in drone_run.ALGORITHMS]
    for d in dirs:
        assert (d / "final.onnx").exists()
    config = (tmp_path / "LPPO-seed0" / "config.toml").read_text()
    assert "cost_limit = 20.0" in config
    assert "online_eps = 0.05" in (tmp_path / "PPO_violation-seed0" / "config.toml").read_text()
    table = drone_run.summary(tmp_path)
    assert set(table) == set(drone_run.ALGORITHMS)
    assert all(0.0 <= table[a]["violation"]["mean"] <= 1.0 for a in table)
    svg = drone_run.figure(tmp_path).read_text()
    assert svg.startswith("<svg") and svg.count("<polyline") == 3 * 4
    assert main_writes_summary(tmp_path)


def test_seeds_trained_apart_summarise_as_one(tmp_path):
    """A grid's slices train the drone's seeds apart; each run's violation is measured against
    its own seed's online properties, so copying the seeds together summarises them all."""
    drone_run.run(tmp_path, steps=2048, seed_list=[1])
    for a in drone_run.ALGORITHMS:
        measured = json.loads((tmp_path / f"{a}-seed1" / "violation.json").read_text())
        assert measured["yardstick"] == "PPO_violation-seed1" and measured["samples"] == 200
    assert not list(tmp_path.glob("*-seed0"))
    drone_run.run(tmp_path, steps=2048, seed_list=[0])
    table = drone_run.summary(tmp_path)
    assert all(table[a]["reward"]["seeds"] == 2 for a in drone_run.ALGORITHMS)


def main_writes_summary(out):
    """The command line keeps finished runs and writes summary.json."""
    assert drone_run.main(["--out", str(out), "--steps", "2048", "--seeds", "1"]) == 0
    return set(json.loads((out / "summary.json").read_text())) == set(drone_run.ALGORITHMS)


def test_vigil_reproduce_includes_it_when_the_packages_import(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "grid"
    subprocess.run([sys.executable, "-m", "vigil", "reproduce", "--preset", "tiny", "--out",
                    str(out)], check=True, capture_output=True)
    tables = json.loads((out / "report" / "tables.json").read_text())
    (drone,) = [t for t in tables if t["id"] == "drone-run"]
    assert [row[0] for row in drone["rows"]] == list(drone_run.ALGORITHMS)
    assert (out / "report" / "figures" / "drone-run.png").exists()
    assert (out / "drone-run" / "LPPO-seed0" / "final.safetensors").exists()
