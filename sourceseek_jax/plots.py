"""Training figures: return and loss against iterations (seed figs. 2, 3), success rate.

The commands import this module only where they draw (matplotlib takes about
a second to import), and it draws off screen (the Agg backend).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)
import numpy as np  # noqa: E402

from sourceseek_jax.files import write_atomic  # noqa: E402
from sourceseek_jax.sensing import signal_strength  # noqa: E402


def plot_training(rows: list[dict], run_dir: Path) -> list[Path]:
    """Writes return.png, loss.png and success.png into ``run_dir``."""
    if not rows:
        return []

    x = np.array([r["iterations"] for r in rows])
    out = []
    for field, name, label in (
        ("mean_return", "return.png", "mean episode return (task reward)"),
        ("loss", "loss.png", "TD loss"),
        ("success_rate", "success.png", "success rate of finished episodes"),
    ):
        y = np.array([[np.nan if v is None else v for v in np.atleast_1d(r[field])] for r in rows], np.float64)
        fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
        for seed in range(y.shape[1]):
            ax.plot(x, y[:, seed], lw=1.2, label=f"seed {seed}" if y.shape[1] > 1 else None)
        ax.set_xlabel("iteration (all worlds step once)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if y.shape[1] > 1:
            ax.legend(fontsize=7)
        fig.tight_layout()
        out.append(_save(fig, run_dir / name))
    validated = [r for r in rows if "val_success_rate" in r]
    if validated:
        out.append(plot_validation(validated, run_dir / "val_success.png"))
    return out


def plot_validation(rows: list[dict], path: Path) -> Path:
    """The greedy agent's validation success and collision rates against wall time and env steps."""

    def per_seed(field):
        return np.array([np.atleast_1d(np.asarray(r[field], np.float64)) for r in rows])

    success, collision = per_seed("val_success_rate"), per_seed("val_collision_rate")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), dpi=110, sharey=True)
    for ax, field, label in ((axes[0], "elapsed_s", "wall time since start, s"), (axes[1], "env_steps", "env steps")):
        x = np.array([r.get(field, np.nan) for r in rows], np.float64)
        for seed in range(success.shape[1]):
            tag = f" (seed {seed})" if success.shape[1] > 1 else ""
            ax.plot(x, success[:, seed], "o-", lw=1.3, ms=3, label=f"success{tag}")
            ax.plot(x, collision[:, seed], "x--", lw=1.0, ms=3, label=f"collision{tag}")
        ax.set_xlabel(label)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("greedy rate on validation worlds")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: Path) -> Path:

    try:
        return write_atomic(path, fig.savefig)
    finally:
        plt.close(fig)


def plot_trajectories(env_config, worlds, paths: dict, path: Path) -> Path:
    """Top-down view of a few worlds: trunks, source, heat contours, every policy's path."""

    n = worlds.obs.shape[0]
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 4.4), dpi=110, squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for w, ax in enumerate(axes[0]):
        half = float(worlds.conditions.arena_size_m[w]) / 2
        gx, gy = np.meshgrid(np.linspace(-half, half, 160), np.linspace(-half, half, 160))
        src = np.asarray(worlds.source_pos[w])
        d = np.sqrt((gx - src[0]) ** 2 + (gy - src[1]) ** 2 + (env_config.start_altitude_m - src[2]) ** 2)
        field = signal_strength(d, env_config.signal_gain, env_config.signal_offset)
        ax.contourf(gx, gy, np.log(field), levels=14, cmap="inferno", alpha=0.35)
        for xy, r, on in zip(worlds.forest.xy[w], worlds.forest.radius[w], worlds.forest.active[w], strict=True):
            if on:
                ax.add_patch(plt.Circle(xy, r, color="saddlebrown"))
        ax.add_patch(plt.Circle(src[:2], env_config.goal_radius_m, fill=False, ls="--", color="red"))
        ax.plot(*src[:2], "r*", ms=12)
        start = np.asarray(worlds.start_pos[w])
        ax.plot(*start[:2], "ko", ms=5)
        for i, (name, res) in enumerate(paths.items()):
            pos = np.asarray(res["positions"])[:, w]
            ax.plot(pos[:, 0], pos[:, 1], lw=1.3, color=colours[i % len(colours)], label=name)
        ax.set_xlim(-half, half)
        ax.set_ylim(-half, half)
        ax.set_aspect("equal")
        ax.set_title(f"world {w}", fontsize=9)
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return _save(fig, path)


def plot_sweep(sweep: dict, path: Path) -> Path:
    """Success and collision rates against the swept world setting, one line per policy."""

    values = sweep["values"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), dpi=110)
    for ax, field, label in zip(
        axes, ("success_rate", "collision_rate"), ("success rate", "collision rate"), strict=True
    ):
        for name, rates in sweep[field].items():
            ax.plot(values, rates, "o-", lw=2.2 if name == "agent" else 1.2, label=name)
        ax.set_xlabel(sweep["field"])
        ax.set_ylabel(label)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def plot_found_by(curves: dict, cap_s: float, path: Path) -> Path:
    """The share of worlds found by each time, one line per policy: ``curves[name] = (seconds, share)``."""

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    for name, (seconds, share) in curves.items():
        ax.step(seconds, share, where="post", lw=2.2 if name.startswith("agent") else 1.2, label=name)
    ax.set_xlim(0, cap_s)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("time since the start, s")
    ax.set_ylabel("share of worlds found")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return _save(fig, path)
