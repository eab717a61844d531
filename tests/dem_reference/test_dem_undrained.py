"""The DEM's servo on undrained and constant-volume steps, from a GEM-consolidated state:
the same split of a total-stress increment between water and skeleton as theory predicts,
the paper's stiff water (Kw = 1e10) held without instability."""
import copy

import numpy as np
import pytest

from dem_reference.solver import DEMSolver
from granular.analysis import boundary_stress
from granular.packing import Packing
from granular.protocols import programme
from granular.scene import parse_scene
from granular.start import initial_state

from conftest import UNDRAINED_BASE, solve_all

P0 = 5e4
DP = 2e3
DEM = "density = 2.53\n"
TOLS = "\n[dem]\nunbalanced_tol = 1e-5\nkinetic_tol = 1e-10\n"


def _scene(stages="", kw=None):
    water = f"[pore_water]\nbulk_modulus = {float(kw)!r}\n" if kw else ""
    return parse_scene(UNDRAINED_BASE.format(stages=stages, water=water, extra=DEM) + TOLS)


@pytest.fixture(scope="module")
def consolidated():
    """Consolidated by GEM with 20 deg, tested with 80 deg: a small increment is elastic."""
    return solve_all(_scene())


def _dem(state, stages, kw=None):
    """The DEM on the steps after the first stage, from a copy of the GEM state."""
    scene = _scene(stages, kw)
    st = copy.deepcopy(state)
    st.eps[:] = 0.0
    if scene.pore_water is not None:
        st.water = initial_state(scene, Packing(st.x, st.r, st.kinematic,
                                                tuple(st.wall_pos))).water
    solver = DEMSolver(scene, st)
    stats = [solver.solve_step_inplace(st, s) for s in programme(scene) if s.stage > 0]
    return st, stats, scene


def test_dem_undrained_increment_splits_as_water_and_skeleton_stiffness(consolidated):
    dr, _, _ = _dem(consolidated, f'[[stages]]\nkind = "isotropic"\npressures = [{P0 + DP}]\n')
    K = DP / dr.eps.sum()                       # the DEM's drained bulk stiffness
    W, H = consolidated.box_size()
    n = (W * H - np.pi * np.sum(consolidated.r ** 2)) / (W * H)
    undrained = f'[[stages]]\nkind = "undrained_shear"\np = {P0 + DP}\nq = [0.0]\n'
    un, _, _ = _dem(consolidated, undrained, kw=K * n)
    s = boundary_stress(un)
    assert un.water[3] + 0.5 * (s[0] + s[1]) - P0 == pytest.approx(DP, abs=1.0)
    assert un.water[3] / DP == pytest.approx(0.5, rel=0.01)
    un2, stats, _ = _dem(consolidated, undrained, kw=1e10)   # the paper's water
    expect = (1e10 / n) / (1e10 / n + K)
    assert un2.water[3] / DP == pytest.approx(expect, rel=0.01)
    assert stats[-1].servo_capped == 0        # the servo's gain, not its cap, set its pace


def test_dem_undrained_cycle_holds_total_mean_stress_at_the_papers_kw(consolidated):
    st, stats, scene = _dem(consolidated, '[[stages]]\nkind = "undrained_shear"\np = 5e4\n'
                            'cyclic = { increment = 1e3, amplitude = 2e3, cycles = 1 }\n', kw=1e10)
    assert len(stats) == 8
    for s in stats:
        assert s.stress_error <= scene.solver.stress_tol
        assert s.unbalanced_ratio <= 1e-5 and np.isfinite(s.kinetic_energy)
    sb = boundary_stress(st)
    assert abs(0.5 * (sb[0] + sb[1]) + st.water[3] - P0) <= scene.solver.stress_tol


def test_dem_constant_volume_shear_is_the_stiff_water_limit(consolidated):
    cv, _, _ = _dem(consolidated, '[[stages]]\nkind = "constant_volume_shear"\nq = [1e3]\n')
    un, _, _ = _dem(consolidated, '[[stages]]\nkind = "undrained_shear"\np = 5e4\nq = [1e3]\n',
                    kw=1e14)
    assert cv.eps.sum() == pytest.approx(0.0, abs=1e-12)
    s_cv, s_un = boundary_stress(cv), boundary_stress(un)
    assert 0.5 * (s_cv[1] - s_cv[0]) == pytest.approx(1e3, abs=0.5)
    # very stiff water: the same effective mean stress change as at constant volume
    dp_cv = 0.5 * (s_cv[0] + s_cv[1]) - P0
    dp_un = 0.5 * (s_un[0] + s_un[1]) - P0
    assert dp_cv > 100.0                                   # dilatancy: a real change
    assert dp_un == pytest.approx(dp_cv, rel=1e-3)         # measured: 220.257 and 220.256


def test_dem_mixed_shear_applies_the_strain_and_holds_the_mean_stress(consolidated):
    """Strain-controlled shear at constant mean stress: gamma follows the programme to the
    rounding of some 1e4 wall updates (1e-10; a ramp of fixed wall travel was 6e-10 off,
    since the servo changes the box under it), p stays within stress_tol."""
    st, stats, scene = _dem(consolidated, '[[stages]]\nkind = "mixed_shear"\nd_gamma = 2e-4\n'
                            'p = 5e4\nsteps = 2\n')
    s = boundary_stress(st)
    assert abs(0.5 * (s[0] + s[1]) - P0) <= scene.solver.stress_tol
    assert st.eps[1] - st.eps[0] == pytest.approx(4e-4, abs=1e-10)
    assert 0.5 * (s[1] - s[0]) > 100.0                 # the skeleton resists the shear


def test_a_blow_up_stops_at_once_naming_the_grain():
    """Two discs overlapping by 40% of their radius at the largest allowed time step: the
    integration cannot follow; the run stops with the grain named, no NaN returned."""
    from conftest import make
    from granular.errors import SolverError
    s, st = make("[[stages]]\nkind = \"strain\"\nd_eps_x = 0.0\nd_eps_y = 0.0\nsteps = 1\n",
                 [[2.0, 2.0], [2.6, 2.0]], [0.5, 0.5], box=(0.0, 10.0, 0.0, 10.0),
                 extra="density = 0.01\n[dem]\ndamping = \"none\"\nsafety = 0.99\n")
    with pytest.raises(SolverError, match=r"blew up at time step \d+.*grain [01]"):
        DEMSolver(s, st).solve_step_inplace(st, next(iter(programme(s))))
    assert np.all(np.isfinite(st.x))
