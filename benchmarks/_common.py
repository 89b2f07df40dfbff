"""Shared helpers for the benchmark scripts: timing and the machine line."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time

import jax

from sourceseek_jax.hostdevices import xla_flags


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


def time_epoch(trainer, carry, repeats: int = 3) -> tuple[float, float]:
    """(cold compile s, best epoch s over ``repeats``) of ``trainer``'s epoch as ``train.py`` compiles it,
    started from ``carry`` (one untimed epoch first: it also puts data into the replay)."""
    started = time.perf_counter()
    epoch = trainer.placement.compile_epoch(trainer.run_epoch, carry)
    compile_s = time.perf_counter() - started
    carry, _ = epoch(carry)
    jax.block_until_ready(carry)
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        carry, metrics = epoch(carry)
        jax.block_until_ready(metrics)
        best = min(best, time.perf_counter() - started)
    return compile_s, best


def machine_line() -> str:
    return (
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"jax {jax.__version__} on {len(jax.devices())} {jax.default_backend()} device(s), "
        f"python {platform.python_version()}"
    )


def command_line() -> str:
    return "command: python " + " ".join(sys.argv)


def run_with_devices(script: str, args: list[str], devices: int) -> dict:
    """Runs ``script args`` in a fresh process with ``devices`` XLA host devices; its last JSON line.

    The host device count is fixed when JAX starts, so each count needs its own
    process.  One device keeps XLA's default (every core in one device, with
    multi-threaded Eigen); several get one single-threaded device per core.
    """
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    if devices > 1:
        env["XLA_FLAGS"] = xla_flags(devices)
    out = subprocess.run([sys.executable, script, *args], env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])
