"""Gymnasium adapter: ``SourceSeek-v0``, one world or a vector of N, on the jitted worlds.

Importing this module registers two ids (it needs the optional ``gym`` extra,
``pip install -e '.[gym]'``): ``SourceSeek-v0``, the task ``train.py`` trains
(the ``default`` preset's worlds), and ``SourceSeekIdeal-v0``, the ideal task
(the ``ideal`` preset's: the ideal sensor, a person standing still, 40 trunks
in 40 m)::

    import gymnasium
    import sourceseek_jax.gym_env  # noqa: F401  (registers SourceSeek-v0 and SourceSeekIdeal-v0)

    env = gymnasium.make("SourceSeek-v0")                        # one world of the default task
    envs = gymnasium.make_vec("SourceSeek-v0", num_envs=512,     # 512 worlds, one jitted step
                              vectorization_mode="vector_entry_point")

or, without the import, ``gymnasium.make("sourceseek_jax.gym_env:SourceSeek-v0")``.
Keyword arguments are ``EnvConfig`` fields, replacing the preset's.  Observations are float32 vectors
laid out as ``observation.layout``; actions are the seven velocity
set-points.  An episode ends in the env itself (goal, collision, or its
horizon), so no ``TimeLimit`` is added.  The vector env resets a finished
world in the same step (``AutoresetMode.SAME_STEP``): the last observation of
the ended episode is in ``info["final_obs"]``, flagged by ``info["_final_obs"]``.
Every step crosses from NumPy to JAX and back; for training, the jitted loop
in ``sourceseek_jax.agents.dqn.train`` is the fast path.
"""

from __future__ import annotations

import dataclasses

import gymnasium
import jax
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from sourceseek_jax import observation
from sourceseek_jax.actions import NUM_ACTIONS
from sourceseek_jax.config import PRESETS, EnvConfig
from sourceseek_jax.env import SourceSeekEnv
from sourceseek_jax.wrappers import AutoResetVecEnv

ENV_ID = "SourceSeek-v0"
IDEAL_ENV_ID = "SourceSeekIdeal-v0"
#: The preset whose worlds each id builds.
PRESET_OF_ID = {ENV_ID: "default", IDEAL_ENV_ID: "ideal"}
#: Per-world metrics copied into ``info`` (NumPy arrays in the vector env).
INFO_KEYS = ("success", "collision", "distance_m", "signal", "episode_return", "episode_length")


def _config(num_envs: int, preset: str, overrides: dict) -> EnvConfig:
    """The ``preset``'s worlds with ``overrides`` (``EnvConfig`` fields) replaced, ``num_envs`` of them."""
    if preset not in PRESETS:
        raise ValueError(f"{ENV_ID}: preset must be one of {', '.join(sorted(PRESETS))}, got {preset!r}")
    known = {f.name for f in dataclasses.fields(EnvConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise TypeError(f"{ENV_ID}: unknown EnvConfig field(s) {', '.join(unknown)}")
    return dataclasses.replace(PRESETS[preset]().env, **{**overrides, "num_envs": num_envs})


def _obs_space(config: EnvConfig) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, shape=(observation.size(config),), dtype=np.float32)


def _seed_key(np_random: np.random.Generator) -> jax.Array:
    return jax.random.key(int(np_random.integers(0, 2**31 - 1)))


class SourceSeekGymEnv(gymnasium.Env):
    """One world as a ``gymnasium.Env`` (a batch of one of the jitted worlds).

    With ``render_mode="rgb_array"``, ``render()`` returns the world as the
    render command draws it (``sourceseek_jax.frames``): MuJoCo's picture
    from behind the drone above a map of the arena with the path since the
    reset, (H, W, 3) uint8; the map alone where MuJoCo cannot make an OpenGL
    context (set ``MUJOCO_GL=egl`` before importing MuJoCo on a headless
    machine).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(self, render_mode: str | None = None, preset: str = "default", **config_overrides):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"{ENV_ID}: render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._view = None
        self._trace: list = []
        self.config = _config(1, preset, config_overrides)
        self._env = SourceSeekEnv(self.config)
        self._reset = jax.jit(jax.vmap(self._env.reset))
        self._step = jax.jit(jax.vmap(self._env.step))
        self.observation_space = _obs_space(self.config)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._state = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._state = self._reset(_seed_key(self.np_random)[None])
        self._close_view()
        self._trace = [self._picture_state()] if self.render_mode is not None else []
        return np.asarray(self._state.obs[0]), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError(f"{ENV_ID}: call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"{ENV_ID}: action must be an integer in [0, {NUM_ACTIONS}), got {action!r}")
        self._state = self._step(self._state, np.asarray([action], np.int32))
        s = jax.device_get(self._state)
        if self.render_mode is not None:
            self._trace.append(self._picture_state())
        info = {k: float(s.metrics[k][0]) for k in INFO_KEYS}
        return s.obs[0], float(s.reward[0]), bool(s.terminated[0]), bool(s.truncated[0]), info

    def _picture_state(self):
        """What a picture needs of the world now: position, attitude, source, reading."""
        s = jax.device_get(self._state)
        qpos = np.asarray(s.data.qpos[0])
        return (
            qpos[:3],
            qpos[3:7],
            np.asarray(s.source_pos[0]),
            float(s.obs[0][observation.layout(self.config)["signal"]][0]),
        )

    def render(self):
        """The world now as (H, W, 3) uint8 with ``render_mode="rgb_array"``; None otherwise."""
        if self.render_mode is None:
            return None
        if self._state is None:
            raise RuntimeError(f"{ENV_ID}: call reset() before render()")
        from sourceseek_jax import frames  # MuJoCo's renderer and matplotlib: only with render_mode

        if self._view is None:
            world = jax.tree.map(lambda x: x[0], self._state)
            gl = frames.gl_reason(self.config.scene_path) is None
            self._view = frames.EpisodeView(self.config, world, ENV_ID, self.config.max_episode_steps, gl)
        positions, attitude, source, signal = (np.asarray(x) for x in zip(*self._trace, strict=True))
        t = len(self._trace) - 1
        return self._view.frame(positions, attitude, source, signal, t, None)

    def _close_view(self):
        if self._view is not None:
            self._view.close()
            self._view = None

    def close(self):
        self._close_view()
        super().close()


class SourceSeekVectorEnv(VectorEnv):
    """``num_envs`` worlds stepped by one jitted call; finished worlds reset in the same step."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 512, preset: str = "default", **config_overrides):
        self.config = _config(num_envs, preset, config_overrides)
        self.num_envs = num_envs
        self._vec = AutoResetVecEnv(SourceSeekEnv(self.config))
        self._reset = jax.jit(self._vec.reset)
        self._step = jax.jit(self._vec.step)
        self.single_observation_space = _obs_space(self.config)
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(num_envs, observation.size(self.config)), dtype=np.float32
        )
        self.action_space = spaces.MultiDiscrete(np.full(num_envs, NUM_ACTIONS))
        self._state = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        keys = jax.random.split(_seed_key(self.np_random), self.num_envs)
        self._state = self._reset(keys)
        return np.asarray(self._state.obs), {}

    def step(self, actions):
        if self._state is None:
            raise RuntimeError(f"{ENV_ID}: call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,) or not self.action_space.contains(actions.astype(np.int64)):
            raise ValueError(f"{ENV_ID}: actions must be {self.num_envs} integers in [0, {NUM_ACTIONS})")
        self._state = self._step(self._state, actions.astype(np.int32))
        s = jax.device_get(self._state)
        done = s.terminated | s.truncated
        info = {k: np.asarray(s.metrics[k]) for k in INFO_KEYS}
        info["final_obs"] = np.where(done[:, None], s.final_obs, np.nan).astype(np.float32)
        info["_final_obs"] = done
        return s.obs, s.reward.astype(np.float32), s.terminated, s.truncated, info


for _id, _preset in PRESET_OF_ID.items():
    gymnasium.register(
        _id,
        entry_point="sourceseek_jax.gym_env:SourceSeekGymEnv",
        vector_entry_point="sourceseek_jax.gym_env:SourceSeekVectorEnv",
        kwargs={"preset": _preset},
    )
