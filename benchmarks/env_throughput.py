"""Env steps/s of the batched worlds, against C MuJoCo stepping the same quadrotor.

Reproduce: ``python benchmarks/env_throughput.py [--num-envs 512] [--steps 50]``.

Prints, measured in this run on this machine:
  * env steps/s (one env step = one control period of ``substeps`` physics steps,
    with controller, forest checks, depth rays, sensor, reward and auto-reset),
    and the physics steps/s it implies;
  * MJX alone stepping the same model with constant rotor commands;
  * C MuJoCo's ``mujoco.rollout`` stepping the same model with the same constant
    commands, one thread per core;
  * the ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import jax

sys.path.insert(0, os.path.dirname(__file__))
from _common import best_of, command_line, machine_line  # noqa: E402
from physics import measure_c, measure_mjx  # noqa: E402

from sourceseek_jax.config import EnvConfig  # noqa: E402
from sourceseek_jax.env import SourceSeekEnv  # noqa: E402
from sourceseek_jax.hostdevices import cpu_cores  # noqa: E402
from sourceseek_jax.wrappers import AutoResetVecEnv  # noqa: E402


def measure_env(cfg: EnvConfig, steps: int) -> float:
    vec = AutoResetVecEnv(SourceSeekEnv(cfg))
    n = cfg.num_envs

    @jax.jit
    def run(states, key):
        def body(carry, k):
            return vec.step(carry, jax.random.randint(k, (n,), 0, 7)), None

        return jax.lax.scan(body, states, jax.random.split(key, steps))[0]

    states = jax.jit(vec.reset)(jax.random.split(jax.random.key(0), n))
    holder = {"s": states}

    def call():
        holder["s"] = run(holder["s"], jax.random.key(1))
        return holder["s"]

    return n * steps / best_of(call)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=512)
    parser.add_argument("--steps", type=int, default=50, help="control steps per timed call")
    args = parser.parse_args(argv)
    cfg = EnvConfig(num_envs=args.num_envs)
    threads = cpu_cores()
    env_sps = measure_env(cfg, args.steps)
    mjx_pps = measure_mjx(cfg.num_envs, args.steps * cfg.substeps, devices=1)
    c_pps = measure_c(cfg.num_envs, args.steps * cfg.substeps, threads)
    result = {
        "benchmark": "env_throughput",
        "num_envs": cfg.num_envs,
        "substeps": cfg.substeps,
        "env_steps_per_s": round(env_sps),
        "env_physics_steps_per_s": round(env_sps * cfg.substeps),
        "mjx_physics_steps_per_s": round(mjx_pps),
        "c_mujoco_physics_steps_per_s": round(c_pps),
        "c_mujoco_threads": threads,
        "env_vs_c_mujoco": round(env_sps * cfg.substeps / c_pps, 3),
        "mjx_vs_c_mujoco": round(mjx_pps / c_pps, 3),
        "target_env_steps_per_s": 25000,
    }
    print(machine_line())
    print(command_line())
    print(json.dumps(result))
    print(f"{'what':<44}{'steps/s':>12}")
    print(f"{'env steps (full task, ' + str(cfg.num_envs) + ' worlds)':<44}{env_sps:>12,.0f}")
    print(f"{'  = physics steps inside the env':<44}{env_sps * cfg.substeps:>12,.0f}")
    print(f"{'MJX physics alone (same model)':<44}{mjx_pps:>12,.0f}")
    print(f"{'C MuJoCo rollout, ' + str(threads) + ' threads':<44}{c_pps:>12,.0f}")
    print(
        f"env physics / C MuJoCo: {result['env_vs_c_mujoco']:.2f}x   MJX / C MuJoCo: {result['mjx_vs_c_mujoco']:.2f}x"
    )
    verdict = "meets" if env_sps >= 25000 else "MISSES"
    print(f"target >= 25,000 env steps/s at 512 worlds: {verdict} ({env_sps:,.0f})")


if __name__ == "__main__":
    main()
