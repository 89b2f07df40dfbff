"""Stable-Baselines3 DQN on the same task, against our trainer, in one run.

Reproduce: ``pip install -e '.[bench]' && python benchmarks/peer_sb3.py``.

What a user would pick instead of this trainer: SB3's DQN (PyTorch, CPU) on
``SourceSeek-v0`` through the gymnasium adapter.  Measured here, env steps/s
of ``model.learn`` after a warm-up:

* SB3 with its defaults (one world, ``MlpPolicy``, batch 32, a gradient step
  every 4 env steps), and
* SB3 at our replay ratio: the 512-world vector env, batch 512, one gradient
  step per 512 env steps, learning after 20 x 512 steps, an MLP of our dense
  widths (512, 64),

against our whole training loop (the ``ideal`` preset: SourceSeek-v0's task; 512 worlds, sharded
over one host device per core), measured in a fresh process in the same run.
These are secondary figures: SB3 steps our own jitted env, so at the matched
ratio it runs near the env's speed.  What separates the two learners is how
soon each solves the task: ``time_to_solve.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def sb3_vec_env(num_envs: int, reward_scale: float = 1.0, **config_overrides):
    """Our gymnasium vector env as an SB3 ``VecEnv`` (SB3 does not take gymnasium's).

    Rewards are the task's times ``reward_scale``; ``config_overrides`` are ``EnvConfig`` fields.
    """
    from stable_baselines3.common.vec_env import VecEnv

    from sourceseek_jax.gym_env import SourceSeekVectorEnv

    class JaxWorlds(VecEnv):
        def __init__(self):
            self.worlds = SourceSeekVectorEnv(num_envs=num_envs, **config_overrides)
            super().__init__(num_envs, self.worlds.single_observation_space, self.worlds.single_action_space)
            self._actions = None
            self._seed = 0

        def reset(self):
            obs, _ = self.worlds.reset(seed=self._seed)
            return obs

        def step_async(self, actions):
            self._actions = actions

        def step_wait(self):
            obs, reward, terminated, truncated, info = self.worlds.step(self._actions)
            done = terminated | truncated
            infos = [{} for _ in range(num_envs)]
            for i in np.flatnonzero(done):
                infos[i] = {
                    "terminal_observation": info["final_obs"][i],
                    "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                }
            return obs, reward * np.float32(reward_scale), done, infos

        def seed(self, seed=None):
            self._seed = 0 if seed is None else seed
            return [self._seed] * num_envs

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.worlds, attr_name)] * num_envs

        def set_attr(self, attr_name, value, indices=None):
            setattr(self.worlds, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [None] * num_envs

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * num_envs

    return JaxWorlds()


def time_learn(model, warmup: int, steps: int) -> float:
    """Env steps/s of ``model.learn`` over ``steps`` env steps, after ``warmup`` of them."""
    model.learn(total_timesteps=warmup)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--default-steps", type=int, default=5000, help="env steps timed, SB3 defaults")
    parser.add_argument("--matched-iterations", type=int, default=40, help="512-world steps timed, matched ratio")
    args = parser.parse_args(argv)

    import gymnasium
    import torch
    from _common import command_line, machine_line, run_with_devices
    from stable_baselines3 import DQN

    import sourceseek_jax.gym_env  # noqa: F401  (registers SourceSeek-v0)
    from sourceseek_jax.hostdevices import cpu_cores

    cores = cpu_cores()
    torch.set_num_threads(cores)
    num_envs, batch = 512, 512

    defaults = DQN("MlpPolicy", gymnasium.make("SourceSeek-v0"), seed=0, device="cpu")
    sb3_default = time_learn(defaults, warmup=500, steps=args.default_steps)
    del defaults

    matched = DQN(
        "MlpPolicy",
        sb3_vec_env(num_envs),
        buffer_size=524288,
        learning_starts=20 * num_envs,
        batch_size=batch,
        train_freq=1,  # one vector step = 512 env steps
        gradient_steps=1,
        target_update_interval=10 * num_envs,
        policy_kwargs={"net_arch": [512, 64]},
        seed=0,
        device="cpu",
    )
    sb3_matched = time_learn(matched, warmup=25 * num_envs, steps=args.matched_iterations * num_envs)
    del matched

    ours = run_with_devices(
        os.path.join(HERE, "train_throughput.py"), ["--point", str(num_envs), "50", "1", str(cores)], cores
    )["env_steps_per_s"]
    result = {
        "benchmark": "peer_sb3",
        "num_envs": num_envs,
        "sb3_defaults_env_steps_per_s": round(sb3_default, 1),
        "sb3_matched_env_steps_per_s": round(sb3_matched, 1),
        "ours_env_steps_per_s": ours,
        "ours_devices": cores,
        "ours_vs_sb3_matched": round(ours / sb3_matched, 1),
        "ours_vs_sb3_defaults": round(ours / sb3_default, 1),
    }
    print(machine_line())
    print(command_line())
    print(json.dumps(result))
    print(f"{'trainer':<58}{'env steps/s':>12}{'ours / it':>10}")
    for label, value in (
        ("SB3 DQN, defaults (1 world, batch 32, update every 4 steps)", sb3_default),
        (f"SB3 DQN, our ratio ({num_envs} worlds, batch {batch}, 1 update/{num_envs} steps)", sb3_matched),
        (f"sourceseek_jax, ideal preset ({cores} host devices)", ours),
    ):
        print(f"{label:<58}{value:>12,.0f}{ours / value:>10.1f}")


if __name__ == "__main__":
    main()
