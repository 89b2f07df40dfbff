"""Greedy evaluation on held-out worlds, against the classical baselines.

``python -m sourceseek_jax.evaluate --run runs/<name>`` restores the run's
latest checkpoint, flies ``--episodes`` held-out worlds with the greedy agent
and with every baseline (the same worlds for all), prints a table and writes
``eval.json`` (and, with ``--plots``, two PNGs) into the run directory.

Evaluation worlds come from ``fold_in(key(eval_seed), EVAL_DOMAIN)``; training
worlds from ``key(seed)``: different streams, checked by a test.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sourceseek_jax.agents.baselines import baseline_policies
from sourceseek_jax.agents.policy import FunctionPolicy, Policy, what_it_sees
from sourceseek_jax.config import EnvConfig
from sourceseek_jax.env import SourceSeekEnv
from sourceseek_jax.files import write_atomic

PROG = "evaluate"

EVAL_DOMAIN = 0x5EED_E7A1 % (2**31)
SCHEMA_VERSION = 1
OUTCOMES = ("success", "collision", "timeout")


def eval_keys(eval_seed: int, episodes: int) -> jax.Array:
    """Reset keys of the held-out worlds."""
    return jax.random.split(jax.random.fold_in(jax.random.key(eval_seed), EVAL_DOMAIN), episodes)


def rollout(env: SourceSeekEnv, policy: Policy, keys: jax.Array, record_path: bool = False):
    """Flies one episode in each world (no auto-reset) until all have ended.

    Returns:
      Dict of per-world arrays: ``outcome`` (0 success, 1 collision, 2 timeout),
      ``steps``, ``path_length_m``, ``start_distance_m``; with ``record_path``
      also ``positions`` (T, worlds, 3), NaN after a world's end.
    """
    n = keys.shape[0]
    max_steps = env.config.max_episode_steps
    states = jax.vmap(env.reset)(keys)
    policy_keys = jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)
    memory = jax.vmap(policy.init)(jax.vmap(lambda k: jax.random.fold_in(k, 2))(keys))

    def keep(done):
        return lambda new, old: jnp.where(done.reshape(done.shape + (1,) * (new.ndim - 1)), old, new)

    def advance(states, memory, done, t):
        act_keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(policy_keys, t)
        actions, new_memory = jax.vmap(policy.act)(memory, what_it_sees(policy, states), act_keys)
        stepped = jax.vmap(env.step)(states, actions)
        new_states = jax.tree.map(keep(done), stepped, states)
        new_memory = jax.tree.map(keep(done), new_memory, memory)
        return new_states, new_memory, done | stepped.terminated | stepped.truncated

    start = {"start_distance_m": jnp.linalg.norm(states.start_pos - states.source_pos, axis=-1)}
    if record_path:

        def body(carry, t):
            states, memory, done = carry
            states, memory, done_next = advance(states, memory, done, t)
            pos = jnp.where(done[:, None], jnp.nan, states.data.qpos[:, :3])
            return (states, memory, done_next), pos

        first = states.data.qpos[:, :3]
        (states, _, _), positions = jax.lax.scan(body, (states, memory, jnp.zeros(n, bool)), jnp.arange(max_steps))
        positions = jnp.concatenate([first[None], positions], axis=0)
    else:

        def cond(carry):
            _, _, done, t = carry
            return (t < max_steps) & ~jnp.all(done)

        def body(carry):
            states, memory, done, t = carry
            states, memory, done = advance(states, memory, done, t)
            return states, memory, done, t + 1

        states, _, _, _ = jax.lax.while_loop(cond, body, (states, memory, jnp.zeros(n, bool), jnp.int32(0)))
    m = states.metrics
    outcome = jnp.where(m["success"] > 0, 0, jnp.where(states.terminated, 1, 2))
    out = {
        "outcome": outcome,
        "steps": states.step_count,
        "path_length_m": states.path_length_m,
        "hit_trunk": m["hit_trunk"],
        "hit_ground": m["hit_ground"],
        "out_of_arena": m["out_of_arena"],
        **start,
    }
    if record_path:
        out["positions"] = positions
    return out


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a binomial rate."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(result: dict) -> dict:
    """The table row of one policy: rates with 95% CIs, steps and path efficiency."""
    outcome = np.asarray(result["outcome"])
    n = int(outcome.size)
    row: dict = {"episodes": n}
    for code, name in enumerate(OUTCOMES):
        count = int(np.sum(outcome == code))
        row[f"{name}_rate"] = count / n if n else 0.0
        row[f"{name}_rate_ci95"] = list(wilson_interval(count, n))
    won = outcome == 0
    steps = np.asarray(result["steps"])[won]
    row["mean_steps_to_source"] = float(steps.mean()) if steps.size else None
    row["median_steps_to_source"] = float(np.median(steps)) if steps.size else None
    path = np.asarray(result["path_length_m"])[won]
    straight = np.asarray(result["start_distance_m"])[won]
    row["path_efficiency"] = float(np.mean(straight / np.maximum(path, 1e-9))) if path.size else None
    crashed = outcome == 1
    row["collisions_by_cause"] = {
        k: int(np.sum(np.asarray(result[k])[crashed] > 0)) for k in ("hit_trunk", "hit_ground", "out_of_arena")
    }
    return row


def evaluate_policies(env_config: EnvConfig, policies: dict[str, Policy], episodes: int, eval_seed: int) -> dict:
    """Summaries of every policy on the same held-out worlds.

    Policies whose memories have the same structure and shapes share one compiled
    rollout: the policy is picked by an index (``lax.switch``), so the world's
    step, most of the program, compiles once per memory structure rather than
    once per policy.
    """
    env = SourceSeekEnv(env_config)
    keys = eval_keys(eval_seed, episodes)
    groups: dict = {}
    for name, policy in policies.items():
        memory = jax.eval_shape(policy.init, keys[0])
        layout = (jax.tree.structure(memory), tuple((x.shape, x.dtype) for x in jax.tree.leaves(memory)))
        groups.setdefault(layout, []).append(name)
    rows = {}
    for names in groups.values():
        run = jax.jit(
            lambda keys, index, names=names: rollout(env, _switched([policies[n] for n in names], index), keys)
        )
        for i, name in enumerate(names):
            rows[name] = summarize(jax.device_get(run(keys, jnp.int32(i))))
    return {name: rows[name] for name in policies}


def _switched(policies: list[Policy], index: jax.Array) -> FunctionPolicy:
    """One policy that acts as ``policies[index]`` (their memories share one structure)."""

    def act(memory, state, key):
        def branch(p):
            def run(memory, state, key):
                action, memory = p.act(memory, what_it_sees(p, state), key)
                return jnp.asarray(action, jnp.int32), memory

            return run

        return jax.lax.switch(index, [branch(p) for p in policies], memory, state, key)

    return FunctionPolicy(
        init=lambda key: jax.lax.switch(index, [p.init for p in policies], key), act=act, privileged=True
    )


def format_table(rows: dict) -> str:
    head = f"{'policy':<18}{'success':>20}{'collision':>20}{'timeout':>9}{'mean st':>9}{'median st':>10}{'path eff':>9}"
    lines = [head, "-" * len(head)]

    def rate(r, k):
        lo, hi = r[f"{k}_rate_ci95"]
        return f"{r[f'{k}_rate']:.3f} [{lo:.3f},{hi:.3f}]"

    def num(v, fmt):
        return format(v, fmt) if v is not None else "-"

    for name, r in rows.items():
        lines.append(
            f"{name:<18}{rate(r, 'success'):>20}{rate(r, 'collision'):>20}{r['timeout_rate']:>9.3f}"
            f"{num(r['mean_steps_to_source'], '.1f'):>9}{num(r['median_steps_to_source'], '.1f'):>10}"
            f"{num(r['path_efficiency'], '.3f'):>9}"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    from sourceseek_jax.agents.dqn.networks import make_policy
    from sourceseek_jax.checkpoint import CheckpointError
    from sourceseek_jax.cli import Parser, add_config_flags
    from sourceseek_jax.errors import UsageError, report
    from sourceseek_jax.runs import load_run

    parser = Parser(prog="python -m sourceseek_jax.evaluate", description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="run directory with checkpoints")
    parser.add_argument("--episodes", type=int, default=1000, help="held-out worlds per policy (default: 1000)")
    parser.add_argument("--eval-seed", type=int, default=0, help="seed of the held-out worlds (default: 0)")
    parser.add_argument("--seed-index", type=int, default=0, help="which seed of a --num-seeds run (default: 0)")
    parser.add_argument("--plots", action="store_true", help="also write trajectories.png and success_vs_trees.png")
    parser.add_argument("--sweep-episodes", type=int, default=300, help="worlds per tree count in the sweep plot")
    parser.add_argument("--no-baselines", action="store_true", help="evaluate the agent only")
    worlds = parser.add_argument_group("world overrides (not given: the run's own value; shown: EnvConfig's default)")
    add_config_flags(worlds, EnvConfig, EnvConfig(), "env", skip=("num_envs", "scene_path"))
    try:
        args = parser.parse_args(argv)
        if args.episodes < 1:
            raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
        run_dir = Path(args.run)
        if not (run_dir / "checkpoints").is_dir():
            raise UsageError(f"--run {run_dir}: no checkpoints directory there")
        run = load_run(run_dir)
        if not 0 <= args.seed_index < run.config.train.num_seeds:
            raise UsageError(
                f"--seed-index must be 0 to {run.config.train.num_seeds - 1} for this run, got {args.seed_index}"
            )
        overrides = {k.split(".", 1)[1]: v for k, v in vars(args).items() if k.startswith("env.")}
        env_config = dataclasses.replace(run.config.env, **overrides)
    except (UsageError, ValueError, CheckpointError) as err:
        return report(PROG, err)

    epoch = run.epoch
    policies = {"agent": make_policy(run.trainer.network, run.params(args.seed_index))}
    if not args.no_baselines:
        policies.update(baseline_policies(env_config))
    rows = evaluate_policies(env_config, policies, args.episodes, args.eval_seed)
    print(
        f"run {run_dir}, checkpoint after epoch {epoch}, {args.episodes} held-out worlds (eval seed {args.eval_seed})"
    )
    print(format_table(rows))
    summary = {
        "schema_version": SCHEMA_VERSION,
        "run": str(run_dir),
        "checkpoint_epoch": epoch,
        "episodes": args.episodes,
        "eval_seed": args.eval_seed,
        "env_overrides": overrides,
        "policies": rows,
    }
    if args.plots:
        from sourceseek_jax.plots import plot_success_vs_trees, plot_trajectories

        env = SourceSeekEnv(env_config)
        keys = eval_keys(args.eval_seed, 4)
        paths = {
            name: jax.device_get(jax.jit(lambda k, p=p: rollout(env, p, k, record_path=True))(keys))
            for name, p in policies.items()
        }
        worlds = jax.device_get(jax.vmap(env.reset)(keys))
        summary["plots"] = [str(plot_trajectories(env_config, worlds, paths, run_dir / "trajectories.png"))]
        sweep = {}
        for trees in (0, 20, 40, 80):
            cfg_t = dataclasses.replace(env_config, num_trees=trees)
            sweep_policies = {"agent": policies["agent"]}
            if not args.no_baselines:
                sweep_policies.update(baseline_policies(cfg_t))
            rows_t = evaluate_policies(cfg_t, sweep_policies, args.sweep_episodes, args.eval_seed)
            sweep[trees] = {k: v["success_rate"] for k, v in rows_t.items()}
        summary["success_vs_trees"] = sweep
        summary["plots"].append(str(plot_success_vs_trees(sweep, run_dir / "success_vs_trees.png")))
    out = write_atomic(run_dir / "eval.json", json.dumps(summary, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
