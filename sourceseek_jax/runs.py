"""Run directories: the config they hold, making one, and loading a trained run back.

A run directory holds ``config.json`` (the whole ``Config``),
``metrics.jsonl``, the plots and ``checkpoints/``.  ``load_run`` is the one
way back from a directory to a trainer and its restored state (``evaluate``
and the tests use it).  Errors are ``UsageError`` (the directory)
or ``CheckpointError`` (its checkpoints), each one line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import time
import typing
from pathlib import Path

from sourceseek_jax.config import MEMORY_NETWORKS, Config, EnvConfig, TrainConfig
from sourceseek_jax.errors import UsageError
from sourceseek_jax.files import write_atomic


def config_to_dict(config: Config) -> dict:
    return dataclasses.asdict(config)


#: Learner fields retired as noise (docs/history/retired.md), each with the value that left it off: a run
#: saved before with that value reads as today's config; with another value it cannot be rebuilt.
RETIRED_FIELDS = {
    "td_lambda": 0.0,
    "lambda_steps": None,
    "critics": 1,
    "critic_consensus": False,
    "action_gap": 0.0,
    "dueling": False,
    "time_cost": 0.0,
    "guide_bonus": 0.0,
}


def _learner_of(train: dict) -> str:
    """The learner a run saved before ``TrainConfig.learner`` existed used, from its network and Q-filter."""
    if train.get("network") in MEMORY_NETWORKS:
        return "r2d2"
    return "dqfd" if train.get("demo_filter", 0.0) > 0 else "dqn"


def config_from_dict(data: dict) -> Config:
    def build(cls, values):
        hints = typing.get_type_hints(cls)
        fields = {f.name for f in dataclasses.fields(cls)}
        kwargs = {}
        for name, value in values.items():
            if name in RETIRED_FIELDS and name not in fields:
                if RETIRED_FIELDS[name] not in (None, value):
                    raise ValueError(f"config field {name!r} was retired (docs/history/retired.md), got {value!r}")
                continue
            if name not in fields:
                raise ValueError(f"unknown config field {name!r}")
            kwargs[name] = (
                tuple(value) if typing.get_origin(hints[name]) is tuple and isinstance(value, list) else value
            )
        return cls(**kwargs)

    train = data["train"]
    if "learner" not in train:
        train = {**train, "learner": _learner_of(train)}
    return Config(env=build(EnvConfig, data["env"]), train=build(TrainConfig, train))


def load_run_config(run_dir: Path, flag: str = "--run") -> Config:
    """The ``Config`` in ``run_dir/config.json``; ``flag`` names the option in the error."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise UsageError(f"{flag} {run_dir}: no config.json there (not a run directory)")
    try:
        return config_from_dict(json.loads(path.read_text()))
    except (ValueError, KeyError, TypeError) as err:
        raise UsageError(f"{flag} {run_dir}: config.json cannot be read ({err})") from None


def write_config(run_dir: Path, config: Config) -> None:
    """Writes ``run_dir/config.json`` (atomically)."""
    write_atomic(Path(run_dir) / "config.json", json.dumps(config_to_dict(config), indent=2) + "\n")


def checkpoint_bytes(config: Config) -> int:
    """About what one checkpoint takes on disk: the replay dominates."""
    from sourceseek_jax import observation, replay  # they import JAX (the mesh has been chosen by now)

    per_transition = replay.transition_bytes(observation.size(config.env))
    worlds = config.env.num_envs * 4096  # world states and forests, generously
    return config.train.num_seeds * (config.train.replay_capacity * per_transition + worlds)


def check_free_space(config: Config, directory: Path, flag: str) -> None:
    """A ``UsageError`` when ``directory``'s disk cannot hold the checkpoints the run keeps."""
    one = checkpoint_bytes(config)
    need = (config.train.keep_checkpoints + 1) * one  # +1: the one being written
    free = shutil.disk_usage(directory).free
    if free < need:
        raise UsageError(
            f"{flag} {directory}: {free / 2**20:.0f} MiB free, the run's checkpoints need about "
            f"{need / 2**20:.0f} MiB (keep_checkpoints + 1 = {config.train.keep_checkpoints + 1} of "
            f"{one / 2**20:.0f} MiB)"
        )


def _check_writable(directory: Path, flag: str) -> None:
    try:
        probe = directory / f".write-test-{os.getpid()}"
        probe.write_text("ok")
        probe.unlink()
    except OSError as err:
        raise UsageError(f"{flag} {directory}: cannot write there ({err.strerror})") from None


def run_dir_of(args: argparse.Namespace, stamp: float | None = None) -> Path:
    """The run directory the arguments name; ``stamp`` (default: now) dates an unnamed run."""
    if args.resume:
        return Path(args.resume)
    name = args.run_name or f"{args.preset}-{time.strftime('%Y%m%d-%H%M%S', time.localtime(stamp))}"
    if "/" in name or name in ("", ".", ".."):
        raise UsageError(f"--run-name must be a plain directory name, got {name!r}")
    return Path(args.runs_dir) / name


def prepare_run_dir(config: Config, args: argparse.Namespace, stamp: float | None = None) -> Path:
    """Creates (or checks, on resume) the run directory; nothing is written on error.

    A directory that cannot be written, or a disk without room for the
    checkpoints the run keeps, is reported here, before training starts.
    """
    run_dir = run_dir_of(args, stamp)
    if args.resume:
        if not run_dir.is_dir():
            raise UsageError(f"--run {run_dir}: no such run directory")
        _check_writable(run_dir, "--run")
        check_free_space(config, run_dir, "--run")
        return run_dir
    root = run_dir.parent
    if run_dir.exists() and not args.overwrite:
        raise UsageError(f"run directory {run_dir} exists; pass --overwrite to replace it, or --run {run_dir} to go on")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"--runs-dir {root}: cannot create it ({err.strerror})") from None
    _check_writable(root, "--runs-dir")
    check_free_space(config, root, "--runs-dir")
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir()
    write_config(run_dir, config)
    return run_dir


@dataclasses.dataclass
class Run:
    """A run directory loaded back: its config, a trainer for it and the restored training state."""

    directory: Path
    config: Config
    trainer: typing.Any  # agents.dqn.train.Trainer
    carry: typing.Any  # agents.dqn.train.Carry, on the host
    epoch: int  # completed epochs of the restored checkpoint

    def params(self, seed_index: int = 0):
        """The online network's parameters (of seed ``seed_index`` in a ``--num-seeds`` run)."""
        import jax  # runs.py stays JAX-free for the commands' input checks

        params = self.carry.train.params
        if self.config.train.num_seeds == 1:
            return params
        return jax.tree.map(lambda x: x[seed_index], params)

    def policy(self, seed_index: int = 0):
        """The greedy agent (of seed ``seed_index``) as a ``Policy``: ``init(key)``, ``act(memory, obs, key)``."""
        return self.trainer.policy(self.params(seed_index))


def load_run(
    run_dir: str | os.PathLike, epoch: int | None = None, mesh=None, flag: str = "--run", best: bool = False
) -> Run:
    """Loads ``run_dir``: its config, a trainer (over ``mesh``) and its newest intact checkpoint (or ``epoch``'s).

    With ``best``, the checkpoint of the epoch with the best validation (the fewest search steps) instead.

    Raises:
      UsageError: not a run directory, or its config.json cannot be read.
      CheckpointError: no checkpoint, or none that restores for this config.
    """
    from sourceseek_jax.agents.dqn.train import make_train  # heavy imports after the input is checked
    from sourceseek_jax.checkpoint import BEST, LATEST, Checkpointer

    run_dir = Path(run_dir)
    config = load_run_config(run_dir, flag)
    trainer = make_train(config, mesh)
    checkpointer = Checkpointer(run_dir, keep=config.train.keep_checkpoints, folder=BEST if best else LATEST)
    try:
        restored_epoch, carry = checkpointer.restore(trainer.init, trainer.root_key(), epoch)
    finally:
        checkpointer.close()
    return Run(directory=run_dir, config=config, trainer=trainer, carry=carry, epoch=restored_epoch)
