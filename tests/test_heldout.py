"""heldout: the splits' worlds, rollouts and summary rows, and the baselines on trivial worlds."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax.agents.baselines import baseline_policies, particle_filter_policy
from sourceseek_jax.agents.policy import what_it_sees
from sourceseek_jax.config import EnvConfig
from sourceseek_jax.env import SourceSeekEnv
from sourceseek_jax.heldout import (
    SPLITS,
    by_condition,
    eval_keys,
    fly_all,
    policy_streams,
    rollout,
    summarize,
    wilson_interval,
)


@pytest.mark.float_sensitive
def test_summary_of_hand_made_outcomes():
    result = {
        "outcome": np.array([0, 0, 1, 2]),
        "steps": np.array([10, 30, 5, 100]),
        "path_length_m": np.array([20.0, 40.0, 3.0, 50.0]),
        "start_distance_m": np.array([10.0, 20.0, 7.0, 9.0]),
        "hit_trunk": np.array([0, 0, 1, 0]),
        "hit_ground": np.zeros(4),
        "out_of_arena": np.zeros(4),
    }
    row = summarize(result)
    assert (row["success_rate"], row["collision_rate"], row["timeout_rate"]) == (0.5, 0.25, 0.25)
    assert row["mean_steps_to_source"] == 20.0 and row["median_steps_to_source"] == 20.0
    assert row["path_efficiency"] == pytest.approx(0.5)  # both successes flew twice the straight line
    assert row["collisions_by_cause"] == {"hit_trunk": 1, "hit_ground": 0, "out_of_arena": 0}
    lo, hi = row["success_rate_ci95"]
    assert lo < 0.5 < hi


def test_by_condition_bins_only_the_fields_the_worlds_drew_differently():
    result = {
        "outcome": np.array([0, 0, 1, 2, 0, 1]),
        "conditions/signal_noise_std": np.array([0.0, 0.01, 0.05, 0.06, 0.14, 0.15]),
        "conditions/los_attenuation": np.ones(6),  # pinned: no bins
    }
    bins = by_condition(result)
    assert list(bins) == ["signal_noise_std"]
    got = [(b["episodes"], b["success_rate"], b["collision_rate"]) for b in bins["signal_noise_std"]]
    assert got == [(2, 1.0, 0.0), (2, 0.0, 0.5), (2, 0.5, 0.5)]
    assert bins["signal_noise_std"][0]["low"] == 0.0 and bins["signal_noise_std"][-1]["high"] == pytest.approx(0.15)


def test_wilson_interval_hand_values():
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-3) and hi == pytest.approx(0.5962, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


TRIVIAL = EnvConfig(num_trees=0, min_source_distance_m=6.0, max_episode_steps=200)


def _straight_ahead_worlds(env, n, ahead_m=6.0):
    """Worlds with the source ``ahead_m`` along +x of the start, start and source mid-arena."""

    @jax.jit  # compiled: op by op this costs seconds
    def place(keys):
        states = jax.vmap(env.reset)(keys)
        start = states.start_pos.at[:, 0].set(-ahead_m / 2).at[:, 1].set(0.0)
        source = start.at[:, 0].add(ahead_m).at[:, 2].set(env.config.source_height_m)
        data = jax.vmap(env.quadrotor.init_data)(start)
        cfg = env.config
        # The task's horizon for the new start distance, as reset would set it.
        d0 = jnp.linalg.norm(source - start, axis=-1)
        horizon = jnp.ceil(cfg.horizon_factor * d0 / (cfg.scaling_factor_mps * cfg.control_period_s))
        return states.replace(start_pos=start, source_pos=source, data=data, max_steps=horizon.astype(jnp.int32))

    return place(eval_keys("val", 7, n))


# Within the task's horizon (3x the straight-line steps) chemotaxis's random
# turns cost it about a third of these worlds; the oracle flies straight.
@pytest.mark.float_sensitive
@pytest.mark.parametrize("name,least", [("chemotaxis", 0.5), ("chemotaxis_avoid", 0.5), ("oracle", 1.0)])
def test_baselines_solve_a_trivial_world(name, least):
    env = SourceSeekEnv(TRIVIAL)
    policy = baseline_policies(TRIVIAL)[name]
    states = _straight_ahead_worlds(env, 32)
    result = jax.jit(lambda s: _fly(env, policy, s))(states)
    assert float(jnp.mean(result)) >= least


def _fly(env, policy, states):
    """Success of each of ``states``' worlds flown by ``policy`` (memory kept across steps)."""
    n = states.obs.shape[0]
    done, success = jnp.zeros(n, bool), jnp.zeros(n)
    memory = jax.vmap(policy.init)(jax.random.split(jax.random.key(99), n))

    def body(carry, t):
        states, memory, done, success = carry
        keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(jax.random.key(t), jnp.arange(n))
        actions, memory = jax.vmap(policy.act)(memory, what_it_sees(policy, states), keys)
        stepped = jax.vmap(env.step)(states, actions)
        success = jnp.where(done, success, stepped.metrics["success"])
        done = done | stepped.terminated | stepped.truncated
        return (stepped, memory, done, success), None

    steps = env.config.max_episode_steps
    (_, _, _, success), _ = jax.lax.scan(body, (states, memory, done, success), jnp.arange(steps))
    return success


@pytest.mark.float_sensitive
def test_random_baseline_sometimes_reaches_a_source_next_to_it():
    env = SourceSeekEnv(TRIVIAL)
    states = _straight_ahead_worlds(env, 64, ahead_m=2.5)
    success = jax.jit(lambda s: _fly(env, baseline_policies(TRIVIAL)["random"], s))(states)
    assert float(jnp.sum(success)) >= 1


@pytest.fixture(scope="module")
def flown():
    """32 worlds of 40 steps flown by the oracle and gradient together (``fly_all``), and by gradient alone."""
    cfg = EnvConfig(max_episode_steps=40)
    env = SourceSeekEnv(cfg)
    policies = baseline_policies(cfg)
    keys = eval_keys("val", 0, 32)
    together = fly_all(env, {name: policies[name] for name in ("oracle", "gradient")}, keys)
    alone = jax.device_get(jax.jit(lambda k: rollout(env, policies["gradient"], k))(keys))  # its memory alone
    return together, alone


def test_rollout_outcomes_are_consistent(flown):
    together, alone = flown
    for result in (alone, together["oracle"], together["gradient"]):
        outcome, steps = np.asarray(result["outcome"]), np.asarray(result["steps"])
        assert set(np.unique(outcome)) <= {0, 1, 2}
        assert np.all(steps[outcome == 2] == np.minimum(40, steps.max()))  # timeouts ran to the horizon
        assert np.all(steps >= 1) and np.all(np.asarray(result["path_length_m"]) > 0)


@pytest.mark.float_sensitive
def test_a_policy_flies_the_same_beside_others_with_other_memories(flown):
    # fly_all compiles one rollout for all of them (lax.switch on the policy, every memory carried).
    together, alone = flown
    np.testing.assert_array_equal(together["gradient"]["outcome"], alone["outcome"])
    np.testing.assert_array_equal(together["gradient"]["steps"], alone["steps"])
    np.testing.assert_allclose(together["gradient"]["path_length_m"], alone["path_length_m"], rtol=1e-5)
    assert not np.array_equal(together["gradient"]["steps"], together["oracle"]["steps"])  # each flew its own


def _key_set(keys):
    return {tuple(k) for k in np.asarray(jax.random.key_data(keys))}


def test_the_splits_and_training_use_disjoint_worlds():
    from sourceseek_jax.agents.dqn.train import make_train
    from sourceseek_jax.config import Config, TrainConfig
    from sourceseek_jax.wrappers import AutoResetVecEnv

    split = {name: set().union(*(_key_set(eval_keys(name, s, 256)) for s in range(4))) for name in SPLITS}
    assert len(split["val"]) == len(split["test"]) == 4 * 256
    assert not split["val"] & split["test"]
    evaluation = split["val"] | split["test"]
    cfg = EnvConfig(num_envs=64, max_episode_steps=5)  # short episodes: many auto-resets
    vec = AutoResetVecEnv(SourceSeekEnv(cfg))

    reset = jax.jit(vec.reset)  # once for all seeds, as the scan below

    @jax.jit  # once for all seeds: only the states differ
    def reset_candidates(states):
        def body(states, t):
            # A world that ends this step resets with the key its step leaves (env.step's k_next).
            after_step = jax.vmap(lambda key: jax.random.split(key, 3)[2])(states.key)
            states = vec.step(states, jnp.full((64,), t % 7, jnp.int32))
            done = states.terminated | states.truncated
            # Worlds that go on hold exactly that key, which checks the derivation.
            agrees = jnp.all(jax.random.key_data(states.key) == jax.random.key_data(after_step), -1) | done
            return states, (jax.random.key_data(after_step), done, agrees)

        return jax.lax.scan(body, states, jnp.arange(40))[1]

    for seed in range(4):
        trainer = make_train(Config(env=cfg, train=TrainConfig(seed=seed, replay_capacity=64 * 8)))
        # The world keys exactly as Trainer.init draws them.
        k_env = jax.random.split(trainer.root_key(), 3)[1]
        states = reset(jax.random.split(k_env, 64))
        keys, done, agrees = (np.asarray(x) for x in reset_candidates(states))
        assert agrees.all()
        assert done.sum() > 64  # plenty of auto-resets were checked
        used = np.concatenate([keys[done], np.asarray(jax.random.key_data(jax.random.split(k_env, 64)))])
        assert not evaluation & {tuple(k) for k in used}


@pytest.mark.float_sensitive
def test_the_recorded_belief_is_the_one_each_step_chose_by():
    # The particle filter keeps its own particles (in the frame it dead-reckons, put about the drone's place in
    # the world); `belief` reads the onboard filter, the env state's.  One compiled rollout flies both, the
    # oracle (which says no belief) beside them, so the records pad to the most particles any of them keeps.
    cfg = EnvConfig(max_episode_steps=12, belief_particles=64)
    env = SourceSeekEnv(cfg)
    policies = baseline_policies(cfg)
    keys = eval_keys("val", 0, 3)
    # A filter searcher of 512 particles beside the onboard filter's 64 (as the table's searchers keep 64).
    chosen = {
        "oracle": policies["oracle"],
        "belief": policies["belief"],
        "particle_filter": particle_filter_policy(cfg),
    }
    flown = fly_all(env, chosen, keys, record_path=True, record_belief=True)
    filter_rec, onboard_rec = flown["particle_filter"], flown["belief"]
    assert filter_rec["belief_particles"].shape == (13, 3, 512, 2)
    assert np.all(np.isnan(flown["oracle"]["belief_particles"])) and not np.any(flown["oracle"]["belief_weights"] > 0)

    pf = chosen["particle_filter"]

    @jax.jit  # one program: op by op the reset and the filter's first reading compile hundreds
    def first_step(keys):
        starts = jax.vmap(env.reset)(keys)
        policy_keys, memory_keys = jax.vmap(policy_streams)(keys)
        memory = jax.vmap(pf.init)(memory_keys)
        act_keys = jax.vmap(lambda k: jax.random.fold_in(k, 0))(policy_keys)
        _, memory = jax.vmap(pf.act)(memory, starts.obs, act_keys)
        return starts, memory

    starts, mine = jax.device_get(first_step(keys))
    # The first step chose by the belief of the first reading: the onboard filter's at reset ...
    first = onboard_rec["belief_particles"][0]
    np.testing.assert_allclose(first[:, :64], starts.belief.particles, atol=1e-4)  # compiled apart: float noise
    assert np.all(np.isnan(first[:, 64:])) and not np.any(onboard_rec["belief_weights"][0][:, 64:])
    np.testing.assert_allclose(onboard_rec["belief_weights"][0][:, :64].sum(-1), 1.0, rtol=1e-5)
    # ... and the particle filter's after it read that reading, with the keys rollout gives it.
    np.testing.assert_allclose(
        filter_rec["belief_particles"][0], mine.belief.particles + starts.data.qpos[:, None, :2], atol=1e-4
    )  # dead reckoning starts at 0: its frame's origin is the start
    np.testing.assert_allclose(filter_rec["belief_weights"][0], np.exp(mine.belief.log_weights), rtol=1e-5)

    # Nothing after a world's last step.
    for rec in (filter_rec, onboard_rec):
        for k, steps in enumerate(rec["steps"]):
            np.testing.assert_allclose(rec["belief_weights"][:steps, k].sum(-1), 1.0, rtol=1e-4)
            assert np.all(np.isnan(rec["belief_particles"][steps:, k]))


def test_a_policy_that_says_no_belief_records_none_and_beliefs_need_the_path():
    cfg = EnvConfig(max_episode_steps=4)
    env, oracle, keys = SourceSeekEnv(cfg), baseline_policies(cfg)["oracle"], eval_keys("val", 0, 2)
    flown = fly_all(env, {"oracle": oracle}, keys, record_path=True, record_belief=True)["oracle"]
    assert "positions" in flown and "belief_particles" not in flown
    with pytest.raises(ValueError, match="record_belief needs record_path"):
        rollout(env, oracle, keys, record_belief=True)
