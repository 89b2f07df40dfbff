"""Console entry points: ``sourceseek-train`` and ``sourceseek-evaluate``.

They do what ``python train.py`` and ``python -m sourceseek_jax.evaluate``
do, from any directory once the package is installed.  This module imports
nothing heavy: ``train`` sets up XLA's host devices before JAX is imported.
"""

from __future__ import annotations

import sys

from sourceseek_jax import hostdevices


def train(argv: list[str] | None = None) -> int:
    """``sourceseek-train``: the training command (``--help`` lists every field)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    hostdevices.configure(hostdevices.devices_from_argv(argv))  # before JAX is imported
    from sourceseek_jax.launch import main

    return main(argv)


def evaluate(argv: list[str] | None = None) -> int:
    """``sourceseek-evaluate``: held-out evaluation of a run against the baselines."""
    from sourceseek_jax.evaluate import main

    return main(sys.argv[1:] if argv is None else list(argv))
