"""Pictures of a world: MuJoCo's renderer behind the drone, and a matplotlib map from above.

The render command (``sourceseek_jax.render``) and the gymnasium adapter's
``render_mode="rgb_array"`` draw through here.  ``ChaseView`` renders the
world's MJCF (``scene.world_mjcf``: trunks, ground, the person, the drone)
with MuJoCo's offscreen renderer from a camera that follows the drone; it
needs an OpenGL context, which ``MUJOCO_GL=egl`` gives on a headless Linux
machine (``default_gl`` sets it where nothing else was chosen, before MuJoCo
is imported).  ``MapView`` draws the arena from above with the path so far,
the heat reading over time and the outcome; it needs only matplotlib, and is
all there is where no GL context can be made.
"""

from __future__ import annotations

import functools
import math
import os
import sys

import numpy as np

#: Pixels of one picture (multiples of 16, as video encoders want).
WIDTH, HEIGHT = 320, 240
#: The chase camera: metres behind the drone, and degrees below the horizon.
_CHASE_DISTANCE_M = 3.0
_CHASE_ELEVATION_DEG = -22.0


def default_gl() -> None:
    """Chooses EGL, MuJoCo's headless OpenGL, on Linux without a display, unless ``MUJOCO_GL`` is set.

    MuJoCo reads the variable once, when it is first imported, so this is
    called before anything imports it (the render command's first lines).
    """
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")


class NoGL(RuntimeError):
    """MuJoCo's renderer could not make an OpenGL context."""


def mujoco_renderer(model, width: int, height: int):
    """A ``mujoco.Renderer``, or ``NoGL`` saying why there is none."""
    import mujoco

    try:
        return mujoco.Renderer(model, height, width)
    except Exception as err:  # mujoco raises several kinds, by GL backend
        raise NoGL(f"{type(err).__name__}: {err}".strip()) from None


class ChaseView:
    """MuJoCo's own picture of one world, from a camera following the drone.

    Args:
      world_xml: the world's MJCF (``scene.world_mjcf``).
      width, height: pixels.

    Raises:
      NoGL: no OpenGL context (then use ``MapView`` alone).
    """

    def __init__(self, world_xml: str, width: int = WIDTH, height: int = HEIGHT):
        import mujoco

        self._mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_string(world_xml)
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco_renderer(self.model, width, height)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance = _CHASE_DISTANCE_M
        self.camera.elevation = _CHASE_ELEVATION_DEG
        self.camera.azimuth = 0.0

    def frame(self, position, attitude, source, heading_deg: float | None = None) -> np.ndarray:
        """(H, W, 3) uint8: the drone at ``position`` (3,), quaternion ``attitude`` (4,); the person at ``source``.

        ``heading_deg`` turns the camera to look along the drone's course
        (kept as it was when None).
        """
        self.data.qpos[:3] = position
        self.data.qpos[3:7] = attitude
        self.data.mocap_pos[0] = (source[0], source[1], 0.0)
        self._mujoco.mj_forward(self.model, self.data)
        if heading_deg is not None:
            self.camera.azimuth = heading_deg
        self.camera.lookat[:] = position
        self.renderer.update_scene(self.data, self.camera)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


def course_deg(positions: np.ndarray, t: int, previous: float | None, span: int = 3) -> float | None:
    """The drone's course (degrees from +x) over the ``span`` steps to ``t``; ``previous`` while it hovers."""
    a, b = positions[max(0, t - span)], positions[t]
    d = b[:2] - a[:2]
    if not np.all(np.isfinite(d)) or np.hypot(*d) < 0.05:
        return previous
    return math.degrees(math.atan2(d[1], d[0]))


class MapView:
    """The arena from above: trunks, the person, the path so far, and where given the searcher's belief (its
    particles, each drawn by its weight, and their weighted mean, its estimate); below it, the heat reading
    over time.

    Args:
      config: the world's ``EnvConfig``.
      forest: the world's trunks (``xy``, ``radius``, ``active``; numpy).
      arena_size_m: the world's arena side, m.
      title: the panel's name (the policy).
      steps: the length of the time axis.
      width, height: pixels.
    """

    def __init__(
        self, config, forest, arena_size_m: float, title: str, steps: int, width: int = WIDTH, height: int = WIDTH
    ):
        import matplotlib  # about a second to import: only where a map is drawn

        matplotlib.use("Agg")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        dpi = 80
        self.fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_axes((0.02, 0.27, 0.96, 0.64))
        self.signal_ax = self.fig.add_axes((0.12, 0.05, 0.84, 0.16))
        half = arena_size_m / 2
        for xy, r, on in zip(np.asarray(forest.xy), np.asarray(forest.radius), np.asarray(forest.active), strict=True):
            if on:
                self.ax.add_patch(matplotlib.patches.Circle(xy, r, color="saddlebrown"))
        self.ax.set_xlim(-half, half)
        self.ax.set_ylim(-half, half)
        self.ax.set_aspect("equal")
        self.ax.set_xticks([])
        self.ax.set_yticks([])
        (self.path,) = self.ax.plot([], [], lw=1.2, color="tab:blue")
        (self.drone,) = self.ax.plot([], [], "o", ms=5, color="tab:blue")
        (self.person,) = self.ax.plot([], [], "r*", ms=10)
        self.particles = self.ax.scatter([], [], s=[], color="tab:green", alpha=0.35, linewidths=0)
        (self.estimate,) = self.ax.plot([], [], "X", ms=7, color="darkgreen")
        self.goal = matplotlib.patches.Circle((0, 0), config.goal_radius_m, fill=False, ls="--", color="red")
        self.ax.add_patch(self.goal)
        (self.signal,) = self.signal_ax.plot([], [], lw=1.0, color="tab:orange")
        self.signal_ax.set_xlim(0, max(steps, 1))
        self.signal_ax.set_ylabel("heat", fontsize=6)
        self.signal_ax.tick_params(labelsize=5)
        self.title_text = title
        self.width, self.height = width, height

    def frame(
        self, positions: np.ndarray, source, signals: np.ndarray, t: int, outcome: str | None, belief=None
    ) -> np.ndarray:
        """(H, W, 3) uint8 after step ``t``: ``positions`` (T, 3) and ``signals`` (T,) up to ``t`` are shown,
        and ``belief`` (particles (N, 2), weights (N,); NaN particles are padding) where given."""
        self._draw_belief(belief)
        shown = positions[: t + 1]
        self.path.set_data(shown[:, 0], shown[:, 1])
        self.drone.set_data(shown[-1:, 0], shown[-1:, 1])
        self.person.set_data([source[0]], [source[1]])
        self.goal.center = (source[0], source[1])
        readings = signals[: t + 1]
        self.signal.set_data(np.arange(len(readings)), readings)
        top = np.nanmax(signals) if np.any(np.isfinite(signals)) else 1.0
        self.signal_ax.set_ylim(0, top * 1.1)
        status = f"  {outcome}" if outcome else ""
        self.ax.set_title(f"{self.title_text}  step {t}{status}", fontsize=8)
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def _draw_belief(self, belief) -> None:
        """The particles, a particle of the average weight drawn at 4 points squared, and their weighted mean."""
        particles, weights = (np.zeros((0, 2)), np.zeros(0)) if belief is None else map(np.asarray, belief)
        kept = np.all(np.isfinite(particles), axis=-1) & (weights > 0)
        particles, weights = particles[kept], weights[kept]
        self.particles.set_offsets(particles)
        self.particles.set_sizes(np.clip(4.0 * weights * len(weights), 0.5, 40.0) if len(weights) else [])
        if len(weights):
            x, y = weights @ particles / weights.sum()
            self.estimate.set_data([x], [y])
        else:
            self.estimate.set_data([], [])


@functools.cache
def gl_reason(scene_path) -> str | None:
    """None where MuJoCo's renderer works here; else why not (one line).  Asked once per process."""
    import mujoco

    try:
        mujoco_renderer(mujoco.MjModel.from_xml_path(str(scene_path)), 16, 16).close()
    except NoGL as err:
        return str(err)
    return None


class EpisodeView:
    """The pictures of one world's episode, stacked: the chase view (with ``gl``) above the map.

    Args:
      config: the world's ``EnvConfig``.
      world: the world's (unbatched, host) ``EnvState`` after reset.
      title: the map's name for it (the policy).
      steps: the length of the map's time axis.
      gl: draw MuJoCo's chase view too (see ``gl_reason``).
    """

    def __init__(self, config, world, title: str, steps: int, gl: bool):
        from sourceseek_jax.scene import world_mjcf  # imports MuJoCo: after ``default_gl``

        self.map = MapView(config, world.forest, float(world.conditions.arena_size_m), title, steps)
        self.chase = ChaseView(world_mjcf(world, config.scene_path)) if gl else None
        self.heading = None

    def frame(self, positions, attitude, source, signals, t: int, outcome: str | None, belief=None) -> np.ndarray:
        """(H, W, 3) uint8 after step ``t`` of the episode whose per-step records these are; ``belief`` as
        ``MapView.frame``'s."""
        panels = []
        if self.chase is not None:
            self.heading = course_deg(positions, t, self.heading)
            panels.append(self.chase.frame(positions[t], attitude[t], source[t], self.heading))
        panels.append(self.map.frame(positions, source[t], signals, t, outcome, belief))
        return np.concatenate(panels, axis=0)

    def close(self) -> None:
        if self.chase is not None:
            self.chase.close()
