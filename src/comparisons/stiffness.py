"""The assembled global contact stiffness and the linear elastic solution of an increment.

For every touching contact c the relative displacement in its (n, t) frame is
(d delta, du_t) = B_i dX_i + B_j dX_j + g_c, with dX = (dx, dy, r dw) per grain (GEM's
DOFs), B_i = [[n_x, n_y, 0], [t_x, t_y, 1]], B_j = [[-n_x, -n_y, 0], [-t_x, -t_y, 1]] and
g_c the wall's own inward travel for a wall contact (walls do not rotate nor slide). The
contact force changes by D_c = diag(kn, kt) times that, and the grains' generalised
forces by -B^T of it, so that equilibrium of an increment reads

    K dX = -sum_c B_i^T D_c g_c,    K = sum_c B_c^T D_c B_c  (sparse, symmetric).

This is the stiffness of the current contact network with no sliding (contacts without
Coulomb strength, such as frictionless walls, carry no tangential stiffness), no
separation and no change of geometry: the answer in the elastic regime that GEM and the
DEM must both reach where the stiffness determines it (tests/test_comparisons_elastic.py:
within 1.5e-5 on a square lattice). Rattlers carry nothing and are left out. Random
packings have soft modes (barely touching contacts, counter-rotations against
frictionless walls) along which K nearly vanishes; there the solvers' displacements are
not determined by K and differ, while their stresses agree.

    >>> from comparisons.stiffness import elastic_increment            # doctest: +SKIP
    >>> dX, dsigma = elastic_increment(state, law, d_eps=(0.0, 1e-5))
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from granular.analysis import contacts_per_grain
from granular.contact.kernels import WALL_NX, WALL_NY
from granular.state import State, boundary_increment

__all__ = ["global_stiffness", "grain_stiffness", "elastic_increment"]


def _blocks(state: State, law, a=None, slide_free=True):
    """Per touching contact (or the pairs `a`): i, j (or -1 for a wall), B_i (2, 3),
    B_j (2, 3), D (2,). slide_free: contacts without Coulomb strength get kt = 0."""
    p = state.pairs
    a = p.active() if a is None else a
    N = state.n
    i, j = p.i[a], p.j[a]
    nx, ny = p.nx[a], p.ny[a]
    wall = j >= N
    cls = wall.astype(int)
    kn, kt = law[cls, 0], law[cls, 1]
    # a contact with no Coulomb strength (tan phi = c = 0, e.g. the paper's frictionless
    # walls) slides at any tangential load: no tangential stiffness
    if slide_free:
        kt = np.where((law[cls, 2] == 0.0) & (law[cls, 3] == 0.0), 0.0, kt)
    Bi = np.zeros((len(a), 2, 3))
    Bi[:, 0, 0], Bi[:, 0, 1] = nx, ny
    Bi[:, 1, 0], Bi[:, 1, 1], Bi[:, 1, 2] = -ny, nx, 1.0
    Bj = np.zeros_like(Bi)
    Bj[:, 0, 0], Bj[:, 0, 1] = -nx, -ny
    Bj[:, 1, 0], Bj[:, 1, 1], Bj[:, 1, 2] = ny, -nx, 1.0
    return a, i, np.where(wall, -1, j), Bi, Bj, np.stack([kn, kt], axis=1), wall


def global_stiffness(state: State, law, a=None) -> sp.csr_matrix:
    """K (3N x 3N, sparse) of the touching contacts (or of the pairs `a`), in GEM's DOFs
    (dx, dy, r dw)."""
    N = state.n
    _, i, j, Bi, Bj, D, wall = _blocks(state, law, a)
    rows, cols, vals = [], [], []

    def add(gi, gj, A, Dc, C):
        # block sum_c A_c^T D_c C_c between grains gi and gj
        blk = np.einsum("cki,ck,ckj->cij", A, Dc, C)
        r = (3 * gi[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2)
        s = (3 * gj[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1)
        rows.append(r.ravel())
        cols.append(s.ravel())
        vals.append(blk.ravel())
    add(i, i, Bi, D, Bi)
    disc = ~wall
    if disc.any():
        add(i[disc], j[disc], Bi[disc], D[disc], Bj[disc])
        add(j[disc], i[disc], Bj[disc], D[disc], Bi[disc])
        add(j[disc], j[disc], Bj[disc], D[disc], Bj[disc])
    K = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(3 * N, 3 * N))
    return K.tocsr()


def grain_stiffness(state: State, law) -> np.ndarray:
    """(N, 3, 3) each grain's own contact stiffness matrix S = sum_c T_c^t S_c T_c (Eq. 7),
    the diagonal blocks of the global stiffness with kt on every touching contact, as GEM
    assembles it (frictionless walls included: gem.kernels.assemble's NOTE)."""
    N = state.n
    _, i, j, Bi, Bj, D, wall = _blocks(state, law, slide_free=False)
    S = np.zeros((N, 3, 3))
    np.add.at(S, i, np.einsum("cki,ck,ckj->cij", Bi, D, Bi))
    disc = ~wall
    np.add.at(S, j[disc], np.einsum("cki,ck,ckj->cij", Bj[disc], D[disc], Bj[disc]))
    return S


def elastic_increment(state: State, law, d_eps) -> tuple[np.ndarray, np.ndarray]:
    """The linear elastic response to a strain increment of the walls (log strain, as every
    solver applies it): (dX (N, 3) per grain, rattlers 0; d sigma (3,) the change of the
    contact stress (xx, yy, xy) [dyn/cm], from the contact force increments).

    No tension: a contact whose overlap the increment would take below zero opens (a
    barely touching contact of 1e-4 dyn does under a strain of 1e-7), so the contact set is
    found by solving again without the contacts that open, until none does."""
    if not state.has_walls:
        raise ValueError("elastic_increment: a scene with walls is needed")
    a = state.pairs.active()
    for _ in range(50):
        dX, ds, opened = _solve(state, law, d_eps, a)
        if not opened.any():
            return dX, ds
        a = a[~opened]
    raise RuntimeError("elastic_increment: the contact set did not settle in 50 solves")


def _solve(state, law, d_eps, a):
    N = state.n
    a, i, j, Bi, Bj, D, wall = _blocks(state, law, a)
    _, dwall = boundary_increment(state, np.asarray(d_eps, float))
    p = state.pairs
    k = p.j[a][wall] - N
    inward = np.array([1.0, -1.0, 1.0, -1.0]) * dwall  # each wall's travel into the box
    g = np.zeros((len(a), 2))
    g[wall, 0] = inward[k]
    K = global_stiffness(state, law, a)
    rhs = -np.einsum("cki,ck,ck->ci", Bi, D, g)
    b = np.zeros(3 * N)
    np.add.at(b, (3 * i[:, None] + np.arange(3)[None, :]).ravel(), rhs.ravel())
    # grains held by fewer than two of these contacts carry nothing (rattlers)
    cnt = contacts_per_grain(i, p.j[a], N)
    free = (cnt >= 2) & ~state.kinematic
    keep = np.repeat(free, 3)
    x = np.zeros(3 * N)
    x[keep] = spla.spsolve(K[keep][:, keep].tocsc(), b[keep])
    dX = x.reshape(N, 3)
    jj = np.where(j >= 0, j, 0)
    du = np.einsum("cki,ci->ck", Bi, dX[i]) + np.where(
        (j >= 0)[:, None], np.einsum("cki,ci->ck", Bj, dX[jj]), 0.0) + g
    opened = p.delta[a] + du[:, 0] < 0.0
    dP = D * du
    nx, ny = p.nx[a], p.ny[a]
    gx = dP[:, 0] * nx - dP[:, 1] * ny
    gy = dP[:, 0] * ny + dP[:, 1] * nx
    disc = ~wall
    lx = np.empty(len(a))
    ly = np.empty(len(a))
    lx[disc] = state.x[j[disc], 0] - state.x[i[disc], 0]
    ly[disc] = state.x[j[disc], 1] - state.x[i[disc], 1]
    gap = state.r[i[wall]] - p.delta[a][wall]
    lx[wall] = WALL_NX[k] * gap
    ly[wall] = WALL_NY[k] * gap
    A = state.area()
    ds = np.array([np.sum(gx * lx), np.sum(gy * ly),
                   0.5 * (np.sum(gx * ly) + np.sum(gy * lx))]) / A
    return dX, ds, opened
