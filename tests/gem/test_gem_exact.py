"""GEM against exact answers: springs in series, Coulomb thresholds, the singular cases."""
import math

import numpy as np
import pytest

from conftest import KN, make, run_steps, strain_stage, wall_forces


TIGHT = "accuracy = 0.1\n"   # [dyn]: exact answers are checked far below the default a


def _wall_gap_after(state):
    return state.wall_pos[1] - state.wall_pos[0]


def test_two_discs_pressed_between_walls_overlap_is_force_over_kn():
    # two discs side by side between the left and right walls; top and bottom walls far away
    r = 0.5
    kn_w = 2e8
    scene, st = make(strain_stage(dex=2e-4), [[0.5, 1.0], [1.5, 1.0]], [r, r],
                     box=(0.0, 2.0, -5.0, 5.0), kn_w=kn_w, phi=25.0, solver=TIGHT)
    stats = run_steps(scene, st)
    W = _wall_gap_after(st)
    u = 2.0 - W                            # total squeeze [cm]
    F = u / (2.0 / kn_w + 1.0 / KN)         # three springs in series
    f = wall_forces(st)
    assert f[0] == pytest.approx(F, rel=1e-5)
    assert f[1] == pytest.approx(F, rel=1e-5)
    p = st.pairs
    a = p.active()
    disc = a[p.j[a] < st.n]
    assert len(disc) == 1
    assert p.delta[disc[0]] == pytest.approx(F / KN, rel=1e-5)   # overlap = force / kn
    assert stats[0].residual <= scene.solver.accuracy


def test_chain_of_discs_between_walls():
    radii = np.array([0.3, 0.45, 0.6, 0.45, 0.3])
    xs = np.cumsum(np.r_[0, radii[:-1] + radii[1:]]) + radii[0]
    L = xs[-1] + radii[-1]
    scene, st = make(strain_stage(dex=1e-4, steps=3), np.c_[xs, np.ones(5)], radii,
                     box=(0.0, L, -5.0, 5.0), solver=TIGHT)
    run_steps(scene, st)
    u = L - _wall_gap_after(st)
    F = u / (2.0 / KN + 4.0 / KN)            # 6 contacts of kn in series
    f = wall_forces(st)
    assert f[0] == pytest.approx(F, rel=1e-4)
    assert f[1] == pytest.approx(F, rel=1e-4)
    p = st.pairs
    a = p.active()
    assert np.allclose(p.fn[a], F, rtol=1e-4)


def _steps(scene):
    from gem.solver import GEMSolver
    from granular.protocols import programme
    return GEMSolver(scene), list(programme(scene))


def _disc_between_frictional_walls(bx_factor):
    """A disc pressed between bottom and top walls (phi 20 deg, kt > 0), then pushed along x
    by a force at its centre, rotation free."""
    r = 0.5
    phi = 20.0
    scene, st = make(strain_stage(dey=4e-4) + strain_stage(), [[1.0, 0.5]], [r],
                     box=(0.0, 2.0, 0.0, 1.0), phi_w=phi, kt_w=7e7, solver=TIGHT)
    solver, steps = _steps(scene)
    solver.solve_step_inplace(st, steps[0])
    fn = wall_forces(st)[2]
    threshold = 2.0 * fn * math.tan(math.radians(phi))   # both wall contacts at the cap
    st.body[0, :2] = (bx_factor * threshold, 0.0)
    x0 = st.x[0, 0]
    stats = solver.solve_step_inplace(st, steps[1])          # walls hold their places
    return st, threshold, x0, r, stats


def test_disc_between_frictional_walls_holds_just_below_the_threshold():
    st, b, x0, r, stats = _disc_between_frictional_walls(0.98)
    p = st.pairs
    a = p.active()
    assert sorted(p.j[a] - st.n) == [2, 3]
    # moment balance with free rotation: each wall carries half the push
    assert np.allclose(np.abs(p.ft[a]), 0.98 * b / 2, rtol=1e-3)
    assert abs(st.x[0, 0] - x0) < 1e-3          # an elastic shift, no sliding
    assert stats.residual <= 100.0


def test_disc_between_frictional_walls_slides_just_above_the_threshold():
    st, b, x0, r, stats = _disc_between_frictional_walls(1.02)
    # no equilibrium between the two walls: it slides until the right wall stops it
    assert st.x[0, 0] > 2.0 - r - 1e-3
    f = wall_forces(st)
    assert f[1] > 0.0
    assert f[1] == pytest.approx(0.02 / 1.02 * 1.02 * b, rel=0.05)


def test_cases_b_and_c_a_disc_rolls_off_another_and_both_rest_on_the_floor():
    weight = 1.5e3
    r = 0.5
    # the upper disc sits off-centre on the lower one: one contact, so it rolls (case c),
    # falls free (case b) and lands on the floor beside it
    scene, st = make(strain_stage(), [[5.0, 0.5], [5.45, 1.45]], [r, r],
                     box=(0.0, 10.0, 0.0, 10.0), weight=weight)
    stats = run_steps(scene, st)[0]
    assert stats.cases[1] > 0 and stats.cases[2] > 0        # cases b and c were used
    w = weight * math.pi * r * r
    delta = w / KN
    assert np.allclose(st.x[:, 1], r - delta, atol=1e-6)     # both on the floor, fn = w
    assert abs(st.x[1, 0] - st.x[0, 0]) >= 2 * r - 1e-6
    f = wall_forces(st)
    assert f[2] == pytest.approx(2 * w, abs=2 * scene.solver.accuracy)


def test_case_d_kt_zero_disc_pushed_into_a_corner():
    # kt = 0 and no friction: S is singular with two contacts, and no rotation is needed
    bx, by = 800.0, 1200.0
    scene, st = make(strain_stage(), [[0.5, 0.5]], [0.5], box=(0.0, 5.0, 0.0, 5.0),
                     kt=0.0, kt_w=0.0, phi=0.0)
    assert not scene.needs_rotation
    st.body[0, :2] = (-bx, -by)
    stats = run_steps(scene, st)[0]
    assert stats.cases[3] > 0
    f = wall_forces(st)
    assert f[0] == pytest.approx(bx, abs=100.0)
    assert f[2] == pytest.approx(by, abs=100.0)
    assert st.w[0] == 0.0


def test_case_d_line_contacts_free_direction_carried_by_the_body_force():
    # kt = 0, a disc squeezed between the left and right walls: S' has rank one, the free
    # vertical direction is carried by its weight until it rests on the floor
    weight = 1.5e3
    r = 0.5
    scene, st = make(strain_stage(dex=2e-4), [[0.5, 3.0]], [r], box=(0.0, 1.0, 0.0, 5.0),
                     kt=0.0, kt_w=0.0, phi=0.0, weight=weight)
    stats = run_steps(scene, st)[0]
    assert stats.cases[3] > 0
    w = weight * math.pi * r * r
    assert st.x[0, 1] == pytest.approx(r - w / KN, abs=1e-6)
    f = wall_forces(st)
    assert f[2] == pytest.approx(w, abs=100.0)
    assert f[0] == pytest.approx(KN * 1e-4, rel=1e-3)      # half the squeeze at each side
