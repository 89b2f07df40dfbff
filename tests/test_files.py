"""files: an atomic write leaves the old file or the new one, never half of one."""

import pytest

from sourceseek_jax.files import write_atomic


def test_text_bytes_and_writer(tmp_path):
    assert write_atomic(tmp_path / "a.json", "{}\n").read_text() == "{}\n"
    assert write_atomic(tmp_path / "b.bin", b"\x00\x01").read_bytes() == b"\x00\x01"
    out = write_atomic(tmp_path / "c.png", lambda p: p.write_text(p.suffix))
    assert out.read_text() == ".png"  # the writer sees the real suffix
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.bin", "c.png"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "eval.json"
    path.write_text("old")

    def fail(p):
        p.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomic(path, fail)
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["eval.json"]
