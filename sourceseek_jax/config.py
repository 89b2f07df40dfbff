"""Frozen, validated configuration for worlds and training.

Every config is a frozen dataclass checked in ``__post_init__``: a bad value
raises ``ValueError`` naming the field and the allowed range before anything is
compiled.  Presets are factories (``default_env_config``/``seed_env_config``),
never shared mutable instances.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

SCENES_DIR = Path(__file__).resolve().parent.parent / "scenes"
DEFAULT_SCENE = SCENES_DIR / "quadrotor.xml"

#: Seven discrete actions of the seed report: +x, +y, +z, -x, -y, -z, hover.
NUM_ACTIONS = 7


def _require(ok: bool, field: str, allowed: str, value) -> None:
    if not ok:
        raise ValueError(f"{field} must be {allowed}, got {value!r}")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """One drone world: physics, forest, source, sensor, reward and observation.

    Distances are metres, times seconds, speeds m/s. The arena is the square
    ``[-arena_size_m/2, arena_size_m/2]^2`` from the ground up to ``ceiling_m``.
    """

    # Batch of worlds stepped in parallel.
    num_envs: int = 512
    # Physics and control.
    scene_path: str = str(DEFAULT_SCENE)
    physics_dt_s: float = 0.02
    control_period_s: float = 0.2
    scaling_factor_mps: float = 2.0  # velocity set-point of each direction action
    start_altitude_m: float = 2.0
    # Arena and forest.
    arena_size_m: float = 40.0
    ceiling_m: float = 8.0
    num_trees: int = 40
    tree_radius_min_m: float = 0.15
    tree_radius_max_m: float = 0.4
    tree_height_min_m: float = 10.0
    tree_height_max_m: float = 20.0
    tree_gap_m: float = 1.5  # minimum free space between two trunk surfaces
    keep_out_m: float = 3.0  # trunk-free radius around the start and the source
    drone_radius_m: float = 0.25
    # Source (the lost person).
    min_source_distance_m: float = 10.0  # horizontal, start to source
    source_height_m: float = 1.0  # height of the heat centre above the ground
    source_speed_mps: float = 0.0  # random walk speed; 0 = standing still
    # Heat sensor S = 1 / (signal_gain * d + signal_offset), seed eq. 4-5.
    signal_gain: float = 0.1
    signal_offset: float = 0.1
    signal_noise_std: float = 0.0  # multiplicative Gaussian noise
    los_attenuation: float = 1.0  # factor per trunk crossed by the line of sight; 1 = off
    # Reward R = -reward_distance_factor * d, seed eq. 3, 5.
    reward_distance_factor: float = 0.001
    goal_reward: float = 1000.0
    collision_reward: float = -100.0
    goal_radius_m: float = 2.0
    # Truncation N = ceil(horizon_factor * d0 / (scaling_factor * control_period)).
    horizon_factor: float = 3.0
    max_episode_steps: int = 500
    # Observation.
    history_length: int = 4
    depth_azimuths: int = 16
    depth_elevations: int = 1
    depth_elevation_span_deg: float = 60.0  # total span when depth_elevations > 1
    depth_max_range_m: float = 10.0

    def __post_init__(self):
        _require(self.num_envs >= 1, "num_envs", "an integer >= 1", self.num_envs)
        _require(self.physics_dt_s > 0, "physics_dt_s", "> 0", self.physics_dt_s)
        ratio = self.control_period_s / self.physics_dt_s if self.physics_dt_s > 0 else 0
        _require(
            self.control_period_s > 0 and abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1,
            "control_period_s",
            f"a positive multiple of physics_dt_s={self.physics_dt_s}",
            self.control_period_s,
        )
        _require(self.scaling_factor_mps > 0, "scaling_factor_mps", "> 0", self.scaling_factor_mps)
        _require(self.arena_size_m > 0, "arena_size_m", "> 0", self.arena_size_m)
        _require(
            self.drone_radius_m < self.start_altitude_m < self.ceiling_m,
            "start_altitude_m",
            f"in (drone_radius_m={self.drone_radius_m}, ceiling_m={self.ceiling_m})",
            self.start_altitude_m,
        )
        _require(self.num_trees >= 0, "num_trees", "an integer >= 0", self.num_trees)
        _require(self.tree_radius_min_m > 0, "tree_radius_min_m", "> 0", self.tree_radius_min_m)
        _require(
            self.tree_radius_max_m >= self.tree_radius_min_m,
            "tree_radius_max_m",
            f">= tree_radius_min_m={self.tree_radius_min_m}",
            self.tree_radius_max_m,
        )
        _require(self.tree_height_min_m > 0, "tree_height_min_m", "> 0", self.tree_height_min_m)
        _require(
            self.tree_height_max_m >= self.tree_height_min_m,
            "tree_height_max_m",
            f">= tree_height_min_m={self.tree_height_min_m}",
            self.tree_height_max_m,
        )
        _require(self.tree_gap_m >= 0, "tree_gap_m", ">= 0", self.tree_gap_m)
        _require(self.keep_out_m >= 0, "keep_out_m", ">= 0", self.keep_out_m)
        _require(self.drone_radius_m > 0, "drone_radius_m", "> 0", self.drone_radius_m)
        half = self.arena_size_m / 2
        _require(
            0 < self.goal_radius_m < half,
            "goal_radius_m",
            f"in (0, arena_size_m/2={half})",
            self.goal_radius_m,
        )
        max_reach = self.arena_size_m - 2 * self.spawn_margin_m
        _require(
            0 <= self.min_source_distance_m <= max_reach,
            "min_source_distance_m",
            f"in [0, {max_reach:g}] (the spawn area's side)",
            self.min_source_distance_m,
        )
        _require(
            0 <= self.source_height_m < self.ceiling_m,
            "source_height_m",
            f"in [0, ceiling_m={self.ceiling_m})",
            self.source_height_m,
        )
        _require(self.source_speed_mps >= 0, "source_speed_mps", ">= 0", self.source_speed_mps)
        _require(self.signal_gain > 0, "signal_gain", "> 0", self.signal_gain)
        _require(self.signal_offset > 0, "signal_offset", "> 0", self.signal_offset)
        _require(self.signal_noise_std >= 0, "signal_noise_std", ">= 0", self.signal_noise_std)
        _require(0 < self.los_attenuation <= 1, "los_attenuation", "in (0, 1]", self.los_attenuation)
        _require(
            self.reward_distance_factor >= 0,
            "reward_distance_factor",
            ">= 0",
            self.reward_distance_factor,
        )
        _require(self.horizon_factor > 0, "horizon_factor", "> 0", self.horizon_factor)
        _require(self.max_episode_steps >= 1, "max_episode_steps", ">= 1", self.max_episode_steps)
        _require(self.history_length >= 1, "history_length", ">= 1", self.history_length)
        _require(self.depth_azimuths >= 1, "depth_azimuths", ">= 1", self.depth_azimuths)
        _require(self.depth_elevations >= 1, "depth_elevations", ">= 1", self.depth_elevations)
        _require(
            0 <= self.depth_elevation_span_deg < 180,
            "depth_elevation_span_deg",
            "in [0, 180)",
            self.depth_elevation_span_deg,
        )
        _require(self.depth_max_range_m > 0, "depth_max_range_m", "> 0", self.depth_max_range_m)
        capacity = self.forest_capacity
        _require(
            self.num_trees <= capacity,
            "num_trees",
            f"<= {capacity} for arena_size_m={self.arena_size_m}, "
            f"tree_radius_max_m={self.tree_radius_max_m}, tree_gap_m={self.tree_gap_m}, "
            f"keep_out_m={self.keep_out_m}",
            self.num_trees,
        )

    # Derived quantities -------------------------------------------------
    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(self.control_period_s / self.physics_dt_s))

    @property
    def spawn_margin_m(self) -> float:
        """Distance kept between the arena walls and a start or source position."""
        return min(2.0, self.arena_size_m / 4)

    def _max_cells_per_side(self) -> int:
        return max(1, int(math.floor(self.arena_size_m / (2 * self.tree_radius_max_m + self.tree_gap_m))))

    def _free_cells(self, side: int) -> int:
        """Grid cells that stay usable whatever the start and source positions."""
        cell = self.arena_size_m / side
        # Each keep-out disc (grown by a trunk radius) touches at most span^2 cells.
        span = int(math.ceil(2 * (self.keep_out_m + self.tree_radius_max_m) / cell)) + 1
        return max(0, side * side - 2 * span * span)

    @property
    def forest_cells_per_side(self) -> int:
        """Cells per side of the jittered grid that places trunks (one per cell).

        The coarsest grid with at least twice as many cells as trunks that still
        has a free cell for every trunk, so trunks get room to jitter.
        """
        most = self._max_cells_per_side()
        side = min(most, max(1, int(math.ceil(math.sqrt(2 * max(self.num_trees, 1))))))
        while side < most and self._free_cells(side) < self.num_trees:
            side += 1
        return side

    @property
    def forest_capacity(self) -> int:
        """Most trunks that always fit in the arena with the spacing and keep-out."""
        return self._free_cells(self._max_cells_per_side())

    @property
    def obs_size(self) -> int:
        """Length of the observation vector (layout in ``env.observation_layout``)."""
        h = self.history_length
        return 1 + h + h * NUM_ACTIONS + 3 + 1 + self.depth_azimuths * self.depth_elevations


def default_env_config(**overrides) -> EnvConfig:
    """The task the ``default`` preset is built to solve."""
    return EnvConfig(**overrides)


def seed_env_config(**overrides) -> EnvConfig:
    """The world as the seed report describes it (same defaults as the task)."""
    return EnvConfig(**overrides)
