"""The pair list: candidate contacts with a capacity, an overflow signal and history.

A `Pairs` holds every candidate pair closer than the neighbour skin, sorted by the key
i * (N + 4) + j, with each pair's tangential force history `ft` [dyn] and its per-step
accumulator `acc` (slip, dissipated energy, tangential displacement while in contact), plus
geometry and normal-force buffers that the kernels overwrite. `rebuild` makes a new list from the current positions and carries every pair's
history over by matching (i, j); a touching pair can never be dropped (it is always inside
the skin), and `rebuild` checks that none was.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from granular.contact.kernels import find_pairs, pair_geometry, reset_forces
from granular.errors import SolverError


@dataclass
class Pairs:
    """Candidate contacts; arrays have length `capacity`, the first `n` are in use.

    i, j: (cap,) int64 pair members (j >= N: wall j - N); ft: tangential force p_t [dyn];
    acc: (cap, 3) accumulated since the step began: Coulomb slip [cm], dissipated energy
    [dyn cm] and tangential relative displacement while in contact [cm] (columns SLIP,
    DISSIP, UT of granular.contact.kernels); nx, ny: contact normal; delta: overlap [cm];
    fn: normal force p_n [dyn]; du: work buffer [cm]; retired_keys, retired_acc: the
    accumulators of pairs that left the list during the step (sorted keys, (k, 3)), so
    that no dissipation is lost with them.
    """
    i: np.ndarray
    j: np.ndarray
    ft: np.ndarray
    acc: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    delta: np.ndarray
    fn: np.ndarray
    du: np.ndarray
    n: int
    retired_keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    retired_acc: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def capacity(self) -> int:
        return self.i.shape[0]

    @classmethod
    def empty(cls, capacity: int) -> "Pairs":
        def z():
            return np.zeros(capacity)
        return cls(np.zeros(capacity, np.int64), np.zeros(capacity, np.int64), z(),
                   np.zeros((capacity, 3)), z(), z(), z(), z(), z(), 0)

    def reset_accumulators_inplace(self) -> None:
        """Start a step: zero every pair's accumulator and forget retired pairs."""
        self.acc[:] = 0.0
        self.retired_keys = np.zeros(0, np.int64)
        self.retired_acc = np.zeros((0, 3))

    def keys(self, N: int) -> np.ndarray:
        return self.i[:self.n] * (N + 4) + self.j[:self.n]

    def active(self) -> np.ndarray:
        """Indices of pairs in contact (overlap > 0)."""
        return np.flatnonzero(self.delta[:self.n] > 0.0)


def rebuild(old: Pairs | None, x, r, wall_pos, n_walls: int, skin: float, law,
            period=None) -> Pairs:
    """A new pair list from the current positions, history matched by (i, j); period:
    (Lx, Ly, tilt) of a periodic cell (granular.state.State.period), None or zeros for none.

    Grows the capacity when `find_pairs` signals overflow. Recomputes geometry and normal
    forces; tangential forces of pairs that are still in contact are kept.
    """
    N = x.shape[0]
    period = np.zeros(3) if period is None else np.asarray(period, float)
    if period.shape[0] == 2:  # (Lx, Ly) of a rectangular box
        period = np.append(period, 0.0)
    cap = max(16, 4 * N if old is None else old.capacity)
    while True:
        bi = np.empty(cap, np.int64)
        bj = np.empty(cap, np.int64)
        count = find_pairs(x, r, skin, wall_pos, n_walls, bi, bj, period)
        if count <= cap:
            break
        cap = int(count * 1.25) + 16
    keys = bi[:count] * (N + 4) + bj[:count]
    order = np.argsort(keys, kind="stable")
    new = Pairs.empty(max(cap, count))
    new.n = count
    new.i[:count] = bi[:count][order]
    new.j[:count] = bj[:count][order]
    keys = keys[order]
    if old is not None and old.n:
        okeys = old.keys(N)
        pos = np.searchsorted(keys, okeys)
        pos_c = np.minimum(pos, max(count - 1, 0))
        found = (pos < count) & (keys[pos_c] == okeys) if count else np.zeros(old.n, bool)
        touching = old.delta[:old.n] > 0.0
        lost = np.flatnonzero(touching & ~found)
        if lost.size:
            c = lost[0]
            raise SolverError(f"contact ({old.i[c]}, {old.j[c]}) in contact but missing from the "
                              "rebuilt pair list (neighbour skin too small)")
        new.ft[pos_c[found]] = old.ft[:old.n][found]
        new.acc[pos_c[found]] = old.acc[:old.n][found]
        gone = np.flatnonzero(~found & np.any(old.acc[:old.n] != 0.0, axis=1))
        rk = np.concatenate([old.retired_keys, okeys[gone]])
        ra = np.concatenate([old.retired_acc, old.acc[:old.n][gone]])
        order = np.argsort(rk, kind="stable")
        new.retired_keys, new.retired_acc = rk[order], ra[order]
    elif old is not None:
        new.retired_keys, new.retired_acc = old.retired_keys, old.retired_acc
    pair_geometry(x, r, wall_pos, new.i, new.j, new.n, new.nx, new.ny, new.delta, period)
    reset_forces(new.delta, new.j, new.n, N, law, new.fn, new.ft)
    return new
