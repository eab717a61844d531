"""Directions of incremental movement: GEM's stiffness step against the DEM's Newton step.

The paper (section 2) says the directions given by GEM's release and by the forward
difference of Newton's law "do not generally coincide when a grain moves under the
constraint from neighboring elements". Two measures, from one state:

(a) the *trial* direction each method gives every grain from the same unbalanced state
    (`trial_directions`): GEM's dX = -alpha S^-1 F (Eq. 10, S the grain's own contact
    stiffness, Eq. 7) against the DEM's acceleration R / m with R = -F the resultant;
    in GEM's DOFs (dx, dy, r dw) the DEM's is (R_x, R_y, 2 R_3) / m, as a disc's
    I = m r^2 / 2 and R_3 is the moment over r. Only grains whose S is regular (GEM's
    case a: two or more contacts, not singular) take part; the others are counted.
(b) the *converged* increment of each method after the same boundary increment
    (`increment`), each against the linear solution of the global stiffness
    (`comparisons.stiffness.elastic_increment`).

Per grain: the angle between the two DOF vectors (rotation included) and the ratio of
their lengths; `summary` gives the median, the shares under 10 and under 45 degrees and
the median ratio.

    >>> t = trial_directions(unbalanced(state, law, (0.0, 1e-5)), law, m)   # doctest: +SKIP
    >>> summary(t["angle"], t["ratio"])["median_deg"]
"""
from __future__ import annotations

import copy

import numpy as np

from granular.stiffness import grain_stiffness
from granular import analysis
from granular.arrays import contacts_of, grains_of
from granular.contact.kernels import move_and_update
from granular.state import State, boundary_increment

__all__ = ["angle_deg", "length_ratio", "unbalanced", "trial_directions", "increment",
           "summary"]

RCOND_TOL = 1e-8  # below it S counts as singular (GEM's solver.rcond_tol default)


def angle_deg(u: np.ndarray, v: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """Per row, the angle between vectors u and v [deg]; NaN where either is no longer
    than `floor` (a direction that does not exist)."""
    nu = np.linalg.norm(u, axis=1)
    nv = np.linalg.norm(v, axis=1)
    ok = (nu > floor) & (nv > floor)
    c = np.full(len(u), np.nan)
    c[ok] = np.einsum("ij,ij->i", u[ok], v[ok]) / (nu[ok] * nv[ok])
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def length_ratio(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Per row |u| / |v|; NaN where v is zero."""
    nu = np.linalg.norm(u, axis=1)
    nv = np.linalg.norm(v, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(nv > 0, nu / np.where(nv > 0, nv, 1.0), np.nan)


def unbalanced(state: State, law, d_eps) -> State:
    """A copy of `state` with the walls moved by the strain increment d_eps (log strain,
    (x, y)) and every contact force updated from that move: the unbalanced state at the
    start of a loading step, before any solver has released anything."""
    s = copy.deepcopy(state)
    dX, dwall = boundary_increment(s, np.asarray(d_eps, float))
    p = s.pairs
    move_and_update(grains_of(s), contacts_of(p, law), dX, dwall, s.wall_pos, s.period)
    return s


def trial_directions(state: State, law, masses: np.ndarray, dt: float = 1.0) -> dict:
    """The trial moves of GEM and the DEM from `state` (see the module), per grain:
    gem (N, 3) = S^-1 R (alpha = 1), dem (N, 3) = dt^2 (R_x, R_y, 2 R_3) / m (one
    leapfrog step from rest, before damping acts: Cundall's damping is zero at rest),
    regular (N,) bool, angle (N,) [deg], NaN off `regular`, ratio (N,) |gem| / |dem|."""
    N = state.n
    R = -analysis.residuals(state)
    S = grain_stiffness(state, law)
    p = state.pairs
    a = p.active()
    nc = analysis.contacts_per_grain(p.i[a], p.j[a], N)
    regular = (nc >= 2) & ~state.kinematic
    # scale-free test, as GEM's rcond3: 1-norm condition number of S
    cond = np.full(N, np.inf)
    if regular.any():
        with np.errstate(all="ignore"):
            cond[regular] = np.linalg.cond(S[regular], 1)
    regular &= np.isfinite(cond) & (1.0 / cond > RCOND_TOL)
    gem = np.zeros((N, 3))
    if regular.any():
        gem[regular] = np.linalg.solve(S[regular], R[regular][..., None])[..., 0]
    dem = dt * dt * np.column_stack([R[:, 0], R[:, 1], 2.0 * R[:, 2]]) / masses[:, None]
    dem[state.kinematic] = 0.0
    ang = angle_deg(gem, dem)
    ang[~regular] = np.nan
    ratio = length_ratio(gem, dem)
    ratio[~regular] = np.nan
    return {"gem": gem, "dem": dem, "regular": regular, "angle": ang, "ratio": ratio,
            "contacts": nc}


def increment(before: State, after: State) -> np.ndarray:
    """(N, 3) the DOF increment (dx, dy, r dw) [cm] of every grain from `before` to `after`
    (the same grains; periodic wrapping undone)."""
    d = after.x - before.x
    if before.periodic:
        L = before.period[:2]  # a fixed box: the cell's affine moves are increments
        d -= L * np.floor(d / L + 0.5)
    return np.column_stack([d, (after.w - before.w) * before.r])


def summary(angle: np.ndarray, ratio: np.ndarray | None = None) -> dict:
    """Median angle [deg], shares under 10 and 45 degrees, the number of grains measured,
    and the median length ratio."""
    a = angle[np.isfinite(angle)]
    out = {"grains": int(a.size),
           "median_deg": float(np.median(a)) if a.size else float("nan"),
           "share_under_10": float(np.mean(a < 10.0)) if a.size else float("nan"),
           "share_under_45": float(np.mean(a < 45.0)) if a.size else float("nan")}
    if ratio is not None:
        q = ratio[np.isfinite(ratio)]
        out["median_ratio"] = float(np.median(q)) if q.size else float("nan")
    return out
