"""The Q-network (Flax linen), shaped after the seed's DQN.

A convolutional branch reads the depth ring (circular padding along the
azimuth); its features are concatenated with the signal history and the
drone's own state (the seed ``hstack``s the signal after its conv trunk), and
dense layers 512 -> 64 -> 7 give the Q-values (the seed's fc4-fc6).
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from sourceseek_jax.config import NUM_ACTIONS, EnvConfig
from sourceseek_jax.env import observation_layout


class CircularConv(nn.Module):
    """1-D convolution over the azimuth with wrap-around padding."""

    features: int
    kernel: int = 3
    stride: int = 1

    @nn.compact
    def __call__(self, x):  # x: (..., A, C)
        pad = self.kernel // 2
        x = jnp.concatenate([x[..., -pad:, :], x, x[..., :pad, :]], axis=-2) if pad else x
        return nn.Conv(self.features, (self.kernel,), strides=(self.stride,), padding="VALID")(x)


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

    def features(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Splits and scales the observation: (depth ring, flat vector)."""
        cfg = self.env_config
        lay = observation_layout(cfg)
        # log S turns the 1/(a d + c) signal into a smooth function of distance;
        # the differences between consecutive readings carry the gradient.
        signals = jnp.concatenate([obs[..., lay["signal"]], obs[..., lay["signal_history"]]], axis=-1)
        log_s = jnp.log(jnp.maximum(signals, 1e-6))
        change = 10.0 * (log_s[..., :-1] - log_s[..., 1:])
        flat = jnp.concatenate(
            [
                log_s,
                change,
                obs[..., lay["action_history"]],
                obs[..., lay["velocity"]] / cfg.scaling_factor_mps,
                obs[..., lay["altitude"]] / cfg.ceiling_m,
            ],
            axis=-1,
        )
        depth = obs[..., lay["depth"]].reshape(obs.shape[:-1] + (cfg.depth_azimuths, cfg.depth_elevations))
        # A second channel that is 0 beyond 2 m and grows to 1 at contact, so the
        # few centimetres that decide a collision are not a sliver of [0, 1].
        proximity = jnp.maximum(0.0, 1.0 - depth * cfg.depth_max_range_m / 2.0)
        return jnp.concatenate([depth, proximity], axis=-1), flat

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        depth, flat = self.features(obs)
        x = depth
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
