"""The sensing conditions one world is dealt at reset.

Each field of ``EnvConfig`` named in ``RANGE_FIELDS`` is a range ``(min,
max)``; every world draws its own value uniformly from it when it resets and
keeps it for the episode; so does each of ``DETECTION_FIELDS`` where the
sensor reports detections (``None`` otherwise, so a range world draws what it
always drew).  A range whose ends are equal pins the value, so
``--signal-noise-std 0.1`` means exactly 0.1 in every world.  The drone never
observes what it was dealt.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from sourceseek_jax.config import DETECTION_FIELDS, RANGE_FIELDS, EnvConfig


@struct.dataclass
class Conditions:
    """One world's draw of every range field (each a () float32); the detection fields None with a range sensor."""

    signal_noise_std: jax.Array
    los_attenuation: jax.Array
    source_speed_mps: jax.Array
    arena_size_m: jax.Array
    detect_p0: jax.Array | None = None
    detect_length_m: jax.Array | None = None
    false_alarm_rate: jax.Array | None = None


def drawn_fields(config: EnvConfig) -> tuple[str, ...]:
    """The range fields a world of ``config`` draws."""
    return RANGE_FIELDS + (DETECTION_FIELDS if config.detects else ())


def _uniform(keys: jax.Array, names: tuple[str, ...], config: EnvConfig) -> dict[str, jax.Array]:
    values = {}
    for k, name in zip(keys, names, strict=True):
        lo, hi = getattr(config, name)
        values[name] = jnp.float32(lo) + jnp.float32(hi - lo) * jax.random.uniform(k, ())
    return values


def draw(key: jax.Array, config: EnvConfig) -> Conditions:
    """Each range field drawn uniformly from its (min, max), each from its own key of one split (the
    detection fields' come last, so the others are a range world's); a pinned one is its value exactly."""
    names = drawn_fields(config)
    return Conditions(**_uniform(jax.random.split(key, len(names)), names, config))
