"""Exact answers that the release's path must not spoil (issue 20, part 5).

1. A regular hexagonal lattice of equal discs, pre-compressed, bounded by boundary discs,
   under a small strain increment. Every contact family's force increment and the stress
   increment follow from the affine map (exact for a hexagonal lattice: with every disc at
   the affine image of its centre and no rotation, each interior disc's six contacts cancel
   in force and, since sum sin 2 theta = sum cos 2 theta = 0 over the six directions, in
   moment too). The exact answer is elastic with a margin of two on the Coulomb cap. The
   paper's release moves the boundary alone at the step's start, so the first layer of
   contacts takes the whole relative displacement of the boundary and slips (shown below);
   the affine start (solver.predictor = "affine") and the DEM, which ramps the boundary,
   give the exact answer.
2. A disc resting on two fixed discs under its weight. The exact answer is the linear
   elastic one of the three equations of the disc (small displacement, both contacts
   sticking). Placed touching both (zero overlap), the paper's case b carries the disc
   beta B / kn, some 40 times deeper than it settles, and the end state misses the exact
   forces (shown below); the landing free flight (solver.landing) sets it down where it
   first touches, and the release then loads both contacts along its own path: the exact
   answer. Where the disc touches one support first and rolls onto the other (case c),
   the Jacobi release is exact; FIRE's velocity would carry the rolling disc on into the
   second support, and its landing sets it down there as well (case c lands under FIRE).
   The DEM, which sets the disc down through its damped dynamics, finds the exact answer
   too on the symmetric support.
"""
import math

import numpy as np
import pytest

from conftest import make, strain_stage, support_forces

KN, KT, PHI = 1e8, 7e7, 25.0
R = 0.5
DELTA0 = 4e-4   # the pre-compression overlap [cm]: p_n = 4e4 dyn before the increment


# ---------------------------------------------------------------------------- the lattice
def hex_lattice(nx, ny, d):
    """Centres of a hexagonal lattice of spacing d (rows along x), and the boundary flags of
    its outer ring."""
    pts, edge = [], []
    for j in range(ny):
        for i in range(nx):
            pts.append(((i + 0.5 * (j % 2)) * d, j * d * math.sqrt(3) / 2))
            edge.append(i in (0, nx - 1) or j in (0, ny - 1))
    return np.array(pts), np.array(edge)


def exact_lattice_forces(x0, i, j, de, delta0):
    """(p_n, |p_t|) of each contact (i, j) after the affine increment de of the lattice
    whose centres are x0 and whose contacts start at overlap delta0 and p_t = 0: the new
    overlap from the mapped centres, and kt times the tangential relative displacement of
    one affine move, |(dx_i - dx_j) . t| with dx = -(1 - exp(-de)) (x - c)."""
    s = np.exp(-np.asarray(de))
    a = x0[j] - x0[i]
    d = np.linalg.norm(a, axis=1)
    n = a / d[:, None]
    t = np.stack([-n[:, 1], n[:, 0]], axis=1)
    pn = KN * (2 * R - np.linalg.norm(a * s, axis=1))
    du = np.sum(((1 - s) * a) * t, axis=1)
    return pn, np.abs(KT * du), n


def lattice_case(de, solver, nx=12, ny=11, delta0=DELTA0, dem=False):
    d = 2 * R - delta0
    x, edge = hex_lattice(nx, ny, d)
    extra = ("density = 2.53\n[dem]\nunbalanced_tol = 1e-7\nkinetic_tol = 1e-14\n"
             "ramp_steps = 20000\n") if dem else ""
    scene, st = make(strain_stage(*de), x, np.full(len(x), R), boundary=edge,
                     boundary_kind="discs", kn=KN, kt=KT, phi=PHI,
                     solver="accuracy = 0.01\n" + solver, extra=extra)
    return scene, st, x.copy()


def solve(scene, st, dem=False):
    from dem_reference.solver import DEMSolver
    from gem.solver import GEMSolver
    from granular.protocols import programme
    sol = DEMSolver(scene, st) if dem else GEMSolver(scene)
    return [sol.solve_step_inplace(st, step) for step in programme(scene)]


def lattice_errors(st, x0, de, delta0=DELTA0):
    """Largest errors of p_n and |p_t| over the touching contacts against the exact answer
    [dyn], and the total Coulomb slip of the step [cm]."""
    from granular.contact.kernels import SLIP
    p = st.pairs
    a = p.active()
    pn, pt, _ = exact_lattice_forces(x0, p.i[a], p.j[a], de, delta0)
    return (np.max(np.abs(p.fn[a] - pn)), np.max(np.abs(np.abs(p.ft[a]) - pt)),
            float(np.sum(p.acc[:p.n, SLIP])))


DE_SHEAR = (1e-4, -1e-4)
DE_AXIAL = (0.0, 1.5e-4)


@pytest.mark.parametrize("de", [DE_SHEAR, DE_AXIAL], ids=["pure-shear", "axial"])
def test_the_exact_lattice_answer_is_elastic_with_a_margin(de):
    x, edge = hex_lattice(12, 11, 2 * R - DELTA0)
    from scipy.spatial import cKDTree
    i, j = np.array(sorted(cKDTree(x).query_pairs(2 * R))).T
    pn, pt, _ = exact_lattice_forces(x, i, j, de, DELTA0)
    assert np.all(pt <= 0.5 * math.tan(math.radians(PHI)) * pn)
    assert np.all(pn > 0)


@pytest.mark.parametrize("method", ["jacobi", "fire"])
@pytest.mark.parametrize("de", [DE_SHEAR, DE_AXIAL], ids=["pure-shear", "axial"])
def test_affine_start_gives_the_exact_lattice_forces_and_no_slip(method, de):
    scene, st, x0 = lattice_case(de, f'method = "{method}"\npredictor = "affine"\n')
    solve(scene, st)
    en, et, slip = lattice_errors(st, x0, de)
    # increments are about 1e4 dyn; the second-order terms of the tangential sum over
    # moves are below 1e-4 of them
    assert en < 1.0 and et < 1.0
    assert slip == 0.0


def test_dem_ramp_gives_the_exact_lattice_forces_and_no_slip():
    de = DE_SHEAR
    scene, st, x0 = lattice_case(de, "", dem=True)
    solve(scene, st, dem=True)
    en, et, slip = lattice_errors(st, x0, de)
    assert en < 1e-3 * KN * 1e-4 and et < 1e-3 * KT * 1e-4
    assert slip == 0.0


@pytest.mark.parametrize("method", ["jacobi", "fire"])
def test_the_papers_boundary_start_makes_the_first_layer_slip(method):
    """Shown, not wanted: the paper's release (the boundary moved alone) on the same lattice
    slips where the exact answer is elastic, and misses the exact tangential forces."""
    scene, st, x0 = lattice_case(DE_SHEAR, f'method = "{method}"\n')
    solve(scene, st)
    en, et, slip = lattice_errors(st, x0, DE_SHEAR)
    assert slip > 0.0
    assert et > 100.0        # dyn, against increments of some 6e3


# ------------------------------------------------------------------- the two-disc support
RS = 0.25  # the supports' radius [cm]: small, so that they do not touch each other


def support(theta1, theta2, start_overlap, solver, weight=1.5e3, dem=False):
    """A disc of radius R at the origin on two fixed (boundary) discs of radius RS whose
    centres lie at R + RS - start_overlap along the directions theta1 left and theta2 right
    of the downward vertical; two far boundary discs above close the boundary polygon."""
    d = R + RS - start_overlap
    x = [[0.0, 0.0],
         [-d * math.sin(theta1), -d * math.cos(theta1)],
         [d * math.sin(theta2), -d * math.cos(theta2)],
         [-3.0, 4.0], [3.0, 4.0]]
    extra = ("density = 2.53\n[dem]\nunbalanced_tol = 1e-8\nkinetic_tol = 1e-16\n"
             if dem else "")
    return make(strain_stage(), x, [R, RS, RS, R, R],
                boundary=[0, 1, 1, 1, 1], boundary_kind="discs", kn=KN, kt=KT, phi=PHI,
                weight=weight, solver="accuracy = 1e-3\n" + solver, extra=extra)


def exact_support(theta1, theta2, weight=1.5e3):
    """Small-displacement elastic answer of the disc on two sticking contacts: (ux, uy,
    rotation) and per contact (p_n, p_t) with p_t on the disc along t = (-n_y, n_x) of the
    normal n from the disc to the support. Contact k: relative displacement
    u + R phi t_k; p_n = kn (u + R phi t).n, force on the disc -p_n n - p_t t with
    p_t = kt (u.t + R phi); equilibrium with the weight W = (0, -w pi R^2)."""
    w = weight * math.pi * R ** 2
    ns = [np.array([-math.sin(theta1), -math.cos(theta1)]),
          np.array([math.sin(theta2), -math.cos(theta2)])]
    K = np.zeros((3, 3))
    for n in ns:
        t = np.array([-n[1], n[0]])
        B = np.array([[n[0], n[1], 0.0], [t[0], t[1], R]])   # (du_n, du_t) = B (u, phi)
        Bf = np.array([[n[0], t[0]], [n[1], t[1]], [0.0, R]])  # force / moment of (p_n, p_t)
        K += Bf @ np.diag([KN, KT]) @ B
    u = np.linalg.solve(K, np.array([0.0, -w, 0.0]))
    forces = []
    for n in ns:
        t = np.array([-n[1], n[0]])
        forces.append((KN * (u[:2] @ n), KT * (u[:2] @ t + R * u[2])))
    return u, forces


# (left, right) angles of the supports from the downward vertical [deg]: in each the exact
# answer sticks (test below); at 10-20 and 15-25 the disc touches its left support first
# and rolls on it (case c) to the other
GEOMETRIES = [(10, 20), (15, 25), (20, 30), (30, 30)]
IDS = [f"{a}-{b}" for a, b in GEOMETRIES]


def rad(angles):
    return tuple(math.radians(a) for a in angles)


@pytest.mark.parametrize("angles", GEOMETRIES, ids=IDS)
def test_the_exact_support_answer_sticks(angles):
    _, forces = exact_support(*rad(angles))
    for pn, pt in forces:
        assert pn > 0 and abs(pt) < 0.95 * math.tan(math.radians(PHI)) * pn


def support_error(angles, solver, dem=False):
    """Largest relative error of (p_n, |p_t|) of the two contacts against the exact answer,
    for the disc placed touching both supports."""
    _, forces = exact_support(*rad(angles))
    scene, st = support(*rad(angles), 0.0, solver, dem=dem)
    stats = solve(scene, st, dem=dem)
    fn, ft = support_forces(st)
    ex = np.abs(np.array(forces))
    return np.max(np.abs(np.abs(np.c_[fn, ft]) - ex) / ex), stats


DIRECT = [(20, 30), (30, 30)]    # the disc lands on both supports at once
ROLLING = [(10, 20), (15, 25)]   # it touches the left one first and rolls onto the other


@pytest.mark.parametrize("angles", DIRECT, ids=["20-30", "30-30"])
@pytest.mark.parametrize("method", ["jacobi", "fire"])
def test_a_landing_disc_gets_the_exact_support_forces(method, angles):
    err, stats = support_error(angles, f'method = "{method}"\nlanding = true\n')
    assert stats[-1].landed >= 1
    assert err < 2e-4


@pytest.mark.parametrize("angles", ROLLING, ids=["10-20", "15-25"])
@pytest.mark.parametrize("method", ["jacobi", "fire"])
def test_a_disc_rolling_onto_its_second_support_gets_the_exact_forces(method, angles):
    """The paper's case c rolls the disc on its first support (p_t = 0 there) by
    beta' b.t / kn a move until it meets the second: the Jacobi release ends within 1e-3 of
    the exact answer (2.5e-4 and 1.0e-3 measured), the landing not needed; FIRE, whose
    velocity carried the disc on into the second support (55% and 5% off), lands it there
    (5.7e-5 and 2.1e-5 measured)."""
    err, stats = support_error(angles, f'method = "{method}"\nlanding = true\n')
    assert stats[-1].cases[2] >= 1
    assert err < (2e-3 if method == "jacobi" else 2e-4)
    if method == "fire":
        assert stats[-1].landed >= 1


@pytest.mark.parametrize("method, angles", [("jacobi", (20, 30)), ("jacobi", (30, 30))]
                         + [("fire", g) for g in GEOMETRIES],
                         ids=["jacobi-20-30", "jacobi-30-30"] + [f"fire-{i}" for i in IDS])
def test_without_landing_the_fall_misses_the_exact_support_forces(method, angles):
    """Shown, not wanted: the paper's Eq. 11 carries the disc beta B / kn, far deeper than
    it settles, and the contacts' normals turn under the deep overlap, so that the
    unloading does not give back the tangential force the loading built: Jacobi ends 0.6
    to 0.7% off the exact answer on the two supports it lands on at once, FIRE 5 to 55% off
    on all four (its fall accelerates, and it rolls on under its inertia). The landing
    passes both on the first two within 2e-4 (above)."""
    err, _ = support_error(angles, f'method = "{method}"\n')
    assert err > 2e-3


def test_dem_gets_the_exact_symmetric_support_forces():
    """The DEM sets the disc down through its damped dynamics, along the vertical of the
    symmetric support."""
    err, _ = support_error((30, 30), "", dem=True)
    assert err < 2e-3


# --------------------------------------------- a frictionless disc falling between two sides
D_SIDE = 1e-4  # the side contacts' overlap [cm] at the start


def wedge(gap, solver, weight=1.5e3):
    """A disc of radius R at the origin pressed between two fixed discs of radius RS on its
    left and right (normals horizontal, overlap D_SIDE each), a third fixed disc straight
    below at `gap`, kt = 0 at every contact: S is singular (case d), its 2x2 part of rank
    one, and the disc's move along the free vertical is a free flight like case b's."""
    d = R + RS - D_SIDE
    x = [[0.0, 0.0], [-d, 0.0], [0.0, -(R + RS + gap)], [d, 0.0], [3.0, 4.0], [-3.0, 4.0]]
    return make(strain_stage(), x, [R, RS, RS, RS, R, R], boundary=[0, 1, 1, 1, 1, 1],
                boundary_kind="discs", kn=KN, kt=0.0, phi=PHI, weight=weight,
                solver="accuracy = 1e-3\nmax_iter = 200000\n" + solver)


def exact_wedge(gap, weight=1.5e3):
    """The statics of the frictionless disc, exact in the geometry (not linearised): by
    symmetry it moves down only, to the uy where the three normal forces kn * overlap along
    the centre lines carry its weight; returns uy and the three p_n (left, below, right)."""
    from scipy.optimize import brentq
    w = weight * math.pi * R ** 2
    d = R + RS - D_SIDE
    centres = [np.array([-d, 0.0]), np.array([0.0, -(R + RS + gap)]), np.array([d, 0.0])]

    def pn(uy):
        c = np.array([0.0, uy])
        return [KN * max(R + RS - np.linalg.norm(c - s), 0.0) for s in centres]

    def fy(uy):
        c = np.array([0.0, uy])
        return -w + sum(p * (c - s)[1] / np.linalg.norm(c - s)
                        for p, s in zip(pn(uy), centres))

    uy = brentq(fy, -gap - 1e-2, 0.0, xtol=1e-16)
    return uy, pn(uy)


@pytest.mark.parametrize("gap", [1e-5, 1e-3])
@pytest.mark.parametrize("method", ["jacobi", "fire"])
def test_a_frictionless_disc_in_case_d_lands_on_its_support(method, gap):
    """Under the landing, a grain whose contacts all lack tangential stiffness (case d)
    lands as well: it stops where it first touches the support below, which then carries
    it. Exact: within 1e-5 of the statics' forces (1e-6 measured, in 12 to 39 iterations).
    Without it FIRE's velocity carries the disc into the support and out again in a cycle
    (max |F| = 1e6 dyn after 200,000 iterations), and the paper's release, falling
    beta B / kn an iteration, does not settle at gap 1e-3 (below)."""
    uy, exact = exact_wedge(gap)
    scene, st = wedge(gap, f'method = "{method}"\nlanding = true\n')
    stats = solve(scene, st)
    assert stats[-1].landed >= 1
    p = st.pairs
    a = p.active()
    a = a[p.i[a] == 0]
    a = a[np.argsort(p.j[a])]
    assert len(a) == 3
    assert np.max(np.abs(p.fn[a] - exact) / exact) < 1e-5
    assert abs(st.x[0, 1] - uy) < 1e-3 * abs(uy)


@pytest.mark.parametrize("method, gap", [("fire", 1e-5), ("fire", 1e-3), ("jacobi", 1e-3)])
def test_without_landing_the_frictionless_disc_does_not_settle(method, gap):
    """Shown, not wanted: the releases without the landing stop unconverged on the wedge
    (ConvergenceError at max_iter), where the statics has one answer."""
    from granular.errors import ConvergenceError
    scene, st = wedge(gap, f'method = "{method}"\n')
    with pytest.raises(ConvergenceError):
        solve(scene, st)
