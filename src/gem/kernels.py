"""GEM kernels: fixing forces, contact stiffness matrices, the release, boundary control.

Numba on flat float64 arrays, writing into preallocated outputs. Notation follows the paper
(Kishino, shared/paper): the DOF increment of a grain is dX = (dx, dy, r dw) [cm]; the fixing
force F = sum_c T_c^t P_c - B (Eq. 5) [dyn]; the contact stiffness matrix
S = sum_c T_c^t S_c T_c (Eq. 7) [dyn/cm], stored as its six upper entries
(S11, S12, S13, S22, S23, S33).

Boundary control (the mode update of the walls, drained or undrained) and the contact
update after a move are shared with the DEM reference: `granular.boundary.kernels` and
`granular.contact.kernels`.
"""
from collections import namedtuple

import numpy as np
from numba import njit

from granular.contact.law import KN, KT
from granular.boundary.kernels import (HOLD, WALLS, WALLS_UNDRAINED, WALL_STEP_MAX,  # noqa: F401
                                      boundary_update)
from granular.contact.kernels import (DISSIP, contact_class, list_outdated, move_and_update,
                                      nearest_image)

#: slots of the iteration's `info`: iterations done, max F^t F over the free grains
#: [dyn^2], the worst grain, the stress error [dyn/cm]
ITERATIONS, FMAX, WORST, SERR = range(4)

CONVERGED = 0
NEEDS_REBUILD = 1
BLOCK_DONE = 2
NOT_FINITE = 3
CYCLE = 4

CYCLE_RATIO = 0.1    # |dX_k + dX_k-1| / |dX_k| (sum over supported grains) below this ...
CYCLE_RUN = 64       # ... in this many successive iterations is a two-cycle
PERIOD_MAX = 16      # exact limit cycles of period 2..PERIOD_MAX are detected too ...
PERIOD_TOL = 1e-9    # ... when the moves and the residual repeat to this relative tolerance

CASE_A, CASE_B, CASE_C, CASE_D = 0, 1, 2, 3


@njit(cache=True, error_model="numpy")
def assemble(g, c, wk):
    """Fixing-force vectors F (Eq. 5) and contact stiffness matrices S (Eq. 7) of all
    grains `g` from contacts `c` (granular.arrays), into the work arrays `wk` (`Work`).

    Also counts each grain's contacts `nc`, the last contact index seen `last_c` (the
    single contact of case c), and per wall the normal force [dyn] the grains push it with
    and the sum of kn of its contacts [dyn/cm] (the boundary's own contact stiffness).
    All grains at once from the same state: the Jacobi reading of the paper.
    NOTE: kt enters S for every touching contact, sliding ones and frictionless walls
    included, as S = sum T^t S_c T has no exception in the paper.
    """
    body = g.body
    pi, pj, n_pairs, nx, ny, delta, fn, ft, law = c.i, c.j, c.n, c.nx, c.ny, c.delta, c.fn, \
        c.ft, c.law
    F, S, nc, last_c, wall_force, wall_k = wk.F, wk.S, wk.nc, wk.last_c, wk.wall_force, \
        wk.wall_k
    N = F.shape[0]
    for a in range(N):
        F[a, 0] = -body[a, 0]
        F[a, 1] = -body[a, 1]
        F[a, 2] = -body[a, 2]
        for m in range(6):
            S[a, m] = 0.0
        nc[a] = 0
        last_c[a] = -1
    for k in range(wall_force.shape[0]):
        wall_force[k] = 0.0
        wall_k[k] = 0.0
    for q in range(n_pairs):
        if delta[q] <= 0.0:
            continue
        i = pi[q]
        j = pj[q]
        cls = contact_class(j, N)
        kn = law[cls, KN]
        kt = law[cls, KT]
        cx = nx[q]
        sy = ny[q]
        pn = fn[q]
        pt = ft[q]  # locals: numba cannot tell the arrays apart, and reads again after writes
        # T^t P = p_n n + p_t t, third row p_t
        gx = pn * cx - pt * sy
        gy = pn * sy + pt * cx
        s11 = kn * cx * cx + kt * sy * sy
        s12 = (kn - kt) * cx * sy
        s22 = kn * sy * sy + kt * cx * cx
        F[i, 0] += gx
        F[i, 1] += gy
        F[i, 2] += pt
        S[i, 0] += s11
        S[i, 1] += s12
        S[i, 2] += -kt * sy
        S[i, 3] += s22
        S[i, 4] += kt * cx
        S[i, 5] += kt
        nc[i] += 1
        last_c[i] = q
        if j < N:  # the other grain sees n' = -n, t' = -t and the same (p_n, p_t)
            F[j, 0] -= gx
            F[j, 1] -= gy
            F[j, 2] += pt
            S[j, 0] += s11
            S[j, 1] += s12
            S[j, 2] += kt * sy
            S[j, 3] += s22
            S[j, 4] += -kt * cx
            S[j, 5] += kt
            nc[j] += 1
            last_c[j] = q
        else:
            wall_force[j - N] += pn
            wall_k[j - N] += kn


@njit(cache=True, error_model="numpy")
def rcond3(s11, s12, s13, s22, s23, s33):
    """Reciprocal 1-norm condition number of a symmetric 3x3 matrix, and its inverse.

    NOTE: "det S = 0" (Eqs. 10-13) is decided on this scale-free rcond against
    `rcond_tol`, not on det S itself.
    """
    c11 = s22 * s33 - s23 * s23
    c12 = s13 * s23 - s12 * s33
    c13 = s12 * s23 - s13 * s22
    c22 = s11 * s33 - s13 * s13
    c23 = s12 * s13 - s11 * s23
    c33 = s11 * s22 - s12 * s12
    det = s11 * c11 + s12 * c12 + s13 * c13
    n1 = max(abs(s11) + abs(s12) + abs(s13),
             abs(s12) + abs(s22) + abs(s23),
             abs(s13) + abs(s23) + abs(s33))
    a1 = max(abs(c11) + abs(c12) + abs(c13),
             abs(c12) + abs(c22) + abs(c23),
             abs(c13) + abs(c23) + abs(c33))
    if n1 == 0.0 or a1 == 0.0 or det == 0.0:
        return 0.0, det, c11, c12, c13, c22, c23, c33
    return abs(det) / (n1 * a1), det, c11, c12, c13, c22, c23, c33


@njit(cache=True, error_model="numpy")
def release(g, c, params, wk, energy=True):
    """Release of all fixing forces at once: dX per grain by the paper's four cases, for
    grains `g` and contacts `c` (granular.arrays), from the F, S, nc, last_c that `assemble`
    left in the work arrays `wk` (`Work`), into wk.dX.

    params = (alpha, alpha', beta, beta', rcond_tol, kn_ref).
    (a) S regular: dX = -alpha S^-1 F (Eq. 10).
    (b) no contact: dX = (beta / kn) B (Eq. 11), kn_ref the disc-disc kn.
    (c) one contact: normal part -alpha' f.n / kn, tangential part beta' b.t / kn with the
        rotation that keeps du_t = 0, and p_t of that contact set to 0 (Eq. 12, kn of that
        contact: NOTES.md misprint).
    (d) S singular with two or more contacts (kt = 0): no rotation, 2x2 translation system
        dX' = -alpha S'^-1 F' (Eq. 13).
        NOTE: the paper is silent when S' is singular too (two contacts on one line, kt = 0);
        we release along the line (pseudo-inverse) and carry the free direction by the body
        force as in case b.
    A grain whose rotation is `fixed` (scene [[discs]] fixed_rotation) has no rotation
    DOF: with contacts it is released by case d's translation system (its moment is the
    fixture's; `residuals` leaves it out of F), never by case c's roll.
    Kinematic grains (boundary discs) are not released. `cases` counts the cases used;
    the tangential energy p_t^2 / 2 kt that case c releases goes into acc[c, DISSIP]
    (energy = False: not counted).
    """
    F, S, nc, last_c, dX, cases = wk.F, wk.S, wk.nc, wk.last_c, wk.dX, wk.cases
    body, kinematic, fixed = g.body, g.kinematic, g.fixed
    pi, pj, nx, ny, law, ft, acc = c.i, c.j, c.nx, c.ny, c.law, c.ft, c.acc
    N = F.shape[0]
    alpha = params[ALPHA]
    alpha1 = params[ALPHA1]
    beta = params[BETA]
    beta1 = params[BETA1]
    tol = params[RCOND_TOL]
    kn_ref = params[KN_REF]
    for a in range(N):
        dX[a, 0] = 0.0
        dX[a, 1] = 0.0
        dX[a, 2] = 0.0
        if kinematic[a]:
            continue
        m = nc[a]
        if m == 0:
            dX[a, 0] = beta / kn_ref * body[a, 0]
            dX[a, 1] = beta / kn_ref * body[a, 1]
            cases[CASE_B] += 1
            continue
        if m == 1 and not fixed[a]:
            k = last_c[a]
            sgn = 1.0 if pi[k] == a else -1.0
            cx = sgn * nx[k]
            sy = sgn * ny[k]
            kn = law[contact_class(pj[k], N), 0]
            fdotn = F[a, 0] * cx + F[a, 1] * sy
            bdott = -body[a, 0] * sy + body[a, 1] * cx
            un = -alpha1 * fdotn / kn
            ut = beta1 * bdott / kn
            dX[a, 0] = cx * un - sy * ut
            dX[a, 1] = sy * un + cx * ut
            dX[a, 2] = -ut
            kt = law[contact_class(pj[k], N), 1]
            if energy and kt > 0.0:
                acc[k, DISSIP] += 0.5 * ft[k] * ft[k] / kt
            ft[k] = 0.0
            cases[CASE_C] += 1
            continue
        s11 = S[a, 0]
        s12 = S[a, 1]
        s13 = S[a, 2]
        s22 = S[a, 3]
        s23 = S[a, 4]
        s33 = S[a, 5]
        rc, det, c11, c12, c13, c22, c23, c33 = rcond3(s11, s12, s13, s22, s23, s33)
        f0 = F[a, 0]
        f1 = F[a, 1]
        f2 = F[a, 2]
        if rc > tol and not fixed[a]:
            g = -alpha / det
            dX[a, 0] = g * (c11 * f0 + c12 * f1 + c13 * f2)
            dX[a, 1] = g * (c12 * f0 + c22 * f1 + c23 * f2)
            dX[a, 2] = g * (c13 * f0 + c23 * f1 + c33 * f2)
            cases[CASE_A] += 1
            continue
        cases[CASE_D] += 1
        det2 = s11 * s22 - s12 * s12
        n2 = max(abs(s11) + abs(s12), abs(s12) + abs(s22))
        if n2 > 0.0 and abs(det2) / (n2 * n2) > tol:
            dX[a, 0] = -alpha * (s22 * f0 - s12 * f1) / det2
            dX[a, 1] = -alpha * (-s12 * f0 + s11 * f1) / det2
            continue
        # S' of rank one (or zero): eigenvector e of the nonzero eigenvalue lam = trace
        lam = s11 + s22
        if lam > 0.0:
            ex = np.sqrt(max(s11, 0.0) / lam)
            ey = np.sqrt(max(s22, 0.0) / lam)
            if s12 < 0.0:
                ey = -ey
            fe = F[a, 0] * ex + F[a, 1] * ey
            be = body[a, 0] * (-ey) + body[a, 1] * ex
            dX[a, 0] = -alpha * fe / lam * ex + beta / kn_ref * be * (-ey)
            dX[a, 1] = -alpha * fe / lam * ey + beta / kn_ref * be * ex
        else:
            dX[a, 0] = beta / kn_ref * body[a, 0]
            dX[a, 1] = beta / kn_ref * body[a, 1]


@njit(cache=True, error_model="numpy")
def residuals(g, c, wk):
    """Assemble F and S into the work arrays `wk` (`Work`) from grains `g` and contacts `c`;
    return (max F^t F over free grains, the worst grain, all finite). A grain whose
    rotation is held has its moment F[a, 2] set to 0: the fixture takes it."""
    assemble(g, c, wk)
    F = wk.F
    N = F.shape[0]
    worst = -1
    fmax = 0.0
    finite = True
    for a in range(N):
        if g.kinematic[a]:
            continue
        if g.fixed[a]:
            F[a, 2] = 0.0
        f2 = F[a, 0] * F[a, 0] + F[a, 1] * F[a, 1] + F[a, 2] * F[a, 2]
        if not np.isfinite(f2):
            finite = False
        if f2 > fmax or worst < 0:
            fmax = f2
            worst = a
    return fmax, worst, finite


@njit(cache=True, error_model="numpy")
def release_and_move(g, c, b, params, stop, wk, dX_prev, energy, landing):
    """Release all grains, move grains and walls, update contact forces.

    Returns (status, back, moved): status NEEDS_REBUILD when some element moved more than
    half the neighbour skin since the pair list was built (`stop`), else BLOCK_DONE (go
    on); back is sum |dX_k + dX_k-1| / sum |dX_k| over the grains with two or more
    contacts, small when the release goes back and forth (`dX_prev` keeps the last moves);
    moved is sum |dX_k| over all grains, the signature in which a limit cycle repeats.
    landing: None (the paper's Eq. 11), or (count (1,), rolled (N,)): grains without
    contact land (`land_inplace`, their share of the move in wk.scale), count adds the
    landings.
    """
    dX = wk.dX
    nc = wk.nc
    N = g.x.shape[0]
    release(g, c, params, wk, energy)
    if landing is not None:
        landing[0][0] += land_inplace(g, c, b.pos, b.period, nc, wk.S, dX, wk.dwall,
                                      params[KN_REF], stop.half_skin, wk.scale, JACOBI_LANDS,
                                      landing[1])
    num = 0.0
    den = 0.0
    moved = 0.0
    for a in range(N):
        if nc[a] >= 2:
            for m in range(3):
                num += abs(dX[a, m] + dX_prev[a, m])
                den += abs(dX[a, m])
        for m in range(3):
            moved += abs(dX[a, m])
            dX_prev[a, m] = dX[a, m]
    back = num / den if den > 0.0 else 1.0
    move_and_update(g, c, dX, wk.dwall, b.pos, b.period, energy)
    if list_outdated(g.x, stop.x_ref, b.pos, stop.wall_ref, stop.half_skin):
        return NEEDS_REBUILD, back, moved
    return BLOCK_DONE, back, moved


@njit(cache=True, error_model="numpy")
def _same(a, b):
    return abs(a - b) <= PERIOD_TOL * max(abs(a), abs(b))


@njit(cache=True, error_model="numpy")
def iterate(g, c, b, params, stop, wk, dX_prev, energy, landing):
    """Up to stop.max_iter Jacobi iterations of one loading step (paper Fig. 1 loop), on
    grains `g`, contacts `c` and boundary `b` (granular.arrays), the release's `params`
    (ALPHA ... KN_REF), the stopping test `stop` (`Stop`) and the work arrays `wk`
    (`Work`).

    Each iteration: F and S of all grains from the last positions; stop if every free
    grain has F^t F <= stop.a2 (Eq. 15) and every stress-controlled mode is within
    stop.stress_tol; otherwise release all grains, update the boundary with the kernel
    whose code is b.kind (HOLD, WALLS, WALLS_UNDRAINED: `boundary_update`), move, update
    contact forces. Returns a status (CONVERGED, NEEDS_REBUILD, BLOCK_DONE, NOT_FINITE,
    CYCLE) and writes wk.info = (iterations done, max F^t F, worst grain, stress error).

    CYCLE: contacts that open and close in turn can lock the release into a two-cycle that
    no number of iterations resolves (seen at alpha = 0.75): the supported grains' moves
    have nearly undone the previous ones (`back` < CYCLE_RATIO) in CYCLE_RUN successive
    iterations. A steady creep gives back near 2, a decaying oscillation of factor -l gives
    (1 - l) / l. Longer limit cycles (period 4 seen in a liquefied specimen: a contact
    opening and closing every other pair of iterations) do not show in `back`; they are
    caught exactly: the total move sum |dX| and the residual max F^t F repeat with a period
    p in 2..PERIOD_MAX (and not with period 1, which a grain falling freely would give)
    in CYCLE_RUN successive iterations. The caller then lowers alpha for the rest of the
    step (see GEMSolver). `dX_prev` is a work buffer. energy = False (a scene without
    [output] energy): no per-pair energy bookkeeping (acc, du_t). landing: None, or the
    landing's (count (1,), rolled (N,)) of `release_and_move`.
    """
    for a in range(dX_prev.shape[0]):
        for m in range(3):
            dX_prev[a, m] = 0.0
    it = 0
    run = 0
    hist_m = np.zeros(PERIOD_MAX + 1)
    hist_f = np.zeros(PERIOD_MAX + 1)
    runs = np.zeros(PERIOD_MAX + 1, np.int64)
    info = wk.info
    while True:
        fmax, worst, finite = residuals(g, c, wk)
        serr = boundary_update(b.kind, wk.wall_force, wk.wall_k, b.pos, b.Minv,
                               b.stress_mode, b.target, b.wparams, b.water, wk.sigma, wk.err,
                               wk.dwall)
        info[ITERATIONS] = it
        info[FMAX] = fmax
        info[WORST] = worst
        info[SERR] = serr
        if not finite or not np.isfinite(serr):
            return NOT_FINITE
        if fmax <= stop.a2 and serr <= stop.stress_tol:
            return CONVERGED
        if it >= stop.max_iter:
            return BLOCK_DONE
        status, back, moved = release_and_move(g, c, b, params, stop, wk, dX_prev, energy,
                                               landing)
        run = run + 1 if back < CYCLE_RATIO else 0
        if run >= CYCLE_RUN:
            info[ITERATIONS] = it + 1
            return CYCLE
        # exact limit cycles: compare with the values p iterations back (ring buffer)
        if it >= 1 and not (_same(moved, hist_m[(it - 1) % (PERIOD_MAX + 1)]) and
                            _same(fmax, hist_f[(it - 1) % (PERIOD_MAX + 1)])):
            for p in range(2, PERIOD_MAX + 1):
                if it >= p and _same(moved, hist_m[(it - p) % (PERIOD_MAX + 1)]) and \
                        _same(fmax, hist_f[(it - p) % (PERIOD_MAX + 1)]):
                    runs[p] += 1
                    if runs[p] >= CYCLE_RUN:
                        info[ITERATIONS] = it + 1
                        return CYCLE
                else:
                    runs[p] = 0
        else:
            for p in range(PERIOD_MAX + 1):
                runs[p] = 0
        hist_m[it % (PERIOD_MAX + 1)] = moved
        hist_f[it % (PERIOD_MAX + 1)] = fmax
        it += 1
        info[ITERATIONS] = it
        if status != BLOCK_DONE:
            return status


# ---------------------------------------------------------------------------------------
# FIRE on the paper's moves (solver.method = "fire"), and the landing free flight.
# These kernels take their arrays by name (granular.arrays and the namedtuples below).

# slots of the release's parameter array `params` (release, iterate, fire_iterate)
ALPHA, ALPHA1, BETA, BETA1, RCOND_TOL, KN_REF = range(6)

#: FIRE 2.0's settings (Guenole et al. 2020), dt in units of one release move: dt_start,
#: dt_max, dt_min; f_inc, f_dec the factors on dt after n_delay iterations of positive
#: power and at a restart; a_start, f_a the mixing at a restart and its factor per
#: iteration of positive power; landing: case-b grains land (`land_inplace`)
FireParams = namedtuple("FireParams", ["dt_start", "dt_max", "dt_min", "f_inc", "f_dec",
                                       "a_start", "f_a", "n_delay", "landing"])

#: the stopping test and the iteration budget of one call: a2 = a^2 [dyn^2] of Eq. 15,
#: stress_tol [dyn/cm], max_iter, and the pair list's validity: x_ref, wall_ref where it
#: was built, half_skin [cm]
Stop = namedtuple("Stop", ["a2", "stress_tol", "max_iter", "x_ref", "wall_ref",
                           "half_skin"])

#: the release's work buffers and outputs: F (N, 3), S (N, 6), nc, last_c (N,) int64,
#: wall_force, wall_k, dwall (4,), sigma, err (2,), dX (N, 3) the move, cases (4,) int64,
#: info (4,) = (iterations, max F^t F, worst grain, stress error), scale (N,) the landing
#: share of each grain's move
Work = namedtuple("Work", ["F", "S", "nc", "last_c", "wall_force", "wall_k", "dwall",
                           "sigma", "err", "dX", "cases", "info", "scale"])


def work_arrays(N: int) -> Work:
    """Fresh work arrays for N grains (zeros; scale ones), as GEMSolver keeps its own."""
    return Work(np.zeros((N, 3)), np.zeros((N, 6)), np.zeros(N, np.int64),
                np.zeros(N, np.int64), np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(2),
                np.zeros(2), np.zeros((N, 3)), np.zeros(4, np.int64), np.zeros(4), np.ones(N))

#: what FIRE carries from one iteration to the next within a loading step: v (N, 3) and
#: vwall (4,), velocities in moves per unit dt [cm]; ctl (FIRE_SLOTS,) the slots below
FireState = namedtuple("FireState", ["v", "vwall", "ctl"])
DT, MIX, NPOS, RESTARTS, DT_SUM, LANDED, CAPPED = range(7)
FIRE_SLOTS = 7


@njit(cache=True, error_model="numpy")
def wall_power(pos, Minv, err, vwall):
    """Power of the stress-controlled boundary modes [dyn cm per unit dt]: A err . dz/dt.

    The boundary's part of the loading step's potential is -A target . z, so the
    generalised force on mode z is A (target - s) = A err (zero for strain-controlled
    modes); the walls' velocities vwall give the axis strain rates (compression positive)
    de_x = (v_left - v_right) / W, de_y = (v_bottom - v_top) / H and z = M e.
    """
    W = pos[1] - pos[0]
    H = pos[3] - pos[2]
    ex = (vwall[0] - vwall[1]) / W
    ey = (vwall[2] - vwall[3]) / H
    det = Minv[0, 0] * Minv[1, 1] - Minv[0, 1] * Minv[1, 0]
    z0 = (Minv[1, 1] * ex - Minv[0, 1] * ey) / det
    z1 = (-Minv[1, 0] * ex + Minv[0, 0] * ey) / det
    return W * H * (err[0] * z0 + err[1] * z1)


# the overlap a landing grain is left with, share of its settlement |B| / kn under its own
# weight: small, so that the contacts it lands on start near zero force and the release
# (case a or c) loads them along its own path, not along the line of fall
LANDING_SHARE = 1e-3
# the grains that land, by their number of contacts: the Jacobi release lands grains in
# case b (no contact); FIRE lands those in case c (one contact) as well, whose rolling move
# its velocity would otherwise carry on into the next neighbour (docs/method.md)
JACOBI_LANDS = 0
FIRE_LANDS = 1
# landings of one grain in case c within one call of fire_iterate (a block of iterations
# between pair-list rebuilds): past it the grain rolls on unclipped, which breaks a cycle in
# which a grain lands, is pushed off and lands again (measured on a 40-disc specimen at
# 80 deg, whose stage stalled at max |F| = 460 dyn without it); 8 lost most of the gain
ROLL_BUDGET = 1000


@njit(cache=True, error_model="numpy")
def _first_touch(dx, dy, mx, my, reach):
    """Least s in [0, 1] with |d + s m| = reach (d the centre distance vector, m the
    relative move), 1 when the move does not reach it; d is outside reach."""
    mm = mx * mx + my * my
    dm = dx * mx + dy * my
    if mm == 0.0 or dm >= 0.0:
        return 1.0
    disc = dm * dm - mm * (dx * dx + dy * dy - reach * reach)
    if disc < 0.0:
        return 1.0
    s = (-dm - np.sqrt(disc)) / mm
    return min(max(s, 0.0), 1.0)


@njit(cache=True, error_model="numpy")
def _may_land(a, nc, kinematic, fixed, lands, rolled, S):
    """Whether grain a's move may be shortened: free, and either with at most `lands`
    contacts or with two or more contacts none of which has tangential stiffness (S[a, 5]
    = sum kt = 0: the singular S of case d, whose move runs along directions that no
    contact resists, a free flight like case b's); in cases c and d only with landings
    left (ROLL_BUDGET). A grain whose rotation is held does not roll: with contacts it
    lands only when none of them has tangential stiffness (its translation is free along
    them)."""
    if kinematic[a]:
        return False
    if nc[a] == 0:  # case b: always
        return True
    if fixed[a]:
        return S[a, 5] == 0.0 and rolled[a] < ROLL_BUDGET
    if nc[a] > lands and not (nc[a] >= 2 and S[a, 5] == 0.0):
        return False
    return rolled[a] < ROLL_BUDGET


@njit(cache=True, error_model="numpy")
def land_inplace(g, c, wall_pos, period, nc, S, dX, dwall, kn_ref, half_skin, scale,
                 lands, rolled):
    """The landing free flight: a grain with at most `lands` contacts (0: case b, no
    contact; 1: case c too) moves at most to where it first touches a new neighbour or a
    wall along its move, overlapping it then by LANDING_SHARE of its own settlement
    |B| / kn; a grain without contact moves at most half the skin in one move.

    NOTE: departure from the paper's Eq. 11, which carries such a grain by beta B / kn
    whatever lies in its way: at beta = 20 a resting grain lands about 40 times deeper than
    it settles, and the unloading leaves tangential forces that statics does not have
    (docs/method.md). NOTE: under FIRE a grain in case c lands too: its rolling move of
    beta' b.t / kn (Eq. 12) is carried on by FIRE's velocity into the next neighbour, deep,
    and the back-off of a restart unloads it along another path (a disc rolling onto its
    second support ended 55% off the exact forces; with the landing within 6e-5).
    NOTE: a grain in case d whose contacts all have kt = 0 lands too, under either
    release: its move along the free direction is carried by the body force as case b's
    (`release`), and without the landing a frictionless disc between two side contacts
    fell into the support below and out again in a cycle (FIRE; the comparison suite's
    kt = 0 case stopped after 2e7 iterations) or did not settle (Jacobi); with it both
    are within 1e-6 of the statics (tests/gem/test_exact_release.py).
    A grain in case c or d lands at most ROLL_BUDGET times in one call (`rolled` counts
    them).
    Candidates are the pair list's; a neighbour outside the skin cannot be reached within
    half of it. Writes scale[a] (1: the whole move) and scales dX; returns the number of
    grains that landed.
    """
    N = g.x.shape[0]
    for a in range(N):
        scale[a] = 1.0
        if nc[a] == 0 and not g.kinematic[a]:
            m = np.sqrt(dX[a, 0] * dX[a, 0] + dX[a, 1] * dX[a, 1])
            if m > half_skin:
                scale[a] = half_skin / m
    Lx = period[0]
    Ly = period[1]
    T = period[2]
    for k in range(c.n):
        if c.delta[k] > 0.0:  # a contact already made: the grain is on it
            continue
        i = c.i[k]
        j = c.j[k]
        fi = _may_land(i, nc, g.kinematic, g.fixed, lands, rolled, S)
        if j < N:
            fj = _may_land(j, nc, g.kinematic, g.fixed, lands, rolled, S)
            if not (fi or fj):
                continue
            dx = g.x[i, 0] - g.x[j, 0]
            dy = g.x[i, 1] - g.x[j, 1]
            if Lx > 0.0:
                dx, dy = nearest_image(dx, dy, Lx, Ly, T)
            bi = np.sqrt(g.body[i, 0] ** 2 + g.body[i, 1] ** 2)
            bj = np.sqrt(g.body[j, 0] ** 2 + g.body[j, 1] ** 2)
            ov = LANDING_SHARE * (max(bi, bj) if fi and fj else (bi if fi else bj)) / kn_ref
            reach = g.r[i] + g.r[j] - ov
            if dx * dx + dy * dy <= reach * reach:
                continue
            s = _first_touch(dx, dy, dX[i, 0] - dX[j, 0], dX[i, 1] - dX[j, 1], reach)
            if fi:
                scale[i] = min(scale[i], s)
            if fj:
                scale[j] = min(scale[j], s)
        elif fi:
            w = j - N
            if w < 2:
                gap = (g.x[i, 0] - wall_pos[w]) if w == 0 else (wall_pos[w] - g.x[i, 0])
                ax = 0
            else:
                gap = (g.x[i, 1] - wall_pos[w]) if w == 2 else (wall_pos[w] - g.x[i, 1])
                ax = 1
            sgn = -1.0 if w % 2 == 0 else 1.0  # the outward normal seen from the disc
            ov = LANDING_SHARE * np.sqrt(g.body[i, 0] ** 2 + g.body[i, 1] ** 2) / kn_ref
            to_go = gap - g.r[i] + ov
            approach = sgn * (dX[i, ax] - dwall[w])
            if to_go > 0.0 and approach > to_go:
                scale[i] = min(scale[i], to_go / approach)
    landed = 0
    for a in range(N):
        if scale[a] < 1.0:
            if nc[a] >= 1:
                rolled[a] += 1
            dX[a, 0] *= scale[a]
            dX[a, 1] *= scale[a]
            dX[a, 2] *= scale[a]
            landed += 1
    return landed


@njit(cache=True, error_model="numpy")
def fire_iterate(g, c, b, params, fp, stop, wk, fs, energy):
    """Up to stop.max_iter FIRE iterations of one loading step on the paper's moves.

    The "force" of FIRE is the paper's release: each iteration, from the last positions,
    F and S of every grain (Eqs. 5, 7) and the release move g = dX of the four cases
    (Eqs. 10-13, `release`, alpha in params) with the walls' own Newton move (the boundary
    kernel); the stopping test is the Jacobi release's (Eq. 15 and stress_tol). FIRE 2.0
    (Bitzek et al. 2006; Guenole et al. 2020, semi-implicit Euler, unit masses):
    v <- v + dt g, v <- (1 - a) v + a |v| g / |g|, x <- x + dt v. The power is the true one,
    P = -sum_a F_a . v_a + A err . dz/dt (`wall_power`), in energy units for grains and
    walls alike (F the fixing force, so -F the unbalanced force). After n_delay
    iterations with P > 0, dt grows by f_inc up to dt_max and a shrinks by f_a; when
    P <= 0 (a restart) dt shrinks by f_dec down to dt_min, a is reset to a_start, the
    state is backed off by dt v / 2 (in the same move as the next one) and v is zeroed.
    With dt = 1 and v = 0 the first move is the Jacobi release's.

    Case c's p_t = 0 and its energy are the Jacobi release's.
    The move of every grain and
    wall goes through the one contact law (`move_and_update`). Returns a status of
    `iterate` (CONVERGED, NEEDS_REBUILD, BLOCK_DONE, NOT_FINITE) with info as there;
    fs carries v, vwall and ctl (DT, MIX, NPOS, RESTARTS, DT_SUM, LANDED, CAPPED: moves
    shortened to half the skin) across calls.
    """
    N = g.x.shape[0]
    v = fs.v
    vw = fs.vwall
    rolled = np.zeros(N, np.int64)  # landings in case c of each grain in this call
    ctl = fs.ctl
    dX = wk.dX
    it = 0
    while True:
        fmax, worst, finite = residuals(g, c, wk)
        serr = boundary_update(b.kind, wk.wall_force, wk.wall_k, b.pos, b.Minv,
                               b.stress_mode, b.target, b.wparams, b.water, wk.sigma, wk.err,
                               wk.dwall)
        wk.info[ITERATIONS] = it
        wk.info[FMAX] = fmax
        wk.info[WORST] = worst
        wk.info[SERR] = serr
        if not finite or not np.isfinite(serr):
            return NOT_FINITE
        if fmax <= stop.a2 and serr <= stop.stress_tol:
            return CONVERGED
        if it >= stop.max_iter:
            return BLOCK_DONE
        release(g, c, params, wk, energy)
        # the power of the velocities carried in, and their norm
        P = 0.0
        vv = 0.0
        for a in range(N):
            for m in range(3):
                P -= wk.F[a, m] * v[a, m]
                vv += v[a, m] * v[a, m]
        ww = 0.0
        for k in range(4):
            ww += vw[k] * vw[k]
        if ww > 0.0:  # walls that move (none when boundary discs are held)
            P += wall_power(b.pos, b.Minv, wk.err, vw)
        vv += ww
        dt = ctl[DT]
        restart = False
        if vv > 0.0:
            if P > 0.0:
                ctl[NPOS] += 1.0
                if ctl[NPOS] > fp.n_delay:
                    dt = min(dt * fp.f_inc, fp.dt_max)
                    ctl[MIX] *= fp.f_a
            else:
                restart = True
                ctl[NPOS] = 0.0
                ctl[MIX] = fp.a_start
                ctl[RESTARTS] += 1.0
        if restart:
            # back off half the last move (dt_old v), zero v, shrink dt; from rest the
            # mixing leaves v = dt g as it is, so the move is dt^2 g less the back-off
            back = 0.5 * dt
            dt = max(dt * fp.f_dec, fp.dt_min)
            for a in range(N):
                for m in range(3):
                    gm = dX[a, m]
                    vo = v[a, m]
                    v[a, m] = dt * gm
                    dX[a, m] = dt * dt * gm - back * vo
            for k in range(4):
                gm = wk.dwall[k]
                vo = vw[k]
                vw[k] = dt * gm
                wk.dwall[k] = dt * dt * gm - back * vo
        else:
            # v <- v + dt g, then the mixing towards g; the move is dt v
            vv = 0.0
            gg = 0.0
            for a in range(N):
                for m in range(3):
                    va = v[a, m] + dt * dX[a, m]
                    v[a, m] = va
                    vv += va * va
                    gg += dX[a, m] * dX[a, m]
            for k in range(4):
                va = vw[k] + dt * wk.dwall[k]
                vw[k] = va
                vv += va * va
                gg += wk.dwall[k] * wk.dwall[k]
            mix = ctl[MIX]
            f = mix * np.sqrt(vv / gg) if gg > 0.0 else 0.0
            for a in range(N):
                for m in range(3):
                    va = (1.0 - mix) * v[a, m] + f * dX[a, m] if gg > 0.0 else v[a, m]
                    v[a, m] = va
                    dX[a, m] = dt * va
            for k in range(4):
                va = (1.0 - mix) * vw[k] + f * wk.dwall[k] if gg > 0.0 else vw[k]
                vw[k] = va
                wk.dwall[k] = dt * va
        # no grain travels more than half the skin in one move: beyond it the pair list
        # may not know what it runs into (a grain on a free direction, case b or d,
        # gathers speed without bound)
        h2 = stop.half_skin * stop.half_skin
        for a in range(N):
            m2 = dX[a, 0] * dX[a, 0] + dX[a, 1] * dX[a, 1]
            if m2 > h2:
                ctl[CAPPED] += 1.0
                f = stop.half_skin / np.sqrt(m2)
                for m in range(3):
                    dX[a, m] *= f
                    v[a, m] *= f
        big = max(abs(wk.dwall[0]), abs(wk.dwall[2]))
        if big > b.wparams[WALL_STEP_MAX]:  # wall_step_max: the walls' travel in one move
            for k in range(4):
                wk.dwall[k] *= b.wparams[WALL_STEP_MAX] / big
                vw[k] *= b.wparams[WALL_STEP_MAX] / big
        if fp.landing:
            n_land = land_inplace(g, c, b.pos, b.period, wk.nc, wk.S, dX, wk.dwall,
                                  params[KN_REF], stop.half_skin, wk.scale, FIRE_LANDS, rolled)
            if n_land > 0:
                ctl[LANDED] += n_land
                for a in range(N):
                    if wk.scale[a] < 1.0:
                        v[a, 0] = 0.0
                        v[a, 1] = 0.0
                        v[a, 2] = 0.0
        move_and_update(g, c, dX, wk.dwall, b.pos, b.period, energy)
        ctl[DT] = dt
        ctl[DT_SUM] += dt
        it += 1
        wk.info[ITERATIONS] = it
        if list_outdated(g.x, stop.x_ref, b.pos, stop.wall_ref, stop.half_skin):
            return NEEDS_REBUILD
