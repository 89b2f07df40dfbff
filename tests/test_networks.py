"""agents.dqn.networks: the Q-network's shapes and heads."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import pytest

from sourceseek_jax import observation

pytestmark = pytest.mark.float_sensitive


def test_network_shapes_and_dueling(small):
    cfg, net, params = small
    q = net.apply(params, jnp.ones((5, observation.size(cfg.env))) * 0.5)
    chex.assert_shape(q, (5, 7))
    single = net.apply(params, jnp.ones(observation.size(cfg.env)) * 0.5)
    chex.assert_shape(single, (7,))
    duel = dataclasses.replace(net, dueling=True, layer_norm=True)
    p2 = duel.init(jax.random.key(1), jnp.ones((1, observation.size(cfg.env))))
    chex.assert_shape(duel.apply(p2, jnp.ones((3, observation.size(cfg.env)))), (3, 7))
