"""Several processes, one run: the process group's input, and a 2-process run on loopback."""

import os
import socket
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from sourceseek_jax import distributed, launch, runs, sharding
from sourceseek_jax.agents.dqn.train import make_train
from sourceseek_jax.training import read_metrics

from .conftest import TINY_ARGV

ROOT = Path(__file__).resolve().parent.parent
NO_ENV: dict = {}


# The process group ------------------------------------------------------------------
def test_no_flags_and_no_environment_is_a_plain_run():
    assert distributed.process_group(None, None, None, NO_ENV) == distributed.ProcessGroup()
    assert not distributed.process_group(None, "1", None, NO_ENV).multi


def test_flags_give_the_group_and_win_over_the_environment():
    env = {"JAX_COORDINATOR_ADDRESS": "10.0.0.1:1234", "JAX_NUM_PROCESSES": "4", "JAX_PROCESS_ID": "3"}
    assert distributed.process_group(None, None, None, env) == distributed.ProcessGroup("10.0.0.1:1234", 4, 3)
    assert distributed.process_group("node0:99", "2", "1", env) == distributed.ProcessGroup("node0:99", 2, 1)


@pytest.mark.parametrize(
    ("coordinator", "n", "i", "flag", "allowed"),
    [
        ("h:1", "0", "0", "--num-processes", "at least 1"),
        ("h:1", "two", "0", "--num-processes", "integer"),
        ("h:1", "2", "2", "--process-id", "0 to 1"),
        ("h:1", "2", "-1", "--process-id", "0 to 1"),
        ("h:1", "2", None, "--process-id", "0 to 1"),
        (None, "2", "0", "--coordinator", "HOST:PORT"),
        ("localhost", "2", "0", "--coordinator", "HOST:PORT"),
        ("h:0", "2", "0", "--coordinator", "PORT 1 to 65535"),
        ("h:70000", "2", "0", "--coordinator", "PORT 1 to 65535"),
        ("h:1", None, "1", "--num-processes", "required"),
        (None, "1", "1", "--process-id", "must be 0"),
    ],
)
def test_a_bad_group_names_the_flag_and_what_is_allowed(coordinator, n, i, flag, allowed):
    with pytest.raises(distributed.DistributedError) as err:
        distributed.process_group(coordinator, n, i, NO_ENV)
    message = str(err.value)
    assert message.startswith(flag) and allowed in message and "\n" not in message


def test_the_cli_refuses_a_bad_group_with_exit_2_and_no_run_dir(tmp_path, capsys):
    argv = ["--runs-dir", str(tmp_path / "runs"), "--num-processes", "2", "--process-id", "5", "--coordinator", "h:1"]
    assert launch.main(argv) == launch.EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err.startswith("train.py: error: --process-id") and "\n" not in err
    assert not (tmp_path / "runs").exists()


# Two processes on loopback ----------------------------------------------------------
SMALL = TINY_ARGV + ["--epochs", "2", "--checkpoint-every-epochs", "1"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# Not float_sensitive: the two processes and the one give the same run bit for bit (checked under
# SSE4.2, AVX2 and XLA's own flags), whatever numbers the instruction set makes of it.
@pytest.mark.slow
@pytest.mark.skipif(len(jax.devices()) < 2, reason="the single-process reference needs two XLA devices")
def test_two_processes_on_loopback_train_and_their_checkpoint_restores_in_one_process(tmp_path):
    coordinator = f"127.0.0.1:{_free_port()}"
    # One host device per process, from --devices; the suite's other XLA flags (the
    # compiler's, the instruction set of make test-isa) as in this process, whose
    # reference run below must be the same program.
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if "host_platform_device_count" not in f]
    env = {**os.environ, "XLA_FLAGS": " ".join(flags)}
    args = SMALL + ["--runs-dir", str(tmp_path), "--run-name", "mp", "--devices", "1", "--coordinator", coordinator]
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE}
    procs = [
        subprocess.Popen(
            [sys.executable, str(ROOT / "train.py"), *args, "--num-processes", "2", "--process-id", str(i)],
            env=env,
            cwd=ROOT,
            text=True,
            **pipes,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-3000:]
    assert "devices: 2 x cpu in 2 processes, 8 worlds each" in outs[0][0]
    assert outs[1][0].strip().startswith("process 1 of 2")  # process 1 prints only that it joined
    run_dir = tmp_path / "mp"
    assert [r["epoch"] for r in read_metrics(run_dir / "metrics.jsonl")] == [1, 2]  # written once, by process 0

    # The same run in this one process, its worlds on two devices: the same program.
    config = runs.load_run_config(run_dir)
    trainer = make_train(config, sharding.make_mesh(2))
    carry = trainer.placement.init(trainer.init, trainer.root_key())
    epoch = trainer.placement.compile_epoch(trainer.run_epoch, carry)
    for _ in range(2):
        carry, _ = epoch(carry)
    loaded = runs.load_run(run_dir)
    restored = loaded.carry
    assert loaded.epoch == 2
    np.testing.assert_array_equal(np.asarray(restored.replay.action), np.asarray(carry.replay.action))
    np.testing.assert_array_equal(np.asarray(restored.replay.last), np.asarray(carry.replay.last))
    np.testing.assert_array_equal(np.asarray(restored.env.obs), np.asarray(carry.env.obs))
    for a, b in zip(jax.tree.leaves(restored.train.params), jax.tree.leaves(carry.train.params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # And it goes on training here.
    after, metrics = epoch(trainer.placement.put(restored))
    assert int(after.iteration) == 3 * config.train.iterations_per_epoch
    assert np.isfinite(float(metrics["loss"]))
