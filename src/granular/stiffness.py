"""The assembled contact stiffness of GEM's DOFs, shared by the accelerated GEM solver
(gem.twolevel) and the cross-validation (comparisons.stiffness).

For every touching contact c the relative displacement in its (n, t) frame is
(d delta, du_t) = B_i dX_i + B_j dX_j + g_c, with dX = (dx, dy, r dw) per grain (GEM's
DOFs), B_i = [[n_x, n_y, 0], [t_x, t_y, 1]], B_j = [[-n_x, -n_y, 0], [-t_x, -t_y, 1]] and
g_c the wall's own inward travel for a wall contact (walls do not rotate nor slide). The
contact force changes by D_c = diag(kn, kt) times that, so the global stiffness is
K = sum_c B_c^T D_c B_c (sparse, 3N x 3N; symmetric for diagonal D_c) and each grain's
own S of Eq. 7 is its diagonal block.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from granular.contact.law import COHESION, KN, KT, TAN_PHI
from granular.contact.kernels import stiffness_triplets
from granular.state import State

__all__ = ["assemble", "blocks", "global_stiffness", "grain_stiffness"]


def blocks(state: State, law, a=None, slide_free=True):
    """Per touching contact (or the pairs `a`): i, j (or -1 for a wall), B_i (2, 3),
    B_j (2, 3), D (2,). slide_free: contacts without Coulomb strength get kt = 0."""
    p = state.pairs
    a = p.active() if a is None else a
    N = state.n
    i, j = p.i[a], p.j[a]
    nx, ny = p.nx[a], p.ny[a]
    wall = j >= N
    cls = wall.astype(int)
    kn, kt = law[cls, KN], law[cls, KT]
    # a contact with no Coulomb strength (tan phi = c = 0, e.g. the paper's frictionless
    # walls) slides at any tangential load: no tangential stiffness
    if slide_free:
        kt = np.where((law[cls, TAN_PHI] == 0.0) & (law[cls, COHESION] == 0.0), 0.0, kt)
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
    _, i, j, Bi, Bj, D, wall = blocks(state, law, a)
    return assemble(state.n, i, j, Bi, Bj, D)


def assemble(N: int, i, j, Bi, Bj, D, keep=None) -> sp.csr_matrix:
    """sum_c B_c^T D_c B_c from `blocks` (j = -1 for a wall); D (c, 2) diagonal, or
    (c, 2, 2) full (a sliding contact's tangent couples p_t to the overlap; K is then not
    symmetric). keep: (N,) bool, the grains in the matrix (3 n_keep square, in grain
    order), all by default; the others and their coupling are left out."""
    if D.ndim == 2:
        Dm = np.zeros((len(D), 2, 2))
        Dm[:, 0, 0], Dm[:, 1, 1] = D[:, 0], D[:, 1]
    else:
        Dm = np.ascontiguousarray(D, float)
    keep = np.ones(N, bool) if keep is None else np.asarray(keep, bool)
    pos = np.full(N, -1, np.int64)
    pos[keep] = np.arange(int(keep.sum()))
    c = len(i)
    rows = np.empty(36 * c, np.int64)
    cols = np.empty(36 * c, np.int64)
    vals = np.empty(36 * c)
    m = stiffness_triplets(pos, np.asarray(i, np.int64), np.asarray(j, np.int64),
                           np.ascontiguousarray(Bi, float), np.ascontiguousarray(Bj, float),
                           Dm, rows, cols, vals)
    n = 3 * int(keep.sum())
    return sp.csr_matrix((vals[:m], (rows[:m], cols[:m])), shape=(n, n))


def grain_stiffness(state: State, law) -> np.ndarray:
    """(N, 3, 3) each grain's own contact stiffness matrix S = sum_c T_c^t S_c T_c (Eq. 7),
    the diagonal blocks of the global stiffness with kt on every touching contact, as GEM
    assembles it (frictionless walls included: gem.kernels.assemble's NOTE)."""
    N = state.n
    _, i, j, Bi, Bj, D, wall = blocks(state, law, slide_free=False)
    S = np.zeros((N, 3, 3))
    np.add.at(S, i, np.einsum("cki,ck,ckj->cij", Bi, D, Bi))
    disc = ~wall
    np.add.at(S, j[disc], np.einsum("cki,ck,ckj->cij", Bj[disc], D[disc], Bj[disc]))
    return S
