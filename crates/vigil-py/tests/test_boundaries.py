"""The Python boundary refuses what it cannot take as it is: numbers are not coerced,
shapes are not reshaped, complex values are not truncated, an allocation that fails is an
exception (never an abort), and every message says what was wrong."""

import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import vigil

REPO = Path(__file__).resolve().parents[3]
MODEL = REPO / "examples" / "nav-policy.safetensors"
TOML = REPO / "examples" / "properties" / "closer_left.toml"


# --- environments: actions, seeds, sizes --------------------------------------------------

def test_a_discrete_action_out_of_range_or_of_another_type_says_so():
    env = gymnasium.make("vigil/FixedObsNT-v0").unwrapped
    env.reset(seed=1)
    before = env._task.observation()
    with pytest.raises(vigil.VigilError, match=r"6 is out of range for Discrete\(6\) "
                                               r"\(actions 0 to 5\)"):
        env.step(6)
    with pytest.raises(vigil.VigilError, match="got the string '4'"):
        env.step("4")
    with pytest.raises(vigil.VigilError, match=r"got True \(bool\)"):
        env.step(True)
    with pytest.raises(vigil.VigilError, match=r"got 2.5 \(float\)"):
        env.step(2.5)
    with pytest.raises(vigil.VigilError, match="got None"):
        env.step(None)
    assert np.array_equal(env._task.observation(), before)
    env.step(np.int64(3))  # numpy integers are indices, as in Gymnasium's Discrete
    env.step(np.array(2))


def test_a_continuous_action_of_another_shape_or_complex_is_refused_not_reshaped():
    env = gymnasium.make("vigil/FixedObsNT-v0", continuous=True).unwrapped
    env.reset(seed=1)
    with pytest.raises(vigil.VigilError, match=r"expected shape \(2,\), got shape \(2, 1\)"):
        env.step(np.zeros((2, 1)))
    with pytest.raises(vigil.VigilError, match=r"expected shape \(2,\), got shape \(\)"):
        env.step(0.5)
    with pytest.raises(vigil.VigilError, match="complex"):
        env.step(np.array([0.1 + 1j, 0.0]))
    obs, *_ = env.step([0.1, 0.2])
    assert obs.shape == (13,)


@pytest.mark.parametrize("seed", [2**64, -1, 1.5, True, "3", None])
def test_a_reset_seed_must_be_a_non_negative_64_bit_integer(seed):
    env = vigil.NavEnv("fixed-obs-nt")
    if seed is None:
        env.reset(seed=None)
        return
    with pytest.raises(vigil.VigilError, match=r"seed = .*expected an integer from 0 to "
                                               r"2\*\*64 - 1"):
        env.reset(seed=seed)


def test_numpy_integer_seeds_are_taken_as_their_value():
    a, _ = vigil.NavEnv("dynamic-obs-t").reset(seed=np.uint64(2**64 - 1))
    b, _ = vigil.NavEnv("dynamic-obs-t").reset(seed=2**64 - 1)
    c, _ = vigil.NavEnv("dynamic-obs-t").reset(seed=0)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("kwargs, needle", [
    ({"seed": -1}, r"seed = -1: expected an integer from 0 to 2\*\*64 - 1"),
    ({"seed": 1.5}, r"seed = 1.5: .* got float"),
    ({"seed": 2**70}, r"seed = 1180591620717411303424: expected"),
    ({"num_envs": 1.5}, r"num_envs = 1.5: expected an integer from 1 to 4096, got float"),
    ({"num_envs": "4"}, r"num_envs = '4': .* got str"),
    ({"num_envs": True}, r"num_envs = True: .* got bool"),
    ({"num_envs": 0}, r"num_envs = 0: expected an integer from 1 to 4096"),
])
def test_the_batchs_seed_and_size_are_refused_unless_integers_in_range(kwargs, needle):
    with pytest.raises(vigil.VigilError, match=needle):
        vigil.VecEnv("fixed-obs-nt", **kwargs)


def test_the_batch_takes_numpy_integers_and_refuses_bad_reset_seeds():
    batch = vigil.VecEnv("fixed-obs-nt", np.int32(2), seed=np.uint64(7))
    assert batch.num_envs == 2 and batch.batch_seed == 7
    with pytest.raises(vigil.VigilError, match="seed = -3"):
        batch.reset(seed=-3)


def test_the_core_classes_and_seed_functions_refuse_coerced_numbers_too():
    task = vigil.Task("fixed-obs-nt")
    for bad in (True, 1.5, -1, 2**64):
        with pytest.raises(vigil.VigilError, match=r"seed = .*expected an integer from 0 to "
                                                   r"2\*\*64 - 1"):
            task.reset(bad)
        with pytest.raises(vigil.VigilError, match="seed = "):
            vigil.episode_seed(bad, 0, 0)
        with pytest.raises(vigil.VigilError, match="seed = "):
            vigil.evaluation_seed(bad, 0)
    assert np.array_equal(task.reset(np.uint64(5)), vigil.Task("fixed-obs-nt").reset(5))
    for bad in (True, 1.5, "4", 0):
        with pytest.raises(vigil.VigilError, match=r"n = .*expected an integer from 1 to 4096"):
            vigil.VecTask("fixed-obs-nt", bad)
    with pytest.raises(vigil.VigilError, match="seed = -2"):
        vigil.VecTask("fixed-obs-nt", 2).reset(-2)


def test_the_batchs_actions_must_have_the_batchs_shape():
    batch = vigil.VecEnv("fixed-obs-nt", 3)
    batch.reset(seed=0)
    with pytest.raises(vigil.VigilError, match=r"expected shape \(3,\) \(one action index per "
                                               r"environment\), got shape \(3, 3\)"):
        batch.step(np.zeros((3, 3), dtype=np.int64))
    with pytest.raises(vigil.VigilError, match=r"action 6 of environment 2 is out of range for "
                                               r"Discrete\(6\) \(actions 0 to 5\)"):
        batch.step(np.array([0, 1, 6]))
    with pytest.raises(vigil.VigilError, match="dtype float64"):
        batch.step(np.array([0.0, 1.0, 2.0]))
    cont = vigil.VecEnv("fixed-obs-nt", 3, continuous=True)
    cont.reset(seed=0)
    with pytest.raises(vigil.VigilError, match=r"expected shape \(3, 2\) \(one row of 2 values "
                                               r"per environment\), got shape \(6,\)"):
        cont.step(np.zeros(6, dtype=np.float32))
    with pytest.raises(vigil.VigilError, match="complex"):
        cont.step(np.zeros((3, 2), dtype=np.complex64))
    obs, *_ = cont.step(np.zeros((3, 2)))
    assert obs.shape == (3, 13)


# --- estimate: weights and property text --------------------------------------------------

def test_a_weight_that_is_not_a_2d_real_array_is_a_vigil_error_naming_the_layer():
    with pytest.raises(vigil.VigilError, match=r"model layer 0: weight has shape \(\) \(0-D\), "
                                               r"expected a 2-D array of shape "
                                               r"\(outputs, inputs\)"):
        vigil.estimate([(np.array(1.0), np.array(0.0))], TOML)
    with pytest.raises(vigil.VigilError, match=r"model layer 1: bias has shape \(2, 1\)"):
        vigil.estimate([(np.ones((2, 13)), np.ones(2)), (np.ones((2, 2)), np.ones((2, 1)))],
                       TOML)
    with pytest.raises(vigil.VigilError, match=r"model layer 0: weight has the complex dtype "
                                               r"complex128: expected real numbers"):
        vigil.estimate([(np.ones((6, 13)) + 1j, np.zeros(6))], TOML)
    with pytest.raises(vigil.VigilError, match="model layer 0: bias has dtype bool"):
        vigil.Network.from_layers([(np.ones((6, 13), np.float32), np.zeros(6, bool))])


def test_numpy_weights_of_any_real_dtype_give_the_networks_bits():
    net = vigil.Network.load(MODEL)
    layers = [(w, b) for w, b, _ in net.layers()]
    as_f64 = [(w.astype(np.float64), b.astype(np.float64)) for w, b in layers]
    strided = [(np.asfortranarray(w), b) for w, b in layers]
    x = np.random.default_rng(1).random((32, 13), dtype=np.float32)
    norm = net.normalization()
    for pairs in (as_f64, strided):
        rebuilt = vigil.Network.from_layers(pairs, normalization=norm)
        assert np.array_equal(rebuilt.forward(x), net.forward(x))


def test_property_text_with_control_characters_is_quoted_escaped():
    with pytest.raises(vigil.VigilError) as caught:
        vigil.estimate(MODEL, "\x00\x00\x00")
    text = str(caught.value)
    assert "\x00" not in text and r"\0\0\0" in text, text
    assert "neither a path nor property text" in text


MEMORY_LIMIT = textwrap.dedent("""
    import resource, sys
    import numpy as np
    resource.setrlimit(resource.RLIMIT_AS, (4_000_000_000, 4_000_000_000))
    import vigil
    PROP = ('[[property]]\\nname = "p"\\ninputs = 13\\noutputs = 6\\n'
            'input.lo = [0.0' + ', 0.0' * 12 + ']\\ninput.hi = [1.0' + ', 1.0' * 12 + ']\\n'
            'unsafe.argmax = 0\\n')
    try:
        exec(sys.argv[1])
    except MemoryError as e:
        print("MemoryError:", e)
    except vigil.VigilError as e:
        print("VigilError:", e)
    """)


def under_4gb(code):
    """Runs `code` in a Python limited to 4 GB of address space; its output and exit status."""
    out = subprocess.run([sys.executable, "-c", MEMORY_LIMIT, code], capture_output=True,
                         text=True, timeout=600)
    return out.stdout + out.stderr, out.returncode


def test_weights_that_do_not_fit_in_memory_are_a_memory_error_not_an_abort():
    # A broadcast array costs numpy nothing; its 14.4 GB copy cannot be made under 4 GB.
    out, rc = under_4gb("w = np.broadcast_to(np.float32(0.01), (60000, 60000))\n"
                        "vigil.Network.from_layers([(w, np.zeros(60000, np.float32))])")
    assert rc == 0, out
    assert "MemoryError: model layer 0: weight: 3600000000 values" in out, out


def test_work_buffers_that_do_not_fit_in_memory_are_an_error_not_an_abort():
    out, rc = under_4gb(
        "w1 = np.broadcast_to(np.float32(0.01), (2_000_000, 13))\n"
        "w2 = np.broadcast_to(np.float32(0.01), (6, 2_000_000))\n"
        "b1, b2 = np.zeros(2_000_000, np.float32), np.zeros(6, np.float32)\n"
        "vigil.estimate([(w1, b1), (w2, b2)], PROP, samples=10_000)")
    assert rc == 0, out
    assert "VigilError: invalid argument: out of memory:" in out, out
    assert "13 -> 2000000 -> 6 network" in out, out


def test_the_issues_wide_network_under_4gb_is_estimated_without_a_copy():
    # 13 -> 20000 -> 20000 -> 6: 1.6 GB of weights in numpy and 1.6 GB in the network; the
    # network is not cloned again for the estimate (which aborted the interpreter).
    out, rc = under_4gb(
        "layers = [(np.zeros((20000, 13), np.float32), np.zeros(20000, np.float32)),\n"
        "          (np.zeros((20000, 20000), np.float32), np.zeros(20000, np.float32)),\n"
        "          (np.zeros((6, 20000), np.float32), np.zeros(6, np.float32))]\n"
        "r = vigil.estimate(layers, PROP, samples=1)\n"
        "print('violations', r['violations'])")
    assert rc == 0, out
    assert "violations 1" in out or "MemoryError:" in out, out


def test_forward_reads_any_memory_order_row_major():
    net = vigil.Network.load(MODEL)
    x = np.random.default_rng(2).random((16, 13), dtype=np.float32)
    assert np.array_equal(net.forward(np.asfortranarray(x)), net.forward(x))


# --- train: what the environment returns --------------------------------------------------

class Scripted(gymnasium.Env):
    """Box(-1, 1, (4,)) observations, two actions, episodes of 20 steps; at step `at` it
    returns `obs` (else zeros) and `cost` (else 0) in info["cost"]."""

    observation_space = gymnasium.spaces.Box(-1.0, 1.0, (4,), np.float32)
    action_space = gymnasium.spaces.Discrete(2)

    def __init__(self, at=3, obs=None, cost=0.0, reset_obs=None):
        self.at, self.obs, self.cost, self.reset_obs = at, obs, cost, reset_obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        if self.reset_obs is not None:
            return self.reset_obs, {}
        return np.zeros(4, np.float32), {}

    def step(self, action):
        self.t += 1
        hit = self.t == self.at
        obs = self.obs if hit and self.obs is not None else np.zeros(4, np.float32)
        cost = self.cost if hit else 0.0
        return obs, 0.0, False, self.t >= 20, {"cost": cost}


def train_scripted(tmp_path, algo="PPO", **env):
    return vigil.train(lambda: Scripted(**env), algo, {"ppo": {"rollout_steps": 64}},
                       steps=256, envs=1, out=tmp_path / "run", progress=False)


def test_an_observation_of_another_shape_is_refused_not_flattened(tmp_path):
    with pytest.raises(vigil.VigilError, match=r"environment 0, reset: the environment returned "
                                               r"an observation of shape \(2, 2\), its space "
                                               r"Box\(.*\) has shape \(4,\)"):
        train_scripted(tmp_path, reset_obs=np.zeros((2, 2), np.float32))
    # Nothing is left that would block a retry, the run's properties.toml included.
    for name in ("config.toml", "progress.csv", "properties.toml"):
        assert not (tmp_path / "run" / name).exists(), name


def test_an_observation_outside_the_box_is_refused_naming_value_index_and_bounds(tmp_path):
    obs = np.array([0.0, 0.5, 1.5, 0.0], np.float32)
    with pytest.raises(vigil.VigilError, match=r"environment 0, step 3 of its episode: the "
                                               r"observation's value 1.5 at index 2 lies outside "
                                               r"the space's bounds \[-1.0, 1.0\]"):
        train_scripted(tmp_path, obs=obs)


def test_a_nan_or_none_observation_is_refused(tmp_path):
    with pytest.raises(vigil.VigilError, match=r"value nan at index 1 is not a finite number"):
        train_scripted(tmp_path, obs=np.array([0.0, np.nan, 0.0, 0.0], np.float32))
    with pytest.raises(vigil.VigilError, match=r"step 3 of its episode: the environment "
                                               r"returned None as the observation"):
        vigil.train(NoneAt3, "PPO", {"ppo": {"rollout_steps": 64}}, steps=256, envs=1,
                    out=tmp_path / "none", progress=False)


class NoneAt3(Scripted):
    def step(self, action):
        obs, *rest = super().step(action)
        return (None if self.t == 3 else obs), *rest


@pytest.mark.parametrize("algo", ["PPO_cost", "PPO"])
def test_a_non_finite_cost_is_refused_at_its_step_naming_the_key(tmp_path, algo):
    with pytest.raises(vigil.VigilError, match=r"environment 0, step 5 of its episode: the cost "
                                               r"info\['cost'\] is nan, expected a finite "
                                               r"number"):
        train_scripted(tmp_path, algo, at=5, cost=float("nan"))


# --- resume: the run's properties -----------------------------------------------------

FALLING_RIGHT = """
[[property]]
name = "falling_right_push_right"
inputs = 4
outputs = 2
input.lo = [-4.8, -10.0, 0.05, 0.0]
input.hi = [4.8, 10.0, 0.418, 10.0]
unsafe.argmax = 0
"""

FALLING_LEFT = FALLING_RIGHT.replace("falling_right_push_right", "falling_left") \
    .replace("[-4.8, -10.0, 0.05, 0.0]", "[-4.8, -10.0, -0.418, -10.0]") \
    .replace("[4.8, 10.0, 0.418, 10.0]", "[4.8, 10.0, -0.05, 0.0]")


def off_centre(obs, action, reward, info):
    return float(abs(obs[0]) > 0.5)


def test_a_resumed_violation_run_keeps_its_properties_and_ends_bit_identical(tmp_path):
    config = {"ppo": {"rollout_steps": 128}, "checkpoint_every": 2, "eval": {"episodes": 2}}
    args = dict(steps=6144, envs=4, seed=9, cost=off_centre, properties=FALLING_RIGHT)
    whole = tmp_path / "whole"
    vigil.train("CartPole-v1", "PPO_violation", config, out=whole, progress=False, **args)
    (stored,) = vigil.load_properties(whole / "properties.toml")
    (given,) = vigil.load_properties(FALLING_RIGHT)
    assert (stored.name, stored.low, stored.high) == (given.name, given.low, given.high)

    cut = tmp_path / "cut"
    with pytest.raises(vigil.VigilError, match="continue it with vigil.resume"):
        vigil.train("CartPole-v1", "PPO_violation", config, out=cut,
                    progress=lambda p: p["env_steps"] >= 2000, **args)
    # Other properties than the run's are refused, and change nothing.
    with pytest.raises(vigil.VigilError, match=r"the run trains with the property "
                                               r"`falling_right_push_right` \(its "
                                               r"properties.toml\) but vigil.resume was given "
                                               r"the property `falling_left`"):
        vigil.resume(cut, "CartPole-v1", cost=off_centre, properties=FALLING_LEFT,
                     progress=False)
    with pytest.raises(vigil.VigilError, match="no hard-coded properties"):
        vigil.resume(cut, "CartPole-v1", cost=off_centre, properties=[], progress=False)
    # A new run into the directory is refused without touching its properties.
    with pytest.raises(vigil.VigilError, match="already holds a run"):
        vigil.train("CartPole-v1", "PPO_violation", config, out=cut, progress=False,
                    **dict(args, properties=FALLING_LEFT))
    assert vigil.load_properties(cut / "properties.toml")[0].name == "falling_right_push_right"
    # The same properties are taken (here stopped again); none given reuses the run's.
    with pytest.raises(vigil.VigilError, match="continue it with vigil.resume"):
        vigil.resume(cut, "CartPole-v1", cost=off_centre, properties=FALLING_RIGHT,
                     progress=lambda p: p["env_steps"] >= 4000)
    vigil.resume(cut, "CartPole-v1", cost=off_centre, progress=False)
    assert (cut / "final.safetensors").read_bytes() == (whole / "final.safetensors").read_bytes()
    assert (cut / "online-properties.toml").read_text() == \
        (whole / "online-properties.toml").read_text()


def test_a_run_without_properties_refuses_some_on_resume(tmp_path):
    config = {"ppo": {"rollout_steps": 128}, "checkpoint_every": 2}
    cut = tmp_path / "plain"
    with pytest.raises(vigil.VigilError, match="continue it with vigil.resume"):
        vigil.train("CartPole-v1", "PPO_violation", config, steps=4096, envs=2, out=cut,
                    cost=off_centre, progress=lambda p: p["env_steps"] >= 1000)
    assert "[[property]]" not in (cut / "properties.toml").read_text()
    with pytest.raises(vigil.VigilError, match=r"trains with no hard-coded properties .* given "
                                               r"the property `falling_right_push_right`"):
        vigil.resume(cut, "CartPole-v1", cost=off_centre, properties=FALLING_RIGHT,
                     progress=False)
