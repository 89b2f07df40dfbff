"""The world axis sharded over two host devices computes what one device does."""

import dataclasses
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax import launch, replay, runs, sharding
from sourceseek_jax.agents.dqn.train import make_train

from .conftest import TINY_ARGV, extend_run, tiny_config

pytestmark = pytest.mark.skipif(len(jax.devices()) < 2, reason="needs two XLA devices (tests/conftest.py sets them)")

SMALL = tiny_config()


def _random_replay(rows, worlds, seed=0):
    rng = np.random.default_rng(seed)
    state = replay.init(rows, worlds, 3)
    for _ in range(rows + 3):  # wraps
        term = rng.random(worlds) < 0.1
        state = replay.add(
            state,
            jnp.asarray(rng.normal(size=(worlds, 3)), jnp.float32),
            jnp.asarray(rng.integers(0, 7, worlds)),
            jnp.asarray(rng.normal(size=worlds), jnp.float32),
            jnp.asarray(term),
            jnp.asarray(term | (rng.random(worlds) < 0.1)),
        )
    return state


@pytest.mark.parametrize("batch_size", [16, 4, 48])
def test_sharded_sample_is_the_plain_sample(batch_size):
    state = _random_replay(rows=12, worlds=8)
    mesh = sharding.make_mesh(2)
    placed = sharding.Placement(mesh, sharding.replay_columns).put(state)
    key = jax.random.key(7)
    plain = jax.jit(lambda s, k: replay.sample(s, k, batch_size, 3, 0.9))(state, key)
    split = jax.jit(lambda s, k: sharding.sample_sharded(mesh, s, k, batch_size, 3, 0.9))(placed, key)
    assert split.obs.sharding.spec[0] == sharding.WORLDS  # each device drew its own share
    for field in dataclasses.fields(replay.Batch):
        np.testing.assert_array_equal(np.asarray(getattr(split, field.name)), np.asarray(getattr(plain, field.name)))


def test_sharded_sequences_are_the_plain_sequences():
    from .test_memory import _episodes_replay

    state, _ = _episodes_replay(rows=12, steps=15, worlds=8)
    mesh = sharding.make_mesh(2)
    placed = sharding.Placement(mesh, sharding.replay_columns).put(state)
    assert placed.memory.sharding.spec[1] == sharding.WORLDS  # the stored memory lives with its worlds
    key = jax.random.key(7)
    plain = jax.jit(lambda s, k: sharding.sampler(None, sequences=True)(s, k, 16, 5))(state, key)
    split = jax.jit(lambda s, k: sharding.sampler(mesh, sequences=True)(s, k, 16, 5))(placed, key)
    assert split.obs.sharding.spec[0] == sharding.WORLDS
    for field in dataclasses.fields(replay.Sequences):
        np.testing.assert_array_equal(np.asarray(getattr(split, field.name)), np.asarray(getattr(plain, field.name)))


@pytest.mark.float_sensitive
def test_one_and_two_devices_train_alike():
    one = make_train(SMALL, sharding.make_mesh(1))
    start1 = one.placement.init(one.init, one.root_key())
    carry1, m1 = one.placement.compile_epoch(one.run_epoch, start1)(
        start1
    )  # the CLI's program with --devices 1 (resumed below too)
    two = make_train(SMALL, sharding.make_mesh(2))
    start = two.placement.init(two.init, two.root_key())
    assert start.env.obs.sharding.spec[0] == sharding.WORLDS
    assert start.replay.obs.sharding.spec[1] == sharding.WORLDS
    carry2, m2 = two.placement.compile_epoch(two.run_epoch, start)(start)
    assert carry2.env.obs.sharding.spec[0] == sharding.WORLDS  # stays split through the loop
    # The worlds take the same actions and finish the same episodes.
    np.testing.assert_array_equal(np.asarray(carry1.replay.action), np.asarray(carry2.replay.action))
    np.testing.assert_array_equal(np.asarray(carry1.replay.last), np.asarray(carry2.replay.last))
    assert float(m1["episodes"]) == float(m2["episodes"])
    # Not bit for bit: XLA compiles the physics for 8 worlds per device instead of 16 and
    # rounds some float32 sums differently; a dozen control steps drift by about 2e-5.
    np.testing.assert_allclose(np.asarray(carry1.env.obs), np.asarray(carry2.env.obs), rtol=1e-4, atol=1e-4)
    # The gradient is also summed in another order over two devices.
    for a, b in zip(jax.tree.leaves(carry1.train.params), jax.tree.leaves(carry2.train.params), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(float(m1["loss"]), float(m2["loss"]), rtol=1e-4)


def test_counts_that_do_not_split_are_refused_or_avoided():
    mesh = sharding.make_mesh(2)
    with pytest.raises(sharding.ShardingError, match="num_envs"):
        sharding.check_divisible(mesh, num_envs=15, batch_size=15)
    with pytest.raises(sharding.ShardingError, match="batch_size"):
        sharding.check_divisible(mesh, num_envs=16, batch_size=9)
    with pytest.raises(sharding.ShardingError, match="--devices"):
        sharding.make_mesh(len(jax.devices()) + 1)
    assert sharding.auto_mesh(num_envs=15, batch_size=15).size == 1
    assert sharding.auto_mesh(num_envs=16, batch_size=16).size == 2


TINY = TINY_ARGV + ["--epochs", "2", "--checkpoint-every-epochs", "1"]


@pytest.mark.parametrize(
    ("extra", "field"), [(["--devices", "3"], "--devices"), (["--devices", "2", "--num-envs", "15"], "num_envs")]
)
def test_cli_refuses_device_counts_that_do_not_fit(tmp_path, capsys, extra, field):
    assert launch.main(TINY + ["--runs-dir", str(tmp_path), "--run-name", "bad"] + extra) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and field in err
    assert not (tmp_path / "bad").exists()


def test_checkpoint_from_two_devices_resumes_on_one(tiny_run, tmp_path):
    run_dir = tmp_path / "r"
    shutil.copytree(tiny_run, run_dir)  # trained by the CLI on both devices (16 worlds split)
    config = runs.load_run_config(run_dir)
    assert launch.device_mesh(config, None).size == 2
    longer = extend_run(run_dir, 1)  # the same run continued for another epoch, on one device
    assert launch.main(["--resume", str(run_dir), "--devices", "1", "--no-progress"]) == 0
    run = runs.load_run(run_dir)
    epoch, carry = run.epoch, run.carry
    assert (
        run.config == longer
        and epoch == longer.train.epochs
        and int(carry.iteration) == epoch * config.train.iterations_per_epoch
    )
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(carry.train.params))
