"""A Q-network written the way a user adds one: this module and one entry in ``config.NETWORKS``.

Linear in the observation (no convolution, no hidden layer): the smallest
network the learner can train, used by ``tests/test_networks.py`` to show
that acting, the loss, replay and sharding need nothing else of it.
"""

import flax.linen as nn

from sourceseek_jax.actions import NUM_ACTIONS


class LinearQ(nn.Module):
    @nn.compact
    def __call__(self, obs):
        return nn.Dense(NUM_ACTIONS)(obs)


def make(config):
    return LinearQ()
