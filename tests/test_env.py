"""env: one world's reset and step: observation, history, horizon, goal, collisions, clearance."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax import observation
from sourceseek_jax.actions import HOVER
from sourceseek_jax.config import EnvConfig
from sourceseek_jax.env import SourceSeekEnv, clearance

from .conftest import make_forest

# Flight physics against thresholds (hover, set speeds, crashes): float results.
pytestmark = pytest.mark.float_sensitive


def test_observation_layout_and_no_source(env, env_config, reset):
    state = reset(jax.random.key(0))
    layout = observation.layout(env_config)
    assert state.obs.shape == (observation.size(env_config),)
    assert sum(s.stop - s.start for s in layout.values()) == observation.size(env_config)
    np.testing.assert_allclose(state.obs[layout["signal"]], state.metrics["signal"])
    np.testing.assert_allclose(state.obs[layout["altitude"]], env_config.start_altitude_m)
    assert float(state.metrics["altitude_m"]) == env_config.start_altitude_m
    depth = state.obs[layout["depth"]]
    assert np.all((depth >= 0) & (depth <= 1))
    # The same key gives the same world.
    again = reset(jax.random.key(0))
    assert np.array_equal(again.obs, state.obs)


def test_step_updates_history_and_horizon(env, env_config, reset):
    state = reset(jax.random.key(3))
    step_length = env_config.scaling_factor_mps * env_config.control_period_s
    expected_n = np.ceil(env_config.horizon_factor * float(state.metrics["distance_m"]) / step_length)
    assert int(state.max_steps) == min(expected_n, env_config.max_episode_steps)
    layout = observation.layout(env_config)
    first_signal = float(state.obs[0])
    state = jax.jit(env.step)(state, jnp.int32(0))
    assert float(state.obs[layout["signal_history"]][0]) == pytest.approx(first_signal)
    one_hot = np.asarray(state.obs[layout["action_history"]]).reshape(env_config.history_length, 7)
    assert one_hot[0, 0] == 1 and one_hot[0].sum() == 1 and one_hot[1:].sum() == 0
    assert int(state.step_count) == 1
    # The height the altitude shaping reads is the one the observation reports.
    assert float(state.metrics["altitude_m"]) == float(state.data.qpos[2]) == float(state.obs[layout["altitude"]][0])


def test_without_a_history_the_observation_holds_the_reading_now_only():
    from sourceseek_jax.agents.baselines import baseline_policies, chemotaxis_policy

    cfg = EnvConfig(num_trees=0, history_length=0)
    env = SourceSeekEnv(cfg)
    state = jax.jit(env.reset)(jax.random.key(3))
    layout = observation.layout(cfg)
    assert layout["signal_history"] == layout["action_history"] == slice(1, 1)  # empty, right after the reading
    for _ in range(2):
        state = jax.jit(env.step)(state, jnp.int32(0))
    assert state.obs.shape == (observation.size(cfg),) == (observation.size(EnvConfig()) - 4 * 8,)
    # The chemotaxis searchers compare two readings: not offered without the previous one.
    assert "chemotaxis" not in baseline_policies(cfg) and "gradient" in baseline_policies(cfg)
    with pytest.raises(ValueError, match="history_length must be > 0"):
        chemotaxis_policy(cfg)


def test_search_time_adds_its_steps_to_the_horizon():
    # 10 s of search time at 0.2 s per step: 50 steps more than the k d0 flight alone, under the cap.
    cfg = EnvConfig(num_trees=0, search_time_s=10.0)
    state = jax.jit(SourceSeekEnv(cfg).reset)(jax.random.key(3))
    step_length = cfg.scaling_factor_mps * cfg.control_period_s
    flight = int(np.ceil(cfg.horizon_factor * float(state.metrics["distance_m"]) / step_length))
    assert flight + 50 < cfg.max_episode_steps
    assert int(state.max_steps) == flight + 50
    # No search time is the flight alone (the same world), and a long one stops at the cap.
    plain = jax.jit(SourceSeekEnv(dataclasses.replace(cfg, search_time_s=0.0)).reset)(jax.random.key(3))
    assert float(plain.metrics["distance_m"]) == float(state.metrics["distance_m"])
    assert int(plain.max_steps) == flight
    capped = jax.jit(SourceSeekEnv(dataclasses.replace(cfg, search_time_s=1000.0)).reset)(jax.random.key(3))
    assert int(capped.max_steps) == cfg.max_episode_steps


def test_no_world_of_the_arena_range_outlasts_the_longest_horizon():
    # The realistic task's arenas and search time, without a cap that binds: every world's N, over
    # 256 resets, stays at or under EnvConfig.longest_horizon_steps, and the farthest is beyond the
    # cap of 500 that the 40 m arena's presets keep (it would cut that world short).
    cfg = EnvConfig(num_trees=0, arena_size_m=(30.0, 100.0), search_time_s=20.0, max_episode_steps=5000)
    states = jax.jit(jax.vmap(SourceSeekEnv(cfg).reset))(jax.random.split(jax.random.key(5), 256))
    farthest = int(states.max_steps.max())
    assert farthest <= cfg.longest_horizon_steps
    assert farthest > 500


def test_truncation_after_n_steps():
    env = SourceSeekEnv(EnvConfig(num_trees=0, max_episode_steps=3))
    state = jax.jit(env.reset)(jax.random.key(0))
    step = jax.jit(env.step)
    flags = []
    for _ in range(3):
        state = step(state, jnp.int32(HOVER))
        flags.append((bool(state.terminated), bool(state.truncated)))
    assert flags == [(False, False), (False, False), (False, True)]


def test_goal_terminates_with_goal_reward():
    cfg = EnvConfig(num_trees=0, min_source_distance_m=0.0, goal_radius_m=50 / 2 - 1e-3, arena_size_m=50.0)
    env = SourceSeekEnv(cfg)
    state = jax.jit(env.step)(jax.jit(env.reset)(jax.random.key(0)), jnp.int32(HOVER))
    assert bool(state.terminated) and float(state.metrics["success"]) == 1.0
    assert float(state.metrics["reward/goal"]) == 1000.0


def test_flying_into_the_ground_is_a_collision():
    env = SourceSeekEnv(EnvConfig(num_trees=0))
    state = jax.jit(env.reset)(jax.random.key(0))
    step = jax.jit(env.step)
    for _ in range(20):
        state = step(state, jnp.int32(5))  # -z
        if bool(state.terminated):
            break
    assert float(state.metrics["hit_ground"]) == 1.0 and float(state.metrics["collision"]) == 1.0
    assert float(state.reward) == pytest.approx(-100.0 - 0.001 * float(state.metrics["distance_m"]))
    # The clearance of the state the step ended in: below the drone's radius, past the ground.
    assert float(state.clearance_m) == float(state.metrics["clearance_m"]) < 0.0
    assert float(state.clearance_m) == pytest.approx(float(state.data.qpos[2]) - 0.25, abs=1e-5)


def test_non_finite_physics_cuts_the_episode_off_and_is_counted(env, reset):
    state = reset(jax.random.key(4))
    broken = state.replace(data=state.data.replace(qvel=state.data.qvel.at[0].set(jnp.nan)))
    after = jax.jit(env.step)(broken, jnp.int32(0))
    assert bool(after.truncated) and not bool(after.terminated) and float(after.metrics["nonfinite"]) == 1.0
    assert float(after.metrics["collision"]) == 0.0 and float(after.reward) == 0.0
    assert bool(jnp.all(jnp.isfinite(after.obs)))


def test_clearance_hand_values():
    cfg = EnvConfig(arena_size_m=40.0, ceiling_m=8.0, drone_radius_m=0.25)
    trunk = make_forest([[3.0, 0.0]], 0.5, height=10.0)
    # 3 m to the centre, minus the trunk's and the drone's radius.
    assert float(clearance(jnp.array([0.0, 0.0, 4.0]), trunk, cfg, 40.0)) == pytest.approx(2.25)
    # The ground is nearer: 1 m up, less the drone's radius.
    assert float(clearance(jnp.array([0.0, 0.0, 1.0]), trunk, cfg, 40.0)) == pytest.approx(0.75)
    # A wall counts from the drone's centre (out_of_arena), the ceiling too.
    assert float(clearance(jnp.array([-19.6, 0.0, 4.0]), trunk, cfg, 40.0)) == pytest.approx(0.4, abs=1e-5)
    assert float(clearance(jnp.array([0.0, 0.0, 7.9]), trunk, cfg, 40.0)) == pytest.approx(0.1, abs=1e-5)
    # Touching the trunk is negative; a trunk below the drone or an inactive one does not count.
    assert float(clearance(jnp.array([2.5, 0.0, 4.0]), trunk, cfg, 40.0)) == pytest.approx(-0.25)
    low = make_forest([[3.0, 0.0]], 0.5, height=2.0)
    assert float(clearance(jnp.array([2.5, 0.0, 4.0]), low, cfg, 40.0)) == pytest.approx(3.75)
    gone = trunk.replace(active=jnp.zeros(1, bool))
    assert float(clearance(jnp.array([2.5, 0.0, 4.0]), gone, cfg, 40.0)) == pytest.approx(3.75)


def test_each_random_stream_of_a_reset_and_a_step_has_its_own_key(monkeypatch):
    """The conditions', the start's, the forest's, the sensor's and the filter's draws at reset, and the
    walk's, the sensor's and the filter's at a step, each read a key of their own (``fold_in(k, i)`` beside
    ``split(k, n)`` made several one stream), and the held-out rollout's policy keys are none of them."""
    from sourceseek_jax import conditions, heldout
    from sourceseek_jax import env as env_module

    config = EnvConfig(
        num_envs=4, num_trees=4, sensor="detections", observe_position=True, belief_particles=16, history_length=1
    )
    world = SourceSeekEnv(config)
    seen = {}

    def recording(name, function, key_at):
        def recorded(*args):
            seen.setdefault(name, []).append(jax.random.key_data(args[key_at]))
            return function(*args)

        return recorded

    monkeypatch.setattr(conditions, "draw", recording("conditions", conditions.draw, 0))
    monkeypatch.setattr(env_module, "sample_forest", recording("forest", env_module.sample_forest, 0))
    monkeypatch.setattr(env_module, "heat_signal", recording("sensor", env_module.heat_signal, 5))
    monkeypatch.setattr(world, "_believe", recording("filter", world._believe, 1))
    monkeypatch.setattr(world, "_sample_positions", recording("positions", world._sample_positions, 0))
    monkeypatch.setattr(world, "_walk_source", recording("walk", world._walk_source, 1))

    def reset_and_step(key):
        state = world.reset(key)
        return world.step(state, jnp.int32(HOVER)).key, dict(seen)

    next_key, keys = jax.jit(reset_and_step)(jax.random.key(7))
    reset_keys = {name: np.asarray(k[0]) for name, k in keys.items() if name != "walk"}
    step_keys = {name: np.asarray(k[-1]) for name, k in keys.items() if name in ("sensor", "filter", "walk")}
    assert len(keys["sensor"]) == len(keys["filter"]) == 2  # at reset and at the step
    everyone = [*reset_keys.values(), *step_keys.values(), np.asarray(jax.random.key_data(next_key))]
    everyone += [np.asarray(jax.random.key_data(k)) for k in heldout.policy_streams(jax.random.key(7))]
    assert len({k.tobytes() for k in everyone}) == len(everyone), sorted(reset_keys) + sorted(step_keys)
