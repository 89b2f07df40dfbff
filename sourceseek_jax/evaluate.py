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

from sourceseek_jax.baselines import Policy, baseline_policies
from sourceseek_jax.config import EnvConfig
from sourceseek_jax.env import EnvState, SourceSeekEnv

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

    def advance(states, done, t):
        act_keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(policy_keys, t)
        actions = jax.vmap(policy)(states, act_keys)
        stepped = jax.vmap(env.step)(states, actions)
        keep = lambda new, old: jnp.where(done.reshape(done.shape + (1,) * (new.ndim - 1)), old, new)  # noqa: E731
        new_states = jax.tree.map(keep, stepped, states)
        return new_states, done | stepped.terminated | stepped.truncated

    start = {"start_distance_m": jnp.linalg.norm(states.start_pos - states.source_pos, axis=-1)}
    if record_path:

        def body(carry, t):
            states, done = carry
            states, done_next = advance(states, done, t)
            pos = jnp.where(done[:, None], jnp.nan, states.data.qpos[:, :3])
            return (states, done_next), pos

        first = states.data.qpos[:, :3]
        (states, _), positions = jax.lax.scan(body, (states, jnp.zeros(n, bool)), jnp.arange(max_steps))
        positions = jnp.concatenate([first[None], positions], axis=0)
    else:

        def cond(carry):
            _, done, t = carry
            return (t < max_steps) & ~jnp.all(done)

        def body(carry):
            states, done, t = carry
            states, done = advance(states, done, t)
            return states, done, t + 1

        states, _, _ = jax.lax.while_loop(cond, body, (states, jnp.zeros(n, bool), jnp.int32(0)))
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


def agent_policy(network, params) -> Policy:
    def policy(state: EnvState, key):
        return jnp.argmax(network.apply(params, state.obs)).astype(jnp.int32)

    return policy


def evaluate_policies(env_config: EnvConfig, policies: dict[str, Policy], episodes: int, eval_seed: int) -> dict:
    """Summaries of every policy on the same held-out worlds.

    One compiled rollout serves every policy: the policy is picked by an index
    (``lax.switch``), so the world's step, most of the program, compiles once
    rather than once per policy.
    """
    env = SourceSeekEnv(env_config)
    keys = eval_keys(eval_seed, episodes)
    branches = [lambda state, key, p=p: jnp.asarray(p(state, key), jnp.int32) for p in policies.values()]

    @jax.jit
    def run(keys, index):
        return rollout(env, lambda state, key: jax.lax.switch(index, branches, state, key), keys)

    return {name: summarize(jax.device_get(run(keys, jnp.int32(i)))) for i, name in enumerate(policies)}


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


def _load_agent(run_dir: Path, seed_index: int):
    from sourceseek_jax.checkpoint import Checkpointer
    from sourceseek_jax.cli import load_run_config
    from sourceseek_jax.dqn import make_train

    config = load_run_config(run_dir)
    trainer = make_train(config)
    ckpt = Checkpointer(run_dir, keep=config.train.keep_checkpoints)
    epoch, carry = ckpt.restore(trainer.init, trainer.root_key())
    ckpt.close()
    params = carry.train.params
    if config.train.num_seeds > 1:
        params = jax.tree.map(lambda x: x[seed_index], params)
    return config, trainer.network, params, epoch


def main(argv=None) -> int:
    from sourceseek_jax.checkpoint import CheckpointError
    from sourceseek_jax.cli import EXIT_USAGE, UsageError, _Parser, add_config_flags, one_line

    parser = _Parser(prog="python -m sourceseek_jax.evaluate", description=__doc__.splitlines()[0])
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
        config, network, params, epoch = _load_agent(run_dir, args.seed_index)
        overrides = {k.split(".", 1)[1]: v for k, v in vars(args).items() if k.startswith("env.")}
        env_config = dataclasses.replace(config.env, **overrides)
    except (UsageError, ValueError, CheckpointError) as err:
        print(f"evaluate: error: {one_line(err)}", file=sys.stderr)
        return EXIT_USAGE

    policies = {"agent": agent_policy(network, params)}
    if not args.no_baselines:
        policies.update(baseline_policies(env_config))
    rows = evaluate_policies(env_config, policies, args.episodes, args.eval_seed)
    print(
        f"run {run_dir}, checkpoint after epoch {epoch}, {args.episodes} held-out worlds (eval seed {args.eval_seed})"
    )
    print(format_table(rows))
    report = {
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
        report["plots"] = [str(plot_trajectories(env_config, worlds, paths, run_dir / "trajectories.png"))]
        sweep = {}
        for trees in (0, 20, 40, 80):
            cfg_t = dataclasses.replace(env_config, num_trees=trees)
            sweep_policies = {"agent": policies["agent"]}
            if not args.no_baselines:
                sweep_policies.update(baseline_policies(cfg_t))
            rows_t = evaluate_policies(cfg_t, sweep_policies, args.sweep_episodes, args.eval_seed)
            sweep[trees] = {k: v["success_rate"] for k, v in rows_t.items()}
        report["success_vs_trees"] = sweep
        report["plots"].append(str(plot_success_vs_trees(sweep, run_dir / "success_vs_trees.png")))
    out = run_dir / "eval.json"
    tmp = out.with_name("eval.json.tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    tmp.replace(out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
