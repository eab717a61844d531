"""What a mechanism costs each method: the known limit behind the suite's expected stop of
GEM at kn / sigma_0 = 1e6 (comparisons.suite).

Three discs: a disc of radius 0.45 cm on two of 0.3 cm that stand on the frictionless
bottom wall, under gravity, the walls held. The upper disc pushes the lower two apart
along the wall (no equilibrium until they reach the side walls, a gap g away): a
mechanism, carried without any change of the contact forces. The answer is known in
closed form: the lower discs end against the side walls, and the upper disc's height
follows from the three radii. GEM's release moves a grain by alpha S^-1 F an iteration,
S proportional to kn and F (the weight) independent of it, so the iterations to cross g
grow as kn; the DEM's time step shrinks as 1 / sqrt(kn) and the discs accelerate under a
force independent of kn, so its time steps grow as sqrt(kn). Tolerances fixed in advance.
"""
import numpy as np
import pytest

from gemlab.api import make_solver
from granular.packing import Packing, write_csv
from granular.protocols import programme
from granular.scene import load_scene
from granular.start import initial_state

G = 0.02            # [cm] gap between each lower disc and its side wall
R_LOW, R_UP = 0.3, 0.45
HALF = 0.4          # [cm] half the distance between the lower discs' centres at the start


def _scene(folder, kn, wall_kt):
    W = 2.0 * (HALF + R_LOW + G)
    c = 0.5 * W
    h = np.sqrt((R_LOW + R_UP) ** 2 - HALF ** 2) - 1e-6
    x = np.array([[c - HALF, R_LOW], [c + HALF, R_LOW], [c, R_LOW + h]])
    write_csv(folder / "m.csv", Packing(x, np.array([R_LOW, R_LOW, R_UP]),
                                        np.zeros(3, bool), (0.0, W, 0.0, 2.0)))
    path = folder / f"m_{kn:g}_{wall_kt}.toml"
    path.write_text(f"""[scene]
name = "mechanism"
[specimen]
packing = "m.csv"
[materials]
disc_disc = {{ kn = {kn:g}, kt = {0.7 * kn:g}, friction_deg = 25 }}
disc_wall = {{ kn = {kn:g}, kt = {0.7 * kn * wall_kt:g}, friction_deg = 0.0 }}
density = 2.53
[body_force]
weight_per_area = 1.5e3
[boundary]
kind = "walls"
[[stages]]
kind = "strain"
steps = 1
[solver]
max_iter = 5000000
[dem]
max_steps = 5000000
""")
    return path, c


def _solve(path, solver):
    sc = load_scene(path).with_solver(solver)
    st = initial_state(sc)
    s = make_solver(sc, st)
    (step,) = list(programme(sc))
    return s.solve_step_inplace(st, step), st


@pytest.mark.parametrize("solver, exponent, band", [("gem", 1.0, (8.0, 12.0)),
                                                    ("dem", 0.5, (2.5, 4.0))])
def test_the_cost_of_a_mechanism_grows_as_kn_for_gem_and_as_its_root_for_the_dem(
        tmp_path, solver, exponent, band):
    its = {}
    for kn in (1e8, 1e9):
        path, c = _scene(tmp_path, kn, 1)
        stats, st = _solve(path, solver)
        its[kn] = stats.iterations
        # the closed-form end: the lower discs against the side walls (to their overlap,
        # weight / 2 / kn at most), the upper disc at the height the radii give
        reach = HALF + G
        assert st.x[0, 0] == pytest.approx(c - reach, abs=1e-5)
        assert st.x[1, 0] == pytest.approx(c + reach, abs=1e-5)
        assert st.x[2, 0] == pytest.approx(c, abs=1e-9)
        assert st.x[2, 1] == pytest.approx(R_LOW + np.sqrt((R_LOW + R_UP) ** 2 - reach ** 2),
                                           abs=1e-4)
    ratio = its[1e9] / its[1e8]
    print(f"{solver}: {its[1e8]} -> {its[1e9]} iterations or time steps for kn x 10 "
          f"(ratio {ratio:.2f}, 10^{exponent:g} = {10 ** exponent:.2f})")
    assert band[0] <= ratio <= band[1]


def test_the_papers_frictionless_wall_reading_slows_the_mechanism(tmp_path):
    """kt of a frictionless wall contact in S (the paper's S = sum T^t S_c T) resists a
    move along the wall that the wall itself does not resist: the release carries the
    mechanism more slowly than with kt = 0 on the walls, to the same end."""
    paper, c = _scene(tmp_path, 1e8, 1)
    zero, _ = _scene(tmp_path, 1e8, 0)
    (sp, stp), (sz, stz) = _solve(paper, "gem"), _solve(zero, "gem")
    assert sp.iterations > 2 * sz.iterations
    np.testing.assert_allclose(stp.x, stz.x, atol=1e-5)
