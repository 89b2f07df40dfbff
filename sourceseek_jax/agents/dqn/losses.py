"""What the DQN learner minimises: TD targets (seed eq. 1, n-step, Double DQN) and the loss."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax

from sourceseek_jax import guide
from sourceseek_jax import replay as replay_lib
from sourceseek_jax.agents.dqn import demonstrations
from sourceseek_jax.config import TrainConfig


def _taken(q: jax.Array, index: jax.Array) -> jax.Array:
    """``q`` (..., A) at ``index`` (...) along its last axis."""
    return jnp.take_along_axis(q, index[..., None], axis=-1)[..., 0]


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
    return reward + discount * bootstrap_values(next_q_target, next_q_online, double_dqn, next_bonus)


def bootstrap_values(
    q_target: jax.Array, q_online: jax.Array, double_dqn: bool, bonus: jax.Array | None = None
) -> jax.Array:
    """(...) the target network's values ``q_target`` (..., A) at the action picked by the online network's
    ``q_online`` (Double DQN) or by the target's own, with ``bonus`` (..., A) on the picking values only."""
    picking = q_online if double_dqn else q_target
    if bonus is not None:
        picking = picking + bonus
    return _taken(q_target, jnp.argmax(picking, axis=-1))


def lambda_returns(
    reward: jax.Array, terminated: jax.Array, last: jax.Array, values: jax.Array, gamma: float, lam: float
) -> jax.Array:
    """Peng's Q(lambda) targets of a run of consecutive steps of one world each (PQN's lambda-returns,
    computed back from the run's end).

    Args:
      reward, terminated, last: (L, ...) the learned steps' learning rewards and flags (``last``: an episode
        ended with this step, and the next row begins another).
      values: (L + 1, ...) the bootstrap value of each row's observation (the L learned rows and the row
        after them).
      gamma, lam: discount and lambda.

    Returns:
      (L, ...) targets: ``G_t = r_t`` where step ``t`` ended its episode in a terminal state, else ``r_t +
      gamma ((1 - lam) values[t + 1] + lam G_{t + 1})``, where ``G_L`` and the return of a truncated step
      (whose successor is not stored) are their row's value.  A truncated step's own target means nothing:
      the loss gives it weight 0.  lam 0 is the one-step target and lam 1 the discounted return to the run's
      end, bootstrapped there.
    """
    values = jnp.asarray(values)
    truncated = jnp.logical_and(last, jnp.logical_not(terminated))

    def back(following, step):  # following: the return the next row passes back
        r, term, trunc, value_here, value_next = step
        g = jnp.where(term, r, r + gamma * ((1 - lam) * value_next + lam * following))
        return jnp.where(trunc, value_here, g), g

    steps = (jnp.asarray(reward), jnp.asarray(terminated), truncated, values[:-1], values[1:])
    _, targets = jax.lax.scan(back, values[-1], steps, reverse=True)
    return targets


def advantage_learning(target: jax.Array, q_target_here: jax.Array, action: jax.Array, alpha: float) -> jax.Array:
    """The advantage-learning target (Bellemare et al. 2016, "Increasing the action gap"): ``target`` (...)
    less ``alpha`` times how far the target network's value of the taken ``action`` (...) lies below its best
    at the same observation (``q_target_here`` (..., A)).  The best action's target is unchanged and every
    other's is lowered, so the learned gaps between actions widen by about 1 / (1 - alpha); the greedy
    action of the optimal values is unchanged.
    """
    gap = jnp.max(q_target_here, axis=-1) - _taken(q_target_here, action)
    return target - alpha * gap


def _weighted_mean(per_sample: jax.Array, weight: jax.Array) -> jax.Array:
    """The ``weight``-ed mean of ``per_sample``; weight 0 does not count (and an all-0 batch gives 0)."""
    return jnp.sum(weight * per_sample) / jnp.maximum(jnp.sum(weight), 1.0)


def _weighted_loss(cfg: TrainConfig, err: jax.Array, weight: jax.Array) -> jax.Array:
    """The ``weight``-ed mean of the Huber (or squared) TD errors ``err``; weight 0 does not count."""
    if cfg.loss == "huber":
        per_sample = optax.huber_loss(err, delta=cfg.huber_delta)
    else:
        per_sample = 0.5 * err**2
    return _weighted_mean(per_sample, weight)


def _demo_term(
    cfg: TrainConfig, q: jax.Array, heading: jax.Array | None, weight: jax.Array, critic_q: jax.Array | None = None
) -> jax.Array:
    """``cfg.demo_weight`` times the ``weight``-ed mean of the large-margin loss
    (``demonstrations.margin_loss``) on ``heading``, the guide's action of each learned observation, or with
    the critics' values ``critic_q`` (..., critics, A) on the Q-filter's labels (``_filtered_labels`` of
    ``_critics_values``); 0 when off (``heading`` is then None)."""
    if not cfg.demo_weight:
        return jnp.zeros((), q.dtype)
    labels = heading
    if critic_q is not None:
        labels = _filtered_labels(cfg, _critics_values(cfg, critic_q, heading), labels)
    per_sample = demonstrations.margin_loss(q, labels, cfg.demo_margin)
    return cfg.demo_weight * _weighted_mean(per_sample, weight)


def _critics_values(cfg: TrainConfig, critic_q: jax.Array, guide_heading: jax.Array) -> jax.Array:
    """(..., A): the values the Q-filter reads from the critics' ``critic_q`` (..., critics, A): their mean,
    or with ``cfg.critic_consensus`` each action's least lead over the critics on the guide's heading (the
    guide's own lead 0), so that a heading leads only where every critic says it does."""
    if not cfg.critic_consensus:
        return jnp.mean(critic_q, axis=-2)
    leads = critic_q - jnp.take_along_axis(critic_q, guide_heading[..., None, None], axis=-1)
    return jnp.min(leads, axis=-2)


def _filtered_labels(cfg: TrainConfig, critic_q: jax.Array, guide_heading: jax.Array) -> jax.Array:
    """The margin loss's labels under the Q-filter (``cfg.demo_filter``): the critic's argmax with
    ``demo_filter`` on the guide's heading, so the guide's heading unless the values ``critic_q`` (..., A), one
    critic's or the ensemble's (``_critics_values``), put another heading above it by more than that."""
    return jnp.argmax(jax.lax.stop_gradient(critic_q) + guide.bonus(guide_heading, cfg.demo_filter), axis=-1)


def _critic_td_loss(cfg: TrainConfig, critic, next_critic_target, next_critic_online, batch, guide_actions):
    """The critics' TD loss, the sum of each one's (values (B, critics, A)): ``make_loss``'s TD target on
    that critic's own values, its bootstrap action picked with ``cfg.demo_filter`` on the guide's heading,
    as the labels they set pick (the policy the agent's network learns to fly)."""
    next_bonus = guide.bonus(guide_actions(batch.next_obs), cfg.demo_filter)

    def one(values, next_target, next_online):  # one critic's (B, A)
        target = td_targets(batch.reward, batch.discount, next_target, next_online, cfg.double_dqn, next_bonus)
        return _weighted_loss(cfg, _taken(values, batch.action) - jax.lax.stop_gradient(target), batch.weight)

    return jnp.sum(jax.vmap(one, in_axes=-2)(critic, next_critic_target, next_critic_online))


def _check_guide(cfg: TrainConfig, guide_actions, name: str) -> None:
    if (cfg.guide_bonus or cfg.demo_weight) and guide_actions is None:
        raise ValueError(f"{name}: guide_bonus and demo_weight need guide_actions")


def make_loss(cfg: TrainConfig, network, guide_actions: Callable | None = None) -> Callable:
    """``loss(params, target_params, batch) -> (loss, mean Q of the actions taken)``.

    The weighted mean over the batch of the Huber (or squared) TD error;
    samples of weight 0 (``replay.Batch.weight``) do not count.  With
    ``cfg.guide_bonus``, the bootstrap action is picked as acting picks one
    (``networks.preferences``), with the bonus on the guide's action of each
    bootstrap observation (``guide_actions(obs)``).  With ``cfg.action_gap`` the target is advantage
    learning's (``advantage_learning``).  With ``cfg.demo_weight``, the large-margin loss on
    the guide's action of each observation is added (``demonstrations``).  With ``cfg.demo_filter`` the
    network has a critic beside it (``networks.QNetwork.critics``) whose TD loss is added too, and the margin
    loss's label is the critic's choice (``_filtered_labels``) in place of the guide's heading; with
    ``cfg.critics`` > 1 each critic adds its own TD loss and the label reads their mean values (or, with
    ``cfg.critic_consensus``, leaves the guide only where every critic agrees: ``_critics_values``).
    """
    _check_guide(cfg, guide_actions, "make_loss")
    if cfg.demo_filter and not cfg.demo_weight:
        raise ValueError("make_loss: demo_filter needs demo_weight > 0")

    def values(params, obs):  # (the Q-values, the critics' (..., critics, A) or None)
        return network.apply(params, obs, True) if cfg.demo_filter else (network.apply(params, obs), None)

    def loss(params, target_params, batch: replay_lib.Batch):
        q, critic = values(params, batch.obs)
        q_taken = _taken(q, batch.action)
        next_target, next_critic_target = values(target_params, batch.next_obs)
        next_online, next_critic_online = (
            values(params, batch.next_obs) if cfg.double_dqn else (next_target, next_critic_target)
        )
        # The guide's bonus on each bootstrap observation, to pick its action as acting does.
        next_bonus = None
        if cfg.guide_bonus:
            next_bonus = guide.bonus(guide_actions(batch.next_obs), cfg.guide_bonus)
        target = td_targets(batch.reward, batch.discount, next_target, next_online, cfg.double_dqn, next_bonus)
        if cfg.action_gap:
            target = advantage_learning(target, values(target_params, batch.obs)[0], batch.action, cfg.action_gap)
        target = jax.lax.stop_gradient(target)
        total = _weighted_loss(cfg, q_taken - target, batch.weight)
        if cfg.demo_filter:
            total = total + _critic_td_loss(cfg, critic, next_critic_target, next_critic_online, batch, guide_actions)
        heading = guide_actions(batch.obs) if cfg.demo_weight else None
        return total + _demo_term(cfg, q, heading, batch.weight, critic), jnp.mean(q_taken)

    return loss


def make_lambda_loss(cfg: TrainConfig, network, guide_actions: Callable | None = None) -> Callable:
    """``loss(params, target_params, runs) -> (loss, mean Q of the actions taken)`` with Peng's Q(lambda)
    targets (``cfg.td_lambda``; ``lambda_returns``) in place of the n-step ones, for the mlp network.

    Each run (``replay.Sequences`` of ``cfg.lambda_steps + 1`` rows of one world) is learned from at its
    first ``lambda_steps`` rows; the last is only bootstrapped from.  Each row's bootstrap value is the
    target network's at the action the online network picks (Double DQN; with ``cfg.guide_bonus`` on the
    guide's heading, as acting picks).  A truncated step (its successor is not stored) does not count, nor
    does a run rejection failed to replace.  ``cfg.action_gap``, ``cfg.demo_weight`` and ``cfg.demo_filter``
    act on the learned rows as in ``make_loss``; each critic's targets are lambda-returns of its own values,
    its bootstrap action picked with ``demo_filter`` on the guide's heading.
    """
    _check_guide(cfg, guide_actions, "make_lambda_loss")
    if cfg.demo_filter and not cfg.demo_weight:
        raise ValueError("make_lambda_loss: demo_filter needs demo_weight > 0")
    learn = cfg.lambda_steps

    def values(params, obs):  # obs (S, B, D) -> (the Q-values (S, B, A), the critics' (S, B, critics, A) or None)
        flat = obs.reshape(-1, obs.shape[-1])
        q, critic = network.apply(params, flat, True) if cfg.demo_filter else (network.apply(params, flat), None)
        shaped = lambda x: None if x is None else x.reshape(*obs.shape[:-1], *x.shape[1:])  # noqa: E731
        return shaped(q), shaped(critic)

    def loss(params, target_params, runs: replay_lib.Sequences):
        obs = jnp.swapaxes(runs.obs, 0, 1)  # time-major (L + 1, B, D)
        step = lambda x: jnp.swapaxes(x, 0, 1)[:learn]  # noqa: E731  (B, L + 1) -> the learned rows (L, B)
        reward, terminated, last, action = step(runs.reward), step(runs.terminated), step(runs.last), step(runs.action)
        q, critic = values(params, obs)
        q_target, critic_target = values(target_params, obs)
        heading = guide_actions(obs) if (cfg.guide_bonus or cfg.demo_weight) else None
        bonus = guide.bonus(heading, cfg.guide_bonus) if cfg.guide_bonus else None
        values_here = bootstrap_values(q_target, jax.lax.stop_gradient(q), cfg.double_dqn, bonus)
        target = lambda_returns(reward, terminated, last, values_here, cfg.gamma, cfg.td_lambda)
        if cfg.action_gap:
            target = advantage_learning(target, q_target[:learn], action, cfg.action_gap)
        target = jax.lax.stop_gradient(target)
        weight = jnp.where(last & ~terminated, 0.0, runs.weight[None, :])  # (L, B)
        q_taken = _taken(q[:learn], action)
        flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731  (L, B, ...) -> (L B, ...)
        total = _weighted_loss(cfg, flat(q_taken - target), flat(weight))
        learned_critic = None
        if cfg.demo_filter:
            critic_bonus = guide.bonus(heading, cfg.demo_filter)

            def critic_loss(own, own_target):  # one critic's values (L + 1, B, A)
                here = bootstrap_values(own_target, jax.lax.stop_gradient(own), cfg.double_dqn, critic_bonus)
                goal = lambda_returns(reward, terminated, last, here, cfg.gamma, cfg.td_lambda)
                err = _taken(own[:learn], action) - jax.lax.stop_gradient(goal)
                return _weighted_loss(cfg, flat(err), flat(weight))

            total = total + jnp.sum(jax.vmap(critic_loss, in_axes=-2)(critic, critic_target))
            learned_critic = flat(critic[:learn])
        learned_heading = flat(heading[:learn]) if cfg.demo_weight else None  # the guide's, computed once
        demo = _demo_term(cfg, flat(q[:learn]), learned_heading, flat(weight), learned_critic)
        return total + demo, jnp.mean(q_taken)

    return loss


def make_sequence_loss(cfg: TrainConfig, network, guide_actions: Callable | None = None) -> Callable:
    """``loss(params, target_params, sequences) -> (loss, mean Q of the actions taken)`` for a network with
    memory (``networks.RecurrentNetwork``), learned from replayed sequences as R2D2 does.

    Each sequence (``replay.Sequences``: ``burn_in + sequence_length + n_step`` rows) starts from the
    memory stored with its first row.  The first ``burn_in`` steps only bring that memory up to date
    (the online network's, without gradient; the target network runs through them too); the next
    ``sequence_length`` steps are learned from, each with the n-step TD target of ``make_loss``
    (``replay.n_step_returns`` over the rows after it, Double DQN, the guide bonus on the bootstrap
    action), whose bootstrap rows are the sequence's own.  The memory starts again from the initial
    one after every episode seam (``last``).  A truncated step, whose successor is not stored, does not
    count, nor does a sequence rejection failed to replace (weight 0).  ``cfg.action_gap`` and
    ``cfg.demo_weight`` (advantage learning, the large-margin loss) act on the learned steps as in
    ``make_loss``.
    """
    _check_guide(cfg, guide_actions, "make_sequence_loss")
    burn, learn, n = cfg.burn_in, cfg.sequence_length, cfg.n_step

    def loss(params, target_params, seqs: replay_lib.Sequences):
        obs = jnp.swapaxes(seqs.obs, 0, 1)  # time-major (S, B, D)
        last = jnp.swapaxes(seqs.last, 0, 1)
        first = jnp.concatenate([jnp.zeros_like(last[:1]), last[:-1]], axis=0)  # a new episode begins here
        memory = seqs.memory
        if burn:
            _, memory = network.apply(params, obs[:burn], memory, first[:burn])
            memory = jax.lax.stop_gradient(memory)
        q, _ = network.apply(params, obs[burn:], memory, first[burn:])  # (L + n, B, A)
        q_target, _ = network.apply(target_params, obs, seqs.memory, first)
        q_target = q_target[burn:]

        def rows(x):  # (B, S) -> the n lists of rows k after each learned step, (L, B) each
            x = jnp.swapaxes(x, 0, 1)[burn:]
            return [x[k : k + learn] for k in range(n)]

        reward, discount, boot = replay_lib.n_step_returns(
            rows(seqs.reward), rows(seqs.terminated), rows(seqs.last), cfg.gamma
        )
        at = jnp.arange(learn)[:, None] + boot  # (L, B): the bootstrap step of each learned step
        take_rows = jax.vmap(lambda x, i: x[i], in_axes=(1, 1), out_axes=1)  # (T, B, A), (L, B) -> (L, B, A)
        next_target = take_rows(q_target, at)
        next_online = take_rows(jax.lax.stop_gradient(q), at) if cfg.double_dqn else next_target
        next_bonus = None
        if cfg.guide_bonus:
            next_bonus = take_rows(guide.bonus(guide_actions(obs[burn:]), cfg.guide_bonus), at)
        flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731  (L, B, ...) -> (L B, ...)
        target = jax.lax.stop_gradient(
            td_targets(
                flat(reward),
                flat(discount),
                flat(next_target),
                flat(next_online),
                cfg.double_dqn,
                None if next_bonus is None else flat(next_bonus),
            )
        )
        action = jnp.swapaxes(seqs.action, 0, 1)[burn : burn + learn]
        if cfg.action_gap:
            target = jax.lax.stop_gradient(
                advantage_learning(target, flat(q_target[:learn]), flat(action), cfg.action_gap)
            )
        q_taken = _taken(q[:learn], action)  # (L, B)
        terminated = jnp.swapaxes(seqs.terminated, 0, 1)[burn : burn + learn]
        truncated = last[burn : burn + learn] & ~terminated
        weight = flat(jnp.where(truncated, 0.0, seqs.weight[None, :]))
        heading = flat(guide_actions(obs[burn : burn + learn])) if cfg.demo_weight else None
        demo = _demo_term(cfg, flat(q[:learn]), heading, weight)
        return _weighted_loss(cfg, flat(q_taken) - target, weight) + demo, jnp.mean(q_taken)

    return loss
