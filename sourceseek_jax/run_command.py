"""What every command that flies a trained run shares (``evaluate``, ``render``).

The flags (``--run``, ``--checkpoint``, ``--split``, ``--eval-seed``,
``--policies``, ``--no-progress``, the world overrides and ``--worlds``),
their checks, loading the run with its worlds pinned, and the choice of the
policies that fly: one home, so the two commands read the same flags the same
way and say the same thing about bad input.

A policy of the user's own flies beside the built-in ones as ``MODULE:FACTORY``
in ``--policies`` (``custom_policy``): ``FACTORY(config)`` (or
``FACTORY(config, task=task)`` where it takes a ``task``) returns a policy
(``agents.policy.Policy``) for worlds of ``config``.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
from pathlib import Path

from sourceseek_jax import runs
from sourceseek_jax.agents.baselines import baseline_policies
from sourceseek_jax.agents.policy import FunctionPolicy, Policy
from sourceseek_jax.checkpoint import BEST, LATEST
from sourceseek_jax.cli import add_config_flags
from sourceseek_jax.config import RANGE_FIELDS, EnvConfig, as_range
from sourceseek_jax.errors import UsageError
from sourceseek_jax.heldout import SPLITS


def hardest_corner(task: EnvConfig) -> dict:
    """Every range of ``task`` at its hardest end: the most noise, the strongest dimming (the least
    attenuation factor), the fastest walker and the largest arena; with detections, the least chance at
    the person, the shortest detection length and the most false alarms."""
    noise, attenuation, speed, arena = (as_range(getattr(task, f)) for f in RANGE_FIELDS)
    hardest = {
        "signal_noise_std": noise[1],
        "los_attenuation": attenuation[0],
        "source_speed_mps": speed[1],
        "arena_size_m": arena[1],
    }
    if task.detects:
        hardest |= {"detect_p0": task.detect_p0[0], "detect_length_m": task.detect_length_m[0]}
        hardest["false_alarm_rate"] = task.false_alarm_rate[1]
    return hardest


#: ``--worlds NAME``: named sets of worlds, each the run's task with some world fields pinned.
WORLD_SETS = {"hardest": hardest_corner}


def agent_policies(run, seeds: int) -> dict[str, Policy]:
    """The greedy agent of each seed: ``agent``, or ``agent/seed<i>`` for a ``--num-seeds`` run."""
    if seeds == 1:
        return {"agent": run.policy(0)}
    return {f"agent/seed{i}": run.policy(i) for i in range(seeds)}


def pick(policies: dict, wanted: list[str]) -> dict:
    """The policies named in ``wanted`` (``agent`` stands for every seed's agent), in their own order."""
    return {n: p for n, p in policies.items() if n.split("/")[0] in wanted}


def add_world_flags(parser) -> None:
    """The world overrides of every command that flies a run (``--signal-noise-std 0.1``, ...)."""
    worlds = parser.add_argument_group("worlds (a flag not given keeps the run's own value, in its config.json)")
    worlds.add_argument(
        "--worlds",
        choices=tuple(WORLD_SETS),
        default=None,
        help="a named set of worlds: hardest = every range of the run's task at its hardest end (the most noise, "
        "the strongest dimming, the fastest walker, the largest arena); world flags given too win",
    )
    add_config_flags(
        worlds, EnvConfig, EnvConfig(), "env", skip=("num_envs", "scene_path"), default_text="the run's own value"
    )


def add_policies_flag(parser, default: str, default_text: str) -> None:
    """``--policies`` (``--policy`` is its older spelling): a comma-separated list of ``policy_names``
    and ``MODULE:FACTORY`` policies of the user's own."""
    parser.add_argument(
        "--policies",
        "--policy",
        dest="policies",
        default=default,
        help=f"comma-separated policies, of: {', '.join(policy_names())}, or MODULE:FACTORY for one of your own "
        f"(FACTORY(config) returns a policy with init and act; docs/evaluation.md) (default: {default_text})",
    )


def is_custom(name: str) -> bool:
    """Whether a ``--policies`` entry names a policy of the user's own (``MODULE:FACTORY``)."""
    return ":" in name


def policy_factory(spec: str, flag: str = "--policies"):
    """The factory a ``MODULE:FACTORY`` entry names, imported; a ``UsageError`` that says what is wrong."""
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr.isidentifier():
        raise UsageError(f"{flag} {spec}: a policy of your own is MODULE:FACTORY, e.g. mypkg.policies:make_policy")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise UsageError(f"{flag} {spec}: cannot import {module_name} ({err})") from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise UsageError(f"{flag} {spec}: {module_name} has no function {attr}")
    return factory


def custom_policy(spec: str, config: EnvConfig, task: EnvConfig | None = None, flag: str = "--policies") -> Policy:
    """The policy of a ``MODULE:FACTORY`` entry for worlds of ``config``: ``FACTORY(config)``, or
    ``FACTORY(config, task=task)`` where the factory takes a ``task`` (what the drone was built for, as the
    searchers that model the sensor are given).  A ``UsageError`` if it returns no policy."""
    factory = policy_factory(spec, flag)
    takes_task = "task" in inspect.signature(factory).parameters
    policy = factory(config, task=task or config) if takes_task else factory(config)
    if not (callable(getattr(policy, "init", None)) and callable(getattr(policy, "act", None))):
        raise UsageError(
            f"{flag} {spec} returned {type(policy).__name__}, not a policy with init(key) and "
            "act(memory, observation, key) (sourceseek_jax.agents.policy)"
        )
    return FunctionPolicy(
        policy.init, policy.act, bool(getattr(policy, "privileged", False)), getattr(policy, "believes", None)
    )


def searchers(config: EnvConfig, task: EnvConfig, wanted: list[str]) -> dict[str, Policy]:
    """The searchers of ``wanted`` for worlds of ``config``, built for ``task``: the built-in ones in their own
    order, then the user's ``MODULE:FACTORY`` ones in the order asked for (named as given)."""
    own = {name: custom_policy(name, config, task) for name in wanted if is_custom(name)}
    return {**pick(baseline_policies(config, task), wanted), **own}


def add_progress_flag(parser) -> None:
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (it goes to stderr)")


def world_overrides(args) -> dict:
    """The ``EnvConfig`` fields the world flags of ``add_world_flags`` set (not ``--worlds``)."""
    return {k.split(".", 1)[1]: v for k, v in vars(args).items() if k.startswith("env.")}


def world_set(args, task: EnvConfig) -> dict:
    """The fields ``--worlds`` pins in ``task``'s worlds (none without it)."""
    return WORLD_SETS[args.worlds](task) if getattr(args, "worlds", None) else {}


def requested_worlds(args, task: EnvConfig) -> dict:
    """The world fields the command pins in ``task``'s worlds: ``--worlds``' set, then the world flags given,
    which win."""
    return {**world_set(args, task), **world_overrides(args)}


def pinned_worlds(task: EnvConfig, overrides: dict) -> tuple[EnvConfig, dict]:
    """``task``'s worlds with ``overrides`` applied, and the overrides in full.

    A run's ``num_trees`` trunks stand in its largest arena, and a smaller
    world keeps those inside it.  So an arena pinned no larger than that
    (``--arena-size-m 40`` on a run drawn from 30-100 m) keeps the task's
    density, as the world of that side the task draws does: ``num_trees``
    scales with the area, unless it is given too.  A larger arena spreads the
    run's trunks over it.  A ``ValueError`` names a value that does not fit.
    """
    overrides = dict(overrides)
    if "arena_size_m" in overrides and "num_trees" not in overrides:
        side = dataclasses.replace(task, arena_size_m=overrides["arena_size_m"]).largest_arena_m
        if side < task.largest_arena_m:
            overrides["num_trees"] = round(task.num_trees * (side / task.largest_arena_m) ** 2)
    return dataclasses.replace(task, **overrides), overrides


def policy_names() -> list[str]:
    """``agent`` and every searcher's name, of either sensor (``belief`` flies only where the run keeps an
    onboard filter; the detections searchers only on a detections run, the range ones only on a range run)."""
    ranged = EnvConfig(num_trees=0, belief_particles=1)
    detecting = dataclasses.replace(ranged, sensor="detections", observe_position=True)
    return ["agent", *dict.fromkeys([*baseline_policies(ranged), *baseline_policies(detecting)])]


def add_run_flags(parser, split_help: str) -> None:
    """The flags of every command that flies a run: ``--run``, ``--checkpoint``, ``--split``, ``--eval-seed``."""
    parser.add_argument("--run", required=True, help="run directory with checkpoints")
    parser.add_argument(
        "--checkpoint",
        choices=("best", "latest"),
        default=None,
        help="the checkpoint of the epoch with the best validation, the fewest search steps (default, where "
        "the run validated: chosen on val worlds), or the newest (default where it never validated)",
    )
    parser.add_argument("--split", choices=tuple(SPLITS), default="val", help=split_help)
    parser.add_argument("--eval-seed", type=int, default=0, help="seed of the held-out worlds (default: 0)")


def chosen_policies(text: str, flag: str) -> list[str]:
    """The policy names of a comma-separated ``flag``; a ``UsageError`` for an unknown one, or a
    ``MODULE:FACTORY`` one that does not import."""
    names = policy_names()
    wanted = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in wanted if n not in names and not is_custom(n)]
    if unknown or not wanted:
        given = unknown[0] if unknown else "(none)"
        raise UsageError(f"{flag}: unknown policy {given}; allowed: {', '.join(names)}, or MODULE:FACTORY")
    for name in wanted:
        if is_custom(name):
            policy_factory(name, flag)
    return wanted


def load_checked_run(args):
    """The run of ``--run``, its worlds with the world flags applied and those overrides in full
    (``pinned_worlds``); a ``UsageError`` for a non-run."""
    run_dir = Path(args.run)
    if not (run_dir / LATEST).is_dir():
        raise UsageError(f"--run {run_dir}: no {LATEST} directory there")
    if args.checkpoint is None:  # the agent the run stands for: its best on val where it validated
        args.checkpoint = "best" if (run_dir / BEST).is_dir() else "latest"
    if args.checkpoint == "best" and not (run_dir / BEST).is_dir():
        raise UsageError(f"--checkpoint best: {run_dir} has no {BEST}/ (it never validated: --eval-every 0)")
    run = runs.load_run(run_dir, best=args.checkpoint == "best")
    return (run, *pinned_worlds(run.config.env, requested_worlds(args, run.config.env)))


def parse_run_args(parser, argv) -> tuple:
    """``argv`` parsed by ``parser`` (built with ``add_run_flags``, ``--episodes`` and ``add_policies_flag``),
    with the checks both commands make: ``(args, the policy names asked for)``.

    Raises:
      UsageError: ``--episodes`` below 1, or an unknown policy.
    """
    args = parser.parse_args(argv)
    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    return args, chosen_policies(args.policies, "--policies")


def flying_policies(run, env_config: EnvConfig, wanted: list[str], seeds: int = 1) -> dict[str, Policy]:
    """The policies of ``wanted`` for worlds of ``env_config``: the agent of each of ``seeds`` seeds first
    (``agent_policies``), then the searchers (``searchers``), built for the run's task (what the drone
    was built for: world overrides move the worlds only)."""
    agents = agent_policies(run, seeds) if "agent" in wanted else {}
    flown = searchers(env_config, run.config.env, wanted)
    if wanted != policy_names():  # all of them, the default, is every one these worlds have
        missing = [n for n in wanted if n != "agent" and n not in flown]
        if missing:
            raise UsageError(
                f"--policies: {missing[0]} does not fly on this run's worlds (sensor {env_config.sensor}, "
                f"belief_particles {env_config.belief_particles}); these do: {', '.join(['agent', *flown])}"
            )
    return {**agents, **flown}
