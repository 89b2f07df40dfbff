"""Training figures: return and loss against iterations (seed figs. 2, 3), success rate."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_training(rows: list[dict], run_dir: Path) -> list[Path]:
    """Writes return.png, loss.png and success.png into ``run_dir``."""
    if not rows:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.array([r["iterations"] for r in rows])
    out = []
    for field, name, label in (
        ("mean_return", "return.png", "mean episode return (task reward)"),
        ("loss", "loss.png", "TD loss"),
        ("success_rate", "success.png", "success rate of finished episodes"),
    ):
        y = np.array([np.atleast_1d(r[field]) for r in rows], np.float64)
        fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
        for seed in range(y.shape[1]):
            ax.plot(x, y[:, seed], lw=1.2, label=f"seed {seed}" if y.shape[1] > 1 else None)
        ax.set_xlabel("iteration (all worlds step once)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if y.shape[1] > 1:
            ax.legend(fontsize=7)
        fig.tight_layout()
        path = run_dir / name
        tmp = path.with_name(path.stem + ".tmp.png")
        fig.savefig(tmp)
        plt.close(fig)
        tmp.replace(path)
        out.append(path)
    return out
