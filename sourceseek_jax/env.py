"""One pure, unbatched drone world: ``reset(key)`` and ``step(state, action)``.

The observation is declared in ``sourceseek_jax.observation`` (its terms, the
layout and the table in the README); the reward terms in
``sourceseek_jax.reward``; the actions in ``sourceseek_jax.actions``.
Nothing in the observation gives away the source position.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from sourceseek_jax import belief as belief_lib
from sourceseek_jax import conditions as conditions_lib
from sourceseek_jax import observation
from sourceseek_jax import reward as reward_lib
from sourceseek_jax.actions import DIRECTIONS, NUM_ACTIONS
from sourceseek_jax.config import EnvConfig, spawn_bound
from sourceseek_jax.forest import Forest, cast_rays, ray_directions, sample_forest, trunk_collision
from sourceseek_jax.physics import STATE_FIELDS, Quadrotor, mjx
from sourceseek_jax.sensing import heat_signal

#: Candidate source positions drawn per reset; the first far enough from the start is used.
_SOURCE_CANDIDATES = 16
#: The random streams of a reset and of a step, each its own key of one split.  Never a ``fold_in(key, i)``
#: beside a split of the same key: under jax's threefry ``fold_in(k, i)`` is ``split(k, n)[i]``, so it
#: would be one of the split's streams.  A split's first keys do not depend on its length, so a stream
#: added at the end leaves the earlier ones' draws as they were.
RESET_STREAMS = ("position", "forest", "signal", "heading", "next", "conditions", "belief")
STEP_STREAMS = ("walk", "signal", "next", "belief")


def streams(key: jax.Array, names: tuple[str, ...]) -> dict[str, jax.Array]:
    """One key per name of ``names``, split from ``key``."""
    return dict(zip(names, jax.random.split(key, len(names)), strict=True))


#: What ``step`` reports of a world besides its weighted task reward terms (``reward/<name>``).
OUTCOME_METRICS = (
    "distance_m",
    "clearance_m",
    "altitude_m",
    "signal",
    "success",
    "collision",
    "hit_trunk",
    "hit_ground",
    "out_of_arena",
    "nonfinite",
    "episode_return",
    "episode_length",
    "path_length_m",
    "start_distance_m",
)


def clearance(pos: jax.Array, forest: Forest, config: EnvConfig, arena_size_m) -> jax.Array:
    """How far the drone at ``pos`` (3,) is from counting as collided, metres, in an arena of side ``arena_size_m``.

    The least of: its surface to a trunk's, its surface to the ground, its
    centre to an arena wall or the ceiling (the rules ``step`` applies).
    Negative past one of them.
    """
    r = config.drone_radius_m
    half = arena_size_m / 2
    gap = jnp.linalg.norm(pos[:2] - forest.xy, axis=-1) - forest.radius - r
    trunk = jnp.min(jnp.where(forest.active & (pos[2] - r < forest.height), gap, jnp.inf), initial=jnp.inf)
    bounds = jnp.stack([pos[2] - r, config.ceiling_m - pos[2], half - jnp.abs(pos[0]), half - jnp.abs(pos[1])])
    return jnp.minimum(trunk, jnp.min(bounds))


@struct.dataclass
class EnvState:
    """Everything one world carries between steps; task parameters live here too."""

    data: mjx.Data
    forest: Forest
    conditions: conditions_lib.Conditions  # this world's draw of the sensing ranges, never observed
    belief: belief_lib.Belief | None  # the onboard filter (``belief_particles`` > 0), else None
    source_pos: jax.Array  # (3,)
    source_heading: jax.Array  # () radians, for the walking source
    start_pos: jax.Array  # (3,)
    signal_history: jax.Array  # (H,) newest first
    action_history: jax.Array  # (H,) int32, -1 before the first action
    step_count: jax.Array  # () int32
    max_steps: jax.Array  # () int32, the truncation horizon N
    episode_return: jax.Array  # () sum of rewards so far
    path_length_m: jax.Array  # () distance flown so far
    distance_m: jax.Array  # () drone-source distance in the state ``obs`` describes
    clearance_m: jax.Array  # () free space around the drone there (``clearance``)
    key: jax.Array
    obs: jax.Array  # (observation size,)
    final_obs: jax.Array  # (observation size,) the observation the step ended in, before any auto-reset
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    metrics: dict[str, jax.Array]


class SourceSeekEnv:
    """The source-seeking task in one MJX drone world.

    Args:
      config: the world's settings.
      task: the task the drone was built for (default: ``config``).  Its
        onboard filter assumes that task's ranges, never the world's: a drone
        trained on a task and flown in a world that pins or moves a setting
        (``evaluate --signal-noise-std 0.1``, a sweep) is not told the change.
    """

    def __init__(self, config: EnvConfig, task: EnvConfig | None = None):
        self.config = config
        self.quadrotor = Quadrotor(config)
        self.ray_directions = jnp.asarray(ray_directions(config))
        self.action_velocities = jnp.asarray(DIRECTIONS * config.scaling_factor_mps)
        self.metric_names = tuple(map(reward_lib.metric_name, reward_lib.TASK_TERMS)) + OUTCOME_METRICS
        self.sensor_model = belief_lib.SensorModel.of(task or config)

    @property
    def observation_size(self) -> int:
        return observation.size(self.config)

    @property
    def num_actions(self) -> int:
        return NUM_ACTIONS

    # ------------------------------------------------------------------
    def _believe(self, belief, key, pos, signal, arena, depth=None):
        """The onboard filter after the reading ``signal`` at ``pos`` (3,); None when it is off.

        ``belief`` None seeds it from this first reading (at reset).  It knows
        the search area (side ``arena``), where the source may stand; with
        detections, what is in sight from the depth ring ``depth`` (metres).
        """
        if not self.config.belief_particles:
            return None
        model, bound = self.sensor_model, spawn_bound(arena)
        if belief is None:
            if not self.config.detects:  # as it always was: the range filter's ring needs no bound
                return belief_lib.seed(self.config.belief_particles, key, pos[:2], pos[2], signal, model)
            return belief_lib.seed(self.config.belief_particles, key, pos[:2], pos[2], signal, model, bound, depth)
        return belief_lib.advance(belief, key, pos[:2], pos[2], signal, model, bound, depth)

    def _depth(self, pos, forest) -> jax.Array:
        """The depth ring at ``pos`` (3,), metres (``EnvConfig.depth_mode``)."""
        mode = self.config.depth_mode
        half_width = np.pi / self.config.depth_azimuths if mode != "ray" else 0.0
        return cast_rays(
            pos, self.ray_directions, forest, self.config.depth_max_range_m, half_width, min_pool=mode == "minpool"
        )

    def _observe(
        self, pos, velocity, signal, signal_history, action_history, forest, belief, arena, depth=None
    ) -> jax.Array:
        """The observation at ``pos``; ``depth`` the ring there where the step has cast it already."""
        depth = self._depth(pos, forest) if depth is None else depth
        offset = spread = gains = belief_map = jnp.zeros(0)
        if belief is not None:
            offset, spread = belief_lib.mean(belief) - pos[:2], belief_lib.spread(belief)
            if self.config.belief_steering:
                gains = belief_lib.probe_gains(belief, pos[:2], pos[2], self.sensor_model, depth)
            if self.config.belief_map:
                belief_map = belief_lib.polar_map(belief, pos[:2])
        readings = observation.Readings(
            pos, velocity, signal, signal_history, action_history, depth, offset, spread, gains, arena, belief_map
        )
        return observation.observe(self.config, readings)

    def _sample_positions(self, key, arena_size_m):
        cfg = self.config
        hi = spawn_bound(arena_size_m)
        lo = -hi
        k_start, k_source = jax.random.split(key)
        start_xy = jax.random.uniform(k_start, (2,), minval=lo, maxval=hi)
        candidates = jax.random.uniform(k_source, (_SOURCE_CANDIDATES, 2), minval=lo, maxval=hi)
        dist = jnp.linalg.norm(candidates - start_xy, axis=-1)
        ok = dist >= cfg.min_source_distance_m
        # The first candidate far enough away; the farthest if none is (rare by design).
        pick = jnp.where(jnp.any(ok), jnp.argmax(ok), jnp.argmax(dist))
        return start_xy, candidates[pick]

    def reset(self, key: jax.Array) -> EnvState:
        """A new world: forest, start and source drawn from ``key``."""
        cfg = self.config
        keys = streams(key, RESET_STREAMS)
        conditions = conditions_lib.draw(keys["conditions"], cfg)
        arena = conditions.arena_size_m
        start_xy, source_xy = self._sample_positions(keys["position"], arena)
        forest = sample_forest(keys["forest"], cfg, start_xy, source_xy, arena)
        start = jnp.concatenate([start_xy, jnp.array([cfg.start_altitude_m])])
        source = jnp.concatenate([source_xy, jnp.array([cfg.source_height_m])])
        sensed = heat_signal(start, source, forest, cfg, conditions, keys["signal"])
        depth = self._depth(start, forest) if cfg.detects else None
        belief = self._believe(None, keys["belief"], start, sensed["signal"], arena, depth)
        horizon = jnp.ceil(cfg.horizon_path_m(sensed["distance_m"]) / cfg.step_length_m)
        history = jnp.full((cfg.history_length,), sensed["signal"])
        no_actions = jnp.full((cfg.history_length,), -1, jnp.int32)
        obs = self._observe(start, jnp.zeros(3), sensed["signal"], history, no_actions, forest, belief, arena, depth)
        metrics = {k: jnp.zeros((), jnp.float32) for k in self.metric_names}
        metrics["distance_m"] = sensed["distance_m"]
        metrics["clearance_m"] = clearance(start, forest, cfg, arena)
        metrics["altitude_m"] = start[2]
        metrics["signal"] = sensed["signal"]
        return EnvState(
            data=self.quadrotor.init_data(start),
            forest=forest,
            conditions=conditions,
            belief=belief,
            source_pos=source,
            source_heading=jax.random.uniform(keys["heading"], (), maxval=2 * jnp.pi),
            start_pos=start,
            signal_history=history,
            action_history=no_actions,
            step_count=jnp.zeros((), jnp.int32),
            max_steps=jnp.minimum(horizon, cfg.max_episode_steps).astype(jnp.int32),
            episode_return=jnp.zeros(()),
            path_length_m=jnp.zeros(()),
            distance_m=sensed["distance_m"],
            clearance_m=metrics["clearance_m"],
            key=keys["next"],
            obs=obs,
            final_obs=obs,
            reward=jnp.zeros(()),
            terminated=jnp.zeros((), bool),
            truncated=jnp.zeros((), bool),
            metrics=metrics,
        )

    def _walk_source(self, state: EnvState, key: jax.Array):
        cfg = self.config
        heading = state.source_heading + cfg.source_turn_std_rad * jax.random.normal(key, ())
        move = state.conditions.source_speed_mps * cfg.control_period_s
        xy = state.source_pos[:2] + move * jnp.array([jnp.cos(heading), jnp.sin(heading)])
        bound = spawn_bound(state.conditions.arena_size_m)
        # Turn back at the edge of the spawn area.
        outside = jnp.any(jnp.abs(xy) > bound)
        heading = jnp.where(outside, heading + jnp.pi, heading)
        xy = jnp.clip(xy, -bound, bound)
        return state.source_pos.at[:2].set(xy), heading

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """Holds the action's velocity set-point for one control period.

        Args:
          state: the world after the previous step (or reset).
          action: () int in [0, 7).

        Returns:
          The next state, with ``reward``, ``terminated``, ``truncated`` and
          ``metrics`` of this step.
        """
        cfg = self.config
        action = jnp.asarray(action, jnp.int32)
        keys = streams(state.key, STEP_STREAMS)
        prev_pos = state.data.qpos[:3]
        data = self.quadrotor.control_step(state.data, self.action_velocities[action])
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        pos = jnp.where(finite, data.qpos[:3], prev_pos)
        velocity = jnp.where(finite, data.qvel[:3], 0.0)
        source_pos, source_heading = self._walk_source(state, keys["walk"])

        half = state.conditions.arena_size_m / 2
        hit_trunk = trunk_collision(prev_pos, pos, state.forest, cfg.drone_radius_m)
        hit_ground = pos[2] < cfg.drone_radius_m
        out_of_arena = jnp.any(jnp.abs(pos[:2]) > half) | (pos[2] > cfg.ceiling_m)
        collided = (hit_trunk | hit_ground | out_of_arena) & finite
        sensed = heat_signal(pos, source_pos, state.forest, cfg, state.conditions, keys["signal"])
        reached = (sensed["distance_m"] < cfg.goal_radius_m) & finite
        terms = reward_lib.reward_terms(sensed["distance_m"], reached, collided, cfg)
        reward = jnp.where(finite, terms["total"], 0.0)
        free = clearance(pos, state.forest, cfg, state.conditions.arena_size_m)

        h = cfg.history_length  # the newest first, the oldest dropped (none kept with 0)
        signal_history = jnp.concatenate([state.obs[0:1], state.signal_history])[:h]
        action_history = jnp.concatenate([action[None], state.action_history])[:h]
        depth = self._depth(pos, state.forest) if cfg.detects else None
        belief = self._believe(
            state.belief, keys["belief"], pos, sensed["signal"], state.conditions.arena_size_m, depth
        )
        obs = self._observe(
            pos, velocity, sensed["signal"], signal_history, action_history, state.forest, belief, half * 2, depth
        )
        step_count = state.step_count + 1
        path_length = state.path_length_m + jnp.linalg.norm(pos - prev_pos)
        episode_return = state.episode_return + reward
        # Broken physics is not an outcome of the task: the episode is cut off
        # (truncated, not terminated), so learning never bootstraps from it and
        # the replay never samples its transition (see replay.py).
        terminated = collided | reached
        truncated = ((step_count >= state.max_steps) & ~terminated) | ~finite
        metrics = {
            **{reward_lib.metric_name(name): terms[name] for name in reward_lib.TASK_TERMS},
            "distance_m": sensed["distance_m"],
            "clearance_m": free,
            "altitude_m": pos[2],
            "signal": sensed["signal"],
            "success": (reached & ~collided).astype(jnp.float32),
            "collision": collided.astype(jnp.float32),
            "hit_trunk": hit_trunk.astype(jnp.float32),
            "hit_ground": hit_ground.astype(jnp.float32),
            "out_of_arena": out_of_arena.astype(jnp.float32),
            "nonfinite": (~finite).astype(jnp.float32),
            # Running totals of the episode, so they survive an auto-reset of the state.
            "episode_return": episode_return,
            "episode_length": step_count.astype(jnp.float32),
            "path_length_m": path_length,
            "start_distance_m": jnp.linalg.norm(state.start_pos - state.source_pos),
        }
        return state.replace(
            data=data.replace(**{f: jnp.where(finite, getattr(data, f), getattr(state.data, f)) for f in STATE_FIELDS}),
            source_pos=source_pos,
            source_heading=source_heading,
            belief=belief,
            signal_history=signal_history,
            action_history=action_history,
            step_count=step_count,
            episode_return=episode_return,
            path_length_m=path_length,
            distance_m=sensed["distance_m"],
            clearance_m=free,
            key=keys["next"],
            obs=obs,
            final_obs=obs,
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            metrics=metrics,
        )
