"""Contact kernels shared by GEM and the DEM reference: detection, geometry, force law.

Flat float64 arrays, preallocated outputs, no Python objects. Geometry (which pairs, n,
overlap), parameters (the `law` table) and the force law are three separate pieces.

Pair encoding: a pair (i, j) with 0 <= i < j < N is two discs; j >= N is disc i against
straight wall j - N. Walls are, in this order, left, right, bottom, top; `wall_pos` holds
their inside-face coordinates [x_left, x_right, y_bottom, y_top] [cm].

Law table (`granular.contact.law`): `law[k] = (kn, kt, tan_phi, c)` for contact class k,
class 0 disc-disc, class 1 disc-wall; kn, kt [dyn/cm], c [dyn]; its columns KN, KT,
TAN_PHI, COHESION.

Sign conventions (shared/paper/NOTES.md): n points from disc i's centre to the contact
point, t = (-n_y, n_x); the stored forces are p_n = -p.n and p_t = -p.t for the force p
on disc i, so a compressive normal force is positive.
"""
import numpy as np
from numba import njit

from granular.contact.law import COHESION, DISC_DISC, DISC_WALL, KN, KT, TAN_PHI

# columns of a pair's per-step accumulator `acc` (pairs, 3)
SLIP = 0     # Coulomb slip |du_t| removed by the cap [cm]
DISSIP = 1   # energy dissipated at the contact: cap * slip, plus p_t^2 / 2 kt released when
             # the tangential force is dropped (the contact opens, case c) [dyn cm]
UT = 2       # tangential relative displacement while in contact, Eq. 21 summed [cm]

# inward-facing geometry of the four walls: outward normal seen from a disc (the disc's n)
WALL_NX = np.array([-1.0, 1.0, 0.0, 0.0])
WALL_NY = np.array([0.0, 0.0, -1.0, 1.0])


@njit(cache=True, error_model="numpy")
def find_pairs(x, r, skin, wall_pos, n_walls, out_i, out_j, period):
    """Candidate pairs closer than r_i + r_j + skin (discs) or r_i + skin (walls).

    period: (Lx, Ly, tilt) of a periodic cell whose lower-left corner is (wall_pos[0],
    wall_pos[2]), cell vectors a1 = (Lx, 0) and a2 = (tilt, Ly) (`nearest_image`), or
    zeros: discs then meet their nearest images (positions are never wrapped; the cell
    must be at least 3 (2 r_max + skin) wide across each pair of its sides).

    A cell list on the discs' bounding box, cost linear in N. Writes at most
    `len(out_i)` pairs and returns the number found: a count above the capacity is the
    overflow signal, and the caller grows the arrays and calls again.

    Parameters
    ----------
    x : (N, 2) centres [cm]
    r : (N,) radii [cm]
    skin : extra search distance [cm]
    wall_pos : (4,) wall inside faces [cm]
    n_walls : 4 for the four-wall box, 0 for none
    out_i, out_j : (capacity,) int64 outputs, pair members (j >= N for walls)
    """
    N = x.shape[0]
    cap = out_i.shape[0]
    count = 0
    if N == 0:
        return 0
    if period[0] > 0.0:
        return _find_pairs_periodic(x, r, skin, wall_pos, out_i, out_j, period)
    rmax = 0.0
    xmin = x[0, 0]
    xmax = x[0, 0]
    ymin = x[0, 1]
    ymax = x[0, 1]
    for a in range(N):
        if r[a] > rmax:
            rmax = r[a]
        xmin = min(xmin, x[a, 0])
        xmax = max(xmax, x[a, 0])
        ymin = min(ymin, x[a, 1])
        ymax = max(ymax, x[a, 1])
    h = 2.0 * rmax + skin
    nx = int((xmax - xmin) / h) + 1
    ny = int((ymax - ymin) / h) + 1
    # bound the grid for scattered inputs; a coarser grid is still correct
    while nx * ny > 4 * N + 16:
        h *= 2.0
        nx = int((xmax - xmin) / h) + 1
        ny = int((ymax - ymin) / h) + 1
    head = -np.ones(nx * ny, dtype=np.int64)
    nxt = -np.ones(N, dtype=np.int64)
    cell = np.empty(N, dtype=np.int64)
    for a in range(N - 1, -1, -1):
        cx = int((x[a, 0] - xmin) / h)
        cy = int((x[a, 1] - ymin) / h)
        c = cy * nx + cx
        cell[a] = c
        nxt[a] = head[c]
        head[c] = a
    for a in range(N):
        cx = cell[a] % nx
        cy = cell[a] // nx
        for dy in range(-1, 2):
            yy = cy + dy
            if yy < 0 or yy >= ny:
                continue
            for dx in range(-1, 2):
                xx = cx + dx
                if xx < 0 or xx >= nx:
                    continue
                b = head[yy * nx + xx]
                while b >= 0:
                    if b > a:
                        ddx = x[b, 0] - x[a, 0]
                        ddy = x[b, 1] - x[a, 1]
                        lim = r[a] + r[b] + skin
                        if ddx * ddx + ddy * ddy < lim * lim:
                            if count < cap:
                                out_i[count] = a
                                out_j[count] = b
                            count += 1
                    b = nxt[b]
        for k in range(n_walls):
            d = wall_gap(x[a, 0], x[a, 1], wall_pos, k)
            if d < r[a] + skin:
                if count < cap:
                    out_i[count] = a
                    out_j[count] = N + k
                count += 1
    return count


@njit(cache=True, error_model="numpy")
def _find_pairs_periodic(x, r, skin, wall_pos, out_i, out_j, period):
    """find_pairs in a periodic cell: a grid over the cell in reduced coordinates
    (s1 along a1, s2 along a2), wrapped. A grid cell is at least 2 r_max + skin wide
    across each pair of its sides (the cell's widths: Ly across a1, Lx Ly / |a2| across
    a2), so every pair within reach is in neighbouring grid cells."""
    N = x.shape[0]
    cap = out_i.shape[0]
    Lx = period[0]
    Ly = period[1]
    T = period[2]
    rmax = 0.0
    for a in range(N):
        rmax = max(rmax, r[a])
    h = 2.0 * rmax + skin
    nx = max(1, int(Lx * Ly / np.sqrt(Ly * Ly + T * T) / h))
    ny = max(1, int(Ly / h))
    if nx < 3 or ny < 3:  # too few cells to wrap without double counting: one cell
        nx = 1
        ny = 1
    head = -np.ones(nx * ny, dtype=np.int64)
    nxt = -np.ones(N, dtype=np.int64)
    cell = np.empty(N, dtype=np.int64)
    for a in range(N - 1, -1, -1):
        s2 = (x[a, 1] - wall_pos[2]) / Ly
        s1 = (x[a, 0] - wall_pos[0] - T * s2) / Lx
        s1 -= np.floor(s1)
        s2 -= np.floor(s2)
        cx = min(int(s1 * nx), nx - 1)
        cy = min(int(s2 * ny), ny - 1)
        c = cy * nx + cx
        cell[a] = c
        nxt[a] = head[c]
        head[c] = a
    span = 1 if nx >= 3 else 0
    count = 0
    for a in range(N):
        cx = cell[a] % nx
        cy = cell[a] // nx
        for dy in range(-span, span + 1):
            yy = (cy + dy) % ny
            for dx in range(-span, span + 1):
                xx = (cx + dx) % nx
                b = head[yy * nx + xx]
                while b >= 0:
                    if b > a:
                        ddx, ddy = nearest_image(x[b, 0] - x[a, 0], x[b, 1] - x[a, 1], Lx, Ly,
                                                 T)
                        lim = r[a] + r[b] + skin
                        if ddx * ddx + ddy * ddy < lim * lim:
                            if count < cap:
                                out_i[count] = a
                                out_j[count] = b
                            count += 1
                    b = nxt[b]
    return count


@njit(cache=True, error_model="numpy")
def nearest_image(dx, dy, Lx, Ly, T):
    """The nearest image (dx, dy) of a separation in a periodic cell with cell vectors
    a1 = (Lx, 0) and a2 = (T, Ly) (Lees-Edwards form; T = 0 a rectangular box): first
    along a2 (the image rows), then along a1. The same numbers for every separation
    already nearest (all pairs in a list are): the floors are taken only where an image
    is needed (taken for every pair they cost a quarter of the DEM's time step).
    NOTE: exact for a tilt |T| <= Lx / 2 and separations under half the cell's widths,
    which the cell keeps (`cell_affine_move` remaps the tilt, granular.state's check of
    the packing the widths)."""
    if abs(dy) >= 0.5 * Ly:
        k = np.floor(dy / Ly + 0.5)
        dy -= k * Ly
        dx -= k * T
    if abs(dx) >= 0.5 * Lx:
        dx -= Lx * np.floor(dx / Lx + 0.5)
    return dx, dy


@njit(cache=True, error_model="numpy")
def wall_gap(px, py, wall_pos, k):
    """Distance [cm] from a point to the inside face of wall k (positive inside the box)."""
    if k == 0:
        return px - wall_pos[0]
    elif k == 1:
        return wall_pos[1] - px
    elif k == 2:
        return py - wall_pos[2]
    return wall_pos[3] - py


@njit(cache=True, error_model="numpy")
def pair_geometry(x, r, wall_pos, pi, pj, n_pairs, nx, ny, delta, period):
    """Contact normal n (from disc i to the contact) and overlap delta [cm] of every pair.

    delta > 0 means the two elements overlap (are in contact); the branch length of a disc
    pair is r_i + r_j - delta. period: (Lx, Ly, tilt) of a periodic cell (nearest
    images, `nearest_image`), or zeros.
    """
    N = x.shape[0]
    for c in range(n_pairs):
        i = pi[c]
        j = pj[c]
        if j < N:
            nx[c], ny[c], delta[c] = disc_geometry(x[i, 0], x[i, 1], x[j, 0], x[j, 1], r[i],
                                                   r[j], period[0], period[1], period[2])
        else:
            k = j - N
            nx[c], ny[c], delta[c] = wall_geometry(x[i, 0], x[i, 1], r[i], wall_pos[k], k)


# Per-pair pieces on scalars: numba calls functions that take arrays at a cost (about 15
# times a plain loop here), scalars for free, so every pass over the pairs (GEM's, the
# DEM's fused one) is built from these.

@njit(cache=True, error_model="numpy")
def disc_geometry(xi, yi, xj, yj, ri, rj, Lx, Ly, T):
    """(n_x, n_y, delta) of two discs; Lx > 0: a periodic cell (Lx, Ly, tilt T), the
    nearest image (`nearest_image`)."""
    dx = xj - xi
    dy = yj - yi
    if Lx > 0.0:
        dx, dy = nearest_image(dx, dy, Lx, Ly, T)
    d = np.sqrt(dx * dx + dy * dy)
    if d > 0.0:
        return dx / d, dy / d, ri + rj - d
    return 1.0, 0.0, ri + rj - d  # coincident centres: any direction (refused on input)


@njit(cache=True, error_model="numpy")
def wall_geometry(px, py, ri, face, k):
    """(n_x, n_y, delta) of a disc against wall k whose inside face is at `face`."""
    if k == 0:
        gap = px - face
    elif k == 1:
        gap = face - px
    elif k == 2:
        gap = py - face
    else:
        gap = face - py
    return WALL_NX[k], WALL_NY[k], ri - gap


@njit(cache=True, error_model="numpy")
def tangential_increment(dxi, dyi, dri, dxj, dyj, drj, nx, ny):
    """du_t = (dx_i - dx_j).t + r_i dw_i + r_j dw_j, t = (-n_y, n_x) (Eq. 21); zeros for
    j when j is a wall."""
    return (dxi * -ny + dyi * nx + dri) + (-dxj * -ny - dyj * nx + drj)


@njit(cache=True, error_model="numpy")
def contact_update(delta, du_t, ft, kn, kt, tan_phi, coh):
    """The law after a move: (p_n, p_t, slip, opening energy). The opening energy is
    p_t^2 / 2 kt of a contact that opens with a tangential force (it is dropped), for the
    dissipation bookkeeping; slip as in `apply_law`."""
    pn, pt, slip = apply_law(delta, du_t, ft, kn, kt, tan_phi, coh)
    opening = 0.0
    if delta <= 0.0 and ft != 0.0 and kt > 0.0:
        opening = 0.5 * ft * ft / kt
    return pn, pt, slip, opening


@njit(cache=True, error_model="numpy")
def contact_class(j, N):
    """Law-table row of a pair: DISC_DISC (0) or DISC_WALL (1)."""
    return DISC_WALL if j >= N else DISC_DISC


@njit(cache=True, error_model="numpy")
def apply_law(delta, du_t, ft, kn, kt, tan_phi, coh):
    """Linear spring law for one contact (its law-table row: kn, kt, tan_phi, coh); returns
    (p_n, p_t, slip).

    p_n = kn * delta (Cundall-Strack total form) and p_t += kt * du_t (incremental, with
    history), then no tension (delta <= 0 opens the contact: p_n = p_t = 0, paper Eq. 14
    lead-in, where "tangential component p_n" is a misprint for the normal one) and the
    Coulomb cap |p_t| <= p_n tan(phi) + c (Eq. 14). `slip` is the part of kt*du_t the cap
    removed, divided by kt [cm] (0 when kt = 0), for dissipation bookkeeping.

    NOTE: open point "normal force total or incremental" settled as total, kn * overlap;
    for a linear spring that starts at first touch both agree.
    """
    if delta <= 0.0:
        return 0.0, 0.0, 0.0
    pn = kn * delta
    trial = ft + kt * du_t
    cap = pn * tan_phi + coh
    pt = trial
    if pt > cap:
        pt = cap
    elif pt < -cap:
        pt = -cap
    slip = 0.0
    if kt > 0.0:
        slip = (trial - pt) / kt
    return pn, pt, slip


@njit(cache=True, error_model="numpy")
def reset_forces(delta, pj, n_pairs, N, law, fn, ft):
    """Normal forces from the overlaps, and the law's limits on the kept tangential forces.

    Used after a pair list is rebuilt or a law changes (e.g. the preparation friction
    gives way to the test friction): p_n = kn * delta, open pairs lose p_t, and p_t is
    capped by the (new) Coulomb limit.
    """
    for c in range(n_pairs):
        k = contact_class(pj[c], N)
        pn, pt, s = apply_law(delta[c], 0.0, ft[c], law[k, KN], law[k, KT], law[k, TAN_PHI],
                              law[k, COHESION])
        fn[c] = pn
        ft[c] = pt


@njit(cache=True, error_model="numpy")
def move_and_update(g, c, dX, dwall, wall_pos, period, energy=True):
    """Move all grains `g` (granular.arrays.Grains) by dX (N, 3) and the walls wall_pos
    (4,) by dwall (4,), then update every contact of `c` (granular.arrays.Contacts) from
    the motion of both elements (Eq. 21 for the tangential part) and apply no tension and
    the Coulomb cap; period (Lx, Ly, tilt) of a periodic box or cell, zeros for none.

    du_t = (dx_i - dx_j).t + r_i dw_i + r_j dw_j with t of the contact before the move;
    wall motion is along the wall's normal and adds nothing to du_t. `acc` accumulates per
    pair the Coulomb slip, the energy dissipated (cap * slip; p_t^2 / 2 kt when an opening
    contact drops its tangential force) and du_t while in contact (columns SLIP, DISSIP,
    UT); `du_t` keeps each pair's du_t of this move. energy = False (a scene without
    [output] energy) leaves both untouched. One pass over the pairs, after the grains have
    moved: each pair's du_t uses its normal from before the move.
    """
    x, w, r = g.x, g.w, g.r
    pi, pj, n_pairs, nx, ny, delta = c.i, c.j, c.n, c.nx, c.ny, c.delta
    fn, ft, law, acc, du_t = c.fn, c.ft, c.law, c.acc, c.du
    N = x.shape[0]
    move_inplace(x, w, r, dX, dwall, wall_pos)
    for q in range(n_pairs):
        i = pi[q]
        j = pj[q]
        if j < N:
            du = tangential_increment(dX[i, 0], dX[i, 1], dX[i, 2], dX[j, 0], dX[j, 1],
                                      dX[j, 2], nx[q], ny[q])
            gx, gy, d = disc_geometry(x[i, 0], x[i, 1], x[j, 0], x[j, 1], r[i], r[j],
                                      period[0], period[1], period[2])
            k = 0
        else:
            du = tangential_increment(dX[i, 0], dX[i, 1], dX[i, 2], 0.0, 0.0, 0.0, nx[q],
                                      ny[q])
            gx, gy, d = wall_geometry(x[i, 0], x[i, 1], r[i], wall_pos[j - N], j - N)
            k = 1
        if energy:
            du_t[q] = du
            if delta[q] > 0.0:
                acc[q, UT] += du
        nx[q] = gx
        ny[q] = gy
        delta[q] = d
        pn, pt, s, opening = contact_update(d, du, ft[q], law[k, KN], law[k, KT], law[k, TAN_PHI],
                                            law[k, COHESION])
        if energy and (s != 0.0 or opening != 0.0):  # adding zeros changes nothing
            acc[q, DISSIP] += opening
            acc[q, SLIP] += abs(s)
            acc[q, DISSIP] += abs(pt) * abs(s)
        fn[q] = pn
        ft[q] = pt


@njit(cache=True, error_model="numpy")
def cell_affine_move(x, r, c, wall_pos, period, F, energy=True):
    """Deform a periodic cell by F (2, 2), the deformation gradient of an increment (upper
    triangular: F[1, 0] = 0, the Lees-Edwards form the cell keeps), about its lower-left
    corner (wall_pos[0], wall_pos[2]), every grain with it (x -> o + F (x - o), rotations
    kept), and update every contact (`Contacts` c) from that motion as `move_and_update`
    does from any other.

    The relative displacement of j's nearest image against i is (F - I) l for the branch
    l from i to that image, the same for a pair across the cell's edge as for one inside
    it. The cell becomes a1 = F a1, a2 = F a2: period (Lx, Ly, tilt) and the faces
    wall_pos[1] = o_x + Lx, wall_pos[3] = o_y + Ly are updated, and the tilt is brought
    back into [-Lx / 2, Lx / 2] by a2 -> a2 - round(tilt / Lx) a1 (the same lattice of
    images). energy = False: no accumulators, as in `move_and_update`.
    """
    N = x.shape[0]
    ox = wall_pos[0]
    oy = wall_pos[2]
    Lx = period[0]
    Ly = period[1]
    T = period[2]
    g00 = F[0, 0] - 1.0
    g01 = F[0, 1]
    g10 = F[1, 0]
    g11 = F[1, 1] - 1.0
    du = np.empty(c.n)
    for k in range(c.n):  # the branches before the move
        i = c.i[k]
        j = c.j[k]
        lx, ly = nearest_image(x[j, 0] - x[i, 0], x[j, 1] - x[i, 1], Lx, Ly, T)
        du[k] = tangential_increment(0.0, 0.0, 0.0, g00 * lx + g01 * ly, g10 * lx + g11 * ly,
                                     0.0, c.nx[k], c.ny[k])
    for a in range(N):
        px = x[a, 0] - ox
        py = x[a, 1] - oy
        x[a, 0] = ox + F[0, 0] * px + F[0, 1] * py
        x[a, 1] = oy + F[1, 0] * px + F[1, 1] * py
    Lx = F[0, 0] * Lx
    T = F[0, 0] * T + F[0, 1] * Ly
    Ly = F[1, 1] * Ly
    if abs(T) > 0.5 * Lx:
        T -= Lx * np.floor(T / Lx + 0.5)
    period[0] = Lx
    period[1] = Ly
    period[2] = T
    wall_pos[1] = ox + Lx
    wall_pos[3] = oy + Ly
    for k in range(c.n):
        i = c.i[k]
        j = c.j[k]
        gx, gy, d = disc_geometry(x[i, 0], x[i, 1], x[j, 0], x[j, 1], r[i], r[j], Lx, Ly, T)
        if energy:
            c.du[k] = du[k]
            if c.delta[k] > 0.0:
                c.acc[k, UT] += du[k]
        c.nx[k] = gx
        c.ny[k] = gy
        c.delta[k] = d
        pn, pt, s, opening = contact_update(d, du[k], c.ft[k], c.law[DISC_DISC, KN],
                                            c.law[DISC_DISC, KT], c.law[DISC_DISC, TAN_PHI],
                                            c.law[DISC_DISC, COHESION])
        if energy and (s != 0.0 or opening != 0.0):
            c.acc[k, DISSIP] += opening
            c.acc[k, SLIP] += abs(s)
            c.acc[k, DISSIP] += abs(pt) * abs(s)
        c.fn[k] = pn
        c.ft[k] = pt


@njit(cache=True, error_model="numpy")
def move_inplace(x, w, r, dX, dwall, wall_pos):
    """Grains by dX = (dx, dy, r dw), walls by dwall."""
    for k in range(dwall.shape[0]):
        wall_pos[k] += dwall[k]
    for a in range(x.shape[0]):
        x[a, 0] += dX[a, 0]
        x[a, 1] += dX[a, 1]
        w[a] += dX[a, 2] / r[a]


@njit(cache=True, error_model="numpy")
def list_outdated(x, x_ref, wall_pos, wall_ref, half_skin):
    """True when the pair list built at x_ref, wall_ref may miss a contact: some grain moved
    more than half the skin, or a grain and a wall together closed more than the skin
    (the relative approach is bounded by the sum of the displacements)."""
    dmax2 = 0.0
    for a in range(x.shape[0]):
        ddx = x[a, 0] - x_ref[a, 0]
        ddy = x[a, 1] - x_ref[a, 1]
        dmax2 = max(dmax2, ddx * ddx + ddy * ddy)
    return outdated(dmax2, wall_pos, wall_ref, half_skin)


@njit(cache=True, error_model="numpy")
def outdated(dmax2, wall_pos, wall_ref, half_skin):
    """`list_outdated` from the largest squared grain displacement since the list was built
    [cm^2], for a pass that has it already."""
    dmax = np.sqrt(dmax2)
    wmax = 0.0
    for k in range(wall_pos.shape[0]):
        wmax = max(wmax, abs(wall_pos[k] - wall_ref[k]))
    return dmax > half_skin or dmax + wmax > 2.0 * half_skin


@njit(cache=True, error_model="numpy")
def stiffness_triplets(pos, i, j, Bi, Bj, D, rows, cols, vals):
    """COO entries of K = sum_c B_c^T D_c B_c (granular.stiffness) in GEM's DOFs, for the
    grains with pos[g] >= 0 (their index in the matrix; -1: left out, with their coupling).

    i, j: (c,) contact members (j = -1: a wall); Bi, Bj: (c, 2, 3) the contact's relative
    displacement (d delta, du_t) per grain DOF; D: (c, 2, 2) its tangent [dyn/cm]. rows,
    cols, vals: outputs of length at least 36 c; returns the number written.
    """
    m = 0
    for c in range(i.shape[0]):
        for side_a in range(2):
            ga = i[c] if side_a == 0 else j[c]
            if ga < 0 or pos[ga] < 0:
                continue
            for side_b in range(2):
                gb = i[c] if side_b == 0 else j[c]
                if gb < 0 or pos[gb] < 0:
                    continue
                for r_ in range(3):
                    for s_ in range(3):
                        v = 0.0
                        for k in range(2):
                            ak = Bi[c, k, r_] if side_a == 0 else Bj[c, k, r_]
                            if ak == 0.0:
                                continue
                            for l in range(2):
                                bl = Bi[c, l, s_] if side_b == 0 else Bj[c, l, s_]
                                v += ak * D[c, k, l] * bl
                        rows[m] = 3 * pos[ga] + r_
                        cols[m] = 3 * pos[gb] + s_
                        vals[m] = v
                        m += 1
    return m
