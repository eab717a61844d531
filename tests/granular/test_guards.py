"""The numerical guards every run applies after each loading step (granular.guards)."""
import numpy as np
import pytest

from conftest import make
from granular.guards import ENERGY_GROWTH, OVERLAP_MAX, GuardError, check_state

HOLD = "[[stages]]\nkind = \"strain\"\nd_eps_x = 0.0\nd_eps_y = 0.0\nsteps = 1\n"


def two_discs(gap):
    """Two discs of radius 0.5 at centre distance 1 - gap (overlap gap), in a box."""
    _, st = make(HOLD, [[3.0, 3.0], [4.0 - gap, 3.0]], [0.5, 0.5], box=(0.0, 8.0, 0.0, 8.0))
    return st


def test_a_sound_state_passes():
    check_state(two_discs(1e-3), step=1)


def test_a_non_finite_position_names_the_grain_and_the_step():
    st = two_discs(1e-3)
    st.x[1, 0] = np.nan
    with pytest.raises(GuardError, match="loading step 7: grain 1's position is not finite"):
        check_state(st, step=7)


def test_a_non_finite_velocity_and_force_are_named():
    st = two_discs(1e-3)
    st.v = np.zeros((2, 2))
    st.om = np.zeros(2)
    st.om[0] = np.inf
    with pytest.raises(GuardError, match="grain 0's angular velocity is not finite"):
        check_state(st, step=2)
    st.om[0] = 0.0
    p = st.pairs
    p.ft[0] = np.nan
    with pytest.raises(GuardError, match=r"contact \(grain 0, grain 1\)'s tangential force"):
        check_state(st, step=2)


def test_an_overlap_above_the_stated_share_names_the_contact():
    assert OVERLAP_MAX == 0.5
    check_state(two_discs(0.2), step=1)              # 0.2 cm of r = 0.5: a share of 0.4
    with pytest.raises(GuardError, match=r"loading step 3: contact \(grain 0, grain 1\) "
                                         r"overlaps by 0.6 of the smaller radius"):
        check_state(two_discs(0.3), step=3)


def test_energy_made_from_nothing_beyond_the_bound_stops_the_run():
    st = two_discs(1e-3)
    en = {"dW": 1.0, "dW_body": 0.0, "e_contacts": 2.0, "de_contacts": 1.0, "dD_balance": 0.0}
    check_state(st, step=1, energy_scalars=en)
    made = ENERGY_GROWTH * (1.0 + 1.0) * 1.01       # work 1, stored at the start 1
    with pytest.raises(GuardError, match="loading step 4: the step made .* of energy from "
                                         "nothing"):
        check_state(st, step=4, energy_scalars={**en, "dD_balance": -made})
    # just below the bound: passes
    check_state(st, step=4, energy_scalars={**en, "dD_balance": -0.99 * made / 1.01})


def test_a_guard_stops_a_run_and_keeps_the_steps_before(tmp_path, monkeypatch):
    """End to end: the guard's error stops gemlab.api.run, which records "failed" with it."""

    from gemlab import api
    from granular import guards
    from granular.runfile import open_run

    from conftest import shipped
    text = shipped("isotropic_paper", {"specimen.n_discs": 20})
    f = tmp_path / "s.toml"
    f.write_text(text)
    real = guards.check_state

    def third_fails(state, step, energy_scalars=None, tolerated=0.0, kinetic=0.0):
        if step == 3:
            state.x[5, 1] = np.nan
        real(state, step, energy_scalars, tolerated, kinetic)
    monkeypatch.setattr(api.guards, "check_state", third_fails)
    with pytest.raises(GuardError, match="loading step 3: grain 5's position is not finite"):
        api.run(f, tmp_path / "r.h5", progress=False)
    with open_run(tmp_path / "r.h5") as rf:
        assert rf.n_steps == 2 and rf.status == "failed"
        assert "grain 5's position" in rf.reason


def test_the_energy_guard_tolerates_what_the_stopping_test_leaves_and_no_more():
    """A contact whose force is below the step's residual may be one that nothing balances:
    its energy r^2 / 2 kn is tolerated, and energy beyond it from nothing is still refused."""
    from granular.guards import check_state, stopping_energy
    from conftest import make
    s, st = make("[[stages]]\nkind = \"strain\"\nd_eps_x = 0.0\nd_eps_y = 0.0\nsteps = 1\n",
                 [[1.0, 1.0], [1.999, 1.0]], [0.5, 0.5], box=(0.0, 5.0, 0.0, 5.0))
    kn = 1e8
    f = kn * 1e-3                                    # the pair's force, 1e5 dyn
    A = st.area()
    e = 0.5 * f * f / kn / A                         # its energy density
    made = {"dW": 0.0, "dW_body": 0.0, "e_contacts": e, "de_contacts": e, "dD_balance": -e}
    tol = stopping_energy(st, f, kn)
    assert tol == pytest.approx(e, rel=1e-9)
    check_state(st, 1, made, tol)                     # within the stopping test: accepted
    with pytest.raises(GuardError, match="energy from nothing"):
        check_state(st, 1, made, stopping_energy(st, 0.1 * f, kn))
