"""The rollout planner's budget curve: its steps over the particle filter's on the same worlds, and a decision's cost.

Reproduce: ``python benchmarks/planner_budget.py --episodes 100 --budgets 4x10,8x20,16x20 [--worlds hardest]``.

For each budget ``TRUTHSxHORIZON`` (the rollout filter's particles:
``--rollout-particles``) the planner (``agents.planner``) and the particle
filter fly the same held-out worlds of the default task (paired, as
``evaluate`` pairs policies).  Each line gives the planner's success and
collisions, its steps over the filter's on the worlds both found with a 95%
bootstrap interval (``pairing.step_ratio``), and the cost of one decision:
the planner's ``act`` on one world, compiled, best of several calls, beside
the filter's own.  ``--split test`` for figures to report; tune on ``val``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import jax  # noqa: E402
from _common import best_of, command_line, machine_line  # noqa: E402

from sourceseek_jax import pairing  # noqa: E402
from sourceseek_jax.agents.baselines import particle_filter_policy  # noqa: E402
from sourceseek_jax.agents.planner import ROLLOUT_PARTICLES, planner_policy  # noqa: E402
from sourceseek_jax.config import default_config  # noqa: E402
from sourceseek_jax.env import SourceSeekEnv  # noqa: E402
from sourceseek_jax.heldout import evaluate_policies  # noqa: E402
from sourceseek_jax.run_command import WORLD_SETS, pinned_worlds  # noqa: E402


def decision_ms(policy, env: SourceSeekEnv, steps: int = 12) -> float:
    """One world's ``act``, compiled, in ms (best of 5), after ``steps`` steps of that policy's own flight."""
    state = jax.jit(env.reset)(jax.random.key(0))
    act, step = jax.jit(policy.act), jax.jit(env.step)
    memory = policy.init(jax.random.key(1))
    for t in range(steps):  # past the exploration: the planner plans from here
        action, memory = act(memory, state.obs, jax.random.key(t))
        state = step(state, action)
    return 1e3 * best_of(lambda: act(memory, state.obs, jax.random.key(99)))


def parse_budget(text: str) -> tuple[int, int]:
    truths, _, horizon = text.partition("x")
    if not (truths.isdigit() and horizon.isdigit() and int(truths) > 0 and int(horizon) > 0):
        raise ValueError(text)
    return int(truths), int(horizon)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100, help="held-out worlds (default 100)")
    parser.add_argument("--budgets", default="4x10,8x20,16x20", help="TRUTHSxHORIZON, comma-separated")
    parser.add_argument(
        "--rollout-particles",
        type=int,
        default=ROLLOUT_PARTICLES,
        help=f"the rollouts' filter (default {ROLLOUT_PARTICLES})",
    )
    parser.add_argument(
        "--margin", type=float, default=1.0, help="standard errors a plan must lead the filter's rule by (default 1)"
    )
    parser.add_argument("--to-go-factor", type=float, default=1.5, help="the flight left, x the straight line")
    parser.add_argument(
        "--estimate-weight", type=float, default=0.0, help="the filter's error at the horizon, m a step (default 0)"
    )
    parser.add_argument("--commit", type=int, default=5, help="steps each first heading is held (default 5)")
    parser.add_argument("--split", choices=("val", "test"), default="val", help="held-out worlds (default val)")
    parser.add_argument("--worlds", choices=("default", *WORLD_SETS), default="default", help="world set")
    parser.add_argument("--out", default=None, help="also write the figures to this JSON file")
    args = parser.parse_args()
    try:
        budgets = [parse_budget(b) for b in args.budgets.split(",") if b]
    except ValueError as err:
        parser.error(f"--budgets: {err} is not TRUTHSxHORIZON with both >= 1")
    if args.episodes < 2 or args.rollout_particles < 1:
        parser.error("--episodes must be >= 2 and --rollout-particles >= 1")
    print(machine_line())
    print(command_line())
    task = default_config().env
    worlds, pins = pinned_worlds(task, WORLD_SETS[args.worlds](task) if args.worlds != "default" else {})
    env = SourceSeekEnv(worlds, task)
    where = ", ".join(f"{f} {v:g}" for f, v in pins.items()) or "the task's ranges"
    print(f"{args.worlds} ({where}), {args.episodes} {args.split} worlds")
    pf = particle_filter_policy(worlds, task=task)
    started = time.perf_counter()
    reference = evaluate_policies(worlds, {"particle_filter": pf}, args.episodes, split=args.split, task=task)
    reference = reference["particle_filter"]
    pf_ms = decision_ms(pf, env)
    print(
        f"  particle_filter       success {reference['success_rate']:.3f}  collisions "
        f"{reference['collision_rate']:.3f}  {pf_ms:7.2f} ms a decision  ({time.perf_counter() - started:.0f} s)"
    )
    print(f"  {'budget':20s}  success  collide  steps / particle_filter's, both found [95%] (worlds)   ms  (s)")
    figures = {"particle_filter": {"row": _short(reference), "decision_ms": pf_ms}, "planner": {}}
    for truths, horizon in budgets:
        started = time.perf_counter()
        budget = {"truths": truths, "horizon": horizon, "rollout_particles": args.rollout_particles}
        scoring = {"to_go_factor": args.to_go_factor, "estimate_weight": args.estimate_weight}
        planner = planner_policy(worlds, task, **budget, **scoring, margin=args.margin, commit=args.commit)
        row = evaluate_policies(worlds, {"planner": planner}, args.episodes, split=args.split, task=task)["planner"]
        paired = pairing.paired_with(reference["per_world"], row["per_world"])
        ratio = paired["step_ratio"]
        ms = decision_ms(planner, env)
        label = f"{truths} truths x {horizon} steps"
        ratio_text = "-" if ratio["ratio"] is None else "{:.3f} [{:.3f}, {:.3f}]".format(ratio["ratio"], *ratio["ci95"])
        print(
            f"  {label:20s}  {row['success_rate']:.3f}    {row['collision_rate']:.3f}    "
            f"{ratio_text} ({ratio['worlds']})   {ms:8.1f}  ({time.perf_counter() - started:.0f})",
            flush=True,
        )
        figures["planner"][f"{truths}x{horizon}"] = {
            "row": _short(row),
            "paired": paired,
            "decision_ms": ms,
            "seconds": time.perf_counter() - started,
        }
    if args.out:
        from sourceseek_jax.files import write_atomic

        report = {**vars(args), "pins": pins, "figures": figures}
        write_atomic(args.out, json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.out}")


def _short(row: dict) -> dict:
    return {k: row[k] for k in ("success_rate", "collision_rate", "mean_steps_to_source")}


if __name__ == "__main__":
    main()
