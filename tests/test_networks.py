"""agents.dqn.networks: the Q-network's shapes and heads."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import pytest

from sourceseek_jax import observation

pytestmark = pytest.mark.float_sensitive


def test_network_shapes_and_dueling(small):
    cfg, net, params = small
    q = net.apply(params, jnp.ones((5, observation.size(cfg.env))) * 0.5)
    chex.assert_shape(q, (5, 7))
    single = net.apply(params, jnp.ones(observation.size(cfg.env)) * 0.5)
    chex.assert_shape(single, (7,))
    duel = dataclasses.replace(net, dueling=True, layer_norm=True)
    p2 = duel.init(jax.random.key(1), jnp.ones((1, observation.size(cfg.env))))
    chex.assert_shape(duel.apply(p2, jnp.ones((3, observation.size(cfg.env)))), (3, 7))


def guided_networks(bonus: float):
    """(network with ``guide_bonus`` = ``bonus``, the same without, an observation per ``BELIEF_CASES`` row)."""
    from sourceseek_jax.agents.dqn.networks import make_network
    from sourceseek_jax.config import Config, EnvConfig, TrainConfig

    from .test_baselines import BELIEF_CASES, _belief_obs

    env = EnvConfig(num_trees=0, belief_particles=16)
    guided = make_network(Config(env=env, train=TrainConfig(guide_bonus=bonus)))
    obs = jnp.stack([_belief_obs(env, bearing, trunk) for bearing, trunk, _ in BELIEF_CASES])
    return guided, dataclasses.replace(guided, guide_bonus=0.0), obs


def test_the_guide_bonus_picks_the_belief_followers_action_and_never_changes_q():
    from sourceseek_jax.actions import NAMES
    from sourceseek_jax.agents.dqn.networks import make_policy, preferences

    from .test_baselines import BELIEF_CASES

    guided, plain, obs = guided_networks(0.3)
    guide_actions = [NAMES.index(action) for *_, action in BELIEF_CASES]  # -y, -x, +x
    q = jnp.zeros((3, 7)).at[:, 2].set(0.2)  # "+z" leads each row by 0.2
    want = q.at[jnp.arange(3), jnp.array(guide_actions)].add(0.3)
    chex.assert_trees_all_close(preferences(guided, q, obs), want)
    chex.assert_trees_all_close(preferences(guided, q[1], obs[1]), want[1])  # one unbatched observation
    assert preferences(plain, q, obs) is q
    # The network's own Q-values are the same with and without the bonus; the greedy action is not.
    params = guided.init(jax.random.key(0), obs)
    chex.assert_trees_all_equal(guided.apply(params, obs), plain.apply(params, obs))
    q_net = plain.apply(params, obs)
    for i, o in enumerate(obs):
        pick = int(make_policy(guided, params).act((), o, jax.random.key(0))[0])
        best = int(jnp.argmax(q_net[i]))
        lead = float(q_net[i, best] - q_net[i, guide_actions[i]])
        assert pick == (guide_actions[i] if lead < 0.3 else best)
        assert int(make_policy(plain, params).act((), o, jax.random.key(0))[0]) == best


def test_a_guide_bonus_needs_the_onboard_filter():
    from sourceseek_jax.config import Config, EnvConfig, TrainConfig

    with pytest.raises(ValueError, match="^guide_bonus must be 0 without the onboard filter"):
        Config(train=TrainConfig(guide_bonus=0.1))
    with pytest.raises(ValueError, match="^guide_bonus must be >= 0"):
        TrainConfig(guide_bonus=-0.1)
    assert Config(env=EnvConfig(belief_particles=16), train=TrainConfig(guide_bonus=0.1)).train.guide_bonus == 0.1
