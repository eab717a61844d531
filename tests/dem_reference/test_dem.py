"""The explicit DEM reference against exact answers, and against GEM on the same state."""
import copy
import math

import numpy as np
import pytest

from conftest import gemlab, make

HOLD = "[[stages]]\nkind = \"strain\"\nd_eps_x = 0.0\nd_eps_y = 0.0\nsteps = 1\n"


def _dem(extra, x, r, box=(0.0, 10.0, 0.0, 10.0), **kw):
    from dem_reference.solver import DEMSolver
    s, st = make(HOLD, x, r, box=box, extra="density = 2.53\n[dem]\n" + extra, **kw)
    return s, st, DEMSolver(s, st)


def test_two_disc_collision_lasts_the_analytic_contact_time_and_rebounds_elastically():
    s, st, sol = _dem("damping = \"none\"\nsafety = 0.01\n", [[1.99, 2.0], [3.01, 2.0]],
                      [0.5, 0.5])
    v0 = 10.0                                       # [cm/s], head on
    st.v[0] = (v0, 0.0)
    st.v[1] = (-v0, 0.0)
    inside, seen = 0, False
    for _ in range(20_000):
        sol.advance_inplace(st, 1)
        p = st.pairs
        if p.delta[:p.n].max() > 0:
            inside, seen = inside + 1, True
        elif seen:
            break
    m_eff = sol.m[0] / 2
    tc = math.pi * math.sqrt(m_eff / 1e8)            # half period of the linear spring
    assert abs(inside * sol.dt - tc) <= 2 * sol.dt   # within the time resolution
    assert abs(inside * sol.dt / tc - 1) < 0.01
    np.testing.assert_allclose(st.v[:, 0], [-v0, v0], rtol=1e-4)
    np.testing.assert_allclose(st.v[:, 1], 0.0, atol=1e-9)


def test_damped_disc_settles_on_the_bottom_wall_to_weight_over_kn():
    from granular.protocols import programme
    # the stop at an unbalanced ratio u leaves the overlap within about u of weight / kn:
    # u = 1e-6 here, for a check to 1e-4
    s, st, sol = _dem("damping = \"local\"\nunbalanced_tol = 1e-6\nkinetic_tol = 1e-12\n",
                      [[2.0, 0.6]], [0.5], weight=1.5e3)
    stats = sol.solve_step_inplace(st, next(iter(programme(s))))
    weight = 1.5e3 * math.pi * 0.5 ** 2
    assert 0.5 - st.x[0, 1] == pytest.approx(weight / 1e8, rel=1e-4)
    assert stats.unbalanced_ratio <= 1e-6 and stats.kinetic_ratio <= 1e-12


def test_viscous_damping_also_settles_and_accounts_for_the_energy():
    from granular.protocols import programme
    s, st, sol = _dem("damping = \"viscous\"\nviscous_ratio = 0.5\nsafety = 0.02\n", [[2.0, 0.6]], [0.5],
                      weight=1.5e3)
    stats = sol.solve_step_inplace(st, next(iter(programme(s))))
    weight = 1.5e3 * math.pi * 0.5 ** 2
    drop = 0.6 - st.x[0, 1]
    elastic = 0.5 * weight ** 2 / 1e8
    # the weight's work went into the spring and the dashpot (no kinetic energy left)
    A = 100.0
    # the leapfrog's own energy error at contact onset scales as dt^2: measured 3% of the
    # impact energy at safety 0.2, 0.25% at 0.05, 0.02% at 0.02 (used here)
    assert stats.e_damping * A == pytest.approx(weight * drop - elastic, rel=1e-3)


def test_energy_is_conserved_without_damping():
    """Frictionless discs rattling in a box (about 20 contacts at any time, 20 cm/s): kinetic
    + elastic energy stays within 0.5% of its start over 100,000 steps at safety 0.02.
    Measured largest deviation: 0.23% at safety 0.02, 1.1% at 0.05, 4.4% at 0.1 (as dt^2:
    the leapfrog's error at contact onsets and exits, with kinetic energy at half steps)."""
    rng = np.random.default_rng(4)
    xs = np.array([[1.0 + 1.1 * i, 1.0 + 1.1 * j] for i in range(4) for j in range(4)])
    s, st, sol = _dem("damping = \"none\"\nsafety = 0.02\n", xs, np.full(16, 0.5),
                      box=(0.4, 4.9, 0.4, 4.9), phi=0.0, phi_w=0.0)
    st.v[:] = rng.normal(0.0, 20.0, (16, 2))

    def energy():
        p = st.pairs
        kin = 0.5 * np.sum(sol.m[:, None] * st.v ** 2) + \
            0.5 * np.sum(0.5 * sol.m * st.r ** 2 * st.om ** 2)
        el = np.sum(np.where(p.delta[:p.n] > 0, 0.5 * p.fn[:p.n] ** 2 / 1e8, 0.0))
        return kin + el
    sol.advance_inplace(st, 1)
    e0 = energy()
    contacts = 0
    for _ in range(20):
        sol.advance_inplace(st, 5000)
        contacts += int(np.sum(st.pairs.delta[:st.pairs.n] > 0))
        assert abs(energy() / e0 - 1) < 5e-3
    assert contacts > 0                              # they did collide


def test_dem_relaxation_matches_the_gem_equilibrium_of_the_same_state():
    """From one GEM equilibrium (100 discs at sigma_0), the same biaxial strain increment
    solved by GEM and by the DEM gives the same stress increment within 0.5% (both at tight
    tolerances: a = 1 dyn; unbalanced ratio 1e-6). Measured: 0.07%."""
    from dem_reference.solver import DEMSolver
    from gem.solver import GEMSolver
    from granular import analysis
    from granular.protocols import programme
    from granular.scene import parse_scene
    from granular.start import initial_state
    from pathlib import Path
    text = (Path(__file__).resolve().parents[2] / "scenes" / "isotropic_paper.toml").read_text()
    text = text.replace("n_discs = 400 ", "n_discs = 100 ").replace(
        "accuracy = 100.0", "accuracy = 1.0")
    text += ("\n[dem]\ndamping = \"local\"\nunbalanced_tol = 1e-6\nkinetic_tol = 1e-12\n"
             "\n[[stages]]\nkind = \"strain\"\nd_eps_x = 0.0\nd_eps_y = 2e-4\nsteps = 1\n")
    s = parse_scene(text)
    st = initial_state(s)
    steps = list(programme(s))
    gem = GEMSolver(s)
    for step in steps[:-1]:
        gem.solve_step_inplace(st, step)
    st_dem = copy.deepcopy(st)
    s0 = analysis.boundary_stress(st)
    gem.solve_step_inplace(st, steps[-1])
    DEMSolver(s, st_dem).solve_step_inplace(st_dem, steps[-1])
    d_gem = analysis.boundary_stress(st) - s0
    d_dem = analysis.boundary_stress(st_dem) - s0
    assert d_gem[1] > 5e3                                      # a real increment
    np.testing.assert_allclose(d_dem[:2], d_gem[:2], rtol=5e-3)
    np.testing.assert_allclose(st_dem.eps, st.eps, rtol=1e-9)  # the same boundary motion


def _scene_file(tmp_path, materials_extra="density = 2.53\n", dem=""):
    from pathlib import Path
    text = (Path(__file__).resolve().parents[2] / "scenes" / "isotropic_paper.toml").read_text()
    text = text.replace("\ndensity = 2.53\n", "\n")      # the shipped scene's; set here
    text = text.replace("n_discs = 400 ", "n_discs = 40 ").replace(
        "preparation_friction_deg = 17.5", "preparation_friction_deg = 17.5\n" + materials_extra)
    text += dem
    f = tmp_path / "s.toml"
    f.write_text(text)
    return f


@pytest.mark.parametrize("materials, dem, word", [
    ("", "", "materials.density: required by the DEM"),
    ("density = 2.53\n", "\n[dem]\ndt = 1.0\n", "dem.dt: 1 s is above the critical time step"),
    ("density = 2.53\n", "\n[dem]\nlocal_damping = -0.1\n", "dem.local_damping: must be in [0, 1)"),
    ("density = 2.53\n", "\n[dem]\nviscous_ratio = -1\n", "dem.viscous_ratio"),
    ("density = 2.53\n", "\n[dem]\ndamping = \"sticky\"\n", "dem.damping: unknown damping"),
    ("density = -1\n", "", "materials.density: must be positive"),
])
def test_bad_dem_input_is_one_line_and_exit_2(tmp_path, materials, dem, word):
    f = _scene_file(tmp_path, materials, dem)
    out = tmp_path / "run.h5"
    res = gemlab("run", str(f), "--solver", "dem", "--out", str(out), "--quiet", timeout=300)
    assert res.returncode == 2, res.stderr
    assert word in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_gemlab_run_with_the_dem_writes_the_shared_record(tmp_path):

    from granular.runfile import open_run
    f = _scene_file(tmp_path)
    out = tmp_path / "dem.h5"
    res = gemlab("run", str(f), "--solver", "dem", "--out", str(out), "--quiet")
    assert res.returncode == 0, res.stderr
    with open_run(out) as rf:
        assert rf.status == "complete" and rf.attrs["solver_kind"] == "dem"
        st = rf.steps
        # every isotropic target met by the servo, quasi-static by the scene's criteria
        np.testing.assert_allclose(st["p"], [1.875e4, 3.75e4, 7.5e4, 1.125e5, 1.5e5], atol=25.0)
        assert (st["unbalanced_ratio"] <= 1e-3).all() and (st["kinetic_ratio"] <= 1e-6).all()
        assert "case_a" not in st and "alpha" not in st       # GEM's own columns are not there
        assert (st["e_damping"] > 0).all() and (st["dt"] > 0).all()


def test_every_solver_starts_from_one_recorded_state(tmp_path):
    """A GEM run's last recorded step, read back, is the same equilibrium: GEM needs no
    iteration on it, and the DEM started from it stays at its stress."""

    from granular.runfile import open_run
    f = _scene_file(tmp_path)
    gem_run = tmp_path / "gem.h5"
    assert gemlab("run", str(f), "--out", str(gem_run), "--quiet").returncode == 0
    hold = f.read_text().split("[[stages]]")[0] + (
        "[[stages]]\nkind = \"isotropic\"\npressures = [1.5e5]\n")
    h = tmp_path / "hold.toml"
    h.write_text(hold)
    for solver in ("gem", "dem"):
        out = tmp_path / f"hold_{solver}.h5"
        res = gemlab("run", str(h), "--solver", solver, "--from", str(gem_run), "--out",
                     str(out), "--quiet")
        assert res.returncode == 0, res.stderr
        with open_run(gem_run) as a, open_run(out) as b:
            start = a.step(-1)
            again = b.step(0)
            assert b.attrs["started_from"].endswith("step -1")
            if solver == "gem":
                assert int(b.steps["iterations"].iloc[0]) == 0
                np.testing.assert_array_equal(again["grains"]["x"], start["grains"]["x"])
            moved = np.abs(again["grains"]["x"] - start["grains"]["x"]).max()
            assert moved < 1e-3                                  # [cm], radii 0.3-0.6
            np.testing.assert_allclose(b.steps["p"].iloc[0], 1.5e5, atol=25.0)
            np.testing.assert_allclose(b.steps["void_ratio"].iloc[0],
                                       a.steps["void_ratio"].iloc[-1], rtol=1e-3)


def test_a_missing_start_run_is_one_line_and_exit_2(tmp_path):
    f = _scene_file(tmp_path)
    res = gemlab("run", str(f), "--from", str(tmp_path / "nope.h5"), "--out",
                 str(tmp_path / "o.h5"), "--quiet", timeout=300)
    assert res.returncode == 2 and "specimen.from_run" in res.stderr and "nope.h5" in res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "o.h5").exists()


def test_two_discs_collide_through_the_periodic_boundary():
    """The same head-on collision as above, but across the periodic box's edge: the
    contact exists only between nearest images."""
    from dem_reference.solver import DEMSolver
    s, st = make(HOLD, [[0.51, 2.0], [9.49, 2.0]], [0.5, 0.5], box=(0.0, 10.0, 0.0, 10.0),
                 boundary_kind="periodic",
                 extra="density = 2.53\n[dem]\ndamping = \"none\"\nsafety = 0.01\n")
    assert st.periodic and st.pairs.n == 1
    sol = DEMSolver(s, st)
    st.v[0] = (-10.0, 0.0)          # towards each other through x = 0
    st.v[1] = (10.0, 0.0)
    inside, seen = 0, False
    for _ in range(20_000):
        sol.advance_inplace(st, 1)
        p = st.pairs
        if p.n and p.delta[:p.n].max() > 0:
            inside, seen = inside + 1, True
        elif seen:
            break
    tc = math.pi * math.sqrt(sol.m[0] / 2 / 1e8)
    assert abs(inside * sol.dt / tc - 1) < 0.01
    np.testing.assert_allclose(st.v[:, 0], [10.0, -10.0], rtol=1e-4)


def test_a_perturbed_periodic_crystal_relaxes_to_the_exact_stress_and_gem_agrees():
    """A hexagonal crystal of equal discs in a periodic box, spacing d = 2r - delta: each
    disc has six contacts of p_n = kn delta, and the stress is isotropic,
    p = sqrt(3) kn delta / d (exact). Shaken by random moves of delta / 10, frictionless,
    the DEM relaxes it back to that stress within 1e-4; GEM on the relaxed state finds it
    in equilibrium (|F| <= a = 1 dyn) within a few iterations and the same stress."""
    from dem_reference.solver import DEMSolver
    from gem.solver import GEMSolver
    from granular import analysis
    from granular.protocols import programme
    r, dlt, nx, ny = 0.5, 2e-3, 8, 8
    d = 2 * r - dlt
    pts = [((i + 0.5 * (j % 2)) * d, j * d * math.sqrt(3) / 2) for j in range(ny)
           for i in range(nx)]
    x = np.array(pts) + np.random.default_rng(5).uniform(-dlt / 10, dlt / 10, (nx * ny, 2))
    box = (-0.25 * d, (nx - 0.25) * d, -0.5 * d, -0.5 * d + ny * d * math.sqrt(3) / 2)
    s, st = make(HOLD, x, np.full(nx * ny, r), box=box, boundary_kind="periodic", phi=0.0,
                 kt=0.0, solver="accuracy = 1.0",
                 extra="density = 2.53\n[dem]\nunbalanced_tol = 1e-7\nkinetic_tol = 1e-14\n")
    assert np.sum(st.pairs.delta[:st.pairs.n] > 0) == 3 * nx * ny    # six contacts each
    step = next(iter(programme(s)))
    DEMSolver(s, st).solve_step_inplace(st, step)
    exact = math.sqrt(3) * 1e8 * dlt / d
    sig = analysis.boundary_stress(st)
    np.testing.assert_allclose(sig[:2], [exact, exact], rtol=1e-4)
    assert abs(sig[2]) < 1e-4 * exact
    g = GEMSolver(s).solve_step_inplace(st, step)
    assert g.residual <= 1.0 and g.iterations < 1000
    np.testing.assert_allclose(analysis.boundary_stress(st)[:2], [exact, exact], rtol=1e-4)


def test_a_step_that_no_contact_carries_says_so():
    """A stress-controlled step on grains that touch nothing cannot become quasi-static:
    the DEM's stop names that (the unbalanced ratio of no contact, 0, would not)."""
    from granular.errors import ConvergenceError
    from granular.protocols import programme
    from dem_reference.solver import DEMSolver
    s, st = make("[[stages]]\nkind = \"isotropic\"\npressures = [1e4]\n",
                 [[3.0, 3.0], [7.0, 7.0]], [0.5, 0.5], box=(0.0, 10.0, 0.0, 10.0),
                 extra="density = 2.53\n[dem]\nmax_steps = 1000\ncheck_every = 100\n")
    with pytest.raises(ConvergenceError, match="no grain touches another"):
        DEMSolver(s, st).solve_step_inplace(st, next(iter(programme(s))))
