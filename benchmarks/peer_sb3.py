"""Stable-Baselines3 DQN on the same task, against our trainer, in one run.

Reproduce: ``pip install -e '.[bench]' && python benchmarks/peer_sb3.py``.

What a user would pick instead of this trainer: SB3's DQN (PyTorch, CPU) on
``SourceSeekIdeal-v0`` through the gymnasium adapter and ``sourceseek_jax.sb3``.  Measured here, env steps/s
of ``model.learn`` after a warm-up:

* SB3 with its defaults (one world, ``MlpPolicy``, batch 32, a gradient step
  every 4 env steps), and
* SB3 at our replay ratio: the 512-world vector env, batch 512, one gradient
  step per 512 env steps, learning after 20 x 512 steps, an MLP of our dense
  widths (512, 64),

against our whole training loop (the ``ideal`` preset: SourceSeekIdeal-v0's task; 512 worlds, sharded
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

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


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

    import sourceseek_jax.gym_env  # noqa: F401  (registers SourceSeekIdeal-v0)
    from sourceseek_jax.hostdevices import cpu_cores
    from sourceseek_jax.sb3 import make_vec_env

    cores = cpu_cores()
    torch.set_num_threads(cores)
    num_envs, batch = 512, 512

    defaults = DQN("MlpPolicy", gymnasium.make("SourceSeekIdeal-v0"), seed=0, device="cpu")
    sb3_default = time_learn(defaults, warmup=500, steps=args.default_steps)
    del defaults

    matched = DQN(
        "MlpPolicy",
        make_vec_env(num_envs, preset="ideal"),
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
