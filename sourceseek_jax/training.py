"""The Python loop around the jitted epochs: logs, progress, checkpoints, plots."""

from __future__ import annotations

import functools
import json
import math
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P
from tqdm import tqdm

from sourceseek_jax import distributed, hostdevices, observation
from sourceseek_jax import replay as replay_lib
from sourceseek_jax.agents.dqn.train import Trainer, make_train
from sourceseek_jax.checkpoint import BEST, Checkpointer, CheckpointError
from sourceseek_jax.cli import COMMAND, PROG, spelled
from sourceseek_jax.config import Config
from sourceseek_jax.errors import report
from sourceseek_jax.heldout import eval_keys, rollout
from sourceseek_jax.wrappers import WORLDS

#: Fields of metrics.jsonl that measure wall-clock time; the only ones that
#: differ between two runs of the same config and seed on the same machine.
TIMING_FIELDS = ("env_steps_per_s", "wall_time_s", "elapsed_s", "val_time_s", "unix_time_s")
#: Exit code of a run stopped because its loss or parameters became non-finite.
EXIT_NONFINITE = 3


@jax.jit
def _params_finite(train_state) -> jax.Array:
    leaves = jax.tree.leaves((train_state.params, train_state.target_params))
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


def learner_finite(carry, metrics: dict) -> bool:
    """The epoch's losses and the parameters are all finite."""
    return bool(np.all(np.isfinite(np.asarray(metrics["loss"])))) and bool(_params_finite(carry.train))


def _value(x):
    """Plain floats for metrics.jsonl (a list per seed); None where there is nothing to average."""
    x = np.round(np.asarray(x, np.float64), 6)
    clean = np.where(np.isfinite(x), x, None)
    return clean.tolist() if x.ndim else (float(x) if np.isfinite(x) else None)


@functools.lru_cache(maxsize=8)
def make_validation(trainer: Trainer):
    """The learning curve's measurement, compiled once: ``params -> (success rate, collision rate, search
    steps)``, the last the mean over the worlds of the steps to find the person, a search not found
    (given up or crashed) counting its world's whole step limit: what the best checkpoint is chosen by.

    The greedy agent flies the first ``eval_episodes`` worlds of the ``val``
    split (eval seed 0), the same worlds every time and the same ones
    ``evaluate --split val`` flies first; one rate per seed of a
    ``--num-seeds`` run.  With a mesh the worlds are split over its devices.
    """
    cfg = trainer.config
    episodes = cfg.train.eval_episodes
    mesh = trainer.placement.mesh

    def rates(params):
        keys = eval_keys("val", 0, episodes)
        if mesh is not None and episodes % mesh.size == 0:
            keys = jax.lax.with_sharding_constraint(keys, NamedSharding(mesh, P(WORLDS)))
        flown = rollout(trainer.env, trainer.policy(params), keys)
        outcome = flown["outcome"]
        search_steps = jnp.where(outcome == 0, flown["steps"], flown["cap"])
        return jnp.mean(outcome == 0), jnp.mean(outcome == 1), jnp.mean(search_steps.astype(jnp.float32))

    fn = rates if cfg.train.num_seeds == 1 else jax.vmap(rates)
    options = hostdevices.compiler_options() or None
    if mesh is None:
        return jax.jit(fn, compiler_options=options)
    return jax.jit(fn, out_shardings=NamedSharding(mesh, P()), compiler_options=options)


def validation_record(validate, params) -> dict:
    """The ``val_*`` fields of an epoch's line of metrics.jsonl."""
    t0 = time.perf_counter()
    success, collision, search_steps = jax.device_get(validate(params))
    return {
        "val_success_rate": _value(success),
        "val_collision_rate": _value(collision),
        "val_search_steps": _value(search_steps),
        "val_time_s": round(time.perf_counter() - t0, 3),
    }


def epoch_record(trainer: Trainer, epoch: int, metrics: dict, seconds: float) -> dict:
    """One line of metrics.jsonl after ``epoch`` (1-based) completed epochs."""
    cfg = trainer.config
    iterations = epoch * cfg.train.iterations_per_epoch
    m = {k: np.asarray(v, np.float64) for k, v in metrics.items()}
    episodes = m["episodes"]
    per_episode = np.maximum(episodes, 1.0)

    env_steps = iterations * cfg.env.num_envs * cfg.train.num_seeds
    schedules = trainer.schedules(iterations)
    return {
        "epoch": epoch,
        "iterations": iterations,
        "env_steps": env_steps,
        "updates": schedules["updates"],
        "episodes": _value(episodes),
        "mean_return": _value(np.where(episodes > 0, m["return_sum"] / per_episode, np.nan)),
        "success_rate": _value(m["successes"] / per_episode),
        "collision_rate": _value(m["collisions"] / per_episode),
        "loss": _value(m["loss"]),
        "q_mean": _value(m["q_mean"]),
        "nonfinite_resets": _value(m["nonfinite"]),
        "epsilon": round(schedules["epsilon"], 6),
        "learning_rate": schedules["learning_rate"],
        "env_steps_per_s": round(cfg.train.iterations_per_epoch * cfg.env.num_envs * cfg.train.num_seeds / seconds, 1),
        "wall_time_s": round(seconds, 3),
    }


#: Fields of metrics.jsonl that are not curves (TensorBoard gets every other number).
_NOT_SCALARS = ("epoch", "iterations", "env_steps", "updates")


class TensorBoard:
    """TensorBoard event files beside metrics.jsonl (``run_dir/tensorboard``), written with tensorboardX.

    Every number of an epoch's line of metrics.jsonl becomes a scalar at step
    ``env_steps`` (``<name>/seed<i>`` for each seed of a ``--num-seeds`` run).
    A resumed run purges the events logged after its checkpoint, as
    metrics.jsonl drops those lines.
    """

    def __init__(self, run_dir: Path, purge_step: int | None):
        from tensorboardX import SummaryWriter  # the TensorBoard extra: only where a run logs events

        self.writer = SummaryWriter(str(run_dir / "tensorboard"), purge_step=purge_step, flush_secs=10)

    def write(self, record: dict) -> None:
        step = record["env_steps"]
        for name, value in record.items():
            if name in _NOT_SCALARS:
                continue
            if isinstance(value, list):
                for seed, v in enumerate(value):
                    if v is not None:
                        self.writer.add_scalar(f"{name}/seed{seed}", v, step)
            elif isinstance(value, (int, float)):
                self.writer.add_scalar(name, value, step)

    def close(self) -> None:
        self.writer.close()


def read_metrics(path: Path, upto_epoch: int | None = None) -> list[dict]:
    if not path.is_file():
        return []
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return [r for r in rows if upto_epoch is None or r["epoch"] <= upto_epoch]


def run_training(
    config: Config, run_dir: Path, resume: bool, progress: bool, interrupt, mesh=None, command: str = COMMAND
) -> int:
    """Trains ``config`` in ``run_dir``, its worlds sharded over ``mesh``; returns the exit code.

    ``command`` is the training command as the user typed it: the hints at the
    end name it, and the evaluate and render commands spelled the same way.

    With several processes (``distributed``) every process runs this; only
    process 0 prints progress and writes metrics and plots, and a Ctrl-C on
    any process stops all of them after the same epoch.
    """
    from sourceseek_jax.plots import plot_training  # matplotlib (about a second): only where a run draws

    began = time.perf_counter()
    primary = distributed.is_primary()
    say = print if primary else (lambda *a, **k: None)
    say(f"run directory: {run_dir}")
    trainer = make_train(config, mesh)
    _say_devices(config, mesh, say)
    checkpointer = Checkpointer(run_dir, keep=config.train.keep_checkpoints)
    try:
        start_epoch, carry = _start(trainer, checkpointer, resume, say)
    except CheckpointError as err:
        checkpointer.close()
        return report(PROG, err)
    log_path = run_dir / "metrics.jsonl"
    if primary:  # the log of a resumed run continues after the checkpoint's epoch
        rows = read_metrics(log_path, upto_epoch=start_epoch)
        log_path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    _say_replay(config, carry, say)
    started = time.perf_counter()
    epoch_fn = trainer.placement.compile_epoch(trainer.run_epoch, carry)
    say(f"compiled one epoch in {time.perf_counter() - started:.1f} s")
    best = Checkpointer(run_dir, keep=1, folder=BEST) if config.train.eval_every_epochs else None
    epoch, diverged, last_good, reached = _loop(
        trainer, epoch_fn, carry, start_epoch, (checkpointer, best), log_path, interrupt, progress and primary, began
    )
    if not primary:
        return EXIT_NONFINITE if diverged else 0
    plot_training(read_metrics(log_path), run_dir)
    cfg = config.train
    if diverged:
        kept = f"the last good checkpoint, epoch {last_good}, is kept" if last_good is not None else "none was saved"
        report(
            PROG,
            f"the loss or the parameters became non-finite in epoch {epoch + 1}; "
            f"training stopped and {kept} in {run_dir} (lower learning_rate or reward_scale)",
        )
        return EXIT_NONFINITE
    evaluate, render = (spelled(c, like=command) for c in ("sourceseek-evaluate", "sourceseek-render"))
    then = f"evaluate with: {evaluate} --run {run_dir} --split test; watch it with: {render} --run {run_dir}"
    if reached is not None:
        target = f"{cfg.target_success:g} ({reached:.3f})"
        print(f"reached the target validation success {target} at epoch {epoch} of {cfg.epochs}; {then}")
    elif epoch < cfg.epochs:
        print(f"stopped after epoch {epoch} of {cfg.epochs}; continue with: {command} --run {run_dir}")
    else:
        print(f"done: {epoch} epochs; {then}")
    return 0


def _say_devices(config: Config, mesh, say) -> None:
    if mesh is None:
        return
    processes = distributed.process_count()
    where = f" in {processes} processes" if processes > 1 else ""
    say(
        f"devices: {mesh.size} x {mesh.devices.flat[0].platform}{where}, {config.env.num_envs // mesh.size} worlds each"
    )


def _start(trainer: Trainer, checkpointer: Checkpointer, resume: bool, say):
    """(completed epochs, carry): the newest intact checkpoint on resume, else a fresh start."""
    key = trainer.root_key()
    if not resume:
        return 0, trainer.placement.init(trainer.init, key)
    start_epoch, carry = checkpointer.restore(trainer.init, key)
    say(f"resumed from epoch {start_epoch} of {trainer.config.train.epochs}")
    return start_epoch, trainer.placement.put(carry)


def _say_replay(config: Config, carry, say) -> None:
    replay0 = carry.replay if config.train.num_seeds == 1 else jax.tree.map(lambda x: x[0], carry.replay)
    per_transition = replay_lib.bytes_per_transition(replay0)
    once = replay_lib.transition_bytes(observation.size(config.env))
    memory = sum(x.nbytes for x in jax.tree.leaves(replay0.memory)) / replay0.action.size
    stored = f"; the network's memory {memory:.1f}" if memory else ""
    say(
        f"replay: {config.train.replay_capacity} transitions, {per_transition:.1f} bytes each "
        f"({(per_transition - memory) / once:.3f} x one observation + action, reward, flags{stored})"
    )


def _loop(
    trainer: Trainer, epoch_fn, carry, epoch: int, checkpointers, log_path: Path, interrupt, show: bool, began: float
):
    """Runs epochs until the last, a Ctrl-C, a non-finite learner or the target validation success.

    Returns (epoch, diverged, last good epoch, the validation success that
    reached ``target_success`` or None).  Logs each epoch to ``log_path``
    (process 0 only), with ``elapsed_s`` since ``began``, the wall clock
    ``unix_time_s`` and, every ``eval_every_epochs``, the validation rates;
    checkpoints every ``checkpoint_every_epochs``, at the end, on a Ctrl-C
    and on reaching the target.  ``checkpointers`` is (those, the best's or None): a validation
    whose search steps (``make_validation``: finding more people, and sooner) are fewer than every
    earlier one's of the run (with ``--num-seeds``, their mean) also saves the carry as the best.  A
    non-finite epoch is neither logged nor saved.
    """
    cfg = trainer.config.train
    checkpointer, best = checkpointers
    best_val = min((float(np.mean(r["val_search_steps"])) for r in read_metrics(log_path) if "val_search_steps" in r),
                   default=math.inf)  # fmt: skip
    resumed_at = epoch * cfg.iterations_per_epoch * trainer.config.env.num_envs * cfg.num_seeds
    board = TensorBoard(log_path.parent, resumed_at or None) if distributed.is_primary() else None
    validate = make_validation(trainer) if cfg.eval_every_epochs else None
    last_val = None  # the newest validation success rate, shown on the progress bar
    reached = None
    bar = tqdm(total=cfg.epochs, initial=epoch, disable=not show, unit="epoch", dynamic_ncols=True)
    try:
        with log_path.open("a") if distributed.is_primary() else open(os.devnull, "a") as log:
            while epoch < cfg.epochs:
                t0 = time.perf_counter()
                carry, metrics = epoch_fn(carry)
                metrics = jax.device_get(metrics)
                if not learner_finite(carry, metrics):
                    return epoch, True, checkpointer.latest_epoch(), None
                epoch += 1
                record = epoch_record(trainer, epoch, metrics, time.perf_counter() - t0)
                if validate is not None and epoch % cfg.eval_every_epochs == 0:
                    record.update(validation_record(validate, carry.train.params))
                    last_val = record["val_success_rate"]
                    # Process 0's log decides, so every process saves (orbax's save is collective) or none.
                    search_steps = float(np.mean(record["val_search_steps"]))
                    improved = distributed.is_primary() and search_steps < best_val
                    if best is not None and distributed.any_process(improved):
                        best_val = search_steps
                        best.save(epoch, carry)
                    # The rates are replicated, so every process stops after the same epoch.
                    if 0 < cfg.target_success <= float(np.mean(last_val)):
                        reached = float(np.mean(last_val))
                record["elapsed_s"] = round(time.perf_counter() - began, 3)
                record["unix_time_s"] = round(time.time(), 3)
                log.write(json.dumps(record) + "\n")
                log.flush()
                if board is not None:
                    board.write(record)
                bar.update(1)
                bar.set_postfix(
                    steps_s=f"{record['env_steps_per_s']:.0f}",
                    success=_short(record["success_rate"]),
                    ret=_short(record["mean_return"]),
                    loss=_short(record["loss"]),
                    eps=f"{record['epsilon']:.2f}",
                    **({"val": _short(last_val)} if last_val is not None else {}),
                )
                stop = distributed.any_process(interrupt.requested) or reached is not None
                if epoch % cfg.checkpoint_every_epochs == 0 or epoch == cfg.epochs or stop:
                    checkpointer.save(epoch, carry)
                if stop:
                    break
    finally:
        bar.close()
        checkpointer.close()
        if best is not None:
            best.close()
        if board is not None:
            board.close()
    return epoch, False, None, reached


def _short(x) -> str:
    values = [v for v in np.atleast_1d(np.asarray(x, dtype=object)) if v is not None]
    return f"{np.mean(np.asarray(values, np.float64)):.3g}" if values else "-"
