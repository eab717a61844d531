"""Energy of a loading step (Eqs. 21-26): hand-computed dissipation, the energy identity over
a loading-unloading cycle (dry and undrained), and contacts that open or are new."""
import math

import numpy as np
import pytest

from conftest import make, solve_all, strain_stage, wall_forces
from gem.solver import GEMSolver
from granular import energy
from granular.protocols import programme
from granular.scene import parse_scene
from granular.contact.law import law_table


def _solve_with_energy(scene, st, steps, solver=None):
    solver = solver or GEMSolver(scene)
    out = []
    for step in steps:
        law = law_table(scene, step.friction)
        s0 = energy.snapshot(st, law)
        solver.solve_step_inplace(st, step)
        out.append(energy.step_energy(s0, st, law))
    return out


def test_sliding_disc_dissipation_known_by_hand():
    # a disc pressed between two frictional walls (phi 20 deg), pushed along them above the
    # threshold: it slides until the right wall stops it. Both contacts load elastically to
    # the cap c = p_n tan(phi), then slip: each dissipates c (dx - c / kt).
    r, phi, kt = 0.5, 20.0, 7e7
    scene, st = make(strain_stage(dey=4e-4) + strain_stage(), [[1.0, 0.5]], [r],
                     box=(0.0, 2.0, 0.0, 1.0), phi_w=phi, kt_w=kt, solver="accuracy = 0.1\n")
    steps = list(programme(scene))
    solver = GEMSolver(scene)
    solver.solve_step_inplace(st, steps[0])
    fn = wall_forces(st)[2]
    cap = fn * math.tan(math.radians(phi))
    st.body[0, :2] = (1.5 * 2 * cap, 0.0)
    x0 = st.x[0, 0]
    (rows, sc), = _solve_with_energy(scene, st, steps[1:], solver)
    dx = st.x[0, 0] - x0
    assert dx > 0.4
    slide = dx - cap / kt
    A = st.area()
    assert sc["dD_iter"] * A == pytest.approx(2 * cap * slide, rel=1e-3)
    # Eq. 24 with the mean of start and end p_t (0 and c) counts half of it: the linear
    # assumption of Eq. 25 fails for a contact that starts to slip within the step
    both = np.isin(rows["j"] - st.n, (2, 3))        # the bottom and top walls
    assert both.sum() == 2
    assert np.allclose(rows["dd"][both], 0.5 * cap * slide, rtol=1e-3)
    # the walls hold still; the push does work 3 c dx. Friction takes 2 c dx; the rest, the
    # work of the unbalanced force (b - 2 c) dx that would become kinetic energy, is taken
    # by GEM's fixing forces: work minus stored energy exceeds friction by it (unstable step)
    assert sc["dW"] == 0.0
    assert (sc["dD_balance"] - sc["dD_iter"]) * A == pytest.approx(cap * dx, rel=1e-2)


CYCLE = """
[specimen]
generator = "polydisperse"
n_discs = 40
diameters = [0.6, 0.9, 1.2]
solid_fraction = 0.55
seed = 4
[materials]
disc_disc = {{ kn = 1e8, kt = 7e7, friction_deg = 25.0 }}
disc_wall = {{ kn = 1e8, kt = 7e7, friction_deg = 0.0 }}
[body_force]
weight_per_area = 1.5e3
{water}
[[stages]]
kind = "isotropic"
pressures = [2.5e4, 5e4]
{stages}
[solver]
accuracy = 5.0
stress_tol = 1.0
"""


@pytest.fixture(scope="module")
def dense():
    return solve_all(parse_scene(CYCLE.format(water="", stages="")))


def test_energy_identity_over_a_loading_unloading_cycle(dense):
    """Work of the walls and of the weight = change of contact energy + slip dissipation,
    per stable step within 2% of the step's work. The gap is GEM's departure from a
    quasi-static path within a step and shrinks with the step: at d_gamma = 2e-4 it reaches
    4-15% of dW on this packing, at 5e-5 at most 1.1%."""
    stages = ('[[stages]]\nkind = "mixed_shear"\nd_gamma = 5e-5\np = 5e4\nsteps = 4\n'
              '[[stages]]\nkind = "mixed_shear"\nd_gamma = -5e-5\np = 5e4\nsteps = 4\n')
    scene = parse_scene(CYCLE.format(water="", stages=stages))
    import copy
    st = copy.deepcopy(dense)
    out = _solve_with_energy(scene, st, [s for s in programme(scene) if s.stage > 0])
    for rows, sc in out:
        gap = sc["dW"] + sc["dW_body"] - sc["de_contacts"] - sc["dD_iter"]
        assert abs(gap) <= 0.02 * abs(sc["dW"])
        assert sc["dD_iter"] >= 0
    d = sum(sc["dD_iter"] for _, sc in out)
    assert d > 0                        # friction dissipates over the cycle
    assert abs(sum(sc["dD_balance"] for _, sc in out) - d) <= 0.02 * sum(abs(sc["dW"]) for _, sc in out)


def test_energy_identity_undrained_with_water_energy(dense):
    """The same identity with the pore water's work and energy, for a total-stress increment
    followed by a small undrained cycle; water soft enough (Kw = 1e8) to take a share."""
    stages = ('[[stages]]\nkind = "undrained_shear"\np = 5.1e4\n'
              'cyclic = { increment = 2.5e2, amplitude = 5e2, cycles = 1 }\n')
    scene = parse_scene(CYCLE.format(water="[pore_water]\nbulk_modulus = 1e8\n", stages=stages))
    import copy
    from granular.packing import Packing
    from granular.start import initial_state
    st = copy.deepcopy(dense)
    st.water = initial_state(scene, Packing(st.x, st.r, st.kinematic, tuple(st.wall_pos))).water
    out = _solve_with_energy(scene, st, [s for s in programme(scene) if s.stage > 0])
    first = out[0][1]
    assert first["dW_water"] > 0 and first["de_water"] > 0     # the total-stress step loads the water
    for rows, sc in out:
        gap = (sc["dW"] + sc["dW_body"] + sc["dW_water"] - sc["de_contacts"] - sc["de_water"]
               - sc["dD_iter"])
        scale = abs(sc["dW"]) + abs(sc["dW_water"]) + abs(sc["dW_body"])
        assert abs(gap) <= 0.02 * scale


def test_contacts_that_open_and_new_contacts():
    # two discs apart between the walls; step 1 squeezes them together (every contact is
    # NEW), step 2 opens the box beyond the overlaps (every contact OPENS)
    r = 0.5
    scene, st = make(strain_stage(dex=2e-3) + strain_stage(dex=-3e-3),
                     [[0.5005, 1.0], [1.5015, 1.0]], [r, r], box=(0.0, 2.002, -5.0, 5.0),
                     solver="accuracy = 0.1\n")
    assert st.pairs.active().size == 0
    steps = list(programme(scene))
    solver = GEMSolver(scene)
    (rows, sc), = _solve_with_energy(scene, st, steps[:1], solver)
    assert list(rows["kind"]) == [energy.NEW] * 3
    assert np.all(rows["fn"] > 0)
    assert sc["dW"] > 0 and sc["de_contacts"] > 0
    (rows, sc), = _solve_with_energy(scene, st, steps[1:2], solver)
    assert list(rows["kind"]) == [energy.OPENED] * 3
    assert np.all(rows["fn"] == 0.0) and np.all(rows["ft"] == 0.0)
    # a head-on squeeze has no friction work: nothing dissipated
    assert np.all(np.abs(rows["dd"]) < 1e-12) and np.all(rows["dd_iter"] == 0.0)
    assert sc["de_contacts"] < 0 and sc["dW"] < 0          # the walls take the energy back
