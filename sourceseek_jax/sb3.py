"""Stable-Baselines3 adapter: the jitted worlds as an SB3 ``VecEnv``.

SB3 does not take gymnasium's vector envs, so ``make_vec_env`` wraps
``gym_env.SourceSeekVectorEnv`` in SB3's own ``VecEnv`` interface::

    from stable_baselines3 import DQN
    from sourceseek_jax.sb3 import make_vec_env

    venv = make_vec_env(512)                  # 512 worlds of the default task, one jitted step
    DQN("MlpPolicy", venv, batch_size=512).learn(100_000)

SB3 (and torch) are not dependencies of this package: ``pip install
stable-baselines3`` first (``pip install -e '.[bench]'`` in a checkout).  A
finished world resets in the same step; its last observation is in
``infos[i]["terminal_observation"]``, and ``"TimeLimit.truncated"`` marks an
episode cut by its horizon rather than ended by the goal or a collision, as
SB3's own vector envs report them.
"""

from __future__ import annotations

import numpy as np


class WorldsAdapter:
    """SB3's ``VecEnv`` methods over ``SourceSeekVectorEnv``; ``make_vec_env`` mixes it into SB3's base class.

    Kept apart from SB3's class so its behaviour can be tested where SB3 is not installed.
    """

    def __init__(self, num_envs: int, reward_scale: float = 1.0, preset: str = "default", **config_overrides):
        from sourceseek_jax.gym_env import SourceSeekVectorEnv  # gymnasium, an extra: only when built

        self.worlds = SourceSeekVectorEnv(num_envs=num_envs, preset=preset, **config_overrides)
        self.reward_scale = np.float32(reward_scale)
        self._actions = None
        self._seed = 0
        self._init_base(num_envs, self.worlds.single_observation_space, self.worlds.single_action_space)

    def _init_base(self, num_envs, observation_space, action_space) -> None:
        """SB3's ``VecEnv.__init__``; the plain adapter only keeps what it needs."""
        self.num_envs = num_envs
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self):
        obs, _ = self.worlds.reset(seed=self._seed)
        return obs

    def step_async(self, actions):
        self._actions = actions

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.worlds.step(self._actions)
        done = terminated | truncated
        infos = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(done):
            infos[i] = {
                "terminal_observation": info["final_obs"][i],
                "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
            }
        return obs, reward * self.reward_scale, done, infos

    def step(self, actions):
        self.step_async(actions)
        return self.step_wait()

    def seed(self, seed=None):
        self._seed = 0 if seed is None else int(seed)
        return [self._seed] * self.num_envs

    def close(self):
        self.worlds.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.worlds, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.worlds, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [None] * len(self._indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._indices(indices))

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)


def make_vec_env(num_envs: int = 512, reward_scale: float = 1.0, preset: str = "default", **config_overrides):
    """``num_envs`` worlds of ``preset`` as an SB3 ``VecEnv``; rewards are the task's times ``reward_scale``.

    ``config_overrides`` are ``EnvConfig`` fields.  Raises ``ImportError`` naming
    the install when Stable-Baselines3 is missing.
    """
    try:
        from stable_baselines3.common.vec_env import VecEnv
    except ImportError:
        raise ImportError("the SB3 adapter needs Stable-Baselines3: pip install stable-baselines3") from None

    class SourceSeekSB3VecEnv(WorldsAdapter, VecEnv):
        def _init_base(self, num_envs, observation_space, action_space) -> None:
            VecEnv.__init__(self, num_envs, observation_space, action_space)

    return SourceSeekSB3VecEnv(num_envs, reward_scale, preset, **config_overrides)
