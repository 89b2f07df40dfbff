"""Paired comparisons and time to find: hand-computed values and properties."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sourceseek_jax import pairing


def test_clopper_pearson_matches_the_tabulated_values():
    low, high = pairing.clopper_pearson(5, 10)
    assert low == pytest.approx(0.1871, abs=1e-4) and high == pytest.approx(0.8129, abs=1e-4)
    assert pairing.clopper_pearson(0, 20) == (0.0, pytest.approx(1 - 0.025 ** (1 / 20)))
    assert pairing.clopper_pearson(20, 20) == (pytest.approx(0.025 ** (1 / 20)), 1.0)
    assert pairing.clopper_pearson(0, 0) == (0.0, 1.0)


def test_success_difference_by_hand():
    a = np.ones(100, bool)
    b = a.copy()
    b[:5] = False  # a alone found 5 worlds
    d = pairing.success_difference(a, b)
    assert d["difference"] == pytest.approx(0.05) and (d["only_a"], d["only_b"], d["worlds"]) == (5, 0, 100)
    assert d["p_value"] == pytest.approx(2 * 0.5**5)  # McNemar's exact test: 5 of 5 discordant one way
    assert d["ci95"][0] < 0.05 < d["ci95"][1]
    # No discordant world: the interval stays open by what 100 worlds cannot rule out.
    same = pairing.success_difference(a, a)
    assert same["difference"] == 0.0 and same["p_value"] == 1.0
    q_high = pairing.clopper_pearson(0, 100, 0.975)[1]
    assert same["ci95"] == [pytest.approx(-q_high), pytest.approx(q_high)]
    with pytest.raises(ValueError, match="same"):
        pairing.paired_with({"outcome": ["found"], "steps": [1]}, {"outcome": ["found"] * 2, "steps": [1, 2]})


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.booleans()), min_size=1, max_size=300))
def test_success_difference_is_antisymmetric_and_its_interval_holds_it(pairs):
    a, b = (np.array(x, bool) for x in zip(*pairs, strict=True))
    ab, ba = pairing.success_difference(a, b), pairing.success_difference(b, a)
    assert ab["difference"] == pytest.approx(a.mean() - b.mean())
    assert ba["difference"] == pytest.approx(-ab["difference"])
    assert ba["ci95"] == [pytest.approx(-ab["ci95"][1]), pytest.approx(-ab["ci95"][0])]
    assert -1 <= ab["ci95"][0] <= ab["difference"] <= ab["ci95"][1] <= 1
    assert 0 <= ab["p_value"] <= 1


def test_step_ratio_by_hand():
    steps = np.array([10, 20, 30, 40])
    both = np.array([True, True, True, False])
    r = pairing.step_ratio(2 * steps, steps, both)
    assert r["ratio"] == pytest.approx(2.0) and r["ci95"] == [pytest.approx(2.0), pytest.approx(2.0)]
    assert r["worlds"] == 3
    mixed = pairing.step_ratio([10, 30, 30], [20, 20, 30], [True, True, True])
    assert mixed["ratio"] == pytest.approx(70 / 70)
    assert mixed["ci95"][0] < 1.0 < mixed["ci95"][1]
    assert pairing.step_ratio([1], [1], [False]) == {"ratio": None, "ci95": [None, None], "worlds": 0}


def test_found_by_by_hand():
    outcome, steps = np.array([0, 0, 2, 1]), np.array([10, 100, 1120, 5])
    f = pairing.found_by(outcome, steps, period_s=0.2, cap_steps=1120, deadlines_s=(15, 30))
    assert f["found_share"] == [0.25, 0.5]  # found at 2 s and 20 s; a timeout and a crash never
    assert f["restricted_mean_s"] == pytest.approx((2 + 20 + 224 + 224) / 4)  # misses at the cap
    named = pairing.found_by(["found", "found", "timed_out", "crashed"], steps, 0.2, 1120, (15, 30))
    assert named == f  # per_world's names read as rollout's codes


def test_the_found_curve_agrees_with_found_by_at_every_deadline():
    rng = np.random.default_rng(0)
    outcome, steps = rng.integers(0, 3, 200), rng.integers(1, 500, 200)
    seconds, share = pairing.found_curve(outcome, steps, 0.2, 500)
    deadlines = (10.0, 30.0, 60.0, 99.8)
    f = pairing.found_by(outcome, steps, 0.2, 500, deadlines)
    for d, expected in zip(deadlines, f["found_share"], strict=True):
        assert share[np.searchsorted(seconds, d + 1e-9) - 1] == pytest.approx(expected)
    assert np.all(np.diff(share) >= 0) and share[-1] == pytest.approx(np.mean(outcome == 0))


def test_per_world_names_the_outcomes_in_world_order():
    record = pairing.per_world({"outcome": np.array([2, 0, 1]), "steps": np.array([9, 4, 2]),
                                "start_distance_m": np.array([1.23456, 2.0, 3.0])})  # fmt: skip
    assert record == {"outcome": ["timed_out", "found", "crashed"], "steps": [9, 4, 2],
                      "start_distance_m": [1.235, 2.0, 3.0]}  # fmt: skip
    # With where each ended, the belief near the person (none said: None) and the world's draws.
    more = {"final_distance_m": np.array([30.123456, 1.5, 4.0]), "belief_near_person": np.array([0.25, np.nan, 1.0]),
            "conditions/detect_p0": np.float32([0.6, 0.7, 0.9])}  # fmt: skip
    record = pairing.per_world({"outcome": np.array([2, 0, 1]), "steps": np.array([9, 4, 2]),
                                "start_distance_m": np.array([1.0, 2.0, 3.0]), **more})  # fmt: skip
    assert record["final_distance_m"] == [30.1235, 1.5, 4.0] and record["belief_near_person"] == [0.25, None, 1.0]
    assert record["conditions/detect_p0"] == [0.6, 0.7, 0.9]
