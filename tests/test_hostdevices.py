"""The commands' persistent compilation cache (``hostdevices.configure_cache``)."""

import os
import subprocess
import sys

import pytest

from sourceseek_jax import hostdevices

# A fresh process: turns the cache on (before or after importing JAX, as train.py and
# evaluate do), compiles one program and prints the persistent cache's hits.
_COMPILE_ONCE = """
import sys
from sourceseek_jax import hostdevices
if sys.argv[1] == "after":
    import jax
print(hostdevices.configure_cache())
import jax
import jax.numpy as jnp
hits = []
jax.monitoring.register_event_listener(lambda name, **kw: hits.append(name))
jax.jit(lambda x: jnp.sin(x) @ x.T + 1.0).lower(jnp.ones((8, 8))).compile()
print(hits.count("/jax/compilation_cache/cache_hits"))
"""


def _fresh_process(when: str, xdg: str) -> tuple[str, int]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    env |= {"XDG_CACHE_HOME": xdg, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}
    out = subprocess.run(
        [sys.executable, "-c", _COMPILE_ONCE, when], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    return out[0], int(out[1])


@pytest.mark.parametrize("when", ["before", "after"])
def test_a_second_run_reads_back_what_the_first_compiled(tmp_path, when):
    path, hits = _fresh_process(when, str(tmp_path))
    assert path == str(tmp_path / "sourceseek_jax" / "xla")
    assert hits == 0
    written = [name for name in os.listdir(path) if name.endswith("-cache")]
    assert written  # the jitted program, and the arrays' own small programs
    assert _fresh_process(when, str(tmp_path)) == (path, len(written))  # every one read back


def test_the_cache_folder_is_the_users_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert hostdevices.cache_dir() == str(tmp_path / "sourceseek_jax" / "xla")
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert hostdevices.cache_dir() == str(tmp_path / "home" / ".cache" / "sourceseek_jax" / "xla")


@pytest.mark.parametrize("value", ["", "/somewhere/else"])
def test_jax_own_variable_wins(monkeypatch, value):
    """Set (an empty value turns the cache off), JAX_COMPILATION_CACHE_DIR is left as it is."""
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", value)
    assert hostdevices.configure_cache() is None
    assert os.environ["JAX_COMPILATION_CACHE_DIR"] == value


def test_no_cache_where_its_folder_cannot_be_made(monkeypatch, tmp_path):
    (tmp_path / "a_file").write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "a_file"))
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    assert hostdevices.configure_cache() is None
    assert "JAX_COMPILATION_CACHE_DIR" not in os.environ
