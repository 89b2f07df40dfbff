"""The bare quadrotor stepped by MJX (one device, one device per core) and by C MuJoCo.

Reproduce: ``python benchmarks/physics.py [--num-envs 512] [--steps 500]``.

Same model (``scenes/quadrotor.xml`` with the training flags), same worlds,
same number of physics steps with constant hover thrust, in one run:

* MJX, ``vmap`` over the worlds under ``jit``, on one XLA device;
* MJX with the worlds sharded over one host device per core;
* C MuJoCo's ``mujoco.rollout`` with one thread per core.

Each MJX point runs in its own process (the device count is fixed when JAX
starts).  Target on 2 cores: MJX on all cores at least 0.5x C MuJoCo.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
TARGET = 0.5


def measure_mjx(num_envs: int, steps: int, devices: int) -> float:
    import jax
    import jax.numpy as jnp
    from _common import best_of
    from jax.sharding import NamedSharding
    from jax.sharding import PartitionSpec as P

    from sourceseek_jax.config import EnvConfig
    from sourceseek_jax.env import SourceSeekEnv
    from sourceseek_jax.physics import mjx
    from sourceseek_jax.sharding import make_mesh
    from sourceseek_jax.wrappers import WORLDS

    quad = SourceSeekEnv(EnvConfig(num_envs=num_envs)).quadrotor
    hover = quad.mj_model.body_subtreemass[0] * 9.81 / 4
    data = jax.vmap(quad.init_data)(jnp.tile(jnp.array([0.0, 0.0, 2.0]), (num_envs, 1)))
    data = data.replace(ctrl=jnp.full((num_envs, 4), hover))
    worlds = NamedSharding(make_mesh(devices), P(WORLDS))
    data = jax.device_put(data, jax.tree.map(lambda _: worlds, data))
    shardings = jax.tree.map(lambda _: worlds, data)

    def run(d):
        def body(d, _):
            return jax.vmap(mjx.step, in_axes=(None, 0))(quad.mjx_model, d), None

        return jax.lax.scan(body, d, None, length=steps)[0]

    run = jax.jit(run, in_shardings=(shardings,), out_shardings=shardings)
    return num_envs * steps / best_of(lambda: run(data), repeats=3)


def measure_c(num_envs: int, steps: int, threads: int) -> float:
    import mujoco
    import numpy as np
    from _common import best_of
    from mujoco import rollout

    from sourceseek_jax.config import EnvConfig
    from sourceseek_jax.physics import load_model

    cfg = EnvConfig()
    model = load_model(cfg.scene_path, cfg.physics_dt_s)
    hover = model.body_subtreemass[0] * 9.81 / 4
    datas = [mujoco.MjData(model) for _ in range(threads)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, datas[0], state0, spec)
    initial = np.tile(state0, (num_envs, 1))
    control = np.full((num_envs, steps, model.nu), hover)
    with rollout.Rollout(nthread=threads) as runner:
        return num_envs * steps / best_of(lambda: runner.rollout(model, datas, initial, control), repeats=3)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=512)
    parser.add_argument("--steps", type=int, default=500, help="physics steps per timed call")
    parser.add_argument("--point", nargs=2, help=argparse.SUPPRESS)  # what devices|threads
    args = parser.parse_args(argv)
    sys.path.insert(0, HERE)
    if args.point:
        what, count = args.point[0], int(args.point[1])
        fn = measure_mjx if what == "mjx" else measure_c
        print(json.dumps({"steps_per_s": fn(args.num_envs, args.steps, count)}))
        return

    from _common import command_line, machine_line, run_with_devices

    from sourceseek_jax.hostdevices import cpu_cores

    cores = cpu_cores()
    common = ["--num-envs", str(args.num_envs), "--steps", str(args.steps)]

    def point(what, count, devices):
        return run_with_devices(__file__, [*common, "--point", what, str(count)], devices)["steps_per_s"]

    mjx_1 = point("mjx", 1, 1)
    mjx_all = point("mjx", cores, cores)
    c_all = point("c", cores, 1)
    result = {
        "benchmark": "physics",
        "num_envs": args.num_envs,
        "physics_steps": args.steps,
        "cores": cores,
        "mjx_1dev_steps_per_s": round(mjx_1),
        "mjx_all_cores_steps_per_s": round(mjx_all),
        "c_mujoco_steps_per_s": round(c_all),
        "mjx_all_vs_1dev": round(mjx_all / mjx_1, 2),
        "mjx_1dev_vs_c": round(mjx_1 / c_all, 3),
        "mjx_all_vs_c": round(mjx_all / c_all, 3),
        "target_mjx_all_vs_c": TARGET,
    }
    print(machine_line())
    print(command_line())
    print(json.dumps(result))
    print(f"{'quadrotor, ' + str(args.num_envs) + ' worlds':<40}{'physics steps/s':>16}{'/ C MuJoCo':>12}")
    for label, value in (
        ("MJX, 1 device", mjx_1),
        (f"MJX, {cores} host devices (1 per core)", mjx_all),
        (f"C MuJoCo rollout, {cores} threads", c_all),
    ):
        print(f"{label:<40}{value:>16,.0f}{value / c_all:>12.2f}")
    verdict = "meets" if mjx_all / c_all >= TARGET else "MISSES"
    print(f"target MJX on all cores >= {TARGET}x C MuJoCo: {verdict} ({mjx_all / c_all:.2f}x)")


if __name__ == "__main__":
    main()
