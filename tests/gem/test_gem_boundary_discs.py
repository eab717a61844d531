"""Boundary elements with the shape of grains (paper Fig. 4), moved by Eq. 16."""
import math

import numpy as np
import pytest

from conftest import KN, make, run_steps, strain_stage
from gem.solver import GEMSolver
from granular.analysis import boundary_stress, body_force_stress, contact_stress
from granular.protocols import programme
from granular.scene import parse_scene
from granular.start import initial_state


def test_disc_squeezed_by_two_boundary_discs_exact_force_and_eq19_stress():
    r = 0.5
    de = 1e-3
    # free disc at the origin; boundary discs left and right touch it, two more far above and
    # below close the boundary polygon
    x = [[0, 0], [-1, 0], [1, 0], [0, 3], [0, -3]]
    scene, st = make(strain_stage(dex=de), x, [r] * 5, boundary=[0, 1, 1, 1, 1],
                     solver="accuracy = 0.01\n", boundary_kind="discs")
    run_steps(scene, st)
    d = 1.0 * math.exp(-de)          # where Eq. 16 moved the side discs' centres
    delta = 2 * r - d                # each contact's overlap
    p = st.pairs
    a = p.active()
    assert len(a) == 2
    assert np.allclose(p.fn[a], KN * delta, rtol=1e-6)
    assert np.allclose(st.x[0], 0.0, atol=1e-9)
    # Eq. 19: the side discs are held by +-kn delta at +-d; area of the polygon of centres
    A = 0.5 * (2 * d) * 6.0
    assert st.area() == pytest.approx(A, rel=1e-12)
    s = boundary_stress(st)
    assert s[0] == pytest.approx(2 * KN * delta * d / A, rel=1e-6)
    assert s[1] == pytest.approx(0.0, abs=1e-9)


FRAME = """
[scene]
name = "frame"
[specimen]
generator = "polydisperse"
n_discs = 40
diameters = [0.6, 0.9, 1.2]
solid_fraction = 0.6
seed = 5
boundary_disc_diameter = 0.9
[materials]
disc_disc = { kn = 1e8, kt = 7e7, friction_deg = 25.0 }
disc_wall = { kn = 1e8, kt = 7e7, friction_deg = 0.0 }
[body_force]
weight_per_area = 1.5e3
[boundary]
kind = "discs"
[[stages]]
kind = "strain"
d_eps_x = 2e-3
d_eps_y = 2e-3
steps = 15
"""


def test_frame_of_boundary_discs_compresses_a_packing_and_stresses_agree():
    scene = parse_scene(FRAME)
    st = initial_state(scene)
    assert st.kinematic.sum() > 10 and not st.has_walls
    solver = GEMSolver(scene)
    for step in programme(scene):
        stats = solver.solve_step_inplace(st, step)
    assert stats.residual <= scene.solver.accuracy
    sb = boundary_stress(st)
    assert sb[0] > 1e3 and sb[1] > 1e3        # the frame carries the specimen in compression
    sc = contact_stress(st)
    sg = body_force_stress(st)
    free = ~st.kinematic
    bound = 100.0 * np.sum(np.linalg.norm(st.x[free] - st.centre, axis=1)) / st.area()
    assert np.all(np.abs(sb - (sc + sg)) <= bound)
