"""The Q-network (Flax linen), shaped after the seed's DQN, and its greedy policy.

A convolutional branch reads the depth ring (circular padding along the
azimuth); its features are concatenated with the flat terms of the
observation (``observation.network_inputs``: the signal history and the
drone's own state; the seed ``hstack``s the signal after its conv trunk), and
dense layers 512 -> 64 -> 7 give the Q-values (the seed's fc4-fc6).  Every
greedy choice (acting, the TD target's bootstrap action, the policy) maximises
``preferences``: the Q-values plus an optional bonus on the guide's heading
(``sourceseek_jax.guide``, ``TrainConfig.guide_bonus``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import flax.linen as nn
import jax
import jax.numpy as jnp

from sourceseek_jax import guide, observation
from sourceseek_jax.actions import NUM_ACTIONS
from sourceseek_jax.agents.policy import FunctionPolicy, memoryless
from sourceseek_jax.config import NETWORKS, Config, EnvConfig


class _Taps(nn.Module):
    """A 1-D "VALID" convolution as one matrix product: each output's ``kernel`` input windows side by side.

    Holds the parameters ``nn.Conv`` holds (``kernel`` (K, C, F), ``bias`` (F,), the same initializers), so
    checkpoints of either load in the other.  On CPU, XLA runs a small convolution and its two gradient
    convolutions through a slow path: as matrix products the network's update took about 6 ms less of a
    36 ms training iteration (docs/tuning.md).
    """

    features: int
    kernel: int
    stride: int

    @nn.compact
    def __call__(self, x):  # x: (..., A, C)
        weights = self.param("kernel", nn.initializers.lecun_normal(), (self.kernel, x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        outputs = (x.shape[-2] - self.kernel) // self.stride + 1
        end = self.stride * (outputs - 1) + 1
        windows = jnp.concatenate([x[..., k : k + end : self.stride, :] for k in range(self.kernel)], axis=-1)
        return windows @ weights.reshape(-1, self.features) + bias


class CircularConv(nn.Module):
    """1-D convolution over the azimuth with wrap-around padding."""

    features: int
    kernel: int = 3
    stride: int = 1

    @nn.compact
    def __call__(self, x):  # x: (..., A, C)
        pad = self.kernel // 2
        x = jnp.concatenate([x[..., -pad:, :], x, x[..., :pad, :]], axis=-2) if pad else x
        return _Taps(self.features, self.kernel, self.stride, name="Conv_0")(x)


class QNetwork(nn.Module):
    """Q-values of the seven actions from one observation vector (or a batch).

    Attributes:
      env_config: gives the observation layout and scales.
      conv_features: channels of the three conv layers (seed: 64, 128, 64).
      hidden: widths of the dense layers after the concatenation (seed: 512, 64).
      dueling: split the head into value and advantage streams.
      layer_norm: layer norm after each dense layer.
    """

    env_config: EnvConfig
    conv_features: Sequence[int] = (16, 32, 16)
    hidden: Sequence[int] = (512, 64)
    dueling: bool = False
    layer_norm: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x, flat = observation.network_inputs(self.env_config, obs)
        for i, channels in enumerate(self.conv_features):
            x = nn.relu(CircularConv(channels, stride=2 if i < 2 else 1)(x))
        x = jnp.concatenate([x.reshape(x.shape[:-2] + (-1,)), flat], axis=-1)
        for width in self.hidden:
            x = nn.Dense(width)(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
            x = nn.relu(x)
        if self.dueling:
            value = nn.Dense(1)(x)
            advantage = nn.Dense(NUM_ACTIONS)(x)
            return value + advantage - advantage.mean(axis=-1, keepdims=True)
        return nn.Dense(NUM_ACTIONS)(x)


class Network(Protocol):
    """What the learner needs of a Q-network (a Flax module is one): nothing of its insides."""

    def init(self, key: jax.Array, obs: jax.Array) -> Any:
        """Parameters for observations shaped like ``obs`` (..., size)."""

    def apply(self, params: Any, obs: jax.Array) -> jax.Array:
        """(..., 7) Q-values of ``obs`` (..., size)."""


def make_network(config: Config) -> Network:
    """The Q-network ``config.train.network`` names in ``config.NETWORKS``, built for ``config``.

    Raises:
      ValueError: a name with no entry, or an entry that does not import.
    """
    name = config.train.network
    if name not in NETWORKS:
        raise ValueError(f"network must be one of {', '.join(NETWORKS)}, got {name!r}")
    module, _, function = NETWORKS[name].partition(":")
    try:
        make = getattr(importlib.import_module(module), function)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"network {name!r}: cannot import {NETWORKS[name]} ({err})") from None
    return make(config)


def make_mlp(config: Config) -> QNetwork:
    """The ``mlp`` network: ``QNetwork`` with the config's conv, dense, dueling and layer-norm fields."""
    t = config.train
    return QNetwork(
        env_config=config.env,
        conv_features=t.conv_features,
        hidden=t.hidden,
        dueling=t.dueling,
        layer_norm=t.layer_norm,
    )


def preferences(q: jax.Array, guide_actions: jax.Array | None, bonus: float) -> jax.Array:
    """What every greedy choice maximises: the Q-values ``q`` (..., A) plus ``bonus`` on the guide's action
    of each observation (``guide_actions`` (...), ``guide.actions``; unused when ``bonus`` is 0).

    The bonus only picks actions (acting, validating, evaluating, and the
    bootstrap action of the TD target): the network learns and reports
    Q-values without it, so the agent leaves the guide's heading where it has
    learned that another action is worth more than the bonus.  With
    ``bonus`` 0 this is ``q`` itself.
    """
    return q + guide.bonus(guide_actions, bonus) if bonus else q


def make_policy(
    network: Network, params, guide_bonus: float = 0.0, guide_actions: Callable | None = None
) -> FunctionPolicy:
    """The greedy agent as a policy: the action of the largest Q-value, with ``guide_bonus`` on the guide's
    action (``guide_actions(obs)``, ``preferences``; ``TrainConfig.guide_bonus``)."""

    def act(obs, key):
        heading = guide_actions(obs) if guide_bonus else None
        return jnp.argmax(preferences(network.apply(params, obs), heading, guide_bonus)).astype(jnp.int32)

    return memoryless(act)
