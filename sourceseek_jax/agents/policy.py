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

A policy that keeps a belief over where the person is may also say what it
believes, for pictures only (``render`` draws it): ``believes(memory, state)
-> (particles, weights)``, the hypotheses (N, 2) of the source's horizontal
position in the world's frame and their weights (N,), held by ``memory``
after the policy acted on the world ``state``; or None.  It is given the
world's ``EnvState`` to put a belief kept in the policy's own frame (a
dead-reckoned one) into the world's; it never chooses an action.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Protocol

import jax
import jax.numpy as jnp

Memory = Any
#: ``believes(memory, state) -> (particles (N, 2), weights (N,))`` or None (the module docstring).
Believes = Callable[[Memory, Any], "tuple[jax.Array, jax.Array] | None"]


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
    believes: Believes | None = None  # what it believes, for pictures only (the module docstring)


def what_it_sees(policy: Policy, state) -> Any:
    """What ``policy`` is given of a world (or a batch): its ``EnvState`` if privileged, else the observation."""
    return state if policy.privileged else state.obs


def what_it_believes(policy: Policy, memory: Memory, state) -> tuple[jax.Array, jax.Array] | None:
    """``policy``'s belief after it acted on the world ``state`` with ``memory`` (its ``believes``), or None
    where it says none."""
    believes = getattr(policy, "believes", None)
    return None if believes is None else believes(memory, state)


def onboard_belief(memory: Memory, state) -> tuple[jax.Array, jax.Array] | None:
    """The drone's onboard filter in the world ``state`` (``EnvState.belief``, kept in the world's frame), the
    belief of a policy that reads its terms of the observation (the agent, ``belief``); None without one."""
    held = state.belief
    if held is None:
        return None
    return held.particles, jnp.exp(held.log_weights)


def memoryless(
    act: Callable[[Any, jax.Array], jax.Array], privileged: bool = False, believes: Believes | None = None
) -> FunctionPolicy:
    """A policy that remembers nothing: ``act(observation, key) -> action``."""
    return FunctionPolicy(
        init=lambda key: (),
        act=lambda memory, observation, key: (act(observation, key), memory),
        privileged=privileged,
        believes=believes,
    )
