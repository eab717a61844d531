"""Boundary control shared by every solver: wall stresses, stiffness and the mode update
(`kernels`), and which of its kernels a loading step uses (`step_boundary`)."""
from __future__ import annotations

import numpy as np

from granular.boundary.kernels import HOLD, WALLS, WALLS_UNDRAINED

DRY = np.zeros(4)  # the dry kernels take a water array and ignore it


def step_boundary(state, step) -> tuple[int, np.ndarray]:
    """(kernel code for `boundary_update`, the water array it takes) of a loading step:
    boundary discs (or a periodic box) are held, walls are updated, with the pore water's
    stiffness when the step is undrained."""
    if not state.has_walls:
        return HOLD, DRY
    if step.undrained:
        return WALLS_UNDRAINED, state.water
    return WALLS, DRY
