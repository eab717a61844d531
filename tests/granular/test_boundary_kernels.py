"""The shared boundary kernels (granular.boundary.kernels) against their closed forms:
the stresses of four walls, the pair stiffness, each mode's Newton update with its cap,
the logarithmic strain moves, the undrained pore pressure and its coupling of both axes."""
import math

import numpy as np
import pytest

from granular.boundary.kernels import (HOLD, WALLS, WALLS_UNDRAINED, boundary_stresses,
                                       boundary_update, log_strain_moves, pore_pressure,
                                       strain_move, wall_axis_stiffness)

POS = np.array([-2.0, 3.0, -1.0, 3.0])      # W = 5, H = 4 [cm]
W, H = 5.0, 4.0
KN = 1e8
PQ = np.array([[1.0, 1.0], [-1.0, 1.0]])    # z = (eps_v, gamma), s = (p, q)


def update(kind, force, k, stress_mode, target, M=np.eye(2), wa=0.5, step_max=1.0,
           water=None):
    sigma, err, dwall = np.zeros(2), np.zeros(2), np.zeros(4)
    water = np.zeros(4) if water is None else water
    worst = boundary_update(kind, np.asarray(force, float), np.asarray(k, float), POS.copy(),
                            np.linalg.inv(M), np.asarray(stress_mode), np.asarray(target, float),
                            np.array([wa, step_max, KN]), water, sigma, err, dwall)
    return worst, sigma, err, dwall


def test_four_walls_give_the_mean_force_over_the_face():
    sigma = np.zeros(2)
    boundary_stresses(np.array([800.0, 1000.0, 500.0, 700.0]), POS, sigma)
    assert sigma[0] == pytest.approx(900.0 / H) and sigma[1] == pytest.approx(600.0 / W)


def test_the_pair_stiffness_and_its_floor():
    Dx, Dy = wall_axis_stiffness(np.array([3 * KN, 5 * KN, 0.0, 0.0]), POS, KN)
    assert Dx == pytest.approx(8 * KN * W / (4 * H))
    assert Dy == pytest.approx(KN * H / (4 * W))     # no contacts: one kn


@pytest.mark.parametrize("de", [(1e-3, 0.0), (0.0, -2e-3), (1e-2, -1e-2)])
def test_log_strain_moves(de):
    dwall = np.zeros(4)
    log_strain_moves(POS, de[0], de[1], dwall)
    W1 = (POS[1] + dwall[1]) - (POS[0] + dwall[0])
    H1 = (POS[3] + dwall[3]) - (POS[2] + dwall[2])
    assert math.log(W / W1) == pytest.approx(de[0], abs=1e-15)
    assert math.log(H / H1) == pytest.approx(de[1], abs=1e-15)
    assert dwall[0] == -dwall[1] and dwall[2] == -dwall[3]   # symmetric pairs
    if de[0] == -de[1]:
        assert W1 * H1 == pytest.approx(W * H, rel=1e-14)


def test_the_strain_move_maps_every_moving_disc_with_the_box():
    """One boundary strain move (GEM, the DEM's ramp and pymunk): the walls as
    log_strain_moves, the flagged discs by the same log strain about the centre, so that
    a disc on a wall's face stays on it; the other rows untouched."""
    de = np.array([2e-3, -1e-3])
    centre = np.array([0.5 * (POS[0] + POS[1]), 0.5 * (POS[2] + POS[3])])
    x = np.array([[POS[1], 1.0], [-1.0, POS[2]], [0.7, 0.2]])   # on the right, bottom; inside
    moving = np.array([True, True, False])
    dX = np.full((3, 3), 7.0)
    dwall = np.zeros(4)
    strain_move(POS, x, centre, moving, de, dX, dwall)
    ref = np.zeros(4)
    log_strain_moves(POS, de[0], de[1], ref)
    assert np.array_equal(dwall, ref)
    assert x[0, 0] + dX[0, 0] == pytest.approx(POS[1] + dwall[1], abs=1e-15)  # on the face
    assert x[1, 1] + dX[1, 1] == pytest.approx(POS[2] + dwall[2], abs=1e-15)
    for a in (0, 1):
        assert np.allclose(x[a] + dX[a, :2] - centre, (x[a] - centre) * np.exp(-de),
                           rtol=0, atol=1e-15)
        assert dX[a, 2] == 0.0                          # rotations kept
    assert np.all(dX[2] == 7.0)                         # a free grain: left as it was


def test_hold_moves_nothing():
    worst, _, _, dwall = update(HOLD, [1, 1, 1, 1], [KN] * 4, [True, True], [1e5, 1e5])
    assert worst == 0.0 and not dwall.any()


def test_one_stress_controlled_axis_moves_by_its_newton_step():
    force = [800.0, 800.0, 500.0, 500.0]               # sigma = (200, 100)
    k = [2 * KN, 2 * KN, 0.0, 0.0]
    worst, sigma, err, dwall = update(WALLS, force, k, [True, False], [300.0, 0.0], wa=0.5)
    assert tuple(sigma) == pytest.approx((200.0, 100.0))
    assert worst == pytest.approx(100.0) and tuple(err) == pytest.approx((100.0, 0.0))
    Dx = 4 * KN * W / (4 * H)
    dex = 0.5 * 100.0 / Dx
    assert dwall[0] == pytest.approx(0.5 * W * (1 - math.exp(-dex)), rel=1e-12)
    assert dwall[2] == 0.0 and dwall[3] == 0.0          # the strain-controlled axis holds


def test_the_cap_keeps_the_direction_of_the_move():
    force = [0.0] * 4
    k = [0.0] * 4
    _, _, _, free = update(WALLS, force, k, [True, True], [1e4, 2e4], step_max=1e9)
    _, _, _, capped = update(WALLS, force, k, [True, True], [1e4, 2e4], step_max=1e-4)
    assert max(abs(capped)) == pytest.approx(1e-4, rel=1e-3)
    # both axes scaled together: the ratio of the strain increments is kept (to first order)
    ratio = lambda d: (d[0] / W) / (d[2] / H)
    assert ratio(capped) == pytest.approx(ratio(free), rel=1e-3)


def test_p_q_modes_drive_the_mean_stress_and_hold_the_shear():
    """M = [[1, 1], [-1, 1]]: s = M^-T sigma = ((sx + sy) / 2, (sy - sx) / 2); with q
    strain-controlled and equal axis stiffness D, the p-step is de_x = de_y = wa err / (2 D)
    (D_m = M^-T diag(D, D) M^-1 = diag(D / 2, D / 2))."""
    force = [800.0, 800.0, 1000.0, 1000.0]             # sigma = (200, 200)
    k = [2 * KN, 2 * KN, 2 * KN * (W / H) ** 2, 2 * KN * (W / H) ** 2]
    Dx, Dy = wall_axis_stiffness(np.array(k), POS, KN)
    assert Dx == pytest.approx(Dy)
    worst, sigma, err, dwall = update(WALLS, force, k, [True, False], [260.0, 0.0], M=PQ)
    assert err[0] == pytest.approx(60.0) and err[1] == 0.0
    dz = 0.5 * 60.0 / (Dx / 2)
    de = dz / 2                                          # eps = M^-1 z, gamma held at 0
    assert dwall[0] == pytest.approx(0.5 * W * (1 - math.exp(-de)), rel=1e-12)
    assert dwall[2] == pytest.approx(0.5 * H * (1 - math.exp(-de)), rel=1e-12)


def test_pore_pressure_is_the_log_of_the_void_area():
    Kw, A_solid = 2e10, 14.0
    V = W * H - A_solid
    u, Vout = pore_pressure(POS, np.array([Kw, A_solid, V * 1.001, 0.0]))
    assert Vout == pytest.approx(V) and u == pytest.approx(Kw * math.log(1.001), rel=1e-12)


def test_the_undrained_update_couples_both_axes_through_the_water():
    """Total-stress targets, sigma + u from the walls and the water, and the water's
    stiffness Kw / n in both rows and across: with equal D on both axes and one isotropic
    error e, the Newton step is de_x = de_y = wa e / (D + 2 Kw / n)."""
    Kw, A_solid = 2e8, 14.0
    V = W * H - A_solid
    water = np.array([Kw, A_solid, V, 0.0])            # u = 0 at the start
    k = [2 * KN, 2 * KN, 2 * KN * (W / H) ** 2, 2 * KN * (W / H) ** 2]
    Dx, _ = wall_axis_stiffness(np.array(k), POS, KN)
    force = [800.0, 800.0, 1000.0, 1000.0]
    worst, sigma, err, dwall = update(WALLS_UNDRAINED, force, k, [True, True], [250.0, 250.0],
                                      water=water)
    assert water[3] == 0.0 and tuple(err) == pytest.approx((50.0, 50.0))
    Kn = Kw * (W * H) / V
    de = 0.5 * 50.0 / (Dx + 2 * Kn)
    assert dwall[0] == pytest.approx(0.5 * W * (1 - math.exp(-de)), rel=1e-10)
    assert dwall[2] == pytest.approx(0.5 * H * (1 - math.exp(-de)), rel=1e-10)
