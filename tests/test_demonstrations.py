"""agents.dqn.demonstrations: DQfD's large-margin loss, and its term in the DQN loss."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sourceseek_jax.agents.dqn.demonstrations import margin_loss
from sourceseek_jax.agents.dqn.losses import make_loss
from sourceseek_jax.config import Config, EnvConfig, TrainConfig

from .conftest import random_batch


def test_margin_loss_hand_values():
    q = jnp.array([[1.0, 3.0, 2.0], [5.0, 0.0, 4.95], [0.0, 0.0, 0.0]])
    demo = jnp.array([0, 0, 2])
    # Row 0: the demonstrator's 1 trails action 1's 3 (+0.5): 3.5 - 1.  Row 1: it leads 4.95 by only
    # 0.05, less than the margin: 4.95 + 0.5 - 5.  Row 2: a tie costs the margin.
    np.testing.assert_allclose(margin_loss(q, demo, 0.5), [2.5, 0.45, 0.5], rtol=1e-6)
    # With no margin it is how far the best action leads the demonstrator's: 0 where that is its own.
    np.testing.assert_allclose(margin_loss(q, demo, 0.0), [2.0, 0.0, 0.0], atol=1e-7)
    # Batched over leading axes as the sequence loss uses it.
    np.testing.assert_allclose(margin_loss(q[None], demo[None], 0.5)[0], [2.5, 0.45, 0.5], rtol=1e-6)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-50.0, 50.0), min_size=4, max_size=4),
    st.integers(0, 3),
    st.floats(0.0, 2.0),
)
def test_margin_loss_is_zero_exactly_where_the_demonstrator_leads_by_the_margin(values, demo, margin):
    q = jnp.asarray(values, jnp.float32)
    got = float(margin_loss(q, jnp.int32(demo), margin))
    lead = values[demo] - max(v for i, v in enumerate(values) if i != demo)  # its lead over the best other
    assert got >= 0.0
    np.testing.assert_allclose(got, max(0.0, margin - lead), rtol=1e-5, atol=1e-4)


def test_the_dqn_loss_adds_the_weighted_margin_term_on_the_guides_actions(small):
    cfg, net, params = small
    weight, margin = 0.7, 0.3
    train = dataclasses.replace(cfg.train, demo_weight=weight, demo_margin=margin)
    batch = random_batch(cfg.env, 7, weight=jnp.ones(16).at[10:].set(0.0), discount=jnp.full(16, 0.97))
    obs = batch.obs
    demo = jnp.arange(16) % 7  # a made-up guide: a different action in each row

    def guide_actions(o):
        assert o.shape == obs.shape  # labels the learned observations, not the bootstrap ones
        return demo

    def by_hand(p):
        q = net.apply(p, batch.obs)
        td = make_loss(dataclasses.replace(train, demo_weight=0.0), net)(p, params, batch)[0]
        lead = q[jnp.arange(16), demo] - jnp.max(jnp.where(jax.nn.one_hot(demo, 7) > 0, -jnp.inf, q), axis=-1)
        hinge = jnp.maximum(0.0, margin - lead)
        return td + weight * jnp.sum(batch.weight * hinge) / jnp.sum(batch.weight)

    # Compiled: op by op, the two gradients take seconds.
    (got, _), grads = jax.jit(jax.value_and_grad(make_loss(train, net, guide_actions), has_aux=True))(
        params, params, batch
    )
    want, want_grads = jax.jit(jax.value_and_grad(by_hand))(params)
    np.testing.assert_allclose(got, want, rtol=1e-5)
    assert float(optax.tree.norm(grads)) > 0
    for g, w in zip(jax.tree.leaves(grads), jax.tree.leaves(want_grads), strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-4, atol=1e-6)
    with pytest.raises(ValueError, match="demo_weight need guide_actions"):
        make_loss(train, net)


def test_demonstrations_need_the_onboard_filter():
    with pytest.raises(ValueError, match="^demo_weight must be 0 without the onboard filter"):
        Config(train=TrainConfig(demo_weight=1.0))
    with pytest.raises(ValueError, match="^demo_weight must be >= 0"):
        TrainConfig(demo_weight=-1.0)
    assert Config(env=EnvConfig(belief_particles=16), train=TrainConfig(demo_weight=1.0)).train.demo_weight == 1.0
