"""Orbax checkpoints of the whole training carry, so a run continues exactly.

The carry (parameters, target parameters, optimiser state, replay, world
states, keys, counters) is saved as its flat list of leaves; typed PRNG keys
are stored as their raw key data, and empty arrays (orbax refuses them) are
rebuilt from the carry's structure on restore.  Checkpoint steps count
completed epochs.

Each checkpoint also stores a SHA-256 digest of its leaves.  Orbax writes a
checkpoint to a temporary directory and renames it when complete, so a run
killed mid-save leaves no half-written step behind; a step whose files were
damaged afterwards fails to read or to match its digest, and ``restore``
falls back to the newest older step that is intact, with a warning.

A checkpoint holds whole arrays, not per-device shards, so it restores on any
device or process count (``Trainer.placement.put`` lays it out again).
"""

from __future__ import annotations

import hashlib
import logging
import sys
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp

from sourceseek_jax.distributed import to_host

# Orbax logs every save and restore at INFO through absl.
logging.getLogger("absl").setLevel(logging.WARNING)


class CheckpointError(RuntimeError):
    """A checkpoint that is missing or cannot be read."""


class CheckpointLayoutError(CheckpointError):
    """A checkpoint of a training state laid out otherwise: another config or version wrote it, so
    every checkpoint of its run is, and ``restore`` does not fall back to an older one."""


def _another_layout(where, detail: str = "") -> CheckpointLayoutError:
    detail = f": {detail}" if detail else ""
    return CheckpointLayoutError(
        f"checkpoint {where} holds a training state of another layout{detail} "
        "(another config or another version of sourceseek_jax wrote it)"
    )


def _is_key(x) -> bool:
    return hasattr(x, "dtype") and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _leaf_name(i: int) -> str:
    """The name the ``i``-th leaf of a training state is stored under."""
    return f"{i:05d}"


def _storable_leaves(tree) -> dict:
    """Leaf index -> array, keys as raw key data; empty arrays (which orbax refuses) left out."""
    out = {}
    for i, leaf in enumerate(jax.tree.leaves(tree)):
        if _is_key(leaf):
            leaf = jax.random.key_data(leaf)
        if leaf.size:
            out[_leaf_name(i)] = leaf
    return out


def digest(stored: dict) -> str:
    """SHA-256 over the leaves' names, shapes, dtypes and bytes."""
    h = hashlib.sha256()
    for name in sorted(stored):
        a = np.ascontiguousarray(np.asarray(stored[name]))
        h.update(f"{name}:{a.shape}:{a.dtype}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _rebuild(stored: dict, template):
    leaves, treedef = jax.tree.flatten(template)
    rebuilt = []
    for i, t in enumerate(leaves):
        name = _leaf_name(i)
        if _is_key(t):
            rebuilt.append(jax.random.wrap_key_data(stored[name]))  # keys use the default impl
        elif name in stored:
            rebuilt.append(stored[name])
        else:
            rebuilt.append(jax.numpy.zeros(t.shape, t.dtype))
    return jax.tree.unflatten(treedef, rebuilt)


def _check_shapes(stored: dict, template, where) -> None:
    """Raises ``CheckpointLayoutError`` naming the first leaf whose stored shape is not ``template``'s.

    Orbax restores a leaf at the shape it was saved with, so without this a
    network whose input grew would fail later, deep inside its first call.
    """
    for i, (path, leaf) in enumerate(jax.tree_util.tree_flatten_with_path(template)[0]):
        name = _leaf_name(i)
        if name in stored and not _is_key(leaf) and tuple(stored[name].shape) != tuple(leaf.shape):
            shapes = f"{tuple(stored[name].shape)} where this config needs {tuple(leaf.shape)}"
            raise _another_layout(where, f"{jax.tree_util.keystr(path)} is {shapes}")


#: The run's own folders of checkpoints: the newest few, and the one of the best validation.
LATEST, BEST = "checkpoints", "best"


class Checkpointer:
    """Saves and restores carries under ``run_dir/folder``.

    Args:
      run_dir: the run directory.
      keep: checkpoints kept (older ones are deleted).
      folder: ``LATEST`` (every ``--checkpoint-every-epochs``) or ``BEST``
        (the epoch of the best validation so far, by its search steps, one kept).
    """

    def __init__(self, run_dir: str | Path, keep: int = 3, folder: str = LATEST):
        self.directory = (Path(run_dir) / folder).resolve()
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False)
        self.manager = ocp.CheckpointManager(self.directory, options=options)

    def save(self, epoch: int, carry) -> None:
        """Writes the carry after ``epoch`` completed epochs (blocking, atomic).

        With several processes, every process calls this: each gathers the
        whole carry, and orbax writes it from process 0.
        """
        leaves = {name: to_host(x) for name, x in _storable_leaves(carry).items()}
        args = ocp.args.Composite(
            state=ocp.args.StandardSave(leaves),
            digest=ocp.args.JsonSave({"epoch": epoch, "sha256": digest(leaves)}),
        )
        self.manager.save(epoch, args=args, force=True)
        self.manager.wait_until_finished()

    def latest_epoch(self) -> int | None:
        return self.manager.latest_step()

    def epochs(self) -> list[int]:
        """Epochs with a checkpoint, oldest first."""
        return sorted(self.manager.all_steps())

    def _read(self, epoch: int, abstract: dict) -> dict:
        try:
            restored = self.manager.restore(
                epoch,
                args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract), digest=ocp.args.JsonRestore()),
            )
            stored, meta = dict(restored["state"]), restored["digest"]
        except Exception as err:  # orbax raises many kinds; the path is what the user needs
            where = self.directory / str(epoch)
            if "Structure mismatch" in str(err):  # orbax lists every stored leaf after it
                raise _another_layout(where) from None
            text = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise CheckpointError(f"checkpoint {where} cannot be read: {text[:200]}") from None
        if meta.get("sha256") != digest(stored):
            raise CheckpointError(f"checkpoint {self.directory / str(epoch)} is corrupt (its digest does not match)")
        return stored

    def restore(self, init_fn, key, epoch: int | None = None):
        """Restores a carry shaped like ``init_fn(key)`` (which is only traced, not run).

        Without ``epoch``, the newest intact checkpoint: a newer one that cannot
        be read or fails its digest is skipped with a warning on stderr.

        Raises:
          CheckpointError: naming the directory, when there is nothing to read;
            ``CheckpointLayoutError`` at once when a checkpoint holds another layout.
        """
        candidates = [epoch] if epoch is not None else self.epochs()[::-1]
        if not candidates:
            raise CheckpointError(f"no checkpoint in {self.directory}")
        abstract = jax.eval_shape(lambda: _storable_leaves(init_fn(key)))
        template = jax.eval_shape(init_fn, key)
        errors = []
        for step in candidates:
            try:
                stored = self._read(step, abstract)
                _check_shapes(stored, template, self.directory / str(step))
            except CheckpointLayoutError:
                raise
            except CheckpointError as err:
                errors.append(str(err))
                if epoch is None:
                    print(f"warning: {err}; trying an older checkpoint", file=sys.stderr)
                continue
            return step, _rebuild(stored, template)
        raise CheckpointError(errors[0] if len(errors) == 1 else f"no intact checkpoint in {self.directory}")

    def close(self) -> None:
        self.manager.close()


def trees_equal(a, b) -> bool:
    """Bit-for-bit equality of two pytrees (keys compared by their data)."""
    la, lb = _storable_leaves(a), _storable_leaves(b)
    return la.keys() == lb.keys() and all(np.array_equal(np.asarray(la[k]), np.asarray(lb[k])) for k in la)
