"""Paired comparisons of policies flown on the same worlds, and time to find as search and rescue reads it.

Pure NumPy and SciPy on the per-world records of ``heldout.rollout``
(``outcome`` 0 found, 1 crashed, 2 timed out; ``steps``), world by world in
the same order for every policy:

* ``success_difference``: the difference of two success rates on the same
  worlds, with an exact paired interval and McNemar's exact test.  Only the
  worlds one policy found and the other did not (the discordant pairs) tell
  the two apart.  The difference is q (2p - 1), q the share of the N worlds
  that are discordant and p the share of those that the first policy alone
  found.  Each gets an exact (Clopper-Pearson) interval at 97.5%, so both
  hold at once with at least 95% (Bonferroni), and the interval of the
  difference is its range over them: unlike the interval given the
  discordant count, it does not shrink to a point when no world is
  discordant (100 worlds all found by both still leave about +-0.043).
* ``step_ratio``: the ratio of the mean steps of two policies on the worlds
  both found, with a percentile bootstrap interval over those worlds.
* ``found_by``: the share of worlds found within each deadline, and the
  restricted mean time to find (a miss counted at the episode's cap).
"""

from __future__ import annotations

import numpy as np
from scipy import stats

#: The names of ``rollout``'s outcome codes, in eval.json's per-world records.
OUTCOME_NAMES = ("found", "crashed", "timed_out")
#: Bootstrap resamples of ``step_ratio`` and the seed they are drawn with (so a report is reproducible).
BOOTSTRAP_RESAMPLES = 4000
BOOTSTRAP_SEED = 0


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval of a binomial proportion, ``k`` of ``n``."""
    if n == 0:
        return (0.0, 1.0)
    alpha = 1 - level
    low = 0.0 if k == 0 else float(stats.beta.ppf(alpha / 2, k, n - k + 1))
    high = 1.0 if k == n else float(stats.beta.ppf(1 - alpha / 2, k + 1, n - k))
    return (low, high)


def success_difference(found_a, found_b, level: float = 0.95) -> dict:
    """``a``'s success rate minus ``b``'s on the same worlds, with an exact paired interval.

    Args:
      found_a, found_b: (worlds,) booleans, world by world in the same order.

    Returns:
      ``difference``, its ``ci95`` (at ``level``), ``only_a`` and ``only_b``
      (the discordant worlds) and McNemar's exact two-sided ``p_value``.
    """
    a, b = np.asarray(found_a, bool), np.asarray(found_b, bool)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired outcomes must be two vectors of one length, got {a.shape} and {b.shape}")
    worlds = a.size
    only_a, only_b = int(np.sum(a & ~b)), int(np.sum(~a & b))
    discordant = only_a + only_b
    each = 1 - (1 - level) / 2  # two intervals, Bonferroni
    q_low, q_high = clopper_pearson(discordant, worlds, each)
    p_low, p_high = clopper_pearson(only_a, discordant, each)
    low, high = 2 * p_low - 1, 2 * p_high - 1  # the difference per discordant world
    ci = [(q_high if low < 0 else q_low) * low, (q_high if high > 0 else q_low) * high]
    if discordant:
        p_value = min(1.0, 2 * float(stats.binom.cdf(min(only_a, only_b), discordant, 0.5)))
    else:
        p_value = 1.0
    return {
        "difference": (only_a - only_b) / worlds if worlds else 0.0,
        "ci95": ci,
        "only_a": only_a,
        "only_b": only_b,
        "worlds": worlds,
        "p_value": p_value,
    }


def step_ratio(steps_a, steps_b, both_found, level: float = 0.95) -> dict:
    """Mean steps of ``a`` over mean steps of ``b`` on the worlds both found, with a bootstrap interval.

    The worlds both found are resampled with replacement (``BOOTSTRAP_RESAMPLES``
    times, seeded), and the interval is the percentile one.  ``ratio`` is None
    where no world was found by both.
    """
    found = np.asarray(both_found, bool)
    a = np.asarray(steps_a, np.float64)[found]
    b = np.asarray(steps_b, np.float64)[found]
    if a.size == 0:
        return {"ratio": None, "ci95": [None, None], "worlds": 0}
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    picks = rng.integers(0, a.size, size=(BOOTSTRAP_RESAMPLES, a.size))
    ratios = a[picks].sum(axis=1) / np.maximum(b[picks].sum(axis=1), 1e-12)
    tail = (1 - level) / 2 * 100
    low, high = np.percentile(ratios, [tail, 100 - tail])
    return {"ratio": float(a.sum() / max(b.sum(), 1e-12)), "ci95": [float(low), float(high)], "worlds": int(a.size)}


def found_by(outcome, steps, period_s: float, cap_steps: int, deadlines_s) -> dict:
    """The share of worlds found within each deadline, and the restricted mean time to find.

    Args:
      outcome, steps: (worlds,) per-world records: ``rollout``'s codes or ``per_world``'s names.
      period_s: seconds per step (the control period).
      cap_steps: the episode's cap; a world not found counts as found at it,
        so the mean is over every world, misses included.
      deadlines_s: the deadlines, seconds.
    """
    found = _found(outcome)
    seconds = np.asarray(steps, np.float64) * period_s
    restricted = np.where(found, np.minimum(seconds, cap_steps * period_s), cap_steps * period_s)
    return {
        "deadlines_s": [float(d) for d in deadlines_s],
        "found_share": [float(np.mean(found & (seconds <= d))) for d in deadlines_s],
        "restricted_mean_s": float(restricted.mean()) if restricted.size else None,
        "cap_s": cap_steps * period_s,
    }


def found_curve(outcome, steps, period_s: float, cap_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(seconds, share of worlds found by then) at every step up to the cap: the found-by-t curve."""
    found_at = np.where(_found(outcome), np.asarray(steps), cap_steps + 1)
    t = np.arange(cap_steps + 1)
    share = np.searchsorted(np.sort(found_at), t, side="right") / max(found_at.size, 1)
    return t * period_s, share


def _found(outcome) -> np.ndarray:
    """Which worlds were found, from ``rollout``'s outcome codes or ``per_world``'s names."""
    outcome = np.asarray(outcome)
    return outcome == (OUTCOME_NAMES[0] if outcome.dtype.kind in "UO" else 0)


def per_world(result: dict) -> dict:
    """The records eval.json keeps of every world, in world order: ``outcome`` (by name), ``steps``, the
    episode's step limit ``cap``, ``start_distance_m``, where it ended ``final_distance_m`` from the person
    with ``belief_near_person`` of its belief near them (None for a policy that says no belief), and the
    world's draw of each range field (``conditions/<field>``), so that where searches are given up can be
    read by condition."""

    def rounded(values):
        return [None if np.isnan(v) else round(float(v), 4) for v in np.asarray(values, np.float64)]

    records = {
        "outcome": [OUTCOME_NAMES[int(o)] for o in np.asarray(result["outcome"])],
        "steps": [int(s) for s in np.asarray(result["steps"])],
        "start_distance_m": [round(float(d), 3) for d in np.asarray(result["start_distance_m"])],
    }
    if "cap" in result:
        records["cap"] = [int(c) for c in np.asarray(result["cap"])]
    more = ["final_distance_m", "belief_near_person", *sorted(k for k in result if k.startswith("conditions/"))]
    return records | {name: rounded(result[name]) for name in more if name in result}


def paired_with(reference: dict, other: dict) -> dict:
    """``other`` against ``reference`` on the same worlds (the ``per_world`` records of each).

    ``success_difference`` is other's success minus the reference's;
    ``step_ratio`` is other's steps over the reference's on the worlds both found.
    """
    if len(reference["outcome"]) != len(other["outcome"]):
        raise ValueError("paired policies must have flown the same worlds")
    ref_found, other_found = _found(reference["outcome"]), _found(other["outcome"])
    return {
        "success_difference": success_difference(other_found, ref_found),
        "step_ratio": step_ratio(other["steps"], reference["steps"], ref_found & other_found),
    }
