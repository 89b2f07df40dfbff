"""The world axis sharded over devices: one code path for 1 CPU, N host devices, N GPUs.

Worlds, their observations and the replay's world columns are split over a
one-axis mesh (``WORLDS``); parameters, optimiser state, keys and counters are
replicated.  The training loop is one global program under ``jit``: XLA
partitions the batched physics along the world axis and reduces the gradient
across devices.  The replay is the one place written per device: each device
draws its share of a stratified batch from its own world columns
(``sample_sharded``), so the batch, and hence the run, is the same on any
device count up to the order of floating-point sums.

Host devices on CPU must be chosen before JAX starts (``hostdevices``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from sourceseek_jax import hostdevices
from sourceseek_jax import replay as replay_lib
from sourceseek_jax.wrappers import WORLDS


class ShardingError(ValueError):
    """A device count the worlds or the batch cannot be split over."""


def make_mesh(num_devices: int | None = None) -> Mesh:
    """A mesh of the first ``num_devices`` devices (default: all) along ``WORLDS``."""
    devices = jax.devices()
    n = len(devices) if num_devices is None else num_devices
    if not 1 <= n <= len(devices):
        raise ShardingError(f"--devices must be 1 to {len(devices)} (the {devices[0].platform} devices), got {n}")
    return Mesh(devices[:n], (WORLDS,))


def auto_mesh(num_envs: int, batch_size: int, batch_name: str = "batch_size") -> Mesh:
    """The most devices, up to all of them, that the worlds and the batch (of ``batch_size`` draws, named
    ``batch_name`` in the config) split over evenly.

    With several processes, always all of them (each process must own a share
    of the worlds); ``check_divisible`` says when they do not split.
    """
    n = len(jax.devices())
    if jax.process_count() > 1:
        mesh = make_mesh(n)
        check_divisible(mesh, num_envs, batch_size, batch_name)
        return mesh
    while n > 1 and (num_envs % n or replay_lib.num_strata(batch_size, num_envs) % n):
        n -= 1
    return make_mesh(n)


def check_divisible(mesh: Mesh, num_envs: int, batch_size: int, batch_name: str = "batch_size") -> None:
    """Raises ``ShardingError`` naming the field that does not split over the mesh (``batch_name``: what
    ``batch_size`` draws are called in the config: ``batch_size``, or a recurrent network's sequences)."""
    n = mesh.shape[WORLDS]
    if num_envs % n:
        raise ShardingError(f"num_envs: must be a multiple of the {n} devices, got {num_envs}")
    strata = replay_lib.num_strata(batch_size, num_envs)
    if strata % n:
        raise ShardingError(
            f"batch_size: gcd({batch_name}, num_envs) = {strata} must be a multiple of the {n} devices, "
            f"got {batch_size}"
        )


def replicated(tree):
    """A ``PartitionSpec`` tree for ``tree``: every leaf replicated (parameters, keys, counters)."""
    return jax.tree.map(lambda _: P(), tree)


def split_on_worlds(tree, seed_axis: bool = False):
    """A ``PartitionSpec`` tree for ``tree``: every leaf split on its world axis, the first (after the seed
    axis of a ``--num-seeds`` batch)."""
    lead = (None,) if seed_axis else ()
    return jax.tree.map(lambda _: P(*lead, WORLDS), tree)


def replay_columns(state: replay_lib.ReplayState, seed_axis: bool = False) -> replay_lib.ReplayState:
    """A ``PartitionSpec`` tree for a replay: its world columns split, its counters replicated."""
    lead = (None,) if seed_axis else ()
    return jax.tree.map(lambda spec: P(*lead, *spec), replay_specs(state))


@dataclasses.dataclass(frozen=True)
class Placement:
    """Where a run's carry lives and how its programs are compiled there: the one home of placement.

    ``specs`` is the learner's layout of its carry (a ``PartitionSpec`` tree for
    a carry of arrays or shape structs, built from ``replicated``,
    ``split_on_worlds`` and ``replay_columns``); without a ``mesh`` everything
    keeps JAX's default placement.  The training loop builds a carry with
    ``init``, moves a restored one with ``put`` and runs ``compile_epoch``'s
    program, never naming the carry's fields.
    """

    mesh: Mesh | None
    specs: Callable

    def shardings(self, carry):
        """Where each leaf of ``carry`` lives (None without a mesh)."""
        if self.mesh is None:
            return None
        return jax.tree.map(lambda spec: NamedSharding(self.mesh, spec), self.specs(carry))

    def put(self, carry):
        """``carry`` (a restored checkpoint, say) moved onto the mesh."""
        return carry if self.mesh is None else put(carry, self.shardings(carry))

    def init(self, init: Callable, key: jax.Array):
        """``init(key)`` compiled and laid out over the mesh."""
        abstract = jax.eval_shape(init, key)
        return jax.jit(init, out_shardings=self.shardings(abstract))(key)

    def compile_epoch(self, run_epoch: Callable, carry) -> Callable:
        """``run_epoch`` (carry -> (carry, metrics)) compiled for ``carry``'s layout with the training's compiler
        options; the carry is donated, the metrics replicated."""
        options = hostdevices.compiler_options() or None
        if self.mesh is None:
            return jax.jit(run_epoch, donate_argnums=0).lower(carry).compile(options)
        sh = self.shardings(carry)
        fn = jax.jit(run_epoch, in_shardings=(sh,), out_shardings=(sh, NamedSharding(self.mesh, P())), donate_argnums=0)
        return fn.lower(carry).compile(options)


def put(tree, shardings):
    """``tree`` (host or single-device arrays, a restored checkpoint say) laid out as ``shardings``.

    Each process builds only its own devices' shards from its copy of the
    whole value, so this also works where the mesh spans several processes
    (which ``jax.device_put`` refuses for committed arrays).  Typed PRNG keys
    are laid out as their key data and wrapped again.
    """

    def one(x, s):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            return jax.random.wrap_key_data(one(jax.random.key_data(x), s), impl=jax.random.key_impl(x))
        host = np.asarray(x)
        return jax.make_array_from_callback(host.shape, s, lambda index: host[index])

    return jax.tree.map(one, tree, shardings)


def replay_specs(state: replay_lib.ReplayState) -> replay_lib.ReplayState:
    world_cols = P(None, WORLDS)
    return state.replace(
        obs=world_cols,
        action=world_cols,
        reward=world_cols,
        terminated=world_cols,
        last=world_cols,
        insert=P(),
        size=P(),
        memory=jax.tree.map(lambda _: world_cols, state.memory),
    )


def shard_sampler(mesh: Mesh, sample_block: Callable) -> Callable:
    """``sample(state, key, batch_size, *args)`` from ``sample_block`` (``replay.sample_block`` or
    ``replay.sample_sequence_block``) with each device drawing from its own world columns.

    Gives the same batch as the block sampler on the whole buffer, its leading
    axis split over the devices, without moving replay rows between devices.
    """

    def sample(state: replay_lib.ReplayState, key: jax.Array, batch_size: int, *args):
        n = mesh.shape[WORLDS]
        total_worlds = state.action.shape[1]
        strata_per_device = replay_lib.num_strata(batch_size, total_worlds) // n

        def local(block, k):
            first = jax.lax.axis_index(WORLDS) * strata_per_device
            return sample_block(block, k, batch_size, *args, first, total_worlds)

        in_specs = (replay_specs(state), P())
        return jax.shard_map(local, mesh=mesh, in_specs=in_specs, out_specs=P(WORLDS))(state, key)

    return sample


def sample_sharded(
    mesh: Mesh, state: replay_lib.ReplayState, key: jax.Array, batch_size: int, n_step: int, gamma: float
) -> replay_lib.Batch:
    """``replay.sample`` with each device drawing from its own world columns (``shard_sampler``)."""
    return shard_sampler(mesh, replay_lib.sample_block)(state, key, batch_size, n_step, gamma)


def sampler(mesh: Mesh | None, sequences: bool = False):
    """``replay.sample`` (``sample(state, key, batch_size, n_step, gamma)``), or with ``sequences``
    ``replay.sample_sequences`` (``sample(state, key, batch_size, length)``), for this mesh."""
    if mesh is None or mesh.shape[WORLDS] == 1:
        return replay_lib.sample_sequences if sequences else replay_lib.sample
    return shard_sampler(mesh, replay_lib.sample_sequence_block if sequences else replay_lib.sample_block)
