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
    belief: jax.Array  # (4,) the onboard filter's offset to the source estimate and its spread, m, then
    # with belief_steering its probe_gains (4,); (0,) when off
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


def _encode_signal_history(parts: dict, cfg: EnvConfig) -> jax.Array:
    # The differences between consecutive log readings carry the gradient.
    log_s = log_signal(jnp.concatenate([parts["signal"], parts["signal_history"]], axis=-1))
    return jnp.concatenate([log_s[..., 1:], 10.0 * (log_s[..., :-1] - log_s[..., 1:])], axis=-1)


def _encode_position(parts: dict, cfg: EnvConfig) -> jax.Array:
    # Where the walls are: the position as a share of the half side, and that half side.
    half = parts["position"][..., 2:]
    return jnp.concatenate([parts["position"][..., :2] / half, half / 50.0], axis=-1)


def _encode_belief(parts: dict, cfg: EnvConfig) -> jax.Array:
    # The bearing as a unit vector, and the range and spread on a log scale.
    offset, std = parts["belief"][..., :2], parts["belief"][..., 2:4]
    far = jnp.linalg.norm(offset, axis=-1, keepdims=True)
    out = [offset / jnp.maximum(far, 0.5), jnp.log1p(far) / 3, jnp.log1p(std) / 3]
    if cfg.belief_steering:
        # What a reading ahead on each heading would tell, and the belief searcher's action that weighs it.
        gains = parts["belief"][..., 4:]
        slot = steering.seeking(offset, gains, steering.free_headings(parts["depth"], cfg))
        out += [gains, jax.nn.one_hot(slot, len(HORIZONTAL))]
    return jnp.concatenate(out, axis=-1)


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
        "heat signal now",
        "1",
        encode=lambda parts, cfg: log_signal(parts["signal"]),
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
        "belief",
        lambda cfg: (8 if cfg.belief_steering else 4) if cfg.belief_particles else 0,
        lambda r, cfg: r.belief,
        "the onboard particle filter's offset from the drone to its estimate of the source, and its "
        "std along x and y, m; with `belief_particles` > 0. With `belief_steering` also how much a reading "
        "4 m ahead on each horizontal heading would tell its hypotheses apart (0 to 1), and the network "
        "also reads the free horizontal action that weighs that against closing the offset",
        "4, 8 or 0",
        encode=_encode_belief,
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


def network_inputs(config: EnvConfig, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """What the network reads from ``obs`` (..., size): the ring (..., A, C) and the flat vector (..., F)."""
    parts = {name: obs[..., s] for name, s in layout(config).items()}
    ring, flat = [], []
    for term in TERMS:
        if term.size(config) == 0:
            continue
        encoded = parts[term.name] if term.encode is None else term.encode(parts, config)
        (ring if term.ring else flat).append(encoded)
    return jnp.concatenate(ring, axis=-1), jnp.concatenate(flat, axis=-1)


def markdown_table() -> str:
    """The observation's table for the README: slice, size, content."""
    rows = ["| slice | size | content |", "|---|---|---|"]
    rows += [f"| `{t.name}` | {t.size_doc} | {t.doc} |" for t in TERMS]
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())
