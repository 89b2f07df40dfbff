"""Held-out worlds: the splits, one greedy rollout per world, and the summary rows.

Worlds come in three disjoint key domains: training worlds from
``key(seed)``; held-out worlds from ``fold_in(key(eval_seed), domain)``, one
domain for the ``val`` split (for tuning, and training's learning curve) and
another for ``test`` (for the figures that are reported).  A test checks that
no reset key is shared.  ``evaluate`` (the command) and ``training`` (the
learning curve) both fly worlds through here.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from sourceseek_jax import hostdevices, observation, pairing
from sourceseek_jax.agents.policy import FunctionPolicy, Policy, what_it_believes, what_it_sees
from sourceseek_jax.config import DETECTION_FIELDS, RANGE_FIELDS, EnvConfig
from sourceseek_jax.env import RESET_STREAMS, SourceSeekEnv

#: The key domain of each held-out split.  ``val`` holds the worlds the presets
#: were tuned on; ``test`` worlds are for the figures that are reported.
SPLITS = {"val": 0x5EED_E7A1 % (2**31), "test": 0x7E57_0B5D % (2**31)}
OUTCOMES = ("success", "collision", "timeout")
#: Equal-width bins of each varied range field in ``summarize``'s ``by_condition``.
CONDITION_BINS = 3


def eval_keys(split: str, eval_seed: int, episodes: int) -> jax.Array:
    """Reset keys of the held-out worlds of ``split`` (``val`` or ``test``)."""
    return jax.random.split(jax.random.fold_in(jax.random.key(eval_seed), SPLITS[split]), episodes)


def policy_streams(key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The policy's two streams in the world of reset ``key``: its actions' and its memory's, split from
    ``key`` past the world's own (``env.RESET_STREAMS``), so no draw of the policy is one of the world's."""
    keys = jax.random.split(key, len(RESET_STREAMS) + 2)
    return keys[-2], keys[-1]


#: ``belief_near_person``'s reach around the person, m.
NEAR_PERSON_M = 10.0


def belief_near_person(policy: Policy, memory, states) -> jax.Array:
    """(worlds,) the weight the policy's belief (``what_it_believes``) puts within ``NEAR_PERSON_M`` of where
    the person is in ``states``: near 1 where the filter holds them, near 0 where it lost them; NaN for a
    policy that says no belief."""
    seen = jax.vmap(lambda m, s: what_it_believes(policy, m, s))(memory, states)
    if seen is None:
        return jnp.full(states.step_count.shape, jnp.nan)
    particles, weights = seen
    near = jnp.linalg.norm(particles - states.source_pos[:, None, :2], axis=-1) < NEAR_PERSON_M
    held = jnp.sum(weights, axis=-1) > 0  # a policy among several that says none has weights 0 (``_switched``)
    return jnp.where(held, jnp.sum(jnp.where(near, weights, 0.0), axis=-1), jnp.nan)


def rollout(
    env: SourceSeekEnv, policy: Policy, keys: jax.Array, record_path: bool = False, record_belief: bool = False
):
    """Flies one episode in each world (no auto-reset) until all have ended.

    Returns:
      Dict of per-world arrays: ``outcome`` (0 success, 1 collision, 2 timeout),
      ``steps``, the episode's step limit ``cap``, ``path_length_m``, ``start_distance_m``, at the end the distance to
      the person (``final_distance_m``) and the belief's weight near them
      (``belief_near_person``), the world's draw of
      each range field (``conditions/<field>``); with ``record_path``
      also, for the reset and every step (T = max_episode_steps + 1),
      ``positions`` (T, worlds, 3) and ``attitude`` (T, worlds, 4, the
      drone's quaternion), ``source`` (T, worlds, 3) and ``signal`` (T,
      worlds, the reading), all NaN after a world's end; with ``record_belief``
      too, where the policy says what it believes (``policy.Believes``),
      ``belief_particles`` (T, worlds, N, 2) and ``belief_weights`` (T,
      worlds, N): at each step the belief it chose that step's action by
      (NaN at the last record, after the last step, and after a world's end).
    """
    if record_belief and not record_path:
        raise ValueError("rollout: record_belief needs record_path")
    n = keys.shape[0]
    max_steps = env.config.max_episode_steps
    states = jax.vmap(env.reset)(keys)
    policy_keys, memory_keys = jax.vmap(policy_streams)(keys)
    memory = jax.vmap(policy.init)(memory_keys)

    def per_world(done, x):
        """``done`` (worlds,) shaped to select along ``x``'s leading world axis."""
        return done.reshape(done.shape + (1,) * (x.ndim - 1))

    def keep(done):
        return lambda new, old: jnp.where(per_world(done, new), old, new)

    def advance(states, memory, done, t):
        act_keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(policy_keys, t)
        actions, new_memory = jax.vmap(policy.act)(memory, what_it_sees(policy, states), act_keys)
        stepped = jax.vmap(env.step)(states, actions)
        new_states = jax.tree.map(keep(done), stepped, states)
        new_memory = jax.tree.map(keep(done), new_memory, memory)
        return new_states, new_memory, done | stepped.terminated | stepped.truncated

    def belief_trace(memory, states, done):
        """What the policy believed when it chose in ``states`` (its ``memory`` after choosing), NaN where done;
        () where it says nothing."""
        seen = jax.vmap(lambda m, s: what_it_believes(policy, m, s))(memory, states)
        return () if seen is None else tuple(jnp.where(per_world(done, x), jnp.nan, x) for x in seen)

    start = {"start_distance_m": jnp.linalg.norm(states.start_pos - states.source_pos, axis=-1)}
    if record_path:

        def trace(states, done):
            signal = states.obs[:, observation.layout(env.config)["signal"]][:, 0]
            seen = (states.data.qpos[:, :3], states.data.qpos[:, 3:7], states.source_pos, signal)
            return tuple(jnp.where(per_world(done, x), jnp.nan, x) for x in seen)

        def body(carry, t):
            states, memory, done = carry
            new_states, memory, done_next = advance(states, memory, done, t)
            beliefs = belief_trace(memory, states, done) if record_belief else ()
            return (new_states, memory, done_next), (trace(new_states, done), beliefs)

        first = trace(states, jnp.zeros(n, bool))
        (states, memory, _), (steps, beliefs) = jax.lax.scan(
            body, (states, memory, jnp.zeros(n, bool)), jnp.arange(max_steps)
        )
        recorded = [jnp.concatenate([a[None], b], axis=0) for a, b in zip(first, steps, strict=True)]
        # The belief each step chose by, and none after the last step (the records' last row).
        beliefs = [jnp.concatenate([b, jnp.full_like(b[:1], jnp.nan)], axis=0) for b in beliefs]
    else:

        def cond(carry):
            _, _, done, t = carry
            return (t < max_steps) & ~jnp.all(done)

        def body(carry):
            states, memory, done, t = carry
            states, memory, done = advance(states, memory, done, t)
            return states, memory, done, t + 1

        states, memory, _, _ = jax.lax.while_loop(cond, body, (states, memory, jnp.zeros(n, bool), jnp.int32(0)))
    m = states.metrics
    outcome = jnp.where(m["success"] > 0, 0, jnp.where(states.terminated, 1, 2))
    out = {
        "outcome": outcome,
        "steps": states.step_count,
        "cap": states.max_steps,
        "path_length_m": states.path_length_m,
        "hit_trunk": m["hit_trunk"],
        "hit_ground": m["hit_ground"],
        "out_of_arena": m["out_of_arena"],
        **start,
        "final_distance_m": states.distance_m,
        "belief_near_person": belief_near_person(policy, memory, states),
    }
    drawn = {k: getattr(states.conditions, k) for k in RANGE_FIELDS + DETECTION_FIELDS}
    out.update({f"conditions/{k}": v for k, v in drawn.items() if v is not None})
    if record_path:
        out.update(zip(("positions", "attitude", "source", "signal"), recorded, strict=True))
        if beliefs:
            out.update(zip(("belief_particles", "belief_weights"), beliefs, strict=True))
    return out


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a binomial rate."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(result: dict) -> dict:
    """The table row of one policy: rates with 95% CIs, steps and path efficiency."""
    outcome = np.asarray(result["outcome"])
    n = int(outcome.size)
    row: dict = {"episodes": n}
    for code, name in enumerate(OUTCOMES):
        count = int(np.sum(outcome == code))
        row[f"{name}_rate"] = count / n if n else 0.0
        row[f"{name}_rate_ci95"] = list(wilson_interval(count, n))
    won = outcome == 0
    steps = np.asarray(result["steps"])[won]
    row["mean_steps_to_source"] = float(steps.mean()) if steps.size else None
    row["median_steps_to_source"] = float(np.median(steps)) if steps.size else None
    path = np.asarray(result["path_length_m"])[won]
    straight = np.asarray(result["start_distance_m"])[won]
    row["path_efficiency"] = float(np.mean(straight / np.maximum(path, 1e-9))) if path.size else None
    crashed = outcome == 1
    row["collisions_by_cause"] = {
        k: int(np.sum(np.asarray(result[k])[crashed] > 0)) for k in ("hit_trunk", "hit_ground", "out_of_arena")
    }
    row["by_condition"] = by_condition(result)
    row["per_world"] = pairing.per_world(result)
    return row


def equal_bins(values: np.ndarray, bins: int = CONDITION_BINS) -> tuple[np.ndarray, np.ndarray]:
    """``bins`` equal-width bins over ``values``' range: the (bins + 1,) edges, and each value's bin."""
    edges = np.linspace(values.min(), values.max(), bins + 1)
    return edges, np.clip(np.searchsorted(edges, values, side="right") - 1, 0, bins - 1)


def by_condition(result: dict) -> dict:
    """Success and collision rates in equal-width bins of each range field the worlds drew differently.

    Returns:
      ``{field: [{"low", "high", "episodes", "success_rate", "collision_rate"}, ...]}``,
      empty when every field was pinned.
    """
    outcome = np.asarray(result["outcome"])
    out = {}
    for field in RANGE_FIELDS + DETECTION_FIELDS:
        values = np.asarray(result.get(f"conditions/{field}", []), np.float64)
        if values.size == 0 or values.min() == values.max():
            continue
        edges, which = equal_bins(values)
        out[field] = [
            {
                "low": float(edges[b]),
                "high": float(edges[b + 1]),
                "episodes": int(np.sum(which == b)),
                "success_rate": float(np.mean(outcome[which == b] == 0)) if np.any(which == b) else None,
                "collision_rate": float(np.mean(outcome[which == b] == 1)) if np.any(which == b) else None,
            }
            for b in range(CONDITION_BINS)
        ]
    return out


def evaluate_policies(
    env_config: EnvConfig,
    policies: dict[str, Policy],
    episodes: int,
    eval_seed: int = 0,
    split: str = "val",
    task: EnvConfig | None = None,
    compiler_options: dict | None = None,
    progress: str | None = None,
) -> dict:
    """Summaries of every policy on the same held-out worlds (``episodes`` of ``split``).

    ``task`` is the task the drone was built for (``SourceSeekEnv``'s): its
    onboard filter assumes that task's ranges in worlds of ``env_config``.
    ``compiler_options`` and ``progress`` as ``fly_all``'s.
    """
    env = SourceSeekEnv(env_config, task)
    keys = eval_keys(split, eval_seed, episodes)
    results = fly_all(env, policies, keys, compiler_options=compiler_options, progress=progress)
    return {name: summarize(result) for name, result in results.items()}


def fly_all(
    env: SourceSeekEnv,
    policies: dict[str, Policy],
    keys: jax.Array,
    record_path: bool = False,
    compiler_options: dict | None = None,
    progress: str | None = None,
    record_belief: bool = False,
) -> dict:
    """``rollout`` of every policy in the worlds of ``keys``, fetched to the host, by name (``record_path``
    and ``record_belief`` as ``rollout``'s; the beliefs padded to the most particles any policy keeps).

    With ``progress`` (its label), a progress bar on stderr counts the policies
    flown; the first one waits for the compile.

    Every policy shares one compiled rollout: the policy is picked by an index
    (``lax.switch``) and the memory carried is every policy's own, side by side,
    so the world's step, most of the program, compiles once however many
    policies fly.  It compiles with ``compiler_options``, by default those
    training's validation compiles with (``hostdevices.compiler_options``), so
    ``evaluate --split val`` flies the learning curve's program.
    """
    names = list(policies)
    options = hostdevices.compiler_options() if compiler_options is None else compiler_options

    def fly(keys, index):
        return rollout(env, _switched([policies[n] for n in names], index), keys, record_path, record_belief)

    run = jax.jit(fly, compiler_options=options or None)
    out = {}
    with tqdm(total=len(names), desc=progress, unit="policy", disable=progress is None, dynamic_ncols=True) as bar:
        for i, name in enumerate(names):
            bar.set_postfix_str(name)
            out[name] = jax.device_get(run(keys, jnp.int32(i)))
            bar.update(1)
    return out


def _switched(policies: list[Policy], index: jax.Array) -> FunctionPolicy:
    """One policy that acts as ``policies[index]``; its memory holds each policy's, in order."""

    def branch(i: int, p: Policy):
        def run(memories, state, key):
            action, memory = p.act(memories[i], what_it_sees(p, state), key)
            return jnp.asarray(action, jnp.int32), (*memories[:i], memory, *memories[i + 1 :])

        return run

    def act(memories, state, key):
        return jax.lax.switch(index, [branch(i, p) for i, p in enumerate(policies)], memories, state, key)

    def believes(memories, state):
        """``policies[index]``'s belief, its particles padded to the most any of them keeps (NaN, weight 0);
        NaN for one that says none; None where none does."""
        views = [what_it_believes(p, memories[i], state) for i, p in enumerate(policies)]
        count = max((v[1].shape[0] for v in views if v is not None), default=0)
        if not count:
            return None

        def padded(view):
            if view is None:
                return jnp.full((count, 2), jnp.nan), jnp.zeros(count)
            particles, weights = view
            pad = count - weights.shape[0]
            return jnp.pad(particles, ((0, pad), (0, 0)), constant_values=jnp.nan), jnp.pad(weights, (0, pad))

        stacked = [jnp.stack(x) for x in zip(*(padded(v) for v in views), strict=True)]
        return tuple(x[index] for x in stacked)

    return FunctionPolicy(
        init=lambda key: tuple(p.init(key) for p in policies), act=act, privileged=True, believes=believes
    )
