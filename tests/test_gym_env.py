"""The gymnasium adapter: registered id, spaces, check_env, and the vector env's same-step reset."""

import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import sourceseek_jax.gym_env  # noqa: E402, F401  (registers SourceSeek-v0 and SourceSeekIdeal-v0)
from sourceseek_jax.actions import NUM_ACTIONS  # noqa: E402

SMALL = {"num_trees": 10}


def test_single_world_passes_check_env():
    env = gymnasium.make("SourceSeekIdeal-v0", **SMALL)
    with warnings.catch_warnings():
        # Velocities and the noisy signal have no hard bound, so the Box is unbounded on purpose.
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value is")
        check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32
    assert env.action_space.n == NUM_ACTIONS
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs, again)  # seeding is reproducible
    obs, reward, terminated, truncated, info = env.step(6)
    assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
    assert set(info) >= {"success", "collision", "distance_m"}


def test_single_world_rejects_bad_actions_and_step_before_reset():
    env = sourceseek_jax.gym_env.SourceSeekGymEnv(preset="ideal", **SMALL)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(NUM_ACTIONS)
    with pytest.raises(TypeError, match="num_treez"):
        sourceseek_jax.gym_env.SourceSeekGymEnv(num_treez=3)


def test_vector_env_steps_all_worlds_and_resets_in_the_same_step():
    envs = gymnasium.make_vec("SourceSeekIdeal-v0", num_envs=8, vectorization_mode="vector_entry_point", **SMALL)
    assert envs.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    obs, _ = envs.reset(seed=1)
    assert obs.shape == (8, envs.single_observation_space.shape[0])
    assert envs.observation_space.contains(obs)
    ended = 0
    for _ in range(60):  # flying down (action 5) ends episodes on the ground quickly
        obs, reward, terminated, truncated, info = envs.step(np.full(8, 5))
        done = terminated | truncated
        assert reward.shape == (8,) and info["_final_obs"].tolist() == done.tolist()
        if done.any():
            assert np.all(np.isfinite(info["final_obs"][done]))
            assert not np.allclose(info["final_obs"][done], obs[done])  # obs is the new episode's
            ended += int(done.sum())
    assert ended >= 8
    with pytest.raises(ValueError, match="actions"):
        envs.step(np.zeros(3, int))
    envs.close()


def test_rgb_array_rendering_passes_check_env_and_shows_the_drone_moving():
    env = gymnasium.make("SourceSeekIdeal-v0", render_mode="rgb_array", **SMALL)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value is")
        check_env(env.unwrapped)  # the render check included
    env.reset(seed=2)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    for _ in range(3):
        env.step(0)
    later = env.render()
    assert later.shape == first.shape and np.abs(later.astype(int) - first).mean() > 0.5
    env.close()
    with pytest.raises(ValueError, match="render_mode"):
        sourceseek_jax.gym_env.SourceSeekGymEnv(render_mode="human")


def test_the_default_id_is_the_task_train_py_trains_and_the_ideal_one_has_its_own():
    import dataclasses

    from sourceseek_jax.config import default_config, ideal_config

    one = gymnasium.make("SourceSeek-v0").unwrapped
    assert one.config == dataclasses.replace(default_config().env, num_envs=1)
    many = gymnasium.make_vec("SourceSeek-v0", num_envs=4, vectorization_mode="vector_entry_point")
    assert many.config == dataclasses.replace(default_config().env, num_envs=4)
    ideal = gymnasium.make("SourceSeekIdeal-v0", num_trees=20).unwrapped
    assert ideal.config == dataclasses.replace(ideal_config().env, num_envs=1, num_trees=20)
    with pytest.raises(ValueError, match="preset"):
        sourceseek_jax.gym_env.SourceSeekGymEnv(preset="realistic")
