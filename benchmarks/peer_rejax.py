"""rejax's DQN, PQN and PPO on the default task beside our trainer, in one run: validation success against wall time.

Reproduce: ``make bench-peer`` (it installs the ``bench`` extra), or
``pip install -e '.[bench]' && python benchmarks/peer_rejax.py [--out docs]``.

rejax (pure JAX, "vectorizable RL algorithms") trains any gymnax environment;
here it trains ``SourceSeek-v0`` through ``sourceseek_jax.gymnax_env``: the
default preset's worlds, the observation our agent sees, the task's own
reward.  In one run on this machine, each trainer in a fresh process timed
from its start (imports and compiling included):

* **ours**: ``train.py --preset default``, validated every ``--eval-every``
  epochs (``time_to_solve.run_ours``, with an empty compilation cache);
* **rejax**, for each of ``--algos``: first, unless ``--screen-s 0``, a short
  sweep, one run of ``--screen-s`` seconds for the library's defaults and for
  each variation in ``SWEEPS`` (the learning rate, the number of worlds and
  rejax's reward normalization); then the configuration that validated best
  trains again from scratch for the full budget: ``--budget-s``, and never
  less than our run's wall time, so each gets at least what ``make train``
  takes.  The schedules rejax derives from ``total_timesteps`` (epsilon's
  decay) span our preset's env steps;
* **SB3**: Stable-Baselines3's DQN as ``time_to_solve.py`` trains it (our
  learner's settings on PyTorch), with the same budget; ``--sb3-budget-s 0``
  leaves it out.

Every trainer is validated the same way: its greedy action (the argmax of the
Q-values, or of the policy's logits) on the first ``eval_episodes`` worlds of
the ``val`` split (``heldout.rollout``), every ``--eval-every`` epochs of
env steps (an epoch of the preset: 100 x 512), and a screening run at least
every quarter of ``--screen-s`` as well; validation counts in the wall time.
Env steps/s is each trainer's own: training time only, compile and
validation left out.  Prints the command, the machine, a table, a JSON line;
writes ``peer_rejax.png`` (success against wall time, every full-budget run)
and ``peer_rejax.json`` (every curve) to ``--out``.  ``--plot-from a.json,b.json``
only plots: ours from the first saved run, each algorithm from the first that
has it, for a benchmark run in parts (``--algos``).

rejax 0.1.3 was written for gymnax's older API, whose ``step`` returns
``(obs, state, reward, done, info)``; gymnax 1.0.1 returns terminated and
truncated apart.  ``gymnax_env.FiveTupleView`` gives rejax the older form (done =
either), as rejax's own ``compat`` wrappers do for other APIs.  So rejax bootstraps
through neither a goal nor a horizon: its own choice, not the task's.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
ALGOS = ("dqn", "pqn", "ppo")
#: SourceSeek-v0's preset (``gymnax_env.PRESET_OF_ID``): the worlds every trainer here learns on.
PRESET = "default"
THRESHOLDS = (0.5, 0.95)
#: One variation at a time from rejax's defaults (learning rate 3e-4): a faster rate, more worlds, and rejax's own
#: reward normalization, as the task pays 1000 for the goal beside -0.001 d a step.
SWEEPS = {
    "dqn": ({"learning_rate": 1e-3}, {"num_envs": 64}, {"normalize_rewards": True}),
    "pqn": ({"learning_rate": 1e-3}, {"num_envs": 256}, {"normalize_rewards": True}),
    "ppo": ({"learning_rate": 1e-3}, {"num_envs": 256}, {"normalize_rewards": True}),
}  # fmt: skip


def label(overrides: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in overrides.items()) or "defaults"


def score(curve: list[dict]) -> tuple[float, float]:
    """What the sweep ranks by: the best validation success, then the sooner it was reached."""
    if not curve:
        return (-1.0, 0.0)
    best = max(p["success"] for p in curve)
    return (best, -next(p["t_s"] for p in curve if p["success"] == best))


def worker(args) -> None:
    """Trains rejax's ``args.worker_algo`` with ``args.overrides`` until killed, appending a validation line to
    ``args.worker`` every ``eval_every`` epochs of env steps."""
    import jax
    import jax.numpy as jnp
    import rejax

    from sourceseek_jax import gymnax_env
    from sourceseek_jax.agents.policy import memoryless
    from sourceseek_jax.config import PRESETS
    from sourceseek_jax.env import SourceSeekEnv
    from sourceseek_jax.heldout import eval_keys, rollout

    preset = PRESETS[PRESET]()
    cfg = preset.train
    env, params = gymnax_env.make(gymnax_env.ENV_ID)
    total = cfg.epochs * cfg.iterations_per_epoch * preset.env.num_envs
    algo = rejax.get_algo(args.worker_algo).create(
        env=gymnax_env.FiveTupleView(env.config), env_params=params, total_timesteps=total,
        skip_initial_evaluation=True, **json.loads(args.overrides),
    )  # fmt: skip
    per_iteration = algo.num_envs * getattr(algo, "num_steps", 1)
    every = args.eval_every * cfg.iterations_per_epoch * preset.env.num_envs
    iterations = max(1, -(-every // per_iteration))
    # A screening run validates by wall time as well (``--validate-s``), so in sixteenths of the interval: one
    # world's DQN takes minutes for an interval's env steps.
    piece = -(-iterations // (16 if args.validate_s else 1))

    def chunk(ts):
        return jax.lax.fori_loop(0, piece, lambda _, t: algo.train_iteration(t), ts)

    def greedy(ts):
        def act(obs, key):
            if getattr(algo, "normalize_observations", False):
                obs = algo.normalize_obs(ts.obs_rms_state, obs)
            if hasattr(algo, "actor"):  # PPO: the mode of its categorical policy
                scores = algo.actor.apply(ts.actor_ts.params, obs[None], method="_action_dist").logits
            else:
                scores = algo.agent.apply(ts.q_ts.params, obs[None])
            return jnp.argmax(scores[0]).astype(jnp.int32)

        return memoryless(act)

    keys = eval_keys("val", 0, cfg.eval_episodes)
    world = SourceSeekEnv(env.config)

    @jax.jit
    def rates(ts):
        outcome = rollout(world, greedy(ts), keys)["outcome"]
        return jnp.mean(outcome == 0), jnp.mean(outcome == 1)

    ts = algo.init_state(jax.random.PRNGKey(args.seed))
    # rejax 0.1.3 starts its reward statistics as ints and its iteration returns them as floats: the compiled chunk
    # takes the state with the types it returns, or normalize_rewards fails at the second chunk.
    ts = jax.tree.map(lambda x, s: jnp.asarray(x, s.dtype), ts, jax.eval_shape(chunk, ts))
    started = time.time()
    step = jax.jit(chunk).lower(ts).compile()
    compile_s = time.time() - started
    out = open(args.worker, "a")
    env_steps, train_s, val_s = 0, 0.0, 0.0
    while True:
        since, validated = 0, time.time()
        while since < iterations and not (args.validate_s and time.time() - validated >= args.validate_s):
            t0 = time.time()
            ts = jax.block_until_ready(step(ts))
            train_s += time.time() - t0
            since += piece
        env_steps += since * per_iteration
        t0 = time.time()
        success, collision = (float(x) for x in jax.device_get(rates(ts)))
        val_s += time.time() - t0
        line = {"t_s": round(time.time() - args.launch, 2), "val_s": round(val_s, 2), "env_steps": env_steps,
                "success": success, "collision": collision, "compile_s": round(compile_s, 1),
                "env_steps_per_s": round(env_steps / train_s, 1)}  # fmt: skip
        out.write(json.dumps(line) + "\n")
        out.flush()


def run_rejax(args, algo: str, overrides: dict, budget_s: float, workdir: str, validate_s: float = 0.0) -> dict:
    """One rejax run in a fresh process (this script's worker), killed at ``budget_s``; its curve.  With
    ``validate_s``, it validates at least that often in seconds of training, not only every ``eval_every``."""
    from time_to_solve import WorkerFailed, _run

    path = os.path.join(workdir, f"{algo}-{len(os.listdir(workdir))}.jsonl")
    launch = time.time()
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", path, "--worker-algo", algo, "--overrides",
           json.dumps(overrides), "--launch", repr(launch), "--eval-every",
           str(args.eval_every), "--seed", str(args.seed), "--validate-s", repr(validate_s)]  # fmt: skip
    failed = None
    try:
        _run(cmd, budget_s)
    except WorkerFailed as e:  # this configuration's failure, not the benchmark's: the others still run
        failed = str(e).strip().splitlines()[-1]
    curve = [json.loads(line) for line in open(path)] if os.path.exists(path) else []
    last = curve[-1] if curve else {}
    said = f"failed: {failed}" if failed else f"best {score(curve)[0]:.3f}"
    print(f"  rejax {algo} ({label(overrides)}), {budget_s:.0f} s: {said}", flush=True)
    return {"algo": algo, "settings": label(overrides), "overrides": overrides, "budget_s": round(budget_s, 1),
            "curve": curve, "env_steps": last.get("env_steps", 0), "compile_s": last.get("compile_s"),
            "env_steps_per_s": last.get("env_steps_per_s"), "failed": failed}  # fmt: skip


def summary(r: dict) -> dict:
    from time_to_solve import first_reach

    curve = r["curve"]
    row = {f"to_{round(100 * h)}_s": first_reach(curve, h) for h in THRESHOLDS}
    return row | {
        "best_success": max((p["success"] for p in curve), default=None),
        "final_success": curve[-1]["success"] if curve else None,
        "env_steps": r["env_steps"],
        "env_steps_per_s": r["env_steps_per_s"],
        "failed": r.get("failed"),
    }


def plot(rows: list[tuple[str, dict]], out: str) -> None:
    from time_to_solve import plot_curves

    os.makedirs(out, exist_ok=True)
    styled = [(name, r, "o-") for name, r in rows]
    plot_curves(styled, os.path.join(out, "peer_rejax.png"), THRESHOLDS, size=(7.5, 4.2), ms=2.5, lw=1.2,
                legend_size=8)  # fmt: skip


def labelled(ours: dict | None, rejax: list[dict], sb3: dict | None) -> list[tuple[str, str, dict]]:
    """``(label, key, run)`` of each full-budget run given: ours, each rejax algorithm, SB3."""
    rows = [("sourceseek_jax (ours)", "ours", ours)] if ours is not None else []
    rows += [(f"rejax {r['algo']} ({r['settings']})", r["algo"], r) for r in rejax]
    return rows + ([("SB3 DQN (our learner's settings)", "sb3", sb3)] if sb3 is not None else [])


def merged_rows(paths: list[str]) -> list[tuple[str, dict]]:
    """The full-budget runs of several saved ``peer_rejax.json``: ours from the first, then each rejax algorithm
    and SB3 from the first file that has it, so a benchmark run in parts plots as one.  ValueError names a file
    that is not one."""
    rows, seen = [], set()
    for i, path in enumerate(paths):
        try:
            with open(path) as f:
                saved = json.load(f)
            runs = labelled(saved["ours"] if i == 0 else None, saved["rejax"], saved["sb3"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{path}: not a saved peer_rejax.json ({type(e).__name__}: {e})") from None
        for name, key, r in runs:
            if r and key not in seen:
                seen.add(key)
                rows.append((name, r))
    return rows


def plot_from(parser, args) -> None:
    try:
        rows = merged_rows([p for p in args.plot_from.split(",") if p])
    except ValueError as e:
        parser.error(f"--plot-from: {e}")
    plot(rows, args.out)
    print(f"{os.path.join(args.out, 'peer_rejax.png')}: " + "; ".join(name for name, _ in rows))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", default=",".join(ALGOS), help=f"rejax algorithms, comma-separated: {ALGOS}")
    parser.add_argument("--budget-s", type=float, default=1200.0, help="each rejax algorithm's full wall budget")
    parser.add_argument("--screen-s", type=float, default=240.0, help="each sweep run's wall budget; 0: defaults only")
    parser.add_argument("--eval-every", type=int, default=2, help="epochs (of 100 x 512 env steps) between validations")
    parser.add_argument("--ours-budget-s", type=float, default=900.0, help="wall budget of our run")
    parser.add_argument("--sb3-budget-s", type=float, default=-1.0, help="SB3's budget; -1: rejax's; 0 skips SB3")
    parser.add_argument("--seed", type=int, default=0, help="rejax's seed")
    parser.add_argument("--out", default="runs/bench", help="folder of peer_rejax.png and peer_rejax.json")
    parser.add_argument("--plot-from", metavar="JSON,...", help="only plot these saved runs' full-budget curves")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--worker-algo", help=argparse.SUPPRESS)
    parser.add_argument("--overrides", default="{}", help=argparse.SUPPRESS)
    parser.add_argument("--launch", type=float, help=argparse.SUPPRESS)
    parser.add_argument("--validate-s", type=float, default=0.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        return worker(args)
    if args.plot_from:
        return plot_from(parser, args)
    algos = [a for a in args.algos.split(",") if a]
    if unknown := [a for a in algos if a not in ALGOS]:
        parser.error(f"--algos: {', '.join(unknown)} unknown; allowed: {', '.join(ALGOS)}")

    from _common import command_line, machine_line
    from time_to_solve import SB3_SETTINGS, _fmt, run_ours, run_sb3

    ours_args = argparse.Namespace(preset=PRESET, eval_every=args.eval_every, ours_args="",
                                   ours_budget_s=args.ours_budget_s)  # fmt: skip
    screened, full = [], []
    with tempfile.TemporaryDirectory() as workdir:
        ours = run_ours(ours_args, workdir)
        budget = max(args.budget_s, ours["run_s"])
        print(f"ours: {ours['command']} ({ours['run_s']:.0f} s); rejax's budget {budget:.0f} s each", flush=True)
        rejax_dir = os.path.join(workdir, "rejax")
        os.makedirs(rejax_dir)
        for algo in algos:
            best = {}
            if args.screen_s > 0:
                runs = [
                    run_rejax(args, algo, o, args.screen_s, rejax_dir, args.screen_s / 4) for o in ({}, *SWEEPS[algo])
                ]
                screened += runs
                winner = max((r for r in runs if not r["failed"]), key=lambda r: score(r["curve"]), default=runs[0])
                best = winner["overrides"]
            full.append(run_rejax(args, algo, best, budget, rejax_dir))
        sb3 = None
        if args.sb3_budget_s != 0:
            sb3_budget = budget if args.sb3_budget_s < 0 else args.sb3_budget_s
            sb3_args = argparse.Namespace(**SB3_SETTINGS, preset=PRESET, eval_every=args.eval_every,
                                          seed=args.seed, sb3_budget_s=sb3_budget)  # fmt: skip
            sb3 = run_sb3(sb3_args, workdir) | {"budget_s": round(sb3_budget, 1), "env_steps_per_s": None}

    rows = [(name, r) for name, _, r in labelled(ours, full, sb3)]
    result = {"benchmark": "peer_rejax", "preset": PRESET, "rejax_budget_s": round(budget, 1),
              "screen_s": args.screen_s, "ours": summary(ours)}  # fmt: skip
    result |= {r["algo"]: summary(r) | {"settings": r["settings"]} for r in full}
    result |= {"sb3": summary(sb3) | {"settings": sb3["settings"]}} if sb3 is not None else {}
    result["screened"] = [{"algo": r["algo"], "settings": r["settings"], **summary(r)} for r in screened]
    plot(rows, args.out)
    with open(os.path.join(args.out, "peer_rejax.json"), "w") as f:
        json.dump({"result": result, "ours": ours, "rejax": full, "sb3": sb3, "screened": screened}, f)

    print(machine_line())
    print(command_line())
    print(f"ours: {ours['command']}")
    ours95 = result["ours"]["to_95_s"]
    print(f"{'trainer':<44}{'env steps/s':>12}{'to 50%':>13}{'to 95%':>13}{'best':>7}{'to 95% / ours':>15}")
    for name, r in rows:
        s = summary(r)
        if s["to_95_s"] is not None and ours95:
            ratio = f"{s['to_95_s'] / ours95:.1f}x"
        elif ours95:
            ratio = f"> {r.get('budget_s', budget) / ours95:.1f}x"
        else:
            ratio = "-"
        rate = f"{s['env_steps_per_s']:,.0f}" if s["env_steps_per_s"] else "-"
        best = f"{s['best_success']:.3f}" if s["best_success"] is not None else "-"
        print(f"{name:<44}{rate:>12}{_fmt(s['to_50_s']):>13}{_fmt(s['to_95_s']):>13}{best:>7}{ratio:>15}")
    if screened:
        print(f"sweep ({args.screen_s:.0f} s each, best validation success):")
        for r in screened:
            said = f"failed: {r['failed']}" if r["failed"] else f"{summary(r)['best_success'] or 0:.3f}"
            print(f"  rejax {r['algo']:<4} {r['settings']:<28} {said}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
