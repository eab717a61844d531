"""Measurements of a state that every solver's record shares: stresses, fabric, coordination.

Plain numpy on the active pairs; called once per recorded step, not in hot loops.
Stresses are 2D [dyn/cm], compression positive, symmetric parts (xx, yy, xy).
"""
from __future__ import annotations

import math

import numpy as np

from granular.contact.kernels import WALL_NX, WALL_NY
from granular.state import State


def _pair_vectors(state: State):
    p = state.pairs
    a = p.active()
    i = p.i[a]
    j = p.j[a]
    nx, ny = p.nx[a], p.ny[a]
    tx, ty = -ny, nx
    gx = p.fn[a] * nx + p.ft[a] * tx  # g = p_n n + p_t t: minus the force on grain i
    gy = p.fn[a] * ny + p.ft[a] * ty
    return a, i, j, gx, gy


def _sym(txx, tyy, txy, tyx):
    return np.array([txx, tyy, 0.5 * (txy + tyx)])


def nearest_images(lx: np.ndarray, ly: np.ndarray, period: np.ndarray):
    """The nearest images of separations in a periodic cell (Lx, Ly, tilt), as the contact
    kernels take them (granular.contact.kernels.nearest_image): along a2 = (tilt, Ly)
    first, then along a1 = (Lx, 0)."""
    Lx, Ly, T = period[0], period[1], (period[2] if len(period) > 2 else 0.0)
    lx = np.array(lx, dtype=float)
    ly = np.array(ly, dtype=float)
    k = np.where(np.abs(ly) >= 0.5 * Ly, np.floor(ly / Ly + 0.5), 0.0)
    ly = ly - k * Ly
    lx = lx - k * T
    lx = lx - np.where(np.abs(lx) >= 0.5 * Lx, Lx * np.floor(lx / Lx + 0.5), 0.0)
    return lx, ly


def cell_outline(corner, period) -> np.ndarray:
    """(5, 2) the closed outline of a periodic cell [cm]: its lower-left corner o, then
    o + a1, o + a1 + a2, o + a2 and o again (a1 = (Lx, 0), a2 = (tilt, Ly))."""
    o = np.asarray(corner, float)
    a1 = np.array([period[0], 0.0])
    a2 = np.array([period[2], period[1]])
    return np.array([o, o + a1, o + a1 + a2, o + a2, o])


def contact_stress(state: State) -> np.ndarray:
    """Average stress over the contacts of all elements (Love-Weber) [dyn/cm].

    sigma = (1/A) sum_c g (x) l with g = p_n n + p_t t and l the branch vector from grain i
    to grain j (disc pairs, boundary discs included) or from grain i to its contact point on
    the wall (wall pairs). At equilibrium it equals the boundary stress of Eq. 19 up to the
    body-force term, see `body_force_stress`.
    """
    a, i, j, gx, gy = _pair_vectors(state)
    N = state.n
    disc = j < N
    lx = np.empty(len(a))
    ly = np.empty(len(a))
    jd = j[disc]
    lx[disc] = state.x[jd, 0] - state.x[i[disc], 0]
    ly[disc] = state.x[jd, 1] - state.x[i[disc], 1]
    if state.periodic:  # the nearest image, as the contact has it
        lx, ly = nearest_images(lx, ly, state.period)
    k = j[~disc] - N
    gap = state.r[i[~disc]] - state.pairs.delta[a][~disc]  # centre to wall face
    lx[~disc] = WALL_NX[k] * gap
    ly[~disc] = WALL_NY[k] * gap
    A = state.area()
    return _sym(np.sum(gx * lx), np.sum(gy * ly), np.sum(gx * ly), np.sum(gy * lx)) / A


def boundary_forces(state: State) -> np.ndarray:
    """Walls: (4,) normal force on each wall [dyn]; boundary discs: (N, 2) external force
    holding each one (minus the contact forces on it) [dyn], zero for free grains."""
    a, i, j, gx, gy = _pair_vectors(state)
    N = state.n
    if state.has_walls:
        f = np.zeros(4)
        wall = j >= N
        np.add.at(f, j[wall] - N, state.pairs.fn[a][wall])
        return f
    ext = np.zeros((N, 2))
    disc = j < N
    # the contact force on i is -g, on j +g; the external force balances them
    np.add.at(ext[:, 0], i[disc], gx[disc])
    np.add.at(ext[:, 1], i[disc], gy[disc])
    np.add.at(ext[:, 0], j[disc], -gx[disc])
    np.add.at(ext[:, 1], j[disc], -gy[disc])
    ext[~state.kinematic] = 0.0
    return ext


def boundary_stress(state: State) -> np.ndarray:
    """Stress from the boundary forces, Eq. 19: sigma_ij = -(1/A) sum_B f_(i x_j) [dyn/cm].

    f is the force a boundary element applies to the grains at x, measured from the
    boundary's centre. Walls apply it at the contact points on their faces; boundary discs at
    their centres, where f is their fixing force (the external force, paper "Boundary
    element"). The minus sign makes compression positive.
    NOTE: with body forces sum_B f != 0, so Eq. 19 depends on the origin; it is the
    boundary's centre, where the wall-box result is sigma_x = (F_left + F_right) / (2 H).
    """
    if state.periodic:  # no boundary: the stress of the periodic cell is its contacts'
        return contact_stress(state)
    a, i, j, gx, gy = _pair_vectors(state)
    N = state.n
    c0 = state.centre
    if state.has_walls:
        wall = j >= N
        k = j[wall] - N
        gap = state.r[i[wall]] - state.pairs.delta[a][wall]
        px = state.x[i[wall], 0] + WALL_NX[k] * gap - c0[0]
        py = state.x[i[wall], 1] + WALL_NY[k] * gap - c0[1]
        fx, fy = -gx[wall], -gy[wall]  # force on the grain, applied by the wall
    else:
        b = np.flatnonzero(state.kinematic)
        ext = boundary_forces(state)
        px = state.x[b, 0] - c0[0]
        py = state.x[b, 1] - c0[1]
        fx, fy = ext[b, 0], ext[b, 1]
    A = state.area()
    return -_sym(np.sum(fx * px), np.sum(fy * py), np.sum(fx * py), np.sum(fy * px)) / A


def body_force_stress(state: State) -> np.ndarray:
    """(1/A) sum_g b (x) (x_g - centre) over free grains [dyn/cm]: at equilibrium,
    boundary_stress = contact_stress + body_force_stress."""
    free = ~state.kinematic
    b = state.body[free]
    d = state.x[free] - state.centre
    A = state.area()
    return _sym(np.sum(b[:, 0] * d[:, 0]), np.sum(b[:, 1] * d[:, 1]),
                np.sum(b[:, 0] * d[:, 1]), np.sum(b[:, 1] * d[:, 0])) / A


def contacts_per_grain(i: np.ndarray, j: np.ndarray, n: int) -> np.ndarray:
    """(n,) how many of the contacts (i, j) each grain has: every contact counts for
    grain i, and for grain j when j is a grain (j < n; walls are n, n+1, ...)."""
    return np.bincount(i, minlength=n) + np.bincount(j[j < n], minlength=n)


def rattlers(state: State) -> np.ndarray:
    """(N,) bool: free grains with fewer than two force-carrying contacts, removed
    repeatedly (a grain left with one contact once its rattler neighbours go is a rattler).
    NOTE: the paper does not define rattlers; this is the usual 2D frictional definition."""
    p = state.pairs
    a = p.active()
    i, j = p.i[a], p.j[a]
    N = state.n
    free = ~state.kinematic
    rat = np.zeros(N, bool)
    while True:
        live = ~(rat[i] | (j < N) & rat[np.minimum(j, N - 1)])
        cnt = contacts_per_grain(i[live], j[live], N)
        new = free & ~rat & (cnt < 2)
        if not new.any():
            return rat
        rat |= new


def coordination(state: State, rat: np.ndarray) -> tuple[float, float]:
    """Mean coordination number of the free grains (contacts with walls and boundary
    discs counted), and the same over non-rattlers only."""
    p = state.pairs
    a = p.active()
    i, j = p.i[a], p.j[a]
    N = state.n
    cnt = contacts_per_grain(i, j, N)
    free = ~state.kinematic
    z = float(cnt[free].mean()) if free.any() else 0.0
    keep = free & ~rat
    live = ~(rat[i] | (j < N) & rat[np.minimum(j, N - 1)])
    cnt2 = contacts_per_grain(i[live], j[live], N)
    znr = float(cnt2[keep].mean()) if keep.any() else 0.0
    return z, znr


def fabric(state: State) -> np.ndarray:
    """Fabric tensor (1/Nc) sum n (x) n over force-carrying disc-disc contacts (xx, yy, xy)."""
    p = state.pairs
    a = p.active()
    d = a[p.j[a] < state.n]
    if d.size == 0:
        return np.zeros(3)
    nx, ny = p.nx[d], p.ny[d]
    return np.array([np.mean(nx * nx), np.mean(ny * ny), np.mean(nx * ny)])


def void_ratio(state: State) -> float:
    """e = (A - A_solid) / A_solid inside the boundary. With boundary discs, half of each
    boundary disc's area counts as inside the polygon through their centres (exact along
    straight runs of the frame, approximate at its corners)."""
    free = ~state.kinematic
    solid = math.pi * float(np.sum(state.r[free] ** 2))
    solid += 0.5 * math.pi * float(np.sum(state.r[state.kinematic] ** 2))
    A = state.area()
    return (A - solid) / solid


def residuals(state: State) -> np.ndarray:
    """(N, 3) fixing-force vectors F = sum_c T_c^t P_c - B (Eq. 5) recomputed from the
    stored pair forces, independently of any solver's own bookkeeping [dyn]."""
    a, i, j, gx, gy = _pair_vectors(state)
    N = state.n
    F = np.zeros((N, 3))
    F[:, :] = -state.body
    ft = state.pairs.ft[a]
    np.add.at(F[:, 0], i, gx)
    np.add.at(F[:, 1], i, gy)
    np.add.at(F[:, 2], i, ft)
    disc = j < N
    np.add.at(F[:, 0], j[disc], -gx[disc])
    np.add.at(F[:, 1], j[disc], -gy[disc])
    np.add.at(F[:, 2], j[disc], ft[disc])
    return F
