"""Undrained loading: the pore water takes its share of a total-stress increment."""
import copy

import numpy as np
import pytest

from gem.solver import GEMSolver
from granular.analysis import boundary_stress
from granular.protocols import cyclic_targets, programme
from granular.scene import parse_scene
from granular.packing import Packing
from granular.start import initial_state

from conftest import UNDRAINED_BASE, continue_from, solve_all

P0 = 5e4
DP = 2e3
def _scene(stages="", kw=None):
    water = f"[pore_water]\nbulk_modulus = {float(kw)!r}\n" if kw else ""
    return parse_scene(UNDRAINED_BASE.format(stages=stages, water=water, extra=""))


@pytest.fixture(scope="module")
def consolidated():
    """Consolidated with 20 deg, tested with 80 deg: no contact is near its Coulomb limit,
    so a small increment is elastic."""
    return solve_all(_scene())


def _continue(state, stages, kw=None):
    return continue_from(state, _scene(stages, kw))[0]


def test_undrained_increment_splits_as_water_and_skeleton_stiffness(consolidated):
    # drained: the skeleton's bulk stiffness K = dp / deps_v of this packing
    dr = _continue(consolidated, f'[[stages]]\nkind = "isotropic"\npressures = [{P0 + DP}]\n')
    K = DP / dr.eps.sum()
    W, H = consolidated.box_size()
    solid = np.pi * np.sum(consolidated.r ** 2)
    n = (W * H - solid) / (W * H)
    kw = K * n                       # Kw / n = K: the increment should split in halves
    un = _continue(consolidated, f'[[stages]]\nkind = "undrained_shear"\np = {P0 + DP}\nq = [0.0]\n',
                   kw=kw)
    u = un.water[3]
    s = boundary_stress(un)
    dp_eff = 0.5 * (s[0] + s[1]) - P0
    assert u + dp_eff == pytest.approx(DP, abs=1.0)            # total stress held
    assert u / DP == pytest.approx(0.5, rel=0.01)               # (Kw/n) / (Kw/n + K)
    # at the paper's Kw nearly all of it goes to the water
    un2 = _continue(consolidated, f'[[stages]]\nkind = "undrained_shear"\np = {P0 + DP}\nq = [0.0]\n',
                    kw=1e10)
    expect = (1e10 / n) / (1e10 / n + K)
    assert un2.water[3] / DP == pytest.approx(expect, rel=0.01)


def test_constant_volume_shear_holds_the_volume_and_reaches_q(consolidated):
    st = _continue(consolidated, '[[stages]]\nkind = "constant_volume_shear"\nq = [1e3, 2e3]\n')
    s = boundary_stress(st)
    assert 0.5 * (s[1] - s[0]) == pytest.approx(2e3, abs=0.5)
    assert st.eps.sum() == pytest.approx(0.0, abs=1e-12)


def test_cyclic_programme():
    q = cyclic_targets(2.5e3, 2.5e4, 4)
    assert len(q) == 160
    assert q[9] == 2.5e4 and q[29] == -2.5e4 and q[39] == 0.0
    assert max(abs(b - a) for a, b in zip([0.0] + q, q)) == 2.5e3


def test_undrained_cyclic_holds_total_mean_stress_every_step(consolidated):
    """The paper's Kw = 1e10: the water is about a thousand times stiffer than the skeleton,
    yet every step ends with the total mean stress and q within stress_tol."""
    scene = _scene('[[stages]]\nkind = "undrained_shear"\np = 5e4\n'
                   'cyclic = { increment = 1e3, amplitude = 2e3, cycles = 1 }\n', kw=1e10)
    st = copy.deepcopy(consolidated)
    st.water = initial_state(scene, Packing(st.x, st.r, st.kinematic, tuple(st.wall_pos))).water
    solver = GEMSolver(scene)
    tol = scene.solver.stress_tol
    n = 0
    for step in programme(scene):
        if step.stage == 0:
            continue
        stats = solver.solve_step_inplace(st, step)
        s = boundary_stress(st)
        u = st.water[3]
        assert abs(0.5 * (s[0] + s[1]) + u - P0) <= tol
        assert abs(0.5 * (s[1] - s[0]) - step.target[1]) <= tol
        assert stats.residual <= scene.solver.accuracy
        n += 1
    assert n == 8
