"""The observation, declared once: an ordered list of terms.

Each ``Term`` says its name, its size, how the env computes it from what the
drone senses (``Readings``), what it means, and how the Q-network reads it.
Everything else is derived from ``TERMS``:

* ``size`` and ``layout`` (the named slices of the observation vector);
* ``observe``, the env's observe step;
* ``network_inputs``, the network's input split (the depth ring for the
  convolution, the rest as one flat vector);
* ``markdown_table``, the table in the README (a test keeps it true).

Adding a term is one entry here.  A term without ``encode`` reaches the
network as it is; there is no way to leave one out by accident.  Nothing in
the observation gives away the source position.  ``python -m
sourceseek_jax.observation`` prints the table.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from sourceseek_jax import steering
from sourceseek_jax.actions import HORIZONTAL, NUM_ACTIONS
from sourceseek_jax.belief import MAP_CELLS
from sourceseek_jax.config import EnvConfig


class Readings(NamedTuple):
    """What one drone knows after a step, before it is laid out as the observation."""

    pos: jax.Array  # (3,) world frame, m
    velocity: jax.Array  # (3,) world frame, m/s
    signal: jax.Array  # () heat signal now
    signal_history: jax.Array  # (H,) previous signals, newest first
    action_history: jax.Array  # (H,) int32 previous actions, newest first, -1 before the first
    depth_m: jax.Array  # (A E,) range to a trunk or the ground per ray or sector, m
    belief_offset: jax.Array  # (2,) from the drone to the onboard filter's estimate of the source, m; (0,) when off
    belief_spread: jax.Array  # (2,) the filter's std along x and y, m; (0,) when off
    probe_gains: jax.Array  # (4,) belief.probe_gains with belief_steering; (0,) otherwise
    arena_size_m: jax.Array  # () side of the search area, m
    belief_map: jax.Array  # (belief.MAP_CELLS,) the filter's weight per cell of belief.polar_map; (0,) when off


@dataclasses.dataclass(frozen=True)
class Term:
    """One named slice of the observation vector.

    Attributes:
      name: the slice's name in ``layout``.
      size: its length for a config.
      value: computes it from the readings, shape (size,).
      doc: what it holds (the table's last column).
      size_doc: its size in words (the table's middle column).
      encode: how the network reads it, from the batch of every term's
        slice (``parts[name]``, shape (..., size)); None passes it through.
      ring: the network reads it with the circular convolution over azimuth
        (``encode`` then gives (..., A, channels)); otherwise it joins the
        flat vector.
    """

    name: str
    size: Callable[[EnvConfig], int]
    value: Callable[[Readings, EnvConfig], jax.Array]
    doc: str
    size_doc: str
    encode: Callable[[dict[str, jax.Array], EnvConfig], jax.Array] | None = None
    ring: bool = False


def log_signal(s: jax.Array) -> jax.Array:
    """log S, floored so a zero reading stays finite."""
    # log S turns the 1/(a d + c) signal into a smooth function of distance.
    return jnp.log(jnp.maximum(s, 1e-6))


def _encode_reading(s: jax.Array, cfg: EnvConfig) -> jax.Array:
    """A reading as the network reads it: the log signal, or a detection's 1 or 0 as it is."""
    return s if cfg.detects else log_signal(s)


def _encode_signal_history(parts: dict, cfg: EnvConfig) -> jax.Array:
    # The differences between consecutive (log) readings carry the gradient; with detections, a hit's
    # start and end.
    log_s = _encode_reading(jnp.concatenate([parts["signal"], parts["signal_history"]], axis=-1), cfg)
    scale = 1.0 if cfg.detects else 10.0
    return jnp.concatenate([log_s[..., 1:], scale * (log_s[..., :-1] - log_s[..., 1:])], axis=-1)


def _encode_position(parts: dict, cfg: EnvConfig) -> jax.Array:
    # Where the walls are: the position as a share of the half side, and that half side.
    half = parts["position"][..., 2:]
    return jnp.concatenate([parts["position"][..., :2] / half, half / 50.0], axis=-1)


def _encode_belief_offset(parts: dict, cfg: EnvConfig) -> jax.Array:
    # The bearing as a unit vector, and the range on a log scale.
    offset = parts["belief_offset"]
    far = jnp.linalg.norm(offset, axis=-1, keepdims=True)
    return jnp.concatenate([offset / jnp.maximum(far, 0.5), jnp.log1p(far) / 3], axis=-1)


def _encode_probe_gains(parts: dict, cfg: EnvConfig) -> jax.Array:
    # What a reading ahead on each heading would tell, and the guide's action that weighs it.
    slot = steering.guide_slot(parts["belief_offset"], parts["probe_gains"], parts["depth"], cfg)
    return jnp.concatenate([parts["probe_gains"], jax.nn.one_hot(slot, len(HORIZONTAL))], axis=-1)


def _encode_depth(parts: dict, cfg: EnvConfig) -> jax.Array:
    depth = parts["depth"]
    depth = depth.reshape(depth.shape[:-1] + (cfg.depth_azimuths, cfg.depth_elevations))
    # A second channel that is 0 beyond 2 m and grows to 1 at contact, so the
    # few centimetres that decide a collision are not a sliver of [0, 1].
    proximity = jnp.maximum(0.0, 1.0 - depth * cfg.depth_max_range_m / 2.0)
    return jnp.concatenate([depth, proximity], axis=-1)


TERMS: tuple[Term, ...] = (
    Term(
        "signal",
        lambda cfg: 1,
        lambda r, cfg: r.signal[None],
        "heat signal now; with `sensor` detections, 1 for a detection and 0 for none",
        "1",
        encode=lambda parts, cfg: _encode_reading(parts["signal"], cfg),
    ),
    Term(
        "signal_history",
        lambda cfg: cfg.history_length,
        lambda r, cfg: r.signal_history,
        "the H previous signals, newest first",
        "H",
        encode=_encode_signal_history,
    ),
    Term(
        "action_history",
        lambda cfg: cfg.history_length * NUM_ACTIONS,
        lambda r, cfg: jax.nn.one_hot(r.action_history, NUM_ACTIONS).reshape(-1),  # -1 gives zeros
        "one-hot of the last H actions, newest first",
        "7 H",
    ),
    Term(
        "velocity",
        lambda cfg: 3,
        lambda r, cfg: r.velocity,
        "drone velocity, world frame, m/s",
        "3",
        encode=lambda parts, cfg: parts["velocity"] / cfg.scaling_factor_mps,
    ),
    Term(
        "altitude",
        lambda cfg: 1,
        lambda r, cfg: r.pos[2:3],
        "height above the ground, m",
        "1",
        encode=lambda parts, cfg: parts["altitude"] / cfg.ceiling_m,
    ),
    Term(
        "position",
        lambda cfg: 3 if cfg.observe_position else 0,
        lambda r, cfg: jnp.concatenate([r.pos[:2], r.arena_size_m[None] / 2]) if cfg.observe_position else r.pos[:0],
        "horizontal position in the search area (GPS) from its centre, and the area's half side, m; "
        "with `observe_position`",
        "3 or 0",
        encode=_encode_position,
    ),
    Term(
        "belief_offset",
        lambda cfg: 2 if cfg.belief_particles else 0,
        lambda r, cfg: r.belief_offset,
        "the onboard particle filter's offset from the drone to its estimate of the source, m; "
        "with `belief_particles` > 0",
        "2 or 0",
        encode=_encode_belief_offset,
    ),
    Term(
        "belief_spread",
        lambda cfg: 2 if cfg.belief_particles else 0,
        lambda r, cfg: r.belief_spread,
        "the filter's std along x and y, m; with `belief_particles` > 0",
        "2 or 0",
        # The spread on a log scale.
        encode=lambda parts, cfg: jnp.log1p(parts["belief_spread"]) / 3,
    ),
    Term(
        "probe_gains",
        lambda cfg: 4 if cfg.belief_particles and cfg.belief_steering else 0,
        lambda r, cfg: r.probe_gains,
        "how much a reading ahead on each horizontal heading would tell the filter's hypotheses apart, 0 to 1 "
        "(range: 4 m ahead; detections: infotaxis's score of the next step, one step length ahead); with "
        "`belief_steering`. The network also "
        "reads the guide's action (`sourceseek_jax.guide`): the free horizontal heading that weighs this against "
        "closing the offset (with detections, the best score)",
        "4 or 0",
        encode=_encode_probe_gains,
    ),
    Term(
        "belief_map",
        lambda cfg: MAP_CELLS if cfg.belief_map else 0,
        lambda r, cfg: r.belief_map,
        "the onboard filter's weight in each cell of a log-polar grid centred on the drone, aligned with "
        "the world: 8 sectors of 45 degrees from +x, each of 6 rings out to 4, 8, 16, 32, 64 m and beyond; "
        "with `belief_map`",
        "48 or 0",
        # The square root lifts the small masses that say where the filter is not yet sure.
        encode=lambda parts, cfg: jnp.sqrt(jnp.maximum(parts["belief_map"], 0.0)),
    ),
    Term(
        "depth",
        lambda cfg: cfg.depth_azimuths * cfg.depth_elevations,
        lambda r, cfg: r.depth_m / cfg.depth_max_range_m,
        "range to trunk or ground / max range, azimuth-major, azimuth 0 along +x; per azimuth sector (`depth_mode`)",
        "A E",
        encode=_encode_depth,
        ring=True,
    ),
)


def layout(config: EnvConfig) -> dict[str, slice]:
    """Named slices of the observation vector, in ``TERMS`` order."""
    out, start = {}, 0
    for term in TERMS:
        n = term.size(config)
        out[term.name] = slice(start, start + n)
        start += n
    return out


def size(config: EnvConfig) -> int:
    """Length of the observation vector."""
    return sum(term.size(config) for term in TERMS)


def observe(config: EnvConfig, readings: Readings) -> jax.Array:
    """The observation vector of one world, float32."""
    return jnp.concatenate([term.value(readings, config) for term in TERMS]).astype(jnp.float32)


def parts(config: EnvConfig, obs: jax.Array) -> dict[str, jax.Array]:
    """``obs`` (..., size) as its named terms, each (..., term size)."""
    return {name: obs[..., s] for name, s in layout(config).items()}


def network_inputs(config: EnvConfig, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """What the network reads from ``obs`` (..., size): the ring (..., A, C) and the flat vector (..., F)."""
    named = parts(config, obs)
    ring, flat = [], []
    for term in TERMS:
        if term.size(config) == 0:
            continue
        encoded = named[term.name] if term.encode is None else term.encode(named, config)
        (ring if term.ring else flat).append(encoded)
    return jnp.concatenate(ring, axis=-1), jnp.concatenate(flat, axis=-1)


def markdown_table() -> str:
    """The observation's table for the README: slice, size, content."""
    rows = ["| slice | size | content |", "|---|---|---|"]
    rows += [f"| `{t.name}` | {t.size_doc} | {t.doc} |" for t in TERMS]
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())
