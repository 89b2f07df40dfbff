"""A ring-buffer replay that stores each observation once, inside the jitted loop.

Rows are time, columns are worlds: row ``t`` holds, for every world, the
observation an action was taken in, the action, the learning reward and two
flags of that transition.  The next observation of a transition is the next
row of the same world, so nothing is stored twice.

Episode seams are exact:

* ``terminated``: no bootstrap, the next row (a new episode) is never read;
* ``last`` without ``terminated`` (truncation): the successor observation was
  the final one before the auto-reset, which is not stored, so this one
  transition is never sampled, and an n-step return that reaches it stops
  before it and bootstraps from the row at the seam (a shorter, exact return);
* the newest ``n_step`` rows are not sampled until their successors exist.

Sampling is uniform over the valid slots, by rejection: a few vectorised
rounds redraw invalid picks, and any pick still invalid after them (odds about
(invalid fraction)^rounds) carries weight 0.
"""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
from flax import struct

_REJECTION_ROUNDS = 4


@struct.dataclass
class ReplayState:
    obs: jax.Array  # (T, W, D) float32
    action: jax.Array  # (T, W) uint8
    reward: jax.Array  # (T, W) float32, the learning reward
    terminated: jax.Array  # (T, W) bool
    last: jax.Array  # (T, W) bool: the episode ended with this transition
    insert: jax.Array  # () int32, next row to write
    size: jax.Array  # () int32, rows written, at most T


@struct.dataclass
class Batch:
    obs: jax.Array  # (B, D)
    action: jax.Array  # (B,) int32
    reward: jax.Array  # (B,) discounted n-step sum of learning rewards
    discount: jax.Array  # (B,) gamma^m, 0 where the return ended in a terminal state
    next_obs: jax.Array  # (B, D) observation m steps later
    weight: jax.Array  # (B,) 1 for a valid sample, 0 for one rejection failed to replace


def init(rows: int, num_worlds: int, obs_size: int) -> ReplayState:
    """An empty buffer of ``rows * num_worlds`` transitions."""
    return ReplayState(
        obs=jnp.zeros((rows, num_worlds, obs_size), jnp.float32),
        action=jnp.zeros((rows, num_worlds), jnp.uint8),
        reward=jnp.zeros((rows, num_worlds), jnp.float32),
        terminated=jnp.zeros((rows, num_worlds), bool),
        last=jnp.zeros((rows, num_worlds), bool),
        insert=jnp.zeros((), jnp.int32),
        size=jnp.zeros((), jnp.int32),
    )


def transition_bytes(obs_size: int) -> int:
    """Bytes of one transition stored with its observation once: observation, action, reward, two flags."""
    return obs_size * 4 + 1 + 4 + 1 + 1


def bytes_per_transition(state: ReplayState) -> float:
    """Bytes of the buffer arrays divided by the transitions it holds."""
    rows, worlds = state.action.shape
    total = sum(x.nbytes for x in (state.obs, state.action, state.reward, state.terminated, state.last))
    return total / (rows * worlds)


def add(
    state: ReplayState,
    obs: jax.Array,
    action: jax.Array,
    reward: jax.Array,
    terminated: jax.Array,
    last: jax.Array,
) -> ReplayState:
    """Writes one row: every world's transition of one env step."""
    rows, worlds, obs_size = state.obs.shape
    chex.assert_shape(obs, (worlds, obs_size))
    chex.assert_shape([action, reward, terminated, last], (worlds,))
    i = state.insert
    return state.replace(
        obs=jax.lax.dynamic_update_index_in_dim(state.obs, obs.astype(jnp.float32), i, 0),
        action=jax.lax.dynamic_update_index_in_dim(state.action, action.astype(jnp.uint8), i, 0),
        reward=jax.lax.dynamic_update_index_in_dim(state.reward, reward.astype(jnp.float32), i, 0),
        terminated=jax.lax.dynamic_update_index_in_dim(state.terminated, terminated, i, 0),
        last=jax.lax.dynamic_update_index_in_dim(state.last, last, i, 0),
        insert=(i + 1) % rows,
        size=jnp.minimum(state.size + 1, rows),
    )


def num_strata(batch_size: int, num_worlds: int) -> int:
    """World groups a batch is stratified over: gcd(batch_size, num_worlds)."""
    return math.gcd(batch_size, num_worlds)


def _draw(state: ReplayState, key: jax.Array, count: int, n_step: int, first_world: int, group: int):
    """``count`` (row, world) picks among the ``group`` local worlds from ``first_world`` on."""
    rows = state.action.shape[0]
    k_age, k_world = jax.random.split(key)
    sampleable_rows = jnp.maximum(state.size - n_step, 1)
    age = jax.random.randint(k_age, (count,), 0, sampleable_rows)  # 0 = oldest row
    row = (state.insert - state.size + age) % rows
    world = first_world + jax.random.randint(k_world, (count,), 0, group)
    valid = (state.size > n_step) & ~(state.last[row, world] & ~state.terminated[row, world])
    return row, world, valid


def sample_block(
    state: ReplayState,
    key: jax.Array,
    batch_size: int,
    n_step: int,
    gamma: float,
    first_stratum: jax.Array | int = 0,
    total_worlds: int | None = None,
) -> Batch:
    """The part of a stratified batch drawn from the worlds ``state`` holds.

    The ``total_worlds`` worlds are split into ``num_strata(batch_size,
    total_worlds)`` equal groups; group ``s`` gives its share of the batch,
    drawn with ``fold_in(key, s)``.
    ``state`` may be one device's block of consecutive groups, starting at
    group ``first_stratum``: the blocks of all devices, concatenated, are then
    exactly the batch that ``sample`` draws from the whole buffer.

    Args:
      state: the buffer, or a block of its worlds.
      key: PRNG key of the whole batch.
      batch_size: transitions in the whole batch.
      n_step: return length n >= 1.
      gamma: discount.
      first_stratum: global index of the first group in ``state``.
      total_worlds: worlds of the whole buffer; default: all of them are here.

    Returns:
      A ``Batch`` of ``batch_size * worlds here / total_worlds`` transitions.
    """
    rows, worlds = state.action.shape
    total_worlds = worlds if total_worlds is None else total_worlds
    total_strata = num_strata(batch_size, total_worlds)
    per_stratum = batch_size // total_strata
    group = total_worlds // total_strata  # worlds per group
    local_strata = worlds // group

    def draws(local: jax.Array):
        keys = jax.random.split(jax.random.fold_in(key, first_stratum + local), _REJECTION_ROUNDS)
        first_world = local * group
        row, world, valid = _draw(state, keys[0], per_stratum, n_step, first_world, group)
        for k in keys[1:]:
            r2, w2, v2 = _draw(state, k, per_stratum, n_step, first_world, group)
            row, world, valid = (jnp.where(valid, row, r2), jnp.where(valid, world, w2), valid | v2)
        return row, world, valid

    row, world, valid = (x.reshape(-1) for x in jax.vmap(draws)(jnp.arange(local_strata)))
    count = row.shape[0]

    reward = jnp.zeros(count)
    discount = jnp.ones(count)
    alive = jnp.ones(count, bool)  # the return has not ended yet
    boot = jnp.zeros(count, jnp.int32)  # offset m of the bootstrap row
    ended_terminal = jnp.zeros(count, bool)
    for k in range(n_step):
        r_k = (row + k) % rows
        term, last = state.terminated[r_k, world], state.last[r_k, world]
        truncation_seam = last & ~term
        # A truncated transition's successor is not stored: stop before it (k >= 1).
        take = alive & ~(truncation_seam & (k > 0))
        reward = reward + jnp.where(take, discount * state.reward[r_k, world], 0.0)
        discount = jnp.where(take, discount * gamma, discount)
        boot = jnp.where(take, k + 1, boot)
        ended_terminal = ended_terminal | (take & term)
        alive = take & ~last
    next_row = (row + boot) % rows
    return Batch(
        obs=state.obs[row, world],
        action=state.action[row, world].astype(jnp.int32),
        reward=reward,
        discount=jnp.where(ended_terminal, 0.0, discount),
        next_obs=state.obs[next_row, world],
        weight=valid.astype(jnp.float32),
    )


def sample(state: ReplayState, key: jax.Array, batch_size: int, n_step: int, gamma: float) -> Batch:
    """n-step transitions, uniform over the valid slots of each world group.

    The batch is stratified: the worlds form ``num_strata(batch_size,
    num_worlds)`` equal groups and each gives the same number of transitions,
    drawn uniformly (by rejection) from its valid slots.  Every group holds
    the same rows, so this is uniform sampling with the world spread evened
    out, and a device holding some groups draws its share without touching
    the others (``sharding.sample_sharded``).

    Args:
      state: the buffer.
      key: PRNG key.
      batch_size: transitions to draw.
      n_step: return length n >= 1.
      gamma: discount.

    Returns:
      A ``Batch``.
    """
    return sample_block(state, key, batch_size, n_step, gamma)
