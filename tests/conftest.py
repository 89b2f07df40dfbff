import jax
import pytest

from sourceseek_jax.config import EnvConfig
from sourceseek_jax.env import SourceSeekEnv

# Run each pure function both as plain Python-on-JAX and compiled.
JIT_VARIANTS = pytest.mark.parametrize("variant", [lambda f: f, jax.jit], ids=["eager", "jit"])


@pytest.fixture(scope="session")
def env_config():
    return EnvConfig(num_envs=64)


@pytest.fixture(scope="session")
def env(env_config):
    return SourceSeekEnv(env_config)
