"""Several processes, one run: ``jax.distributed`` over a coordinator.

Each process owns its local devices (on CPU, the host devices ``hostdevices``
makes); the mesh spans every device of every process, and the training loop
is the same global program on each.  Process 0 is the primary: it alone
writes the run directory's logs and plots; every process takes part in
checkpoint saves (orbax writes from the primary), so the run directory must
be on a filesystem all processes share.

A process is told its place by ``--coordinator HOST:PORT --num-processes P
--process-id I`` or by the environment variables ``JAX_COORDINATOR_ADDRESS``,
``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID`` (flags win).  Nothing here
imports JAX until ``initialize``.
"""

from __future__ import annotations

import dataclasses
import os

ENV_COORDINATOR = "JAX_COORDINATOR_ADDRESS"
ENV_NUM_PROCESSES = "JAX_NUM_PROCESSES"
ENV_PROCESS_ID = "JAX_PROCESS_ID"


class DistributedError(ValueError):
    """A process group that cannot be set up as given (one line, naming the flag)."""


@dataclasses.dataclass(frozen=True)
class ProcessGroup:
    """Where this process stands in the run: ``num_processes == 1`` is a plain run."""

    coordinator: str | None = None
    num_processes: int = 1
    process_id: int = 0

    @property
    def multi(self) -> bool:
        return self.num_processes > 1


def _int(text: str | None, flag: str, env: str) -> int | None:
    if text is None or text == "":
        return None
    try:
        return int(text)
    except ValueError:
        raise DistributedError(f"{flag} (or {env}): expected an integer, got {text!r}") from None


def process_group(
    coordinator: str | None, num_processes: int | str | None, process_id: int | str | None, environ=None
) -> ProcessGroup:
    """The process group from flags, falling back to the environment; checked.

    Raises:
      DistributedError: naming the flag and what is allowed.
    """
    environ = os.environ if environ is None else environ
    coordinator = coordinator or environ.get(ENV_COORDINATOR) or None
    n = num_processes if num_processes is not None else environ.get(ENV_NUM_PROCESSES)
    i = process_id if process_id is not None else environ.get(ENV_PROCESS_ID)
    n = _int(str(n) if n is not None else None, "--num-processes", ENV_NUM_PROCESSES)
    i = _int(str(i) if i is not None else None, "--process-id", ENV_PROCESS_ID)
    if n is None:
        if coordinator is not None or i is not None:
            raise DistributedError(
                f"--num-processes (or {ENV_NUM_PROCESSES}): required with --coordinator or --process-id"
            )
        return ProcessGroup()
    if n < 1:
        raise DistributedError(f"--num-processes (or {ENV_NUM_PROCESSES}): must be at least 1, got {n}")
    if n == 1:
        if i not in (None, 0):
            raise DistributedError(f"--process-id (or {ENV_PROCESS_ID}): must be 0 with one process, got {i}")
        return ProcessGroup()
    if i is None or not 0 <= i < n:
        raise DistributedError(f"--process-id (or {ENV_PROCESS_ID}): must be 0 to {n - 1} with {n} processes, got {i}")
    if coordinator is None:
        raise DistributedError(f"--coordinator (or {ENV_COORDINATOR}): required with {n} processes, as HOST:PORT")
    host, sep, port = coordinator.rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise DistributedError(
            f"--coordinator (or {ENV_COORDINATOR}): expected HOST:PORT with PORT 1 to 65535, got {coordinator!r}"
        )
    return ProcessGroup(coordinator=coordinator, num_processes=n, process_id=i)


def initialize(group: ProcessGroup, timeout_s: int = 300) -> None:
    """Joins the group (a plain run does nothing); before any JAX computation.

    Blocks until all ``num_processes`` processes have reached the coordinator,
    or ``timeout_s`` seconds pass.
    """
    if not group.multi:
        return
    import jax

    jax.distributed.initialize(
        coordinator_address=group.coordinator,
        num_processes=group.num_processes,
        process_id=group.process_id,
        initialization_timeout=timeout_s,
    )


# After ``initialize``: helpers that are plain on one process. -----------------------
def process_count() -> int:
    import jax

    return jax.process_count()


def is_primary() -> bool:
    import jax

    return jax.process_index() == 0


def agree(ok: bool) -> list[int]:
    """Every process's ``ok``, gathered on all of them: the ids of those that were not."""
    import jax
    import numpy as np

    if jax.process_count() == 1:
        return [] if ok else [0]
    from jax.experimental import multihost_utils

    flags = np.asarray(multihost_utils.process_allgather(np.asarray(ok, np.int32)))
    return [int(p) for p in np.flatnonzero(flags == 0)]


def any_process(flag: bool) -> bool:
    """True on every process when ``flag`` is true on any (Ctrl-C on one stops all)."""
    return bool(agree(not flag))


def broadcast_int(value: int) -> int:
    """Process 0's ``value``, on every process."""
    import jax
    import numpy as np

    if jax.process_count() == 1:
        return int(value)
    from jax.experimental import multihost_utils

    return int(multihost_utils.broadcast_one_to_all(np.asarray(value, np.int32)))


def to_host(x):
    """The whole of array ``x`` as numpy, also where other processes hold parts of it."""
    import jax
    import numpy as np

    if isinstance(x, jax.Array) and not x.is_fully_addressable and not x.is_fully_replicated:
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(jax.device_get(x))
