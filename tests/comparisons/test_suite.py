"""The stiff and extreme suite's cases are what they say they are (comparisons.suite)."""
import numpy as np
import pytest

from comparisons import suite as S
from gemlab.api import run
from granular.scene import load_scene
from granular.start import initial_state


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("suite")
    f = d / "base.h5"
    run(load_scene(S.write_case(S.CASES[0], d)), f, progress=False)
    return d, f


def test_every_case_is_a_valid_scene_that_varies_what_it_names(base_run):
    d, f = base_run
    names = [c.name for c in S.CASES]
    assert len(set(names)) == len(names)
    for c in S.CASES:
        sc = load_scene(S.write_case(c, d, base_run=f))
        m = sc.materials.disc_disc
        assert m.kn / S.SIGMA0 == pytest.approx(c.kn_over_s0)
        assert m.kt / m.kn == pytest.approx(c.kt_over_kn)
        assert m.friction_deg == c.friction_deg
        assert sc.materials.disc_wall.friction_deg == 0.0
        assert (sc.materials.disc_wall.kt == 0.0) == (not c.wall_kt or c.kt_over_kn == 0.0)
        assert (sc.pore_water is not None) == (c.shear == "undrained")
        if sc.pore_water is not None:
            assert sc.pore_water.bulk_modulus == c.kw
        assert (sc.specimen.from_run is not None) == c.consolidated
        for solver, why in c.expected.items():
            assert solver in ("gem", "dem", "pymunk") and len(why) > 20


def _contacts(x, r, tol=1e-9):
    d = np.hypot(*(x[:, None, :] - x[None, :, :]).transpose(2, 0, 1))
    touch = d <= r[:, None] + r[None, :] + tol
    np.fill_diagonal(touch, False)
    return touch.sum(axis=1)


def test_the_special_packings():
    by = {c.name: c for c in S.CASES}
    hexp = S.packing_for(by["hex_crystal"])
    assert np.all(hexp.r == hexp.r[0])
    nc = _contacts(hexp.x, hexp.r)
    assert nc.max() == 6 and np.sum(nc == 6) >= 20       # the interior of a crystal
    big = S.packing_for(by["size_1_10"])
    assert big.r.max() / big.r.min() == pytest.approx(10.0)
    rat = S.packing_for(by["rattlers"])
    small = rat.r == rat.r.min()
    assert small.sum() >= 5 and rat.r.min() < 0.5 * np.median(rat.r)
    loose = S.packing_for(by["very_loose"])
    area = (loose.box[1] - loose.box[0]) * (loose.box[3] - loose.box[2])
    assert np.pi * np.sum(loose.r ** 2) / area == pytest.approx(0.45, rel=1e-6)
    for pk in (hexp, big, rat, loose):                 # every disc inside its walls
        x0, x1, y0, y1 = pk.box
        assert np.all(pk.x[:, 0] - pk.r >= x0 - 1e-12) and np.all(pk.x[:, 0] + pk.r <= x1 + 1e-12)
        assert np.all(pk.x[:, 1] - pk.r >= y0 - 1e-12) and np.all(pk.x[:, 1] + pk.r <= y1 + 1e-12)


def test_a_consolidated_case_starts_from_the_base_state(base_run):
    d, f = base_run
    c = [c for c in S.CASES if c.consolidated][0]
    st = initial_state(load_scene(S.write_case(c, d, base_run=f)))
    base = initial_state(load_scene(S.write_case(S.CASES[0], d)))
    assert st.n == base.n and not np.allclose(st.x, base.x)   # moved by consolidation


def test_a_listed_stop_is_typed_and_recorded_and_an_unlisted_one_fails(base_run):
    """GEM on kn / sigma_0 = 1e6 is listed beforehand (a mechanism carried at |F| / kn an
    iteration, test_mechanism_cost.py); cut short here by a small cap, it stops with
    ConvergenceError, finite, and the suite's verdict is the listed stop; the same stop on
    a case that lists nothing is a failure."""
    from dataclasses import replace
    from gemlab.compare import _finite, _verdict, solve
    d, f = base_run
    by = {c.name: c for c in S.CASES}
    assert "gem" in by["kn_1e6"].expected and "dem" not in by["kn_1e6"].expected
    sc = load_scene(S.write_case(by["kn_1e6"], d, base_run=f))
    sc = replace(sc, solver=replace(sc.solver, max_iter=20_000))
    o = solve(sc, initial_state(sc), "gem")
    assert o.status == "stopped" and o.error_type == "ConvergenceError"
    assert "not converged after 20000 iterations" in o.error and _finite(o.state)
    row = dict(solver="gem", status=o.status, finite=True, error_type=o.error_type)
    assert _verdict({**row, "expected_stop": by["kn_1e6"].expected["gem"]}) == "expected stop"
    assert _verdict({**row, "expected_stop": ""}) == "FAIL: unexpected stop (ConvergenceError)"
    assert _verdict({**row, "status": "converged", "expected_stop": "x" * 30}).startswith(
        "FAIL: converged but expected")
