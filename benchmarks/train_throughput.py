"""Env steps/s of the whole training loop, against the worlds stepped alone.

Reproduce: ``python benchmarks/train_throughput.py [--num-envs 512] [--iterations 50]``.

Measures, in this run on this machine, the default preset's scanned epoch
(act, step every world, store, one gradient update per iteration) with a full
replay, its compile time, the replay's bytes per transition, and, as the
reference, the same epoch with learning switched off (acting and stepping
only).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import jax

sys.path.insert(0, os.path.dirname(__file__))
from _common import command_line, machine_line  # noqa: E402

from sourceseek_jax import replay as replay_lib  # noqa: E402
from sourceseek_jax.config import Config, default_config  # noqa: E402
from sourceseek_jax.dqn import make_train  # noqa: E402


def measure(config: Config, repeats: int = 3) -> tuple[float, float, float]:
    """(env steps/s, compile seconds, replay bytes per transition) of one epoch."""
    trainer = make_train(config)
    carry = jax.jit(trainer.init)(trainer.root_key())
    t0 = time.perf_counter()
    epoch = jax.jit(trainer.run_epoch, donate_argnums=0).lower(carry).compile()
    compile_s = time.perf_counter() - t0
    per_transition = replay_lib.bytes_per_transition(carry.replay)
    carry, _ = epoch(carry)  # warm-up; also puts data into the replay
    jax.block_until_ready(carry)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        carry, metrics = epoch(carry)
        jax.block_until_ready(metrics)
        best = min(best, time.perf_counter() - t0)
    steps = config.env.num_envs * config.train.iterations_per_epoch * config.train.num_seeds
    return steps / best, compile_s, per_transition


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=512)
    parser.add_argument("--iterations", type=int, default=50, help="iterations per timed epoch")
    args = parser.parse_args(argv)
    base = default_config()
    env = dataclasses.replace(base.env, num_envs=args.num_envs)
    train = dataclasses.replace(base.train, iterations_per_epoch=args.iterations, learning_starts=0)
    config = Config(env=env, train=train)
    sps, compile_s, per_transition = measure(config)
    ref_sps, _, _ = measure(Config(env=env, train=dataclasses.replace(train, learning_starts=10**9)))
    obs_plus = env.obs_size * 4 + 1 + 4 + 2
    result = {
        "benchmark": "train_throughput",
        "num_envs": env.num_envs,
        "substeps": env.substeps,
        "train_env_steps_per_s": round(sps),
        "collect_only_env_steps_per_s": round(ref_sps),
        "train_vs_collect_only": round(sps / ref_sps, 3),
        "compile_s": round(compile_s, 1),
        "replay_bytes_per_transition": per_transition,
        "replay_bytes_ratio_to_one_obs_plus_fields": round(per_transition / obs_plus, 3),
        "target_train_env_steps_per_s": 20000,
        "target_compile_s": 60,
    }
    print(machine_line())
    print(command_line())
    print(json.dumps(result))
    print(f"{'what':<48}{'value':>12}")
    print(f"{'training loop, env steps/s (' + str(env.num_envs) + ' worlds)':<48}{sps:>12,.0f}")
    print(f"{'collect only (act + step + store), env steps/s':<48}{ref_sps:>12,.0f}")
    print(f"{'training / collect only':<48}{sps / ref_sps:>12.2f}")
    print(f"{'compile one epoch, s':<48}{compile_s:>12.1f}")
    print(f"{'replay bytes per transition':<48}{per_transition:>12.1f}")
    print(f"{'  / (one observation + action, reward, flags)':<48}{per_transition / obs_plus:>12.3f}")
    print(
        f"target >= 20,000 env steps/s: {'meets' if sps >= 20000 else 'MISSES'} ({sps:,.0f}); "
        f"compile < 60 s: {'meets' if compile_s < 60 else 'MISSES'} ({compile_s:.1f} s)"
    )


if __name__ == "__main__":
    main()
