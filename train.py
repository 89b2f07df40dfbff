"""Train the source-seeking DQN: ``python train.py --num-envs 512`` (``--help`` lists every field)."""

import sys

from sourceseek_jax import hostdevices

if __name__ == "__main__":
    hostdevices.configure(hostdevices.devices_from_argv(sys.argv[1:]))  # before JAX is imported

    from sourceseek_jax.cli import main

    sys.exit(main())
