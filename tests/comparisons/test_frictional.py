"""Equivalence on a frictional increment (issue 5, item 6), tolerance fixed in advance: GEM
converged and the DEM relaxed agree on the stress increment within 5% when contacts slide
(energy is dissipated by slip in the step) and the result depends on the path."""
import copy
from pathlib import Path

import numpy as np
import pytest

from conftest import shipped, solve_all
from dem_reference.solver import DEMSolver
from gem.solver import GEMSolver
from granular import analysis
from granular.contact.kernels import DISSIP, reset_forces
from granular.protocols import LoadStep
from granular.scene import parse_scene
from granular.contact.law import law_table

ROOT = Path(__file__).resolve().parents[2]
D_GAMMA = 2e-4


@pytest.fixture(scope="module")
def consolidated():
    text = shipped("isotropic_paper", {
        "specimen.n_discs": 40, "dem": {"unbalanced_tol": 1e-5, "kinetic_tol": 1e-10},
        "solver.accuracy": 1.0, "solver.stress_tol": 1.0})
    scene = parse_scene(text)
    return scene, solve_all(scene)


def _shear_step():
    d = np.array([-0.5, 0.5]) * D_GAMMA
    return LoadStep(0, 0, "strain", np.eye(2), np.zeros(2, bool), np.zeros(2), d, "test",
                    True)


def test_gem_and_the_dem_agree_on_the_stress_of_a_frictional_increment(consolidated):
    scene, st0 = consolidated
    law = law_table(scene, "test")
    st = copy.deepcopy(st0)
    p = st.pairs
    reset_forces(p.delta, p.j, p.n, st.n, law, p.fn, p.ft)
    s0 = analysis.contact_stress(st)
    step = _shear_step()
    out = {}
    for name in ("gem", "dem"):
        c = copy.deepcopy(st)
        (GEMSolver(scene) if name == "gem" else DEMSolver(scene, c)).solve_step_inplace(c, step)
        out[name] = (analysis.contact_stress(c) - s0,
                     float(c.pairs.acc[:c.pairs.n, DISSIP].sum()))   # slip energy [erg]
    dg, slid_g = out["gem"]
    dd, slid_d = out["dem"]
    q = lambda s: 0.5 * (s[1] - s[0])                       # noqa: E731  shear stress
    assert slid_g > 0 and slid_d > 0                        # a frictional increment
    assert q(dg) > 0.0
    assert abs(q(dg) - q(dd)) <= 0.05 * abs(q(dg)), (q(dg), q(dd))  # measured 0.25%
