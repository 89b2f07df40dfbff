"""The sensing conditions one world is dealt at reset.

Each field of ``EnvConfig`` named in ``RANGE_FIELDS`` is a range ``(min,
max)``; every world draws its own value uniformly from it when it resets and
keeps it for the episode.  A range whose ends are equal pins the value, so
``--signal-noise-std 0.1`` means exactly 0.1 in every world.  The drone never
observes what it was dealt.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from sourceseek_jax.config import RANGE_FIELDS, EnvConfig


@struct.dataclass
class Conditions:
    """One world's draw of every range field (each a () float32)."""

    signal_noise_std: jax.Array
    los_attenuation: jax.Array
    source_speed_mps: jax.Array
    arena_size_m: jax.Array


def draw(key: jax.Array, config: EnvConfig) -> Conditions:
    """Each range field drawn uniformly from its (min, max); a pinned one is its value exactly."""
    keys = jax.random.split(key, len(RANGE_FIELDS))
    values = {}
    for k, name in zip(keys, RANGE_FIELDS, strict=True):
        lo, hi = getattr(config, name)
        values[name] = jnp.float32(lo) + jnp.float32(hi - lo) * jax.random.uniform(k, ())
    return Conditions(**values)
