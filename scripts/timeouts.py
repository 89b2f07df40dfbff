"""Where the searches of an evaluation were given up: read from its eval.json's per-world records.

    python scripts/timeouts.py runs/NAME/eval.json [--policies agent,infotaxis]

prints, for each policy, three markdown tables:

* the timeout rate in three equal-width bins of each condition the worlds drew differently, and of the
  start distance;
* the share of worlds not yet found by each fraction of their own cap (the episode's step limit, ``cap``);
* of the timeouts, how many ended with the belief's weight within 10 m of the person
  (``belief_near_person``) below 0.1 (the filter had lost the person) or at least 0.5 (it held them, and
  the searcher had not gone where it pointed), and their median final distance.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from sourceseek_jax.heldout import CONDITION_BINS as BINS
from sourceseek_jax.heldout import NEAR_PERSON_M, equal_bins

FRACTIONS = (0.25, 0.5, 0.75, 1.0)
LOST, HELD = 0.1, 0.5


def by_condition(worlds: dict) -> list[str]:
    timeout = np.asarray(worlds["outcome"]) == "timed_out"
    fields = ["start_distance_m", *sorted(k for k in worlds if k.startswith("conditions/"))]
    rows = ["| condition | " + " | ".join(f"bin {b + 1}" for b in range(BINS)) + " |", "|---" * (BINS + 1) + "|"]
    for field in fields:
        values = np.asarray(worlds[field], np.float64)
        if values.min() == values.max():
            continue
        edges, which = equal_bins(values, BINS)
        cells = [
            f"{edges[b]:.3g}-{edges[b + 1]:.3g}: {timeout[which == b].mean():.3f} ({int(np.sum(which == b))})"
            for b in range(BINS)
        ]
        rows.append(f"| {field.removeprefix('conditions/')} | " + " | ".join(cells) + " |")
    return rows


def toward_the_cap(worlds: dict) -> str:
    cap = np.asarray(worlds["cap"])
    found = np.asarray(worlds["outcome"]) == "found"
    steps = np.asarray(worlds["steps"])
    return " | ".join(f"{np.mean(~(found & (steps <= f * cap))):.3f}" for f in FRACTIONS)


def lost_or_held(worlds: dict) -> str:
    timeout = np.asarray(worlds["outcome"]) == "timed_out"
    near = np.asarray([np.nan if v is None else v for v in worlds.get("belief_near_person", [])], np.float64)
    final = np.asarray(worlds.get("final_distance_m", []), np.float64)
    if not timeout.any() or near.size == 0 or np.isnan(near[timeout]).all():
        return f"| {int(timeout.sum())} | – | – | – |"
    held = near[timeout]
    return (
        f"| {int(timeout.sum())} | {np.mean(held < LOST):.2f} | {np.mean(held >= HELD):.2f} "
        f"| {np.median(final[timeout]):.1f} |"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="timeouts", description=__doc__.splitlines()[0])
    parser.add_argument("report", help="an eval.json written by sourceseek_jax.evaluate")
    parser.add_argument("--policies", default="", help="comma-separated policies (default: all in the report)")
    args = parser.parse_args(argv)
    try:
        report = json.loads(Path(args.report).read_text())
        policies = report["policies"]
        for row in policies.values():
            row["per_world"]["cap"]  # noqa: B018 (a report of an earlier version has none)
    except (OSError, ValueError, KeyError, TypeError) as err:
        print(f"timeouts: error: {args.report}: not an eval.json with per-world records ({err})", file=sys.stderr)
        return 2
    wanted = [p for p in args.policies.split(",") if p] or list(policies)
    unknown = [p for p in wanted if p not in policies]
    if unknown:
        print(
            f"timeouts: error: --policies: {unknown[0]} not in the report; it has {', '.join(policies)}",
            file=sys.stderr,
        )
        return 2
    for name in wanted:
        print(f"\n### {name}: timeout rate by condition (worlds)\n")
        print("\n".join(by_condition(policies[name]["per_world"])))
    print("\n### not found by a fraction of each world's cap\n")
    print("| policy | " + " | ".join(f"{f:g} cap" for f in FRACTIONS) + " |\n" + "|---" * (len(FRACTIONS) + 1) + "|")
    for name in wanted:
        print(f"| {name} | {toward_the_cap(policies[name]['per_world'])} |")
    print(f"\n### the timeouts: the belief's weight within {NEAR_PERSON_M:g} m of the person at the end\n")
    print(
        f"| policy | timeouts | < {LOST} (lost) | >= {HELD} (held) | median final distance, m |\n|---|---|---|---|---|"
    )
    for name in wanted:
        print(f"| {name} " + lost_or_held(policies[name]["per_world"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
