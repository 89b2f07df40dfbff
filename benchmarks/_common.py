"""Shared helpers for the benchmark scripts: timing and the machine line."""

from __future__ import annotations

import os
import platform
import sys
import time

import jax


def best_of(fn, repeats: int = 5) -> float:
    """Minimum wall time of ``fn()`` over ``repeats`` calls (after one warm-up).

    The first call after compiling can retrace when outputs differ in dtype or
    sharding from the inputs, so the minimum of several calls is reported.
    """
    jax.block_until_ready(fn())
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best


def machine_line() -> str:
    return (
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"jax {jax.__version__} on {len(jax.devices())} {jax.default_backend()} device(s), "
        f"python {platform.python_version()}"
    )


def command_line() -> str:
    return "command: python " + " ".join(sys.argv)
