"""agents.baselines: the classical searchers' own logic, and the gradient searcher on held-out worlds."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax import observation
from sourceseek_jax.actions import HORIZONTAL
from sourceseek_jax.agents.baselines import (
    _systematic_resample,
    fit_source,
    gradient_policy,
    particle_filter_policy,
    posterior_mean,
    ranging_policy,
    sensor_log_likelihood,
    signal_range,
)
from sourceseek_jax.config import EnvConfig
from sourceseek_jax.env import SourceSeekEnv
from sourceseek_jax.heldout import eval_keys, evaluate_policies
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
    row = evaluate_policies(CFG, {"gradient": gradient_policy(CFG)}, 200, split="test")["gradient"]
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
def test_ranging_finds_the_source_in_95_percent_of_test_forest_worlds_with_the_ideal_sensor():
    forest = EnvConfig()  # 40 trees; no noise and no attenuation by default
    assert forest.signal_noise_std == 0.0 and forest.los_attenuation == 1.0
    row = evaluate_policies(forest, {"ranging": ranging_policy(forest)}, 200, split="test")["ranging"]
    assert row["success_rate"] >= 0.95, row


def _normal_log_pdf(x, std):
    return -0.5 * (x / std) ** 2 - math.log(std * math.sqrt(2 * math.pi))


def _normal_cdf(x):
    return 0.5 * (1 + math.erf(x / math.sqrt(2)))


def test_sensor_likelihood_hand_values():
    # No attenuation: the log reading is the clean one plus Gaussian noise.
    for residual in (0.0, 0.1, -0.25):
        got = float(sensor_log_likelihood(jnp.log(2.0) + residual, jnp.log(2.0), 0.1, 1.0))
        assert got == pytest.approx(_normal_log_pdf(residual, 0.1), abs=1e-4)
    # Attenuation 0.6: with probability 0.3 trunks dimmed it by u ~ U[0, 3 |log 0.6|].
    span = 3 * -math.log(0.6)
    for residual in (-0.3, 0.3):
        dimmed = (_normal_cdf((residual + span) / 0.1) - _normal_cdf(residual / 0.1)) / span
        want = math.log(0.7 * math.exp(_normal_log_pdf(residual, 0.1)) + 0.3 * dimmed)
        assert float(sensor_log_likelihood(jnp.float32(residual), jnp.float32(0.0), 0.1, 0.6)) == pytest.approx(
            want, abs=1e-4
        )
    # A reading darker than predicted is explained by trunks (over five times as likely); a brighter one is not.
    below, above = (float(sensor_log_likelihood(jnp.float32(r), jnp.float32(0.0), 0.1, 0.6)) for r in (-0.3, 0.3))
    assert below > above + math.log(5)


def test_systematic_resampling_keeps_the_weighted_particles():
    key = jax.random.key(0)
    np.testing.assert_array_equal(_systematic_resample(key, jnp.log(jnp.array([0.0, 0.0, 1.0, 0.0]))), [2, 2, 2, 2])
    np.testing.assert_array_equal(_systematic_resample(key, jnp.zeros(5)), np.arange(5))  # equal weights: each once
    counts = np.bincount(np.asarray(_systematic_resample(key, jnp.log(jnp.array([0.5, 0.25, 0.25, 0.0])))), minlength=4)
    np.testing.assert_array_equal(counts, [2, 1, 1, 0])


def test_the_particle_filter_posterior_collapses_onto_the_source_in_noise_free_worlds():
    env = SourceSeekEnv(CFG)
    policy = particle_filter_policy(CFG)

    @jax.jit
    def fly(key):
        """Flies to the episode's end; the posterior after the first reading and at the end."""
        state, memory = env.reset(key), policy.init(key)
        _, first = policy.act(memory, state.obs, key)

        def body(carry):
            state, memory, t = carry
            action, memory = policy.act(memory, state.obs, jax.random.fold_in(key, t))
            return env.step(state, action), memory, t + 1

        end, memory, _ = jax.lax.while_loop(lambda c: ~(c[0].terminated | c[0].truncated), body, (state, memory, 0))
        source = state.source_pos[:2] - state.start_pos[:2]  # the filter works from the start

        def spread(m):
            return jnp.sqrt(jnp.exp(m.log_weights) @ jnp.sum((m.particles - posterior_mean(m)) ** 2, -1))

        return end.metrics["success"], jnp.linalg.norm(posterior_mean(memory) - source), spread(first), spread(memory)

    for key in eval_keys("test", 1, 6):
        success, error, first, last = (float(x) for x in fly(key))
        assert success == 1.0
        assert first > 8.0  # one reading: a ring at least the 10 m start distance across
        assert error < 1.0 and last < 1.5, (error, last)


@pytest.mark.float_sensitive
@pytest.mark.parametrize("noise,least", [(0.0, 0.95), (0.05, 0.80)])
def test_particle_filter_finds_the_source_in_test_forest_worlds(noise, least):
    forest = EnvConfig(signal_noise_std=noise)  # 40 trees
    row = evaluate_policies(forest, {"pf": particle_filter_policy(forest)}, 200, split="test")["pf"]
    assert row["success_rate"] >= least, row
