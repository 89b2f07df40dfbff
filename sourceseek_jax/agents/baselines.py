"""Classical searchers to compare the agent with, as policies (``agents.policy``).

Each sees exactly the agent's observation; only the oracle is ``privileged``
and reads the source position from the world's state.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from sourceseek_jax import belief as belief_lib
from sourceseek_jax import guide, observation, steering
from sourceseek_jax.actions import HORIZONTAL, NUM_ACTIONS
from sourceseek_jax.agents.policy import FunctionPolicy, memoryless, onboard_belief
from sourceseek_jax.config import EnvConfig, spawn_bound
from sourceseek_jax.sensing import horizontal_range, signal_range


def _last_action(obs: jax.Array, config: EnvConfig) -> jax.Array:
    """The previous action, or -1 at the start of an episode."""
    one_hot = obs[observation.layout(config)["action_history"]][:NUM_ACTIONS]
    return jnp.where(one_hot.sum() > 0, jnp.argmax(one_hot), -1)


def horizontal_clearance(obs: jax.Array, config: EnvConfig) -> jax.Array:
    """(4,) free distance (m) ahead along each horizontal action's heading (``steering.clearance_ahead``)."""
    return steering.clearance_ahead(obs[observation.layout(config)["depth"]], config)


def free_headings(obs: jax.Array, config: EnvConfig) -> jax.Array:
    """(4,) bool: the horizontal headings whose corridor is clear (``steering.free_headings``)."""
    return steering.free_headings(obs[observation.layout(config)["depth"]], config)


def random_policy(config: EnvConfig) -> FunctionPolicy:
    """A uniformly random action every step."""
    return memoryless(lambda obs, key: jax.random.randint(key, (), 0, NUM_ACTIONS))


def chemotaxis_policy(config: EnvConfig, avoid: bool = False) -> FunctionPolicy:
    """Keeps its horizontal heading while the signal rises, turns when it falls.

    With ``avoid``, a heading whose depth ray sees a trunk closer than 1.5 m is
    replaced by the clearest other one.

    Raises:
      ValueError: an observation without the previous reading (``history_length`` 0).
    """
    if not config.history_length:
        raise ValueError("chemotaxis compares the reading with the previous one: history_length must be > 0")
    lay = observation.layout(config)
    horizontal = jnp.asarray(HORIZONTAL)

    def act(obs, key):
        rising = obs[lay["signal"]][0] > obs[lay["signal_history"]][0]
        last = _last_action(obs, config)
        k_turn, k_pick = jax.random.split(key)
        keep = rising & (last >= 0) & jnp.isin(last, horizontal)
        # Turn: any horizontal heading but the one that just lowered the signal.
        weights = jnp.where(horizontal == last, 0.0, 1.0)
        turned = horizontal[jax.random.categorical(k_turn, jnp.log(weights))]
        action = jnp.where(keep, last, turned)
        if avoid:
            clearance = horizontal_clearance(obs, config)
            slot = jnp.argmax(horizontal == action)
            blocked = clearance[slot] < steering.CLEARANCE_M
            noise = 1e-3 * jax.random.uniform(k_pick, (4,))
            clearest = horizontal[jnp.argmax(jnp.where(horizontal == action, -1.0, clearance) + noise)]
            action = jnp.where(blocked, clearest, action)
        return action.astype(jnp.int32)

    return memoryless(act)


@struct.dataclass
class GradientMemory:
    """What the gradient searcher keeps between steps."""

    heading: jax.Array  # () int32: slot in HORIZONTAL of the leg being flown
    base: jax.Array  # () int32: heading of the first leg in a row that failed
    leg_step: jax.Array  # () int32: steps flown on this leg; -1 before the first step
    leg_start: jax.Array  # () float32: averaged log signal once the leg had settled
    failures: jax.Array  # () int32: legs in a row that did not raise the signal


#: After the n-th failed leg in a row, the heading relative to the first one that failed:
#: one side, the other side, back, and again the first.
_PROBES = (1, 3, 2, 0)


def gradient_policy(
    config: EnvConfig, leg_steps: int = 1, settle_steps: int = 2, window: int = 2, avoid: bool = True
) -> FunctionPolicy:
    """Chemotaxis done as a pattern search: fly a leg, judge it, keep or turn.

    After a turn it first flies ``settle_steps`` control steps, so the
    drone's momentum from the last leg has died down, and notes the log
    signal, averaged over its newest ``window`` readings; ``leg_steps`` steps
    later it compares the same average with that note.  A leg that raised it
    is flown on (judged again every ``leg_steps``); one that did not means the
    source's projection on this axis is behind, so it probes sideways (one
    side, then the other), then back, then the first heading again, until a
    leg raises the signal.  With ``avoid``, a step whose heading is blocked by
    a trunk (the depth ring) takes the first free heading of: the leg's, its
    two sides, its reverse, so it keeps to the signal's direction where it
    can; the leg goes on afterwards.
    """
    lay = observation.layout(config)
    horizontal = jnp.asarray(HORIZONTAL)
    probes = jnp.asarray(_PROBES)
    window = min(window, config.history_length + 1)

    def averaged_log_signal(obs):
        readings = jnp.concatenate([obs[lay["signal"]], obs[lay["signal_history"]]])[:window]
        return jnp.mean(observation.log_signal(readings))

    def init(key):
        heading = jax.random.randint(key, (), 0, 4)
        return GradientMemory(heading, heading, jnp.int32(-1), jnp.zeros(()), jnp.zeros((), jnp.int32))

    def act(memory: GradientMemory, obs, key):
        now = averaged_log_signal(obs)
        step = memory.leg_step + 1
        leg_start = jnp.where(step == settle_steps, now, memory.leg_start)
        judged = step >= settle_steps + leg_steps
        rose = now > leg_start
        kept = judged & rose
        turned = judged & ~rose
        failures = jnp.where(kept, 0, memory.failures + turned)
        base = jnp.where(turned & (memory.failures == 0), memory.heading, memory.base)
        heading = jnp.where(turned, (base + probes[(failures - 1) % 4]) % 4, memory.heading)
        memory = GradientMemory(
            heading=heading,
            base=base,
            # A kept leg needs no settling: the next leg starts from here.
            leg_step=jnp.where(kept, settle_steps, jnp.where(turned, 0, step)),
            leg_start=jnp.where(kept, now, leg_start),
            failures=failures,
        )
        slot = heading
        if avoid:
            preference = (heading + jnp.array([0, 1, 3, 2])) % 4
            free = free_headings(obs, config)[preference]
            slot = jnp.where(jnp.any(free), preference[jnp.argmax(free)], heading)
        return horizontal[slot].astype(jnp.int32), memory

    return FunctionPolicy(init=init, act=act)


def _located(pos: jax.Array, velocity: jax.Array, obs: jax.Array, config: EnvConfig):
    """The drone's horizontal position (2,) and velocity (2,), as far as the observation tells.

    With ``observe_position`` the observation holds it.  Without, a searcher
    knows where it is only by integrating the velocity it observes from the
    start (the trapezoid over the last step, from the ``velocity`` it kept
    from the previous observation).
    """
    lay = observation.layout(config)
    now = obs[lay["velocity"]][:2]
    if config.observe_position:
        return obs[lay["position"]][:2], now
    return pos + 0.5 * (velocity + now) * config.control_period_s, now


def search_bound(obs: jax.Array, config: EnvConfig) -> jax.Array | None:
    """Where the source may stand, ``[-bound, bound]^2`` in the observed position's frame; None without one."""
    if not config.observe_position:
        return None
    half = obs[observation.layout(config)["position"]][2]
    return spawn_bound(2 * half)


def _exploring(heading: jax.Array, count: jax.Array, explore_steps: int, free: jax.Array) -> jax.Array:
    """The slot to explore on before a searcher has an estimate: ``heading`` for
    ``explore_steps`` steps, then the perpendicular one (the first free one if it is blocked)."""
    slot = (heading + (count > explore_steps)) % 4
    return jnp.where(free[slot], slot, jnp.argmax(free))


def fit_source(positions: jax.Array, ranges: jax.Array, weights: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The point whose distances to ``positions`` best match ``ranges``: linear least squares.

    Each reading says |p_i - s|^2 = r_i^2; subtracting their weighted mean
    removes |s|^2 and leaves equations linear in s, -2 (p_i - p_mean) . s =
    (r_i^2 - |p_i|^2) - mean(r^2 - |p|^2).  Three readings from points not on
    one line determine s exactly.

    Args:
      positions: (K, D) where each reading was taken.
      ranges: (K,) distance each reading implies.
      weights: (K,) 1 for a reading to use, 0 for an empty slot.

    Returns:
      The estimate (D,), and whether the readings determine it (their
      positions span every direction by more than a few centimetres).
    """
    w = weights / jnp.maximum(jnp.sum(weights), 1e-9)
    mean_p = w @ positions
    rhs = ranges**2 - jnp.sum(positions**2, axis=-1)
    a = -2.0 * (positions - mean_p)
    b = rhs - w @ rhs
    normal = (a * w[:, None]).T @ a
    estimate = jnp.linalg.solve(normal + 1e-9 * jnp.eye(a.shape[-1]), (a * w[:, None]).T @ b)
    spread = jnp.linalg.eigvalsh(normal)[0]  # 4 x the least variance of the positions
    return estimate, (spread > 4 * 0.05**2) & jnp.all(jnp.isfinite(estimate))


@struct.dataclass
class RangingMemory:
    """What the ranging searcher keeps: where it has been (by dead reckoning) and what it read there."""

    pos: jax.Array  # (2,) horizontal position from the start, integrated from the velocity, m
    velocity: jax.Array  # (2,) horizontal velocity the last observation gave, m/s
    positions: jax.Array  # (K, 2) ring of past positions
    ranges: jax.Array  # (K,) horizontal range to the source each reading implies
    count: jax.Array  # () int32 readings stored so far
    heading: jax.Array  # () int32 first heading of the exploration (slot in HORIZONTAL)
    estimate: jax.Array  # (2,) the last fit that the readings determined
    fitted: jax.Array  # () bool: there has been one


def ranging_policy(config: EnvConfig, memory_size: int = 128, explore_steps: int = 3) -> FunctionPolicy:
    """Inverts the sensor model to distances and fits the source's position by least squares.

    It knows its horizontal position by integrating its observed velocity
    from the start, or from the observation where it holds one (``_located``), turns each
    reading into the horizontal distance the ideal sensor implies (its
    altitude is observed; the source's height is the task's
    ``source_height_m``), and refits the source over its last
    ``memory_size`` readings every step (``fit_source``), keeping the last
    fit the readings determined.  Until there is one it explores: ``explore_steps`` steps along one heading,
    then along the perpendicular one.  With a fit it flies the horizontal
    action that closes most of the gap to the estimate among those whose
    corridor the depth ring shows free, as the oracle does with the true
    position.
    """
    lay = observation.layout(config)
    horizontal = jnp.asarray(HORIZONTAL)

    def init(key):
        return RangingMemory(
            pos=jnp.zeros(2),
            velocity=jnp.zeros(2),
            positions=jnp.zeros((memory_size, 2)),
            ranges=jnp.zeros(memory_size),
            count=jnp.zeros((), jnp.int32),
            heading=jax.random.randint(key, (), 0, 4),
            estimate=jnp.zeros(2),
            fitted=jnp.zeros((), bool),
        )

    def act(memory: RangingMemory, obs, key):
        pos, velocity = _located(memory.pos, memory.velocity, obs, config)
        altitude = obs[lay["altitude"]][0]
        d = signal_range(obs[lay["signal"]][0], config)
        slot = memory.count % memory_size
        positions = memory.positions.at[slot].set(pos)
        ranges = memory.ranges.at[slot].set(horizontal_range(d, altitude, config))
        count = memory.count + 1
        weights = (jnp.arange(memory_size) < count).astype(jnp.float32)
        estimate, determined = fit_source(positions, ranges, weights)
        estimate = jnp.where(determined, estimate, memory.estimate)
        if (bound := search_bound(obs, config)) is not None:  # the source stands in the search area
            estimate = jnp.clip(estimate, -bound, bound)
        fitted = memory.fitted | determined
        free = free_headings(obs, config)
        toward = steering.toward(estimate - pos, free)
        explore = _exploring(memory.heading, count, explore_steps, free)
        action = horizontal[jnp.where(fitted & (count > explore_steps), toward, explore)]
        new = RangingMemory(pos, velocity, positions, ranges, count, memory.heading, estimate, fitted)
        return action.astype(jnp.int32), new

    return FunctionPolicy(init=init, act=act)


@struct.dataclass
class ParticleMemory:
    """What the particle-filter searcher keeps: where it is and its belief of where the source is."""

    pos: jax.Array  # (2,) horizontal position (dead reckoned from the start, or the observed one), m
    velocity: jax.Array  # (2,) horizontal velocity the last observation gave, m/s
    belief: belief_lib.Belief  # over the source's horizontal position, in the frame of ``pos``
    heading: jax.Array  # () int32 first heading of the exploration (slot in HORIZONTAL)


def particle_belief(memory: ParticleMemory, state) -> tuple[jax.Array, jax.Array]:
    """The particle filter searcher's belief in the world's frame (``policy.Believes``, for pictures): its
    particles, kept in the frame of its own ``pos``, placed about where the drone is in the world ``state``."""
    offset = state.data.qpos[:2] - memory.pos
    return memory.belief.particles + offset, jnp.exp(memory.belief.log_weights)


def particle_filter_policy(
    config: EnvConfig,
    num_particles: int = 512,
    explore_steps: int = 3,
    task: EnvConfig | None = None,
    info_weight: float = steering.INFO_WEIGHT,
) -> FunctionPolicy:
    """A bootstrap particle filter over the source's horizontal position; flies to the posterior mean,
    trading closing on it against readings that tell its hypotheses apart.

    Each step updates its belief with the reading (``belief.update``: the
    first reading seeds a ring of particles, later ones move them as the
    source may walk, weight them by the sensor model of the task's worst
    conditions and resample them when their effective size falls below
    half, a share drawn afresh on the reading's ring).  Its own position
    comes from dead reckoning, as the ranging searcher's, or from the
    observation where it holds one.  It explores
    along one heading and then the perpendicular one for ``explore_steps``
    steps each, and then flies the free horizontal action that best trades
    closing the gap to the posterior mean against what a reading ahead on
    that heading would tell (``steering.seeking`` with
    ``belief.probe_gains``; ``info_weight`` 0 flies straight at the mean),
    with the oracle's avoidance.  The
    particle count is fixed, so it compiles once.  Its sensor model is that
    of ``task`` (default: ``config``), the task it was built for, as the
    drone's onboard filter (``SourceSeekEnv``'s ``task``).  With detections the
    filter is the Bernoulli one (``belief``'s module doc) and the gains are infotaxis's.
    """

    def rule(belief, pos, altitude, depth, free, model):
        gains = belief_lib.probe_gains(belief, pos, altitude, model, depth)
        return steering.seeking(belief_lib.mean(belief) - pos, gains, free, info_weight)

    return filter_searcher(config, rule, num_particles, explore_steps, task)


def filter_searcher(
    config: EnvConfig, rule, num_particles: int = 512, explore_steps: int = 3, task: EnvConfig | None = None
) -> FunctionPolicy:
    """A searcher that keeps its own particle filter (``particle_filter_policy``'s) and flies the slot
    of ``HORIZONTAL`` that ``rule(belief, pos, altitude, depth_m, free, model)`` gives.

    With the range sensor it explores first, along one heading and then the perpendicular one for
    ``explore_steps`` steps each; with detections its prior covers the search area, and the rule
    chooses from the first step, holding its altitude (``steering.holding_altitude``).  Its memory is a
    ``ParticleMemory``.
    """
    lay = observation.layout(config)
    horizontal = jnp.asarray(HORIZONTAL)
    model = belief_lib.SensorModel.of(task or config)

    def init(key):
        return ParticleMemory(
            pos=jnp.zeros(2),
            velocity=jnp.zeros(2),
            belief=belief_lib.empty(num_particles),
            heading=jax.random.randint(key, (), 0, 4),
        )

    def act(memory: ParticleMemory, obs, key):
        pos, velocity = _located(memory.pos, memory.velocity, obs, config)
        altitude = obs[lay["altitude"]][0]
        bound = search_bound(obs, config)
        depth = obs[lay["depth"]] * config.depth_max_range_m if model.detects else None
        belief = belief_lib.update(memory.belief, key, pos, altitude, obs[lay["signal"]][0], model, bound, depth)
        new = ParticleMemory(pos, velocity, belief, memory.heading)

        free = free_headings(obs, config)
        chosen = rule(belief, pos, altitude, depth, free, model)
        if model.detects:
            return steering.holding_altitude(horizontal[chosen], altitude, config), new
        explore = _exploring(memory.heading, belief.count, explore_steps, free)
        slot = jnp.where(belief.count > 2 * explore_steps, chosen, explore)
        return horizontal[slot].astype(jnp.int32), new

    return FunctionPolicy(init=init, act=act, believes=particle_belief)


def infotaxis_policy(config: EnvConfig, num_particles: int = 512, task: EnvConfig | None = None) -> FunctionPolicy:
    """Infotaxis (Vergassola et al. 2007) on the Bernoulli particle filter: each step, the free heading
    whose next reading leaves the least expected entropy, finding the person counting as none
    (``belief.expected_entropies``).  Detections only."""
    if not config.detects:
        raise ValueError("infotaxis weighs detections: sensor must be detections")

    def rule(belief, pos, altitude, depth, free, model):
        gains = belief_lib.probe_gains(belief, pos, altitude, model, depth)
        return steering.infotactic(gains, free, belief_lib.mean(belief) - pos)

    return filter_searcher(config, rule, num_particles, task=task)


def space_aware_infotaxis_policy(
    config: EnvConfig, num_particles: int = 512, task: EnvConfig | None = None
) -> FunctionPolicy:
    """Space-aware infotaxis (Loisy & Eloy 2022) on the Bernoulli particle filter: the free heading
    with the least expected ``log2(D + 2^(H - 1) - 1/2)`` after the next reading
    (``belief.space_aware_values``), which weighs how far the belief's mass is beside how spread it is.
    Detections only."""
    if not config.detects:
        raise ValueError("space-aware infotaxis weighs detections: sensor must be detections")

    def rule(belief, pos, altitude, depth, free, model):
        outcomes = belief_lib.lookahead_outcomes(belief, pos, altitude, model, depth, config.step_length_m)
        values = belief_lib.space_aware_values(belief, outcomes, model)
        return steering.infotactic(belief_lib.scaled_low(values), free, belief_lib.mean(belief) - pos)

    return filter_searcher(config, rule, num_particles, task=task)


@struct.dataclass
class SweepMemory:
    """What the sweep keeps: its filter, as ``ParticleMemory``, and where it is on its lanes."""

    filter: ParticleMemory
    waypoint: jax.Array  # () int32: the lane end it flies to next
    corner: jax.Array  # (2,) the signs of the start's corner: the first lane is on its side


#: The sweep's lanes are this many mean detection lengths apart.
SWEEP_SPACING_LENGTHS = 2.0
#: The sweep flies to the filter's mean while its spread (the larger std) is below this many mean
#: detection lengths, and below half the prior's (a small area's prior is narrower than a detection's
#: pull): after a detection, until misses widen it again.
HOMING_SPREAD_LENGTHS = 1.5


def sweep_policy(config: EnvConfig, num_particles: int = 512, task: EnvConfig | None = None) -> FunctionPolicy:
    """A lawnmower sweep, the coverage a rescue team flies: parallel lanes along y, ``SWEEP_SPACING_LENGTHS``
    mean detection lengths apart, from the corner of the search area nearest the start, flown back and
    forth; after a detection its particle filter (``filter_searcher``'s) narrows, and while its spread is
    below ``HOMING_SPREAD_LENGTHS`` mean lengths (and half the prior's) it closes on the filter's mean
    as the particle filter searcher does (``steering.seeking``, with infotaxis's gains), then takes up the
    sweep again.  Detections only (they set the spacing)."""
    if not config.detects:
        raise ValueError("the sweep's lanes are set by the detection length: sensor must be detections")
    base = filter_searcher(
        config, lambda belief, pos, altitude, depth, free, model: jnp.int32(0), num_particles, task=task
    )
    lay = observation.layout(config)
    horizontal = jnp.asarray(HORIZONTAL)
    model = belief_lib.SensorModel.of(task or config)
    length = sum((task or config).detect_length_m) / 2
    spacing = SWEEP_SPACING_LENGTHS * length

    def init(key):
        return SweepMemory(base.init(key), jnp.zeros((), jnp.int32), jnp.ones(2))

    def act(memory: SweepMemory, obs, key):
        _, filtered = base.act(memory.filter, obs, key)
        pos, belief = filtered.pos, filtered.belief
        bound = search_bound(obs, config)
        corner = jnp.where(memory.filter.belief.count == 0, jnp.where(pos >= 0, 1.0, -1.0), memory.corner)
        lanes = jnp.maximum(jnp.ceil(2 * bound / spacing), 1).astype(jnp.int32)
        inset = jnp.minimum(spacing / 2, bound)

        def point(i):  # lane ends in order: lane 0 from the start's side of y to the other, lane 1 back, ...
            lane = (i // 2) % lanes
            x = jnp.maximum(bound - inset - lane * spacing, -bound)
            y = jnp.where(i % 2 == lane % 2, 1.0, -1.0) * (bound - inset)
            return corner * jnp.stack([x, y])

        reached = jnp.all(jnp.abs(point(memory.waypoint) - pos) < 1.5)
        waypoint = (memory.waypoint + reached) % (2 * lanes)
        free = free_headings(obs, config)
        prior_spread = 2 * bound / math.sqrt(12)  # the std of a uniform over the search area's side
        homing = jnp.max(belief_lib.spread(belief)) < jnp.minimum(HOMING_SPREAD_LENGTHS * length, prior_spread / 2)
        altitude = obs[lay["altitude"]][0]
        depth = obs[lay["depth"]] * config.depth_max_range_m
        gains = belief_lib.probe_gains(belief, pos, altitude, model, depth)
        homed = steering.seeking(belief_lib.mean(belief) - pos, gains, free)
        slot = jnp.where(homing, homed, steering.toward(point(waypoint) - pos, free))
        action = steering.holding_altitude(horizontal[slot], altitude, config)
        return action, SweepMemory(filtered, waypoint, corner)

    return FunctionPolicy(init=init, act=act, believes=lambda memory, state: particle_belief(memory.filter, state))


def belief_policy(config: EnvConfig) -> FunctionPolicy:
    """Flies the guide's action (``sourceseek_jax.guide``): the free horizontal action that closes most of
    the gap to the onboard filter's estimate; with ``belief_steering``, the one that trades that against
    what a reading ahead would tell.

    Memoryless: it reads the ``belief_offset`` and ``probe_gains`` terms of
    the observation (the env keeps the filter, ``belief_particles`` > 0), so
    it sees exactly what the agent sees, and avoids trunks as the oracle does.
    With ``belief_steering`` it steers as the ``particle_filter`` searcher
    does (``steering.seeking``), with the onboard filter.  Guided exploration
    (``TrainConfig.explore_guide``) takes the same action: exploration that
    searches instead of wandering.
    """
    if not config.belief_particles:
        raise ValueError("belief_policy reads the belief observation terms: belief_particles must be > 0")
    return memoryless(lambda obs, key: guide.actions(config, obs), believes=onboard_belief)


def oracle_policy(config: EnvConfig) -> FunctionPolicy:
    """Knows the source: flies the horizontal axis that closes most of the gap, with avoidance."""
    horizontal = jnp.asarray(HORIZONTAL)

    def act(state, key):
        to_source = state.source_pos[:2] - state.data.qpos[:2]
        free = free_headings(state.obs, config)
        action = horizontal[steering.toward(to_source, free)]
        if config.detects:  # as the detections searchers it is the bound of
            return steering.holding_altitude(action, state.data.qpos[2], config)
        return action

    return memoryless(act, privileged=True)


def searcher_particles(config: EnvConfig) -> int:
    """The particles of the searchers' filters in worlds of ``config``: as many as the drone's onboard filter
    (``belief_particles``), so that a searcher and the agent read filters of one size; 512 without one."""
    return config.belief_particles or 512


def baseline_policies(config: EnvConfig, task: EnvConfig | None = None) -> dict[str, FunctionPolicy]:
    """Every classical searcher, by name, for worlds of ``config``; those that model the
    sensor assume ``task``'s ranges (default: ``config``'s), as ``SourceSeekEnv`` does, and keep a filter
    of the onboard one's size (``searcher_particles``).
    ``belief`` only where the drone keeps an onboard filter (``belief_particles`` > 0); the chemotaxis
    searchers, which compare the reading with the previous one in the observation, only where it holds
    one (``history_length`` > 0).  With detections, infotaxis, space-aware infotaxis and the sweep in place
    of the searchers that follow or invert the range signal (chemotaxis, gradient, ranging)."""
    remembers = config.history_length > 0
    detects = config.detects
    ranges = not detects  # the searchers that follow or invert the range signal
    n = searcher_particles(config)
    policies = {
        "random": random_policy(config),
        "chemotaxis": chemotaxis_policy(config) if remembers and ranges else None,
        "chemotaxis_avoid": chemotaxis_policy(config, avoid=True) if remembers and ranges else None,
        "gradient": gradient_policy(config) if ranges else None,
        "ranging": ranging_policy(config) if ranges else None,
        "particle_filter": particle_filter_policy(config, n, task=task),
        "infotaxis": infotaxis_policy(config, n, task=task) if detects else None,
        "space_aware_infotaxis": space_aware_infotaxis_policy(config, n, task=task) if detects else None,
        "sweep": sweep_policy(config, n, task=task) if detects else None,
        "belief": belief_policy(config) if config.belief_particles else None,
        "oracle": oracle_policy(config),
    }
    return {name: policy for name, policy in policies.items() if policy is not None}
