"""agents.baselines: the classical searchers' own logic, and the gradient searcher on held-out worlds."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax import observation
from sourceseek_jax.actions import HORIZONTAL
from sourceseek_jax.agents.baselines import fit_source, gradient_policy, ranging_policy, signal_range
from sourceseek_jax.config import EnvConfig
from sourceseek_jax.evaluate import evaluate_policies
from sourceseek_jax.sensing import signal_strength

CFG = EnvConfig(num_trees=0)


def _obs(signals):
    """An observation with the newest signal first and nothing in the depth ring."""
    lay = observation.layout(CFG)
    obs = np.zeros(observation.size(CFG), np.float32)
    history = list(signals[1:]) + [signals[-1]] * CFG.history_length
    obs[lay["signal"]] = signals[0]
    obs[lay["signal_history"]] = history[: CFG.history_length]
    obs[lay["depth"]] = 1.0  # every ray at its full range
    return jnp.asarray(obs)


def test_gradient_keeps_a_rising_heading_and_probes_sideways_when_it_falls():
    policy = gradient_policy(CFG, leg_steps=1, settle_steps=2, window=1)
    act = jax.jit(policy.act)
    memory = policy.init(jax.random.key(0))
    first = int(memory.heading)
    readings = [0.10, 0.11, 0.12]  # two settling steps, the leg's start noted at the second
    headings = []
    for s in readings + [0.13, 0.14, 0.13, 0.12, 0.11, 0.10, 0.11]:
        history = [s] + readings[::-1]
        readings.append(s)
        action, memory = act(memory, _obs(history), jax.random.key(1))
        headings.append(int(np.flatnonzero(HORIZONTAL == int(action))[0]))
    # Rising: the first heading is kept, leg after leg.
    assert headings[:5] == [first] * 5
    # The first fall turns it to one side (a quarter turn), then it settles for two steps.
    assert headings[5] == (first + 1) % 4
    # That side falls too: the other side, then back.
    assert headings[8] == (first + 3) % 4


@pytest.mark.float_sensitive
def test_gradient_finds_the_source_without_trees_in_90_percent_of_held_out_worlds():
    row = evaluate_policies(CFG, {"gradient": gradient_policy(CFG)}, 200, eval_seed=0)["gradient"]
    assert row["success_rate"] >= 0.90, row


def test_three_noise_free_readings_recover_the_source_exactly():
    source = np.array([1.0, 2.0])
    positions = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]])
    ranges = np.linalg.norm(positions - source, axis=-1)  # 2.236, 3.606, 1.414
    estimate, ok = fit_source(jnp.asarray(positions), jnp.asarray(ranges), jnp.ones(3))
    assert bool(ok)
    np.testing.assert_allclose(estimate, source, atol=1e-4)
    # Empty slots (weight 0) are ignored, whatever they hold.
    padded = jnp.concatenate([jnp.asarray(positions), jnp.full((2, 2), 50.0)])
    estimate, ok = fit_source(padded, jnp.concatenate([jnp.asarray(ranges), jnp.ones(2)]), jnp.array([1, 1, 1, 0, 0.0]))
    assert bool(ok)
    np.testing.assert_allclose(estimate, source, atol=1e-4)
    # Readings on one line cannot tell the source from its mirror image.
    line = jnp.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    _, ok = fit_source(line, jnp.linalg.norm(line - jnp.asarray(source), axis=-1), jnp.ones(3))
    assert not bool(ok)


def test_signal_range_inverts_the_sensor_model():
    d = jnp.array([0.0, 1.5, 12.0, 40.0])
    np.testing.assert_allclose(signal_range(signal_strength(d, CFG.signal_gain, CFG.signal_offset), CFG), d, atol=1e-4)


@pytest.mark.float_sensitive
def test_ranging_finds_the_source_in_95_percent_of_held_out_forest_worlds_with_the_ideal_sensor():
    forest = EnvConfig()  # 40 trees; no noise and no attenuation by default
    assert forest.signal_noise_std == 0.0 and forest.los_attenuation == 1.0
    row = evaluate_policies(forest, {"ranging": ranging_policy(forest)}, 200, eval_seed=0)["ranging"]
    assert row["success_rate"] >= 0.95, row
