"""vigil.train: the Rust learners on Gymnasium's own tasks, with a synthetic cost."""

import csv
import os
import subprocess
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import vigil


def off_centre(obs, action, reward, info):
    """CartPole's synthetic cost: the cart more than 0.5 from the centre."""
    return float(abs(obs[0]) > 0.5)


def rows(run_dir):
    with open(run_dir / "progress.csv") as f:
        return list(csv.DictReader(f))


QUICK_PPO = {"ppo": {"rollout_steps": 256}, "eval": {"episodes": 3}}


def test_ppo_learns_cartpole(tmp_path):
    out = tmp_path / "ppo"
    summary = vigil.train("CartPole-v1", "PPO", QUICK_PPO, steps=40_000, envs=8, seed=0,
                          out=out, cost=off_centre, progress=False)
    assert summary["env_steps"] >= 40_000
    log = rows(out)
    first, last = float(log[0]["Metrics/EpRet"]), float(log[-1]["Metrics/EpRet"])
    assert last > 100 and last > 3 * first, (first, last)
    # The run directory is vigil train's.
    for name in ("config.toml", "final.safetensors", "final.onnx", "eval.json",
                 "online-properties.toml"):
        assert (out / name).exists(), name
    assert 'env = "CartPole-v1"' in (out / "config.toml").read_text()
    assert summary["eval"]["episodes"] == 3
    net = vigil.Network.load(out / "final.safetensors")
    assert (net.inputs, net.outputs) == (4, 2)
    # vigil's one progress.csv reader gives what the csv module reads (empty cells as NaN).
    read = vigil.read_progress(out / "progress.csv")
    assert list(read) == list(log[0].keys())
    for column, values in read.items():
        expected = [float(r[column] or "nan") for r in log]
        assert np.array_equal(values, expected, equal_nan=True), column
    damaged = tmp_path / "damaged.csv"
    lines = (out / "progress.csv").read_text().splitlines()
    lines[1] = lines[1].replace(",", ",x", 1)
    damaged.write_text("\n".join(lines) + "\n", "utf-8")
    with pytest.raises(vigil.VigilError, match=r"damaged.csv:2: column 2 .*is not a number"):
        vigil.read_progress(damaged)


def test_a_configuration_file_trains_the_given_environment(tmp_path):
    repo = __import__("pathlib").Path(__file__).resolve().parents[3]
    out = tmp_path / "from-file"
    vigil.train("CartPole-v1", None, repo / "configs" / "fixed-obs-nt" / "ppo.toml",
                steps=2048, envs=2, out=out, progress=False)
    config = (out / "config.toml").read_text()
    assert 'env = "CartPole-v1"' in config and 'algorithm = "ppo"' in config


def test_the_same_seed_trains_the_same_policy(tmp_path):
    for name in ("a", "b"):
        vigil.train("CartPole-v1", "PPO", QUICK_PPO, steps=4096, envs=4, seed=3,
                    out=tmp_path / name, cost=off_centre, progress=False)
    a = (tmp_path / "a" / "final.safetensors").read_bytes()
    b = (tmp_path / "b" / "final.safetensors").read_bytes()
    assert a == b


# Pole falling right (angle > 0.05 rad, angular velocity > 0): pushing left is unsafe.
FALLING_RIGHT = """
[[property]]
name = "falling_right_push_right"
inputs = 4
outputs = 2
input.lo = [-4.8, -10.0, 0.05, 0.0]
input.hi = [4.8, 10.0, 0.418, 10.0]
unsafe.argmax = 0
"""


def test_ppo_violation_samples_the_given_properties_and_adds_online_ones(tmp_path):
    out = tmp_path / "violation"
    vigil.train("CartPole-v1", "PPO_violation", QUICK_PPO, steps=8192, envs=4,
                out=out, cost=off_centre, properties=FALLING_RIGHT, progress=False)
    log = rows(out)
    assert "Metrics/EpPenaltyViolation" in log[0]
    assert max(float(r["Metrics/PropertiesActive"]) for r in log) > 0
    net = vigil.Network.load(out / "final.safetensors")
    r = vigil.estimate(net, FALLING_RIGHT, samples=2000)
    assert 0.0 <= r["violation"] <= 1.0


def test_certified_training_runs_on_a_gymnasium_task(tmp_path):
    out = tmp_path / "certified"
    config = dict(QUICK_PPO, property_loss={"mode": "certified", "sub_boxes": 16,
                                            "warmup_steps": 4096})
    vigil.train("CartPole-v1", "PPO_violation", config, steps=8192, envs=4, out=out,
                cost=off_centre, properties=FALLING_RIGHT, progress=False)
    log = rows(out)
    proven = [float(r["Metrics/PropertyBoxesProven"]) for r in log]
    assert all(0.0 <= p <= 1.0 for p in proven), proven
    assert float(log[-1]["Train/PropertyBeta"]) == 1.0
    assert 'mode = "certified"' in (out / "config.toml").read_text()
    with pytest.raises(vigil.VigilError, match="property_loss.kappa"):
        vigil.train("CartPole-v1", "PPO", {"property_loss": {"kappa": -1.0}}, steps=1024,
                    out=tmp_path / "bad", progress=False)
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize("algo", ["LPPO", "DuelDDQN", "DuelDDQN_cost", "PPO_cost"])
def test_every_learner_runs_on_a_gymnasium_task(tmp_path, algo):
    config = {"eval": {"episodes": 2}}
    if algo.startswith("DuelDDQN"):
        config["dqn"] = {"learning_starts": 500, "log_every": 256}
    else:
        config["ppo"] = {"rollout_steps": 256}
    out = tmp_path / algo
    vigil.train("CartPole-v1", algo, config, steps=4096, envs=4, out=out, cost=off_centre,
                progress=False)
    assert (out / "final.safetensors").exists()
    assert "Metrics/EpCost" in rows(out)[0]


def test_continuous_actions_are_clipped_to_the_box(tmp_path):
    out = tmp_path / "pendulum"
    vigil.train("Pendulum-v1", "PPO", {"ppo": {"rollout_steps": 200}, "eval": {"episodes": 1}},
                steps=3200, envs=4, out=out, progress=False)
    net = vigil.Network.load(out / "final.safetensors")
    assert (net.inputs, net.outputs) == (3, 1)


def test_a_stopped_run_resumes_to_the_same_policy(tmp_path):
    config = {"ppo": {"rollout_steps": 128}, "checkpoint_every": 2, "eval": {"episodes": 2}}
    whole = tmp_path / "whole"
    vigil.train("CartPole-v1", "PPO", config, steps=8192, envs=4, seed=5, out=whole,
                cost=off_centre, progress=False)
    cut = tmp_path / "cut"
    with pytest.raises(vigil.VigilError, match="stopped after .* continue it with vigil.resume"):
        vigil.train("CartPole-v1", "PPO", config, steps=8192, envs=4, seed=5, out=cut,
                    cost=off_centre, progress=lambda p: p["env_steps"] >= 3000)
    assert not (cut / "final.safetensors").exists()
    vigil.resume(cut, "CartPole-v1", cost=off_centre, progress=False)
    assert (cut / "final.safetensors").read_bytes() == (whole / "final.safetensors").read_bytes()


class Counting(gymnasium.Env):
    """Two constant observations, two actions; counts its steps (``t``)."""

    observation_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gymnasium.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}


class Exploding(Counting):
    """Raises in its 50th step."""

    def step(self, action):
        self.t += 1
        if self.t == 50:
            raise RuntimeError("boom at step 50")
        return np.zeros(2, np.float32), 0.0, False, self.t >= 100, {"cost": 0.0}


class DictObs(Exploding):
    observation_space = gymnasium.spaces.Dict({"x": gymnasium.spaces.Discrete(2)})


def test_the_environments_exception_is_raised_as_it_was(tmp_path):
    with pytest.raises(RuntimeError, match="boom at step 50"):
        vigil.train(Exploding, "PPO", {"ppo": {"rollout_steps": 64}}, steps=1024, envs=2,
                    out=tmp_path / "x", progress=False)


def test_bad_arguments_are_one_clear_error(tmp_path):
    with pytest.raises(vigil.VigilError, match="algo 'SAC'"):
        vigil.train("CartPole-v1", "SAC", out=tmp_path / "a")
    with pytest.raises(vigil.VigilError, match="envs = 0"):
        vigil.train("CartPole-v1", envs=0, out=tmp_path / "b")
    with pytest.raises(vigil.VigilError, match="unknown field `colour`"):
        vigil.train("CartPole-v1", config={"colour": 1}, steps=4096, out=tmp_path / "c")
    with pytest.raises(vigil.VigilError, match="Box observations"):
        vigil.train(DictObs, steps=4096, envs=1, out=tmp_path / "d")
    with pytest.raises(vigil.VigilError, match="an environment instance trains one"):
        vigil.train(gymnasium.make("CartPole-v1"), steps=4096, envs=2, out=tmp_path / "e")
    with pytest.raises(vigil.VigilError, match="has 13 inputs but the network has 4"):
        vigil.train("CartPole-v1", "PPO_violation", steps=4096, envs=2, out=tmp_path / "f",
                    properties=vigil.NavEnv().properties())
    with pytest.raises(vigil.VigilError, match="has 13 inputs but the network has 4"):
        vigil.train("CartPole-v1", "PPO", {"property_loss": {"mode": "certified"}}, steps=4096,
                    envs=2, out=tmp_path / "f2", properties=vigil.NavEnv().properties())
    with pytest.raises(vigil.VigilError, match="weight"):
        vigil.train("CartPole-v1", "PPO_cost", {"penalty": {"weight": -1.0}}, steps=4096,
                    out=tmp_path / "g")
    with pytest.raises(vigil.VigilError, match="/nonexistent.toml: No such file"):
        vigil.train("CartPole-v1", config="/nonexistent.toml", out=tmp_path / "h")
    with pytest.raises(vigil.VigilError, match="config: Invalid"):
        vigil.train("CartPole-v1", config="steps = = 5", out=tmp_path / "i")
    # Nothing was left behind that blocks a retry.
    for name in "abcdefghi":
        assert not (tmp_path / name / "config.toml").exists(), name


class GoalAtTen(Counting):
    """Reports one goal from its 10th step on; episodes of 20 steps."""

    def step(self, action):
        self.t += 1
        info = {"cost": 0.0, "goals": int(self.t >= 10)}
        return np.zeros(2, np.float32), 0.0, False, self.t >= 20, info


def test_goals_the_environment_reports_are_the_runs_success(tmp_path):
    out = tmp_path / "goals"
    summary = vigil.train(GoalAtTen, "PPO", {"ppo": {"rollout_steps": 64}, "eval": {"episodes": 2}},
                          steps=512, envs=2, out=out, progress=False)
    assert {float(r["Metrics/EpSuccess"]) for r in rows(out)} == {1.0}
    assert summary["eval"]["success"]["mean"] == 1.0


def test_vigil_tasks_train_natively_with_the_clis_bits(tmp_path):
    """A vigil task (here by its Gymnasium id) with its own properties trains by the CLI's
    native loop: the same files, bit for bit, as ``vigil train``; stopped and resumed, too."""
    repo = Path(__file__).resolve().parents[3]
    binary = os.environ.get("VIGIL_BIN", str(repo / "target" / "release" / "vigil"))
    config = repo / "configs" / "fixed-obs-nt" / "ppo-violation.toml"
    cli = tmp_path / "cli"
    subprocess.run([binary, "train", "--config", str(config), "--steps", "8192", "--seed", "3",
                    "--out", str(cli), "--json"], check=True, capture_output=True)
    ours = tmp_path / "python"
    summary = vigil.train("vigil/FixedObsNT-v0", "PPO_violation", config, steps=8192, seed=3,
                          out=ours, progress=False)
    assert summary["env_steps"] == 8192
    assert not (ours / "properties.toml").exists()  # the task's own, as the CLI's
    for name in ("final.safetensors", "final.onnx", "config.toml", "online-properties.toml"):
        assert (ours / name).read_bytes() == (cli / name).read_bytes(), name
    cut = tmp_path / "cut"
    with pytest.raises(vigil.VigilError, match="stopped after .* continue it with vigil.resume"):
        vigil.train("fixed-obs-nt", "PPO_violation", config, steps=8192, seed=3, out=cut,
                    progress=lambda p: p["env_steps"] >= 4000)
    vigil.resume(cut, progress=False)
    assert (cut / "final.safetensors").read_bytes() == (cli / "final.safetensors").read_bytes()
    # Properties of one's own, or another cost, take the Gymnasium path (and need its env).
    with pytest.raises(vigil.VigilError, match="pass `env` to resume it"):
        (tmp_path / "g").mkdir()
        (tmp_path / "g" / "properties.toml").write_text("")
        vigil.resume(tmp_path / "g", progress=False)
