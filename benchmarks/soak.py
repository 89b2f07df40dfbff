"""Soak: train at 2048 worlds for a long time; memory flat, values finite, throughput steady.

Reproduce: ``python benchmarks/soak.py [--minutes 30] [--num-envs 2048]``.

Runs the ``ideal`` preset's training loop (worlds sharded over one host device
per core, as ``train.py`` does) epoch after epoch for ``--minutes``, and
prints, per sampled epoch, elapsed time, resident memory (RSS) and env
steps/s.  Checks, measured in this run:

* RSS after the warm-up (the first ``--warmup-minutes``) stays within 5% of
  its value at the end of the warm-up;
* no non-finite world resets, losses or parameters;
* throughput steady: after warm-up, the slowest one-minute window at least
  0.8x the median window.  Windows, not single epochs: an epoch is about a
  second here, and on a shared machine one second is often taken by another
  process; a leak or a slowdown that grows with time shows in the windows.
  The per-epoch minimum is printed too.
"""

from __future__ import annotations

import sys

from sourceseek_jax import hostdevices

if __name__ == "__main__":
    hostdevices.configure(hostdevices.devices_from_argv(sys.argv[1:]))  # before JAX is imported

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import command_line, machine_line  # noqa: E402

from sourceseek_jax.agents.dqn.train import make_train  # noqa: E402
from sourceseek_jax.config import Config, ideal_config  # noqa: E402
from sourceseek_jax.sharding import auto_mesh, make_mesh  # noqa: E402
from sourceseek_jax.training import learner_finite  # noqa: E402

RSS_TOLERANCE = 0.05
STEADY = 0.8


def rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def minute_windows(points, steps_per_epoch: int) -> np.ndarray:
    """Env steps/s over each whole minute of ``points`` (epochs binned by start minute)."""
    bins: dict[int, list[float]] = {}
    for p in points:
        bins.setdefault(int(p["minute"]), []).append(p["dt"])
    whole = sorted(bins)[:-1] or sorted(bins)  # the last minute is cut short by the end of the run
    return np.array([steps_per_epoch * len(bins[m]) / sum(bins[m]) for m in whole])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--warmup-minutes", type=float, default=3.0)
    parser.add_argument("--num-envs", type=int, default=2048)
    parser.add_argument("--devices", type=int, default=None, help="default: one per core")
    args = parser.parse_args(argv)
    base = ideal_config()
    config = Config(
        env=dataclasses.replace(base.env, num_envs=args.num_envs),
        train=dataclasses.replace(base.train, iterations_per_epoch=25, epochs=10**6),
    )
    mesh = make_mesh(args.devices) if args.devices else auto_mesh(args.num_envs, config.train.batch_size)
    trainer = make_train(config, mesh)
    carry = trainer.placement.init(trainer.init, trainer.root_key())
    epoch = trainer.placement.compile_epoch(trainer.run_epoch, carry)
    steps_per_epoch = args.num_envs * config.train.iterations_per_epoch
    print(machine_line())
    print(command_line())
    print(f"{'minute':>8}{'epoch':>8}{'RSS MiB':>10}{'env steps/s':>14}")
    start = time.perf_counter()
    curve, nonfinite, learner_ok, n = [], 0.0, True, 0
    last_print = -1.0
    while (elapsed := time.perf_counter() - start) < args.minutes * 60:
        t0 = time.perf_counter()
        carry, metrics = epoch(carry)
        metrics = jax.device_get(metrics)
        dt = time.perf_counter() - t0
        n += 1
        nonfinite += float(metrics["nonfinite"])
        learner_ok &= learner_finite(carry, metrics)
        point = {
            "minute": round(elapsed / 60, 2),
            "epoch": n,
            "rss_mib": round(rss_mib(), 1),
            "sps": steps_per_epoch / dt,
            "dt": dt,
        }
        curve.append(point)
        if elapsed - last_print >= 60 or n == 1:
            last_print = elapsed
            print(f"{point['minute']:>8.1f}{n:>8}{point['rss_mib']:>10.1f}{point['sps']:>14,.0f}", flush=True)
    after = [p for p in curve if p["minute"] >= args.warmup_minutes] or curve[-1:]
    rss0 = after[0]["rss_mib"]
    rss_drift = max(abs(p["rss_mib"] - rss0) for p in after) / rss0
    sps = np.array([p["sps"] for p in after])
    windows = minute_windows(after, steps_per_epoch)
    steady = float(windows.min() / np.median(windows))
    trend = float(np.median(windows[-5:]) / np.median(windows[:5]))
    result = {
        "benchmark": "soak",
        "num_envs": args.num_envs,
        "devices": mesh.size,
        "minutes": round(curve[-1]["minute"], 1),
        "epochs": n,
        "env_steps": n * steps_per_epoch,
        "rss_mib_after_warmup": rss0,
        "rss_mib_end": curve[-1]["rss_mib"],
        "rss_max_drift_after_warmup": round(rss_drift, 4),
        "nonfinite_resets": nonfinite,
        "loss_and_params_finite": learner_ok,
        "median_env_steps_per_s": round(float(np.median(sps))),
        "epoch_min_over_median": round(float(sps.min() / np.median(sps)), 3),
        "minute_windows": len(windows),
        "window_median_env_steps_per_s": round(float(np.median(windows))),
        "window_min_over_median": round(steady, 3),
        "last5_over_first5_windows": round(trend, 3),
    }
    print(json.dumps(result))
    checks = (
        (f"RSS within {RSS_TOLERANCE:.0%} after warm-up", rss_drift <= RSS_TOLERANCE, f"{rss_drift:.2%}"),
        (
            "no non-finite values",
            nonfinite == 0 and learner_ok,
            f"{nonfinite:.0f} resets, learner finite: {learner_ok}",
        ),
        (
            f"throughput steady (slowest minute >= {STEADY}x median minute)",
            steady >= STEADY,
            f"{steady:.2f}x; last 5 / first 5 minutes {trend:.2f}x",
        ),
    )
    for what, ok, value in checks:
        print(f"{what}: {'meets' if ok else 'MISSES'} ({value})")


if __name__ == "__main__":
    main()
