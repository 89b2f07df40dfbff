"""The README stays true: its snippet runs and its observation table is the declared one."""

import jax
import jax.numpy as jnp
import pytest


@pytest.mark.float_sensitive
def test_readme_snippet_steps_512_worlds():
    import sourceseek_jax as ss

    env = ss.SourceSeekEnv(ss.EnvConfig(num_envs=512))
    vec = ss.AutoResetVecEnv(env)
    states = jax.jit(vec.reset)(jax.random.split(jax.random.key(0), 512))
    states = jax.jit(vec.step)(states, jnp.zeros(512, jnp.int32))
    assert states.obs.shape == (512, env.observation_size)


def test_readme_shows_the_declared_observation_table():
    from pathlib import Path

    from sourceseek_jax import observation

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    assert observation.markdown_table() in readme


def test_readme_layout_names_every_module():
    from pathlib import Path

    from .test_layout import LAYERS

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    layout = readme[readme.index("## Layout") :]
    packages = {"agents", "agents.dqn"}  # their modules are listed
    missing = [m for m in LAYERS if m not in packages and f"`{m.replace('.', '/')}.py`" not in layout]
    assert not missing, missing
