"""The Stable-Baselines3 adapter: SB3's VecEnv methods over the jitted worlds, with SB3's episode-end infos."""

import importlib.util

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from sourceseek_jax import sb3  # noqa: E402

SMALL = {"num_trees": 10}
HAS_SB3 = importlib.util.find_spec("stable_baselines3") is not None


def test_the_adapter_steps_every_world_and_reports_episode_ends_as_sb3_does():
    venv = sb3.WorldsAdapter(8, reward_scale=0.5, preset="ideal", **SMALL)
    assert venv.num_envs == 8 and venv.action_space.n == 7
    venv.seed(3)
    obs = venv.reset()
    assert obs.shape == (8, venv.observation_space.shape[0])
    np.testing.assert_array_equal(obs, venv.reset())  # the same seed, the same worlds
    ended = 0
    for _ in range(60):  # flying down (action 5) ends episodes on the ground quickly
        obs, reward, done, infos = venv.step(np.full(8, 5))
        assert obs.shape[0] == reward.shape[0] == done.shape[0] == len(infos) == 8
        for i in np.flatnonzero(done):
            assert set(infos[i]) == {"terminal_observation", "TimeLimit.truncated"}
            assert not np.allclose(infos[i]["terminal_observation"], obs[i])  # obs is the new episode's
            assert infos[i]["TimeLimit.truncated"] is False  # the ground ended it, not the horizon
        assert all(infos[i] == {} for i in np.flatnonzero(~done))
        ended += int(done.sum())
    assert ended >= 8
    assert venv.get_attr("num_envs") == [8] * 8 and venv.env_is_wrapped(object, indices=[0, 1]) == [False, False]
    venv.close()


def test_rewards_are_the_tasks_times_the_scale():
    plain, scaled = sb3.WorldsAdapter(8, preset="ideal", **SMALL), sb3.WorldsAdapter(8, 0.01, preset="ideal", **SMALL)
    plain.reset(), scaled.reset()
    actions = np.array([0, 1, 2, 3, 4, 5, 6, 0])
    np.testing.assert_allclose(scaled.step(actions)[1], 0.01 * plain.step(actions)[1], rtol=1e-6)


def test_the_default_preset_builds_the_default_task():
    import dataclasses

    from sourceseek_jax.config import default_config

    venv = sb3.WorldsAdapter(4)
    assert venv.worlds.config == dataclasses.replace(default_config().env, num_envs=4)


@pytest.mark.skipif(HAS_SB3, reason="Stable-Baselines3 is installed")
def test_without_sb3_the_error_names_the_install():
    with pytest.raises(ImportError, match="pip install stable-baselines3"):
        sb3.make_vec_env(4, preset="ideal", **SMALL)


@pytest.mark.skipif(not HAS_SB3, reason="needs Stable-Baselines3 (pip install stable-baselines3)")
def test_with_sb3_it_is_an_sb3_vec_env():
    from stable_baselines3.common.vec_env import VecEnv

    venv = sb3.make_vec_env(4, preset="ideal", **SMALL)
    assert isinstance(venv, VecEnv)
    assert venv.reset().shape == (4, venv.observation_space.shape[0])
