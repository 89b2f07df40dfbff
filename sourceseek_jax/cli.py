"""The command line, generated from the config dataclasses, and the run loop.

``python train.py --help`` lists every field of ``EnvConfig`` and
``TrainConfig`` with its default (of the chosen ``--preset``) and meaning.
Bad input gets one line on stderr naming the field and what is allowed, exit
code 2, and no run directory.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
import os
import shutil
import signal
import sys
import time
import typing
from pathlib import Path

from sourceseek_jax.config import PRESETS, Config, EnvConfig, TrainConfig

EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the command line: printed as one line, exit code 2."""


def one_line(message: object) -> str:
    """``message`` as one printable line: characters that would break or hide
    it (newlines, other line separators, control characters from a path or a
    value) are written as their escapes."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in str(message))


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, with the nearest valid flag
        if message.startswith("unrecognized arguments"):
            unknown = message.split(":", 1)[1].split()
            flag = next((u for u in unknown if u.startswith("--")), unknown[0] if unknown else "")
            name = flag.split("=", 1)[0]
            close = difflib.get_close_matches(name, self._option_string_actions, n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]}?" if close else "; see --help"
            raise UsageError(f"unknown argument {flag}{hint}")
        raise UsageError(message)


#: Short spellings of some config flags.
FLAG_ALIASES = {"scene_path": ("--scene",)}


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _parse_tuple(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(p) for p in text.split(",") if p.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _parse_bool(text: str) -> bool:
    low = text.lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _field_type(cls, field: dataclasses.Field):
    hint = typing.get_type_hints(cls)[field.name]
    if hint is bool:
        return _parse_bool, "BOOL"
    if typing.get_origin(hint) is tuple:
        return _parse_tuple, "N,N,.."
    return hint, hint.__name__.upper()


CONFIG_SECTIONS = (("env", EnvConfig, "world (EnvConfig)"), ("train", TrainConfig, "learner (TrainConfig)"))


def build_parser(defaults: Config) -> _Parser:
    """The parser, with every config field as a flag showing its default."""
    parser = _Parser(
        prog="train.py",
        description="Train a DQN drone to find a heat source in batched MJX forest worlds.",
        allow_abbrev=False,
    )
    run = parser.add_argument_group("run")
    run.add_argument("--preset", choices=sorted(PRESETS), default="default", help="config preset (default: default)")
    run.add_argument("--run-name", default=None, help="run directory name under --runs-dir (default: preset-time)")
    run.add_argument("--runs-dir", default="runs", help="where run directories are made (default: runs)")
    run.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR")
    run.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument(
        "--devices",
        type=int,
        default=None,
        metavar="N",
        help="devices the worlds are sharded over (default: all; on CPU one per core); "
        "with --num-processes, host devices per process",
    )
    multi = parser.add_argument_group("several processes (jax.distributed; flags win over the JAX_* variables)")
    multi.add_argument(
        "--coordinator", default=None, metavar="HOST:PORT", help="process 0's address (or JAX_COORDINATOR_ADDRESS)"
    )
    multi.add_argument("--num-processes", default=None, metavar="P", help="processes in the run (or JAX_NUM_PROCESSES)")
    multi.add_argument("--process-id", default=None, metavar="I", help="this process, 0 to P-1 (or JAX_PROCESS_ID)")
    for section, cls, title in CONFIG_SECTIONS:
        add_config_flags(parser.add_argument_group(title), cls, getattr(defaults, section), section)
    return parser


def add_config_flags(group, cls, values, section: str, skip: tuple[str, ...] = ()) -> None:
    """One flag per field of the dataclass ``cls``, parsed into ``section.field``.

    Flags that are not given stay out of the namespace, so a caller can tell
    an override from a default.
    """
    for field in dataclasses.fields(cls):
        if field.name in skip:
            continue
        kind, metavar = _field_type(cls, field)
        default = getattr(values, field.name)
        shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
        group.add_argument(
            _flag(field.name),
            *FLAG_ALIASES.get(field.name, ()),
            dest=f"{section}.{field.name}",
            type=kind,
            default=argparse.SUPPRESS,
            metavar=metavar,
            help=f"{field.metadata.get('help', '')} (default: {shown})",
        )


def _preset_from(argv: list[str]) -> str:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", default="default")
    known, _ = pre.parse_known_args(argv)
    if known.preset not in PRESETS:
        raise UsageError(f"--preset must be one of {', '.join(sorted(PRESETS))}, got {known.preset!r}")
    return known.preset


def parse_args(argv: list[str]) -> tuple[Config, argparse.Namespace]:
    """Config and run options from the command line.

    Raises:
      UsageError: one line naming the field and what is allowed.
    """
    preset = _preset_from(argv)
    base = PRESETS[preset]()
    parser = build_parser(base)
    args = parser.parse_args(argv)
    overrides: dict[str, dict] = {"env": {}, "train": {}}
    for dest, value in vars(args).items():
        if "." in dest:
            section, name = dest.split(".", 1)
            if isinstance(value, list):  # argparse turns "--flag=--" into [] without calling the type
                raise UsageError(f"{_flag(name)}: expected a value, got {value!r}")
            overrides[section][name] = value
    try:
        config = Config(
            env=dataclasses.replace(base.env, **overrides["env"]),
            train=dataclasses.replace(base.train, **overrides["train"]),
        )
    except ValueError as err:
        raise UsageError(_as_flag_message(str(err))) from None
    args.config_overrides = overrides
    return config, args


def _as_flag_message(message: str) -> str:
    field = message.split(" ", 1)[0]
    return f"{_flag(field)}: {message}" if field.isidentifier() else message


# Config files ------------------------------------------------------------------
def config_to_dict(config: Config) -> dict:
    return dataclasses.asdict(config)


def config_from_dict(data: dict) -> Config:
    def build(cls, values):
        hints = typing.get_type_hints(cls)
        kwargs = {}
        for name, value in values.items():
            if name not in hints:
                raise ValueError(f"unknown config field {name!r}")
            kwargs[name] = tuple(value) if typing.get_origin(hints[name]) is tuple else value
        return cls(**kwargs)

    return Config(env=build(EnvConfig, data["env"]), train=build(TrainConfig, data["train"]))


def load_run_config(run_dir: Path) -> Config:
    path = run_dir / "config.json"
    if not path.is_file():
        raise UsageError(f"--resume {run_dir}: no config.json there (not a run directory)")
    try:
        return config_from_dict(json.loads(path.read_text()))
    except (ValueError, KeyError, TypeError) as err:
        raise UsageError(f"--resume {run_dir}: config.json cannot be read ({err})") from None


def write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def checkpoint_bytes(config: Config) -> int:
    """About what one checkpoint takes on disk: the replay dominates."""
    per_transition = config.env.obs_size * 4 + 1 + 4 + 2
    worlds = config.env.num_envs * 4096  # world states and forests, generously
    return config.train.num_seeds * (config.train.replay_capacity * per_transition + worlds)


def check_free_space(config: Config, directory: Path, flag: str) -> None:
    """A ``UsageError`` when ``directory``'s disk cannot hold the checkpoints the run keeps."""
    need = (config.train.keep_checkpoints + 1) * checkpoint_bytes(config)  # +1: the one being written
    free = shutil.disk_usage(directory).free
    if free < need:
        raise UsageError(
            f"{flag} {directory}: {free / 2**20:.0f} MiB free, the run's checkpoints need about "
            f"{need / 2**20:.0f} MiB (keep_checkpoints + 1 = {config.train.keep_checkpoints + 1} of "
            f"{checkpoint_bytes(config) / 2**20:.0f} MiB)"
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
            raise UsageError(f"--resume {run_dir}: no such run directory")
        _check_writable(run_dir, "--resume")
        check_free_space(config, run_dir, "--resume")
        return run_dir
    root = run_dir.parent
    if run_dir.exists() and not args.overwrite:
        raise UsageError(f"run directory {run_dir} exists; pass --overwrite to replace it or --resume {run_dir}")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"--runs-dir {root}: cannot create it ({err.strerror})") from None
    _check_writable(root, "--runs-dir")
    check_free_space(config, root, "--runs-dir")
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir()
    write_atomic(run_dir / "config.json", json.dumps(config_to_dict(config), indent=2) + "\n")
    return run_dir


class _Interrupt:
    """Ctrl-C sets a flag the loop reads after the current epoch; a second one exits."""

    def __init__(self):
        self.requested = False
        self._previous = None

    def __enter__(self):
        self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("\ninterrupt: finishing this epoch and saving a checkpoint (Ctrl-C again to abort)", file=sys.stderr)

    def __exit__(self, *exc):
        signal.signal(signal.SIGINT, self._previous)
        return False


def _check_scene(config: Config) -> None:
    from sourceseek_jax.physics import SceneError, check_scene

    try:
        check_scene(config.env.scene_path, config.env.physics_dt_s)
    except SceneError as err:
        raise UsageError(f"--scene-path (--scene): {err}") from None


def device_mesh(config: Config, devices: int | None):
    """The device mesh of the run; a ``UsageError`` for a count that does not fit.

    With several processes the mesh spans every device of every process, and
    ``devices`` is the count each process has (set by ``hostdevices`` on CPU).
    """
    import jax

    from sourceseek_jax import sharding

    try:
        several = jax.process_count() > 1
        if several and devices is not None and devices != jax.local_device_count():
            raise UsageError(
                f"--devices: with several processes, the devices of each process; "
                f"this one has {jax.local_device_count()}, got {devices}"
            )
        if devices is None or several:
            return sharding.auto_mesh(config.env.num_envs, config.train.batch_size)
        mesh = sharding.make_mesh(devices)
        sharding.check_divisible(mesh, config.env.num_envs, config.train.batch_size)
        return mesh
    except sharding.ShardingError as err:
        raise UsageError(str(err)) from None


def process_group_of(args: argparse.Namespace):
    """The ``distributed.ProcessGroup`` the flags and ``JAX_*`` variables describe."""
    from sourceseek_jax import distributed

    try:
        return distributed.process_group(args.coordinator, args.num_processes, args.process_id)
    except distributed.DistributedError as err:
        raise UsageError(str(err)) from None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        config, args = parse_args(argv)
        if args.resume:
            given = {k: v for s in args.config_overrides.values() for k, v in s.items()}
            if given:
                raise UsageError(f"--resume takes the run's own config; drop {', '.join(map(_flag, given))}")
            config = load_run_config(Path(args.resume))
        group = process_group_of(args)
    except UsageError as err:
        print(f"train.py: error: {one_line(err)}", file=sys.stderr)
        return EXIT_USAGE
    if group.multi:
        return _main_multi(config, args, group)
    try:
        _check_scene(config)
        mesh = device_mesh(config, args.devices)
        run_dir = prepare_run_dir(config, args)
    except UsageError as err:
        print(f"train.py: error: {one_line(err)}", file=sys.stderr)
        return EXIT_USAGE
    return _train(config, args, run_dir, mesh)


def _main_multi(config: Config, args: argparse.Namespace, group) -> int:
    """One process of several: joins them, checks its input, and trains only if every process accepts its own."""
    from sourceseek_jax import distributed

    print(f"process {group.process_id} of {group.num_processes}: waiting for all at {group.coordinator}", flush=True)
    distributed.initialize(group)
    stamp = distributed.broadcast_int(int(time.time()))  # one run name on every process
    error = None
    try:
        _check_scene(config)
        mesh = device_mesh(config, args.devices)
        if distributed.is_primary():
            run_dir = prepare_run_dir(config, args, stamp)  # the run directory is shared: process 0 makes it
        else:
            run_dir = run_dir_of(args, stamp)
    except UsageError as err:
        error = err
        print(f"train.py: error: {one_line(err)}", file=sys.stderr)
    refused = distributed.agree(error is None)
    if refused:
        if error is None:
            others = ", ".join(map(str, refused))
            print(f"train.py: error: process {others} refused its input (see its error)", file=sys.stderr)
        return EXIT_USAGE
    return _train(config, args, run_dir, mesh)


def _train(config: Config, args: argparse.Namespace, run_dir: Path, mesh) -> int:
    from sourceseek_jax.training import run_training  # heavy imports after the input is checked

    with _Interrupt() as interrupt:
        return run_training(
            config, run_dir, resume=bool(args.resume), progress=not args.no_progress, interrupt=interrupt, mesh=mesh
        )
