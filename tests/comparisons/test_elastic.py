"""Equivalence in the elastic regime (issue 5, item 6): GEM converged tightly, the DEM fully
relaxed and the sparse linear solve of the assembled global stiffness agree, with the
tolerances fixed in advance: per-grain displacements within 1%, the stress increment
within 0.5%.

The packing is a square lattice of equal discs, every contact (walls included) overlapped
by the same 1e-4 cm, so that it starts in equilibrium and has no soft mode. Random
packings do have soft modes (barely touching contacts; gear-like counter-rotations when
the walls are frictionless): on a 40-disc packing GEM's and the DEM's stress increments
agreed within 0.03% while their translations differed by 89%, each solver ending
somewhere else along modes of almost no stiffness. Per-grain displacements are
therefore compared where the stiffness determines them.
"""
import copy

import numpy as np
import pytest

from comparisons.stiffness import elastic_increment
from granular.stiffness import global_stiffness
from conftest import make
from dem_reference.solver import DEMSolver
from gem.solver import GEMSolver
from granular import analysis
from granular.protocols import programme
from granular.contact.law import law_table

R, N_SIDE, OVERLAP = 0.5, 6, 1e-4
INC = '[[stages]]\nkind = "strain"\nd_eps_x = 1e-6\nd_eps_y = 2e-6\nsteps = 1\n'


@pytest.fixture(scope="module")
def lattice():
    d = 2 * R - OVERLAP
    x = [[R - OVERLAP + i * d, R - OVERLAP + j * d] for j in range(N_SIDE)
         for i in range(N_SIDE)]
    L = (N_SIDE - 1) * d + 2 * (R - OVERLAP)
    return make(INC, x, np.full(N_SIDE ** 2, R), box=(0.0, L, 0.0, L), phi=80.0, phi_w=80.0,
                solver="accuracy = 1e-3",
                extra="density = 2.53\n[dem]\nunbalanced_tol = 1e-9\nkinetic_tol = 1e-14\n")


def test_the_global_stiffness_is_symmetric_and_only_walls_resist_a_translation(lattice):
    scene, st = lattice
    K = global_stiffness(st, law_table(scene))
    assert abs(K - K.T).max() <= 1e-9 * abs(K).max()
    f = (K @ np.tile([1.0, 0.0, 0.0], st.n)).reshape(-1, 3)
    p = st.pairs
    a = p.active()
    on_walls = np.unique(p.i[a][p.j[a] >= st.n])
    inner = np.setdiff1d(np.arange(st.n), on_walls)
    assert inner.size and np.abs(f[inner]).max() <= 1e-6 * abs(K).max()
    assert np.abs(f[on_walls]).max() > 0.1 * abs(K).max()


def test_gem_dem_and_the_linear_solve_agree_on_an_elastic_increment(lattice):
    scene, st = lattice
    assert len(st.pairs.active()) == 2 * N_SIDE * (N_SIDE - 1) + 4 * N_SIDE
    step = next(iter(programme(scene)))
    dX_lin, ds_lin = elastic_increment(st, law_table(scene), step.d_eps)
    s0 = analysis.boundary_stress(st)
    assert ds_lin[1] > 100.0                                   # a real increment
    for name in ("gem", "dem"):
        c = copy.deepcopy(st)
        x0, w0 = c.x.copy(), c.w.copy()
        (GEMSolver(scene) if name == "gem" else DEMSolver(scene, c)).solve_step_inplace(c, step)
        dX = np.column_stack([c.x - x0, (c.w - w0) * c.r])
        err = np.linalg.norm(dX - dX_lin) / np.linalg.norm(dX_lin)
        assert err <= 0.01, (name, err)                        # measured 1.5e-5, 1.0e-5
        np.testing.assert_allclose((analysis.boundary_stress(c) - s0)[:2], ds_lin[:2],
                                   rtol=5e-3, err_msg=name)    # measured 2.6e-4
