import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax import replay as replay_lib
from sourceseek_jax.config import Config, EnvConfig, TrainConfig, seed_config
from sourceseek_jax.dqn import (
    epsilon,
    learning_rate_schedule,
    make_act,
    make_network,
    make_optimizer,
    make_update_step,
    soft_update,
    td_targets,
)

from .conftest import JIT_VARIANTS

# Schedules, targets and network outputs compared across eager and compiled code.
pytestmark = pytest.mark.float_sensitive


@JIT_VARIANTS
def test_epsilon_follows_seed_equation(variant):
    f = variant(lambda i: epsilon(i, 0.9, 0.3, 10000.0))
    for step in (0, 1, 999, 5998, 5999, 6000, 20000):
        assert float(f(jnp.int32(step))) == pytest.approx(max(0.3, 0.9 - (step + 1) / 10000), abs=1e-6)


def test_learning_rate_steps_down_every_70_epochs_in_the_seed_preset():
    cfg = seed_config().train
    per_epoch = cfg.iterations_per_epoch * cfg.updates_per_iteration
    lr = learning_rate_schedule(cfg)
    assert float(lr(0)) == pytest.approx(1e-3)
    assert float(lr(70 * per_epoch - 1)) == pytest.approx(1e-3)
    assert float(lr(70 * per_epoch)) == pytest.approx(1e-4)
    assert float(lr(140 * per_epoch)) == pytest.approx(1e-5)


def test_seed_preset_matches_the_report():
    t = seed_config().train
    assert (t.eps_max, t.eps_min, t.eps_stop_decay) == (0.9, 0.3, 10000.0)
    assert (t.learning_rate, t.lr_decay, t.lr_decay_epochs, t.epochs) == (1e-3, 0.1, 70, 300)
    assert t.target_update_period == 10
    e = seed_config().env
    assert (e.reward_distance_factor, e.signal_gain, e.goal_reward, e.collision_reward) == (0.001, 0.1, 1000.0, -100.0)


@JIT_VARIANTS
def test_td_targets_hand_values(variant):
    reward = jnp.array([1.0, 2.0])
    discount = jnp.array([0.9, 0.0])
    q_target = jnp.array([[1.0, 3.0], [5.0, 0.0]])
    q_online = jnp.array([[2.0, 1.0], [0.0, 1.0]])
    f = variant(td_targets, static_argnums=4) if variant is jax.jit else td_targets
    np.testing.assert_allclose(f(reward, discount, q_target, q_online, True), [1.9, 2.0], rtol=1e-6)
    np.testing.assert_allclose(f(reward, discount, q_target, q_online, False), [3.7, 2.0], rtol=1e-6)


def test_soft_update_hand_values():
    target, online = {"w": jnp.array([0.0, 10.0])}, {"w": jnp.array([10.0, 0.0])}
    np.testing.assert_allclose(soft_update(target, online, 0.1)["w"], [1.0, 9.0], rtol=1e-6)
    np.testing.assert_allclose(soft_update(target, online, 1.0)["w"], [10.0, 0.0])


@pytest.fixture(scope="module")
def small():
    cfg = Config(env=EnvConfig(num_envs=8), train=TrainConfig(batch_size=16, target_update_period=3, target_tau=1.0))
    net = make_network(cfg)
    obs = jnp.zeros((1, cfg.env.obs_size)).at[:, 0].set(0.5)
    params = net.init(jax.random.key(0), obs)
    return cfg, net, params


def test_network_shapes_and_dueling(small):
    cfg, net, params = small
    q = net.apply(params, jnp.ones((5, cfg.env.obs_size)) * 0.5)
    chex.assert_shape(q, (5, 7))
    single = net.apply(params, jnp.ones(cfg.env.obs_size) * 0.5)
    chex.assert_shape(single, (7,))
    duel = dataclasses.replace(net, dueling=True, layer_norm=True)
    p2 = duel.init(jax.random.key(1), jnp.ones((1, cfg.env.obs_size)))
    chex.assert_shape(duel.apply(p2, jnp.ones((3, cfg.env.obs_size))), (3, 7))


def test_act_is_greedy_at_eps_0_and_uniform_at_eps_1(small):
    cfg, net, params = small
    act = jax.jit(make_act(net))
    obs = jax.random.uniform(jax.random.key(2), (4000, cfg.env.obs_size), minval=0.1)
    greedy = act(params, obs, jax.random.key(3), 0.0)
    np.testing.assert_array_equal(greedy, jnp.argmax(net.apply(params, obs), -1))
    random = act(params, obs, jax.random.key(3), 1.0)
    counts = np.bincount(np.asarray(random), minlength=7)
    assert counts.min() > 4000 / 7 * 0.8


def test_target_network_updates_every_period(small):
    cfg, net, params = small
    opt = make_optimizer(cfg.train)
    update = jax.jit(make_update_step(cfg.train, net, opt))
    from sourceseek_jax.dqn import TrainState

    state = TrainState(params=params, target_params=params, opt_state=opt.init(params), updates=jnp.int32(0))
    obs = jax.random.uniform(jax.random.key(4), (16, cfg.env.obs_size), minval=0.1)
    batch = replay_lib.Batch(
        obs=obs,
        action=jnp.arange(16) % 7,
        reward=jnp.ones(16),
        discount=jnp.full(16, 0.9),
        next_obs=obs[::-1],
        weight=jnp.ones(16),
    )
    leaf = lambda p: np.asarray(jax.tree.leaves(p)[0])  # noqa: E731
    for i in range(1, 7):
        state, metrics = update(state, batch)
        assert np.isfinite(float(metrics["loss"]))
        same = np.array_equal(leaf(state.target_params), leaf(state.params))
        assert same == (i % 3 == 0), f"update {i}"
    assert not np.array_equal(leaf(state.params), leaf(params))


def test_loss_ignores_zero_weight_samples(small):
    cfg, net, params = small
    opt = make_optimizer(cfg.train)
    from sourceseek_jax.dqn import TrainState

    update = jax.jit(make_update_step(cfg.train, net, opt))  # the program the test above compiles
    state = TrainState(params=params, target_params=params, opt_state=opt.init(params), updates=jnp.int32(0))
    obs = jax.random.uniform(jax.random.key(5), (16, cfg.env.obs_size), minval=0.1)
    base = replay_lib.Batch(
        obs=obs,
        action=jnp.zeros(16, jnp.int32),
        reward=jnp.ones(16),
        discount=jnp.zeros(16),
        next_obs=obs,
        weight=jnp.ones(16).at[8:].set(0.0),
    )
    noisy = base.replace(reward=base.reward.at[8:].set(1e6))
    _, m1 = update(state, base)
    _, m2 = update(state, noisy)
    assert float(m1["loss"]) == pytest.approx(float(m2["loss"]))


def test_learning_reward_hand_values():
    from types import SimpleNamespace

    from sourceseek_jax.dqn import learning_reward

    cfg = TrainConfig(
        reward_scale=0.01,
        distance_shaping=0.1,
        gamma=0.99,
        collision_weight=4.0,
        clearance_shaping=0.0,
        clearance_penalty=0.0,
    )
    before = SimpleNamespace(distance_m=jnp.float32(10.0))
    flying = SimpleNamespace(reward=jnp.float32(-0.009), metrics={"distance_m": 9.0, "reward_collision": 0.0})
    expected = 0.01 * -0.009 + 0.1 * (10.0 - 0.99 * 9.0)
    assert float(learning_reward(cfg, before, flying)) == pytest.approx(expected, rel=1e-5)
    crash = SimpleNamespace(reward=jnp.float32(-100.01), metrics={"distance_m": 10.0, "reward_collision": -100.0})
    expected = 0.01 * (-100.01 + 3 * -100.0) + 0.1 * (10.0 - 0.99 * 10.0)
    assert float(learning_reward(cfg, before, crash)) == pytest.approx(expected, rel=1e-5)


def test_clearance_shaping_hand_values():
    from types import SimpleNamespace

    from sourceseek_jax.dqn import learning_reward

    cfg = TrainConfig(
        reward_scale=0.01,
        distance_shaping=0.0,
        gamma=0.9,
        clearance_shaping=2.0,
        clearance_penalty=0.0,
        clearance_margin_m=1.0,
    )

    def step(c_before, c_after):
        before = SimpleNamespace(distance_m=jnp.float32(5.0), clearance_m=jnp.float32(c_before))
        after = SimpleNamespace(
            reward=jnp.float32(0.0), metrics={"distance_m": 5.0, "reward_collision": 0.0, "clearance_m": c_after}
        )
        return float(learning_reward(cfg, before, after))

    # Outside the margin on both ends: nothing.
    assert step(3.0, 2.0) == pytest.approx(0.0)
    # From 1.2 m to 0.6 m: Phi goes 0 -> -2 * 0.4, F = 0.9 * -0.8 - 0.
    assert step(1.2, 0.6) == pytest.approx(-0.72)
    # Back out from 0.6 m to 1.5 m earns it back (less the discount on the way in).
    assert step(0.6, 1.5) == pytest.approx(0.8)
    # A crash (negative clearance) costs at most the whole margin: Phi = -2 * 1.
    assert step(0.2, -0.3) == pytest.approx(0.9 * -2.0 + 2.0 * 0.8)
    # The penalty charges the step's end alone: 0.5 * 0.4 m short.
    penalised = TrainConfig(
        reward_scale=0.01,
        distance_shaping=0.0,
        gamma=0.9,
        clearance_shaping=0.0,
        clearance_penalty=0.5,
        clearance_margin_m=1.0,
    )
    before = SimpleNamespace(distance_m=jnp.float32(5.0), clearance_m=jnp.float32(3.0))
    after = SimpleNamespace(
        reward=jnp.float32(0.0), metrics={"distance_m": 5.0, "reward_collision": 0.0, "clearance_m": 0.6}
    )
    assert float(learning_reward(penalised, before, after)) == pytest.approx(-0.2)
    after.metrics["clearance_m"] = -1.0  # at most the whole margin
    assert float(learning_reward(penalised, before, after)) == pytest.approx(-0.5)
    # Both off (the seed preset), clearance is not even read.
    plain = TrainConfig(reward_scale=0.01, distance_shaping=0.0, clearance_shaping=0.0, clearance_penalty=0.0)
    before = SimpleNamespace(distance_m=jnp.float32(5.0))
    after = SimpleNamespace(reward=jnp.float32(0.0), metrics={"distance_m": 5.0, "reward_collision": 0.0})
    assert float(learning_reward(plain, before, after)) == 0.0
