"""The policy API every searcher and agent follows, with memory.

A policy is two pure, jittable functions on one (unbatched) world, vmapped
over worlds by whoever flies it:

* ``init(key) -> memory``: what it remembers at the start of an episode;
* ``act(memory, observation, key) -> (action, memory)``: the action, an int32
  in ``[0, NUM_ACTIONS)``, and the memory after it.

``memory`` is any pytree (``()`` for a policy without one); a recurrent agent
keeps its hidden state there, a particle filter its particles.  A policy sees
the observation vector the agent sees (``sourceseek_jax.observation``).  Only
a ``privileged`` policy (the oracle) is given the world's whole ``EnvState``
instead, source position included.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Protocol

import jax

Memory = Any


class Policy(Protocol):
    privileged: bool

    def init(self, key: jax.Array) -> Memory: ...

    def act(self, memory: Memory, observation: Any, key: jax.Array) -> tuple[jax.Array, Memory]: ...


@dataclasses.dataclass(frozen=True)
class FunctionPolicy:
    """A ``Policy`` made of two functions."""

    init: Callable[[jax.Array], Memory]
    act: Callable[[Memory, Any, jax.Array], tuple[jax.Array, Memory]]
    privileged: bool = False


def what_it_sees(policy: Policy, state) -> Any:
    """What ``policy`` is given of a world (or a batch): its ``EnvState`` if privileged, else the observation."""
    return state if policy.privileged else state.obs


def memoryless(act: Callable[[Any, jax.Array], jax.Array], privileged: bool = False) -> FunctionPolicy:
    """A policy that remembers nothing: ``act(observation, key) -> action``."""
    return FunctionPolicy(
        init=lambda key: (),
        act=lambda memory, observation, key: (act(observation, key), memory),
        privileged=privileged,
    )
