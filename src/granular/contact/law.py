"""The contact law's parameters: the law table every solver's contacts obey.

`law[k] = (kn, kt, tan_phi, c)` for contact class k: DISC_DISC (0) or DISC_WALL (1)
(`granular.contact.kernels.contact_class`); kn, kt [dyn/cm], tan_phi the tangent of the
friction angle, c the cohesion [dyn]. The law itself (no tension, the Coulomb cap with
cohesion, the incremental tangential spring) is `granular.contact.kernels.apply_law`;
the kernels read the table's columns by the names below.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from granular.scene import Scene

#: columns of a law-table row
KN, KT, TAN_PHI, COHESION = range(4)
#: rows: the contact classes
DISC_DISC, DISC_WALL = 0, 1


def law_table(scene: "Scene", friction: str = "test") -> np.ndarray:
    """(2, 4) law table (kn, kt, tan_phi, c) for disc-disc and disc-wall contacts; friction
    "preparation" takes the disc-disc friction angle of the preparation."""
    m = scene.materials
    dd, dw = m.disc_disc, m.disc_wall
    phi = dd.friction_deg
    if friction == "preparation":
        phi = m.preparation_friction_deg
    law = np.zeros((2, 4))
    law[DISC_DISC] = (dd.kn, dd.kt, math.tan(math.radians(phi)), dd.cohesion)
    law[DISC_WALL] = (dw.kn, dw.kt, dw.tan_phi, dw.cohesion)
    return law
