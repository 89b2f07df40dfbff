"""Classical searchers to compare the agent with, as policies (``agents.policy``).

Each sees exactly the agent's observation; only the oracle is ``privileged``
and reads the source position from the world's state.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from sourceseek_jax import observation
from sourceseek_jax.actions import DIRECTIONS, HORIZONTAL, HORIZONTAL_HALF_TURNS, NUM_ACTIONS
from sourceseek_jax.agents.policy import FunctionPolicy, memoryless
from sourceseek_jax.config import EnvConfig
from sourceseek_jax.sensing import signal_strength

#: A heading whose corridor is free for less than this is blocked, m.
_CLEARANCE_M = 1.5
#: Half width of the corridor a heading needs beyond the drone's radius, m.
_CORRIDOR_MARGIN_M = 0.45


def _last_action(obs: jax.Array, config: EnvConfig) -> jax.Array:
    """The previous action, or -1 at the start of an episode."""
    one_hot = obs[observation.layout(config)["action_history"]][:NUM_ACTIONS]
    return jnp.where(one_hot.sum() > 0, jnp.argmax(one_hot), -1)


def horizontal_clearance(obs: jax.Array, config: EnvConfig) -> jax.Array:
    """(4,) free distance (m) ahead along each horizontal action's heading, for a drone-wide corridor.

    Every depth-ring hit at the middle elevation whose lateral offset from the
    heading is within the corridor's half width (drone radius + 0.45 m) blocks
    it at its forward distance.
    """
    depth = obs[observation.layout(config)["depth"]].reshape(config.depth_azimuths, config.depth_elevations)
    ring = depth[:, config.depth_elevations // 2] * config.depth_max_range_m  # (A,)
    azimuth = 2 * jnp.pi * jnp.arange(config.depth_azimuths) / config.depth_azimuths
    heading = jnp.asarray(HORIZONTAL_HALF_TURNS) * jnp.pi
    rel = azimuth[None, :] - heading[:, None]  # (4, A)
    forward = ring[None, :] * jnp.cos(rel)
    lateral = jnp.abs(ring[None, :] * jnp.sin(rel))
    hit = ring[None, :] < config.depth_max_range_m
    blocks = hit & (forward > 0) & (lateral < config.drone_radius_m + _CORRIDOR_MARGIN_M)
    return jnp.min(jnp.where(blocks, forward, config.depth_max_range_m), axis=-1)


def random_policy(config: EnvConfig) -> FunctionPolicy:
    """A uniformly random action every step."""
    return memoryless(lambda obs, key: jax.random.randint(key, (), 0, NUM_ACTIONS))


def chemotaxis_policy(config: EnvConfig, avoid: bool = False) -> FunctionPolicy:
    """Keeps its horizontal heading while the signal rises, turns when it falls.

    With ``avoid``, a heading whose depth ray sees a trunk closer than 1.5 m is
    replaced by the clearest other one.
    """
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
            blocked = clearance[slot] < _CLEARANCE_M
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
            free = horizontal_clearance(obs, config)[preference] >= _CLEARANCE_M
            slot = jnp.where(jnp.any(free), preference[jnp.argmax(free)], heading)
        return horizontal[slot].astype(jnp.int32), memory

    return FunctionPolicy(init=init, act=act)


def _toward(offset: jax.Array, free: jax.Array) -> jax.Array:
    """The slot of the horizontal action that closes most of ``offset`` (2,), among the ``free`` (4,) ones if any."""
    progress = jnp.asarray(DIRECTIONS)[HORIZONTAL][:, :2] @ offset
    return jnp.argmax(jnp.where(free, progress, progress - 1e6))


def _dead_reckoned(pos: jax.Array, velocity: jax.Array, obs: jax.Array, config: EnvConfig):
    """The horizontal position from the start (2,), integrated from the observed velocity, and that velocity (2,).

    The observation holds no position: a searcher knows where it is only by
    integrating the velocity it observes (the trapezoid over the last step,
    from the ``velocity`` it kept from the previous observation).
    """
    now = obs[observation.layout(config)["velocity"]][:2]
    return pos + 0.5 * (velocity + now) * config.control_period_s, now


def _horizontal_range(distance: jax.Array, altitude: jax.Array, config: EnvConfig) -> jax.Array:
    """The horizontal part of a drone-to-source ``distance`` at ``altitude`` (the source at ``source_height_m``)."""
    return jnp.sqrt(jnp.maximum(distance**2 - (altitude - config.source_height_m) ** 2, 0.0))


def _exploring(heading: jax.Array, count: jax.Array, explore_steps: int, free: jax.Array) -> jax.Array:
    """The slot to explore on before a searcher has an estimate: ``heading`` for
    ``explore_steps`` steps, then the perpendicular one (the first free one if it is blocked)."""
    slot = (heading + (count > explore_steps)) % 4
    return jnp.where(free[slot], slot, jnp.argmax(free))


def signal_range(signal: jax.Array, config: EnvConfig) -> jax.Array:
    """The distance the ideal sensor's reading implies: S = 1 / (a2 d + c) solved for d (>= 0)."""
    return jnp.maximum((1.0 / jnp.maximum(signal, 1e-9) - config.signal_offset) / config.signal_gain, 0.0)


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

    It knows its horizontal position only by integrating its observed
    velocity from the start (the observation holds no position), turns each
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
        pos, velocity = _dead_reckoned(memory.pos, memory.velocity, obs, config)
        altitude = obs[lay["altitude"]][0]
        d = signal_range(obs[lay["signal"]][0], config)
        horizontal_range = _horizontal_range(d, altitude, config)
        slot = memory.count % memory_size
        positions = memory.positions.at[slot].set(pos)
        ranges = memory.ranges.at[slot].set(horizontal_range)
        count = memory.count + 1
        weights = (jnp.arange(memory_size) < count).astype(jnp.float32)
        estimate, determined = fit_source(positions, ranges, weights)
        estimate = jnp.where(determined, estimate, memory.estimate)
        fitted = memory.fitted | determined
        free = horizontal_clearance(obs, config) >= _CLEARANCE_M
        toward = _toward(estimate - pos, free)
        explore = _exploring(memory.heading, count, explore_steps, free)
        action = horizontal[jnp.where(fitted & (count > explore_steps), toward, explore)]
        new = RangingMemory(pos, velocity, positions, ranges, count, memory.heading, estimate, fitted)
        return action.astype(jnp.int32), new

    return FunctionPolicy(init=init, act=act)


#: Least std of the log-signal residual the particle filter assumes: it also
#: absorbs the dead-reckoning and altitude errors, and keeps the weights of an
#: ideal sensor from collapsing onto a single particle.
_PF_NOISE_FLOOR = 0.03
#: With attenuation < 1: the share of readings the filter assumes trunks dimmed,
#: and the most trunks it assumes on one line of sight.
_PF_OCCLUDED_SHARE = 0.3
_PF_MOST_OCCLUDERS = 3
#: Most std of the jitter after resampling, m: below the particles' spacing on the
#: first reading's ring (2 pi 30 m / 512), so a wide belief does not diffuse.
_PF_MOST_JITTER_M = 0.2


def sensor_log_likelihood(log_signal: jax.Array, predicted: jax.Array, noise_std, attenuation) -> jax.Array:
    """log p(reading | source), in log-signal space, as the particle filter models the sensor.

    The reading is the clean signal times ``attenuation ** k`` (k trunks on
    the line of sight) times ``1 + noise`` (std ``noise_std``), so its log is
    ``predicted + k log(attenuation) + noise``.  The filter does not know k:
    with ``attenuation`` < 1 a reading is, with probability 0.3, dimmed by a
    uniform amount in ``[0, 3 |log(attenuation)|]``; otherwise only noisy.

    Args:
      log_signal: () the log of the reading.
      predicted: (...) the log of the clean signal for each hypothesis of the source.
      noise_std: std of the log residual (a float or a () array).
      attenuation: the signal factor per trunk; 1 means trunks do not dim it.

    Returns:
      (...) log-likelihoods, normalized over the reading.
    """
    residual = log_signal - predicted
    noisy = jax.scipy.stats.norm.logpdf(residual, scale=noise_std)
    if attenuation >= 1.0:
        return noisy
    # A dimmed reading: residual = -u + noise, u uniform on [0, span].
    span = _PF_MOST_OCCLUDERS * -math.log(attenuation)
    cdf = jax.scipy.stats.norm.cdf
    dimmed = jnp.log(jnp.maximum(cdf((residual + span) / noise_std) - cdf(residual / noise_std), 1e-30) / span)
    return jnp.logaddexp(jnp.log1p(-_PF_OCCLUDED_SHARE) + noisy, jnp.log(_PF_OCCLUDED_SHARE) + dimmed)


def _systematic_resample(key: jax.Array, log_weights: jax.Array) -> jax.Array:
    """Indices of N particles drawn in proportion to their weights, with one uniform offset (low variance)."""
    n = log_weights.shape[0]
    cumulative = jnp.cumsum(jax.nn.softmax(log_weights))
    points = (jax.random.uniform(key, ()) + jnp.arange(n)) / n
    return jnp.minimum(jnp.searchsorted(cumulative, points), n - 1)


@struct.dataclass
class ParticleMemory:
    """What the particle-filter searcher keeps: where it is and its belief of where the source is."""

    pos: jax.Array  # (2,) horizontal position from the start (dead reckoning), m
    velocity: jax.Array  # (2,) horizontal velocity the last observation gave, m/s
    particles: jax.Array  # (N, 2) hypotheses of the source's horizontal position from the start, m
    log_weights: jax.Array  # (N,) normalized: logsumexp is 0
    count: jax.Array  # () int32 readings so far
    heading: jax.Array  # () int32 first heading of the exploration (slot in HORIZONTAL)


def posterior_mean(memory: ParticleMemory) -> jax.Array:
    """The particle filter's estimate of the source's horizontal position from the start, m."""
    return jnp.exp(memory.log_weights) @ memory.particles


def particle_filter_policy(config: EnvConfig, num_particles: int = 512, explore_steps: int = 3) -> FunctionPolicy:
    """A bootstrap particle filter over the source's horizontal position; flies to the posterior mean.

    The first reading seeds the particles: a ring around the drone, at the
    ranges the sensor model allows for that reading (noise and dimming drawn
    from the model).  Every later step it moves the particles as the source
    may have walked (``source_speed_mps``), weights them with
    ``sensor_log_likelihood`` (the task's noise std and attenuation, with a
    floor of 0.03 on the noise), and when the effective sample size falls
    below half resamples them (systematic) and jitters them by the kernel
    bandwidth of a regularized filter (the posterior's spread times N^-1/6),
    so an exact sensor cannot collapse them onto one point.  Its own position
    comes from dead reckoning, as the ranging searcher's.  It explores along
    one heading and then the perpendicular one for ``explore_steps`` steps
    each, and then flies the free horizontal action that closes most of the
    gap to the posterior mean, with the oracle's avoidance.  The particle
    count is fixed, so it compiles once.
    """
    lay = observation.layout(config)
    horizontal = jnp.asarray(HORIZONTAL)
    noise_std = math.hypot(config.signal_noise_std, _PF_NOISE_FLOOR)
    attenuation = config.los_attenuation
    walk_std = config.source_speed_mps * config.control_period_s
    bandwidth = num_particles ** (-1 / 6)

    def predicted_log_signal(particles, pos, altitude):
        d = jnp.sqrt(jnp.sum((particles - pos) ** 2, axis=-1) + (altitude - config.source_height_m) ** 2)
        return jnp.log(signal_strength(d, config.signal_gain, config.signal_offset))

    def seeded(key, log_signal, pos, altitude):
        k_noise, k_dim, k_which, k_angle = jax.random.split(key, 4)
        clean = log_signal - noise_std * jax.random.normal(k_noise, (num_particles,))
        if attenuation < 1.0:
            span = _PF_MOST_OCCLUDERS * -math.log(attenuation)
            dimmed = jax.random.bernoulli(k_which, _PF_OCCLUDED_SHARE, (num_particles,))
            clean = clean + dimmed * span * jax.random.uniform(k_dim, (num_particles,))
        d = signal_range(jnp.exp(clean), config)
        radius = _horizontal_range(d, altitude, config)
        angle = jax.random.uniform(k_angle, (num_particles,), maxval=2 * jnp.pi)
        return pos + radius[:, None] * jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)

    def init(key):
        return ParticleMemory(
            pos=jnp.zeros(2),
            velocity=jnp.zeros(2),
            particles=jnp.zeros((num_particles, 2)),
            log_weights=jnp.full(num_particles, -jnp.log(num_particles)),
            count=jnp.zeros((), jnp.int32),
            heading=jax.random.randint(key, (), 0, 4),
        )

    def act(memory: ParticleMemory, obs, key):
        k_seed, k_walk, k_resample, k_jitter = jax.random.split(key, 4)
        pos, velocity = _dead_reckoned(memory.pos, memory.velocity, obs, config)
        altitude = obs[lay["altitude"]][0]
        log_signal = jnp.log(jnp.maximum(obs[lay["signal"]][0], 1e-9))
        first = memory.count == 0

        particles = memory.particles
        if walk_std > 0:
            particles = particles + walk_std * jax.random.normal(k_walk, particles.shape)
        log_weights = memory.log_weights + sensor_log_likelihood(
            log_signal, predicted_log_signal(particles, pos, altitude), noise_std, attenuation
        )
        log_weights = log_weights - jax.nn.logsumexp(log_weights)
        weights = jnp.exp(log_weights)
        mean = weights @ particles
        spread = jnp.sqrt(weights @ (particles - mean) ** 2)  # (2,)
        resample = 1.0 / jnp.sum(weights**2) < num_particles / 2
        drawn = particles[_systematic_resample(k_resample, log_weights)]
        jitter = jnp.clip(bandwidth * spread, 0.02, _PF_MOST_JITTER_M) * jax.random.normal(k_jitter, particles.shape)
        particles = jnp.where(resample, drawn + jitter, particles)
        log_weights = jnp.where(resample, -jnp.log(num_particles), log_weights)

        particles = jnp.where(first, seeded(k_seed, log_signal, pos, altitude), particles)
        log_weights = jnp.where(first, -jnp.log(num_particles), log_weights)
        new = ParticleMemory(pos, velocity, particles, log_weights, memory.count + 1, memory.heading)

        free = horizontal_clearance(obs, config) >= _CLEARANCE_M
        explore = _exploring(memory.heading, new.count, explore_steps, free)
        slot = jnp.where(new.count > 2 * explore_steps, _toward(posterior_mean(new) - pos, free), explore)
        return horizontal[slot].astype(jnp.int32), new

    return FunctionPolicy(init=init, act=act)


def oracle_policy(config: EnvConfig) -> FunctionPolicy:
    """Knows the source: flies the horizontal axis that closes most of the gap, with avoidance."""
    horizontal = jnp.asarray(HORIZONTAL)

    def act(state, key):
        to_source = state.source_pos[:2] - state.data.qpos[:2]
        free = horizontal_clearance(state.obs, config) >= _CLEARANCE_M
        return horizontal[_toward(to_source, free)]

    return memoryless(act, privileged=True)


def baseline_policies(config: EnvConfig) -> dict[str, FunctionPolicy]:
    """Every classical searcher, by name."""
    return {
        "random": random_policy(config),
        "chemotaxis": chemotaxis_policy(config),
        "chemotaxis_avoid": chemotaxis_policy(config, avoid=True),
        "gradient": gradient_policy(config),
        "ranging": ranging_policy(config),
        "particle_filter": particle_filter_policy(config),
        "oracle": oracle_policy(config),
    }
