"""Energy of a loading step (paper Eqs. 21-26): dissipation per contact, external work,
stored energy, and the two dissipation estimates the paper compares.

Solver-agnostic: `snapshot` takes what is needed from the state at a step's start,
`step_energy` compares it with the state at the step's end and reads the per-pair
accumulators (slip, dissipated energy, tangential displacement while in contact) that every
solver fills through the shared contact law.

Energies are per unit depth [dyn cm]; densities (divided by the area A inside the boundary,
the mean of the step's start and end) are [dyn/cm], like the 2D stresses.

Contacts of a step are the union of those in contact at its start, at its end, and those
that touched in between (they carry accumulated slip or displacement):
- persistent (in contact at start and end): Eq. 21 from the start and end positions, with t
  the tangent of the mean of the start and end normals;
- new (touched during the step): NOTE: Eq. 21 over the whole step would count motion made
  before the grains met, so du_t is the tangential displacement accumulated while in
  contact; p_t grows from 0;
- opened (in contact at the start only): du_t accumulated while in contact; p_t falls to 0
  (the released p_t^2 / 2 kt counts as dissipated, as an opening contact loses its
  tangential force through slip when p_n vanishes);
- transient (touched and opened within the step): accumulated du_t, p_t 0 at both ends.
Then du_e = dp_t / kt (Eq. 22), du_d = du_t - du_e (Eq. 23), dd = p_t du_d with p_t the mean
of the start and end values (Eq. 24), dD = sum dd / A (Eq. 25).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from granular.contact.law import KN, KT
from granular.analysis import boundary_forces, nearest_images
from granular.boundary.kernels import A_SOLID, U
from granular.contact.kernels import DISSIP, SLIP, UT
from granular.state import State

PERSISTENT, NEW, OPENED, TRANSIENT = 0, 1, 2, 3


@dataclass(frozen=True)
class Snapshot:
    """The state at a step's start, as the energy bookkeeping needs it.

    x: (N, 2) [cm]; w: (N,) [rad]; wall_pos: (4,) [cm]; bforce: boundary forces (walls:
    (4,) normal force the grains push each wall with [dyn]; boundary discs: (N, 2) external
    force holding each disc [dyn]); keys, fn, ft, nx, ny: the pairs in contact [dyn]; area
    [cm^2]; period: the periodic cell (Lx, Ly, tilt) [cm]; e_contacts [dyn cm]; u
    [dyn/cm^2], void area [cm^2] and e_water [dyn cm] (None when dry).
    """
    x: np.ndarray
    w: np.ndarray
    wall_pos: np.ndarray
    bforce: np.ndarray
    keys: np.ndarray
    fn: np.ndarray
    ft: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    area: float
    period: np.ndarray
    e_contacts: float
    u: float | None
    void: float | None
    e_water: float | None


def contact_energy(state: State, law: np.ndarray) -> float:
    """Elastic energy of the contact springs, sum p_n^2 / 2 kn + p_t^2 / 2 kt [dyn cm]."""
    p = state.pairs
    a = p.active()
    cls = (p.j[a] >= state.n).astype(int)
    kn, kt = law[cls, KN], law[cls, KT]
    e = np.sum(p.fn[a] ** 2 / (2.0 * kn))
    t = kt > 0
    return float(e + np.sum(p.ft[a][t] ** 2 / (2.0 * kt[t])))


def water_state(state: State):
    """(u [dyn/cm^2], void area [cm^2]) of a scene with pore water, else (None, None)."""
    if state.water is None:
        return None, None
    W, H = state.box_size()
    return float(state.water[U]), W * H - float(state.water[A_SOLID])


def water_energy(state: State) -> float:
    """Energy stored in the pore water [dyn cm]: the integral of u dV for
    u = Kw ln(V_ref / V), Kw (V_ref - V) - u V; 0 while drained."""
    kw, _, vref, u = state.water
    if np.isnan(vref):
        return 0.0
    _, V = water_state(state)
    return float(kw * (vref - V) - u * V)


def _image_shift(s0: Snapshot, state: State, i: np.ndarray, j: np.ndarray):
    """(dx, dy) [cm] by which the cell's deformation over the step moved the image of j
    that i meets at the step's start, beyond j's own move: (h1 - h0) k, with k the image's
    cell index (the nearest image at the start, x_j + h0 k - x_i)."""
    raw_x = s0.x[j, 0] - s0.x[i, 0]
    raw_y = s0.x[j, 1] - s0.x[i, 1]
    lx, ly = nearest_images(raw_x, raw_y, s0.period)
    k2 = np.round((ly - raw_y) / s0.period[1])
    k1 = np.round((lx - raw_x - k2 * s0.period[2]) / s0.period[0])
    dLx = state.period[0] - s0.period[0]
    dLy = state.period[1] - s0.period[1]
    dT = state.period[2] - s0.period[2]
    # the tilt's remap changes a2 by a whole a1, which changes no image
    dT -= state.period[0] * np.round(dT / state.period[0])  # (called for a cell only)
    return k1 * dLx + k2 * dT, k2 * dLy


def _cell_work(s0: Snapshot, state: State) -> float:
    """Work of a deforming periodic cell on the grains over the step [dyn cm]: through each
    contact with an image across the cell's edge, minus the mean of the start and end
    forces on the image times its move with the cell, (h1 - h0) k (as a wall's force
    times its travel). Contacts touching at the start or the end; the force on j is
    p_n n + p_t t."""
    N = state.n
    p = state.pairs
    act = np.flatnonzero(p.delta[:p.n] > 0.0)
    k0, k1 = s0.keys, p.keys(N)[act]
    keys = np.union1d(k0, k1)
    g = np.zeros((len(keys), 2))
    for kk, fn, ft, nx, ny in ((k0, s0.fn, s0.ft, s0.nx, s0.ny),
                               (k1, p.fn[act], p.ft[act], p.nx[act], p.ny[act])):
        at = np.searchsorted(keys, kk)
        g[at, 0] += 0.5 * (fn * nx - ft * ny)
        g[at, 1] += 0.5 * (fn * ny + ft * nx)
    i, j = keys // (N + 4), keys % (N + 4)
    sx, sy = _image_shift(s0, state, i, j)
    return float(-np.sum(g[:, 0] * sx + g[:, 1] * sy))


def snapshot(state: State, law: np.ndarray) -> Snapshot:
    """What `step_energy` needs from the state at a step's start."""
    p = state.pairs
    a = p.active()
    u, void = water_state(state)
    ew = water_energy(state) if state.water is not None else None
    return Snapshot(state.x.copy(), state.w.copy(), state.wall_pos.copy(),
                    boundary_forces(state), p.keys(state.n)[a], p.fn[a].copy(),
                    p.ft[a].copy(), p.nx[a].copy(), p.ny[a].copy(), state.area(),
                    state.period.copy(), contact_energy(state, law), u, void, ew)


def step_energy(s0: Snapshot, state: State, law: np.ndarray):
    """The step's energy terms: (contact rows, scalars).

    Contact rows (arrays over the step's contacts, see the module docstring): i, j, fn, ft
    (end values, 0 for contacts no longer touching), kind (PERSISTENT, NEW, OPENED,
    TRANSIENT), slip, du_t, du_e, du_d [cm], dd (Eq. 24) and dd_iter (slip summed per
    iteration) [dyn cm].
    Scalars [dyn/cm]: dD (Eq. 25), dD_iter, dW (Eq. 26, boundary forces on the grains, mean
    of start and end times the boundary's travel), dW_body, e_contacts and de_contacts,
    dD_balance = dW + dW_body (+ dW_water) - de_contacts (- de_water); with pore water also
    dW_water (work on the water, -u dV), e_water and de_water.
    """
    N = state.n
    p = state.pairs
    n = p.n
    keys1_all = p.keys(N)
    act = p.delta[:n] > 0.0
    acc = p.acc[:n]
    touched = act | np.any(acc != 0.0, axis=1)
    rows = np.flatnonzero(touched)
    keys_rows = keys1_all[rows]
    # start contacts: where are they in the end list
    pos = np.searchsorted(keys_rows, s0.keys)
    posc = np.minimum(pos, max(len(rows) - 1, 0))
    in_end = (pos < len(rows)) & (keys_rows[posc] == s0.keys) if len(rows) else np.zeros(len(s0.keys), bool)
    # start contacts absent from the end list (left the neighbour skin): opened, with the
    # accumulators the pair list retired
    gone = np.flatnonzero(~in_end)
    keys = np.concatenate([keys_rows, s0.keys[gone]])
    m = len(keys)
    i = keys // (N + 4)
    j = keys % (N + 4)
    fn1 = np.zeros(m)
    ft1 = np.zeros(m)
    fn1[:len(rows)] = np.where(act[rows], p.fn[rows], 0.0)
    ft1[:len(rows)] = np.where(act[rows], p.ft[rows], 0.0)
    ft0 = np.zeros(m)
    at_start = np.zeros(m, bool)
    idx0 = np.full(m, -1)
    idx0[posc[in_end]] = np.flatnonzero(in_end)
    idx0[len(rows):] = gone
    at_start[idx0 >= 0] = True
    ft0[at_start] = s0.ft[idx0[at_start]]
    at_end = np.zeros(m, bool)
    at_end[:len(rows)] = act[rows]
    ut_acc = np.zeros(m)
    dd_iter = np.zeros(m)
    slip = np.zeros(m)
    ut_acc[:len(rows)] = acc[rows, UT]
    dd_iter[:len(rows)] = acc[rows, DISSIP]
    slip[:len(rows)] = acc[rows, SLIP]
    r_keys, r_acc = p.retired_keys, p.retired_acc
    if len(r_keys):
        k = np.searchsorted(r_keys, keys)
        kc = np.minimum(k, len(r_keys) - 1)
        hit = (k < len(r_keys)) & (r_keys[kc] == keys)
        ut_acc[hit] += r_acc[kc[hit], UT]
        dd_iter[hit] += r_acc[kc[hit], DISSIP]
        slip[hit] += r_acc[kc[hit], SLIP]
    kind = np.full(m, TRANSIENT)
    kind[at_start & at_end] = PERSISTENT
    kind[~at_start & at_end] = NEW
    kind[at_start & ~at_end] = OPENED
    # Eq. 21 for persistent contacts, with the mean normal's tangent
    du_t = ut_acc.copy()
    per = np.flatnonzero(kind == PERSISTENT)
    if per.size:
        c1 = rows[per]
        nx = s0.nx[idx0[per]] + p.nx[c1]
        ny = s0.ny[idx0[per]] + p.ny[c1]
        norm = np.hypot(nx, ny)
        tx, ty = -ny / norm, nx / norm
        a_, b_ = i[per], j[per]
        dxa = state.x[a_] - s0.x[a_]
        du = dxa[:, 0] * tx + dxa[:, 1] * ty + state.r[a_] * (state.w[a_] - s0.w[a_])
        disc = b_ < N
        bd = b_[disc]
        dxb = state.x[bd] - s0.x[bd]
        if state.cell:  # j's image moves with the cell as well: (h1 - h0) k
            sx, sy = _image_shift(s0, state, i[per][disc], bd)
            dxb = dxb + np.column_stack([sx, sy])
        du[disc] += -(dxb[:, 0] * tx[disc] + dxb[:, 1] * ty[disc]) \
            + state.r[bd] * (state.w[bd] - s0.w[bd])
        du_t[per] = du
    kt = law[(j >= N).astype(int), 1]
    du_e = np.where(kt > 0, (ft1 - ft0) / np.where(kt > 0, kt, 1.0), 0.0)
    du_d = np.where(kt > 0, du_t - du_e, 0.0)
    dd = 0.5 * (ft0 + ft1) * du_d
    A = 0.5 * (s0.area + state.area())
    # external work of the boundary (Eq. 26) and of the body forces
    f1 = boundary_forces(state)
    if state.has_walls:
        travel = (state.wall_pos - s0.wall_pos) * np.array([1.0, -1.0, 1.0, -1.0])
        work = float(np.sum(0.5 * (s0.bforce + f1) * travel))
    else:
        work = float(np.sum(0.5 * (s0.bforce + f1) * (state.x - s0.x)))
    if state.cell:
        work += _cell_work(s0, state)
    free = ~state.kinematic
    # the loads' work: forces on the centres' moves, m / r on the moves r dw
    work_body = float(np.sum(state.body[free, :2] * (state.x[free] - s0.x[free])) +
                      np.sum(state.body[free, 2] * state.r[free] * (state.w[free] - s0.w[free])))
    e1 = contact_energy(state, law)
    sc = {"dD": float(np.sum(dd)) / A, "dD_iter": float(np.sum(dd_iter)) / A,
          "dW": work / A, "dW_body": work_body / A, "e_contacts": e1 / state.area(),
          "de_contacts": (e1 - s0.e_contacts) / A}
    balance = work + work_body - (e1 - s0.e_contacts)
    if state.water is not None:
        u1, v1 = water_state(state)
        w_water = -0.5 * (s0.u + u1) * (v1 - s0.void)
        ew1 = water_energy(state)
        sc.update({"dW_water": w_water / A, "e_water": ew1 / state.area(),
                   "de_water": (ew1 - s0.e_water) / A})
        balance += w_water - (ew1 - s0.e_water)
    sc["dD_balance"] = balance / A
    contacts = {"i": i, "j": j, "fn": fn1, "ft": ft1, "kind": kind, "slip": slip, "du_t": du_t,
                "du_e": du_e, "du_d": du_d, "dd": dd, "dd_iter": dd_iter}
    return contacts, sc
