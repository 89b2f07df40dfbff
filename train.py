"""Train the source-seeking DQN: ``python train.py --num-envs 512`` (``--help`` lists every field).

The same command is installed as ``sourceseek-train``.
"""

import sys

from sourceseek_jax.commands import train

if __name__ == "__main__":
    sys.exit(train())
