"""agents.baselines: the classical searchers' own logic, and the gradient searcher on held-out worlds."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax import observation
from sourceseek_jax.actions import HORIZONTAL
from sourceseek_jax.agents.baselines import gradient_policy
from sourceseek_jax.config import EnvConfig
from sourceseek_jax.evaluate import evaluate_policies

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
    memory = policy.init(jax.random.key(0))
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


@pytest.mark.float_sensitive
def test_gradient_finds_the_source_without_trees_in_90_percent_of_held_out_worlds():
    row = evaluate_policies(CFG, {"gradient": gradient_policy(CFG)}, 200, eval_seed=0)["gradient"]
    assert row["success_rate"] >= 0.90, row
