"""The trial directions of `comparisons.directions` are the ones the solvers take: GEM's
first release of an unbalanced state moves every case-a grain by -alpha S^-1 F, and the
DEM's first time step from rest moves every grain by dt^2 R / m (rotation: 2 R_3 / m in
r dw). Computed independently (numpy on the assembled blocks), checked against the
solvers' own kernels."""
import copy
from pathlib import Path

import numpy as np
import pytest

from comparisons.directions import angle_deg, increment, summary, trial_directions, unbalanced
from conftest import shipped, solve_all
from dem_reference.solver import DEMSolver
from gem import kernels as GK
from granular.scene import parse_scene
from granular.contact.law import law_table
from granular.arrays import contacts_of, grains_of

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def consolidated():
    text = shipped("isotropic_paper", {"specimen.n_discs": 60,
                                       "stages.0.pressures": [1.5e4, 3e4]})
    scene = parse_scene(text)
    return scene, solve_all(scene)


def test_angles_of_known_vectors():
    u = np.array([[1.0, 0, 0], [1.0, 0, 0], [0, 0, 0], [1.0, 1.0, 0]])
    v = np.array([[2.0, 0, 0], [0, 0, 3.0], [1.0, 0, 0], [-1.0, -1.0, 0]])
    a = angle_deg(u, v)
    np.testing.assert_allclose(a[[0, 1, 3]], [0.0, 90.0, 180.0], atol=1e-12)
    assert np.isnan(a[2])
    s = summary(a)
    assert s["grains"] == 3 and s["share_under_10"] == pytest.approx(1 / 3)


def test_gem_s_first_release_is_the_trial_direction(consolidated):
    scene, st = consolidated
    law = law_table(scene)
    u = unbalanced(st, law, (-2e-5, 2e-5))
    t = trial_directions(u, law, np.ones(u.n))
    assert t["regular"].sum() >= 0.6 * u.n
    N, p = u.n, u.pairs
    wk = GK.work_arrays(N)
    # the release's case c zeroes a p_t and counts its energy: on copies
    c = contacts_of(p, law)._replace(ft=p.ft.copy(), acc=p.acc.copy())
    GK.assemble(grains_of(u), c, wk)
    alpha = scene.solver.alpha
    params = np.array([alpha, scene.solver.alpha1, scene.solver.beta, scene.solver.beta1,
                       scene.solver.rcond_tol, scene.materials.disc_disc.kn])
    GK.release(grains_of(u), c, params, wk)
    dX = wk.dX
    reg = t["regular"]
    np.testing.assert_allclose(dX[reg], alpha * t["gem"][reg], rtol=1e-9,
                               atol=1e-12 * np.abs(dX).max())


def test_the_dem_s_first_time_step_is_the_trial_direction(consolidated):
    scene, st = consolidated
    law = law_table(scene)
    u = unbalanced(st, law, (-2e-5, 2e-5))
    dem = DEMSolver(scene, u)
    t = trial_directions(u, law, dem.m, dt=dem.dt)
    before = copy.deepcopy(u)
    dem.advance_inplace(u, 1)
    moved = increment(before, u)
    free = ~u.kinematic
    # positions are read back as differences of coordinates of about 10 cm: their roundoff
    ulp = np.spacing(np.abs(before.x).max())
    np.testing.assert_allclose(moved[free], t["dem"][free], rtol=1e-9, atol=4 * ulp)
    # the two methods' directions differ where grains are constrained (the paper's claim)
    s = summary(t["angle"])
    assert s["median_deg"] > 1.0
