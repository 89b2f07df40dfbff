"""conditions: each world's draw of the sensing ranges."""

import jax
import numpy as np

from sourceseek_jax.conditions import draw
from sourceseek_jax.config import RANGE_FIELDS, EnvConfig
from sourceseek_jax.env import SourceSeekEnv

RANGES = {
    "signal_noise_std": (0.0, 0.15),
    "los_attenuation": (0.6, 1.0),
    "source_speed_mps": (0.0, 1.2),
    "arena_size_m": (30.0, 100.0),
}


def test_draws_cover_each_range_and_a_pinned_value_is_exact():
    ranged = EnvConfig(**RANGES)
    draws = jax.vmap(lambda k: draw(k, ranged))(jax.random.split(jax.random.key(0), 2000))
    for name, (lo, hi) in RANGES.items():
        values = np.asarray(getattr(draws, name))
        assert values.min() >= lo and values.max() <= hi
        # Uniform: every tenth of the range is drawn, about equally often.
        counts = np.histogram(values, bins=10, range=(lo, hi))[0]
        assert counts.min() > 140, (name, counts)
    pinned = jax.vmap(lambda k: draw(k, EnvConfig(signal_noise_std=0.1)))(jax.random.split(jax.random.key(1), 50))
    assert np.all(np.asarray(pinned.signal_noise_std) == np.float32(0.1))
    assert set(RANGE_FIELDS) == set(RANGES)


def test_each_world_keeps_its_draw_and_worlds_differ():
    env = SourceSeekEnv(EnvConfig(num_trees=0, **RANGES))
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(2), 8))  # op by op costs seconds
    # Each start and source lies inside its own world's arena, the spawn margin in from its walls.
    half = np.asarray(states.conditions.arena_size_m)[:, None] / 2 - 2.0
    assert np.all(np.abs(np.asarray(states.start_pos[:, :2])) <= half + 1e-5)
    assert np.all(np.abs(np.asarray(states.source_pos[:, :2])) <= half + 1e-5)
    after = jax.jit(jax.vmap(env.step))(states, np.zeros(8, np.int32))
    for name in RANGES:
        dealt = np.asarray(getattr(states.conditions, name))
        assert len(np.unique(dealt)) == 8
        np.testing.assert_array_equal(np.asarray(getattr(after.conditions, name)), dealt)


def test_a_noisier_world_reads_a_noisier_signal():
    """The world's own draw drives its sensor: the spread of readings while hovering grows with it."""
    env = SourceSeekEnv(EnvConfig(num_trees=0, signal_noise_std=(0.0, 0.15)))
    hover = 6

    def readings(key):
        state = env.reset(key)

        def body(state, _):
            state = env.step(state, hover)
            return state, state.metrics["signal"]

        _, signals = jax.lax.scan(body, state, None, length=60)
        return state.conditions.signal_noise_std, jax.numpy.std(jax.numpy.log(signals))

    noise, spread = jax.jit(jax.vmap(readings))(jax.random.split(jax.random.key(3), 32))
    noise, spread = np.asarray(noise), np.asarray(spread)
    assert np.corrcoef(noise, spread)[0, 1] > 0.95
    # log(1 + e) is about e: the log readings spread by about the dealt std.
    assert 0.85 < np.polyfit(noise, spread, 1)[0] < 1.15
