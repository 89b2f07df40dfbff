"""The heat sensor: a pure function of the drone-source geometry.

Two forms (``EnvConfig.sensor``): ``range``, a signal that falls with distance
and tells it at every distance (seed eq. 4-5), and ``detections``, a thermal
detector that picks the person out only near them and in line of sight, with
false alarms (``detection_probability``).  Both report the reading as the term
``signal``: the signal, or 1 for a detection and 0 for none.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sourceseek_jax.conditions import Conditions
from sourceseek_jax.config import EnvConfig
from sourceseek_jax.forest import Forest, occluding_trunks


def signal_strength(distance_m: jax.Array, gain: float = 0.1, offset: float = 0.1) -> jax.Array:
    """Seed eq. 4: S = 1 / (gain * d + offset).

    Args:
      distance_m: distance drone to source, any shape.
      gain: a2 of seed eq. 5.
      offset: the constant of eq. 4.

    Returns:
      Signal strength, same shape.
    """
    return 1.0 / (gain * distance_m + offset)


def signal_range(signal: jax.Array, config: EnvConfig) -> jax.Array:
    """The distance the ideal sensor's reading implies: S = 1 / (a2 d + c) solved for d (>= 0)."""
    return jnp.maximum((1.0 / jnp.maximum(signal, 1e-9) - config.signal_offset) / config.signal_gain, 0.0)


def horizontal_range(distance: jax.Array, altitude: jax.Array, config: EnvConfig) -> jax.Array:
    """The horizontal part of a drone-to-source ``distance`` at ``altitude`` (the source at ``source_height_m``)."""
    return jnp.sqrt(jnp.maximum(distance**2 - (altitude - config.source_height_m) ** 2, 0.0))


def detection_probability(distance_m: jax.Array, p0, length_m) -> jax.Array:
    """The chance that the person at ``distance_m`` in line of sight is detected: ``p0 exp(-d / length_m)``.

    The exponential is the detection function of search theory's inverse-cube and
    exponential laws at the ranges a canopy leaves (Koopman 1980): ``p0`` is the
    chance at the person, ``length_m`` the distance over which it falls by e.
    """
    return p0 * jnp.exp(-distance_m / length_m)


def detection_chance(close: jax.Array, visible: jax.Array, false_alarm_rate) -> jax.Array:
    """The chance of a reading of 1: a detection of the person in sight (``close``, from
    ``detection_probability``; 0 where not ``visible``) or, failing that, a false alarm."""
    seen = jnp.where(visible, close, 0.0)
    return seen + (1.0 - seen) * false_alarm_rate


def heat_signal(
    drone_pos: jax.Array,
    source_pos: jax.Array,
    forest: Forest,
    config: EnvConfig,
    conditions: Conditions,
    key: jax.Array,
) -> dict[str, jax.Array]:
    """What the heat sensor reads, as named terms.

    Args:
      drone_pos: (3,) metres.
      source_pos: (3,) metres.
      forest: trunks that may attenuate the line of sight.
      config: sensor settings (gain, offset).
      conditions: the world's noise std and attenuation per trunk.
      key: PRNG key for the multiplicative noise.

    Returns:
      ``distance_m``, ``clean`` (eq. 4), ``occluders`` (trunks crossed) and
      ``signal`` (what the drone observes); with detections (``detections``),
      ``chance`` (of a 1) instead of ``clean``, and ``signal`` 1 or 0.
    """
    if config.detects:
        return detections(drone_pos, source_pos, forest, conditions, key)
    distance = jnp.linalg.norm(drone_pos - source_pos)
    clean = signal_strength(distance, config.signal_gain, config.signal_offset)
    occluders = occluding_trunks(drone_pos, source_pos, forest)
    signal = clean * jnp.power(conditions.los_attenuation, occluders.astype(jnp.float32))
    noise = 1.0 + conditions.signal_noise_std * jax.random.normal(key, ())
    signal = signal * jnp.maximum(noise, 0.0)
    return {"distance_m": distance, "clean": clean, "occluders": occluders, "signal": signal}


def detections(
    drone_pos: jax.Array, source_pos: jax.Array, forest: Forest, conditions: Conditions, key: jax.Array
) -> dict[str, jax.Array]:
    """The ``detections`` sensor's reading, as ``heat_signal``'s terms: a trunk on the line of sight
    hides the person; the world's ``detect_p0``, ``detect_length_m`` and ``false_alarm_rate`` set the chance."""
    distance = jnp.linalg.norm(drone_pos - source_pos)
    occluders = occluding_trunks(drone_pos, source_pos, forest)
    close = detection_probability(distance, conditions.detect_p0, conditions.detect_length_m)
    chance = detection_chance(close, occluders == 0, conditions.false_alarm_rate)
    signal = (jax.random.uniform(key, ()) < chance).astype(jnp.float32)
    return {"distance_m": distance, "chance": chance, "occluders": occluders, "signal": signal}
