"""planner: rollouts over the particle filter's belief; a one-step choice, the task's own flight, and finding."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax import belief as belief_lib
from sourceseek_jax import observation, steering
from sourceseek_jax.actions import HORIZONTAL
from sourceseek_jax.agents.baselines import particle_filter_policy
from sourceseek_jax.agents.planner import BASE_RULE, heading_scores, planner_policy, simulate
from sourceseek_jax.config import EnvConfig
from sourceseek_jax.env import SourceSeekEnv
from sourceseek_jax.heldout import evaluate_policies

OPEN = EnvConfig(num_envs=1, num_trees=0)  # the ideal sensor, a person standing, no trunks


def _point_belief(xy, n=8) -> belief_lib.Belief:
    """A belief of ``n`` equal particles all at ``xy`` (2,): one hypothesis, standing."""
    b = belief_lib.empty(n)
    return b.replace(particles=jnp.broadcast_to(jnp.asarray(xy, jnp.float32), (n, 2)), count=jnp.int32(5))


def test_one_truth_and_a_horizon_of_one_choose_the_heading_a_one_step_rule_would():
    # One step cannot find a person 5-30 m off: each heading scores 1 plus the distance left, so the best
    # is the one that closes most of the gap, the rule the oracle flies with the truth (steering.toward).
    model = belief_lib.SensorModel.of(OPEN)
    rng = np.random.default_rng(0)
    offsets = rng.uniform(5, 30, (24, 1)) * np.stack([np.cos(a := rng.uniform(0, 2 * np.pi, 24)), np.sin(a)], -1)
    pos = jnp.array([1.0, -2.0])

    @jax.jit
    def best(offset, key):
        b = _point_belief(pos + offset)
        steps = heading_scores(key, b, pos, jnp.zeros(2), jnp.float32(2.0), model, None, 1, 1, 4)
        return jnp.argmin(steps[:, 0]), steering.toward(offset, jnp.ones(4, bool))

    keys = jax.random.split(jax.random.key(1), len(offsets))
    chosen, rule = jax.vmap(best)(jnp.asarray(offsets, jnp.float32), keys)
    np.testing.assert_array_equal(chosen, rule)


def test_a_rollout_of_one_truth_flies_and_reads_as_the_task_does():
    """The kinematic drone against MJX for the same headings (turns and a reversal), and the readings there:
    within the simplification the planner documents (its velocity lags: 0.61 m at most here, over 25 steps)."""
    env = SourceSeekEnv(OPEN)
    slots = np.array([0] * 8 + [1] * 6 + [3] * 6 + [2] * 5, np.int32)

    @jax.jit
    def both(key):
        state = env.reset(key)

        def body(s, action):
            s = env.step(s, action)
            return s, (s.data.qpos[:2], s.obs[observation.layout(OPEN)["signal"]][0])

        _, (flown, read) = jax.lax.scan(body, state, jnp.asarray(HORIZONTAL[slots]))
        h = len(slots)
        truth = jnp.concatenate([state.source_pos[:2], jnp.zeros(2)])
        rollout = simulate(
            jnp.asarray(slots), _point_belief(truth[:2]), state.data.qpos[:2], state.data.qvel[:2],
            state.data.qpos[2], truth, jnp.zeros(h), jnp.zeros(h), jax.random.split(key, h),
            belief_lib.SensorModel.of(OPEN),
        )  # fmt: skip
        return flown, read, rollout, state

    flown, read, rollout, state = both(jax.random.key(3))
    error = np.linalg.norm(np.asarray(rollout.positions) - np.asarray(flown), axis=-1)
    assert error.max() < 0.7, error
    assert np.sum(np.linalg.norm(np.diff(np.asarray(flown), axis=0), axis=-1)) > 8.0  # it flew
    np.testing.assert_allclose(rollout.truth, np.broadcast_to(state.source_pos[:2], rollout.truth.shape), atol=1e-6)
    np.testing.assert_allclose(rollout.signal, read, rtol=0.05)  # the ideal reading where it is
    assert rollout.steps_to_find > len(slots)  # not found: the horizon plus the distance to go
    # Slots of BASE_RULE take the filter's rule: with its one hypothesis it flies at it and finds it.
    h = 60
    home = simulate(
        jnp.full(h, BASE_RULE), _point_belief(jnp.array([6.0, 3.0])), jnp.zeros(2), jnp.zeros(2),
        jnp.float32(2.0), jnp.array([6.0, 3.0, 0.0, 0.0]), jnp.zeros(h), jnp.zeros(h),
        jax.random.split(jax.random.key(0), h), belief_lib.SensorModel.of(OPEN),
    )  # fmt: skip
    assert bool(home.found) and 10 <= int(home.steps_to_find) < 30


@pytest.mark.slow
@pytest.mark.float_sensitive
def test_with_the_ideal_sensor_and_a_standing_person_it_finds_the_person_where_the_filter_does():
    worlds = EnvConfig()  # 40 trunks in 40 m, the ideal sensor, a person standing still
    policies = {
        "particle_filter": particle_filter_policy(worlds),
        "planner": planner_policy(worlds, truths=4, horizon=10, rollout_particles=32),
    }
    rows = evaluate_policies(worlds, policies, 24, split="test")
    found = {name: np.asarray(row["per_world"]["outcome"]) == "found" for name, row in rows.items()}
    assert found["particle_filter"].mean() >= 0.9
    assert np.all(found["planner"] >= found["particle_filter"]), found
    assert rows["planner"]["collision_rate"] == 0.0


def test_a_budget_below_one_is_refused():
    with pytest.raises(ValueError, match="truths, horizon and rollout_particles must be >= 1"):
        planner_policy(OPEN, truths=0)
