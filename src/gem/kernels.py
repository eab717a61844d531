"""GEM kernels: fixing forces, contact stiffness matrices, the release, boundary control.

Numba on flat float64 arrays, writing into preallocated outputs. Notation follows the paper
(Kishino, shared/paper): the DOF increment of a grain is dX = (dx, dy, r dw) [cm]; the fixing
force F = sum_c T_c^t P_c - B (Eq. 5) [dyn]; the contact stiffness matrix
S = sum_c T_c^t S_c T_c (Eq. 7) [dyn/cm], stored as its six upper entries
(S11, S12, S13, S22, S23, S33).

Boundary control works in "modes": z = M eps, with eps = (eps_x, eps_y) the axis strains
(compression positive) and s = M^-T sigma the conjugate stresses, so that s.dz = sigma.deps.
M = I gives the axes; M = [[1, 1], [-1, 1]] gives (eps_v, gamma) with conjugates
(p, q) = ((sx + sy) / 2, (sy - sx) / 2). Each mode is strain- or stress-controlled.
"""
import numpy as np
from numba import njit

from granular.contact.kernels import DISSIP, SLIP, UT, apply_law, contact_class, pair_geometry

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


@njit(cache=True)
def assemble(body, pi, pj, n_pairs, nx, ny, delta, fn, ft, law,
             F, S, nc, last_c, wall_force, wall_k):
    """Fixing-force vectors F (Eq. 5) and contact stiffness matrices S (Eq. 7) of all grains.

    Also counts each grain's contacts `nc`, the last contact index seen `last_c` (the
    single contact of case c), and per wall the normal force [dyn] the grains push it with
    and the sum of kn of its contacts [dyn/cm] (the boundary's own contact stiffness).
    All grains at once from the same state: the Jacobi reading of the paper.
    NOTE: kt enters S for every touching contact, sliding ones and frictionless walls
    included, as S = sum T^t S_c T has no exception in the paper.
    """
    N = F.shape[0]
    for a in range(N):
        F[a, 0] = -body[a, 0]
        F[a, 1] = -body[a, 1]
        F[a, 2] = 0.0
        for m in range(6):
            S[a, m] = 0.0
        nc[a] = 0
        last_c[a] = -1
    for k in range(wall_force.shape[0]):
        wall_force[k] = 0.0
        wall_k[k] = 0.0
    for c in range(n_pairs):
        if delta[c] <= 0.0:
            continue
        i = pi[c]
        j = pj[c]
        cls = contact_class(j, N)
        kn = law[cls, 0]
        kt = law[cls, 1]
        cx = nx[c]
        sy = ny[c]
        # T^t P = p_n n + p_t t, third row p_t
        gx = fn[c] * cx - ft[c] * sy
        gy = fn[c] * sy + ft[c] * cx
        s11 = kn * cx * cx + kt * sy * sy
        s12 = (kn - kt) * cx * sy
        s22 = kn * sy * sy + kt * cx * cx
        F[i, 0] += gx
        F[i, 1] += gy
        F[i, 2] += ft[c]
        S[i, 0] += s11
        S[i, 1] += s12
        S[i, 2] += -kt * sy
        S[i, 3] += s22
        S[i, 4] += kt * cx
        S[i, 5] += kt
        nc[i] += 1
        last_c[i] = c
        if j < N:  # the other grain sees n' = -n, t' = -t and the same (p_n, p_t)
            F[j, 0] -= gx
            F[j, 1] -= gy
            F[j, 2] += ft[c]
            S[j, 0] += s11
            S[j, 1] += s12
            S[j, 2] += kt * sy
            S[j, 3] += s22
            S[j, 4] += -kt * cx
            S[j, 5] += kt
            nc[j] += 1
            last_c[j] = c
        else:
            wall_force[j - N] += fn[c]
            wall_k[j - N] += kn


@njit(cache=True)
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


@njit(cache=True)
def release(F, S, nc, last_c, body, kinematic, pi, nx, ny, pj, law, params, dX, ft, acc,
            cases):
    """Release of all fixing forces at once: dX per grain by the paper's four cases.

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
    Kinematic grains (boundary discs) are not released. `cases` counts the cases used;
    the tangential energy p_t^2 / 2 kt that case c releases goes into acc[c, DISSIP].
    """
    N = F.shape[0]
    alpha = params[0]
    alpha1 = params[1]
    beta = params[2]
    beta1 = params[3]
    tol = params[4]
    kn_ref = params[5]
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
        if m == 1:
            c = last_c[a]
            sgn = 1.0 if pi[c] == a else -1.0
            cx = sgn * nx[c]
            sy = sgn * ny[c]
            kn = law[contact_class(pj[c], N), 0]
            fdotn = F[a, 0] * cx + F[a, 1] * sy
            bdott = -body[a, 0] * sy + body[a, 1] * cx
            un = -alpha1 * fdotn / kn
            ut = beta1 * bdott / kn
            dX[a, 0] = cx * un - sy * ut
            dX[a, 1] = sy * un + cx * ut
            dX[a, 2] = -ut
            kt = law[contact_class(pj[c], N), 1]
            if kt > 0.0:
                acc[c, DISSIP] += 0.5 * ft[c] * ft[c] / kt
            ft[c] = 0.0
            cases[CASE_C] += 1
            continue
        s11 = S[a, 0]
        s12 = S[a, 1]
        s13 = S[a, 2]
        s22 = S[a, 3]
        s23 = S[a, 4]
        s33 = S[a, 5]
        rc, det, c11, c12, c13, c22, c23, c33 = rcond3(s11, s12, s13, s22, s23, s33)
        if rc > tol:
            g = -alpha / det
            dX[a, 0] = g * (c11 * F[a, 0] + c12 * F[a, 1] + c13 * F[a, 2])
            dX[a, 1] = g * (c12 * F[a, 0] + c22 * F[a, 1] + c23 * F[a, 2])
            dX[a, 2] = g * (c13 * F[a, 0] + c23 * F[a, 1] + c33 * F[a, 2])
            cases[CASE_A] += 1
            continue
        cases[CASE_D] += 1
        det2 = s11 * s22 - s12 * s12
        n2 = max(abs(s11) + abs(s12), abs(s12) + abs(s22))
        if n2 > 0.0 and abs(det2) / (n2 * n2) > tol:
            dX[a, 0] = -alpha * (s22 * F[a, 0] - s12 * F[a, 1]) / det2
            dX[a, 1] = -alpha * (-s12 * F[a, 0] + s11 * F[a, 1]) / det2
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


@njit(cache=True)
def boundary_stresses(wall_force, wall_pos, sigma):
    """Axis stresses of the four-wall box from the wall forces [dyn/cm], compression positive.

    sigma_x = (F_left + F_right) / (2 H), sigma_y = (F_bottom + F_top) / (2 W): Eq. 19 with the
    origin at the box centre, for walls that carry normal forces only.
    """
    W = wall_pos[1] - wall_pos[0]
    H = wall_pos[3] - wall_pos[2]
    sigma[0] = 0.5 * (wall_force[0] + wall_force[1]) / H
    sigma[1] = 0.5 * (wall_force[2] + wall_force[3]) / W


@njit(cache=True)
def wall_axis_stiffness(wall_k, wall_pos, kmin):
    """(D_x, D_y): axis stiffness of the symmetric wall pairs [dyn/cm per unit strain].

    A pair moved inwards by h each changes its mean force by (K_1 + K_2) h / 2, with K the
    sum of kn over a wall's contacts; with eps = 2 h / L_across the axis stiffness is
    D = (K_1 + K_2) L_along / (4 L_across). A pair without contacts counts one kn.
    NOTE: the paper's "contact stiffness matrix of boundary" is read as this D, built from
    the kn of the walls' own contacts.
    """
    W = wall_pos[1] - wall_pos[0]
    H = wall_pos[3] - wall_pos[2]
    Dx = max(wall_k[0] + wall_k[1], kmin) * W / (4.0 * H)
    Dy = max(wall_k[2] + wall_k[3], kmin) * H / (4.0 * W)
    return Dx, Dy


@njit(cache=True)
def mode_update(sigma, Dxx, Dxy, Dyy, wall_pos, Minv, stress_mode, target, wparams, err,
                dwall):
    """Wall displacements that move the stress-controlled modes towards their targets.

    sigma: (2,) axis stresses the targets refer to [dyn/cm]; D: symmetric 2x2 axis stiffness
    [dyn/cm]. In mode space D_m = M^-T D M^-1; the stress-controlled modes solve
    D_m[f, f] dz_f = wall_alpha * err_f with the strain-controlled dz held at zero, a 2x2
    Newton step when both modes are stress-controlled. The step is capped by scaling both
    components together, so its direction is kept (NOTES.md). Writes err = target - s (zero
    for strain-controlled modes) and dwall (positive = along +x or +y); returns the largest
    |err| [dyn/cm].
    """
    W = wall_pos[1] - wall_pos[0]
    H = wall_pos[3] - wall_pos[2]
    s0 = Minv[0, 0] * sigma[0] + Minv[1, 0] * sigma[1]  # s = M^-T sigma
    s1 = Minv[0, 1] * sigma[0] + Minv[1, 1] * sigma[1]
    worst = 0.0
    err[0] = 0.0
    err[1] = 0.0
    if stress_mode[0]:
        err[0] = target[0] - s0
        worst = max(worst, abs(err[0]))
    if stress_mode[1]:
        err[1] = target[1] - s1
        worst = max(worst, abs(err[1]))
    # D_m = Minv^T D Minv
    a00 = Dxx * Minv[0, 0] + Dxy * Minv[1, 0]
    a01 = Dxx * Minv[0, 1] + Dxy * Minv[1, 1]
    a10 = Dxy * Minv[0, 0] + Dyy * Minv[1, 0]
    a11 = Dxy * Minv[0, 1] + Dyy * Minv[1, 1]
    d00 = Minv[0, 0] * a00 + Minv[1, 0] * a10
    d01 = Minv[0, 0] * a01 + Minv[1, 0] * a11
    d11 = Minv[0, 1] * a01 + Minv[1, 1] * a11
    wa = wparams[0]
    z0 = 0.0
    z1 = 0.0
    if stress_mode[0] and stress_mode[1]:
        det = d00 * d11 - d01 * d01
        z0 = wa * (d11 * err[0] - d01 * err[1]) / det
        z1 = wa * (-d01 * err[0] + d00 * err[1]) / det
    elif stress_mode[0]:
        z0 = wa * err[0] / d00
    elif stress_mode[1]:
        z1 = wa * err[1] / d11
    dex = Minv[0, 0] * z0 + Minv[0, 1] * z1
    dey = Minv[1, 0] * z0 + Minv[1, 1] * z1
    big = max(abs(0.5 * dex * W), abs(0.5 * dey * H))
    if big > wparams[1]:
        dex *= wparams[1] / big
        dey *= wparams[1] / big
    # inward travel of each wall for logarithmic strain increments: a constant-volume mode
    # (dex = -dey) keeps W H exactly
    hx = 0.5 * W * (1.0 - np.exp(-dex))
    hy = 0.5 * H * (1.0 - np.exp(-dey))
    dwall[0] = hx
    dwall[1] = -hx
    dwall[2] = hy
    dwall[3] = -hy
    return worst


# The boundary updates share one signature, (wall_force, wall_k, wall_pos, Minv,
# stress_mode, target, wparams, water, sigma, err, dwall) -> largest stress error [dyn/cm];
# the orchestrator picks one by its code (HOLD, WALLS, WALLS_UNDRAINED) for `iterate`.
HOLD, WALLS, WALLS_UNDRAINED = 0, 1, 2

@njit(cache=True)
def boundary_hold(wall_force, wall_k, wall_pos, Minv, stress_mode, target, wparams, water,
                  sigma, err, dwall):
    """No boundary update: boundary discs stay where the step's increment put them."""
    for k in range(dwall.shape[0]):
        dwall[k] = 0.0
    return 0.0


@njit(cache=True)
def boundary_step(wall_force, wall_k, wall_pos, Minv, stress_mode, target, wparams, water,
                  sigma, err, dwall):
    """Stress control of a dry specimen: the walls move by the boundary's own contact
    stiffness. wparams = (wall_alpha, wall_step_max [cm], kn_wall [dyn/cm]); `water` is
    not used."""
    boundary_stresses(wall_force, wall_pos, sigma)
    Dx, Dy = wall_axis_stiffness(wall_k, wall_pos, wparams[2])
    return mode_update(sigma, Dx, 0.0, Dy, wall_pos, Minv, stress_mode, target, wparams, err,
                       dwall)


@njit(cache=True)
def pore_pressure(wall_pos, water):
    """Undrained pore pressure u = Kw ln(V_ref / V) [dyn/cm^2], the integral of
    du = -Kw dV / V_void (no seepage) over the void area V = W H - A_solid [cm^2].

    water = (Kw [dyn/cm^2], A_solid [cm^2], V_ref [cm^2] the void area where u = 0).
    """
    V = (wall_pos[1] - wall_pos[0]) * (wall_pos[3] - wall_pos[2]) - water[1]
    return water[0] * np.log(water[2] / V), V


@njit(cache=True)
def boundary_step_undrained(wall_force, wall_k, wall_pos, Minv, stress_mode, target, wparams,
                            water, sigma, err, dwall):
    """Stress control of an undrained specimen: targets are TOTAL stresses, effective stress
    from the walls plus the pore pressure u (both axes); the water's stiffness Kw / n
    (n the porosity) couples both axes, dsigma_x = dsigma_y = du = (Kw / n) deps_v, and enters
    the 2x2 update in both rows (NOTES.md: ignoring it overshoots by far). Writes u into
    water[3]."""
    boundary_stresses(wall_force, wall_pos, sigma)
    u, V = pore_pressure(wall_pos, water)
    water[3] = u
    Dx, Dy = wall_axis_stiffness(wall_k, wall_pos, wparams[2])
    A = (wall_pos[1] - wall_pos[0]) * (wall_pos[3] - wall_pos[2])
    Kn = water[0] * A / V  # Kw / porosity
    sigma[0] += u
    sigma[1] += u
    return mode_update(sigma, Dx + Kn, Kn, Dy + Kn, wall_pos, Minv, stress_mode, target,
                       wparams, err, dwall)


@njit(cache=True)
def boundary_update(kind, wall_force, wall_k, wall_pos, Minv, stress_mode, target, wparams,
                    water, sigma, err, dwall):
    """The boundary kernel the orchestrator chose for this step (`kind`).

    NOTE: numba's cache does not keep functions that take other jitted functions as
    arguments across processes (each process recompiles them), so the choice is an integer
    code and this is the only place that branches on it.
    """
    if kind == WALLS:
        return boundary_step(wall_force, wall_k, wall_pos, Minv, stress_mode, target, wparams,
                             water, sigma, err, dwall)
    if kind == WALLS_UNDRAINED:
        return boundary_step_undrained(wall_force, wall_k, wall_pos, Minv, stress_mode,
                                       target, wparams, water, sigma, err, dwall)
    return boundary_hold(wall_force, wall_k, wall_pos, Minv, stress_mode, target, wparams,
                         water, sigma, err, dwall)


@njit(cache=True)
def move_and_update(x, w, r, dX, dwall, wall_pos, pi, pj, n_pairs, nx, ny, delta, fn, ft,
                    law, acc, du_t):
    """Move all grains and walls, then update every contact force from the motion of both
    elements (Eq. 21 for the tangential part) and apply no tension and the Coulomb cap.

    du_t = (dx_i - dx_j).t + r_i dw_i + r_j dw_j with t of the contact before the move;
    wall motion is along the wall's normal and adds nothing to du_t. `acc` accumulates per
    pair the Coulomb slip, the energy dissipated (cap * slip; p_t^2 / 2 kt when an opening
    contact drops its tangential force) and du_t while in contact (columns SLIP, DISSIP,
    UT); `du_t` is a work buffer.
    """
    N = x.shape[0]
    for k in range(dwall.shape[0]):
        wall_pos[k] += dwall[k]
    for c in range(n_pairs):
        i = pi[c]
        j = pj[c]
        tx = -ny[c]
        ty = nx[c]
        du = dX[i, 0] * tx + dX[i, 1] * ty + dX[i, 2]
        if j < N:
            du += -dX[j, 0] * tx - dX[j, 1] * ty + dX[j, 2]
        du_t[c] = du
        if delta[c] > 0.0:
            acc[c, UT] += du
    for a in range(N):
        x[a, 0] += dX[a, 0]
        x[a, 1] += dX[a, 1]
        w[a] += dX[a, 2] / r[a]
    pair_geometry(x, r, wall_pos, pi, pj, n_pairs, nx, ny, delta)
    for c in range(n_pairs):
        row = law[contact_class(pj[c], N)]
        pn, pt, s = apply_law(delta[c], du_t[c], ft[c], row)
        if delta[c] <= 0.0 and ft[c] != 0.0 and row[1] > 0.0:
            acc[c, DISSIP] += 0.5 * ft[c] * ft[c] / row[1]
        acc[c, SLIP] += abs(s)
        acc[c, DISSIP] += abs(pt) * abs(s)
        fn[c] = pn
        ft[c] = pt


@njit(cache=True)
def residuals(body, kinematic, pi, pj, n_pairs, nx, ny, delta, fn, ft, law,
              F, S, nc, last_c, wall_force, wall_k):
    """Assemble F and S; return (max F^t F over free grains, the worst grain, all finite)."""
    assemble(body, pi, pj, n_pairs, nx, ny, delta, fn, ft, law,
             F, S, nc, last_c, wall_force, wall_k)
    N = F.shape[0]
    worst = -1
    fmax = 0.0
    finite = True
    for a in range(N):
        if kinematic[a]:
            continue
        f2 = F[a, 0] * F[a, 0] + F[a, 1] * F[a, 1] + F[a, 2] * F[a, 2]
        if not np.isfinite(f2):
            finite = False
        if f2 > fmax or worst < 0:
            fmax = f2
            worst = a
    return fmax, worst, finite


@njit(cache=True)
def release_and_move(x, w, r, body, kinematic, pi, pj, n_pairs, nx, ny, delta, fn, ft, acc,
                     du_t, law, wall_pos, params, x_ref, wall_ref, half_skin,
                     F, S, nc, last_c, dX, dX_prev, dwall, cases):
    """Release all grains, move grains and walls, update contact forces.

    Returns (status, back, moved): status NEEDS_REBUILD when some element moved more than
    half the neighbour skin since the pair list was built, else BLOCK_DONE (go on); back is
    sum |dX_k + dX_k-1| / sum |dX_k| over the grains with two or more contacts, small when
    the release goes back and forth (`dX_prev` keeps the last moves); moved is sum |dX_k|
    over all grains, the signature in which a limit cycle repeats.
    """
    N = x.shape[0]
    release(F, S, nc, last_c, body, kinematic, pi, nx, ny, pj, law, params, dX, ft, acc, cases)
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
    move_and_update(x, w, r, dX, dwall, wall_pos, pi, pj, n_pairs, nx, ny, delta, fn, ft,
                    law, acc, du_t)
    # neighbour-list validity: relative approach bounded by the sum of displacements
    dmax2 = 0.0
    for a in range(N):
        ddx = x[a, 0] - x_ref[a, 0]
        ddy = x[a, 1] - x_ref[a, 1]
        dmax2 = max(dmax2, ddx * ddx + ddy * ddy)
    dmax = np.sqrt(dmax2)
    wmax = 0.0
    for k in range(wall_pos.shape[0]):
        wmax = max(wmax, abs(wall_pos[k] - wall_ref[k]))
    if dmax > half_skin or dmax + wmax > 2.0 * half_skin:
        return NEEDS_REBUILD, back, moved
    return BLOCK_DONE, back, moved


@njit(cache=True)
def _same(a, b):
    return abs(a - b) <= PERIOD_TOL * max(abs(a), abs(b))


@njit(cache=True)
def iterate(boundary, x, w, r, body, kinematic, pi, pj, n_pairs, nx, ny, delta, fn, ft, acc,
            du_t, law, wall_pos, Minv, stress_mode, target, wparams, water, params, a2,
            stress_tol, max_iter, x_ref, wall_ref, half_skin,
            F, S, nc, last_c, wall_force, wall_k, dX, dX_prev, dwall, sigma, err, cases, info):
    """Up to `max_iter` Jacobi iterations of one loading step (paper Fig. 1 loop).

    Each iteration: F and S of all grains from the last positions; stop if every free
    grain has F^t F <= a2 (Eq. 15) and every stress-controlled mode is within `stress_tol`;
    otherwise release all grains, update the boundary with the kernel whose code is
    `boundary` (HOLD, WALLS, WALLS_UNDRAINED: `boundary_update`), move, update contact
    forces. Returns a status (CONVERGED, NEEDS_REBUILD, BLOCK_DONE, NOT_FINITE, CYCLE) and
    writes info = (iterations done, max F^t F, worst grain, stress error).

    CYCLE: contacts that open and close in turn can lock the release into a two-cycle that
    no number of iterations resolves (seen at alpha = 0.75): the supported grains' moves
    have nearly undone the previous ones (`back` < CYCLE_RATIO) in CYCLE_RUN successive
    iterations. A steady creep gives back near 2, a decaying oscillation of factor -l gives
    (1 - l) / l. Longer limit cycles (period 4 seen in a liquefied specimen: a contact
    opening and closing every other pair of iterations) do not show in `back`; they are
    caught exactly: the total move sum |dX| and the residual max F^t F repeat with a period
    p in 2..PERIOD_MAX (and not with period 1, which a grain falling freely would give)
    in CYCLE_RUN successive iterations. The caller then lowers alpha for the rest of the
    step (see GEMSolver). `dX_prev` is a work buffer.
    """
    for a in range(dX_prev.shape[0]):
        for m in range(3):
            dX_prev[a, m] = 0.0
    it = 0
    run = 0
    hist_m = np.zeros(PERIOD_MAX + 1)
    hist_f = np.zeros(PERIOD_MAX + 1)
    runs = np.zeros(PERIOD_MAX + 1, np.int64)
    while True:
        fmax, worst, finite = residuals(body, kinematic, pi, pj, n_pairs, nx, ny, delta, fn,
                                        ft, law, F, S, nc, last_c, wall_force, wall_k)
        serr = boundary_update(boundary, wall_force, wall_k, wall_pos, Minv, stress_mode,
                               target, wparams, water, sigma, err, dwall)
        info[0] = it
        info[1] = fmax
        info[2] = worst
        info[3] = serr
        if not finite or not np.isfinite(serr):
            return NOT_FINITE
        if fmax <= a2 and serr <= stress_tol:
            return CONVERGED
        if it >= max_iter:
            return BLOCK_DONE
        status, back, moved = release_and_move(x, w, r, body, kinematic, pi, pj, n_pairs, nx,
                                               ny, delta, fn, ft, acc, du_t, law, wall_pos,
                                               params, x_ref, wall_ref, half_skin, F, S, nc,
                                               last_c, dX, dX_prev, dwall, cases)
        run = run + 1 if back < CYCLE_RATIO else 0
        if run >= CYCLE_RUN:
            info[0] = it + 1
            return CYCLE
        # exact limit cycles: compare with the values p iterations back (ring buffer)
        if it >= 1 and not (_same(moved, hist_m[(it - 1) % (PERIOD_MAX + 1)]) and
                            _same(fmax, hist_f[(it - 1) % (PERIOD_MAX + 1)])):
            for p in range(2, PERIOD_MAX + 1):
                if it >= p and _same(moved, hist_m[(it - p) % (PERIOD_MAX + 1)]) and \
                        _same(fmax, hist_f[(it - p) % (PERIOD_MAX + 1)]):
                    runs[p] += 1
                    if runs[p] >= CYCLE_RUN:
                        info[0] = it + 1
                        return CYCLE
                else:
                    runs[p] = 0
        else:
            for p in range(PERIOD_MAX + 1):
                runs[p] = 0
        hist_m[it % (PERIOD_MAX + 1)] = moved
        hist_f[it % (PERIOD_MAX + 1)] = fmax
        it += 1
        info[0] = it
        if status != BLOCK_DONE:
            return status
