"""wrappers: batched worlds, auto-reset on the fast and the plain path, one compile."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax.actions import HOVER
from sourceseek_jax.wrappers import AutoResetVecEnv

# Float results (physics, rewards) against thresholds: rerun under each ISA (make test-isa).
pytestmark = pytest.mark.float_sensitive


@pytest.fixture(scope="module")
def worlds(env):
    """The 64 worlds of ``env`` batched, with their reset and step compiled once for the tests below."""
    vec = AutoResetVecEnv(env)
    return vec, jax.jit(vec.reset), jax.jit(vec.step)


def test_no_nan_over_1000_random_steps_in_64_worlds(worlds):
    _, reset, step = worlds  # the step the other tests call: compiled once for all of them
    k_reset, k_act = jax.random.split(jax.random.key(0))
    states = reset(jax.random.split(k_reset, 64))

    @jax.jit
    def check(states):
        bad = ~jnp.all(jnp.isfinite(states.obs)) | ~jnp.all(jnp.isfinite(states.data.qpos))
        return bad, jnp.sum(states.terminated | states.truncated)

    seen = []
    for actions in jax.random.randint(k_act, (1000, 64), 0, 7):
        states = step(states, actions)
        seen.append(check(states))
    bad, done = (np.asarray(x) for x in zip(*jax.device_get(seen), strict=True))
    assert not bad.any()
    assert int(done.sum()) > 64  # episodes ended and were reset along the way


def test_step_compiles_once(worlds):
    vec, reset, _ = worlds
    counted = chex.assert_max_traces(n=1)(vec.step)
    step = jax.jit(counted)
    states = reset(jax.random.split(jax.random.key(0), 64))
    for i in range(3):
        states = step(states, jnp.full((64,), i % 7, jnp.int32))
    chex.clear_trace_counter()


def test_auto_reset_gives_new_forest_and_keeps_final_obs(worlds):
    _, reset, step = worlds
    states = reset(jax.random.split(jax.random.key(0), 64))
    states = states.replace(max_steps=jnp.full((64,), 5, jnp.int32).at[0].set(1))
    after = step(states, jnp.full((64,), HOVER, jnp.int32))
    assert bool(after.truncated[0]) and not bool(after.truncated[1])
    assert not np.allclose(after.forest.xy[0], states.forest.xy[0])
    np.testing.assert_array_equal(after.forest.xy[1], states.forest.xy[1])
    assert int(after.step_count[0]) == 0 and int(after.step_count[1]) == 1
    assert float(after.metrics["episode_length"][0]) == 1.0  # the episode that ended
    assert float(after.episode_return[0]) == 0.0
    assert float(after.metrics["episode_return"][0]) == pytest.approx(float(after.reward[0]))
    assert not np.allclose(after.final_obs[0], after.obs[0])
    np.testing.assert_array_equal(after.final_obs[1], after.obs[1])


def test_resets_in_rounds_agree_with_one_round(env, worlds):
    few, reset, step_few = worlds  # resets 64 / 16 = 4 worlds a round
    every = AutoResetVecEnv(env, reset_budget=64)
    step_every = jax.jit(every.step)

    def rollout(step):
        states = reset(jax.random.split(jax.random.key(5), 64))
        states = states.replace(max_steps=jnp.arange(64, dtype=jnp.int32) % 7 + 1)
        done = []
        for k in jax.random.split(jax.random.key(6), 12):
            states = step(states, jax.random.randint(k, (64,), 0, 7))
            done.append(int(jnp.sum(states.terminated | states.truncated)))
        return states, np.array(done)

    (a, done_a), (b, _) = rollout(step_few), rollout(step_every)
    assert few.reset_budget == 4 and done_a.max() > 4 and done_a.min() <= 4  # one round and several were taken
    chex.assert_trees_all_equal(jax.random.key_data(a.key), jax.random.key_data(b.key))
    # The same worlds, reset in the same steps: every count, flag and key alike.  The floats agree but for
    # their last bits: the two wrappers compile two programs (a reset of 4 worlds in a loop, and of 64), and
    # XLA may fuse and round the physics differently in each (since 8f6a504's keys a few entries differ by
    # 4e-7 and, after 12 steps of the flight, 1e-5 relative; with the earlier keys none did).
    exact = lambda x: not jnp.issubdtype(x.dtype, jnp.floating)  # noqa: E731
    floats_a, floats_b = (jax.tree.map(lambda x: x if not exact(x) else None, s.replace(key=None)) for s in (a, b))
    others_a, others_b = (jax.tree.map(lambda x: x if exact(x) else None, s.replace(key=None)) for s in (a, b))
    chex.assert_trees_all_equal(others_a, others_b)
    chex.assert_trees_all_close(floats_a, floats_b, rtol=1e-4, atol=1e-6)
