"""Env steps/s of the whole training loop, on one device and on one device per core.

Reproduce: ``python benchmarks/train_throughput.py [--num-envs 512 2048 8192] [--iterations 50]``.

Measures, in this run on this machine, the ``ideal`` preset's scanned epoch
(the task of #3's target) (act, step every world, store, one gradient update
per iteration) with a full replay, for each world count:

* on one XLA device (XLA's default on CPU, every core in one device), and
* with the worlds sharded over one host device per core (``train.py``'s
  default), with the same epoch, acting and stepping only, as the reference
  of what the loop costs beyond collection;

plus compile time and the replay's bytes per transition; and the ``default``
preset's epoch (the realistic task, with the onboard filter) at the first
world count, on one device and on one per core, beside the ideal task's.
Each point runs in its own process, because the host device count is fixed
when JAX starts.
Also measured in the same run: C MuJoCo's ``mujoco.rollout`` on the bare
quadrotor with one thread per core, as env steps/s (physics steps / the
physics steps of one action): the physics-only ceiling.  The loop against
collect-only and against that ceiling are secondary figures; what a user
feels is the time to a solved task (``time_to_solve.py``).  Writes
``train_throughput.png`` (env steps/s against worlds) to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
TARGETS = {"train_1dev_512": 20000, "compile_s": 60}


def measure(num_envs: int, iterations: int, learn: bool, devices: int, repeats: int = 3, preset: str = "ideal") -> dict:
    """One point of ``preset``, in this process (JAX already configured for ``devices``)."""
    from _common import time_epoch

    from sourceseek_jax import observation
    from sourceseek_jax import replay as replay_lib
    from sourceseek_jax.agents.dqn.train import make_train
    from sourceseek_jax.config import PRESETS, Config
    from sourceseek_jax.sharding import make_mesh

    base = PRESETS[preset]()
    env = dataclasses.replace(base.env, num_envs=num_envs)
    train = dataclasses.replace(
        base.train, iterations_per_epoch=iterations, learning_starts=0, updates_per_iteration=1 if learn else 0
    )
    config = Config(env=env, train=train)
    trainer = make_train(config, make_mesh(devices) if devices > 1 else None)
    carry = trainer.placement.init(trainer.init, trainer.root_key())
    compile_s, best = time_epoch(trainer, carry, repeats)
    return {
        "preset": preset,
        "num_envs": num_envs,
        "devices": devices,
        "learn": learn,
        "env_steps_per_s": round(num_envs * iterations / best),
        "compile_s": round(compile_s, 1),
        "replay_bytes_per_transition": replay_lib.bytes_per_transition(carry.replay),
        "obs_plus_fields_bytes": replay_lib.transition_bytes(observation.size(env)),
    }


def run_point(num_envs: int, iterations: int, learn: bool, devices: int, preset: str = "ideal") -> dict:
    """``measure`` in a fresh process with ``devices`` host devices."""
    from _common import run_with_devices

    args = ["--point", str(num_envs), str(iterations), str(int(learn)), str(devices), "--preset", preset]
    return run_with_devices(__file__, args, devices)


def plot(results: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for devices in sorted({r["devices"] for r in results}):
        for learn, style in ((True, "-o"), (False, "--s")):
            pts = sorted(
                (r["num_envs"], r["env_steps_per_s"])
                for r in results
                if r["devices"] == devices and r["learn"] == learn
            )
            if pts:
                label = f"{'training loop' if learn else 'collect only'}, {devices} device{'s' if devices > 1 else ''}"
                ax.plot(*zip(*pts, strict=True), style, label=label)
    ax.set_xscale("log", base=2)
    ax.set_xlabel("worlds")
    ax.set_ylabel("env steps / s")
    ax.set_title("Training throughput (ideal preset, 10 physics steps per action)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[512, 2048, 8192])
    parser.add_argument("--iterations", type=int, default=50, help="iterations per timed epoch")
    parser.add_argument("--devices", type=int, default=None, help="the many-device count (default: one per core)")
    parser.add_argument("--out", default=".", help="folder for train_throughput.png")
    parser.add_argument("--point", nargs=4, type=int, help=argparse.SUPPRESS)
    parser.add_argument("--preset", default="ideal", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.point:
        num_envs, iterations, learn, devices = args.point
        print(json.dumps(measure(num_envs, iterations, bool(learn), devices, preset=args.preset)))
        return

    sys.path.insert(0, HERE)
    from _common import command_line

    from sourceseek_jax.hostdevices import cpu_cores

    many = args.devices or cpu_cores()
    results = []
    for n in args.num_envs:
        for devices in sorted({1, many}):
            for learn in (True, False):
                results.append(run_point(n, args.iterations, learn, devices))
                print(json.dumps({"benchmark": "train_throughput_point", **results[-1]}), flush=True)
    realistic = {}  # the default preset at the first world count, by device count
    for devices in sorted({1, many}):
        realistic[devices] = run_point(args.num_envs[0], args.iterations, True, devices, preset="default")
        print(json.dumps({"benchmark": "train_throughput_point", **realistic[devices]}), flush=True)
    default_compile_s = max(r["compile_s"] for r in realistic.values())

    def sps(n, devices, learn=True):
        return next(
            r["env_steps_per_s"] for r in results if (r["num_envs"], r["devices"], r["learn"]) == (n, devices, learn)
        )

    from physics import measure_c

    from sourceseek_jax.config import EnvConfig

    env = EnvConfig()
    per_action = round(env.control_period_s / env.physics_dt_s)
    c_env_steps = round(measure_c(args.num_envs[0], 500, many) / per_action)
    first = results[0]
    per_transition = first["replay_bytes_per_transition"]
    ratio = per_transition / first["obs_plus_fields_bytes"]
    n0 = args.num_envs[0]
    compile_s = max(r["compile_s"] for r in results if r["learn"])
    summary = {
        "benchmark": "train_throughput",
        "num_envs": n0,
        "devices": many,
        "train_env_steps_per_s_1dev": sps(n0, 1),
        "train_env_steps_per_s_all": sps(n0, many),
        "all_vs_1dev": round(sps(n0, many) / sps(n0, 1), 2),
        "collect_only_env_steps_per_s_all": sps(n0, many, False),
        "train_vs_collect_only_all": round(sps(n0, many) / sps(n0, many, False), 2),
        "c_mujoco_physics_only_env_steps_per_s": c_env_steps,
        "train_vs_c_mujoco_physics_only": round(sps(n0, many) / c_env_steps, 3),
        "default_preset_env_steps_per_s_1dev": realistic[1]["env_steps_per_s"],
        "default_preset_env_steps_per_s_all": realistic[many]["env_steps_per_s"],
        "default_vs_ideal_all": round(realistic[many]["env_steps_per_s"] / sps(n0, many), 3),
        "default_vs_c_mujoco_physics_only": round(realistic[many]["env_steps_per_s"] / c_env_steps, 3),
        "default_preset_compile_s": default_compile_s,
        "compile_s_max": compile_s,
        "replay_bytes_per_transition": per_transition,
        "replay_bytes_ratio_to_one_obs_plus_fields": round(ratio, 3),
        "targets": TARGETS,
    }
    from _common import machine_line

    print(machine_line())
    print(command_line())
    print(json.dumps(summary))
    print(f"{'worlds':>8}{'1 device':>14}{f'{many} devices':>14}{'ratio':>8}{'collect only':>14}{'compile s':>11}")
    for n in args.num_envs:
        c = max(r["compile_s"] for r in results if r["num_envs"] == n and r["learn"])
        one, all_, collect = sps(n, 1), sps(n, many), sps(n, many, False)
        print(f"{n:>8}{one:>14,}{all_:>14,}{all_ / one:>8.2f}{collect:>14,}{c:>11.1f}")
    print(f"(training-loop env steps/s; 'collect only' = act + step + store on {many} devices)")
    print(
        f"replay: {per_transition:.1f} bytes per transition = {ratio:.3f} x (one observation + action, reward, flags)"
    )
    loop = sps(n0, many)
    print(
        f"at {n0} worlds on {many} devices, the training loop runs {loop / sps(n0, many, False):.2f}x collect only "
        f"and {loop / c_env_steps:.3f}x C MuJoCo's physics alone ({c_env_steps:,} env steps/s = physics steps / "
        f"{per_action}, {many} threads)"
    )
    default = realistic[many]["env_steps_per_s"]
    print(
        f"default preset (the realistic task, onboard filter) at {n0} worlds: {default:,} env steps/s on {many} "
        f"devices ({realistic[1]['env_steps_per_s']:,} on 1) = {default / loop:.2f}x the ideal task's and "
        f"{default / c_env_steps:.3f}x C MuJoCo's physics alone; compiled in {default_compile_s:.1f} s"
    )
    one = sps(n0, 1)
    what = f"#3 target >= 20,000 env steps/s at {n0} worlds, one XLA device"
    print(f"{what}: {'meets' if one >= TARGETS['train_1dev_512'] else 'MISSES'} ({one:,})")
    compiled = "meets" if compile_s < TARGETS["compile_s"] else "MISSES"
    print(f"compile < {TARGETS['compile_s']} s: {compiled} ({compile_s:.1f} s)")
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "train_throughput.png")
    plot(results, path)
    print(f"plot: {path}")


if __name__ == "__main__":
    main()
