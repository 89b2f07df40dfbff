"""A particle filter over where the source is: the drone's belief from its own readings.

One home for the Bayesian estimate that both the ``particle_filter`` searcher
(``agents.baselines``) and the env's optional ``belief`` observation term use.
The filter sees only what the drone knows: where each reading was taken, what
it read, and (with a position) the search area.  It assumes the worst noise
and dimming of the task's ranges, never the world's own draw; each particle
is a hypothesis of where the person is, which way they walk and how fast
(drawn from the task's speed range), and walks as a person of the task does.

With the ``detections`` sensor (``EnvConfig.sensor``) the same filter holds a
prior over the whole search area before the first reading and weights each
reading by its Bernoulli likelihood, so that every miss is evidence too: a
particle the drone would have seen loses weight.  What it would have seen comes
from the depth ring it reads (``visible``).  Its choice of heading is then
infotaxis's (``expected_entropies``, ``probe_gains``).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from flax import struct

from sourceseek_jax.actions import DIRECTIONS, HORIZONTAL
from sourceseek_jax.config import EnvConfig, spawn_bound
from sourceseek_jax.sensing import detection_chance, horizontal_range, signal_range, signal_strength

#: Least std of the log-signal residual the filter assumes: it also absorbs
#: position and altitude errors, and keeps the weights of an ideal sensor from
#: collapsing onto a single particle.
NOISE_FLOOR = 0.03
#: With attenuation < 1: the share of readings the filter assumes trunks dimmed,
#: and the most trunks it assumes on one line of sight.  The share is above the
#: chance that a line of sight in the task's forest crosses a trunk (about 0.3 at
#: 50 m) because a trunk dims a run of readings, not one: readings the filter
#: takes as independent are not, and a heavier tail keeps a run from outvoting
#: the rest.
#: A share that follows the distance (Poisson) did worse, and so did 0.3
#: (docs/history/tuning.md).
OCCLUDED_SHARE = 0.5
MOST_OCCLUDERS = 3
#: Most std of the jitter after resampling, m: below the particles' spacing on the
#: first reading's ring (2 pi 30 m / 512), so a wide belief does not diffuse.
MOST_JITTER_M = 0.2
#: Share of the particles each resampling draws afresh on the ring the current
#: reading allows, with new headings and speeds ("sensor resetting"): a filter
#: whose hypotheses all lost the person (who turned away from every walking
#: hypothesis, or whose reading trunks dimmed) recovers within a few readings
#: instead of never.  docs/history/tuning.md has the figures.
RESEED_SHARE = 1 / 16
#: How far ahead along each horizontal heading ``probe_gains`` asks what a reading would tell, m: ten
#: control steps of flight (2 m did less on ``val`` worlds; docs/history/tuning.md).
LOOKAHEAD_M = 4.0
#: Detections: most std of the jitter after resampling, m.  A hit leaves a belief as wide as the detection
#: length (metres, not the range sensor's centimetres), which a few copies of particles cannot fill.
DETECTION_JITTER_M = 1.0
#: Detections: the points of the midpoint rule over the task's detection lengths that the likelihood
#: averages over (the world's own draw is not known).
LENGTH_POINTS = 4


def sensor_log_likelihood(log_signal: jax.Array, predicted: jax.Array, noise_std, attenuation: float) -> jax.Array:
    """log p(reading | source), in log-signal space, as the filter models the sensor.

    The reading is the clean signal times ``attenuation ** k`` (k trunks on
    the line of sight) times ``1 + noise`` (std ``noise_std``), so its log is
    ``predicted + k log(attenuation) + noise``.  The filter does not know k:
    with ``attenuation`` < 1 a reading is, with probability ``OCCLUDED_SHARE``,
    dimmed by a uniform amount in ``[0, 3 |log(attenuation)|]``; otherwise
    only noisy.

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
    span = MOST_OCCLUDERS * -math.log(attenuation)
    cdf = jax.scipy.stats.norm.cdf
    dimmed = jnp.log(jnp.maximum(cdf((residual + span) / noise_std) - cdf(residual / noise_std), 1e-30) / span)
    return jnp.logaddexp(jnp.log1p(-OCCLUDED_SHARE) + noisy, jnp.log(OCCLUDED_SHARE) + dimmed)


def systematic_resample(key: jax.Array, log_weights: jax.Array, count: int | None = None) -> jax.Array:
    """Indices of ``count`` (default N) particles drawn in proportion to their weights, with one
    uniform offset (low variance)."""
    return resample_at(jax.random.uniform(key, ()), log_weights, count)


def resample_at(offset: jax.Array, log_weights: jax.Array, count: int | None = None) -> jax.Array:
    """``systematic_resample`` with its uniform ``offset`` in [0, 1) given."""
    n = log_weights.shape[0]
    count = count or n
    cumulative = jnp.cumsum(jax.nn.softmax(log_weights))
    # Point j = (u + j) / count takes the first particle whose cumulative weight C_i reaches it: the number
    # of cumulative weights below it.  Those below point j are the i with j > count C_i - u, so one
    # histogram of floor(count C_i - u) + 1 and its running sum give every index at once: under vmap a
    # scatter and a cumsum are a third of the time of a search's gathers.
    first_point_above = jnp.floor(count * cumulative - offset).astype(jnp.int32) + 1
    below = jnp.cumsum(jnp.zeros(count + 1, jnp.int32).at[jnp.clip(first_point_above, 0, count)].add(1))[:count]
    return jnp.minimum(below, n - 1)


@dataclasses.dataclass(frozen=True)
class SensorModel:
    """What the filter assumes of the sensor and the source (Python floats, fixed at trace time)."""

    noise_std: float  # std of the log residual, with NOISE_FLOOR
    attenuation: float  # signal factor per trunk
    step_m: tuple[float, float]  # the source's least and most walk per control step, m
    config: EnvConfig  # gain, offset, the source's height and its turning; which sensor
    detect_p0: float = 0.0  # detections: the mean chance at the person
    detect_lengths_m: tuple[float, ...] = ()  # detections: the lengths whose chances the likelihood averages
    false_alarm_rate: float = 0.0  # detections: the mean chance of a false alarm

    @classmethod
    def of(cls, config: EnvConfig) -> SensorModel:
        """The worst case of the task's noise and dimming; the walk's whole speed range, one speed per particle.

        With detections, the chance of a detection averaged over the task's ranges: ``detect_p0``'s and
        ``false_alarm_rate``'s means, and the detection length's ``LENGTH_POINTS``-point midpoint rule."""
        lo, hi = config.source_speed_mps
        short, long = config.detect_length_m
        return cls(
            noise_std=math.hypot(config.signal_noise_std[1], NOISE_FLOOR),
            attenuation=config.los_attenuation[0],
            step_m=(lo * config.control_period_s, hi * config.control_period_s),
            config=config,
            detect_p0=sum(config.detect_p0) / 2,
            detect_lengths_m=tuple(short + (long - short) * (i + 0.5) / LENGTH_POINTS for i in range(LENGTH_POINTS)),
            false_alarm_rate=sum(config.false_alarm_rate) / 2,
        )

    @property
    def detects(self) -> bool:
        return self.config.detects


def visible(particles: jax.Array, pos: jax.Array, depth_m: jax.Array | None, config: EnvConfig) -> jax.Array:
    """(N,) bool: which hypotheses ``particles`` (N, 2) the drone at ``pos`` (2,) would see, as far as its
    depth ring ``depth_m`` (A E,) in metres tells: those nearer than the first trunk in their azimuth
    sector, and every one in a sector the ring sees clear (it does not know the trunks beyond its range).
    ``depth_m`` None: all."""
    if depth_m is None:
        return jnp.ones(particles.shape[:1], bool)
    azimuths = config.depth_azimuths
    ring = depth_m.reshape(azimuths, config.depth_elevations)[:, config.depth_elevations // 2]
    offset = particles - pos
    turn = jnp.arctan2(offset[:, 1], offset[:, 0]) / (2 * jnp.pi)
    sector = jnp.mod(jnp.round(turn * azimuths).astype(jnp.int32), azimuths)
    blocked_at = jnp.where(ring < config.depth_max_range_m, ring, jnp.inf)[sector]
    return jnp.linalg.norm(offset, axis=-1) < blocked_at


def hit_chances(particles: jax.Array, pos: jax.Array, altitude: jax.Array, seen: jax.Array, model: SensorModel):
    """(N,) the chance of a detection at ``pos`` (2,) and ``altitude`` were the person at each of
    ``particles`` (N, 2), where ``seen`` (N,) says they would be in sight: the model's chance averaged
    over its detection lengths, with false alarms (``sensing.detection_chance``)."""
    cfg = model.config
    d = jnp.sqrt(jnp.sum((particles - pos) ** 2, axis=-1) + (altitude - cfg.source_height_m) ** 2)
    close = model.detect_p0 * sum(jnp.exp(-d / length) for length in model.detect_lengths_m) / LENGTH_POINTS
    return detection_chance(close, seen, model.false_alarm_rate)


def detection_log_likelihood(detected: jax.Array, chance: jax.Array) -> jax.Array:
    """log p(reading | source): the Bernoulli of a reading ``detected`` (1 or 0) with ``chance`` (...)."""
    return jnp.where(detected > 0.5, jnp.log(jnp.maximum(chance, 1e-30)), jnp.log1p(-jnp.minimum(chance, 1 - 1e-7)))


def entropy_bits(weights: jax.Array) -> jax.Array:
    """(...) the entropy of the normalized ``weights`` (..., N) over the particles, bits."""
    return -jnp.sum(jax.scipy.special.xlogy(weights, weights), axis=-1) / math.log(2)


def lookahead_outcomes(
    belief: Belief, pos: jax.Array, altitude: jax.Array, model: SensorModel, depth_m: jax.Array | None, ahead_m: float
) -> dict[str, jax.Array]:
    """What the next reading could be, ``ahead_m`` along each horizontal heading (``HORIZONTAL``'s order)
    of ``pos`` (2,), as infotaxis weighs it (Vergassola et al. 2007): for each of the four positions,

    * ``found`` (4,): the belief's weight within the goal radius there, where the search ends;
    * ``hit`` (4,): the chance of a detection there, were it not found;
    * ``weights`` (4, 2, N): the belief after a miss (``[:, 0]``) and after a detection (``[:, 1]``);
    * ``ahead`` (4, 2): the positions.

    What is in sight comes from the depth ring at ``pos`` (``visible``)."""
    cfg = model.config
    ahead = pos + ahead_m * jnp.asarray(DIRECTIONS[HORIZONTAL, :2])  # (4, 2)
    weights = jnp.exp(belief.log_weights)
    seen = visible(belief.particles, pos, depth_m, cfg)

    def one(at):
        d = jnp.sqrt(jnp.sum((belief.particles - at) ** 2, axis=-1) + (altitude - cfg.source_height_m) ** 2)
        inside = d < cfg.goal_radius_m
        found = jnp.sum(jnp.where(inside, weights, 0.0))
        rest = jnp.where(inside, 0.0, weights)
        rest = rest / jnp.maximum(jnp.sum(rest), 1e-30)
        chance = hit_chances(belief.particles, at, altitude, seen, model)
        hit = rest @ chance
        after = jnp.stack([rest * (1 - chance) / jnp.maximum(1 - hit, 1e-30), rest * chance / jnp.maximum(hit, 1e-30)])
        return found, hit, after

    found, hit, after = jax.vmap(one)(ahead)
    return {"found": found, "hit": hit, "weights": after, "ahead": ahead}


def expected_entropies(outcomes: dict[str, jax.Array]) -> jax.Array:
    """(4,) infotaxis's cost of each heading: the belief's expected entropy after the next reading, bits,
    the end of the search (``found``) counting as 0: ``(1 - found) (hit H_hit + (1 - hit) H_miss)``."""
    entropy = entropy_bits(outcomes["weights"])  # (4, 2)
    expected = (1 - outcomes["hit"]) * entropy[:, 0] + outcomes["hit"] * entropy[:, 1]
    return (1 - outcomes["found"]) * expected


def space_aware_values(belief: Belief, outcomes: dict[str, jax.Array], model: SensorModel) -> jax.Array:
    """(4,) space-aware infotaxis's cost of each heading (Loisy & Eloy 2022): the expectation over the
    next reading of ``log2(D + 2^(H - 1) - 1/2)``, the end of the search counting as 0, with ``D`` the
    belief's mean Manhattan distance from the position ahead and ``H`` its entropy, both in steps of
    flight: the entropy is the particles' plus the bits of the search area's cells of one step per
    particle, so that the prior's ``2^H`` is the area's cell count."""
    cfg = model.config
    step = cfg.step_length_m
    manhattan = jnp.sum(jnp.abs(belief.particles[None] - outcomes["ahead"][:, None]), axis=-1) / step  # (4, N)
    distance = jnp.einsum("kon,kn->ko", outcomes["weights"], manhattan)  # (4, 2)
    area = (2 * spawn_bound(cfg.largest_arena_m)) ** 2
    cells_bits = math.log2(area / (step**2 * belief.particles.shape[0]))
    entropy = entropy_bits(outcomes["weights"]) + cells_bits
    value = distance + 2 ** (entropy - 1) - 0.5
    value = jnp.log2(jnp.maximum(value, 1.0))
    expected = (1 - outcomes["hit"]) * value[:, 0] + outcomes["hit"] * value[:, 1]
    return (1 - outcomes["found"]) * expected


def scaled_low(cost: jax.Array) -> jax.Array:
    """(4,) ``cost`` scaled so the least is 1 and the most 0; all 0 when they differ by less than 1e-6."""
    low, high = jnp.min(cost), jnp.max(cost)
    return jnp.where(high - low > 1e-6, (high - cost) / jnp.maximum(high - low, 1e-6), 0.0)


@struct.dataclass
class Belief:
    """Particles over the source's horizontal position, in the frame the drone's positions are given in."""

    particles: jax.Array  # (N, 2) m
    log_weights: jax.Array  # (N,) normalized: logsumexp is 0
    count: jax.Array  # () int32 readings so far
    heading: jax.Array  # (N,) each hypothesis's walking heading, radians
    step: jax.Array  # (N,) each hypothesis's walk per control step, m


def empty(num_particles: int) -> Belief:
    """A belief before the first reading (``update`` seeds it from that reading)."""
    return Belief(
        particles=jnp.zeros((num_particles, 2)),
        log_weights=jnp.full(num_particles, -jnp.log(num_particles)),
        count=jnp.zeros((), jnp.int32),
        heading=jnp.zeros(num_particles),
        step=jnp.zeros(num_particles),
    )


def mean(belief: Belief) -> jax.Array:
    """The posterior mean of the source's horizontal position (2,), m."""
    return jnp.exp(belief.log_weights) @ belief.particles


def spread(belief: Belief) -> jax.Array:
    """The posterior's std along x and y (2,), m."""
    weights = jnp.exp(belief.log_weights)
    return jnp.sqrt(weights @ (belief.particles - weights @ belief.particles) ** 2)


#: ``polar_map``'s rings: the outer edge of each, m; the last holds every hypothesis beyond 64 m.
MAP_RING_EDGES_M = (4.0, 8.0, 16.0, 32.0, 64.0, float("inf"))
#: ``polar_map``'s sectors, the first centred on +x, counter-clockwise.
MAP_SECTORS = 8
MAP_CELLS = MAP_SECTORS * len(MAP_RING_EDGES_M)


def polar_map(belief: Belief, pos: jax.Array) -> jax.Array:
    """The posterior's weight in each cell of a log-polar grid centred on ``pos`` (2,), aligned with the world.

    Sector-major (``MAP_SECTORS`` sectors of 45 degrees, the first centred on
    +x) and ring-minor (``MAP_RING_EDGES_M``: fine near the drone, where the
    choice of heading matters most, coarse far off, and the whole arena in
    it wherever the drone is).  The cells sum to 1: a map of where the
    filter's hypotheses are, not only their mean and spread.
    """
    offset = belief.particles - pos
    distance = jnp.linalg.norm(offset, axis=-1)
    turn = jnp.mod(jnp.arctan2(offset[:, 1], offset[:, 0]) / (2 * jnp.pi) + 0.5 / MAP_SECTORS, 1.0)
    sector = jnp.minimum((turn * MAP_SECTORS).astype(jnp.int32), MAP_SECTORS - 1)
    ring = jnp.searchsorted(jnp.asarray(MAP_RING_EDGES_M[:-1]), distance, side="right").astype(jnp.int32)
    cell = sector * len(MAP_RING_EDGES_M) + ring
    return jnp.zeros(MAP_CELLS).at[cell].add(jnp.exp(belief.log_weights))


def probe_gains(
    belief: Belief, pos: jax.Array, altitude: jax.Array, model: SensorModel, depth_m: jax.Array | None = None
) -> jax.Array:
    """(4,) how well a reading ``LOOKAHEAD_M`` along each horizontal heading (``HORIZONTAL``'s order)
    would tell the hypotheses apart, from 0 (the least of the four) to 1 (the most).

    With detections: infotaxis's, from 0 for the heading with the highest expected entropy after one
    step of flight (``expected_entropies``) to 1 for the lowest, with what is in sight from ``depth_m``.

    The measure is the weighted variance, over the particles, of the log
    signal each predicts there: the part of the next readings' spread that
    the belief does not yet explain.  With range alone a belief narrows along
    the line to the drone first and stays wide across it, so flying straight
    at its mean tells little about the bearing, and a heading across it tells
    more.  All four equal (a ring around the drone, one hypothesis): all 0.
    """
    cfg = model.config
    if model.detects:
        return scaled_low(
            expected_entropies(lookahead_outcomes(belief, pos, altitude, model, depth_m, cfg.step_length_m))
        )
    weights = jnp.exp(belief.log_weights)
    ahead = pos + LOOKAHEAD_M * jnp.asarray(DIRECTIONS[HORIZONTAL, :2])  # (4, 2)
    d2 = jnp.sum((belief.particles[None] - ahead[:, None]) ** 2, axis=-1) + (altitude - cfg.source_height_m) ** 2
    predicted = jnp.log(signal_strength(jnp.sqrt(d2), cfg.signal_gain, cfg.signal_offset))  # (4, N)
    centred = predicted - (predicted @ weights)[:, None]
    variance = centred**2 @ weights
    low, high = jnp.min(variance), jnp.max(variance)
    # Below a (1e-3)^2 difference in log signal, far under any sensor's noise, the headings tell the same:
    # scaling rounding errors up to [0, 1] would steer by them.
    return jnp.where(high - low > 1e-6, (variance - low) / jnp.maximum(high - low, 1e-6), 0.0)


def update(
    belief: Belief,
    key: jax.Array,
    pos: jax.Array,
    altitude: jax.Array,
    signal: jax.Array,
    model: SensorModel,
    bound: jax.Array | None = None,
    depth_m: jax.Array | None = None,
) -> Belief:
    """The belief after one reading ``signal`` taken at horizontal ``pos`` (2,) and ``altitude``.

    The first reading (``belief.count`` 0) seeds it (``seed``), every later
    one moves it on (``advance``).  Both are computed and one is kept, so a
    caller that knows which reading it has (the env seeds at reset) calls that
    one alone: seeding is the dearer half.  ``depth_m``, the depth ring in metres,
    tells a detections filter what is in sight (``visible``).
    """
    later = advance(belief, key, pos, altitude, signal, model, bound, depth_m)
    first = seed(belief.particles.shape[0], key, pos, altitude, signal, model, bound, depth_m)
    return jax.tree.map(lambda a, b: jnp.where(belief.count == 0, a, b), first, later)


#: Uniform draws per particle that ``_seeded`` reads: dimmed or not, by how much, the ring's angle,
#: the walking heading and the step; it reads one normal draw too (the reading's noise).
SEED_UNIFORMS = 5


def _draws(key: jax.Array, normals: int, uniforms: int) -> tuple[jax.Array, jax.Array]:
    """All of one reading's random numbers, (normals,) standard normal and (uniforms,) uniform in [0, 1).

    Two draws, not one per quantity: on CPU each draw is a loop of its own, whose
    overhead (at every step, and in the compile) outweighed its arithmetic.
    """
    k_normal, k_uniform = jax.random.split(key)
    return jax.random.normal(k_normal, (normals,)), jax.random.uniform(k_uniform, (uniforms,))


def _needs_bound(bound, model: SensorModel) -> None:
    if model.detects and bound is None:
        raise ValueError("a detections filter's prior is the search area: it needs the bound (observe_position)")


def seed(
    num_particles: int,
    key: jax.Array,
    pos: jax.Array,
    altitude: jax.Array,
    signal: jax.Array,
    model: SensorModel,
    bound: jax.Array | None = None,
    depth_m: jax.Array | None = None,
) -> Belief:
    """The belief after the first reading: particles on a ring around ``pos``.

    The ring's radii are the ranges the sensor model allows for that reading
    (noise and dimming drawn from the model); each particle gets a heading
    and a speed from the task's range.  With detections the particles are the
    prior, uniform over the search area ``[-bound, bound]^2`` (``prior``), weighted by the
    first reading's likelihood.
    """
    if model.detects:
        _needs_bound(bound, model)
        _, uniform = _draws(key, 0, 4 * num_particles)
        particles, heading, step = prior(uniform.reshape(4, -1), bound, model)
        seen = visible(particles, pos, depth_m, model.config)
        log_weights = detection_log_likelihood(signal, hit_chances(particles, pos, altitude, seen, model))
        log_weights = log_weights - jax.nn.logsumexp(log_weights)
        return Belief(particles, log_weights, jnp.ones((), jnp.int32), heading, step)
    log_signal = jnp.log(jnp.maximum(signal, 1e-9))
    normal, uniform = _draws(key, num_particles, SEED_UNIFORMS * num_particles)
    particles, heading, step = _seeded(normal, uniform.reshape(SEED_UNIFORMS, -1), log_signal, pos, altitude, model)
    log_weights = jnp.full(num_particles, -jnp.log(num_particles))
    return Belief(particles, log_weights, jnp.ones((), jnp.int32), heading, step)


def prior(uniform: jax.Array, bound: jax.Array, model: SensorModel):
    """(n, 2) hypotheses uniform over the search area ``[-bound, bound]^2``, with walking headings and
    steps (n,) each (zeros for a standing source), from ``uniform`` (4, n) draws in [0, 1)."""
    x, y, heading, step = uniform
    particles = bound * (2 * jnp.stack([x, y], axis=-1) - 1)
    if not model.step_m[1] > 0:
        return particles, jnp.zeros_like(x), jnp.zeros_like(x)
    lo, hi = model.step_m
    return particles, 2 * jnp.pi * heading, lo + (hi - lo) * step


def _fresh_after_detection(uniform, detected, pos, bound, model: SensorModel):
    """``prior``'s hypotheses after a miss; after a detection, near ``pos``: at a distance of two
    exponentials of the mean detection length (the shape of the chance's pull over the plane), clipped
    to the search area.  From ``uniform`` (``SEED_UNIFORMS``, n) draws."""
    particles, heading, step = prior(uniform[:4], bound, model)
    length = sum(model.detect_lengths_m) / LENGTH_POINTS
    radius = -length * (jnp.log1p(-uniform[0]) + jnp.log1p(-uniform[1]))
    angle = 2 * jnp.pi * uniform[4]
    near = jnp.clip(pos + radius[:, None] * jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1), -bound, bound)
    return jnp.where(detected > 0.5, near, particles), heading, step


def advance(
    belief: Belief,
    key: jax.Array,
    pos: jax.Array,
    altitude: jax.Array,
    signal: jax.Array,
    model: SensorModel,
    bound: jax.Array | None = None,
    depth_m: jax.Array | None = None,
) -> Belief:
    """The belief after a later reading ``signal`` at horizontal ``pos`` (2,) and ``altitude``.

    It walks each particle one control step along its heading (which turns by
    ``source_turn_std_rad``, as the task's person does), weights them with
    ``sensor_log_likelihood`` and, when the effective sample size falls below
    half, resamples them (systematic) and jitters them by the kernel bandwidth
    of a regularized filter (the posterior's spread times N^-1/6, capped at
    0.2 m), so an exact sensor cannot collapse them onto one point.  A
    resampling draws ``1 - RESEED_SHARE`` of the particles so, and the rest
    afresh on the ring this reading allows, as ``seed`` draws the first.

    With ``bound``, the filter knows the search area: the source stands in
    ``[-bound, bound]^2`` of ``pos``'s frame, a walking one turning back at
    its edge as the task's does, and a hypothesis outside it is ruled out.

    With detections the weight is the reading's Bernoulli likelihood
    (``detection_log_likelihood``, what is in sight from ``depth_m``), the jitter's cap
    ``DETECTION_JITTER_M``, and the fresh share is drawn from the prior after a miss and near
    the drone after a detection (``_fresh_after_detection``).
    """
    _needs_bound(bound, model)
    cfg = model.config
    n = belief.particles.shape[0]
    bandwidth = n ** (-1 / 6)
    fresh = round(n * RESEED_SHARE)
    # Rows of ``normal``: the turn of each walk, the jitter along x and y, the spread of the steps.
    normal, uniform = _draws(key, 4 * n + fresh, 1 + SEED_UNIFORMS * fresh)
    turn, jitter_xy, step_spread, ring_noise = normal[:n], normal[n : 3 * n], normal[3 * n : 4 * n], normal[4 * n :]
    log_signal = jnp.log(jnp.maximum(signal, 1e-9))

    particles, heading, step = belief.particles, belief.heading, belief.step
    if bound is not None:
        ruled_out = jnp.any(jnp.abs(particles) > bound + 1e-3, axis=-1)
    walks = model.step_m[1] > 0
    if walks:
        # Each hypothesis walks as the source does: turning a little each step, at its own speed.
        heading = heading + cfg.source_turn_std_rad * turn
        particles = particles + step[:, None] * jnp.stack([jnp.cos(heading), jnp.sin(heading)], axis=-1)
        if bound is not None:
            outside = jnp.any(jnp.abs(particles) > bound, axis=-1)
            heading = jnp.where(outside, heading + jnp.pi, heading)
            particles = jnp.clip(particles, -bound, bound)
    if model.detects:
        seen = visible(particles, pos, depth_m, cfg)
        likelihood = detection_log_likelihood(signal, hit_chances(particles, pos, altitude, seen, model))
    else:
        d = jnp.sqrt(jnp.sum((particles - pos) ** 2, axis=-1) + (altitude - cfg.source_height_m) ** 2)
        predicted = jnp.log(signal_strength(d, cfg.signal_gain, cfg.signal_offset))
        likelihood = sensor_log_likelihood(log_signal, predicted, model.noise_std, model.attenuation)
    log_weights = belief.log_weights + likelihood
    if bound is not None:
        log_weights = log_weights - 1e3 * ruled_out
    log_weights = log_weights - jax.nn.logsumexp(log_weights)
    weights = jnp.exp(log_weights)
    centre = weights @ particles
    std = jnp.sqrt(weights @ (particles - centre) ** 2)  # (2,)
    resample = 1.0 / jnp.sum(weights**2) < n / 2
    picked = resample_at(uniform[0], log_weights, n - fresh)
    most_jitter = DETECTION_JITTER_M if model.detects else MOST_JITTER_M
    jitter = jnp.clip(bandwidth * std, 0.02, most_jitter) * jitter_xy.reshape(n, 2)
    # One gather of every per-particle quantity: under vmap each gather is a loop of its own.
    kept = jnp.concatenate([particles, heading[:, None], step[:, None]], axis=-1)[picked]
    if fresh:
        ring_uniform = uniform[1:].reshape(SEED_UNIFORMS, fresh)
        if model.detects:
            ring, ring_heading, ring_step = _fresh_after_detection(ring_uniform, signal, pos, bound, model)
        else:
            ring, ring_heading, ring_step = _seeded(ring_noise, ring_uniform, log_signal, pos, altitude, model)
        kept = jnp.concatenate([kept, jnp.concatenate([ring, ring_heading[:, None], ring_step[:, None]], -1)])
    drawn = kept[:, :2] + jitter
    particles = jnp.where(resample, drawn if bound is None else jnp.clip(drawn, -bound, bound), particles)
    heading = jnp.where(resample, kept[:, 2], heading)
    if walks:
        lo, hi = model.step_m
        spread_step = 0.02 * (hi - lo) * step_spread
        step = jnp.where(resample, jnp.clip(kept[:, 3] + spread_step, lo, hi), step)
    log_weights = jnp.where(resample, -jnp.log(n), log_weights)
    return Belief(particles, log_weights, belief.count + 1, heading, step)


def _seeded(normal, uniform, log_signal, pos, altitude, model: SensorModel):
    """(n, 2) particles on the ring of ranges one reading allows, with walking headings and steps (n,) each
    (zeros for a standing source: its hypotheses do not walk), from ``normal`` (n,) and ``uniform``
    (``SEED_UNIFORMS``, n) draws; the ring reads the same draws whether the source walks or not."""
    cfg = model.config
    n = normal.shape[0]
    which, dim, angle, heading, step = uniform
    clean = log_signal - model.noise_std * normal
    if model.attenuation < 1.0:
        span = MOST_OCCLUDERS * -math.log(model.attenuation)
        clean = clean + (which < OCCLUDED_SHARE) * span * dim
    radius = horizontal_range(signal_range(jnp.exp(clean), cfg), altitude, cfg)
    angle = 2 * jnp.pi * angle
    ring = pos + radius[:, None] * jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)
    if not model.step_m[1] > 0:
        return ring, jnp.zeros(n), jnp.zeros(n)
    lo, hi = model.step_m
    return ring, 2 * jnp.pi * heading, lo + (hi - lo) * step
