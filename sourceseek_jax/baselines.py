"""Classical searchers to compare the agent with, as pure per-world policies.

Every policy has the signature ``policy(state, key) -> action`` on one
(unbatched) ``EnvState``.  Only the oracle reads privileged state (the source
position); the others see exactly the agent's observation.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from sourceseek_jax.config import NUM_ACTIONS, EnvConfig
from sourceseek_jax.env import ACTION_DIRECTIONS, EnvState, observation_layout

Policy = Callable[[EnvState, jax.Array], jax.Array]

#: The four horizontal actions: +x, +y, -x, -y.
HORIZONTAL = jnp.array([0, 1, 3, 4], jnp.int32)
_CLEARANCE_M = 1.5


def _last_action(obs: jax.Array, config: EnvConfig) -> jax.Array:
    """The previous action, or -1 at the start of an episode."""
    one_hot = obs[observation_layout(config)["action_history"]][:NUM_ACTIONS]
    return jnp.where(one_hot.sum() > 0, jnp.argmax(one_hot), -1)


def _horizontal_clearance(obs: jax.Array, config: EnvConfig) -> jax.Array:
    """(4,) free distance (m) ahead along +x, +y, -x, -y for a drone-wide corridor.

    Every depth-ring hit at the middle elevation whose lateral offset from the
    heading is within the corridor's half width (drone radius + 0.45 m) blocks
    it at its forward distance.
    """
    depth = obs[observation_layout(config)["depth"]].reshape(config.depth_azimuths, config.depth_elevations)
    ring = depth[:, config.depth_elevations // 2] * config.depth_max_range_m  # (A,)
    azimuth = 2 * jnp.pi * jnp.arange(config.depth_azimuths) / config.depth_azimuths
    heading = jnp.array([0.0, 0.5, 1.0, 1.5]) * jnp.pi
    rel = azimuth[None, :] - heading[:, None]  # (4, A)
    forward = ring[None, :] * jnp.cos(rel)
    lateral = jnp.abs(ring[None, :] * jnp.sin(rel))
    hit = ring[None, :] < config.depth_max_range_m
    blocks = hit & (forward > 0) & (lateral < config.drone_radius_m + 0.45)
    return jnp.min(jnp.where(blocks, forward, config.depth_max_range_m), axis=-1)


def random_policy(config: EnvConfig) -> Policy:
    def policy(state, key):
        return jax.random.randint(key, (), 0, NUM_ACTIONS)

    return policy


def chemotaxis_policy(config: EnvConfig, avoid: bool = False) -> Policy:
    """Keeps its horizontal heading while the signal rises, turns when it falls.

    With ``avoid``, a heading whose depth ray sees a trunk closer than 1.5 m is
    replaced by the clearest other one.
    """
    lay = observation_layout(config)

    def policy(state, key):
        obs = state.obs
        rising = obs[lay["signal"]][0] > obs[lay["signal_history"]][0]
        last = _last_action(obs, config)
        k_turn, k_pick = jax.random.split(key)
        keep = rising & (last >= 0) & jnp.isin(last, HORIZONTAL)
        # Turn: any horizontal heading but the one that just lowered the signal.
        weights = jnp.where(HORIZONTAL == last, 0.0, 1.0)
        turned = HORIZONTAL[jax.random.categorical(k_turn, jnp.log(weights))]
        action = jnp.where(keep, last, turned)
        if avoid:
            clearance = _horizontal_clearance(obs, config)
            slot = jnp.argmax(HORIZONTAL == action)
            blocked = clearance[slot] < _CLEARANCE_M
            noise = 1e-3 * jax.random.uniform(k_pick, (4,))
            clearest = HORIZONTAL[jnp.argmax(jnp.where(HORIZONTAL == action, -1.0, clearance) + noise)]
            action = jnp.where(blocked, clearest, action)
        return action.astype(jnp.int32)

    return policy


def oracle_policy(config: EnvConfig) -> Policy:
    """Knows the source: flies the horizontal axis that closes most of the gap, with avoidance."""
    dirs = jnp.asarray(ACTION_DIRECTIONS)[HORIZONTAL]  # (4, 3)

    def policy(state, key):
        to_source = state.source_pos - state.data.qpos[:3]
        progress = dirs[:, :2] @ to_source[:2]
        clearance = _horizontal_clearance(state.obs, config)
        free = clearance >= _CLEARANCE_M
        best = jnp.argmax(jnp.where(free, progress, progress - 1e6))
        return HORIZONTAL[best]

    return policy


def baseline_policies(config: EnvConfig) -> dict[str, Policy]:
    return {
        "random": random_policy(config),
        "chemotaxis": chemotaxis_policy(config),
        "chemotaxis_avoid": chemotaxis_policy(config, avoid=True),
        "oracle": oracle_policy(config),
    }
