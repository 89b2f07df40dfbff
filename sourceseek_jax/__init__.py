"""sourceseek_jax: Deep Q-learning source seeking in batched MJX drone worlds."""

from sourceseek_jax.config import Config, EnvConfig, TrainConfig, default_config, seed_config
from sourceseek_jax.env import EnvState, SourceSeekEnv, observation_layout
from sourceseek_jax.reward import reward_terms
from sourceseek_jax.sensing import heat_signal, signal_strength
from sourceseek_jax.wrappers import AutoResetVecEnv

__all__ = [
    "AutoResetVecEnv",
    "EnvConfig",
    "EnvState",
    "SourceSeekEnv",
    "Config",
    "TrainConfig",
    "default_config",
    "heat_signal",
    "observation_layout",
    "reward_terms",
    "seed_config",
    "signal_strength",
]
