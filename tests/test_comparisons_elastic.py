"""Equivalence in the elastic regime: GEM converged tightly, the DEM fully relaxed and the
sparse linear solve of the assembled global stiffness agree (tolerances fixed in advance:
per-grain displacements within 1%, the stress increment within 0.5%). The increment is
small enough (1e-7) that no contact of the 40-disc packing opens: at 1e-5, five of 73 did
and the displacements differed by 64%, which is the frictional regime, not this test's."""
import copy

import numpy as np
import pytest

from comparisons.stiffness import elastic_increment, global_stiffness
from dem_reference.solver import DEMSolver
from gem.solver import GEMSolver
from granular import analysis
from granular.protocols import programme
from granular.scene import parse_scene
from granular.state import law_table

from conftest import UNDRAINED_BASE, solve_all

INC = '[[stages]]\nkind = "strain"\nd_eps_x = 1e-7\nd_eps_y = 2e-7\nsteps = 1\n'
TIGHT = "\n[dem]\nunbalanced_tol = 1e-8\nkinetic_tol = 1e-10\n"


def _touching(st):
    p = st.pairs
    a = p.active()
    return set(zip(p.i[a].tolist(), p.j[a].tolist()))


def _scene(stages=""):
    text = UNDRAINED_BASE.format(stages=stages, water="", extra="density = 2.53")
    return parse_scene(text.replace("accuracy = 0.5", "accuracy = 0.01") + TIGHT)


@pytest.fixture(scope="module")
def consolidated():
    return solve_all(_scene())


def test_the_global_stiffness_is_symmetric_and_carries_the_contacts(consolidated):
    law = law_table(_scene(), "test")
    K = global_stiffness(consolidated, law)
    assert abs(K - K.T).max() <= 1e-9 * abs(K).max()
    # a rigid translation of all grains loads only the wall contacts
    u = np.tile([1.0, 0.0, 0.0], consolidated.n)
    f = K @ u
    p = consolidated.pairs
    a = p.active()
    on_walls = np.unique(p.i[a][p.j[a] >= consolidated.n])
    inner = np.setdiff1d(np.arange(consolidated.n), on_walls)
    assert np.abs(f.reshape(-1, 3)[inner]).max() <= 1e-6 * abs(K).max()


def test_gem_dem_and_the_linear_solve_agree_on_an_elastic_increment(consolidated):
    scene = _scene(INC)
    law = law_table(scene, "test")
    step = [s for s in programme(scene) if s.stage == 1][0]
    dX_lin, ds_lin = elastic_increment(consolidated, law, step.d_eps)
    s0 = analysis.boundary_stress(consolidated)
    rat = analysis.rattlers(consolidated)
    out = {}
    for name in ("gem", "dem"):
        st = copy.deepcopy(consolidated)
        x0, w0 = st.x.copy(), st.w.copy()
        solver = GEMSolver(scene) if name == "gem" else DEMSolver(scene, st)
        solver.solve_step_inplace(st, step)
        # the elastic regime: no contact opened or closed, none slid
        assert _touching(st) == _touching(consolidated), name
        dX = np.column_stack([st.x - x0, (st.w - w0) * st.r])
        out[name] = (dX, analysis.boundary_stress(st) - s0)
    assert abs(ds_lin[1]) > 1.0                                    # a real increment
    for name, (dX, ds) in out.items():
        err = np.linalg.norm((dX - dX_lin)[~rat]) / np.linalg.norm(dX_lin[~rat])
        assert err <= 0.01, (name, err)
        np.testing.assert_allclose(ds[:2], ds_lin[:2], rtol=5e-3, err_msg=name)
