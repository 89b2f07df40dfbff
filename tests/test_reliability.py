"""Bad input, numeric faults and interrupted runs: clear errors, nothing lost or corrupted."""

import dataclasses
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import typing
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sourceseek_jax import cli
from sourceseek_jax.checkpoint import Checkpointer, trees_equal
from sourceseek_jax.config import EnvConfig, TrainConfig
from sourceseek_jax.dqn import make_train
from sourceseek_jax.training import EXIT_NONFINITE, read_metrics

from .conftest import TINY_ARGV, extend_run

ROOT = Path(__file__).resolve().parent.parent
FIELDS = [(cls, f) for cls in (EnvConfig, TrainConfig) for f in dataclasses.fields(cls)]


# Config and CLI ------------------------------------------------------------------
def _candidates(cls, field) -> st.SearchStrategy[str]:
    """Command-line texts for a field: mostly out of range or of the wrong kind."""
    hint = typing.get_type_hints(cls)[field.name]
    junk = st.sampled_from(["abc", "", "1e", "--", "nan", "inf", "-inf", "1,2", "-1", "0"])
    if hint is int:
        return st.one_of(junk, st.integers(-(10**6), 10**6).map(str), st.just("1.5"))
    if hint is float:
        return st.one_of(junk, st.floats(allow_nan=True, allow_infinity=True).map(repr))
    if hint is bool:
        return st.one_of(junk, st.sampled_from(["maybe", "2", "yes please"]))
    if typing.get_origin(hint) is tuple:
        return st.one_of(junk, st.lists(st.integers(-5, 5), max_size=4).map(lambda v: ",".join(map(str, v))))
    return st.one_of(junk, st.text(max_size=12))


def _rejected(argv: list[str]) -> str | None:
    """The one-line error the CLI gives for ``argv``, or None when it accepts it."""
    try:
        config, _ = cli.parse_args(argv)
        cli._check_scene(config)
    except cli.UsageError as err:
        return str(err)
    return None


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_rejected_value_gives_one_line_naming_the_field_exit_2_and_no_run_dir(data):
    cls, field = data.draw(st.sampled_from(FIELDS))
    value = data.draw(_candidates(cls, field))
    flag = "--" + field.name.replace("_", "-")
    argv = [f"{flag}={value}"]
    message = _rejected(argv)
    if message is None:
        return  # a valid value: nothing to check without training
    assert "\n" not in message
    assert flag in message or field.name in message, message
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp) / "runs"
        with _captured_stderr() as err:
            assert cli.main(argv + ["--runs-dir", str(runs)]) == cli.EXIT_USAGE
        assert len(err.getvalue().strip().splitlines()) == 1
        assert not runs.exists()


class _captured_stderr:
    def __enter__(self):
        import io

        self.buffer, self.saved = io.StringIO(), sys.stderr
        sys.stderr = self.buffer
        return self.buffer

    def __exit__(self, *exc):
        sys.stderr = self.saved
        return False


NO_RANGE = {"seed"}  # every integer seeds the run


@pytest.mark.parametrize(("cls", "field"), FIELDS, ids=[f.name for _, f in FIELDS])
def test_every_field_refuses_some_value_and_says_what_is_allowed(cls, field):
    hint = typing.get_type_hints(cls)[field.name]
    texts = ["abc", "nan", "-1", "0", "-1e9", "1e12", "inf", "", "0,0", "-3,4"]
    messages = [m for m in (_rejected([f"--{field.name.replace('_', '-')}={t}"]) for t in texts) if m]
    assert messages, f"{field.name}: no candidate value was refused"
    if hint in (int, float) and field.name not in NO_RANGE:
        ranged = [m for m in messages if "must be" in m]
        assert ranged, f"{field.name}: no message states the allowed range: {messages}"
    if hint is float:
        assert _rejected([f"--{field.name.replace('_', '-')}=nan"]), f"{field.name} accepts nan"


# Scenes ----------------------------------------------------------------------------
QUAD = (ROOT / "scenes" / "quadrotor.xml").read_text()


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        (None, "not found"),
        ("<mujoco><worldbody><body>", "cannot be loaded"),
        (QUAD.replace('<freejoint name="root"/>', ""), "free joint"),
        (QUAD.replace('<motor name="thrust_rr"', '<!-- <motor name="thrust_rr"').replace(
            'gear="0 0 1 0 0 -0.016"/>\n  </actuator>', 'gear="0 0 1 0 0 -0.016"/> -->\n  </actuator>'), "actuators"),
        (QUAD.replace(
            '<geom name="core" type="box" size="0.06 0.06 0.03" material="frame"/>',
            '<geom name="core" type="box" size="0.06 0.06 0.03" contype="1" conaffinity="1"/>'
            '<geom name="rod" type="cylinder" size="0.02 0.1" pos="0 0 -0.2" contype="1" conaffinity="1"/>',
        ).replace('<flag contact="disable"/>', "").replace(
            '<geom name="ground" type="plane"', '<geom name="crate" type="box" size="1 1 0.1" pos="0 0 -3" '
            'contype="1" conaffinity="1"/><geom name="ground" type="plane"'), "MJX cannot run"),
    ],
    ids=["missing", "malformed", "no-free-joint", "three-actuators", "cylinder-box"],
)  # fmt: skip
def test_bad_scene_is_named_with_its_problem_exit_2_nothing_written(tmp_path, capsys, text, problem):
    scene = tmp_path / "scene.xml"
    if text is not None:
        scene.write_text(text)
    runs = tmp_path / "runs"
    assert cli.main(["--scene", str(scene), "--runs-dir", str(runs)]) == cli.EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(scene) in err and problem in err, err
    assert "Traceback" not in err and not runs.exists()


@pytest.mark.parametrize("name", ["a\x1eb.xml", "two\nlines.xml", "sep\u2028.xml", "tab\t.xml"])
def test_a_path_with_line_breaking_characters_still_gives_one_line(tmp_path, capsys, name):
    runs = tmp_path / "runs"
    assert cli.main(["--scene", str(tmp_path / name), "--runs-dir", str(runs)]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.endswith("\n"), repr(err)
    assert cli.one_line(str(tmp_path / name)) in err and "not found" in err
    assert not runs.exists()


# Numeric faults ----------------------------------------------------------------------
SMALL = TINY_ARGV


def test_non_finite_loss_stops_training_and_keeps_the_last_good_checkpoint(tiny_run, tmp_path, capsys):
    run_dir = tmp_path / "boom"
    shutil.copytree(tiny_run, run_dir)  # checkpoints after epochs 2 and 4
    trainer = make_train(extend_run(run_dir, 2))
    ckpt = Checkpointer(run_dir)
    epoch, carry = ckpt.restore(trainer.init, trainer.root_key())
    # Rewards at the top of float32 in the replay: every n-step return sampled overflows, and the loss with it.
    huge = jnp.full_like(carry.replay.reward, jnp.finfo(jnp.float32).max)
    ckpt.manager.delete(epoch)  # orbax never overwrites a step
    ckpt.save(epoch, carry.replace(replay=carry.replay.replace(reward=huge)))
    ckpt.close()
    capsys.readouterr()
    assert cli.main(["--resume", str(run_dir), "--no-progress"]) == EXIT_NONFINITE
    err = capsys.readouterr().err
    assert "non-finite in epoch 5" in err and "epoch 4, is kept" in err
    assert Checkpointer(run_dir).epochs() == [2, 4]  # epoch 5 was not saved
    assert [r["epoch"] for r in read_metrics(run_dir / "metrics.jsonl")] == [1, 2, 3, 4]  # nor logged
    _, kept = Checkpointer(run_dir).restore(trainer.init, trainer.root_key())
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(kept.train.params))


def test_a_world_with_broken_physics_is_reset_counted_and_kept_out_of_learning():
    # The tiny run's own program on both devices (the CLI's; compiled once by the test above).
    config, _ = cli.parse_args(SMALL)  # learning from iteration 4, after the broken step is stored
    trainer = make_train(config, cli.device_mesh(config, None))
    carry = trainer.init_placed(trainer.root_key())
    data = carry.env.data
    broken = carry.replace(env=carry.env.replace(data=data.replace(qvel=data.qvel.at[3, 0].set(jnp.nan))))
    after, metrics = trainer.compile_epoch(carry)(trainer.place(broken))
    assert float(metrics["nonfinite"]) == 1.0
    row = 0  # the first iteration's row holds world 3's broken step
    assert bool(after.replay.last[row, 3]) and not bool(after.replay.terminated[row, 3])  # a seam never sampled
    assert bool(jnp.all(jnp.isfinite(after.env.data.qpos))) and bool(jnp.all(jnp.isfinite(after.replay.reward)))
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(after.train.params))


# Corrupt checkpoints and the disk -----------------------------------------------------
def test_corrupt_newest_checkpoint_falls_back_to_the_previous_one(tiny_run, tmp_path, capsys):
    run_dir = tmp_path / "c"
    shutil.copytree(tiny_run, run_dir)  # checkpoints after epochs 2 and 4
    config = cli.load_run_config(run_dir)
    trainer = make_train(config)
    ckpt = Checkpointer(run_dir)
    assert ckpt.epochs() == [2, 4]
    _, good = ckpt.restore(trainer.init, trainer.root_key(), epoch=2)
    # Flip bytes in the largest data file of epoch 4 (the replay), as a bad disk would.
    files = sorted(
        (p for p in (run_dir / "checkpoints" / "4").rglob("*") if p.is_file()), key=lambda p: p.stat().st_size
    )
    blob = bytearray(files[-1].read_bytes())
    for i in range(len(blob) // 3, len(blob) // 3 + 64):
        blob[i] ^= 0xFF
    files[-1].write_bytes(bytes(blob))
    capsys.readouterr()
    epoch, carry = ckpt.restore(trainer.init, trainer.root_key())
    assert epoch == 2 and trees_equal(carry, good)
    assert "warning" in capsys.readouterr().err
    ckpt.close()


def test_a_disk_without_room_for_the_checkpoints_is_refused_before_training(tmp_path, capsys, monkeypatch):
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(cli.shutil, "disk_usage", lambda p: usage._replace(free=10 * 2**20))
    assert cli.main(["--runs-dir", str(tmp_path / "runs"), "--run-name", "x"]) == cli.EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "MiB free" in err and "--runs-dir" in err
    assert not (tmp_path / "runs" / "x").exists()


def test_a_runs_dir_that_cannot_be_created_is_refused(tmp_path, capsys):
    (tmp_path / "file").write_text("not a directory")
    assert cli.main(["--runs-dir", str(tmp_path / "file" / "runs")]) == cli.EXIT_USAGE
    assert "--runs-dir" in capsys.readouterr().err


# Interrupted processes -------------------------------------------------------------------
# The tiny run's own program (compiled once for the whole test run), saved after every
# epoch: a kill lands in an epoch, in writing its metrics or in saving its checkpoint.
EPOCHS = 30
TINY = SMALL + ["--epochs", str(EPOCHS), "--checkpoint-every-epochs", "1"]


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


def test_kill_9_at_random_moments_then_resume_matches_an_uninterrupted_run(tmp_path):
    runs = ["--runs-dir", str(tmp_path)]
    # The uninterrupted reference, in this process: its programs land in the shared
    # compilation cache, so the training processes below load them instead of compiling.
    assert cli.main(TINY + runs + ["--run-name", "full"]) == 0
    run_dir = tmp_path / "cut"
    rng = random.Random(0)
    args = TINY + runs + ["--run-name", "cut"]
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
    assert _train(["--resume", str(run_dir), "--no-progress"], stdout=subprocess.DEVNULL).wait(timeout=600) == 0
    config = cli.load_run_config(run_dir)
    trainer = make_train(config)
    (ea, a), (eb, b) = (Checkpointer(d).restore(trainer.init, trainer.root_key()) for d in (tmp_path / "full", run_dir))
    assert ea == eb == EPOCHS
    assert trees_equal(a, b)
    assert [r["epoch"] for r in read_metrics(run_dir / "metrics.jsonl")] == list(range(1, EPOCHS + 1))


def test_ctrl_c_saves_a_checkpoint_exits_0_and_says_how_to_resume(tmp_path):
    run_dir = tmp_path / "int"
    proc = _train(TINY + ["--runs-dir", str(tmp_path), "--run-name", "int", "--epochs", "1000"],
                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    assert _wait_for_checkpoint_after(run_dir, 0, proc)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0
    assert f"--resume {run_dir}" in out
    stopped = _latest(run_dir)
    assert 1 <= stopped < 1000
    rows = (run_dir / "metrics.jsonl").read_text().splitlines()
    assert len(rows) == stopped  # the epoch it finished was saved, nothing after
