"""Greedy evaluation on held-out worlds, against the classical searchers.

``python -m sourceseek_jax.evaluate --run runs/<name> --split test`` restores
the run's checkpoint of its best validation (``--checkpoint latest``:
its newest; that one where the run never validated), flies ``--episodes`` held-out worlds with the
greedy agent (each seed of a ``--num-seeds`` run) and with every searcher
(the same worlds for all), prints a table and writes ``eval.json`` (and, with
``--plots``, trajectories.png) into the run directory.  ``--sweep NAME`` flies
them over a range of one world setting instead and writes a table and a PNG.
``--out FILE.json`` writes the report there instead (a sweep's PNG beside it,
``FILE.png``), so evaluating a variant does not replace the run's own report.
``--policies`` also takes ``MODULE:FACTORY``, a policy of the user's own
(``run_command.custom_policy``); from Python, ``compare`` flies any dict of
policies and returns the records eval.json holds of them.

The worlds of each split, the rollouts and the rows come from ``heldout``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import jax
import numpy as np

from sourceseek_jax import hostdevices, pairing
from sourceseek_jax.checkpoint import CheckpointError
from sourceseek_jax.cli import Parser
from sourceseek_jax.config import DETECTION_FIELDS, EnvConfig
from sourceseek_jax.env import SourceSeekEnv
from sourceseek_jax.errors import UsageError, report
from sourceseek_jax.files import write_atomic
from sourceseek_jax.heldout import eval_keys, evaluate_policies, fly_all
from sourceseek_jax.run_command import (
    add_policies_flag,
    add_progress_flag,
    add_run_flags,
    add_world_flags,
    agent_policies,
    flying_policies,
    is_custom,
    load_checked_run,
    parse_run_args,
    pinned_worlds,
    policy_names,
    requested_worlds,
    searchers,
    world_overrides,
)

PROG = "evaluate"
SCHEMA_VERSION = 3  # 3: per_world records, found_by, paired

#: ``--sweep NAME``: the world setting it varies and its values.
SWEEPS = {
    "noise": ("signal_noise_std", (0.0, 0.02, 0.05, 0.1, 0.15)),
    "occlusion": ("los_attenuation", (1.0, 0.8, 0.6)),
    "speed": ("source_speed_mps", (0.0, 0.5, 1.0)),
    "arena": ("arena_size_m", (40.0, 60.0, 100.0)),
    "trees": ("num_trees", (0, 20, 40, 80)),
    "detection_length": ("detect_length_m", (5.0, 10.0, 15.0)),
    "false_alarms": ("false_alarm_rate", (0.0, 0.005, 0.01, 0.02)),
}


#: The deadlines, seconds, at which the share of worlds found is printed and kept.
DEADLINES_S = (15.0, 30.0, 60.0, 120.0)


#: The figures of a row that ``seed_spread`` gives a mean and a spread of.
SPREAD_FIELDS = ("success_rate", "collision_rate", "timeout_rate", "mean_steps_to_source", "path_efficiency")


def seed_spread(rows: list[dict]) -> dict:
    """Each figure of ``SPREAD_FIELDS`` over the seeds' rows: its mean, sample std (0 for one seed) and values."""
    out = {}
    for field in SPREAD_FIELDS:
        values = [r[field] for r in rows]
        known = np.array([v for v in values if v is not None], np.float64)
        out[field] = {
            "mean": float(known.mean()) if known.size else None,
            "std": float(known.std(ddof=1)) if known.size > 1 else 0.0,
            "per_seed": values,
        }
    return out


def compare(
    config: EnvConfig,
    policies: dict,
    episodes: int = 1000,
    split: str = "val",
    eval_seed: int = 0,
    task: EnvConfig | None = None,
    references: list[str] | None = None,
    progress: str | None = None,
) -> dict:
    """Flies every policy on the same held-out worlds and pairs them, as ``evaluate`` does.

    Args:
      config: the worlds (an ``EnvConfig``).
      policies: name -> policy (``agents.policy.Policy``): the searchers of
        ``agents.baselines``, a trained run's ``run.policy(0)``, or one's own.
      episodes, split, eval_seed: which held-out worlds (``heldout.eval_keys``).
      task: what the drone was built for (its onboard filter's ranges;
        default: ``config``).
      references: the policies every other one is paired with (default: the
        first).
      progress: a progress bar's label, or None for none.

    Returns:
      What eval.json holds of them: ``{"policies": {name: row}, "paired":
      {reference: {name: paired}}}``.  A row has the rates with their
      intervals, steps, path efficiency, ``by_condition``, ``found_by`` and
      ``per_world`` (each world's outcome, steps and start distance); a
      paired record the success difference and the step ratio on the worlds
      both found (``pairing.paired_with``).
    """
    rows = evaluate_policies(config, policies, episodes, eval_seed, split, task, progress=progress)
    period, cap = config.control_period_s, config.max_episode_steps
    for row in rows.values():
        row["found_by"] = pairing.found_by(
            row["per_world"]["outcome"], row["per_world"]["steps"], period, cap, DEADLINES_S
        )
    references = list(policies)[:1] if references is None else references
    paired = {
        ref: {n: pairing.paired_with(rows[ref]["per_world"], r["per_world"]) for n, r in rows.items() if n != ref}
        for ref in references
    }
    return {"policies": rows, "paired": paired}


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


def format_spread(name: str, spread: dict) -> str:
    """One line: each figure's mean +- std over the seeds."""

    def part(field, fmt):
        f = spread[field]
        return "-" if f["mean"] is None else f"{format(f['mean'], fmt)} +- {format(f['std'], fmt)}"

    seeds = len(spread["success_rate"]["per_seed"])
    return (
        f"{name} over {seeds} seeds (mean +- std): success {part('success_rate', '.3f')}, "
        f"collision {part('collision_rate', '.3f')}, timeout {part('timeout_rate', '.3f')}, "
        f"mean steps {part('mean_steps_to_source', '.1f')}, path eff {part('path_efficiency', '.3f')}"
    )


def format_paired(reference: str, paired: dict) -> str:
    """Every policy against ``reference`` on the same worlds: the success difference and the step ratio."""
    worlds = next(iter(paired.values()))["success_difference"]["worlds"] if paired else 0
    lines = [
        f"paired with {reference} on the same {worlds} worlds: success difference [95% exact paired interval] "
        f"(McNemar p), and steps / {reference}'s on the worlds both found [95% bootstrap] (worlds)"
    ]
    for name, p in paired.items():
        d, r = p["success_difference"], p["step_ratio"]
        lo, hi = d["ci95"]
        ratio = (
            "-" if r["ratio"] is None else f"{r['ratio']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}] ({r['worlds']})"
        )
        lines.append(f"  {name:<17}{d['difference']:+.3f} [{lo:+.3f}, {hi:+.3f}] (p {d['p_value']:.2f})   {ratio}")
    return "\n".join(lines)


def format_found_by(rows: dict) -> str:
    """The share of worlds found within each deadline, and the restricted mean time, for every policy."""
    first = next(iter(rows.values()))["found_by"]
    heads = "".join(f"{f'<= {d:g} s':>9}" for d in first["deadlines_s"])
    lines = [f"found within     {heads}   restricted mean s (a miss at the {first['cap_s']:g} s cap)"]
    for name, row in rows.items():
        f = row["found_by"]
        lines.append(
            f"  {name:<15}" + "".join(f"{v:>9.3f}" for v in f["found_share"]) + f"{f['restricted_mean_s']:>12.1f}"
        )
    return "\n".join(lines)


def format_by_condition(rows: dict) -> str:
    """Success (collision) of every policy in bins of each range field its worlds drew; empty if none varied."""
    lines = []
    first = next(iter(rows.values()), {})
    for field, bins in first.get("by_condition", {}).items():
        heads = [f"{b['low']:.3g}-{b['high']:.3g} ({b['episodes']})" for b in bins]
        lines.append(f"success (collision) by {field}: " + ", ".join(heads))
        for name, row in rows.items():
            cells = [
                "-" if b["success_rate"] is None else f"{b['success_rate']:.2f} ({b['collision_rate']:.2f})"
                for b in row["by_condition"][field]
            ]
            lines.append(f"  {name:<17}" + "  ".join(f"{c:>13}" for c in cells))
    return "\n".join(lines)


def format_sweep(sweep: dict) -> str:
    """The sweep's success and collision rates, a row per policy and a column per value."""
    values = sweep["values"]
    width = max(len(n) for n in sweep["success_rate"]) + 2
    lines = []
    for field in ("success_rate", "collision_rate"):
        lines.append(f"{field} against {sweep['field']}")
        lines.append(f"{'policy':<{width}}" + "".join(f"{v:>9g}" for v in values))
        for name, rates in sweep[field].items():
            lines.append(f"{name:<{width}}" + "".join(f"{r:>9.3f}" for r in rates))
    return "\n".join(lines)


def build_parser(prog: str = "python -m sourceseek_jax.evaluate"):
    """The evaluate command's flags; ``prog`` is the command as the user typed it."""
    parser = Parser(prog=prog, description=__doc__.splitlines()[0])
    add_run_flags(parser, "held-out worlds: val (default) for tuning, test for the figures you report")
    parser.add_argument("--episodes", type=int, default=1000, help="held-out worlds per policy (default: 1000)")
    add_policies_flag(parser, ",".join(policy_names()), "all")
    parser.add_argument(
        "--sweep",
        choices=tuple(SWEEPS),
        help="fly every policy over one world setting's range and write sweep_<name>.json and .png: "
        + "; ".join(f"{k}: {f} in {', '.join(f'{v:g}' for v in vs)}" for k, (f, vs) in SWEEPS.items()),
    )
    parser.add_argument("--plots", action="store_true", help="also write trajectories.png")
    parser.add_argument(
        "--out",
        help="where the report goes, a .json file in an existing directory (default: eval.json, or "
        "sweep_<name>.json, in the run directory); a sweep's PNG and --plots' trajectories go beside it",
    )
    add_progress_flag(parser)
    add_world_flags(parser)
    return parser


def main(argv=None, prog: str = "python -m sourceseek_jax.evaluate") -> int:
    hostdevices.configure_cache()  # before anything compiles
    parser = build_parser(prog)
    try:
        args, wanted = parse_run_args(parser, argv)
        if args.out is not None:
            _check_out(Path(args.out))
        run, env_config, overrides = load_checked_run(args)
        run_dir, given = run.directory, world_overrides(args)
        if args.sweep:
            field, values = SWEEPS[args.sweep]
            if field in given:
                raise UsageError(f"--sweep {args.sweep} varies --{field.replace('_', '-')}; do not also pin it")
            if field in DETECTION_FIELDS and not run.config.env.detects:
                raise UsageError(f"--sweep {args.sweep} varies the detections sensor; this run's sensor is range")
            requested = requested_worlds(args, run.config.env)
            sweep_configs = {v: _replaced(run.config.env, {**requested, field: v}, args.sweep) for v in values}
    except (UsageError, ValueError, CheckpointError) as err:
        return report(PROG, err)

    seeds = run.config.train.num_seeds
    task = run.config.env  # what the drone and the searchers were built for: overrides move the worlds only
    agents = agent_policies(run, seeds) if "agent" in wanted else {}
    where = f"{args.episodes} {args.split} worlds (eval seed {args.eval_seed})"
    print(f"run {run_dir}, {args.checkpoint} checkpoint, after epoch {run.epoch}, {where}")
    choice = "the Q-network's argmax alone"
    if agents:
        print(f"the agent chooses by {choice}")
    common = {
        "schema_version": SCHEMA_VERSION,
        "run": str(run_dir),
        "checkpoint": args.checkpoint,
        "checkpoint_epoch": run.epoch,
        "split": args.split,
        "episodes": args.episodes,
        "eval_seed": args.eval_seed,
        "worlds": args.worlds,
        "num_seeds": seeds,
        "env_overrides": overrides,
        "agent_choice": choice,
    }
    if args.sweep:
        try:
            sweep = run_sweep(
                sweep_configs, agents, wanted, args.episodes, args.eval_seed, args.split, field, task,
                not args.no_progress,
            )  # fmt: skip
        except UsageError as err:  # a policy of the user's own that is not one
            return report(PROG, err)
        print(format_sweep(sweep))
        from sourceseek_jax.plots import plot_sweep  # matplotlib: only for a sweep

        summary = {**common, "sweep": args.sweep, **sweep}
        out_path = Path(args.out) if args.out else run_dir / f"sweep_{args.sweep}.json"
        summary["plot"] = str(plot_sweep(sweep, out_path.with_suffix(".png")))
        out = write_atomic(out_path, json.dumps(summary, indent=2) + "\n")
        print(f"wrote {out} and {summary['plot']}")
        return 0

    out_path = Path(args.out) if args.out else run_dir / "eval.json"
    try:
        policies = flying_policies(run, env_config, wanted, seeds)
    except UsageError as err:
        return report(PROG, err)
    label = None if args.no_progress else "flying"
    # Every other policy is paired with each seed's agent and with each policy of the user's own.
    references = [*agents, *(n for n in policies if is_custom(n))]
    compared = compare(env_config, policies, args.episodes, args.split, args.eval_seed, task, references, label)
    rows, paired = compared["policies"], compared["paired"]
    print(format_table(rows))
    if breakdown := format_by_condition(rows):
        print(breakdown)
    print(format_found_by(rows))
    summary = {**common, "policies": rows}
    period, cap = env_config.control_period_s, env_config.max_episode_steps
    for ref, against in paired.items():
        if against:
            print(format_paired(ref, against))
    if paired:
        summary["paired"] = paired
    if len(agents) > 1:
        summary["agent_over_seeds"] = seed_spread([rows[n] for n in agents])
        print(format_spread("agent", summary["agent_over_seeds"]))
    if args.plots:
        from sourceseek_jax.plots import plot_found_by, plot_trajectories  # matplotlib: only with --plots

        env = SourceSeekEnv(env_config, task)
        keys = eval_keys(args.split, args.eval_seed, 4)
        shown = {n: p for n, p in policies.items() if not n.startswith("agent/") or n == "agent/seed0"}
        paths = fly_all(env, shown, keys, record_path=True)
        worlds = jax.device_get(jax.jit(jax.vmap(env.reset))(keys))
        picture = out_path.with_name(out_path.stem + "_trajectories.png") if args.out else run_dir / "trajectories.png"
        found = out_path.with_name(out_path.stem + "_found_by_t.png") if args.out else run_dir / "found_by_t.png"
        curves = {
            n: pairing.found_curve(r["per_world"]["outcome"], r["per_world"]["steps"], period, cap)
            for n, r in rows.items()
        }
        summary["plots"] = [
            str(plot_trajectories(env_config, worlds, paths, picture)),
            str(plot_found_by(curves, cap * period, found)),
        ]
    out = write_atomic(out_path, json.dumps(summary, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


def _check_out(path: Path) -> None:
    """A ``UsageError`` unless ``--out`` names a .json file in a directory that exists."""
    if path.suffix != ".json":
        raise UsageError(f"--out {path}: must be a .json file")
    if not path.parent.is_dir():
        raise UsageError(f"--out {path}: no directory {path.parent}")
    if path.is_dir():
        raise UsageError(f"--out {path}: is a directory")


def _replaced(task: EnvConfig, overrides: dict, sweep: str) -> EnvConfig:
    field, _ = SWEEPS[sweep]
    try:
        return pinned_worlds(task, overrides)[0]
    except ValueError as err:
        value = overrides[field]
        raise ValueError(f"--sweep {sweep}: {field}={value:g} does not fit this run's worlds: {err}") from None


def run_sweep(
    configs: dict,
    agents: dict,
    wanted: list[str],
    episodes: int,
    eval_seed: int,
    split: str,
    field: str,
    task,
    progress: bool = False,
):
    """Every policy's success and collision rates at each of ``configs`` (value -> EnvConfig).

    Neither the drone's onboard filter nor the searchers are told the value:
    they assume ``task``'s ranges (the run's, what they were built for), the
    worlds move.  The agent of a ``--num-seeds`` run is reported as its mean
    over seeds, with each seed's rates under ``per_seed``.
    """
    success: dict = {}
    collision: dict = {}
    per_seed: dict = {}
    for value, cfg in configs.items():
        policies = {**agents, **searchers(cfg, task, wanted)}
        label = f"{field}={value:g}" if progress else None
        rows = evaluate_policies(cfg, policies, episodes, eval_seed, split, task, progress=label)
        if len(agents) > 1:
            for name in agents:
                per_seed.setdefault(name, {"success_rate": [], "collision_rate": []})
                for k in ("success_rate", "collision_rate"):
                    per_seed[name][k].append(rows[name][k])
            spread = seed_spread([rows[n] for n in agents])
            rows = {"agent": {k: spread[k]["mean"] for k in ("success_rate", "collision_rate")}} | {
                n: r for n, r in rows.items() if n not in agents
            }
        for name, r in rows.items():
            success.setdefault(name, []).append(r["success_rate"])
            collision.setdefault(name, []).append(r["collision_rate"])
    out = {"field": field, "values": list(configs), "success_rate": success, "collision_rate": collision}
    if per_seed:
        out["agent_per_seed"] = per_seed
    return out


if __name__ == "__main__":
    sys.exit(main())
