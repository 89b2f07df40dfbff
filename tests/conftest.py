import os

# Two XLA host devices, so the sharded code paths run on CPU; set before JAX starts.
if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()

import jax  # noqa: E402
import jax.numpy as jnp
import pytest

from sourceseek_jax.config import EnvConfig
from sourceseek_jax.env import SourceSeekEnv
from sourceseek_jax.forest import Forest

# Run each pure function both as plain Python-on-JAX and compiled.
JIT_VARIANTS = pytest.mark.parametrize("variant", [lambda f: f, jax.jit], ids=["eager", "jit"])


@pytest.fixture(scope="session")
def env_config():
    return EnvConfig(num_envs=64)


@pytest.fixture(scope="session")
def env(env_config):
    return SourceSeekEnv(env_config)


def make_forest(xy, radius, height=20.0) -> Forest:
    """A hand-built forest: trunk centres (T, 2) and scalar or per-trunk radius and height."""
    xy = jnp.asarray(xy, jnp.float32).reshape(-1, 2)
    n = xy.shape[0]
    return Forest(
        xy=xy,
        radius=jnp.broadcast_to(jnp.asarray(radius, jnp.float32), (n,)),
        height=jnp.broadcast_to(jnp.asarray(height, jnp.float32), (n,)),
        active=jnp.ones((n,), bool),
    )
