"""belief: the particle filter's sensor model, its resampling, and the env's belief term."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sourceseek_jax import belief as belief_lib
from sourceseek_jax import observation
from sourceseek_jax.actions import DIRECTIONS, HORIZONTAL
from sourceseek_jax.belief import sensor_log_likelihood, systematic_resample
from sourceseek_jax.config import EnvConfig
from sourceseek_jax.env import SourceSeekEnv
from sourceseek_jax.sensing import signal_strength


def _normal_log_pdf(x, std):
    return -0.5 * (x / std) ** 2 - math.log(std * math.sqrt(2 * math.pi))


def _normal_cdf(x):
    return 0.5 * (1 + math.erf(x / math.sqrt(2)))


@jax.jit
def _hand_log_likelihoods(clear_residuals, dimmed_residuals):
    """The hand cases in one program: readings log 2 + residual against log 2 without attenuation, and
    readings residual against 0 with attenuation 0.6."""
    log2 = jnp.log(2.0)
    clear = sensor_log_likelihood(log2 + clear_residuals, log2, 0.1, 1.0)
    return clear, sensor_log_likelihood(dimmed_residuals, jnp.float32(0.0), 0.1, 0.6)


def test_sensor_likelihood_hand_values():
    clear_residuals, dimmed_residuals = (0.0, 0.1, -0.25), (-0.3, 0.3)
    clear, dimmed_got = _hand_log_likelihoods(
        np.asarray(clear_residuals, np.float32), np.asarray(dimmed_residuals, np.float32)
    )
    # No attenuation: the log reading is the clean one plus Gaussian noise.
    for residual, got in zip(clear_residuals, clear, strict=True):
        assert float(got) == pytest.approx(_normal_log_pdf(residual, 0.1), abs=1e-4)
    # Attenuation 0.6: with probability 0.5 trunks dimmed it by u ~ U[0, 3 |log 0.6|].
    span = 3 * -math.log(0.6)
    for residual, got in zip(dimmed_residuals, dimmed_got, strict=True):
        dimmed = (_normal_cdf((residual + span) / 0.1) - _normal_cdf(residual / 0.1)) / span
        want = math.log(0.5 * math.exp(_normal_log_pdf(residual, 0.1)) + 0.5 * dimmed)
        assert float(got) == pytest.approx(want, abs=1e-4)
    # A reading darker than predicted is explained by trunks (over five times as likely); a brighter one is not.
    below, above = (float(x) for x in dimmed_got)
    assert below > above + math.log(5)


@functools.partial(jax.jit, static_argnums=2)
def _resample(key, weights, count=None):
    """``systematic_resample`` of the log of ``weights``, compiled: one program per shape and count."""
    return systematic_resample(key, jnp.log(weights), count)


def test_systematic_resampling_keeps_the_weighted_particles():
    key = jax.random.key(0)

    def weights(*w):
        return np.asarray(w, np.float32)

    np.testing.assert_array_equal(_resample(key, weights(0.0, 0.0, 1.0, 0.0)), [2, 2, 2, 2])
    np.testing.assert_array_equal(_resample(key, np.ones(5, np.float32)), np.arange(5))  # equal weights: each once
    counts = np.bincount(np.asarray(_resample(key, weights(0.5, 0.25, 0.25, 0.0))), minlength=4)
    np.testing.assert_array_equal(counts, [2, 1, 1, 0])
    # Fewer than N: the draws of a resampling that leaves room for fresh particles.
    np.testing.assert_array_equal(_resample(key, weights(0.5, 0.0, 0.0, 0.5), 2), [0, 3])


@settings(max_examples=40, deadline=None)
@given(
    # Subnormals in: XLA flushes them to zero, and a weight of zero is as good a draw here as a tiny one.
    weights=st.lists(st.floats(0.0, 1.0, allow_subnormal=True), min_size=2, max_size=64).filter(
        lambda w: sum(w) > 1e-3
    ),
    seed=st.integers(0, 2**31 - 1),
    share=st.floats(0.1, 1.0),
)
def test_systematic_resampling_draws_each_particle_its_share_rounded_one_way(weights, seed, share):
    """The defining property: of m draws, particle i gets floor(m w_i) or ceil(m w_i), in order, m in all."""
    count = max(1, round(share * len(weights)))
    picked = np.asarray(_resample(jax.random.key(seed), np.asarray(weights, np.float32), count))
    probs = np.asarray(weights) / np.sum(weights)
    copies = np.bincount(picked, minlength=len(weights))
    assert len(picked) == count and np.all(np.diff(picked) >= 0)
    assert np.all(copies >= np.floor(count * probs - 1e-4)) and np.all(copies <= np.ceil(count * probs + 1e-4))


def _belief_at(points, weights=None):
    """The (points, weights) of a belief over ``points``, weighted evenly or by ``weights`` (normalized here,
    in float64), as float32 arrays: ``_belief_of`` makes the belief inside a test's compiled program."""
    n = len(points)
    w = np.full(n, 1.0 / n) if weights is None else np.asarray(weights) / np.sum(weights)
    return np.asarray(points, np.float32).reshape(n, 2), np.asarray(w, np.float32)


def _belief_of(points, w):
    """The belief over ``points`` (n, 2) with normalized weights ``w`` (n,), one reading taken."""
    n = points.shape[0]
    return belief_lib.Belief(points, jnp.log(w), jnp.ones((), jnp.int32), jnp.zeros(n), jnp.zeros(n))


#: The probe tests' sensor model: no trunks, the default noise.
_PROBE_MODEL = belief_lib.SensorModel.of(EnvConfig(num_trees=0))


@jax.jit
def _probe_gains(belief, pos):
    """``probe_gains`` at 2 m of the belief ``_belief_at`` gives, compiled: one program per particle count."""
    return belief_lib.probe_gains(_belief_of(*belief), pos, 2.0, _PROBE_MODEL)


@jax.jit
def _polar_map(belief, pos):
    """``polar_map`` of the belief ``_belief_at`` gives, compiled: one program per particle count."""
    return belief_lib.polar_map(_belief_of(*belief), pos)


def test_probe_gains_prefer_the_heading_across_a_mirror_pair():
    """Range alone cannot tell (10, 5) from (10, -5) while the drone stays on the x axis: a reading 4 m
    along +x or -x predicts the same for both, one along +y or -y splits them, equally by symmetry."""
    gains = _probe_gains(_belief_at([[10.0, 5.0], [10.0, -5.0]]), np.zeros(2, np.float32))
    np.testing.assert_allclose(gains, [0.0, 1.0, 0.0, 1.0], atol=1e-5)  # HORIZONTAL: +x, +y, -x, -y
    # By hand: from (0, 4), 1 m above the source's height, they lie sqrt(102) and sqrt(182) m away, where
    # their log signals differ by log(1.449 / 1.110) = 0.27; from (4, 0) or (-4, 0) they are equidistant.
    # One hypothesis, or every one at one point: no heading tells more than another.
    for points in ([[3.0, -7.0]], [[3.0, -7.0]] * 5):
        np.testing.assert_array_equal(_probe_gains(_belief_at(points), np.zeros(2, np.float32)), 0.0)


@settings(max_examples=30, deadline=None)
@given(
    # Subnormals in: a coordinate flushed to zero is another belief, and the property is about any belief.
    points=st.lists(
        st.tuples(st.floats(-40, 40, allow_subnormal=True), st.floats(-40, 40, allow_subnormal=True)),
        min_size=1,
        max_size=12,
    ),
    seed=st.integers(0, 2**16),
)
def test_probe_gains_run_from_0_to_1_over_the_headings(points, seed):
    weights = np.random.default_rng(seed).uniform(0.1, 1.0, len(points))
    gains = np.asarray(_probe_gains(_belief_at(points, weights), np.array([1.0, -2.0], np.float32)))
    assert gains.shape == (4,) and np.all(np.isfinite(gains))
    assert np.all(gains >= 0.0) and np.all(gains <= 1.0)
    assert np.all(gains == 0.0) or (gains.min() == 0.0 and abs(gains.max() - 1.0) < 1e-6)  # one rounding


@pytest.mark.parametrize("reseed", [True, False], ids=["reseeded", "not"])
def test_a_filter_that_lost_the_person_finds_them_again_by_reseeding(reseed, monkeypatch):
    """Every hypothesis 30 m from the truth: only the share drawn afresh on each reading's ring brings it back."""
    if not reseed:
        monkeypatch.setattr(belief_lib, "RESEED_SHARE", 0.0)
    cfg = EnvConfig(num_trees=0)
    model = belief_lib.SensorModel.of(cfg)
    source = jnp.array([10.0, 10.0])
    n = 256
    # Circling: no mirror image of the truth.
    circle = [[math.cos(0.3 * t), math.sin(0.3 * t)] for t in range(30)]
    positions = np.float32(5.0) * np.asarray(circle, np.float32)

    @jax.jit  # a new function each run, traced after the monkeypatch: RESEED_SHARE is read as it traces
    def search(positions):
        """The belief after the 30 readings, and its mean's error."""
        lost = jnp.array([-15.0, -15.0]) + jax.random.uniform(jax.random.key(0), (n, 2), minval=-1.0, maxval=1.0)
        belief = belief_lib.Belief(lost, jnp.full(n, -math.log(n)), jnp.ones((), jnp.int32), jnp.zeros(n), jnp.zeros(n))

        def read(belief, key_pos):
            key, pos = key_pos
            d = jnp.sqrt(jnp.sum((source - pos) ** 2) + (2.0 - cfg.source_height_m) ** 2)
            signal = signal_strength(d, cfg.signal_gain, cfg.signal_offset)
            return belief_lib.advance(belief, key, pos, 2.0, signal, model, 20.0), None

        belief, _ = jax.lax.scan(read, belief, (jax.random.split(jax.random.key(1), 30), positions))
        return belief, jnp.linalg.norm(belief_lib.mean(belief) - source)

    belief, error = search(positions)
    weights = np.exp(np.asarray(belief.log_weights))
    near = weights[np.linalg.norm(np.asarray(belief.particles) - np.asarray(source), axis=-1) < 2.0].sum()
    error = float(error)
    if reseed:
        assert near > 0.8 and error < 1.0, (near, error)
    else:  # jittered by at most MOST_JITTER_M a reading, it cannot walk there
        assert near == 0 and error > 20.0, (near, error)


def test_the_env_belief_term_points_at_the_source_once_the_drone_has_flown_an_l():
    cfg = EnvConfig(num_trees=0, observe_position=True, belief_particles=256)
    env = SourceSeekEnv(cfg)
    lay = observation.layout(cfg)

    @jax.jit
    def fly(key):
        """The spread at reset; the offset, the spread and the truth after an L of 2 x 15 steps to the centre."""
        state = env.reset(key)
        first = state.obs[lay["belief_spread"]]
        toward_x = jnp.where(state.data.qpos[0] < 0, 0, 3)  # +x or -x
        toward_y = jnp.where(state.data.qpos[1] < 0, 1, 4)  # +y or -y

        def body(state, t):
            return env.step(state, jnp.where(t < 15, toward_x, toward_y)), state.terminated

        state, ended = jax.lax.scan(body, state, jnp.arange(30))
        truth = state.source_pos[:2] - state.data.qpos[:2]
        last = state.obs[lay["belief_offset"]], state.obs[lay["belief_spread"]]
        return first, last, truth, state.obs[lay["position"]], state.data.qpos[:2], ended.any()

    for key in jax.random.split(jax.random.key(5), 4):
        first, (offset, spread), truth, gps, pos, ended = jax.tree.map(np.asarray, fly(key))
        if ended:  # reached the source on the way: nothing left to locate
            continue
        np.testing.assert_allclose(gps, [*pos, cfg.arena_size_m[0] / 2], atol=1e-5)
        assert np.linalg.norm(first) > 5.0  # one reading: a ring, spread wide
        # Near the line flown, range tells little sideways: the error may grow with the distance.
        assert np.linalg.norm(offset - truth) < 0.5 + 0.25 * np.linalg.norm(truth), (offset, truth)
        assert np.linalg.norm(spread) < np.linalg.norm(first) / 3  # and narrowed


def test_the_search_area_rules_out_hypotheses_outside_it():
    """One reading near a corner allows a ring mostly outside the area; the next one leaves none there."""
    cfg = EnvConfig(num_trees=0, source_speed_mps=(0.0, 1.2))
    model = belief_lib.SensorModel.of(cfg)
    pos, bound = jnp.array([-15.0, -15.0]), 18.0

    @jax.jit
    def two_readings(pos, altitude, bound):
        """The belief after one reading and after a second one, both of 25 m, at ``pos``."""
        signal = signal_strength(jnp.float32(25.0), cfg.signal_gain, cfg.signal_offset)
        first = belief_lib.update(belief_lib.empty(256), jax.random.key(0), pos, altitude, signal, model, bound)
        return first, belief_lib.update(first, jax.random.key(1), pos, altitude, signal, model, bound)

    first, second = two_readings(pos, 2.0, bound)
    assert np.mean(np.any(np.abs(np.asarray(first.particles)) > bound, axis=-1)) > 0.3
    outside = np.any(np.abs(np.asarray(second.particles)) > bound + 1e-3, axis=-1)
    assert np.exp(np.asarray(second.log_weights))[outside].sum() < 1e-6
    # Each hypothesis walks at its own speed, drawn from the task's range (0.2 s steps).
    steps = np.asarray(second.step)
    assert steps.min() >= 0.0 and steps.max() <= 1.2 * 0.2 + 1e-6 and steps.std() > 0.05


def test_update_is_seed_on_the_first_reading_and_advance_after():
    """The env calls ``seed`` at reset and ``advance`` after; the baseline calls ``update``: one filter."""
    cfg = EnvConfig(num_trees=0, source_speed_mps=(0.0, 1.2), los_attenuation=(0.6, 1.0))
    model = belief_lib.SensorModel.of(cfg)
    pos, bound = np.array([3.0, -4.0], np.float32), 18.0
    signal = jax.jit(signal_strength)(jnp.float32(12.0), cfg.signal_gain, cfg.signal_offset)
    update = jax.jit(belief_lib.update, static_argnums=5)
    k1, k2 = jax.random.key(1), jax.random.key(2)
    by_update = update(belief_lib.empty(64), k1, pos, 2.0, signal, model, bound)
    seeded = jax.jit(belief_lib.seed, static_argnums=(0, 5))(64, k1, pos, 2.0, signal, model)
    assert int(seeded.count) == 1 and np.allclose(np.exp(np.asarray(seeded.log_weights)).sum(), 1.0)
    # Two programs: XLA may round them differently in the last bit.
    for a, b in zip(jax.tree.leaves(by_update), jax.tree.leaves(seeded), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-6)
    moved, dimmer = pos + np.float32(1.0), np.float32(0.9) * np.asarray(signal)
    by_update = update(by_update, k2, moved, 2.0, dimmer, model, bound)
    advanced = jax.jit(belief_lib.advance, static_argnums=5)(seeded, k2, moved, 2.0, dimmer, model, bound)
    assert int(advanced.count) == 2
    for a, b in zip(jax.tree.leaves(by_update), jax.tree.leaves(advanced), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-6)
    assert not np.array_equal(np.asarray(advanced.particles), np.asarray(seeded.particles))  # it walked


def test_a_drone_flown_outside_its_task_keeps_the_filter_it_was_built_with():
    """``evaluate --signal-noise-std 0``, a sweep: the world is pinned, the drone's filter is not told."""
    task = EnvConfig(num_trees=0, signal_noise_std=(0.0, 0.15), los_attenuation=(0.6, 1.0), belief_particles=64)
    world = EnvConfig(num_trees=0, signal_noise_std=0.0, los_attenuation=1.0, belief_particles=64)
    built = SourceSeekEnv(world, task).sensor_model
    assert built.noise_std == pytest.approx(math.hypot(0.15, belief_lib.NOISE_FLOOR))
    assert built.attenuation == 0.6
    told = SourceSeekEnv(world).sensor_model  # a drone built for the pinned world itself
    assert told.noise_std == pytest.approx(belief_lib.NOISE_FLOOR) and told.attenuation == 1.0


def test_polar_map_puts_each_hypothesis_in_its_cell_by_hand():
    rings = len(belief_lib.MAP_RING_EDGES_M)  # edges 4, 8, 16, 32, 64 m and beyond
    drone = np.array([5.0, 5.0], np.float32)
    points = [(0.5, 5.0), (5.0, 15.0), (-95.0, 5.0), (14.0, 1.1)]
    cells = np.asarray(_polar_map(_belief_at(points, [0.4, 0.3, 0.2, 0.1]), drone))
    assert cells.shape == (belief_lib.MAP_CELLS,) == (48,)
    expected = np.zeros(48)
    expected[4 * rings + 1] = 0.4  # 4.5 m along -x: sector 4 (centred on 180 degrees), ring 1 (4-8 m)
    expected[2 * rings + 2] = 0.3  # 10 m along +y: sector 2 (90 degrees), ring 2 (8-16 m)
    expected[4 * rings + 5] = 0.2  # 100 m along -x: the last ring, beyond 64 m
    expected[7 * rings + 2] = 0.1  # (9, -3.9): 9.8 m at -23.4 degrees, past sector 0's edge at -22.5
    np.testing.assert_allclose(cells, expected, atol=1e-6)


# Whole metres: sums of them are exact in float32, and no whole point lies on a sector's edge.
_POINT = st.tuples(st.integers(-80, 80), st.integers(-80, 80)).filter(lambda p: p != (0, 0))


@settings(max_examples=30, deadline=None)
@given(st.lists(_POINT, min_size=1, max_size=20), st.tuples(st.integers(-50, 50), st.integers(-50, 50)))
def test_polar_map_sums_to_one_moves_with_the_drone_and_turns_with_the_world(points, shift):
    pts = np.asarray(points, np.float32)
    origin = np.zeros(2, np.float32)
    cells = np.asarray(_polar_map(_belief_at(pts), origin))
    assert cells.sum() == pytest.approx(1.0, abs=1e-5) and np.all(cells >= 0)
    moved = _belief_at(pts + np.asarray(shift, np.float32))
    np.testing.assert_allclose(_polar_map(moved, np.asarray(shift, np.float32)), cells, atol=1e-5)
    # A quarter turn of the world is two sectors of the map.
    turned = _belief_at(np.stack([-pts[:, 1], pts[:, 0]], axis=1))
    rings = len(belief_lib.MAP_RING_EDGES_M)
    expected = np.roll(cells.reshape(belief_lib.MAP_SECTORS, rings), 2, axis=0).reshape(-1)
    np.testing.assert_allclose(_polar_map(turned, origin), expected, atol=1e-5)


def test_the_belief_map_term_is_in_the_observation_only_when_asked():
    base = EnvConfig(num_envs=2, num_trees=0, belief_particles=64)
    assert "belief_map" not in {k for k, s in observation.layout(base).items() if s.stop > s.start}
    with_map = EnvConfig(num_envs=2, num_trees=0, belief_particles=64, belief_map=True)
    assert observation.layout(with_map)["belief_map"].stop - observation.layout(with_map)["belief_map"].start == 48
    state = jax.jit(SourceSeekEnv(with_map).reset)(jax.random.key(0))
    cells = np.asarray(state.obs)[observation.layout(with_map)["belief_map"]]
    assert float(cells.sum()) == pytest.approx(1.0, abs=1e-4)
    with pytest.raises(ValueError, match="belief_map"):
        EnvConfig(belief_map=True)


# The detections filter -----------------------------------------------------------------
#: The detection tests' model: a standing person, one detection length (pinned), no false alarms.
_DETECTING = EnvConfig(
    sensor="detections", observe_position=True, num_trees=0, detect_p0=0.8, detect_length_m=6.0, false_alarm_rate=0.0
)
_DETECTION_MODEL = belief_lib.SensorModel.of(_DETECTING)


def test_visibility_comes_from_the_first_trunk_the_depth_ring_sees_in_each_sector():
    cfg = _DETECTING
    depth = np.full(cfg.depth_azimuths, cfg.depth_max_range_m, np.float32)
    depth[0] = 3.0  # a trunk 3 m along +x; the sector of +y is clear out to the ring's range
    particles = jnp.array([[2.0, 0.0], [5.0, 0.3], [0.0, 5.0], [0.0, 40.0]])
    seen = belief_lib.visible(particles, jnp.zeros(2), jnp.asarray(depth), cfg)
    assert seen.tolist() == [True, False, True, True]
    assert belief_lib.visible(particles, jnp.zeros(2), None, cfg).tolist() == [True] * 4


def test_a_miss_lowers_the_weight_of_the_hypotheses_near_the_drone_and_a_hit_raises_it():
    # Half the particles 1 m from the drone, half 30 m off; a standing person, so nothing walks.
    n = 64
    points = np.concatenate([np.tile([[1.0, 0.0]], (n // 2, 1)), np.tile([[30.0, 0.0]], (n // 2, 1))])
    belief = _belief_of(*_belief_at(points))
    # At the drone's height the source's: the chance near is 0.8 exp(-1 / 6), far 0.8 exp(-5).
    near_chance, far_chance = 0.8 * math.exp(-1 / 6), 0.8 * math.exp(-5)
    for reading, share in (
        (0.0, (1 - near_chance) / (2 - near_chance - far_chance)),
        (1.0, near_chance / (near_chance + far_chance)),
    ):
        after = belief_lib.advance(
            belief, jax.random.PRNGKey(0), jnp.zeros(2), jnp.float32(_DETECTING.source_height_m), jnp.float32(reading),
            _DETECTION_MODEL, jnp.float32(40.0),
        )  # fmt: skip
        weights = np.exp(np.asarray(after.log_weights))
        near = np.linalg.norm(np.asarray(after.particles), axis=-1) < 5.0
        # Without a resampling the near half's weight is Bayes' share; after one, its share of the particles.
        np.testing.assert_allclose(weights[near].sum(), share, atol=1.5 / n)
    assert share > 0.5 > (1 - near_chance) / (2 - near_chance - far_chance)


def test_the_prior_covers_the_search_area_before_the_first_hit():
    n = 4096
    bound = jnp.float32(20.0)
    first = belief_lib.seed(
        n, jax.random.PRNGKey(1), jnp.zeros(2), jnp.float32(1.0), jnp.float32(0.0), _DETECTION_MODEL, bound
    )
    particles, weights = np.asarray(first.particles), np.exp(np.asarray(first.log_weights))
    assert np.all(np.abs(particles) <= 20.0)
    # Uniform over the square: each quadrant a quarter of the particles, the mean within 1 m of the centre.
    quadrants = np.histogram2d(particles[:, 0], particles[:, 1], bins=2, range=[[-20, 20], [-20, 20]])[0]
    np.testing.assert_allclose(quadrants / n, 0.25, atol=0.03)
    # The first reading, a miss at the centre, weighs the hypotheses beside the drone down.
    near = np.linalg.norm(particles, axis=-1) < 2.0
    far = np.linalg.norm(particles, axis=-1) > 15.0
    assert weights[near].mean() < 0.45 * weights[far].mean()
    assert int(first.count) == 1


def _hand_entropy(w):
    w = np.asarray(w, np.float64) / np.sum(w)
    return -np.sum(w[w > 0] * np.log2(w[w > 0]))


def test_infotaxis_expected_entropy_on_a_two_hypothesis_belief_by_hand():
    # The person is 10 m east or 10 m west, even odds; the drone at the source's height, 0.4 m steps.
    belief = _belief_of(*_belief_at([[10.0, 0.0], [-10.0, 0.0]]))
    height = jnp.float32(_DETECTING.source_height_m)
    outcomes = belief_lib.lookahead_outcomes(belief, jnp.zeros(2), height, _DETECTION_MODEL, None, 0.4)
    expected = np.asarray(belief_lib.expected_entropies(outcomes))

    def by_hand(ahead):
        chances = [0.8 * math.exp(-math.dist(ahead, p) / 6.0) for p in ((10.0, 0.0), (-10.0, 0.0))]
        hit = 0.5 * sum(chances)
        return hit * _hand_entropy(chances) + (1 - hit) * _hand_entropy([1 - c for c in chances])

    headings = DIRECTIONS[HORIZONTAL, :2]
    for slot, heading in enumerate(headings):
        np.testing.assert_allclose(expected[slot], by_hand(tuple(0.4 * heading)), rtol=1e-4)
    np.testing.assert_allclose(outcomes["found"], 0.0)
    # Along the axis the next reading tells the two apart; across it, it does not (1 bit stays).
    along = np.abs(headings[:, 0]) > 0.5
    assert np.all(expected[along] < 0.9995) and np.allclose(expected[~along], 1.0)


def test_infotaxis_counts_the_end_of_the_search_where_the_belief_is_within_reach():
    # A quarter of the weight 1.5 m east: flying east may find the person (found), which ends the search.
    belief = _belief_of(*_belief_at([[1.5, 0.0], [-30.0, 0.0], [0.0, 30.0], [0.0, -30.0]]))
    height = jnp.float32(_DETECTING.source_height_m)
    outcomes = belief_lib.lookahead_outcomes(belief, jnp.zeros(2), height, _DETECTION_MODEL, None, 0.4)
    np.testing.assert_allclose(np.asarray(outcomes["found"]), [0.25, 0.25, 0.25, 0.25])  # 1.1 to 1.6 m: within 2 m
    far = _belief_of(*_belief_at([[2.3, 0.0], [-30.0, 0.0], [0.0, 30.0], [0.0, -30.0]]))
    reach = belief_lib.lookahead_outcomes(far, jnp.zeros(2), height, _DETECTION_MODEL, None, 0.4)
    east = np.asarray(DIRECTIONS[HORIZONTAL, 0]) > 0.5
    np.testing.assert_allclose(np.asarray(reach["found"]), np.where(east, 0.25, 0.0))
    gains = belief_lib.probe_gains(far, jnp.zeros(2), height, _DETECTION_MODEL)
    assert east[int(np.argmax(gains))]


def test_space_aware_infotaxis_heads_for_the_nearer_mass_when_the_entropy_ties():
    # Two tight clusters of equal weight, 8 m east and 25 m west: space-aware infotaxis weighs the distance too.
    points = [[8.0, 0.2], [8.0, -0.2], [-25.0, 0.2], [-25.0, -0.2]]
    belief = _belief_of(*_belief_at(points))
    height = jnp.float32(_DETECTING.source_height_m)
    outcomes = belief_lib.lookahead_outcomes(belief, jnp.zeros(2), height, _DETECTION_MODEL, None, 0.4)
    values = np.asarray(belief_lib.space_aware_values(belief, outcomes, _DETECTION_MODEL))
    assert DIRECTIONS[HORIZONTAL[int(np.argmin(values))], 0] > 0.5
