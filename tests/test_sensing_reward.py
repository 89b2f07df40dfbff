import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sourceseek_jax.config import EnvConfig
from sourceseek_jax.reward import reward_terms
from sourceseek_jax.sensing import heat_signal, signal_strength

from .conftest import JIT_VARIANTS, make_forest

# Sensor and reward values against hand values, eager and compiled.
pytestmark = pytest.mark.float_sensitive


CFG = EnvConfig()


@JIT_VARIANTS
def test_signal_hand_values(variant):
    f = variant(signal_strength)
    np.testing.assert_allclose(f(jnp.float32(0.0)), 10.0, rtol=1e-6)
    # 1 / (0.1 * 10 + 0.1) = 1 / 1.1 and 1 / (0.1 * 19 + 0.1) = 1 / 2.
    np.testing.assert_allclose(f(jnp.float32(10.0)), 1 / 1.1, rtol=1e-6)
    np.testing.assert_allclose(f(jnp.float32(19.0)), 0.5, rtol=1e-6)
    np.testing.assert_allclose(f(jnp.float32(30.0)), 1 / 3.1, rtol=1e-6)


@JIT_VARIANTS
def test_signal_batched_matches_single(variant):
    d = jnp.array([0.0, 10.0, 2.5, 100.0])
    batched = variant(jax.vmap(signal_strength))(d)
    single = [signal_strength(x) for x in d]
    np.testing.assert_allclose(batched, single, rtol=1e-6)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(0.0, 500.0, allow_nan=False),
    st.floats(1e-3, 100.0, allow_nan=False),
    st.floats(0.01, 10.0),
    st.floats(0.01, 10.0),
)
def test_signal_strictly_decreasing(d, delta, gain, offset):
    near = signal_strength(np.float64(d), gain, offset)
    far = signal_strength(np.float64(d + delta), gain, offset)
    assert far < near


@JIT_VARIANTS
def test_reward_hand_values(variant):
    f = variant(lambda d, g, c: reward_terms(d, g, c, CFG))
    plain = f(jnp.float32(100.0), jnp.bool_(False), jnp.bool_(False))
    np.testing.assert_allclose(plain["distance"], -0.1, rtol=1e-6)
    np.testing.assert_allclose(plain["total"], -0.1, rtol=1e-6)
    goal = f(jnp.float32(1.0), jnp.bool_(True), jnp.bool_(False))
    np.testing.assert_allclose(goal["goal"], 1000.0)
    np.testing.assert_allclose(goal["total"], 1000.0 - 0.001, rtol=1e-7)
    crash = f(jnp.float32(10.0), jnp.bool_(False), jnp.bool_(True))
    np.testing.assert_allclose(crash["collision"], -100.0)
    np.testing.assert_allclose(crash["total"], -100.01, rtol=1e-7)


def test_collision_wins_over_goal():
    both = reward_terms(jnp.float32(1.0), jnp.bool_(True), jnp.bool_(True), CFG)
    assert float(both["goal"]) == 0.0
    assert float(both["collision"]) == -100.0


def test_reward_factors_are_configurable():
    cfg = EnvConfig(reward_distance_factor=0.1, goal_reward=5.0, collision_reward=-7.0)
    terms = reward_terms(jnp.float32(10.0), jnp.bool_(True), jnp.bool_(False), cfg)
    np.testing.assert_allclose(terms["distance"], -1.0, rtol=1e-6)
    assert float(terms["goal"]) == 5.0


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, 100.0), st.booleans(), st.booleans())
def test_reward_terms_sum_to_total(d, goal, crash):
    terms = reward_terms(jnp.float32(d), jnp.bool_(goal), jnp.bool_(crash), CFG)
    np.testing.assert_allclose(
        terms["distance"] + terms["goal"] + terms["collision"], terms["total"], rtol=1e-6, atol=1e-6
    )


def test_heat_signal_terms_and_attenuation():
    drone = jnp.array([0.0, 0.0, 1.0])
    source = jnp.array([19.0, 0.0, 1.0])
    blocking = make_forest([[5.0, 0.0], [5.0, 3.0]], 0.5)
    key = jax.random.key(0)
    clear = heat_signal(drone, source, blocking, CFG, key)
    np.testing.assert_allclose(clear["distance_m"], 19.0, rtol=1e-6)
    np.testing.assert_allclose(clear["signal"], 0.5, rtol=1e-6)  # attenuation is off by default
    assert int(clear["occluders"]) == 1
    cfg = EnvConfig(los_attenuation=0.5)
    shaded = heat_signal(drone, source, blocking, cfg, key)
    np.testing.assert_allclose(shaded["signal"], 0.25, rtol=1e-6)
    np.testing.assert_allclose(shaded["clean"], 0.5, rtol=1e-6)


def test_heat_signal_noise_is_multiplicative_and_keyed():
    cfg = EnvConfig(signal_noise_std=0.1)
    drone, source = jnp.zeros(3), jnp.array([19.0, 0.0, 0.0])
    forest = make_forest(np.zeros((0, 2)), 0.3)
    reads = jnp.stack(
        [heat_signal(drone, source, forest, cfg, k)["signal"] for k in jax.random.split(jax.random.key(1), 400)]
    )
    assert abs(float(reads.mean()) - 0.5) < 0.01
    assert abs(float(reads.std()) - 0.05) < 0.01
    again = heat_signal(drone, source, forest, cfg, jax.random.key(3))["signal"]
    assert float(again) == float(heat_signal(drone, source, forest, cfg, jax.random.key(3))["signal"])


@pytest.mark.parametrize("field,value", [("signal_gain", 0.0), ("los_attenuation", 1.5), ("goal_radius_m", 25.0)])
def test_sensor_and_reward_config_validated(field, value):
    with pytest.raises(ValueError, match=field):
        EnvConfig(**{field: value})
