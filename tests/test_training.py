"""Small end-to-end runs: learning on an easy world, seeds, resume, determinism, numeric faults."""

import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax import cli, launch, runs
from sourceseek_jax.agents.dqn.networks import make_policy
from sourceseek_jax.agents.dqn.train import make_train
from sourceseek_jax.checkpoint import BEST, Checkpointer, trees_equal
from sourceseek_jax.config import Config, EnvConfig, TrainConfig
from sourceseek_jax.heldout import evaluate_policies
from sourceseek_jax.training import EXIT_NONFINITE, TIMING_FIELDS, make_validation, read_metrics, run_training

from .conftest import RUN_BOUND, TINY_ARGV, TINY_RUN_ARGV, extend_run, tiny_config


class _StopAfter:
    """Stands in for Ctrl-C: asks to stop once ``epochs`` lines are in metrics.jsonl."""

    def __init__(self, run_dir, epochs):
        self.path, self.epochs = run_dir / "metrics.jsonl", epochs

    @property
    def requested(self):
        return self.path.is_file() and len(self.path.read_text().splitlines()) >= self.epochs


def _final_state(run_dir):
    run = runs.load_run(run_dir)
    return run.epoch, run.carry


def test_run_directory_contents(tiny_run):
    for name in ("config.json", "metrics.jsonl", "return.png", "loss.png", "success.png", "val_success.png"):
        assert (tiny_run / name).is_file(), name
    rows = read_metrics(tiny_run / "metrics.jsonl")
    assert [r["epoch"] for r in rows] == [1, 2, 3, 4]
    # The learning curve: every --eval-every 2 epochs, and the time since the start on every line.
    assert [r["epoch"] for r in rows if "val_success_rate" in r] == [2, 4]
    assert all(0 <= r["val_success_rate"] + r["val_collision_rate"] <= 1 for r in rows if "val_success_rate" in r)
    assert all(b["elapsed_s"] > a["elapsed_s"] for a, b in zip(rows, rows[1:], strict=False))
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
    cfg = runs.load_run_config(tiny_run)
    assert rows[-1]["env_steps"] == 4 * cfg.train.iterations_per_epoch * cfg.env.num_envs
    assert Checkpointer(tiny_run).latest_epoch() == 4
    # The carry of the best validation is kept apart: the first epoch with the fewest search steps (each
    # world's steps to find, a world not found counting its step limit), between 1 and the longest limit.
    val = {r["epoch"]: r["val_search_steps"] for r in rows if "val_search_steps" in r}
    assert all(1 <= v <= cfg.env.max_episode_steps for v in val.values())
    best_epoch = min(val, key=lambda e: (val[e], e))
    assert Checkpointer(tiny_run, keep=1, folder=BEST).epochs() == [best_epoch]
    assert runs.load_run(tiny_run, best=True).epoch == best_epoch


def test_interrupted_and_resumed_run_matches_bit_for_bit(tiny_run, tmp_path, capsys):
    config, args = cli.parse_args(TINY_RUN_ARGV + ["--runs-dir", str(tmp_path), "--run-name", "cut"])
    run_dir = runs.prepare_run_dir(config, args)
    mesh = launch.device_mesh(config, None)  # the devices launch.main picks
    stop = _StopAfter(run_dir, 1)
    assert run_training(config, run_dir, resume=False, progress=False, interrupt=stop, mesh=mesh) == 0
    assert Checkpointer(run_dir).latest_epoch() == 1  # the interrupt saved a checkpoint first
    # Metrics written after the last checkpoint (as after a kill -9) are dropped on resume.
    with (run_dir / "metrics.jsonl").open("a") as f:
        f.write(json.dumps({"epoch": 2, "stale": True}) + "\n")
    capsys.readouterr()
    assert launch.main(["--resume", str(run_dir), "--no-progress"]) == 0
    # The end of the run says how to evaluate it and how to watch it, as the user ran the command.
    done = capsys.readouterr().out.strip().splitlines()[-1]
    assert f"python -m sourceseek_jax.evaluate --run {run_dir}" in done
    assert f"python -m sourceseek_jax.render --run {run_dir}" in done
    (e1, a), (e2, b) = _final_state(tiny_run), _final_state(run_dir)
    assert e1 == e2 == 4
    assert trees_equal(a.train.params, b.train.params)
    assert trees_equal(a, b)  # replay, worlds, keys and counters too

    def strip(rows):
        return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]

    assert strip(read_metrics(tiny_run / "metrics.jsonl")) == strip(read_metrics(run_dir / "metrics.jsonl"))


def test_same_config_and_seed_give_identical_metrics(tiny_run, tmp_path):
    assert launch.main(TINY_RUN_ARGV + ["--runs-dir", str(tmp_path), "--run-name", "again"]) == 0
    a = read_metrics(tiny_run / "metrics.jsonl")
    b = read_metrics(tmp_path / "again" / "metrics.jsonl")
    assert [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in a] == [
        {k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in b
    ]


def test_tensorboard_event_files_hold_the_metrics(tiny_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tiny_run / "tensorboard"))
    events.Reload()
    rows = read_metrics(tiny_run / "metrics.jsonl")
    for name in ("loss", "success_rate", "mean_return", "epsilon", "val_success_rate", "val_collision_rate"):
        logged = [(r["env_steps"], r[name]) for r in rows if r.get(name) is not None]
        got = [(e.step, e.value) for e in events.Scalars(name)]
        assert [s for s, _ in got] == [s for s, _ in logged], name
        np.testing.assert_allclose([v for _, v in got], [v for _, v in logged], rtol=1e-6, err_msg=name)


def test_the_learning_curve_is_the_greedy_agent_on_the_first_validation_worlds():
    from sourceseek_jax.sharding import make_mesh

    # Short episodes: an untrained agent both collides and times out, so the rates are not 0 or 1.
    env = EnvConfig(num_envs=16, num_trees=10, max_episode_steps=25)
    config = Config(env=env, train=TrainConfig(replay_capacity=256, batch_size=16, hidden=(32, 16), eval_episodes=64))
    trainer = make_train(config, make_mesh(2))
    params = jax.jit(trainer.init)(trainer.root_key()).train.params
    success, collision, search_steps = (float(x) for x in make_validation(trainer)(params))
    row = evaluate_policies(env, {"agent": make_policy(trainer.network, params)}, 64, eval_seed=0, split="val")["agent"]
    assert (success, collision) == (row["success_rate"], row["collision_rate"])
    # Steps to find over every world, one not found counting its step limit (the same worlds' records).
    worlds = row["per_world"]
    caps = [
        25 if outcome != "found" else steps for outcome, steps in zip(worlds["outcome"], worlds["steps"], strict=True)
    ]
    assert search_steps == pytest.approx(np.mean(caps), rel=1e-5)
    assert 0 < collision < 1


@pytest.mark.float_sensitive
def test_seeds_differ_and_seed_i_alone_reproduces_seed_i():
    base = tiny_config(num_seeds=2, seed=3)
    batch = make_train(base)
    carry, _ = jax.jit(batch.run_epoch)(jax.jit(batch.init)(batch.root_key()))
    p0, p1 = (jax.tree.map(lambda x, i=i: x[i], carry.train.params) for i in (0, 1))
    assert not trees_equal(p0, p1)
    assert not np.array_equal(np.asarray(carry.env.obs[0]), np.asarray(carry.env.obs[1]))
    alone = make_train(tiny_config(seed=4), launch.device_mesh(base, None))
    start = alone.placement.init(alone.init, alone.root_key())
    single, _ = alone.placement.compile_epoch(alone.run_epoch, start)(
        start
    )  # the CLI's program (both devices), which tiny_run compiled
    # vmap and the split over devices may reorder float32 operations, so states agree
    # to rounding; the trajectory itself (every action taken, every episode end) is identical.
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


@pytest.mark.slow
@pytest.mark.float_sensitive
def test_learns_an_easy_world_to_at_least_95_percent():
    trainer = make_train(EASY)
    carry, _ = jax.jit(trainer.train, compiler_options=RUN_BOUND)(trainer.root_key())
    rows = evaluate_policies(EASY.env, {"agent": make_policy(trainer.network, carry.train.params)}, 200, 0)
    assert rows["agent"]["success_rate"] >= 0.95, rows["agent"]


def test_a_target_validation_success_stops_the_run_with_a_checkpoint(tmp_path, monkeypatch, capsys):
    from sourceseek_jax import training
    from sourceseek_jax.sharding import Placement

    # The loop's stopping rule alone: an epoch that changes nothing, and validations that give 0.5, then 0.97.
    quiet = {k: np.float32(0) for k in ("episodes", "return_sum", "successes", "collisions", "q_mean", "nonfinite")}
    unchanged = lambda self, run_epoch, carry: lambda c: (c, {**quiet, "loss": np.float32(0.1)})  # noqa: E731
    monkeypatch.setattr(Placement, "compile_epoch", unchanged)
    rates = iter([(0.5, 0.1, 30.0), (0.97, 0.0, 20.0), (1.0, 0.0, 18.0)])
    monkeypatch.setattr(training, "make_validation", lambda trainer: lambda params: next(rates))
    argv = TINY_ARGV + ["--epochs", "8", "--eval-every", "2", "--checkpoint-every-epochs", "10"]
    config, args = cli.parse_args(argv + ["--target-success", "0.95", "--runs-dir", str(tmp_path), "--run-name", "t"])
    run_dir = runs.prepare_run_dir(config, args)
    assert run_training(config, run_dir, resume=False, progress=False, interrupt=_StopAfter(run_dir, 99)) == 0
    rows = read_metrics(run_dir / "metrics.jsonl")
    assert [r["epoch"] for r in rows] == [1, 2, 3, 4]
    assert [r.get("val_success_rate") for r in rows] == [None, 0.5, None, 0.97]
    assert all(r["unix_time_s"] > 1.7e9 for r in rows)
    assert Checkpointer(run_dir).latest_epoch() == 4
    assert Checkpointer(run_dir, keep=1, folder=BEST).epochs() == [4]
    out = capsys.readouterr().out
    assert "reached the target validation success 0.95 (0.970) at epoch 4 of 8" in out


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
    assert launch.main(["--resume", str(run_dir), "--no-progress"]) == EXIT_NONFINITE
    err = capsys.readouterr().err
    assert "non-finite in epoch 5" in err and "epoch 4, is kept" in err
    assert Checkpointer(run_dir).epochs() == [2, 4]  # epoch 5 was not saved
    assert [r["epoch"] for r in read_metrics(run_dir / "metrics.jsonl")] == [1, 2, 3, 4]  # nor logged
    _, kept = Checkpointer(run_dir).restore(trainer.init, trainer.root_key())
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(kept.train.params))


def test_a_world_with_broken_physics_is_reset_counted_and_kept_out_of_learning():
    # The tiny run's own program on both devices (the CLI's; compiled once by the test above).
    config, _ = cli.parse_args(TINY_ARGV)  # learning from iteration 4, after the broken step is stored
    trainer = make_train(config, launch.device_mesh(config, None))
    carry = trainer.placement.init(trainer.init, trainer.root_key())
    data = carry.env.data
    broken = carry.replace(env=carry.env.replace(data=data.replace(qvel=data.qvel.at[3, 0].set(jnp.nan))))
    after, metrics = trainer.placement.compile_epoch(trainer.run_epoch, carry)(trainer.placement.put(broken))
    assert float(metrics["nonfinite"]) == 1.0
    row = 0  # the first iteration's row holds world 3's broken step
    assert bool(after.replay.last[row, 3]) and not bool(after.replay.terminated[row, 3])  # a seam never sampled
    assert bool(jnp.all(jnp.isfinite(after.env.data.qpos))) and bool(jnp.all(jnp.isfinite(after.replay.reward)))
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(after.train.params))
