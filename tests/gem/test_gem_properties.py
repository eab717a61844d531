"""Properties of the release: the order of grains does not matter (Jacobi, not
Gauss-Seidel), and the case-c move rolls without tangential relative displacement."""
import numpy as np
import pytest

from conftest import make, run_steps, strain_stage
from gem import kernels as K
from granular.arrays import Contacts, Grains
from granular.packing import polydisperse


def _run(order):
    pk = polydisperse(30, [0.6, 0.9, 1.2], solid_fraction=0.55, seed=7)
    x, r = pk.x[order], pk.r[order]
    scene, st = make(strain_stage(dex=0.02 / 3, dey=0.02 / 3, steps=3), x, r, box=pk.box,
                     weight=1.5e3, phi=25.0)
    stats = run_steps(scene, st)
    return st, stats


def test_release_order_does_not_matter():
    n = 30
    perm = np.random.default_rng(0).permutation(n)
    a, sa = _run(np.arange(n))
    b, sb = _run(perm)
    # grain perm[k] of the first run is grain k of the second
    assert np.allclose(b.x, a.x[perm], rtol=0, atol=1e-9)
    assert [s.iterations for s in sa] == [s.iterations for s in sb]


def test_case_c_move_keeps_du_t_zero_and_releases_the_normal_part():
    # one grain on one contact with an arbitrary normal: Eq. 12
    th = 0.7
    n = np.array([np.cos(th), np.sin(th)])
    F = np.array([[300.0, -200.0, 50.0]])
    S = np.zeros((1, 6))
    body = np.array([[0.0, -500.0]])
    nc = np.array([1])
    last_c = np.array([0])
    pi = np.array([0])
    pj = np.array([1])          # a wall index (N = 1): the disc-wall row of the law
    law = np.array([[1e8, 7e7, 0.5, 0.0], [2e8, 7e7, 0.0, 0.0]])
    params = np.array([0.75, 0.5, 20.0, 20.0, 1e-10, 1e8])
    dX = np.zeros((1, 3))
    ft = np.array([123.0])
    acc = np.zeros((1, 3))
    cases = np.zeros(4, np.int64)
    g = Grains(np.zeros((1, 2)), np.zeros(1), np.full(1, 0.5), body, np.zeros(1, bool),
               np.zeros(1, bool))
    c = Contacts(pi, pj, 1, np.array([n[0]]), np.array([n[1]]), np.full(1, 1e-4),
                 np.zeros(1), ft, acc, np.zeros(1), law)
    K.release(g, c, params, K.work_arrays(1)._replace(F=F, S=S, nc=nc, last_c=last_c, dX=dX,
                                                      cases=cases))
    t = np.array([-n[1], n[0]])
    du_n = dX[0, :2] @ n
    du_t = dX[0, :2] @ t + dX[0, 2]
    assert cases[2] == 1
    assert abs(du_t) < 1e-18
    assert du_n == pytest.approx(-0.5 * (F[0, :2] @ n) / 2e8, rel=1e-14)   # -alpha' f.n / kn
    assert dX[0, :2] @ t == pytest.approx(20.0 * (body[0] @ t) / 2e8, rel=1e-14)  # beta' b.t / kn
    assert ft[0] == 0.0                                               # p_t released
    assert acc[0, 1] == pytest.approx(0.5 * 123.0 ** 2 / 7e7, rel=1e-14)  # and its energy


def _stored_state(name, guard, max_iter):
    """(scene, state, npz data) of tests/data/<name>_scene.toml and <name>_state.npz, the
    scene's solver with cycle_guard = guard and max_iter; see tests/data/make_<name>_state.py
    for the provenance of each."""
    from dataclasses import replace
    from pathlib import Path

    from granular.packing import Packing
    from granular.scene import load_scene
    from granular.start import initial_state

    data = Path(__file__).resolve().parents[1] / "data"
    scene = load_scene(data / f"{name}_scene.toml")
    scene = replace(scene, solver=replace(scene.solver, cycle_guard=guard, max_iter=max_iter))
    d = np.load(data / f"{name}_state.npz")
    st = initial_state(scene, Packing(d["x"], d["r"], np.zeros(len(d["r"]), bool),
                                      tuple(d["wall_pos"])))
    st.w[:] = d["w"]
    keys = d["i"] * (st.n + 4) + d["j"]
    p = st.pairs
    pos = np.searchsorted(keys, p.keys(st.n))
    hit = (pos < len(keys)) & (keys[np.minimum(pos, len(keys) - 1)] == p.keys(st.n))
    p.ft[:p.n][hit] = d["ft"][pos[hit]]
    return scene, st, d


def _two_cycle_state(guard, max_iter):
    """The stored state on which the paper's release locks into a two-cycle."""
    from gem.solver import GEMSolver
    from granular.protocols import programme
    scene, st, _ = _stored_state("two_cycle", guard, max_iter)
    return GEMSolver(scene), st, list(programme(scene))[1]


def test_release_two_cycle_is_broken_by_the_guard():
    from granular.errors import ConvergenceError
    solver, st, step = _two_cycle_state(False, 50_000)
    with pytest.raises(ConvergenceError, match="not converged"):
        solver.solve_step_inplace(st, step)         # the paper's constant alpha: stuck
    solver, st, step = _two_cycle_state(True, 50_000)
    stats = solver.solve_step_inplace(st, step)
    assert stats.cycles >= 1 and stats.alpha < 0.75
    assert stats.residual <= 100.0


def _four_cycle_state(guard, max_iter):
    """The stored liquefied state on which the release locks into an exact period-4 cycle,
    with the water and the target of its step."""
    from gem.solver import GEMSolver
    from granular.protocols import LoadStep
    scene, st, d = _stored_state("four_cycle", guard, max_iter)
    st.water[:] = d["water"]
    st.eps[:] = d["eps"]
    step = LoadStep(1, 68, "undrained_shear", d["M"], d["stress_mode"], d["target"],
                    np.zeros(2), "test", False, True)
    solver = GEMSolver(scene)
    st.friction = "test"  # the forces already obey the test law
    return solver, st, step


def test_release_four_cycle_is_seen_and_broken_by_the_guard():
    """An exact limit cycle of period 4 in a liquefied specimen: the two-cycle test alone
    missed it and the step ran to the 5e6 cap (seed 2 of the paper scene)."""
    from granular.errors import ConvergenceError
    solver, st, step = _four_cycle_state(False, 20_000)
    with pytest.raises(ConvergenceError, match="not converged") as e:
        solver.solve_step_inplace(st, step)           # the paper's constant alpha: stuck
    assert "at grain 17" in str(e.value)
    solver, st, step = _four_cycle_state(True, 400_000)
    stats = solver.solve_step_inplace(st, step)
    assert stats.cycles >= 1 and stats.alpha < 0.75
    assert stats.residual <= 100.0 and stats.stress_error <= 25.0


def test_a_steady_free_fall_is_not_a_cycle():
    """One grain without contacts moves by the same beta B / kn every iteration (period
    1): not a limit cycle, the guard must not lower alpha for it."""
    from conftest import make, run_steps, strain_stage
    s, st = make(strain_stage(dex=0.0), [[0.55, 3.0]], [0.5], box=(0.0, 1.1, 0.0, 5.0),
                 weight=1.5e3)
    stats = run_steps(s, st)[-1]
    assert stats.iterations > 1000                          # it fell freely for a while
    assert abs(st.x[0, 1] - 0.5) < 0.01                     # and rests on the bottom wall
    assert stats.cycles == 0 and stats.alpha == 0.75


# in the slow run, which runs one test at a time: a process compiling beside it (the
# default run's other worker) adds its own cache entries between the two looks
@pytest.mark.slow
def test_numba_cache_is_reused_across_processes():
    """A second process loads the compiled kernels from numba's cache instead of adding new
    entries (kernels that take jitted functions as arguments recompile in every process):
    GEM's Jacobi and FIRE iterations and the DEM's time steps, which take their arrays as
    namedtuples (granular.arrays)."""
    import subprocess
    import sys
    from pathlib import Path

    import dem_reference.kernels
    import gem.kernels

    code = ("from conftest import make, run_steps, strain_stage, shipped\n"
            "s, st = make(strain_stage(dex=1e-4), [[0.5, 1.0], [1.5, 1.0]], [0.5, 0.5], "
            "box=(0.0, 2.0, -5.0, 5.0))\nrun_steps(s, st)\n"
            "import tempfile, pathlib\n"
            "from gemlab import api\n"
            "from granular.scene import parse_scene\n"
            "d = pathlib.Path(tempfile.mkdtemp())\n"
            "ch = {'specimen.n_discs': 12, 'stages.0.pressures': [1.875e4], "
            "'dem.mass_scale': 100.0}\n"
            "for solver, extra in (('dem', {}), (None, {'solver.method': 'fire'})):\n"
            "    api.run(parse_scene(shipped('isotropic_paper', {**ch, **extra})), d / 'r.h5', "
            "progress=False, solver=solver, overwrite=True)\n")
    tests = Path(__file__).resolve().parents[1]
    kernels = {"iterate": gem.kernels, "fire_iterate": gem.kernels,
               "run_steps": dem_reference.kernels}

    def entries():
        return {name: sorted(p.name for p in
                             (Path(mod.__file__).parent / "__pycache__").glob(
                                 f"kernels.{name}-*.nbc"))
                for name, mod in kernels.items()}

    subprocess.run([sys.executable, "-c", code], cwd=tests, check=True)
    first = entries()
    subprocess.run([sys.executable, "-c", code], cwd=tests, check=True)
    assert entries() == first and all(first.values()), first
