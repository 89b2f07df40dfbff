"""Interrupted runs: kill -9 at random moments and Ctrl-C lose nothing and resume exactly."""

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sourceseek_jax import launch, runs
from sourceseek_jax.checkpoint import trees_equal
from sourceseek_jax.training import read_metrics

from .conftest import TINY_ARGV

ROOT = Path(__file__).resolve().parent.parent


# Numeric faults ----------------------------------------------------------------------


# Interrupted processes -------------------------------------------------------------------
# The tiny run's own program (compiled once for the whole test run), saved after every
# epoch: a kill lands in an epoch, in writing its metrics or in saving its checkpoint.
EPOCHS = 30
TINY = TINY_ARGV + ["--epochs", str(EPOCHS), "--checkpoint-every-epochs", "1"]


def _train(args, **kw):
    # It inherits the test run's compilation cache (conftest.py): it loads what earlier processes compiled.
    assert "JAX_COMPILATION_CACHE_DIR" in os.environ
    return subprocess.Popen([sys.executable, str(ROOT / "train.py"), *args], cwd=ROOT, text=True, **kw)


def _latest(run_dir: Path) -> int:
    steps = [int(p.name) for p in (run_dir / "checkpoints").glob("*") if p.name.isdigit()]
    return max(steps, default=0)


def _wait_for_checkpoint_after(run_dir: Path, epoch: int, proc, timeout=240.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if _latest(run_dir) > epoch:
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    raise TimeoutError(f"no checkpoint after epoch {epoch} in {timeout} s")


@pytest.mark.slow
def test_kill_9_at_random_moments_then_resume_matches_an_uninterrupted_run(tmp_path):
    where = ["--runs-dir", str(tmp_path)]
    # The uninterrupted reference, in this process: its programs land in the shared
    # compilation cache, so the training processes below load them instead of compiling.
    assert launch.main(TINY + where + ["--run-name", "full"]) == 0
    run_dir = tmp_path / "cut"
    rng = random.Random(0)
    args = TINY + where + ["--run-name", "cut"]
    kills = 0
    while kills < 2:  # each kill costs a restart; two already resume from a killed resume
        proc = _train(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        if not _wait_for_checkpoint_after(run_dir, _latest(run_dir), proc):
            err = proc.communicate()[1]
            assert proc.returncode == 0, err
            break  # finished before it could be killed
        time.sleep(rng.uniform(0.0, 0.5))  # anywhere: mid-epoch, mid-save
        proc.send_signal(signal.SIGKILL)
        proc.communicate()
        if proc.returncode != -signal.SIGKILL:
            break  # it had already finished
        kills += 1
        args = ["--resume", str(run_dir), "--no-progress"]
    assert kills >= 2
    # The last resume may run here: what it reads is only what the killed processes left.
    assert launch.main(["--resume", str(run_dir), "--no-progress"]) == 0
    a, b = runs.load_run(tmp_path / "full"), runs.load_run(run_dir)
    assert a.epoch == b.epoch == EPOCHS
    assert trees_equal(a.carry, b.carry)
    assert [r["epoch"] for r in read_metrics(run_dir / "metrics.jsonl")] == list(range(1, EPOCHS + 1))


@pytest.mark.slow
def test_ctrl_c_saves_a_checkpoint_exits_0_and_says_how_to_resume(tmp_path):
    run_dir = tmp_path / "int"
    proc = _train(TINY + ["--runs-dir", str(tmp_path), "--run-name", "int", "--epochs", "1000"],
                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    assert _wait_for_checkpoint_after(run_dir, 0, proc)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0
    assert f"python train.py --run {run_dir}" in out
    stopped = _latest(run_dir)
    assert 1 <= stopped < 1000
    rows = (run_dir / "metrics.jsonl").read_text().splitlines()
    assert len(rows) == stopped  # the epoch it finished was saved, nothing after
