"""Numerical guards: the checks every run makes on its state after each loading step.

Whatever the solver, a loading step's end state must have finite values, no contact
overlapping by more than OVERLAP_MAX of its smaller radius (the linear law has no
equilibrium there: the solver has diverged), and no energy made from nothing beyond
ENERGY_GROWTH times what the step had (work in plus energy stored at its start). A state
that fails stops the run with a `GuardError` naming the step, the grain, contact or wall,
and the quantity; the run file keeps every step before it (gemlab.api.run).

    >>> check_state(state, step=12, energy_scalars=en)    # doctest: +SKIP
"""
from __future__ import annotations

import numpy as np

from granular.boundary.kernels import U
from granular.errors import SolverError

#: Largest overlap of a contact, as a share of its smaller radius [-] (the walls count as
#: infinitely large). The paper's material at sigma_0 = 1e5 dyn/cm overlaps by about 1e-3.
OVERLAP_MAX = 0.5
#: Largest energy a step may create, over the work put in plus the energy stored at its
#: start [-]. Measured: GEM and the DEM create none (their dissipation is positive to
#: rounding); pymunk's rigid contacts, whose forces come from impulses, up to 1.9 (the
#: comparison's constant-volume run). A diverging solver exceeds it by orders of magnitude.
ENERGY_GROWTH = 10.0


class GuardError(SolverError):
    """A state that fails a numerical guard: names the step, where, and the quantity."""


def _first_bad(a: np.ndarray) -> int | None:
    bad = ~np.isfinite(a)
    if bad.ndim > 1:
        bad = bad.any(axis=tuple(range(1, bad.ndim)))
    idx = np.flatnonzero(bad)
    return int(idx[0]) if idx.size else None


def check_state(state, step: int, energy_scalars: dict | None = None,
                tolerated: float = 0.0, kinetic: float = 0.0) -> None:
    """Raise GuardError when the state after loading step `step` (1-based) is not sound.

    energy_scalars: the step's energy terms (granular.energy.step_energy), for the energy
    guard; None skips it. tolerated: energy [dyn/cm] the step may make within its solver's
    stopping test (`stopping_energy`), added to the guard's floor. kinetic: the kinetic
    energy the step started with [dyn/cm] (`kinetic_energy`), which a dynamic solver's
    step may turn into stored energy (a launched disc, a collision): counted with the
    energy stored at its start.
    """
    where = f"loading step {step}"
    for name, arr, what in (("position", state.x, "grain"), ("rotation", state.w, "grain"),
                            ("velocity", state.v, "grain"),
                            ("angular velocity", state.om, "grain"),
                            ("wall position", state.wall_pos, "wall"),
                            ("wall velocity", state.wall_vel, "wall")):
        if arr is None:
            continue
        k = _first_bad(np.asarray(arr))
        if k is not None:
            raise GuardError(f"{where}: {what} {k}'s {name} is not finite")
    if state.water is not None and not np.isfinite(state.water[U]):
        raise GuardError(f"{where}: the pore pressure u is not finite")
    p = state.pairs
    n = p.n
    N = state.n
    for name, arr in (("normal force", p.fn[:n]), ("tangential force", p.ft[:n]),
                      ("overlap", p.delta[:n])):
        k = _first_bad(arr)
        if k is not None:
            raise GuardError(f"{where}: contact {_pair(p, k, N)}'s {name} is not finite")
    c, share = largest_overlap(state)
    if share > OVERLAP_MAX:
        raise GuardError(f"{where}: contact {_pair(p, c, N)} overlaps by {share:.3g} of the "
                         f"smaller radius (at most {OVERLAP_MAX:g}): the solver has diverged")
    if energy_scalars is not None:
        e = energy_scalars
        work = abs(e["dW"]) + abs(e["dW_body"]) + abs(e.get("dW_water", 0.0))
        start = max(e["e_contacts"] - e["de_contacts"], 0.0) + \
            max(e.get("e_water", 0.0) - e.get("de_water", 0.0), 0.0) + kinetic
        made = -e["dD_balance"]
        floor = 1e-9 * max(abs(e["e_contacts"]), 1e-300) + tolerated
        if not np.isfinite(made):
            raise GuardError(f"{where}: the step's energy balance is not finite")
        if made > ENERGY_GROWTH * (work + start) + floor:
            raise GuardError(f"{where}: the step made {made:.4g} dyn/cm of energy from "
                             f"nothing, {made / max(work + start, 1e-300):.3g} times its work "
                             f"in plus its stored energy (at most {ENERGY_GROWTH:g}): the "
                             "solver has diverged")


def stopping_energy(state, residual: float, kn: float) -> float:
    """The elastic energy [dyn/cm] a step's stopping test leaves unaccounted at most: a
    contact whose force is no larger than the residual max |F| may be one that nothing
    balances (a grain held by it alone), residual^2 / 2 kn each, over the touching
    contacts. NOTE: without it a loose packing compressed in a periodic cell, whose first
    contact is left at a force below GEM's accuracy, was refused as energy from nothing
    (3e-9 dyn/cm made, with no work in)."""
    n = int(np.sum(state.pairs.delta[:state.pairs.n] > 0.0))
    return n * residual * residual / (2.0 * kn) / state.area()


def kinetic_energy(state, m) -> float:
    """The kinetic energy of the grains per area [dyn/cm]: of translation and of the
    discs' spin (I = m r^2 / 2); 0 for a state without velocities or masses `m` (GEM)."""
    if state.v is None or m is None:
        return 0.0
    spin = np.where(state.fixed, 0.0, state.om) * state.r
    return float(0.5 * np.sum(m * (np.sum(state.v ** 2, axis=1) + 0.5 * spin ** 2))) / \
        state.area()


def largest_overlap(state) -> tuple[int, float]:
    """(pair index, share): the contact overlapping most, as a share of its smaller radius
    (walls count as infinitely large); (-1, 0.0) when nothing touches."""
    p = state.pairs
    act = p.active()
    if not act.size:
        return -1, 0.0
    N = state.n
    i, j = p.i[act], p.j[act]
    rj = np.where(j < N, state.r[np.minimum(j, N - 1)], np.inf)
    share = p.delta[act] / np.minimum(state.r[i], rj)
    c = int(np.argmax(share))
    return int(act[c]), float(share[c])


def _pair(p, c: int, N: int) -> str:
    i, j = int(p.i[c]), int(p.j[c])
    return f"(grain {i}, grain {j})" if j < N else f"(grain {i}, wall {j - N})"
