"""agents.baselines: the classical searchers' own logic, and the gradient searcher on held-out worlds."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax import belief, observation
from sourceseek_jax.actions import HORIZONTAL, NAMES
from sourceseek_jax.agents.baselines import (
    baseline_policies,
    belief_policy,
    fit_source,
    gradient_policy,
    infotaxis_policy,
    particle_filter_policy,
    random_policy,
    ranging_policy,
    space_aware_infotaxis_policy,
    sweep_policy,
)
from sourceseek_jax.config import EnvConfig
from sourceseek_jax.env import SourceSeekEnv
from sourceseek_jax.heldout import eval_keys, evaluate_policies

from .conftest import RUN_BOUND

CFG = EnvConfig(num_trees=0)


def _obs(signals):
    """An observation with the newest signal first and nothing in the depth ring."""
    lay = observation.layout(CFG)
    obs = np.zeros(observation.size(CFG), np.float32)
    history = list(signals[1:]) + [signals[-1]] * CFG.history_length
    obs[lay["signal"]] = signals[0]
    obs[lay["signal_history"]] = history[: CFG.history_length]
    obs[lay["depth"]] = 1.0  # every ray at its full range
    return jnp.asarray(obs)


def test_gradient_keeps_a_rising_heading_and_probes_sideways_when_it_falls():
    policy = gradient_policy(CFG, leg_steps=1, settle_steps=2, window=1)
    act = jax.jit(policy.act)
    memory = jax.jit(policy.init)(jax.random.key(0))
    first = int(memory.heading)
    readings = [0.10, 0.11, 0.12]  # two settling steps, the leg's start noted at the second
    headings = []
    for s in readings + [0.13, 0.14, 0.13, 0.12, 0.11, 0.10, 0.11]:
        history = [s] + readings[::-1]
        readings.append(s)
        action, memory = act(memory, _obs(history), jax.random.key(1))
        headings.append(int(np.flatnonzero(HORIZONTAL == int(action))[0]))
    # Rising: the first heading is kept, leg after leg.
    assert headings[:5] == [first] * 5
    # The first fall turns it to one side (a quarter turn), then it settles for two steps.
    assert headings[5] == (first + 1) % 4
    # That side falls too: the other side, then back.
    assert headings[8] == (first + 3) % 4


def _belief_obs(cfg, bearing, blocked_degrees=None, gains=None):
    """An observation with the filter's estimate along ``bearing``, open space, and maybe a trunk 1 m away
    (and with ``belief_steering`` the headings' ``gains``, default none)."""
    lay = observation.layout(cfg)
    obs = np.zeros(observation.size(cfg), np.float32)
    obs[lay["depth"]] = 1.0  # every ray at its full range
    obs[lay["belief_offset"]] = bearing  # the offset to the estimate
    if gains is not None:
        obs[lay["probe_gains"]] = gains
    if blocked_degrees is not None:  # a trunk 1 m away on that bearing, on the middle ring
        a = round(blocked_degrees / 360 * cfg.depth_azimuths) % cfg.depth_azimuths
        ray = lay["depth"].start + a * cfg.depth_elevations + cfg.depth_elevations // 2
        obs[ray] = 1.0 / cfg.depth_max_range_m
    return jnp.asarray(obs)


#: (bearing to the estimate, a trunk's bearing in degrees or None, the belief follower's action)
BELIEF_CASES = [((0.6, -0.8), None, "-y"), ((-0.9, 0.44), None, "-x"), ((0.6, -0.8), 270, "+x")]


def test_the_belief_follower_flies_toward_the_estimate_and_around_a_trunk():
    cfg = EnvConfig(num_trees=0, belief_particles=16)
    policy = belief_policy(cfg)
    act = jax.jit(lambda obs: policy.act((), obs, jax.random.key(0))[0])
    # The axis that closes most of the gap; with -y blocked by the trunk, the next best.
    for bearing, trunk, action in BELIEF_CASES:
        assert NAMES[int(act(_belief_obs(cfg, bearing, trunk)))] == action
    with pytest.raises(ValueError, match="belief_particles"):
        belief_policy(CFG)  # no onboard filter to follow


#: (bearing to the estimate, the gains of +x, +y, -x, -y, the action that weighs them): +y closes less
#: of the gap than +x (cosine 0.10 against 0.99) but would tell the hypotheses apart (gain 1 against 0).
SEEKING_CASE = ((1.0, 0.1), (0.0, 1.0, 0.0, 0.0), "+y")


def test_with_belief_steering_the_network_reads_the_gains_and_the_belief_searchers_action():
    cfg = EnvConfig(num_trees=0, belief_particles=16, belief_steering=True)
    plain = EnvConfig(num_trees=0, belief_particles=16)
    cases = [(bearing, trunk, (0.0,) * 4, action) for bearing, trunk, action in BELIEF_CASES]
    cases.append((SEEKING_CASE[0], None, SEEKING_CASE[1], SEEKING_CASE[2]))
    obs = np.stack([_belief_obs(cfg, bearing, trunk, gains) for bearing, trunk, gains, _ in cases])
    obs_plain = np.stack([_belief_obs(plain, bearing, trunk) for bearing, trunk, _, _ in cases])
    assert obs.shape[-1] == obs_plain.shape[-1] + 4  # the raw term also holds the four gains
    inputs = jax.jit(observation.network_inputs, static_argnums=0)
    _, flat = (np.asarray(x) for x in inputs(cfg, obs))
    _, flat_plain = (np.asarray(x) for x in inputs(plain, obs_plain))
    # The same inputs as without it, then the gains, then a one-hot over HORIZONTAL (+x, +y, -x, -y).
    assert flat.shape[-1] == flat_plain.shape[-1] + 2 * len(HORIZONTAL)
    np.testing.assert_array_equal(flat[:, :-8], flat_plain)
    np.testing.assert_array_equal(flat[:, -8:-4], [gains for _, _, gains, _ in cases])
    chosen = [NAMES[int(HORIZONTAL[i])] for i in np.argmax(flat[:, -4:], axis=-1)]
    assert chosen == [action for *_, action in cases]  # no gain: straight at the estimate, as without it
    np.testing.assert_array_equal(np.sum(flat[:, -4:], axis=-1), 1.0)
    # The belief searcher reads the same and flies the same action.
    policy = belief_policy(cfg)
    act = jax.jit(lambda obs: policy.act((), obs, jax.random.key(0))[0])
    acted = [NAMES[int(act(o))] for o in obs]
    assert acted == chosen


@pytest.mark.float_sensitive
def test_gradient_finds_the_source_without_trees_in_90_percent_of_held_out_worlds():
    row = evaluate_policies(CFG, {"gradient": gradient_policy(CFG)}, 200, split="test")["gradient"]
    assert row["success_rate"] >= 0.90, row


def test_three_noise_free_readings_recover_the_source_exactly():
    source = np.array([1.0, 2.0])
    positions = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]])
    ranges = np.linalg.norm(positions - source, axis=-1)  # 2.236, 3.606, 1.414
    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], np.float32)

    @jax.jit
    def fits(positions, ranges, line, source):
        """The fit of the three readings, of them in five slots two of them empty, and of three on a line."""
        exact = fit_source(positions, ranges, jnp.ones(3))
        padded = jnp.concatenate([positions, jnp.full((2, 2), 50.0)])
        empty_slots = fit_source(padded, jnp.concatenate([ranges, jnp.ones(2)]), jnp.array([1, 1, 1, 0, 0.0]))
        return exact, empty_slots, fit_source(line, jnp.linalg.norm(line - source, axis=-1), jnp.ones(3))

    exact, empty_slots, on_line = fits(jnp.asarray(positions), jnp.asarray(ranges), line, jnp.asarray(source))
    estimate, ok = exact
    assert bool(ok)
    np.testing.assert_allclose(estimate, source, atol=1e-4)
    # Empty slots (weight 0) are ignored, whatever they hold.
    estimate, ok = empty_slots
    assert bool(ok)
    np.testing.assert_allclose(estimate, source, atol=1e-4)
    # Readings on one line cannot tell the source from its mirror image.
    _, ok = on_line
    assert not bool(ok)


@pytest.mark.float_sensitive
def test_ranging_finds_the_source_in_95_percent_of_test_forest_worlds_with_the_ideal_sensor():
    forest = EnvConfig()  # 40 trees; no noise and no attenuation by default
    assert forest.signal_noise_std == (0.0, 0.0) and forest.los_attenuation == (1.0, 1.0)
    row = evaluate_policies(forest, {"ranging": ranging_policy(forest)}, 200, split="test")["ranging"]
    assert row["success_rate"] >= 0.95, row


def test_the_particle_filter_posterior_collapses_onto_the_source_in_noise_free_worlds():
    env = SourceSeekEnv(CFG)
    policy = particle_filter_policy(CFG)

    @jax.jit
    def fly(key):
        """Flies to the episode's end; the posterior after the first reading and at the end."""
        state, memory = env.reset(key), policy.init(key)
        _, first = policy.act(memory, state.obs, key)

        def body(carry):
            state, memory, t = carry
            action, memory = policy.act(memory, state.obs, jax.random.fold_in(key, t))
            return env.step(state, action), memory, t + 1

        end, memory, _ = jax.lax.while_loop(lambda c: ~(c[0].terminated | c[0].truncated), body, (state, memory, 0))
        source = state.source_pos[:2] - state.start_pos[:2]  # the filter works from the start

        def spread(m):
            return jnp.linalg.norm(belief.spread(m.belief))

        error = jnp.linalg.norm(belief.mean(memory.belief) - source)
        return end.metrics["success"], error, spread(first), spread(memory)

    for key in eval_keys("test", 1, 6):
        success, error, first, last = (float(x) for x in fly(key))
        assert success == 1.0
        assert first > 8.0  # one reading: a ring at least the 10 m start distance across
        assert error < 1.0 and last < 1.5, (error, last)


@pytest.mark.slow
@pytest.mark.float_sensitive
@pytest.mark.parametrize("noise,least", [(0.0, 0.95), (0.05, 0.80)])
def test_particle_filter_finds_the_source_in_test_forest_worlds(noise, least):
    forest = EnvConfig(signal_noise_std=noise)  # 40 trees
    # 200 episodes run longer than they compile: train.py's compile options (RUN_BOUND), not the suite's -O0.
    pf = {"pf": particle_filter_policy(forest)}
    row = evaluate_policies(forest, pf, 200, split="test", compiler_options=RUN_BOUND)["pf"]
    assert row["success_rate"] >= least, row


#: A small sparse task: a 30 m arena, no trunks, a standing person, a keen detector; 400 steps.
_SMALL_SPARSE = EnvConfig(
    sensor="detections", observe_position=True, arena_size_m=30.0, num_trees=0, detect_p0=0.9,
    detect_length_m=8.0, false_alarm_rate=0.0, search_time_s=60.0, max_episode_steps=400,
)  # fmt: skip


@pytest.mark.slow
@pytest.mark.float_sensitive
def test_the_sparse_searchers_find_a_standing_person_in_a_small_open_area():
    searchers = {
        "infotaxis": infotaxis_policy(_SMALL_SPARSE),
        "space_aware_infotaxis": space_aware_infotaxis_policy(_SMALL_SPARSE),
        "sweep": sweep_policy(_SMALL_SPARSE),
        "random": random_policy(_SMALL_SPARSE),
    }
    rows = evaluate_policies(_SMALL_SPARSE, searchers, 48, split="test", compiler_options=RUN_BOUND)
    # Infotaxis and its space-aware form find every one of these (and of 96); the lawnmower, which covers
    # the area in about the horizon, 0.83 of these and 0.84 of 96 since each stream got its own key
    # (8f6a504; 0.85 or more on the earlier worlds).
    least = {"infotaxis": 0.95, "space_aware_infotaxis": 0.95, "sweep": 0.75}
    for name in ("infotaxis", "space_aware_infotaxis", "sweep"):
        assert rows[name]["success_rate"] >= least[name], (name, rows[name]["success_rate"])
        assert rows[name]["success_rate"] > rows["random"]["success_rate"] + 0.3
        assert rows[name]["collision_rate"] == 0.0


def test_the_sparse_searchers_need_detections():
    for make in (infotaxis_policy, space_aware_infotaxis_policy, sweep_policy):
        with pytest.raises(ValueError, match="sensor must be detections"):
            make(EnvConfig())
    names = set(baseline_policies(_SMALL_SPARSE))
    assert {"infotaxis", "space_aware_infotaxis", "sweep", "particle_filter", "oracle"} <= names
    assert not names & {"ranging", "gradient", "chemotaxis"}


def test_every_searcher_s_filter_is_as_large_as_the_one_the_agent_reads():
    import dataclasses

    for config, n in ((dataclasses.replace(_SMALL_SPARSE, belief_particles=96), 96), (CFG, 512)):
        for name, policy in baseline_policies(config).items():
            memory = policy.init(jax.random.key(0))
            held = getattr(memory, "filter", memory)
            if hasattr(held, "belief"):
                assert held.belief.particles.shape == (n, 2), name


def test_holding_altitude_turns_back_only_outside_the_band():
    from sourceseek_jax import steering

    config = EnvConfig()
    start, band = config.start_altitude_m, steering.ALTITUDE_BAND_M
    plus_x = NAMES.index("+x")
    altitudes = jnp.array([start + band + 0.1, start - band - 0.1, start + band - 0.1, start])
    held = steering.holding_altitude(jnp.full(4, plus_x), altitudes, config)
    assert [NAMES[a] for a in np.asarray(held)] == ["-z", "+z", "+x", "+x"]


def test_infotaxis_s_choice_follows_its_scores_and_settles_only_near_ties_toward_the_belief():
    from sourceseek_jax import steering

    all_free, toward_minus_x = jnp.ones(4, bool), jnp.array([-3.0, 0.1])
    slot = lambda gains, free=all_free: int(steering.infotactic(jnp.asarray(gains), free, toward_minus_x))  # noqa: E731
    assert NAMES[HORIZONTAL[slot([0.5, 0.5, 0.5, 0.5])]] == "-x"  # a tie: toward the belief's mean
    assert NAMES[HORIZONTAL[slot([1.0, 0.0, 0.0, 0.0])]] == "+x"  # a score's lead outweighs the tie-break
    assert (
        NAMES[HORIZONTAL[slot([0.5] * 4, jnp.array([True, True, False, True]))]] == "+y"
    )  # -x blocked: the next closest
