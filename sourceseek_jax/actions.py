"""The seven discrete actions of the seed report, declared once.

Each action holds a velocity set-point for one control period: a unit
direction times ``EnvConfig.scaling_factor_mps``.  Imports only numpy.
"""

from __future__ import annotations

import numpy as np

#: Unit velocity set-point of each action: +x, +y, +z, -x, -y, -z, hover (seed listing 4).
DIRECTIONS = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1], [0, 0, 0]], np.float32)
NAMES = ("+x", "+y", "+z", "-x", "-y", "-z", "hover")
NUM_ACTIONS = len(DIRECTIONS)
HOVER = NAMES.index("hover")

#: The horizontal actions (+x, +y, -x, -y), in the order of their headings.
HORIZONTAL = np.flatnonzero((DIRECTIONS[:, 2] == 0) & np.any(DIRECTIONS[:, :2] != 0, axis=1)).astype(np.int32)
#: Heading of each horizontal action, counter-clockwise from +x, in half turns (units of pi): 0, 0.5, 1, 1.5.
HORIZONTAL_HALF_TURNS = np.mod(np.arctan2(DIRECTIONS[HORIZONTAL, 1], DIRECTIONS[HORIZONTAL, 0]) / np.pi, 2.0).astype(
    np.float32
)
