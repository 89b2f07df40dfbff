"""Procedural forests as per-world arrays: sampling, collisions and depth rays.

Trunks are vertical cylinders standing on the ground.  They are not MJX
bodies: every check here is analytic and runs once per control step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from sourceseek_jax.config import EnvConfig


@struct.dataclass
class Forest:
    """Trunks of one world.  Inactive trunks (unused slots) never collide or occlude."""

    xy: jax.Array  # (T, 2) trunk centres, metres
    radius: jax.Array  # (T,) metres
    height: jax.Array  # (T,) metres
    active: jax.Array  # (T,) bool


def sample_forest(
    key: jax.Array, config: EnvConfig, start_xy: jax.Array, source_xy: jax.Array, arena_size_m: jax.Array
) -> Forest:
    """Samples ``config.num_trees`` trunks on a jittered grid over the largest arena, one per cell.

    Each trunk centre stays ``tree_radius_max_m + tree_gap_m / 2`` inside its
    cell, so two trunk surfaces are at least ``tree_gap_m`` apart.  Cells whose
    trunk would come within ``keep_out_m`` of the start or the source are
    chosen last; the config guarantees enough remaining cells.  Trunks whose
    centre lies outside this world's arena (side ``arena_size_m``, centred
    like the largest) are inactive, so a smaller arena has the same density.

    Args:
      key: PRNG key.
      config: world config.
      start_xy: (2,) drone start, metres.
      source_xy: (2,) source position, metres.
      arena_size_m: () this world's arena side, metres.

    Returns:
      The forest.
    """
    side = config.forest_cells_per_side
    n_cells = side * side
    cell = config.largest_arena_m / side
    margin = config.tree_radius_max_m + config.tree_gap_m / 2
    k_jitter, k_radius, k_height, k_order = jax.random.split(key, 4)
    ij = np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1).reshape(-1, 2)
    lower = -config.largest_arena_m / 2 + ij * cell + margin
    room = max(cell - 2 * margin, 0.0)
    xy = jnp.asarray(lower, jnp.float32) + room * jax.random.uniform(k_jitter, (n_cells, 2))
    radius = jax.random.uniform(k_radius, (n_cells,), minval=config.tree_radius_min_m, maxval=config.tree_radius_max_m)
    height = jax.random.uniform(k_height, (n_cells,), minval=config.tree_height_min_m, maxval=config.tree_height_max_m)
    clear = config.keep_out_m + radius
    allowed = (jnp.linalg.norm(xy - start_xy, axis=-1) >= clear) & (jnp.linalg.norm(xy - source_xy, axis=-1) >= clear)
    priority = jax.random.uniform(k_order, (n_cells,)) + jnp.where(allowed, 0.0, 2.0)
    _, chosen = jax.lax.top_k(-priority, config.num_trees)
    inside = jnp.all(jnp.abs(xy[chosen]) < arena_size_m / 2, axis=-1)
    return Forest(xy=xy[chosen], radius=radius[chosen], height=height[chosen], active=allowed[chosen] & inside)


def segment_point_distance(a: jax.Array, b: jax.Array, p: jax.Array) -> jax.Array:
    """Distance from points ``p`` (..., 2) to the segment ``a``-``b`` (2,) in the plane."""
    ab = b - a
    t = jnp.clip(jnp.sum((p - a) * ab, -1) / jnp.maximum(jnp.sum(ab * ab), 1e-12), 0.0, 1.0)
    closest = a + t[..., None] * ab
    return jnp.linalg.norm(p - closest, axis=-1)


def trunk_collision(prev_pos: jax.Array, pos: jax.Array, forest: Forest, drone_radius_m: float) -> jax.Array:
    """Whether the drone, swept from ``prev_pos`` to ``pos`` (3,), touched a trunk."""
    gap = segment_point_distance(prev_pos[:2], pos[:2], forest.xy)
    below_top = jnp.minimum(prev_pos[2], pos[2]) - drone_radius_m < forest.height
    return jnp.any(forest.active & below_top & (gap < forest.radius + drone_radius_m))


def occluding_trunks(drone_pos: jax.Array, source_pos: jax.Array, forest: Forest) -> jax.Array:
    """Number of trunks that the straight line drone-source passes through."""
    gap = segment_point_distance(drone_pos[:2], source_pos[:2], forest.xy)
    low = jnp.minimum(drone_pos[2], source_pos[2])
    return jnp.sum(forest.active & (gap < forest.radius) & (low < forest.height))


def ray_directions(config: EnvConfig) -> np.ndarray:
    """(A * E, 3) world-aligned unit directions, azimuth-major (index = a * E + e)."""
    azimuth = 2 * np.pi * np.arange(config.depth_azimuths) / config.depth_azimuths
    if config.depth_elevations == 1:
        elevation = np.zeros(1)
    else:
        half = np.deg2rad(config.depth_elevation_span_deg) / 2
        elevation = np.linspace(-half, half, config.depth_elevations)
    az, el = np.meshgrid(azimuth, elevation, indexing="ij")
    dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
    return dirs.reshape(-1, 3).astype(np.float32)


def cast_rays(
    origin: jax.Array,
    directions: jax.Array,
    forest: Forest,
    max_range_m: float,
    sector_half_width_rad: float = 0.0,
    min_pool: bool = False,
) -> jax.Array:
    """Distance along each direction to the first trunk or the ground, capped at ``max_range_m``.

    With ``sector_half_width_rad`` = 0 every direction is a thin ray.  With a
    positive half width each direction stands for an azimuth sector of that
    half width, as a column of a min-pooled panoramic depth image: a trunk
    whose silhouette overlaps the sector reports its nearest surface
    (horizontal distance ``D - r``), so a thin trunk cannot hide between rays.
    With ``min_pool`` as well, a sector reports the least distance of the rays
    inside it: ``D - r`` only when the trunk's bearing lies in the sector, and
    otherwise the longer distance of the sector edge nearest that bearing, so
    neighbouring sectors tell where in them the trunk stands.

    Args:
      origin: (3,) origin, metres.
      directions: (R, 3) unit directions.
      forest: the trunks.
      max_range_m: range returned when nothing is seen.
      sector_half_width_rad: azimuth half width of each sector; 0 for rays.
      min_pool: sectors report the least ray distance inside them (needs a
        positive ``sector_half_width_rad``).

    Returns:
      (R,) distances in metres along the direction.
    """
    horiz = jnp.linalg.norm(directions[:, :2], axis=-1)  # (R,)
    u = directions[:, :2] / jnp.maximum(horiz, 1e-9)[:, None]
    rel = origin[:2] - forest.xy  # (T, 2), trunk centre to origin
    if sector_half_width_rad > 0:
        centre_dist = jnp.linalg.norm(rel, axis=-1)  # (T,)
        to_trunk = -rel / jnp.maximum(centre_dist, 1e-9)[:, None]
        cos_angle = u @ to_trunk.T  # (R, T)
        # Seen when the bearing is within half width + silhouette half angle;
        # compared as cosines (cos(a + b) by the sum formula) to keep trig out of the step.
        sin_sil = jnp.clip(forest.radius / jnp.maximum(centre_dist, 1e-9), 0.0, 1.0)
        cos_sil = jnp.sqrt(1.0 - sin_sil**2)
        limit = min(sector_half_width_rad, np.pi)
        cos_limit = np.cos(limit) * cos_sil - np.sin(limit) * sin_sil
        # Beyond pi the sum wraps: a silhouette that wide covers every bearing,
        # as a trunk around the origin does.
        wide = (limit + jnp.arcsin(sin_sil) >= np.pi) | (centre_dist <= forest.radius)
        in_view = wide | (cos_angle >= cos_limit)
        s = jnp.broadcast_to(jnp.maximum(centre_dist - forest.radius, 0.0), cos_angle.shape)
        if min_pool:
            # phi: angle from the trunk's bearing to the nearest ray of the sector
            # (0 when the bearing is inside), again as cos/sin by the sum formula.
            cross = u[:, 0:1] * to_trunk[None, :, 1] - u[:, 1:2] * to_trunk[None, :, 0]
            sin_off = jnp.abs(cross)  # sin |bearing - sector centre|
            cos_hw, sin_hw = np.cos(limit), np.sin(limit)
            outside = cos_angle < cos_hw
            cos_phi = jnp.where(outside, cos_angle * cos_hw + sin_off * sin_hw, 1.0)
            sin_phi = jnp.where(outside, sin_off * cos_hw - cos_angle * sin_hw, 0.0)
            d, r = centre_dist[None, :], forest.radius[None, :]
            # The ray at phi from the bearing enters the circle at D cos(phi) - sqrt(r^2 - D^2 sin^2(phi)).
            entry = d * cos_phi - jnp.sqrt(jnp.maximum(r**2 - (d * sin_phi) ** 2, 0.0))
            s = jnp.where(d <= r, 0.0, jnp.maximum(entry, 0.0))
    else:
        b = u @ rel.T  # (R, T)
        c = jnp.sum(rel * rel, -1) - forest.radius**2  # (T,)
        disc = b * b - c
        root = jnp.sqrt(jnp.maximum(disc, 0.0))
        s = jnp.maximum(-b - root, 0.0)  # horizontal distance to entry
        in_view = (disc >= 0) & (-b + root >= 0)  # the trunk is not behind the origin
    t = s / jnp.maximum(horiz, 1e-9)[:, None]
    z_hit = origin[2] + t * directions[:, 2:3]
    hit = forest.active & in_view & (horiz[:, None] > 1e-6) & (z_hit >= 0) & (z_hit <= forest.height)
    trunk_t = jnp.min(jnp.where(hit, t, max_range_m), axis=-1, initial=max_range_m)
    down = directions[:, 2] < 0
    ground_t = jnp.where(down, origin[2] / jnp.where(down, -directions[:, 2], 1.0), max_range_m)
    return jnp.minimum(jnp.minimum(trunk_t, ground_t), max_range_m)
