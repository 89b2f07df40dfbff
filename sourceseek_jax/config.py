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


def _scenes_dir() -> Path:
    """``scenes/`` of the checkout, or its copy inside an installed wheel (``sourceseek_jax/scenes``)."""
    here = Path(__file__).resolve().parent
    installed = here / "scenes"
    return installed if installed.is_dir() else here.parent / "scenes"


SCENES_DIR = _scenes_dir()
DEFAULT_SCENE = SCENES_DIR / "quadrotor.xml"

#: Seven discrete actions of the seed report: +x, +y, +z, -x, -y, -z, hover.
NUM_ACTIONS = 7

#: How the depth ring is sensed (``EnvConfig.depth_mode``).
DEPTH_MODES = ("minpool", "sector", "ray")


def param(default, help: str):
    """A config field with its meaning, shown by ``--help``."""
    return dataclasses.field(default=default, metadata={"help": help})


def _require(ok: bool, field: str, allowed: str, value) -> None:
    if not ok:
        raise ValueError(f"{field} must be {allowed}, got {value!r}")


def _require_finite(config) -> None:
    """Every float field is a finite number (checked before the ranges, which assume it)."""
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if isinstance(value, float):
            _require(math.isfinite(value), f.name, "a finite number", value)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """One drone world: physics, forest, source, sensor, reward and observation.

    Distances are metres, times seconds, speeds m/s. The arena is the square
    ``[-arena_size_m/2, arena_size_m/2]^2`` from the ground up to ``ceiling_m``.
    """

    num_envs: int = param(512, "worlds stepped in parallel")
    scene_path: str = param(str(DEFAULT_SCENE), "quadrotor MJCF (one free joint, four site thrust motors)")
    physics_dt_s: float = param(0.02, "physics time step, s")
    control_period_s: float = param(0.2, "how long each action is held, s; a multiple of physics_dt_s")
    scaling_factor_mps: float = param(2.0, "velocity set-point of each direction action, m/s")
    start_altitude_m: float = param(2.0, "drone start height, m")
    arena_size_m: float = param(40.0, "side of the square arena, m")
    ceiling_m: float = param(8.0, "top of the arena, m; flying above it is leaving the arena")
    num_trees: int = param(40, "tree trunks per world")
    tree_radius_min_m: float = param(0.15, "smallest trunk radius, m")
    tree_radius_max_m: float = param(0.4, "largest trunk radius, m")
    tree_height_min_m: float = param(10.0, "lowest trunk height, m")
    tree_height_max_m: float = param(20.0, "tallest trunk height, m")
    tree_gap_m: float = param(1.5, "least free space between two trunk surfaces, m")
    keep_out_m: float = param(3.0, "trunk-free radius around the start and the source, m")
    drone_radius_m: float = param(0.25, "collision radius of the drone, m")
    min_source_distance_m: float = param(10.0, "least horizontal start-to-source distance, m")
    source_height_m: float = param(1.0, "height of the heat centre of the person, m")
    source_speed_mps: float = param(0.0, "random-walk speed of the source, m/s; 0 stands still")
    signal_gain: float = param(0.1, "a2 of the signal S = 1 / (a2 d + c) (seed eq. 4-5)")
    signal_offset: float = param(0.1, "c of the signal S = 1 / (a2 d + c)")
    signal_noise_std: float = param(0.0, "std of multiplicative Gaussian signal noise; 0 is off")
    los_attenuation: float = param(1.0, "signal factor per trunk on the line of sight; 1 is off")
    reward_distance_factor: float = param(0.001, "a1 of the step reward -a1 d (seed eq. 3, 5)")
    goal_reward: float = param(1000.0, "reward for reaching the source (terminal)")
    collision_reward: float = param(-100.0, "reward for a collision (terminal); wins over the goal")
    goal_radius_m: float = param(2.0, "the source is reached below this distance, m")
    horizon_factor: float = param(3.0, "k of the episode length N = ceil(k d0 / (speed * control_period))")
    max_episode_steps: int = param(500, "cap on the episode length N")
    history_length: int = param(4, "H: previous signals and actions in the observation")
    depth_azimuths: int = param(16, "A: azimuths of the depth ring")
    depth_elevations: int = param(1, "E: elevations of the depth ring")
    depth_elevation_span_deg: float = param(60.0, "span of the elevations when E > 1, degrees")
    depth_max_range_m: float = param(10.0, "range of the depth rays, m")
    depth_mode: str = param(
        "minpool",
        "minpool: least depth over each azimuth sector (a min-pooled depth panorama); "
        "sector: nearest surface of any trunk the sector overlaps; ray: thin rays",
    )

    def __post_init__(self):
        _require_finite(self)
        _require(self.num_envs >= 1, "num_envs", "an integer >= 1", self.num_envs)
        _require(self.physics_dt_s > 0, "physics_dt_s", "> 0", self.physics_dt_s)
        ratio = self.control_period_s / self.physics_dt_s if self.physics_dt_s > 0 else 0
        _require(
            self.control_period_s > 0
            and math.isfinite(ratio)
            and abs(ratio - round(ratio)) < 1e-6
            and round(ratio) >= 1,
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
        _require(self.depth_mode in DEPTH_MODES, "depth_mode", "one of " + ", ".join(DEPTH_MODES), self.depth_mode)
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


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The DQN learner and its loop.

    Words used throughout: an *iteration* steps every world once (``num_envs``
    env steps) and then makes ``updates_per_iteration`` gradient updates; an
    *epoch* is ``iterations_per_epoch`` iterations, one chunk of the scanned
    loop (one log line, a checkpoint opportunity).  The seed's "steps" in its
    epsilon schedule are iterations; its "epochs" of the learning-rate decay are
    epochs.
    """

    seed: int = param(0, "PRNG seed of the run")
    num_seeds: int = param(1, "independent seeds trained at once with vmap")
    epochs: int = param(200, "epochs to train")
    iterations_per_epoch: int = param(100, "iterations per epoch (one scan chunk)")
    replay_capacity: int = param(524288, "transitions the replay holds")
    batch_size: int = param(512, "transitions per gradient update")
    updates_per_iteration: int = param(1, "gradient updates per iteration; 0 only collects")
    learning_starts: int = param(20, "iterations of collection before the first update")
    gamma: float = param(0.99, "discount")
    n_step: int = param(3, "return length n of the TD target")
    double_dqn: bool = param(True, "pick the bootstrap action with the online network")
    loss: str = param("huber", "TD loss: huber or mse")
    huber_delta: float = param(1.0, "Huber loss threshold")
    learning_rate: float = param(5e-4, "Adam learning rate")
    lr_decay: float = param(0.1, "learning-rate factor applied every lr_decay_epochs")
    lr_decay_epochs: int = param(1000, "epochs between learning-rate decays")
    max_grad_norm: float = param(10.0, "global gradient-norm clip; 0 is off")
    target_update_period: int = param(10, "updates between target-network updates")
    target_tau: float = param(0.05, "target <- tau * online + (1 - tau) * target; 1 is a hard copy")
    eps_max: float = param(1.0, "epsilon at the start (seed eq. 6-7)")
    eps_min: float = param(0.02, "least epsilon")
    eps_stop_decay: float = param(2000.0, "eps = max(eps_min, eps_max - (iteration + 1) / eps_stop_decay)")
    reward_scale: float = param(0.01, "learning reward = reward_scale * task reward + shaping")
    distance_shaping: float = param(
        0.1, "distance shaping k per metre, F = gamma Phi(s') - Phi(s), Phi = -k d; learning only"
    )
    collision_weight: float = param(1.0, "learning only: factor on the collision term of the reward")
    clearance_shaping: float = param(
        2.0, "clearance shaping k per metre, Phi = -k max(0, margin - clearance); learning only; 0 is off"
    )
    clearance_penalty: float = param(
        0.5, "learning only: cost per step and metre of clearance short of the margin after the step; 0 is off"
    )
    clearance_margin_m: float = param(1.0, "clearance below which the clearance shaping and penalty act, m")
    conv_features: tuple[int, ...] = param((16, 32, 16), "channels of the depth-ring conv layers")
    hidden: tuple[int, ...] = param((512, 64), "dense widths after the concatenation")
    dueling: bool = param(False, "dueling Q head")
    layer_norm: bool = param(True, "layer norm after each dense layer")
    checkpoint_every_epochs: int = param(10, "epochs between checkpoints (and one at the end)")
    keep_checkpoints: int = param(3, "checkpoints kept")

    def __post_init__(self):
        _require_finite(self)
        _require(self.num_seeds >= 1, "num_seeds", "an integer >= 1", self.num_seeds)
        _require(self.epochs >= 1, "epochs", "an integer >= 1", self.epochs)
        _require(self.iterations_per_epoch >= 1, "iterations_per_epoch", ">= 1", self.iterations_per_epoch)
        _require(self.batch_size >= 1, "batch_size", ">= 1", self.batch_size)
        _require(self.updates_per_iteration >= 0, "updates_per_iteration", ">= 0", self.updates_per_iteration)
        _require(self.learning_starts >= 0, "learning_starts", ">= 0", self.learning_starts)
        _require(0 <= self.gamma <= 1, "gamma", "in [0, 1]", self.gamma)
        _require(1 <= self.n_step <= 32, "n_step", "in [1, 32]", self.n_step)
        _require(self.loss in ("huber", "mse"), "loss", "one of huber, mse", self.loss)
        _require(self.huber_delta > 0, "huber_delta", "> 0", self.huber_delta)
        _require(self.learning_rate > 0, "learning_rate", "> 0", self.learning_rate)
        _require(0 < self.lr_decay <= 1, "lr_decay", "in (0, 1]", self.lr_decay)
        _require(self.lr_decay_epochs >= 1, "lr_decay_epochs", ">= 1", self.lr_decay_epochs)
        _require(self.max_grad_norm >= 0, "max_grad_norm", ">= 0", self.max_grad_norm)
        _require(self.target_update_period >= 1, "target_update_period", ">= 1", self.target_update_period)
        _require(0 < self.target_tau <= 1, "target_tau", "in (0, 1]", self.target_tau)
        _require(0 <= self.eps_min <= 1, "eps_min", "in [0, 1]", self.eps_min)
        _require(self.eps_min <= self.eps_max <= 1, "eps_max", f"in [eps_min={self.eps_min}, 1]", self.eps_max)
        _require(self.eps_stop_decay > 0, "eps_stop_decay", "> 0", self.eps_stop_decay)
        _require(self.reward_scale > 0, "reward_scale", "> 0", self.reward_scale)
        _require(self.distance_shaping >= 0, "distance_shaping", ">= 0", self.distance_shaping)
        _require(self.collision_weight >= 0, "collision_weight", ">= 0", self.collision_weight)
        _require(self.clearance_shaping >= 0, "clearance_shaping", ">= 0", self.clearance_shaping)
        _require(self.clearance_penalty >= 0, "clearance_penalty", ">= 0", self.clearance_penalty)
        _require(self.clearance_margin_m > 0, "clearance_margin_m", "> 0", self.clearance_margin_m)
        _require(
            len(self.conv_features) >= 1 and all(c >= 1 for c in self.conv_features),
            "conv_features",
            "one or more positive channel counts",
            self.conv_features,
        )
        _require(
            len(self.hidden) >= 1 and all(h >= 1 for h in self.hidden),
            "hidden",
            "one or more positive widths",
            self.hidden,
        )
        _require(self.checkpoint_every_epochs >= 1, "checkpoint_every_epochs", ">= 1", self.checkpoint_every_epochs)
        _require(self.keep_checkpoints >= 1, "keep_checkpoints", ">= 1", self.keep_checkpoints)


@dataclasses.dataclass(frozen=True)
class Config:
    """A whole run: the worlds and the learner."""

    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)

    def __post_init__(self):
        rows = self.train.replay_capacity // self.env.num_envs
        _require(
            rows >= self.train.n_step + 2,
            "replay_capacity",
            f">= (n_step + 2) * num_envs = {(self.train.n_step + 2) * self.env.num_envs}",
            self.train.replay_capacity,
        )

    @property
    def replay_rows(self) -> int:
        return self.train.replay_capacity // self.env.num_envs


def default_config() -> Config:
    """The ``default`` preset: tuned so the agent finds the source."""
    return Config(env=EnvConfig(), train=TrainConfig())


def seed_config() -> Config:
    """The ``seed`` preset: the report's learner settings (SEED_NOTES.md)."""
    return Config(
        env=EnvConfig(),
        train=TrainConfig(
            epochs=300,
            learning_rate=1e-3,
            lr_decay=0.1,
            lr_decay_epochs=70,
            eps_max=0.9,
            eps_min=0.3,
            eps_stop_decay=10000.0,
            target_update_period=10,
            target_tau=1.0,  # the report says "soft" without a tau; the author's code copied
            double_dqn=False,
            n_step=1,
            loss="mse",
            gamma=0.99,
            reward_scale=1.0,
            distance_shaping=0.0,
            collision_weight=1.0,
            clearance_shaping=0.0,
            clearance_penalty=0.0,
            max_grad_norm=0.0,
            conv_features=(64, 128, 64),
            hidden=(512, 64),
            layer_norm=False,
        ),
    )


PRESETS = {"default": default_config, "seed": seed_config}
