"""The accelerated releases (solver.method = "twolevel", gem.twolevel; "fire", FIRE on the
paper's moves, with the landing and with the global corrections) against the paper's
Jacobi release: the same loading-step problem, the same stopping test, so the same
equilibrium where the path does not matter (an elastic increment) and the same response
up to the first collapse step where it does (undrained cyclic shear with sliding).

Tolerances were fixed before the first run: 1% of the increment on an elastic increment
(first asserted on grain positions; a grain on a soft mode, free along it to within
a / k_soft, sat 5% of the increment apart, so the check is on the contact forces, which
the equilibrium determines);
5% of the pore pressure (or of 5% of the mean stress, whichever is larger) on the cyclic
steps before the first collapse step, a step whose Jacobi iteration count is above ten
times the median of the steps before it.
"""
import numpy as np
import pytest

from comparisons.evaluate import evaluate
from granular.arrays import contacts_of, grains_of
from granular.errors import InputError
from granular.scene import parse_scene
from granular.contact.law import law_table

from conftest import UNDRAINED_BASE, continue_from, solve_all

P0 = 5e4


def _scene(stages="", method="jacobi", kw=None, phi=80.0):
    water = f"[pore_water]\nbulk_modulus = {float(kw)!r}\n" if kw else ""
    text = UNDRAINED_BASE.format(stages=stages, water=water, extra="")
    text = text.replace("friction_deg = 80.0", f"friction_deg = {phi}")
    base, *opts = method.split("+")
    more = "".join({"landing": "landing = true\n", "coarse": "coarse = true\n"}[o]
                   for o in opts)
    return parse_scene(text + f'method = "{base}"\ncoarse_every = 10\n' + more)


ACCELERATED = ["twolevel", "fire", "fire+landing", "fire+coarse"]


def _normal_forces(state):
    p = state.pairs
    a = p.active()
    return dict(zip((p.i[a] * (state.n + 4) + p.j[a]).tolist(), p.fn[a].tolist()))


def _steps(state, scene):
    """Every loading step after the first stage on a copy of `state`: (StepStats list,
    pore pressure after each step [dyn/cm^2])."""
    import copy

    from gem.solver import GEMSolver
    from granular.packing import Packing
    from granular.protocols import programme
    from granular.start import initial_state
    st = copy.deepcopy(state)
    pk = Packing(st.x, st.r, st.kinematic, tuple(st.wall_pos))
    st.water = initial_state(scene, pk).water
    solver = GEMSolver(scene)
    stats, u = [], []
    for step in programme(scene):
        if step.stage > 0:
            stats.append(solver.solve_step_inplace(st, step))
            u.append(float(st.water[3]))
    return stats, np.array(u)


@pytest.fixture(scope="module")
def consolidated():
    return solve_all(_scene())


@pytest.mark.parametrize("method", ACCELERATED)
def test_elastic_increment_reaches_the_jacobi_equilibrium(consolidated, method):
    stage = f'[[stages]]\nkind = "isotropic"\npressures = [{P0 * 1.1}]\n'
    ja, sj = continue_from(consolidated, _scene(stage, "jacobi"))
    tl, st = continue_from(consolidated, _scene(stage, method))
    if method in ("twolevel", "fire+coarse"):
        assert st[0].corrections >= 1      # the corrections did the work ...
    assert st[0].iterations < sj[0].iterations
    # contact forces, matched by pair: the determinate part of the equilibrium (a grain on a
    # soft mode, nearly free along it, may sit anywhere within a / k_soft there)
    f0, fj, ft = (_normal_forces(s) for s in (consolidated, ja, tl))
    keys = sorted(set(fj) | set(ft))
    dj = np.array([fj.get(k, 0.0) - f0.get(k, 0.0) for k in keys])
    diff = np.array([ft.get(k, 0.0) - fj.get(k, 0.0) for k in keys])
    assert np.abs(diff).max() <= 0.01 * np.abs(dj).max()
    assert tl.eps.sum() == pytest.approx(ja.eps.sum(), rel=0.01)
    # ... and the shared evaluator, which recomputes the forces, finds it in equilibrium
    ev = evaluate(tl, law_table(_scene(stage, method), "test"))
    assert ev["residual"] <= _scene().solver.accuracy * (1 + 1e-6)


@pytest.mark.parametrize("method", ACCELERATED)
def test_undrained_cyclic_response_matches_until_the_first_collapse(consolidated, method):
    stage = ('[[stages]]\nkind = "undrained_shear"\np = 5e4\n'
             'cyclic = { increment = 1e3, amplitude = 6e3, cycles = 1 }\n')
    sj, u_j = _steps(consolidated, _scene(stage, "jacobi", kw=1e10, phi=25.0))
    st, u_t = _steps(consolidated, _scene(stage, method, kw=1e10, phi=25.0))
    assert len(sj) == len(st) == 24
    it = np.array([s.iterations for s in sj])
    collapse = next((k for k in range(1, len(it)) if it[k] > 10 * np.median(it[:k])), len(it))
    assert collapse >= 4
    if method in ("twolevel", "fire+coarse"):
        assert sum(s.corrections for s in st[:collapse]) >= 1
    for k in range(collapse):
        assert st[k].residual <= 0.5 and st[k].stress_error <= 0.5
    u_j, u_t = u_j[:collapse], u_t[:collapse]
    assert np.all(np.abs(u_t - u_j) <= 0.05 * np.maximum(np.abs(u_j), 0.05 * P0))


def test_method_settings_are_checked():
    text = UNDRAINED_BASE.format(stages="", water="", extra="")
    with pytest.raises(InputError, match="solver.method: unknown method \"newton\".*twolevel"):
        parse_scene(text + 'method = "newton"\n')
    with pytest.raises(InputError, match="solver.coarse_every"):
        parse_scene(text + 'coarse_every = 0\n')
    with pytest.raises(InputError, match="solver.coarse_damping"):
        parse_scene(text + 'coarse_damping = -1.0\n')
    with pytest.raises(InputError, match="solver.coarse: applies to method \"fire\""):
        parse_scene(text + 'coarse = true\n')
    for bad, key in (("fire_dt_max = 2.5", "fire_dt_max"), ("fire_f_dec = 1.0", "fire_f_dec"),
                     ("fire_f_inc = 0.9", "fire_f_inc"), ("fire_a_start = 1.5", "fire_a_start"),
                     ("fire_dt_start = 0.1", "fire_dt_start"),
                     ("fire_n_delay = -1", "fire_n_delay"), ('predictor = "linear"', "predictor"),
                     ("landing = 1", "landing")):
        with pytest.raises(InputError, match=f"solver.{key}"):
            parse_scene(text + 'method = "fire"\n' + bad + "\n")


def test_sliding_tangent_is_the_derivative_of_the_contact_law(consolidated):
    """The model's tangent (contacts at the Coulomb cap slide: no kt, p_t following
    tan(phi) p_n) predicts the change of every grain's F under a small move that keeps
    each contact's status, to 1%: a first move sets the statuses, a move 1e-3 of it in the
    same direction is then compared with K dX."""
    import copy

    from gem import kernels as K
    from granular.contact.kernels import move_and_update
    from granular.stiffness import assemble, blocks

    st = copy.deepcopy(consolidated)
    scene = _scene(phi=25.0)
    law = law_table(scene, "preparation")
    p = st.pairs
    N = st.n
    F = np.zeros((N, 3))
    S, nc, last = np.zeros((N, 6)), np.zeros(N, np.int64), np.zeros(N, np.int64)
    wf, wk = np.zeros(4), np.zeros(4)

    work = K.Work(F, S, nc, last, wf, wk, np.zeros(4), np.zeros(2), np.zeros(2),
                  np.zeros((N, 3)), np.zeros(4, np.int64), np.zeros(4), np.ones(N))

    def forces():
        K.residuals(grains_of(st), contacts_of(p, law), work)
        return F.copy()

    def move(d):
        move_and_update(grains_of(st), contacts_of(p, law), d, np.zeros(4), st.wall_pos,
                        st.period)

    v = np.random.default_rng(3).normal(size=(N, 3)) * 1e-6
    move(v)
    F1 = forces()
    a, i, j, Bi, Bj, D, wall = blocks(st, law)
    cls = wall.astype(int)
    cap = p.fn[a] * law[cls, 2] + law[cls, 3]
    sliding = np.abs(p.ft[a]) >= cap * (1 - 1e-9)
    assert sliding.sum() >= 3             # the check sees sliding contacts
    Dm = np.zeros((len(a), 2, 2))
    Dm[:, 0, 0] = D[:, 0]
    Dm[:, 1, 1] = np.where(sliding, 0.0, D[:, 1])
    Dm[:, 1, 0] = np.where(sliding, np.sign(p.ft[a]) * law[cls, 2] * D[:, 0], 0.0)
    Kt = assemble(N, i, j, Bi, Bj, Dm)
    move(1e-3 * v)
    dF = forces() - F1
    pred = (Kt @ (1e-3 * v).ravel()).reshape(N, 3)
    assert np.linalg.norm(dF - pred) <= 0.01 * np.linalg.norm(dF)


def test_frictionless_rotations_leave_the_model_regular(consolidated):
    """kt = 0, no friction: no contact resists a grain's rotation, K has zero rows there
    (SuperLU: "exactly singular"), and the model's damping floor keeps it regular: the
    model is built and its move is finite, with no rotation asked for (no F_3)."""
    import copy

    from gem.solver import GEMSolver
    from gem.twolevel import CoarseModel, merit
    from granular.contact.kernels import reset_forces
    from granular.boundary import step_boundary
    from granular.protocols import programme

    stage = f'[[stages]]\nkind = "isotropic"\npressures = [{P0 * 1.1}]\n'
    text = UNDRAINED_BASE.format(stages=stage, water="", extra="")
    text = text.replace("kt = 7e7", "kt = 0.0").replace("friction_deg = 80.0",
                                                         "friction_deg = 0.0")
    text += 'method = "twolevel"\n'
    scene = parse_scene(text)
    solver = GEMSolver(scene)
    solver._buffers(consolidated.n)
    step = [s for s in programme(scene) if s.stage == 1][0]
    law = law_table(scene, "test")
    Minv = np.linalg.inv(step.M)
    st = copy.deepcopy(consolidated)
    p = st.pairs
    reset_forces(p.delta, p.j, p.n, st.n, law, p.fn, p.ft)  # the new law: p_t = 0
    assert not p.ft[:p.n].any()
    boundary, water = step_boundary(st, step)
    merit(solver, st, step, law, Minv, boundary, water)
    model = CoarseModel(solver, st, step, law, Minv, scene.solver.coarse_damping)
    dX, dz = model.solve(solver, st, Minv, boundary)
    assert np.isfinite(dX).all() and np.isfinite(dz).all()
    assert np.abs(dX[:, 2]).max() <= 1e-12 * np.abs(dX[:, :2]).max()
    assert np.abs(dz).max() > 0.0


def test_twolevel_runs_are_reproducible(consolidated):
    """Every decision of the accelerated release (keep, take back, wait) is made on counts
    and residuals, never on wall time: the same step twice gives bit-identical states."""
    stage = ('[[stages]]\nkind = "undrained_shear"\np = 5e4\n'
             'cyclic = { increment = 1e3, amplitude = 3e3, cycles = 1 }\n')
    scene = _scene(stage, "twolevel", kw=1e10, phi=25.0)
    a, sa = continue_from(consolidated, scene)
    b, sb = continue_from(consolidated, scene)
    assert [s.iterations for s in sa] == [s.iterations for s in sb]
    assert np.array_equal(a.x, b.x) and np.array_equal(a.w, b.w)
    assert np.array_equal(a.pairs.ft[:a.pairs.n], b.pairs.ft[:b.pairs.n])
