"""The deformable periodic cell (issue 21, part 1) against exact answers: the elastic
response of hexagonal and square lattices of equal discs to small strain increments, with
no boundary layer, for GEM and the DEM; the cell's geometry (nearest images under a tilt,
the pair list against brute force, the tilt's remap); and what a cell scene refuses.

The exact answer of a lattice of equal discs (radius r, spacing d = 2 r - delta_0, every
contact p_n0 = kn delta_0, p_t0 = 0) under a deformation gradient F = I + G: by symmetry
every disc moves with the affine map and all discs rotate by the same dw, so each contact
family k (branch l_k = d n_k from a disc to its neighbour) becomes l_k' = F l_k, with
  p_n' = kn (2 r - |l_k'|),
  p_t' = kt du_t,  du_t = -(G l_k) . t_k + 2 r dw  (Eq. 21, t_k = (-n_y, n_x) before),
and the moment balance of a disc (sum over its contacts of p_t = 0) gives
2 r dw = mean_k (G l_k) . t_k. The stress is the contact stress of the deformed lattice,
sigma = (1 / A') sum_c g_c (x) l_c' (g = p_n n' + p_t t', compression positive), summed
here per family: (N / A') sum_k g_k (x) l_k'. To first order, without prestress, this is
(compression positive, gamma the engineering shear, sigma_xy's sign that of the code):
- hexagonal: lambda = sqrt(3) (kn - kt) / 4, mu = sqrt(3) (kn + kt) / 4;
  d sigma_xx = (lambda + 2 mu) de_x, d sigma_yy = lambda de_x, |d sigma_xy| = mu d gamma;
- square (contacts along x and y): d sigma_xx = kn de_x, d sigma_yy = 0,
  |d sigma_xy| = kt d gamma / 2.
"""
import math

import numpy as np
import pytest

from conftest import make

KN, KT = 1e8, 7e7
R = 0.5
DELTA0 = 2e-3  # the lattice's prestress: p_n0 = kn delta_0 = 2e5 dyn


def lattice(kind, nx, ny, delta0=DELTA0):
    """(x, box, branches) of a hexagonal or square lattice of equal discs in a cell:
    branches (families, 2) the contact branches l_k from a disc to a neighbour."""
    d = 2 * R - delta0
    if kind == "hex":
        x = [((i + 0.5 * (j % 2)) * d, j * d * math.sqrt(3) / 2) for j in range(ny)
             for i in range(nx)]
        box = (-0.25 * d, (nx - 0.25) * d, -0.5 * d, -0.5 * d + ny * d * math.sqrt(3) / 2)
        ang = np.radians([0.0, 60.0, 120.0])
    else:
        x = [(i * d, j * d) for j in range(ny) for i in range(nx)]
        box = (-0.5 * d, (nx - 0.5) * d, -0.5 * d, (ny - 0.5) * d)
        ang = np.radians([0.0, 90.0])
    return np.array(x), box, d * np.column_stack([np.cos(ang), np.sin(ang)])


def exact_stress(branches, n_discs, area, F):
    """The exact contact stress (sxx, syy, sxy) [dyn/cm] of the lattice deformed by F (the
    module docstring), symmetrised as the record is."""
    G = F - np.eye(2)
    n0 = branches / np.linalg.norm(branches, axis=1)[:, None]
    t = np.column_stack([-n0[:, 1], n0[:, 0]])
    Gl = branches @ G.T
    spin = np.mean(np.sum(Gl * t, axis=1))            # 2 r dw
    lp = branches @ F.T
    dist = np.linalg.norm(lp, axis=1)
    n1 = lp / dist[:, None]
    t1 = np.column_stack([-n1[:, 1], n1[:, 0]])
    pn = KN * (2 * R - dist)
    pt = KT * (-np.sum(Gl * t, axis=1) + spin)
    g = pn[:, None] * n1 + pt[:, None] * t1
    s = n_discs * np.einsum("ka,kb->ab", g, lp) / (area * np.linalg.det(F))
    return np.array([s[0, 0], s[1, 1], 0.5 * (s[0, 1] + s[1, 0])])


def cell_scene(kind, nx, ny, stage, solver="jacobi", extra=""):
    x, box, branches = lattice(kind, nx, ny)
    dem = "density = 2.53\n[dem]\nunbalanced_tol = 1e-9\nkinetic_tol = 1e-16\n" \
        "ramp_steps = 50\n" if solver == "dem" else ""
    s, st = make(stage, x, np.full(len(x), R), box=box, boundary_kind="periodic_cell",
                 kn=KN, kt=KT, phi=45.0, solver="accuracy = 0.01\nmethod = \"jacobi\"",
                 extra=dem + extra)
    return s, st, branches


def solve(s, st, solver):
    from granular.protocols import programme
    step = next(iter(programme(s)))
    if solver == "dem":
        from dem_reference.solver import DEMSolver
        return DEMSolver(s, st).solve_step_inplace(st, step), step
    from gem.solver import GEMSolver
    return GEMSolver(s).solve_step_inplace(st, step), step


def strain_stage(de_x=0.0, de_y=0.0, dg=0.0):
    return (f"[[stages]]\nkind = \"strain\"\nd_eps_x = {de_x}\nd_eps_y = {de_y}\n"
            f"d_gamma_xy = {dg}\nsteps = 1\n")


CASES = [("hex", 1e-5, 0.0, 0.0), ("hex", 0.0, 0.0, 2e-5), ("hex", 4e-6, -3e-6, 1e-5),
         ("square", 1e-5, 0.0, 0.0), ("square", 0.0, 0.0, 2e-5)]


@pytest.mark.parametrize("solver", ["jacobi", "dem"])
@pytest.mark.parametrize("kind,de_x,de_y,dg", CASES)
def test_lattice_stress_increment_is_exact_in_the_cell(kind, de_x, de_y, dg, solver):
    """Every contact family's forces and the stress increment of a lattice in the cell
    equal the exact lattice answer: no boundary layer, no slip."""
    from granular import analysis
    from granular.state import cell_gradient
    nx, ny = (8, 8) if kind == "hex" else (7, 7)
    s, st, branches = cell_scene(kind, nx, ny, strain_stage(de_x, de_y, dg), solver)
    area0 = st.area()
    n_discs = st.n
    s0 = analysis.contact_stress(st)
    np.testing.assert_allclose(s0, exact_stress(branches, n_discs, area0, np.eye(2)),
                               rtol=1e-12, atol=1e-6)
    stats, step = solve(s, st, solver)
    F = cell_gradient([de_x, de_y], dg)
    exact = exact_stress(branches, n_discs, area0, F)
    got = analysis.contact_stress(st)
    scale = np.max(np.abs(exact - s0))
    # increments exact to 1e-3 of their size (the stopping tests; second order ~ 1e-5)
    np.testing.assert_allclose(got - s0, exact - s0, atol=1e-3 * scale)
    # the cell itself: h = F h0, area det F A0, strains as applied
    assert st.area() == pytest.approx(area0 * np.linalg.det(F), rel=1e-12)
    assert st.gamma_xy == pytest.approx(dg, rel=1e-9, abs=1e-15)
    np.testing.assert_allclose(st.eps, [de_x, de_y], rtol=1e-12, atol=1e-18)
    p = st.pairs
    act = p.delta[:p.n] > 0
    assert act.sum() == len(branches) * n_discs          # no contact lost or gained
    cap = p.fn[:p.n][act] * 1.0                          # tan 45 deg
    assert np.all(np.abs(p.ft[:p.n][act]) < 0.1 * cap)   # far from slip


@pytest.mark.parametrize("kind", ["hex", "square"])
def test_exact_lattice_answer_has_the_closed_form_moduli(kind):
    """The lattice sums of the exact answer reduce to the moduli of the module docstring
    without prestress (delta_0 = 1e-9 cm: geometric terms p_0 / kn ~ 1e-9) to first order
    in the strain (e = 1e-7)."""
    x, box, branches = lattice(kind, 8, 8, delta0=1e-9)
    area = (box[1] - box[0]) * (box[3] - box[2])
    n = len(x)
    e = 1e-7
    s0 = exact_stress(branches, n, area, np.eye(2))
    ax = exact_stress(branches, n, area, np.diag([math.exp(-e), 1.0])) - s0
    sh = exact_stress(branches, n, area, np.array([[1.0, e], [0.0, 1.0]])) - s0
    tol = 1e-5 * KN
    if kind == "hex":
        lam, mu = math.sqrt(3) * (KN - KT) / 4, math.sqrt(3) * (KN + KT) / 4
        assert ax[0] / e == pytest.approx(lam + 2 * mu, abs=tol)
        assert ax[1] / e == pytest.approx(lam, abs=tol)
        assert abs(sh[2]) / e == pytest.approx(mu, abs=tol)
    else:
        assert ax[0] / e == pytest.approx(KN, abs=tol)
        assert ax[1] / e == pytest.approx(0.0, abs=tol)
        assert abs(sh[2]) / e == pytest.approx(KT / 2, abs=tol)


RANDOM_CELL = """
[scene]
name = "random_cell"
[specimen]
generator = "polydisperse"
n_discs = {n}
diameters = [0.6, 0.9, 1.2]
solid_fraction = 0.6
seed = 1
[materials]
disc_disc = {{ kn = 1e8, kt = 7e7, friction_deg = {phi} }}
disc_wall = {{ kn = 1e8, kt = 7e7, friction_deg = 0.0 }}
density = 2.53
[dem]
unbalanced_tol = 1e-8
kinetic_tol = {kinetic}
[boundary]
kind = "periodic_cell"
[[stages]]
kind = "strain"
d_eps_x = 0.004
d_eps_y = 0.004
steps = 40
[[stages]]
kind = "strain"
d_gamma_xy = 1e-4
steps = 1
[solver]
method = "fire"
accuracy = 0.001
stress_tol = 0.1
"""


CONSOLIDATE = """[[stages]]
kind = "isotropic"
pressures = [3.75e4, 1.5e5]
"""
FIRE = """[solver]
method = "fire"
landing = true
accuracy = 10.0
stress_tol = 25.0
"""


def consolidated_cell(then: str, n: int = 60, water: bool = True) -> str:
    """A generated n-disc cell consolidated to 1.5e5 dyn/cm, then the stages `then`, by
    FIRE with the landing (a = 10 dyn, stress_tol 25 dyn/cm)."""
    text = RANDOM_CELL.format(n=n, phi=25.0, kinetic=1e-10)
    water_part = "[pore_water]\nbulk_modulus = 2e7\n" if water else ""
    return text[:text.index("[[stages]]")] + water_part + CONSOLIDATE + then + FIRE


def gem_and_dem_shear_the_same_cell(n, phi=80.0, kinetic=1e-10):
    """A random packing squeezed in the cell by GEM (40 strain steps from solid fraction
    0.6 to about 0.83), then one shear increment d gamma_xy = 1e-4 by GEM and by the DEM
    from copies of that state: (stress before, GEM's increment, the DEM's increment)."""
    import copy
    from dem_reference.solver import DEMSolver
    from gem.solver import GEMSolver
    from granular import analysis
    from granular.protocols import programme
    from granular.scene import parse_scene
    from granular.start import initial_state
    s = parse_scene(RANDOM_CELL.format(n=n, phi=phi, kinetic=kinetic))
    st = initial_state(s)
    steps = list(programme(s))
    gem = GEMSolver(s)
    for step in steps[:-1]:
        gem.solve_step_inplace(st, step)
    s0 = analysis.contact_stress(st)
    a, b = copy.deepcopy(st), copy.deepcopy(st)
    gem.solve_step_inplace(a, steps[-1])
    DEMSolver(s, b).solve_step_inplace(b, steps[-1])
    return s0, analysis.contact_stress(a) - s0, analysis.contact_stress(b) - s0


def test_gem_and_the_dem_give_the_same_shear_increment_of_a_random_cell():
    """No exact answer, two independent solvers: with friction 80 deg no contact slips, the
    increment is elastic, and the quasi-static GEM and the damped DEM must agree on it to
    their stopping tolerances (measured 2e-5 of the increment at 200 discs)."""
    s0, dg, dd = gem_and_dem_shear_the_same_cell(200)
    assert s0[0] > 1e5                       # jammed: p about 2e6 dyn/cm
    scale = np.abs(dg).max()
    assert scale > 5e-4 * s0[0]              # the shear moves the stress
    np.testing.assert_allclose(dd, dg, atol=1e-4 * scale)


def test_a_cell_run_records_its_cell_and_goes_on_from_it_exactly(tmp_path):
    """gemlab's run restores every step from its record (as --resume does): a cell run by
    the API ends bit for bit where the same steps in memory end; the record holds h and
    gamma_xy, the energy balance closes, and the export writes the cell's outline."""
    from gem.solver import GEMSolver
    from gemlab import api
    from gemlab.export import export_vtk
    from granular.protocols import programme
    from granular.runfile import open_run
    from granular.scene import parse_scene
    from granular.start import initial_state
    text = RANDOM_CELL.format(n=80, phi=25.0, kinetic=1e-10).replace(
        "d_gamma_xy = 1e-4\nsteps = 1", "d_gamma_xy = 1e-3\nsteps = 3")
    path = tmp_path / "cell.toml"
    path.write_text(text)
    out = api.run(path, tmp_path / "cell.h5", progress=False)
    s = parse_scene(text)
    st = initial_state(s)
    gem = GEMSolver(s)
    for step in programme(s):
        gem.solve_step_inplace(st, step)
    with open_run(out) as rf:
        last = rf.step(rf.n_steps - 1)
        sc = rf.steps
        assert np.array_equal(last["grains"]["x"], st.x)
        assert float(last["scalars"]["h_xy"]) == st.period[2]
        assert float(last["scalars"]["h_yx"]) == 0.0
        assert float(last["scalars"]["gamma_xy"]) == pytest.approx(3e-3, rel=1e-12)
        # the cell's work closes the energy balance of the shear steps (dD from Eq. 24,
        # dD_balance from work minus stored energy; within the stopping test's share)
        shear = sc.iloc[-3:]
        assert np.all(shear["dW"] > 0)
        np.testing.assert_allclose(shear["dD_balance"], shear["dD"],
                                   atol=0.01 * float(shear["dW"].abs().max()))
    pvd, n = export_vtk(out, tmp_path / "vtk")
    assert (tmp_path / "vtk" / "cell_00000.vtp").exists() and n == 43


def test_nearest_image_under_a_tilt_is_the_nearest():
    """Lees-Edwards images: for random separations and tilts within half the width, the
    image the kernel picks is the nearest of all images (brute force over 5 x 5)."""
    from granular.contact.kernels import nearest_image
    rng = np.random.default_rng(3)
    for _ in range(2000):
        Lx, Ly = rng.uniform(5, 10, 2)
        T = rng.uniform(-0.5, 0.5) * Lx
        d = rng.uniform(-1.5, 1.5, 2) * (Lx, Ly)
        ix, iy = nearest_image(d[0], d[1], Lx, Ly, T)
        best = min(((d[0] + a * Lx + b * T) ** 2 + (d[1] + b * Ly) ** 2)
                   for a in range(-3, 4) for b in range(-3, 4))
        got = ix * ix + iy * iy
        if got > best * (1 + 1e-12):
            # only separations beyond a quarter of the smallest width may differ; pairs in
            # a list are closer than a third of it (the scene's check)
            assert best > (0.25 * min(Ly, Lx * Ly / math.hypot(Ly, T))) ** 2


def test_pair_list_in_a_tilted_cell_is_the_brute_force_one():
    from granular.contact.kernels import find_pairs, nearest_image
    rng = np.random.default_rng(11)
    for T in (0.0, 3.1, -4.9, 5.0):
        N = 300
        Lx, Ly = 10.0, 12.0
        x = rng.uniform(0, 1, (N, 2)) * (Lx, Ly)
        x[:, 0] += T * x[:, 1] / Ly
        r = rng.uniform(0.2, 0.4, N)
        bi = np.empty(20 * N, np.int64)
        bj = np.empty(20 * N, np.int64)
        n = find_pairs(x, r, 0.05, np.array([0.0, Lx, 0.0, Ly]), 0, bi, bj,
                       np.array([Lx, Ly, T]))
        got = set(zip(bi[:n].tolist(), bj[:n].tolist()))
        want = set()
        for a in range(N):
            for b in range(a + 1, N):
                dx, dy = nearest_image(x[b, 0] - x[a, 0], x[b, 1] - x[a, 1], Lx, Ly, T)
                if math.hypot(dx, dy) < r[a] + r[b] + 0.05:
                    want.add((a, b))
        assert got == want and len(got) > 100


def test_the_tilt_is_remapped_to_the_same_lattice_of_images():
    """Simple shear of the square lattice's cell in moves of a sixth of its width, twelve
    times: the tilt stays within [-Lx/2, Lx/2], gamma_xy counts the whole shear, and every
    separation's nearest image is the one under the unremapped tilt (brute force)."""
    from granular.contact.law import law_table
    from granular.contact.kernels import nearest_image
    from granular.state import apply_cell_gradient_inplace, cell_gradient
    s, st, _ = cell_scene("square", 6, 6, strain_stage(dg=1e-3))
    law = law_table(s, "test")
    Lx, Ly = st.period[0], st.period[1]
    F = cell_gradient([0.0, 0.0], Lx / (6 * Ly))
    for _ in range(12):
        apply_cell_gradient_inplace(st, F, law, False)
        assert abs(st.period[2]) <= 0.5 * st.period[0] + 1e-12
    assert st.gamma_xy == pytest.approx(2.0 * Lx / Ly, rel=1e-12)
    T_true = st.gamma_xy * Ly
    rng = np.random.default_rng(2)
    for _ in range(200):
        a, b = rng.integers(0, st.n, 2)
        d = st.x[b] - st.x[a]
        ix, iy = nearest_image(d[0], d[1], Lx, Ly, st.period[2])
        best = min(math.hypot(d[0] + m * Lx + k * T_true, d[1] + k * Ly)
                   for m in range(-30, 31) for k in range(-3, 4))
        assert math.hypot(ix, iy) == pytest.approx(best, rel=1e-9, abs=1e-12)


def hex_pressure(dist):
    """The exact mean stress [dyn/cm] of the hexagonal lattice at spacing `dist`: three
    contact families of p_n = kn (2 r - dist), sum n (x) n = 3/2 I, a disc's area
    sqrt(3)/2 dist^2: p = sqrt(3) kn (2 r - dist) / dist."""
    return math.sqrt(3) * KN * (2 * R - dist) / dist


@pytest.mark.parametrize("solver", ["jacobi", "dem"])
@pytest.mark.parametrize("undrained", [False, True])
def test_a_stress_controlled_cell_meets_the_exact_lattice_strain(solver, undrained):
    """The cell's stress control (granular.boundary.cell): a hexagonal lattice taken from
    p_0 = sqrt(3) kn delta_0 / d to p_1 = 1.3 p_0 by an isotropic step, drained, or
    undrained where the target is the total stress p + u with u = Kw ln(V_ref / V): the
    spacing that meets it is the root of hex_pressure(d1) (+ u(d1)) = p_1, and the cell's
    strain ln(d0 / d1) on both axes, exact to the stress tolerance over the stiffness."""
    from scipy.optimize import brentq
    d0 = 2 * R - DELTA0
    p0 = hex_pressure(d0)
    p1 = 1.3 * p0
    kw = 5e7
    water = f"[pore_water]\nbulk_modulus = {kw}\n" if undrained else ""
    kind = "undrained_shear\np = {p1}\nq = [0.0]" if undrained else "isotropic\npressures = [{p1}]"
    stage = "[[stages]]\nkind = " + ('"' + kind.split("\n")[0] + '"\n' + "\n".join(
        kind.split("\n")[1:])).format(p1=p1) + "\n"
    s, st, _ = cell_scene("hex", 8, 8, stage, solver, extra=water)
    A0 = st.area()
    solid = math.pi * R * R * st.n
    stats, _ = solve(s, st, solver)

    def total(dist):
        p = hex_pressure(dist)
        if undrained:  # V_ref: the void area where the undrained step starts
            A = A0 * (dist / d0) ** 2
            p += kw * math.log((A0 - solid) / (A - solid))
        return p - p1
    d1 = brentq(total, 0.995 * d0, d0)
    e_exact = math.log(d0 / d1)
    stiff = abs((total(d1 * (1 + 1e-6)) - total(d1)) / 1e-6)   # dp / d ln(dist)
    tol = s.solver.stress_tol
    np.testing.assert_allclose(st.eps, [e_exact, e_exact], atol=2 * tol / stiff)
    assert stats.stress_error <= tol
    assert 2 * tol / stiff < 0.01 * e_exact      # the check tells the strain apart


@pytest.mark.parametrize("extra,what", [
    ("[body_force]\nweight_per_area = 1.5e3\n", "body_force"),
])
def test_what_a_cell_scene_refuses(extra, what):
    from granular.errors import InputError
    from granular.scene import parse_scene
    from conftest import scene_text
    stage = "[[stages]]\nkind = \"isotropic\"\npressures = [1e4]\n"
    with pytest.raises(InputError, match=what):
        parse_scene(scene_text(stage, boundary_kind="periodic_cell", extra=extra))


def test_a_cell_shear_in_a_scene_with_walls_is_refused():
    from granular.errors import InputError
    from granular.scene import parse_scene
    from conftest import scene_text
    stage = "[[stages]]\nkind = \"strain\"\nd_gamma_xy = 1e-4\nsteps = 1\n"
    with pytest.raises(InputError, match="d_gamma_xy.*periodic_cell"):
        parse_scene(scene_text(stage))


def test_an_undrained_cell_consolidates_shears_and_is_reported(tmp_path):
    """End to end in a cell: a generated packing consolidated by stress control to
    sigma_0, then undrained shear at constant total p: every step within stress_tol of its
    targets (total stress p + u), and gemlab report draws it (force networks through the
    cell's edges)."""
    from gemlab import api
    from gemlab.report import cyclic_report
    from granular.runfile import open_run
    text = consolidated_cell("""[[stages]]
kind = "undrained_shear"
p = 1.5e5
q = [5e3, 1e4]
""")
    path = tmp_path / "cell.toml"
    path.write_text(text)
    out = api.run(path, tmp_path / "cell.h5", progress=False)
    with open_run(out) as rf:
        sc = rf.steps
    np.testing.assert_allclose(sc["p"].iloc[:2], [3.75e4, 1.5e5], atol=25.0)
    np.testing.assert_allclose(sc["p_total"].iloc[2:], 1.5e5, atol=25.0)
    np.testing.assert_allclose(sc["q"].iloc[2:], [5e3, 1e4], atol=25.0)
    assert np.all(sc["u"].iloc[2:] > 0)                   # shear makes pore pressure
    assert np.all(sc["stress_error"] <= 25.0)
    cyclic_report(out, tmp_path / "report")
    assert (tmp_path / "report" / "fig5_fig8_force_networks.png").stat().st_size > 10_000


@pytest.mark.parametrize("solver", ["jacobi", "dem"])
def test_a_stress_controlled_simple_shear_meets_the_exact_lattice_shear(solver):
    """simple_shear at constant volume with a shear stress target tau_1 = -sigma_xy on the
    hexagonal lattice: the cell's shear gamma_xy is the root of the exact lattice stress
    (exact_stress under F = [[1, gamma], [0, 1]]) at tau_1, within the stress tolerance
    over the shear modulus; the normal strains stay zero."""
    from scipy.optimize import brentq
    x, box, branches = lattice("hex", 8, 8)
    area = (box[1] - box[0]) * (box[3] - box[2])
    mu = math.sqrt(3) * (KN + KT) / 4
    tau1 = mu * 2e-4
    stage = f"[[stages]]\nkind = \"simple_shear\"\ntau = [{tau1}]\n"
    s, st, _ = cell_scene("hex", 8, 8, stage, solver)

    def tau(g):
        return -exact_stress(branches, len(x), area, np.array([[1.0, g], [0.0, 1.0]]))[2] - tau1
    g1 = brentq(tau, 0.0, 1e-3)
    stats, _ = solve(s, st, solver)
    tol = s.solver.stress_tol
    assert st.gamma_xy == pytest.approx(g1, abs=2 * tol / mu)
    assert 2 * tol / mu < 0.01 * g1
    np.testing.assert_allclose(st.eps, 0.0, atol=1e-15)
    assert stats.stress_error <= tol


def test_simple_shear_outside_a_cell_and_an_undrained_one_without_water_are_refused():
    from granular.errors import InputError
    from granular.scene import parse_scene
    from conftest import scene_text
    stage = "[[stages]]\nkind = \"simple_shear\"\ntau = [1e3]\n"
    with pytest.raises(InputError, match="needs boundary.kind = \"periodic_cell\""):
        parse_scene(scene_text(stage))
    stage = ("[[stages]]\nkind = \"simple_shear\"\nnormal = \"undrained\"\nsigma_n = 1e5\n"
             "tau = [1e3]\n")
    with pytest.raises(InputError, match="pore_water"):
        parse_scene(scene_text(stage, boundary_kind="periodic_cell"))


def test_the_dem_shears_a_cell_that_gem_consolidated(tmp_path):
    """specimen.from_run in a cell: GEM consolidates a generated packing in the cell (the
    DEM cannot: a grain flying free of contacts is not damped), the DEM goes on from that
    run's last state, cell and tilt included, and meets undrained simple shear targets."""
    from gemlab import api
    from granular.runfile import open_run
    from granular.scene import parse_scene
    from granular.start import initial_state
    base = RANDOM_CELL.format(n=60, phi=25.0, kinetic=1e-10)
    head = base[:base.index("[[stages]]")]
    iso = tmp_path / "iso.toml"
    iso.write_text(consolidated_cell("", water=False))
    first = api.run(iso, tmp_path / "iso.h5", progress=False)
    spec = head[head.index("[specimen]"):head.index("[materials]")]
    shear = head.replace(spec, f"[specimen]\nfrom_run = \"{first}\"\n").replace(
        "[dem]", "[pore_water]\nbulk_modulus = 2e7\n[dem]") + """[[stages]]
kind = "simple_shear"
normal = "undrained"
sigma_n = 1.5e5
tau = [4e3, 8e3]
""" + FIRE
    sc = parse_scene(shear)
    st = initial_state(sc)
    with open_run(first) as rf:
        last = rf.steps.iloc[-1]
    assert st.period[2] == last["h_xy"] and st.period[0] == last["h_xx"]
    path = tmp_path / "shear.toml"
    path.write_text(shear)
    out = api.run(path, tmp_path / "shear.h5", progress=False, solver="dem")
    with open_run(out) as rf:
        d = rf.steps
    np.testing.assert_allclose(-d["sigma_xy"], [4e3, 8e3], atol=25.0)
    np.testing.assert_allclose(d["sigma_yy"] + d["u"], 1.5e5, atol=25.0)
    assert np.all(d["stress_error"] <= 25.0)
    # the report counts gamma_xy from the consolidated cell the run started from
    from gemlab.report import cyclic_table
    with open_run(out) as rf:
        c = cyclic_table(rf)
    np.testing.assert_allclose(c["gamma_c"], d["gamma_xy"] - last["gamma_xy"], rtol=0,
                               atol=1e-15)


def test_the_dem_refuses_to_consolidate_a_loose_cell_in_one_line(tmp_path):
    """The shipped cyclic simple shear scene from its generated (loose) packing by the DEM:
    refused before any file is written, saying what to do instead."""
    from conftest import gemlab
    from pathlib import Path
    scene = Path(__file__).resolve().parents[2] / "scenes" / "cyclic_simple_shear.toml"
    r = gemlab("run", scene, "--solver", "dem", "--out", tmp_path / "r.h5")
    assert r.returncode == 2 and "consolidate it with GEM" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "r.h5").exists()


def test_an_undrained_cyclic_simple_shear_ends_at_its_until(tmp_path):
    """until = { ru = ... } ends a simple shear stage after the first recorded step with
    u / sigma_n at or above it, as for undrained_shear; on a constant-volume one it is
    refused."""
    from gemlab import api
    from granular.errors import InputError
    from granular.runfile import open_run
    from granular.scene import parse_scene
    text = consolidated_cell("""[[stages]]
kind = "simple_shear"
normal = "undrained"
sigma_n = 1.5e5
cyclic = { increment = 1e4, amplitude = 4e4, cycles = 10 }
until = { ru = 0.05 }
""")
    path = tmp_path / "cell.toml"
    path.write_text(text)
    out = api.run(path, tmp_path / "cell.h5", progress=False)
    with open_run(out) as rf:
        d = rf.steps[rf.steps["stage"] == 1]
    ru = d["u"].to_numpy() / 1.5e5
    assert ru[-1] >= 0.05 and np.all(ru[:-1] < 0.05) and len(d) < 160
    with pytest.raises(InputError, match="undrained stage"):
        parse_scene(text.replace('normal = "undrained"\nsigma_n = 1.5e5\n', ""))


@pytest.mark.parametrize("solver", ["jacobi", "dem"])
def test_a_biaxial_step_in_the_cell_meets_the_exact_lattice_response(solver):
    """biaxial in the cell on the hexagonal lattice: y compressed by 2e-4 with sigma_x held
    at the lattice's p_0: the lateral strain is the root of the exact lattice stress
    sigma_xx(F = diag(exp(-e_x), exp(-e_y))) = p_0, and sigma_yy that lattice's, within the
    stress tolerance."""
    from scipy.optimize import brentq
    from granular import analysis
    x, box, branches = lattice("hex", 8, 8)
    area = (box[1] - box[0]) * (box[3] - box[2])
    p0 = hex_pressure(2 * R - DELTA0)
    ey = 2e-4
    stage = (f"[[stages]]\nkind = \"biaxial\"\nsigma_3 = {p0}\nd_eps = {ey}\n"
             f"eps_end = {ey}\n")
    s, st, _ = cell_scene("hex", 8, 8, stage, solver)

    def sxx(ex):
        return exact_stress(branches, len(x), area, np.diag([math.exp(-ex), math.exp(-ey)]))
    ex = brentq(lambda e: sxx(e)[0] - p0, -ey, ey)
    stats, _ = solve(s, st, solver)
    tol = s.solver.stress_tol
    lam2mu = math.sqrt(3) * (3 * KN + KT) / 4
    assert st.eps[1] == pytest.approx(ey, rel=1e-12)
    assert st.eps[0] == pytest.approx(ex, abs=2 * tol / lam2mu)
    assert 2 * tol / lam2mu < 0.05 * abs(ex)          # the check tells the strain apart
    sig = analysis.contact_stress(st)
    assert sig[0] == pytest.approx(p0, abs=tol)
    assert sig[1] == pytest.approx(sxx(ex)[1], abs=3 * tol)


@pytest.mark.parametrize("solver", ["jacobi", "dem"])
def test_a_cell_that_cannot_meet_its_target_says_so_with_its_error(solver, monkeypatch):
    """A step that runs out of corrections while the cell is still off its stress target
    ends in a ConvergenceError naming the cell's stress error, never a quiet step (the
    lattice's relaxations take no iteration, so only the corrections' cap can end it)."""
    from granular.boundary import cell
    from granular.errors import ConvergenceError
    p0 = hex_pressure(2 * R - DELTA0)
    stage = f"[[stages]]\nkind = \"isotropic\"\npressures = [{3 * p0}]\n"
    s, st, _ = cell_scene("hex", 8, 8, stage, solver)
    monkeypatch.setattr(cell, "MAX_CORRECTIONS", 0)
    with pytest.raises(ConvergenceError, match=r"(stress error|missed its stress target by) "
                                               r"[1-9]"):
        solve(s, st, solver)
