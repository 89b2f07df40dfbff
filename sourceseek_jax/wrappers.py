"""Batching and auto-reset around the pure single-world env.

The world axis is the leading axis of every leaf.  Given a device mesh, the
step runs under ``shard_map``: each device steps and resets its own block of
worlds with no traffic between devices, and the result is the same as on one
device.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from sourceseek_jax.env import EnvState, SourceSeekEnv

#: Name of the mesh axis the worlds are split over.
WORLDS = "worlds"


class AutoResetVecEnv:
    """``num_envs`` worlds stepped together; a finished world starts a new one.

    A world whose step terminated or truncated is replaced, in the same step, by
    ``env.reset`` with the world's fresh key (a new forest, start and source).
    The returned state then holds the new episode in every field but
    ``reward``, ``terminated``, ``truncated``, ``metrics`` and ``final_obs``,
    which still describe the step that ended (``metrics`` carries the ended
    episode's return, length and path).

    Few worlds finish in any one step, so resets are computed ``reset_budget``
    worlds at a time and scattered into place, as many rounds as the finished
    worlds need (none in a step where no world finished).

    Args:
      env: the single-world env.
      reset_budget: resets computed per round on each device; default 1/16
        of the worlds a device holds.
      mesh: devices whose ``WORLDS`` axis splits the worlds; None steps them
        wherever they are.
    """

    def __init__(self, env: SourceSeekEnv, reset_budget: int | None = None, mesh: Mesh | None = None):
        self.env = env
        self.num_envs = env.config.num_envs
        self.mesh = mesh if mesh is not None and mesh.shape[WORLDS] > 1 else None
        local = self.num_envs // (self.mesh.shape[WORLDS] if self.mesh else 1)
        self.reset_budget = reset_budget or max(1, -(-local // 16))

    def reset(self, keys: jax.Array) -> EnvState:
        """Resets every world; ``keys`` has shape (num_worlds, ...)."""
        return jax.vmap(self.env.reset)(keys)

    def step(self, states: EnvState, actions: jax.Array) -> EnvState:
        """Steps every world and resets the finished ones."""
        if self.mesh is None:
            return self._step_block(states, actions)
        worlds = P(WORLDS)
        return jax.shard_map(
            self._step_block, mesh=self.mesh, in_specs=(worlds, worlds), out_specs=worlds, check_vma=False
        )(states, actions)

    def _step_block(self, states: EnvState, actions: jax.Array) -> EnvState:
        stepped = jax.vmap(self.env.step)(states, actions)
        done = stepped.terminated | stepped.truncated
        n = done.shape[0]
        budget = min(self.reset_budget, n)

        def reset_next(carry):
            # Up to ``budget`` of the worlds still to reset; unused slots point past the end and are dropped.
            states, pending = carry
            idx = jnp.nonzero(pending, size=budget, fill_value=n)[0]
            fresh = jax.vmap(self.env.reset)(stepped.key[jnp.minimum(idx, n - 1)])
            states = jax.tree.map(lambda old, new: old.at[idx].set(new, mode="drop"), states, fresh)
            return states, pending.at[idx].set(False, mode="drop")

        # One reset program of ``budget`` worlds, run as often as the finished worlds need (most
        # steps once): a second program for the rare step where more finish cost a compile of its own.
        merged, _ = jax.lax.while_loop(lambda carry: jnp.any(carry[1]), reset_next, (stepped, done))
        return merged.replace(
            reward=stepped.reward,
            terminated=stepped.terminated,
            truncated=stepped.truncated,
            metrics=stepped.metrics,
            final_obs=stepped.final_obs,
        )
