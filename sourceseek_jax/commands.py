"""Console entry points: ``sourceseek-train``, ``sourceseek-evaluate`` and ``sourceseek-render``.

They do what ``python train.py``, ``python -m sourceseek_jax.evaluate`` and
``python -m sourceseek_jax.render`` do, from any directory once the package is installed.  This module imports
nothing heavy: ``train`` sets up XLA's host devices before JAX is imported.  Each
command turns on the persistent compilation cache (``hostdevices.configure_cache``),
so a second run of the same program reads it back instead of compiling it again.
"""

from __future__ import annotations

import sys

from sourceseek_jax import hostdevices
from sourceseek_jax.cli import spelled


def train(argv: list[str] | None = None) -> int:
    """``sourceseek-train``: the training command (``--help`` lists every field)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    hostdevices.configure(hostdevices.devices_from_argv(argv))  # before JAX is imported
    hostdevices.configure_cache()
    from sourceseek_jax.launch import main  # after the host devices are set: it starts JAX

    return main(argv, prog=spelled("sourceseek-train"))


def evaluate(argv: list[str] | None = None) -> int:
    """``sourceseek-evaluate``: held-out evaluation of a run against the baselines."""
    from sourceseek_jax.evaluate import main  # one command's modules, not all three's

    return main(sys.argv[1:] if argv is None else list(argv), prog=spelled("sourceseek-evaluate"))


def render(argv: list[str] | None = None) -> int:
    """``sourceseek-render``: videos of a run's greedy episodes, and a viewer file."""
    from sourceseek_jax.render import main  # one command's modules, not all three's

    return main(sys.argv[1:] if argv is None else list(argv), prog=spelled("sourceseek-render"))
