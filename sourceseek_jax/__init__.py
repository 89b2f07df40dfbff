"""sourceseek_jax: Deep Q-learning source seeking in batched MJX drone worlds.

The names below are imported on first use, so ``sourceseek_jax.hostdevices``
can set up XLA's host devices before anything imports JAX.
"""

import importlib

_EXPORTS = {
    "AutoResetVecEnv": "sourceseek_jax.wrappers",
    "Config": "sourceseek_jax.config",
    "EnvConfig": "sourceseek_jax.config",
    "EnvState": "sourceseek_jax.env",
    "SourceSeekEnv": "sourceseek_jax.env",
    "TrainConfig": "sourceseek_jax.config",
    "default_config": "sourceseek_jax.config",
    "heat_signal": "sourceseek_jax.sensing",
    "ideal_config": "sourceseek_jax.config",
    "reward_terms": "sourceseek_jax.reward",
    "seed_config": "sourceseek_jax.config",
    "signal_strength": "sourceseek_jax.sensing",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'sourceseek_jax' has no attribute {name!r}")
