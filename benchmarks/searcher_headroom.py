"""How much sooner than the particle filter could a searcher find the person?  Bounds, paired.

Reproduce: ``python benchmarks/searcher_headroom.py [--episodes 300] [--sets default,noiseless,middle,hardest]``.

Every searcher flies the same ``val`` worlds of each world set (paired, as
``evaluate`` pairs policies), and each is read against the particle filter:
its success and its steps over the filter's on the worlds both found, with
a 95% bootstrap interval (``pairing.step_ratio``).  The searchers:

* ``particle_filter``: the searcher the agent is measured against (512
  particles, the default task's worst-case sensor model);
* ``particle_filter_x4``: the same with 2048 particles (is its belief
  converged?);
* ``particle_filter_knows``: the filter whose sensor model is the set's own
  noise, dimming and walk, not the task's worst case (pinned sets only: on
  the task's own ranges it is the filter above);
* ``oracle``: knows where the person is, and flies there with the same
  avoidance.

The world sets, each the default task with some ranges pinned: ``default``
(its ranges as they are), ``noiseless`` (no noise, no dimming, a person
standing), ``middle`` (every range at its middle) and ``hardest``
(``run_command.hardest_corner``).  What a searcher that reads the readings
could gain over the filter lies between the filter knowing the conditions
and the oracle; the agent's target (#42) is 0.85 of the filter's steps.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import command_line, machine_line  # noqa: E402

from sourceseek_jax import pairing  # noqa: E402
from sourceseek_jax.agents.baselines import oracle_policy, particle_filter_policy  # noqa: E402
from sourceseek_jax.config import RANGE_FIELDS, EnvConfig, as_range, default_config  # noqa: E402
from sourceseek_jax.heldout import evaluate_policies  # noqa: E402
from sourceseek_jax.run_command import hardest_corner, pinned_worlds  # noqa: E402


def middle(task: EnvConfig) -> dict:
    """Every range of ``task`` at its middle."""
    return {f: sum(as_range(getattr(task, f))) / 2 for f in RANGE_FIELDS}


#: The world sets: the ranges each pins, one value a field, applied as ``evaluate --worlds`` applies them
#: (``run_command.pinned_worlds``: a smaller arena keeps the task's density of trunks).
WORLD_SETS = {
    "default": lambda task: {},
    "noiseless": lambda task: {"signal_noise_std": 0.0, "los_attenuation": 1.0, "source_speed_mps": 0.0},
    "middle": middle,
    "hardest": hardest_corner,
}


def searchers(worlds: EnvConfig, task: EnvConfig, pinned: bool) -> dict:
    out = {
        "particle_filter": particle_filter_policy(worlds, task=task),
        "particle_filter_x4": particle_filter_policy(worlds, num_particles=2048, task=task),
    }
    if pinned:
        out["particle_filter_knows"] = particle_filter_policy(worlds, task=worlds)
    out["oracle"] = oracle_policy(worlds)
    return out


def measure(task: EnvConfig, name: str, episodes: int) -> dict:
    pins = WORLD_SETS[name](task)
    worlds, pins = pinned_worlds(task, pins)
    rows = evaluate_policies(worlds, searchers(worlds, task, bool(pins)), episodes, split="val", task=task)
    reference = rows["particle_filter"]["per_world"]
    out = {}
    for searcher, row in rows.items():
        paired = pairing.paired_with(reference, row["per_world"])
        out[searcher] = {
            "success_rate": row["success_rate"],
            "success_difference": paired["success_difference"]["difference"],
            "step_ratio": paired["step_ratio"],
        }
    return {"pins": pins, "searchers": out}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=300, help="val worlds in each set (default 300)")
    parser.add_argument("--sets", default=",".join(WORLD_SETS), help=f"world sets, of {', '.join(WORLD_SETS)}")
    parser.add_argument("--out", default=None, help="also write the figures to this JSON file")
    args = parser.parse_args()
    sets = [s for s in args.sets.split(",") if s]
    unknown = [s for s in sets if s not in WORLD_SETS]
    if unknown or not sets:
        parser.error(f"--sets: {', '.join(unknown) or 'none given'}; choose from {', '.join(WORLD_SETS)}")
    if args.episodes < 2:
        parser.error(f"--episodes: {args.episodes}; at least 2")
    print(machine_line())
    print(command_line())
    task = default_config().env
    figures = {}
    for name in sets:
        started = time.perf_counter()
        figures[name] = measure(task, name, args.episodes)
        pins = ", ".join(f"{f} {v:g}" for f, v in figures[name]["pins"].items()) or "the task's ranges"
        print(f"\n{name} ({pins}), {args.episodes} val worlds, {time.perf_counter() - started:.0f} s")
        print(f"  {'searcher':24s} {'success':>8s}  steps / particle_filter's, both found [95%] (worlds)")
        for searcher, row in figures[name]["searchers"].items():
            ratio = row["step_ratio"]
            low, high = ratio["ci95"]
            print(
                f"  {searcher:24s} {row['success_rate']:8.3f}  "
                f"{ratio['ratio']:.3f} [{low:.3f}, {high:.3f}] ({ratio['worlds']})"
            )
    if args.out:
        from sourceseek_jax.files import write_atomic

        write_atomic(args.out, json.dumps({"episodes": args.episodes, "sets": figures}, indent=2) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
