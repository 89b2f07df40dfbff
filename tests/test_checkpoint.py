"""checkpoint: a damaged newest checkpoint falls back to the previous intact one; another layout does not."""

import shutil

import jax
import jax.numpy as jnp
import pytest

from sourceseek_jax import runs
from sourceseek_jax.agents.dqn.train import make_train
from sourceseek_jax.checkpoint import Checkpointer, CheckpointLayoutError, trees_equal


# Corrupt checkpoints and the disk -----------------------------------------------------
# A restore that fails on a corrupt file can leave tensorstore reads in flight whose
# callbacks land on the event loop orbax has already closed ("Event loop is closed",
# raised where nobody can catch it).  That race is theirs and harmless here: what this
# test checks (the fallback, the restored values, the warning) is asserted below.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_corrupt_newest_checkpoint_falls_back_to_the_previous_one(tiny_run, tmp_path, capsys):
    run_dir = tmp_path / "c"
    shutil.copytree(tiny_run, run_dir)  # checkpoints after epochs 2 and 4
    config = runs.load_run_config(run_dir)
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


def test_a_leaf_of_another_shape_is_another_layout_named_at_once(tmp_path, capsys):
    # A network whose input grew: the same leaves, one of them wider.  Every checkpoint of such a run
    # has the old shape, so the restore names the leaf instead of falling back through them.
    ckpt = Checkpointer(tmp_path / "r", keep=2)
    for epoch in (1, 2):
        ckpt.save(epoch, {"bias": jnp.zeros(2), "kernel": jnp.ones((117, 4))})
    capsys.readouterr()
    with pytest.raises(CheckpointLayoutError) as err:
        ckpt.restore(lambda key: {"bias": jnp.zeros(2), "kernel": jnp.ones((121, 4))}, jax.random.key(0))
    ckpt.close()
    message = str(err.value)
    assert "another layout: ['kernel'] is (117, 4) where this config needs (121, 4)" in message, message
    assert f"{tmp_path / 'r' / 'checkpoints' / '2'}" in message and "\n" not in message
    assert "trying an older checkpoint" not in capsys.readouterr().err
