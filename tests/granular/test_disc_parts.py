"""The scene parts that dynamic checks need (issue 21, part 4): [[discs]] tables (initial
velocities, held rotations, point forces and moments) and a body force in any direction.

Exact answers, derived here by hand (not from the code):
1. A disc on two fixed discs under a point force (f_x, f_y) and a point moment M at its
   centre. Both contacts stick, so the answer is the linear elastic one of the disc's
   three equations: K u = (f_x, f_y, M) + the forces of the starting overlaps, with
   K = sum_k B_f,k diag(kn, kt) B_k over the two contacts (du_n = u.n, du_t = u.t + R phi
   for the normal n from the disc to the support, t = (-n_y, n_x); the contact's force on
   the disc -p_n n - p_t t and its moment -R p_t). With the disc's rotation held, phi = 0
   and the two force equations alone give u; the moment goes to the fixture.
2. A disc resting on the bottom wall with its rotation held, under its weight along a
   direction tilted by theta from -y: the wall carries p_n = W cos theta and the
   tangential force W sin theta (below the Coulomb cap, tan theta < tan phi_w). Free to
   turn, the same disc has no equilibrium: the tangential force would turn it.
GEM (jacobi, fire, twolevel) and the DEM must reach both within their stopping tests.
"""
import math
import re

import numpy as np
import pytest

from conftest import make, scene_text, strain_stage, support_forces
from granular.errors import InputError
from granular.scene import parse_scene

KN, KT, PHI = 1e8, 7e7, 45.0  # kt / kn = 0.7 loads two sticking supports tangentially
R, RS = 0.5, 0.25
DELTA0 = 1e-7   # the starting overlap of each support [cm]: p_n = 10 dyn

DEM = "density = 2.53\n[dem]\nunbalanced_tol = 1e-9\nkinetic_tol = 1e-18\n"
METHODS = {"jacobi": "method = \"jacobi\"\n", "fire": "method = \"fire\"\nlanding = true\n",
           "twolevel": "method = \"twolevel\"\n"}


def discs_table(**keys) -> str:
    body = "\n".join(f"{k} = {v}" for k, v in keys.items())
    return f"[[discs]]\n{body}\n"


def solve(scene, st, dem=False):
    """Every loading step by GEM, the DEM (dem = True) or the scene's own dynamic solver
    (dem = "pymunk")."""
    from dem_reference.pymunk_solver import PymunkSolver
    from dem_reference.solver import DEMSolver
    from gem.solver import GEMSolver
    from granular.protocols import programme
    sol = (PymunkSolver(scene, st) if dem == "pymunk" else DEMSolver(scene, st) if dem
           else GEMSolver(scene))
    return [sol.solve_step_inplace(st, step) for step in programme(scene)]


# ----------------------------------------------------------------- 1. loads on a support
ANGLES = (math.radians(25.0), math.radians(35.0))  # left, right of the downward vertical
FORCE = (150.0, -2000.0)                            # [dyn]
MOMENT = 40.0                                       # [dyn cm], counter-clockwise


def normals():
    t1, t2 = ANGLES
    return [np.array([-math.sin(t1), -math.cos(t1)]), np.array([math.sin(t2), -math.cos(t2)])]


def exact_support(force, moment, held):
    """(p_n, p_t) per contact, left first, of the elastic answer (docstring, 1)."""
    K = np.zeros((3, 3))
    start = np.zeros(3)
    for n in normals():
        t = np.array([-n[1], n[0]])
        B = np.array([[n[0], n[1], 0.0], [t[0], t[1], R]])
        Bf = np.array([[n[0], t[0]], [n[1], t[1]], [0.0, R]])
        K += Bf @ np.diag([KN, KT]) @ B
        start += -KN * DELTA0 * np.array([n[0], n[1], 0.0])  # the overlap's push on the disc
    load = np.array([force[0], force[1], moment]) + start
    if held:
        u = np.zeros(3)
        u[:2] = np.linalg.solve(K[:2, :2], load[:2])
    else:
        u = np.linalg.solve(K, load)
    out = []
    for n in normals():
        t = np.array([-n[1], n[0]])
        out.append((KN * (DELTA0 + u[:2] @ n), KT * (u[:2] @ t + R * u[2])))
    return np.array(out)


def support_case(solver, held, dem=False, moment=MOMENT):
    d = R + RS - DELTA0
    t1, t2 = ANGLES
    x = [[0.0, 0.0], [-d * math.sin(t1), -d * math.cos(t1)],
         [d * math.sin(t2), -d * math.cos(t2)], [-3.0, 4.0], [3.0, 4.0]]
    parts = discs_table(ids="[0]", force=f"[{FORCE[0]}, {FORCE[1]}]", moment=moment,
                        **({"fixed_rotation": "true"} if held else {}))
    return make(strain_stage(), x, [R, RS, RS, R, R], boundary=[0, 1, 1, 1, 1],
                boundary_kind="discs", kn=KN, kt=KT, phi=PHI,
                solver="accuracy = 1e-4\n" + solver,
                extra=(DEM if dem else "") + "\n" + parts)


@pytest.mark.parametrize("held", [False, True], ids=["free", "held"])
def test_the_exact_loaded_support_answer_sticks(held):
    f = exact_support(FORCE, MOMENT, held)
    assert np.all(f[:, 0] > 0)
    assert np.all(np.abs(f[:, 1]) < 0.5 * math.tan(math.radians(PHI)) * f[:, 0])
    # the moment matters when the disc may turn, and not when it is held
    assert np.max(np.abs(exact_support(FORCE, 0.0, held) - f)) > (1.0 if not held else -1)
    if held:
        assert np.allclose(exact_support(FORCE, 0.0, True), f, rtol=0, atol=1e-9)


@pytest.mark.parametrize("held", [False, True], ids=["free", "held"])
@pytest.mark.parametrize("method", [*METHODS, "dem"])
def test_point_force_and_moment_give_the_exact_support_forces(method, held):
    dem = method == "dem"
    scene, st = support_case("" if dem else METHODS[method], held, dem=dem)
    solve(scene, st, dem=dem)
    got = np.column_stack(support_forces(st))
    want = exact_support(FORCE, MOMENT, held)
    assert np.max(np.abs(got - want)) < 1e-3 * np.abs(want).max(), (got, want)
    if held:
        assert st.w[0] == 0.0  # the held disc has not turned at all


# ----------------------------------------------------------- 2. a tilted weight, held
THETA = math.radians(12.0)
WEIGHT = 1.5e3  # [dyn/cm^2]


def floor_case(solver, held=True, dem=False):
    W = WEIGHT * math.pi * R * R
    y = R - W * math.cos(THETA) / KN   # set down at its settlement under the normal share
    body = (f"[body_force]\nweight_per_area = {WEIGHT}\n"
            f"direction = [{math.sin(THETA)!r}, {-math.cos(THETA)!r}]\n")
    parts = discs_table(select="\"all\"", fixed_rotation="true" if held else "false")
    return make(strain_stage(), [[2.0, y]], [R], box=(0.0, 4.0, 0.0, 4.0), kn=KN, kt=KT,
                phi=PHI, kn_w=KN, kt_w=KT, phi_w=PHI,
                solver="accuracy = 1e-4\nmax_iter = 20000\n" + solver,
                extra=(DEM if dem else "") + "\n" + body + parts)


@pytest.mark.parametrize("method", [*METHODS, "dem", "pymunk"])
def test_a_held_disc_under_a_tilted_weight_gets_the_exact_floor_forces(method):
    dynamic = method in ("dem", "pymunk")
    scene, st = floor_case("name = \"pymunk\"\n" if method == "pymunk" else
                           "" if dynamic else METHODS[method], dem=dynamic)
    W = WEIGHT * math.pi * R * R
    assert np.allclose(st.body[0, :2], W * np.array([math.sin(THETA), -math.cos(THETA)]))
    solve(scene, st, dem="pymunk" if method == "pymunk" else dynamic)
    p = st.pairs
    a = p.active()
    assert len(a) == 1 and p.j[a[0]] == 1 + 2  # the bottom wall
    c = a[0]
    assert abs(p.fn[c] - W * math.cos(THETA)) < 1e-6 * W
    assert abs(abs(p.ft[c]) - W * math.sin(THETA)) < 1e-6 * W
    # the friction holds it up the slope: the force on the disc opposes the weight's share
    tx = -p.ny[c]  # t = (-n_y, n_x) with n = (0, -1) towards the floor: t = (1, 0)
    assert -p.ft[c] * tx < 0.0


@pytest.mark.parametrize("method", [*METHODS, "dem", "pymunk"])
def test_a_point_force_pushes_a_frictionless_disc_into_its_corner(method):
    """A disc in the box's lower-left corner, frictionless walls, no weight, pushed by a
    point force (-fx, -fy): the left wall carries fx and the floor fy (statics)."""
    fx, fy = 700.0, 1300.0
    dynamic = method in ("dem", "pymunk")
    parts = discs_table(ids="[0]", force=f"[{-fx}, {-fy}]")
    scene, st = make(strain_stage(), [[R - 1e-7, R - 1e-7]], [R], box=(0.0, 4.0, 0.0, 4.0),
                     kn=KN, kt=KT, phi=PHI, kn_w=KN, kt_w=KT, phi_w=0.0,
                     solver=("name = \"pymunk\"\n" if method == "pymunk" else "")
                     + "accuracy = 1e-4\n" + ("" if dynamic else METHODS[method]),
                     extra=(DEM if dynamic else "") + "\n" + parts)
    solve(scene, st, dem="pymunk" if method == "pymunk" else dynamic)
    p = st.pairs
    a = p.active()
    walls = dict(zip(p.j[a] - st.n, p.fn[a]))
    assert set(walls) == {0, 2}   # the left wall and the floor
    assert walls[0] == pytest.approx(fx, rel=1e-6) and walls[2] == pytest.approx(fy, rel=1e-6)


def test_the_same_disc_free_to_turn_finds_no_equilibrium():
    from granular.errors import ConvergenceError
    scene, st = floor_case(METHODS["jacobi"], held=False)
    with pytest.raises(ConvergenceError):
        solve(scene, st)


# ------------------------------------------------------------------- scene and refusals
def floor_scene(parts="", solver="", body=""):
    return scene_text(strain_stage(), extra="density = 2.53\n" + body + parts, solver=solver)


def test_discs_tables_parse_into_what_they_give():
    s = parse_scene(floor_scene(
        discs_table(select="\"grains\"", velocity="[1.0, -2]", omega=3.0)
        + discs_table(ids="[4, 2, 2]", fixed_rotation="true", force="[0, 5.0]", moment=-1.5)
        + discs_table(diameter=0.5, omega=0.0),
        solver="name = \"dem\"",
        body="[body_force]\nweight_per_area = 10.0\ndirection = [3.0, -4.0]\n"))
    a, b, c = s.discs
    assert (a.how, a.which, a.velocity, a.omega, a.moves) == ("select", "grains", (1.0, -2.0),
                                                               3.0, True)
    assert (b.how, b.which, b.fixed_rotation, b.force, b.moment, b.moves) == \
        ("ids", (2, 4), True, (0.0, 5.0), -1.5, False)
    assert (c.how, c.which, c.moves) == ("diameter", 0.5, False)
    assert s.body_force.direction == pytest.approx((0.6, -0.8))
    assert s.moves


@pytest.mark.parametrize("parts, body, words", [
    (discs_table(velocity="[1, 0]"), "", "give one of select"),
    (discs_table(select="\"all\"", ids="[0]", omega=1.0), "", "not select and ids"),
    (discs_table(select="\"some\"", omega=1.0), "", "must be one of all, grains, boundary"),
    (discs_table(ids="[-1]", omega=1.0), "", "whole numbers >= 0"),
    (discs_table(ids="[0]"), "", "gives the discs nothing"),
    (discs_table(ids="[0]", velocity="[1, 2, 3]"), "", "expected two numbers"),
    (discs_table(ids="[0]", spin=1.0), "", "discs[0].spin: unknown key"),
    ("", "[body_force]\nweight_per_area = 1.0\ndirection = [0, 0]\n", "not be the zero"),
], ids=["no selector", "two selectors", "bad select", "negative id", "nothing", "three",
        "unknown key", "zero direction"])
def test_a_bad_discs_table_or_direction_is_one_line(parts, body, words):
    with pytest.raises(InputError) as e:
        parse_scene(floor_scene(parts, solver="name = \"dem\"", body=body))
    assert words in str(e.value) and "\n" not in str(e.value)


def test_gem_refuses_velocities_and_free_motion_in_one_line():
    with pytest.raises(InputError, match=r"discs\[0\]: gem is quasi-static and has no "
                                         "velocities"):
        parse_scene(floor_scene(discs_table(ids="[0]", velocity="[1, 0]")))
    motion = "[[stages]]\nkind = \"motion\"\nduration = 0.01\n"
    with pytest.raises(InputError, match=r"stages\[0\].kind: \"motion\" is free motion"):
        parse_scene(scene_text(motion, extra="density = 2.53\n"))
    dem = parse_scene(floor_scene(discs_table(ids="[0]", velocity="[1, 0]"),
                                  solver="name = \"dem\""))
    with pytest.raises(InputError, match="--solver gem: .*quasi-static"):
        dem.with_solver("gem")
    # held rotations and loads are GEM's too, and zero velocities are no velocities
    held = parse_scene(floor_scene(discs_table(ids="[0]", fixed_rotation="true",
                                               velocity="[0, 0]", omega=0.0)))
    assert not held.moves


@pytest.mark.parametrize("parts, words", [
    (discs_table(ids="[5]", force="[1, 0]"), "disc 5 does not exist (the specimen has 1"),
    (discs_table(diameter=0.3, fixed_rotation="true"), "diameter: selects no disc"),
], ids=["missing id", "empty"])
def test_a_selection_the_specimen_lacks_is_one_line(parts, words):
    with pytest.raises(InputError, match=re.escape(words)):
        make(strain_stage(), [[2.0, 0.5]], [R], box=(0.0, 4.0, 0.0, 4.0),
             extra="density = 2.53\n" + parts)


def test_loads_on_boundary_discs_are_refused():
    with pytest.raises(InputError, match=r"discs\[0\].force: selects boundary discs"):
        make(strain_stage(), [[0, 0], [-3, -3], [3, -3], [0, 3]], [R] * 4,
             boundary=[0, 1, 1, 1], boundary_kind="discs",
             extra=discs_table(select="\"all\"", force="[1, 0]"))


def test_a_point_force_is_in_the_energy_balance():
    """A free disc pushed by a point force and a moment through a move: the loads' work
    is f . dx + (m / r) r dw, as the energy bookkeeping counts it."""
    from granular import energy
    from granular.contact.law import law_table
    scene, st = support_case(METHODS["jacobi"], held=False)
    law = law_table(scene, "test")
    s0 = energy.snapshot(st, law)
    st.x[0] += (1e-5, -2e-5)
    st.w[0] += 3e-5
    e = energy.step_energy(s0, st, law)[1]
    work = FORCE[0] * 1e-5 + FORCE[1] * -2e-5 + MOMENT * 3e-5
    assert e["dW_body"] * st.area() == pytest.approx(work, rel=1e-12)
