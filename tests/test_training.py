"""Small end-to-end runs: learning on an easy world, seeds, resume, determinism, the CLI."""

import json

import jax
import numpy as np
import pytest

from sourceseek_jax import cli
from sourceseek_jax.checkpoint import Checkpointer, trees_equal
from sourceseek_jax.config import Config, EnvConfig, TrainConfig
from sourceseek_jax.dqn import make_train
from sourceseek_jax.evaluate import agent_policy, evaluate_policies
from sourceseek_jax.training import TIMING_FIELDS, read_metrics, run_training

from .conftest import TINY_ARGV, tiny_config

TINY = TINY_ARGV + ["--epochs", "4", "--checkpoint-every-epochs", "2"]


class _StopAfter:
    """Stands in for Ctrl-C: asks to stop once ``epochs`` lines are in metrics.jsonl."""

    def __init__(self, run_dir, epochs):
        self.path, self.epochs = run_dir / "metrics.jsonl", epochs

    @property
    def requested(self):
        return self.path.is_file() and len(self.path.read_text().splitlines()) >= self.epochs


def _final_params(run_dir):
    config = cli.load_run_config(run_dir)
    trainer = make_train(config)
    ckpt = Checkpointer(run_dir)
    epoch, carry = ckpt.restore(trainer.init, trainer.root_key())
    ckpt.close()
    return epoch, carry


@pytest.fixture(scope="module")
def full_run(tiny_run):
    return tiny_run  # conftest.py: TINY through the CLI


def test_run_directory_contents(full_run):
    for name in ("config.json", "metrics.jsonl", "return.png", "loss.png", "success.png"):
        assert (full_run / name).is_file(), name
    rows = read_metrics(full_run / "metrics.jsonl")
    assert [r["epoch"] for r in rows] == [1, 2, 3, 4]
    for key in (
        "env_steps",
        "updates",
        "episodes",
        "mean_return",
        "success_rate",
        "collision_rate",
        "loss",
        "epsilon",
        "learning_rate",
        "env_steps_per_s",
    ):
        assert key in rows[-1]
    cfg = cli.load_run_config(full_run)
    assert rows[-1]["env_steps"] == 4 * cfg.train.iterations_per_epoch * cfg.env.num_envs
    assert Checkpointer(full_run).latest_epoch() == 4


def test_interrupted_and_resumed_run_matches_bit_for_bit(full_run, tmp_path):
    config, args = cli.parse_args(TINY + ["--runs-dir", str(tmp_path), "--run-name", "cut"])
    run_dir = cli.prepare_run_dir(config, args)
    mesh = cli.device_mesh(config, None)  # the devices cli.main picks
    stop = _StopAfter(run_dir, 1)
    assert run_training(config, run_dir, resume=False, progress=False, interrupt=stop, mesh=mesh) == 0
    assert Checkpointer(run_dir).latest_epoch() == 1  # the interrupt saved a checkpoint first
    # Metrics written after the last checkpoint (as after a kill -9) are dropped on resume.
    with (run_dir / "metrics.jsonl").open("a") as f:
        f.write(json.dumps({"epoch": 2, "stale": True}) + "\n")
    assert cli.main(["--resume", str(run_dir), "--no-progress"]) == 0
    (e1, a), (e2, b) = _final_params(full_run), _final_params(run_dir)
    assert e1 == e2 == 4
    assert trees_equal(a.train.params, b.train.params)
    assert trees_equal(a, b)  # replay, worlds, keys and counters too

    def strip(rows):
        return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]

    assert strip(read_metrics(full_run / "metrics.jsonl")) == strip(read_metrics(run_dir / "metrics.jsonl"))


def test_same_config_and_seed_give_identical_metrics(full_run, tmp_path):
    assert cli.main(TINY + ["--runs-dir", str(tmp_path), "--run-name", "again"]) == 0
    a = read_metrics(full_run / "metrics.jsonl")
    b = read_metrics(tmp_path / "again" / "metrics.jsonl")
    assert [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in a] == [
        {k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in b
    ]


@pytest.mark.float_sensitive
def test_seeds_differ_and_seed_i_alone_reproduces_seed_i():
    base = tiny_config(num_seeds=2, seed=3)
    batch = make_train(base)
    carry, _ = jax.jit(batch.run_epoch)(jax.jit(batch.init)(batch.root_key()))
    p0, p1 = (jax.tree.map(lambda x, i=i: x[i], carry.train.params) for i in (0, 1))
    assert not trees_equal(p0, p1)
    assert not np.array_equal(np.asarray(carry.env.obs[0]), np.asarray(carry.env.obs[1]))
    alone = make_train(tiny_config(seed=4))
    start = alone.init_placed(alone.root_key())
    single, _ = alone.compile_epoch(start)(start)  # the CLI's one-device program, which other tests compile too
    # vmap may reorder float32 operations, so states agree to rounding; the
    # trajectory itself (every action taken, every episode end) is identical.
    np.testing.assert_array_equal(np.asarray(single.replay.action), np.asarray(carry.replay.action[1]))
    np.testing.assert_array_equal(np.asarray(single.replay.last), np.asarray(carry.replay.last[1]))
    np.testing.assert_allclose(np.asarray(single.env.obs), np.asarray(carry.env.obs[1]), rtol=1e-4, atol=1e-5)
    for x, y in zip(jax.tree.leaves(single.train.params), jax.tree.leaves(p1), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-4, atol=1e-5)


# An easy world, learned to 0.99-1.00 by each of four seeds under each of SSE4.2,
# AVX2 and AVX-512 (docs/testing.md), so the threshold holds with margin whatever
# instruction set XLA compiles for; a learner that does not learn (learning rate
# 1e-9) gets 0.07.  No trunks, a small arena, the source at the drone's flight
# height and a 3 m goal radius; 128 worlds, 4 updates per iteration.  The clearance terms are
# off: they exist for trunks, and in a 16 m arena the walls would keep the drone
# inside their margin much of the time.
EASY = Config(
    env=EnvConfig(num_envs=128, num_trees=0, arena_size_m=16.0, min_source_distance_m=3.0, source_height_m=2.0,
                  goal_radius_m=3.0),
    train=TrainConfig(epochs=30, iterations_per_epoch=50, replay_capacity=256 * 128, batch_size=256,
                      updates_per_iteration=4, eps_stop_decay=200.0, learning_starts=10, hidden=(64, 64),
                      conv_features=(8, 8, 8), learning_rate=1e-3, distance_shaping=0.3, clearance_shaping=0.0,
                      clearance_penalty=0.0),
)  # fmt: skip


@pytest.mark.float_sensitive
def test_learns_an_easy_world_to_at_least_95_percent():
    trainer = make_train(EASY)
    carry, _ = jax.jit(trainer.train)(trainer.root_key())
    rows = evaluate_policies(EASY.env, {"agent": agent_policy(trainer.network, carry.train.params)}, 200, 0)
    assert rows["agent"]["success_rate"] >= 0.95, rows["agent"]


# Command line -------------------------------------------------------------------
@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--num-envs", "0"], "--num-envs"),
        (["--num-env", "5"], "did you mean --num-envs"),
        (["--gamma", "1.5"], "--gamma"),
        (["--loss", "l1"], "--loss"),
        (["--hidden", "a,b"], "--hidden"),
        (["--double-dqn", "maybe"], "--double-dqn"),
        (["--preset", "best"], "--preset"),
        (["--control-period-s", "0.03"], "--control-period-s"),
        (["--replay-capacity", "10"], "--replay-capacity"),
    ],
)
def test_bad_arguments_one_line_exit_2_nothing_written(argv, needle, tmp_path, capsys):
    assert cli.main(argv + ["--runs-dir", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "runs").exists()


def test_help_lists_every_field_with_its_default(capsys):
    import dataclasses

    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for cls in (EnvConfig, TrainConfig):
        for field in dataclasses.fields(cls):
            assert "--" + field.name.replace("_", "-") in text, field.name
    assert "(default: 512)" in text


def test_existing_run_directory_is_not_overwritten(full_run, capsys):
    before = (full_run / "metrics.jsonl").read_text()
    assert cli.main(TINY + ["--runs-dir", str(full_run.parent), "--run-name", full_run.name]) == 2
    assert "exists" in capsys.readouterr().err
    assert (full_run / "metrics.jsonl").read_text() == before


def test_resume_errors_name_the_path(tmp_path, capsys):
    assert cli.main(["--resume", str(tmp_path / "nope")]) == 2
    assert str(tmp_path / "nope") in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert cli.main(["--resume", str(tmp_path / "empty")]) == 2
    assert "config.json" in capsys.readouterr().err
