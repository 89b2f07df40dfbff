"""Train the source-seeking DQN: ``python train.py --num-envs 512`` (``--help`` lists every field)."""

import sys

from sourceseek_jax.cli import main

if __name__ == "__main__":
    sys.exit(main())
