"""What the DQN learner minimises: TD targets (seed eq. 1, n-step, Double DQN) and the loss."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax

from sourceseek_jax import guide
from sourceseek_jax import replay as replay_lib
from sourceseek_jax.config import TrainConfig


def td_targets(
    reward: jax.Array,
    discount: jax.Array,
    next_q_target: jax.Array,
    next_q_online: jax.Array,
    double_dqn: bool,
    next_bonus: jax.Array | None = None,
) -> jax.Array:
    """TD targets of a batch (seed eq. 1, with an n-step return).

    Args:
      reward: (B,) discounted n-step reward sums.
      discount: (B,) gamma^m, 0 where the return ended in a terminal state.
      next_q_target: (B, A) target-network Q-values of the bootstrap observation.
      next_q_online: (B, A) online-network Q-values of it (Double DQN picks with these).
      double_dqn: pick the action with the online network, value it with the target.
      next_bonus: (B, A) added to the Q-values that pick the bootstrap action, not to its value
        (``networks.preferences``' guide bonus); None adds nothing.

    Returns:
      (B,) targets.
    """
    picking = next_q_online if double_dqn else next_q_target
    if next_bonus is not None:
        picking = picking + next_bonus
    best = jnp.argmax(picking, axis=-1)
    bootstrap = jnp.take_along_axis(next_q_target, best[:, None], axis=-1)[:, 0]
    return reward + discount * bootstrap


def make_loss(cfg: TrainConfig, network, guide_actions: Callable | None = None) -> Callable:
    """``loss(params, target_params, batch) -> (loss, mean Q of the actions taken)``.

    The weighted mean over the batch of the Huber (or squared) TD error;
    samples of weight 0 (``replay.Batch.weight``) do not count.  With
    ``cfg.guide_bonus``, the bootstrap action is picked as acting picks one
    (``networks.preferences``), with the bonus on the guide's action of each
    bootstrap observation (``guide_actions(obs)``).
    """
    if cfg.guide_bonus and guide_actions is None:
        raise ValueError("make_loss: guide_bonus needs guide_actions")

    def loss(params, target_params, batch: replay_lib.Batch):
        q = network.apply(params, batch.obs)
        q_taken = jnp.take_along_axis(q, batch.action[:, None], axis=-1)[:, 0]
        next_target = network.apply(target_params, batch.next_obs)
        next_online = network.apply(params, batch.next_obs) if cfg.double_dqn else next_target
        # The guide's bonus on each bootstrap observation, to pick its action as acting does.
        next_bonus = None
        if cfg.guide_bonus:
            next_bonus = guide.bonus(guide_actions(batch.next_obs), cfg.guide_bonus)
        target = jax.lax.stop_gradient(
            td_targets(batch.reward, batch.discount, next_target, next_online, cfg.double_dqn, next_bonus)
        )
        err = q_taken - target
        if cfg.loss == "huber":
            per_sample = optax.huber_loss(err, delta=cfg.huber_delta)
        else:
            per_sample = 0.5 * err**2
        mean = jnp.sum(batch.weight * per_sample) / jnp.maximum(jnp.sum(batch.weight), 1.0)
        return mean, jnp.mean(q_taken)

    return loss
