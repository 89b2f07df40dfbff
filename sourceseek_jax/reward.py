"""The seed's reward as named terms (seed eq. 3, 5)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sourceseek_jax.config import EnvConfig


def reward_terms(
    distance_m: jax.Array, reached_goal: jax.Array, collided: jax.Array, config: EnvConfig
) -> dict[str, jax.Array]:
    """Reward terms of one step; ``total`` is their sum.

    A collision wins over reaching the goal in the same step: the step pays the
    collision reward and no goal reward, and counts as a failure.

    Args:
      distance_m: distance drone to source after the step.
      reached_goal: distance below ``goal_radius_m``.
      collided: the drone touched a trunk or the ground, or left the arena.
      config: reward factors.

    Returns:
      ``distance`` (-a1 * d), ``goal``, ``collision`` and ``total``.
    """
    distance = -config.reward_distance_factor * distance_m
    goal = jnp.where(reached_goal & ~collided, config.goal_reward, 0.0)
    collision = jnp.where(collided, config.collision_reward, 0.0)
    return {
        "distance": jnp.asarray(distance, jnp.float32),
        "goal": jnp.asarray(goal, jnp.float32),
        "collision": jnp.asarray(collision, jnp.float32),
        "total": jnp.asarray(distance + goal + collision, jnp.float32),
    }
