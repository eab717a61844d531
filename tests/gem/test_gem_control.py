"""Boundary control: stress- and mixed-controlled walls reach their targets and agree with a
strain-controlled run of the same packing driven to the strain they ended at; stresses from
the boundary (Eq. 19) agree with the contact average; equilibrium checked independently."""
import math

import numpy as np
import pytest

from granular.analysis import boundary_stress, body_force_stress, contact_stress
from granular.scene import parse_scene
from conftest import continue_from, solve_all

P0 = 5e4
BASE = """
[scene]
name = "control"
[specimen]
generator = "polydisperse"
n_discs = 40
diameters = [0.6, 0.9, 1.2]
solid_fraction = 0.6
seed = 3
[materials]
disc_disc = {{ kn = 1e8, kt = 7e7, friction_deg = {phi} }}
disc_wall = {{ kn = 1e8, kt = 7e7, friction_deg = 0.0 }}
{body}
[[stages]]
kind = "isotropic"
pressures = [2.5e4, 5e4]
{stages}
[solver]
accuracy = {a}
stress_tol = {tol}
"""


def _scene(stages="", phi=0.0, a=1.0, tol=1.0, body=""):
    return parse_scene(BASE.format(stages=stages, phi=phi, a=a, tol=tol, body=body))


@pytest.fixture(scope="module")
def consolidated():
    """A frictionless 40-disc specimen at p = 5e4 dyn/cm (frictionless: no path dependence)."""
    return solve_all(_scene())


def _continue(state, stages, **kw):
    """Run only the extra stages of a scene on a copy of a consolidated state."""
    return continue_from(state, _scene(stages, **kw))


def test_stress_control_reaches_target_and_matches_strain_control(consolidated):
    sx, sy = 5.0e4, 5.6e4
    st, stats = _continue(consolidated, f"[[stages]]\nkind = \"stress\"\nsigma_x = [{sx}]\nsigma_y = [{sy}]\n")
    s = boundary_stress(st)
    assert abs(s[0] - sx) <= 1.0 and abs(s[1] - sy) <= 1.0
    ex, ey = (float(v) for v in st.eps)
    assert ey > 0  # compressed along y
    st2, _ = _continue(consolidated, f"[[stages]]\nkind = \"strain\"\nd_eps_x = {ex!r}\nd_eps_y = {ey!r}\nsteps = 1\n")
    s2 = boundary_stress(st2)
    # the same strain gives the same stress, to the accuracy of the two equilibria
    assert s2[0] == pytest.approx(sx, abs=15.0)
    assert s2[1] == pytest.approx(sy, abs=15.0)
    assert np.allclose(st2.wall_pos, st.wall_pos, atol=1e-9)


def test_mixed_control_holds_mean_stress_and_matches_strain_control(consolidated):
    dg = 2e-4
    st, stats = _continue(consolidated, f"[[stages]]\nkind = \"mixed_shear\"\nd_gamma = {dg}\np = {P0}\nsteps = 2\n")
    s = boundary_stress(st)
    assert abs(0.5 * (s[0] + s[1]) - P0) <= 1.0
    ex, ey = (float(v) for v in st.eps)
    assert (ey - ex) == pytest.approx(2 * dg, rel=1e-9)     # the prescribed shear strain
    q = 0.5 * (s[1] - s[0])
    assert q > 0
    st2, _ = _continue(consolidated, f"[[stages]]\nkind = \"strain\"\nd_eps_x = {ex!r}\nd_eps_y = {ey!r}\nsteps = 1\n")
    s2 = boundary_stress(st2)
    assert 0.5 * (s2[0] + s2[1]) == pytest.approx(P0, abs=15.0)
    assert 0.5 * (s2[1] - s2[0]) == pytest.approx(q, abs=15.0)


def _independent_residuals(state, kn, kt_unused, body):
    """F of every grain recomputed from positions and walls by brute force, with p_t taken
    from the stored pairs: does not use the solver's geometry, pair list or assembly."""
    x, r = state.x, state.r
    N = len(r)
    F = np.zeros((N, 3))
    F[:, :] = -body  # (b_x, b_y, m / r)
    ft = {(int(i), int(j)): float(t) for i, j, t in
          zip(state.pairs.i[:state.pairs.n], state.pairs.j[:state.pairs.n],
              state.pairs.ft[:state.pairs.n])}
    for i in range(N):
        for j in range(i + 1, N):
            d = x[j] - x[i]
            dist = math.hypot(*d)
            ov = r[i] + r[j] - dist
            if ov <= 0:
                continue
            n = d / dist
            t = np.array([-n[1], n[0]])
            g = kn * ov * n + ft.get((i, j), 0.0) * t
            F[i, :2] += g
            F[j, :2] -= g
            F[i, 2] += ft.get((i, j), 0.0)
            F[j, 2] += ft.get((i, j), 0.0)
        walls = [(x[i, 0] - state.wall_pos[0], (-1, 0)), (state.wall_pos[1] - x[i, 0], (1, 0)),
                 (x[i, 1] - state.wall_pos[2], (0, -1)), (state.wall_pos[3] - x[i, 1], (0, 1))]
        for k, (gap, n) in enumerate(walls):
            ov = r[i] - gap
            if ov > 0:
                F[i, :2] += kn * ov * np.array(n)   # frictionless walls: p_t = 0
    return F


@pytest.fixture(scope="module")
def with_weight():
    """A frictional 40-disc specimen with its weight, consolidated at the default a = 100 dyn."""
    return solve_all(_scene(phi=25.0, a=100.0, tol=25.0,
                            body="[body_force]\nweight_per_area = 1.5e3\n"))


def test_small_packing_equilibrium_checked_independently(with_weight):
    a = 100.0
    st = with_weight
    F = _independent_residuals(st, 1e8, 7e7, st.body)
    assert np.all(np.einsum("ij,ij->i", F, F) <= a * a * (1 + 1e-9))
    # Coulomb: |p_t| <= p_n tan(phi) on every disc contact
    p = st.pairs
    act = p.active()
    disc = act[p.j[act] < st.n]
    assert np.all(np.abs(p.ft[disc]) <= p.fn[disc] * math.tan(math.radians(25.0)) * (1 + 1e-12))
    assert np.all(p.ft[act[p.j[act] >= st.n]] == 0.0)


def test_boundary_stress_equals_contact_stress_plus_body_term_at_equilibrium(with_weight):
    a = 100.0
    st = with_weight
    sb = boundary_stress(st)
    sc = contact_stress(st)
    sg = body_force_stress(st)
    # the identity holds up to the grains' residuals: |(1/A) sum F (x) (x - c)| <= a sum|x-c| / A
    bound = a * np.sum(np.linalg.norm(st.x - st.centre, axis=1)) / st.area()
    assert np.all(np.abs(sb - (sc + sg)) <= bound)
    assert sb[1] == pytest.approx(P0, abs=25.0)
