"""vigil's tasks as Gymnasium environments: the checker, seeding, spaces, the native batch."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vigil

IDS = [i[: -len("-v0")] + s for i in vigil.ENV_IDS for s in ("-v0", "Continuous-v0")]


@pytest.mark.parametrize("env_id", IDS)
def test_every_task_passes_the_env_checker(env_id):
    env = gymnasium.make(env_id, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=5)
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert isinstance(reward, float) and isinstance(terminated, bool)
    assert info["cost"] in (0.0, 1.0)


def test_spaces_are_the_tasks():
    env = gymnasium.make("vigil/FixedObsNT-v0")
    assert env.observation_space.shape == (13,) and env.observation_space.dtype == np.float32
    assert env.action_space == gymnasium.spaces.Discrete(6)
    cont = gymnasium.make("vigil/FixedObsNT-v0", continuous=True)
    assert cont.action_space.shape == (2,) and cont.action_space.dtype == np.float32
    assert cont.spec.kwargs["task"] == "fixed-obs-nt"


def rollout(env, seed, steps=200, actions_seed=0):
    rng = np.random.default_rng(actions_seed)
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(int(rng.integers(6)))
        trace.append(np.append(obs, [reward, info["cost"]]))
        if term or trunc:
            trace.append(env.reset()[0])
    return np.concatenate(trace)


def test_the_same_seed_gives_the_same_episodes_and_another_seed_others():
    a = rollout(gymnasium.make("vigil/DynamicObsT-v0"), seed=11)
    b = rollout(gymnasium.make("vigil/DynamicObsT-v0"), seed=11)
    c = rollout(gymnasium.make("vigil/DynamicObsT-v0"), seed=12)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_episode_k_after_a_seed_is_vigils_evaluation_episode_k():
    env = gymnasium.make("vigil/FixedObsNT-v0")
    env.reset(seed=7)
    second, _ = env.reset()
    task = vigil.Task("fixed-obs-nt")
    assert np.array_equal(second, task.reset(vigil.evaluation_seed(7, 1)))


def test_an_invalid_action_raises_and_changes_nothing():
    env = gymnasium.make("vigil/FixedObsNT-v0").unwrapped
    env.reset(seed=1)
    before = env._task.observation()
    for bad in (6, -1, 2.5, "forward"):
        with pytest.raises(vigil.VigilError, match="invalid action"):
            env.step(bad)
    assert np.array_equal(env._task.observation(), before)
    cont = gymnasium.make("vigil/FixedObsNT-v0", continuous=True).unwrapped
    cont.reset(seed=1)
    for bad in ([np.nan, 0.0], [0.0], [0.0, 0.0, 0.0]):
        with pytest.raises(vigil.VigilError, match="invalid action"):
            cont.step(bad)


def test_an_unknown_task_or_render_mode_is_refused():
    with pytest.raises(vigil.VigilError, match="unknown task `nope`"):
        vigil.NavEnv("nope")
    with pytest.raises(vigil.VigilError, match="render_mode"):
        vigil.NavEnv(render_mode="human")


def test_rgb_array_is_an_image_of_the_arena():
    env = gymnasium.make("vigil/FixedObsNT-v0", render_mode="rgb_array", render_size=200)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert max(frame.shape[:2]) == 200
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3  # not blank
    env.step(4)
    assert not np.array_equal(env.render(), frame)  # the robot moved


def test_the_native_batch_equals_the_single_environments():
    n, seed = 5, 3
    batch = vigil.VecEnv("dynamic-obs-t", n, seed=seed)
    obs, _ = batch.reset(seed=seed)
    singles = [vigil.Task("dynamic-obs-t") for _ in range(n)]
    episodes = [0] * n
    expected = np.stack([t.reset(vigil.episode_seed(seed, i, 0)) for i, t in enumerate(singles)])
    assert np.array_equal(obs, expected)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(600):
        actions = rng.integers(0, 6, size=n)
        obs, rewards, term, trunc, info = batch.step(actions)
        assert obs.dtype == np.float32 and obs.shape == (n, 13)
        assert rewards.shape == (n,) and term.dtype == np.bool_
        for i, t in enumerate(singles):
            o, r, c, te, tr, inf = t.step(int(actions[i]))
            assert r == pytest.approx(rewards[i], abs=1e-6)
            assert c == info["cost"][i] and te == term[i] and tr == trunc[i]
            assert inf["goals"] == info["goals"][i]
            if te or tr:
                ends += 1
                assert np.array_equal(info["final_obs"][i], o) and info["_final_obs"][i]
                episodes[i] += 1
                o = t.reset(vigil.episode_seed(seed, i, episodes[i]))
            assert np.array_equal(obs[i], o)
    assert ends > 0  # episodes ended and were reset in the same step


def test_the_batch_follows_gymnasiums_vector_api():
    batch = vigil.VecEnv("fixed-obs-nt", 3, continuous=True)
    assert isinstance(batch, gymnasium.vector.VectorEnv)
    assert batch.num_envs == 3
    assert batch.single_action_space.shape == (2,)
    assert batch.observation_space.shape == (3, 13)
    obs, _ = batch.reset(seed=0)
    obs, rewards, term, trunc, info = batch.step(batch.action_space.sample())
    assert obs.shape == (3, 13) and rewards.dtype == np.float64
    with pytest.raises(vigil.VigilError, match="invalid action"):
        batch.step(np.full((3, 2), np.nan, dtype=np.float32))
    with pytest.raises(vigil.VigilError, match="one seed"):
        batch.reset(seed=[1, 2, 3])


def test_the_tasks_properties_are_the_papers():
    env = vigil.NavEnv("fixed-obs-nt")
    names = [p.name for p in env.properties()]
    assert names == ["p_forward", "p_left", "p_right"]
    assert all(p.inputs == 13 and p.outputs == 6 for p in env.properties())


@pytest.mark.skipif(int(gymnasium.__version__.split(".")[0]) < 1, reason="Gymnasium 1.x API")
def test_next_step_autoreset_works_with_gymnasiums_vector_wrappers():
    from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics

    batch = vigil.VecEnv("fixed-obs-t", 4, seed=2, autoreset_mode="next-step")
    env = RecordEpisodeStatistics(NormalizeObservation(batch))
    env.reset(seed=2)
    episodes, ended = 0, np.zeros(4, dtype=bool)
    rng = np.random.default_rng(0)
    for _ in range(1500):
        _, rewards, term, trunc, info = env.step(rng.integers(0, 6, size=4))
        # The step after an episode ended is its successor's reset: reward 0, no flags.
        assert np.all(rewards[ended] == 0.0) and not np.any((term | trunc)[ended])
        ended = term | trunc
        if "episode" in info:
            episodes += int(info["_episode"].sum())
    assert episodes > 0
    with pytest.raises(vigil.VigilError, match="autoreset_mode"):
        vigil.VecEnv(autoreset_mode="sometimes")
