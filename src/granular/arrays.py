"""Named views of a state's arrays, the arguments of the kernels that take them by name.

A kernel that takes `Grains`, `Contacts` and `Boundary` reads `g.x`, `c.fn`, `b.pos`
instead of the 30 to 50 positional arrays the older kernels take. Each is a namedtuple of
the state's own arrays (no copies): numba compiles it as a tuple, and its cache keeps such
kernels across processes as it does any other.
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

#: x (N, 2) centres [cm]; w (N,) rotations [rad]; r (N,) radii [cm]; body (N, 3) the
#: constant loads (b_x, b_y, m / r) [dyn]; kinematic (N,) bool, the boundary discs; fixed
#: (N,) bool, the grains whose rotations are held
Grains = namedtuple("Grains", ["x", "w", "r", "body", "kinematic", "fixed"])

#: the pair list (granular.contact.pairs.Pairs): i, j members (j >= N a wall); n pairs in
#: use; nx, ny normals; delta overlaps [cm]; fn, ft p_n and p_t [dyn]; acc (cap, 3) the
#: step's accumulators (SLIP, DISSIP, UT); du this move's du_t [cm]; law the law table
#: (class, (kn, kt, tan_phi, c)) the forces obey
Contacts = namedtuple("Contacts", ["i", "j", "n", "nx", "ny", "delta", "fn", "ft", "acc",
                                   "du", "law"])

#: kind the boundary kernel's code (granular.boundary.kernels: HOLD, WALLS,
#: WALLS_UNDRAINED); pos (4,) wall faces [cm]; Minv (2, 2) the step's M^-1; stress_mode
#: (2,) bool; target (2,) stress targets of the modes [dyn/cm]; wparams (wall_alpha,
#: wall_step_max [cm], kn of a wall contact [dyn/cm]); water (Kw, A_solid, V_ref, u) or
#: zeros; period (Lx, Ly) of a periodic box or zeros [cm]
Boundary = namedtuple("Boundary", ["kind", "pos", "Minv", "stress_mode", "target", "wparams",
                                   "water", "period"])


def grains_of(state) -> Grains:
    return Grains(state.x, state.w, state.r, state.body, state.kinematic, state.fixed)


def contacts_of(pairs, law: np.ndarray) -> Contacts:
    p = pairs
    return Contacts(p.i, p.j, p.n, p.nx, p.ny, p.delta, p.fn, p.ft, p.acc, p.du, law)


def boundary_of(state, step, kind: int, water: np.ndarray, Minv: np.ndarray,
                wparams: np.ndarray) -> Boundary:
    return Boundary(kind, state.wall_pos, Minv, step.stress_mode, step.target, wparams, water,
                    state.period)
