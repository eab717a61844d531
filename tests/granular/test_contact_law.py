"""The shared contact law (granular.contact.kernels) against its closed forms: no tension,
the Coulomb cap with cohesion, the slip it removes, the tangential history along loading,
unloading and reversal, and the tangential relative displacement of rigid motions."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from granular.contact.kernels import apply_law, contact_update, tangential_increment

KN, KT = 1e8, 7e7
TAN = math.tan(math.radians(25.0))


def test_an_overlap_gives_the_total_normal_force_and_an_elastic_tangential_one():
    pn, pt, slip = apply_law(2e-4, 1e-5, 300.0, KN, KT, TAN, 0.0)
    assert pn == pytest.approx(KN * 2e-4, rel=1e-15)
    assert pt == pytest.approx(300.0 + KT * 1e-5, rel=1e-15)
    assert slip == 0.0


@pytest.mark.parametrize("delta", [0.0, -1e-6, -1.0])
def test_no_tension_an_open_contact_carries_nothing(delta):
    assert apply_law(delta, 1e-3, 500.0, KN, KT, TAN, 100.0) == (0.0, 0.0, 0.0)


def test_an_opening_contact_releases_its_tangential_energy():
    pn, pt, slip, opening = contact_update(-1e-7, 0.0, 700.0, KN, KT, TAN, 0.0)
    assert (pn, pt, slip) == (0.0, 0.0, 0.0)
    assert opening == pytest.approx(0.5 * 700.0 ** 2 / KT, rel=1e-15)
    # a closed contact releases nothing
    assert contact_update(1e-6, 0.0, 700.0, KN, KT, TAN, 0.0)[3] == 0.0


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("coh", [0.0, 250.0])
def test_the_coulomb_cap_and_the_slip_it_removes(sign, coh):
    delta, du = 1e-5, sign * 1e-4          # trial kt du = 7e3 against a cap of about 466
    pn, pt, slip = apply_law(delta, du, 0.0, KN, KT, TAN, coh)
    cap = KN * delta * TAN + coh
    assert pt == pytest.approx(sign * cap, rel=1e-14)
    assert slip == pytest.approx(sign * (KT * abs(du) - cap) / KT, rel=1e-12)


def test_cohesion_carries_a_tangential_force_at_vanishing_normal_force():
    pn, pt, slip = apply_law(1e-15, 1.0, 0.0, KN, KT, TAN, 40.0)
    assert pt == pytest.approx(40.0 + KN * 1e-15 * TAN, rel=1e-12)


def test_without_tangential_stiffness_there_is_no_slip_bookkeeping():
    pn, pt, slip = apply_law(1e-5, 1.0, 100.0, KN, 0.0, TAN, 0.0)
    assert pt == 100.0 and slip == 0.0


def walk(increments, delta=1e-5, coh=0.0):
    pt, slip = 0.0, 0.0
    for du in increments:
        _, pt, s = apply_law(delta, du, pt, KN, KT, TAN, coh)
        slip += s
    return pt, slip


@settings(max_examples=60, deadline=None)
@given(total=st.floats(-3e-4, 3e-4), parts=st.integers(1, 40))
def test_a_monotone_path_gives_the_same_force_and_slip_in_any_number_of_parts(total, parts):
    """Closed form of a monotone tangential path from p_t = 0: p_t = kt u capped at
    +-cap, the slip max(|u| - cap / kt, 0) in the direction of u, whatever the steps."""
    cap = KN * 1e-5 * TAN
    pt, slip = walk([total / parts] * parts)
    assert pt == pytest.approx(np.clip(KT * total, -cap, cap), rel=1e-9, abs=1e-9)
    assert slip == pytest.approx(math.copysign(max(abs(total) - cap / KT, 0.0), total),
                                 rel=1e-9, abs=1e-15)


def test_the_history_of_a_reversal():
    """Load past the cap, unload elastically from the cap, and slip again the other way:
    p_t = cap - kt u_back while |p_t| < cap, then -cap; the slip of each leg by hand."""
    cap = KN * 1e-5 * TAN
    u_el = cap / KT
    pt, slip = walk([3 * u_el / 30] * 30)            # to 3 u_el: slip 2 u_el
    assert pt == pytest.approx(cap) and slip == pytest.approx(2 * u_el)
    pt = cap
    back = 0.0
    for _ in range(20):                                # back by u_el: elastic, p_t = 0
        _, pt, s = apply_law(1e-5, -u_el / 20, pt, KN, KT, TAN, 0.0)
        back += s
    assert pt == pytest.approx(0.0, abs=1e-9 * cap) and back == 0.0
    for _ in range(30):                                # back by 3 u_el more: slip -2 u_el
        _, pt, s = apply_law(1e-5, -u_el / 10, pt, KN, KT, TAN, 0.0)
        back += s
    assert pt == pytest.approx(-cap) and back == pytest.approx(-2 * u_el)


def test_a_contact_that_loses_normal_force_drops_to_the_lower_cap():
    _, pt, slip = apply_law(2e-5, 0.0, 800.0, KN, KT, TAN, 0.0)   # cap 932: kept
    assert pt == 800.0 and slip == 0.0
    _, pt, slip = apply_law(1e-5, 0.0, 800.0, KN, KT, TAN, 0.0)   # cap 466
    assert pt == pytest.approx(KN * 1e-5 * TAN)
    assert slip == pytest.approx((800.0 - KN * 1e-5 * TAN) / KT)


@pytest.mark.parametrize("theta", [0.0, 0.7, 2.0, -2.5])
def test_rigid_motions_of_a_pair_have_no_tangential_relative_displacement(theta):
    nx, ny = math.cos(theta), math.sin(theta)
    tx, ty = -ny, nx
    # the pair translated together, in any direction
    assert tangential_increment(0.3, -0.2, 0.0, 0.3, -0.2, 0.0, nx, ny) == pytest.approx(
        0.0, abs=1e-15)
    # rolling without slip: r_i dw_i = -r_j dw_j
    ri, rj, dw = 0.5, 0.3, 1e-3
    assert tangential_increment(0, 0, ri * dw, 0, 0, -rj * (ri * dw / rj), nx, ny) == \
        pytest.approx(0.0, abs=1e-15)
    # disc i slid along t by s: du_t = s; disc i turned by dw alone: r_i dw
    assert tangential_increment(1e-4 * tx, 1e-4 * ty, 0, 0, 0, 0, nx, ny) == pytest.approx(1e-4)
    assert tangential_increment(0, 0, ri * dw, 0, 0, 0, nx, ny) == pytest.approx(ri * dw)
    # a move along the normal is not tangential
    assert tangential_increment(1e-4 * nx, 1e-4 * ny, 0, 0, 0, 0, nx, ny) == pytest.approx(
        0.0, abs=1e-18)
