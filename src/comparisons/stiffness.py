"""The linear elastic solution of an increment on the assembled global contact stiffness
(granular.stiffness: K = sum_c B_c^T D_c B_c in GEM's DOFs, g_c a wall's inward travel).
The grains' generalised forces change by -B^T D_c of each contact's relative
displacement, so that equilibrium of an increment reads

    K dX = -sum_c B_i^T D_c g_c,    K = sum_c B_c^T D_c B_c  (sparse, symmetric).

This is the stiffness of the current contact network with no sliding (contacts without
Coulomb strength, such as frictionless walls, carry no tangential stiffness), no
separation and no change of geometry: the answer in the elastic regime that GEM and the
DEM must both reach where the stiffness determines it (tests/comparisons/test_elastic.py:
within 1.5e-5 on a square lattice). Rattlers carry nothing and are left out. Random
packings have soft modes (barely touching contacts, counter-rotations against
frictionless walls) along which K nearly vanishes; there the solvers' displacements are
not determined by K and differ, while their stresses agree.

    >>> from comparisons.stiffness import elastic_increment            # doctest: +SKIP
    >>> dX, dsigma = elastic_increment(state, law, d_eps=(0.0, 1e-5))
"""
from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from granular.analysis import contacts_per_grain
from granular.contact.kernels import WALL_NX, WALL_NY
from granular.state import State, boundary_increment
from granular.stiffness import blocks, global_stiffness

__all__ = ["elastic_increment"]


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
    a, i, j, Bi, Bj, D, wall = blocks(state, law, a)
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
