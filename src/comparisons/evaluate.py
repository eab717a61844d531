"""One equilibrium evaluator for every solver: it does not trust a solver's own report.

`evaluate(state, law)` recomputes every contact force from the positions and the
tangential history (p_n = kn delta from the overlaps, p_t as recorded and capped by the
law: `granular.contact.kernels.reset_forces`), then measures
- the unbalanced force of every free grain with contacts: max and mean |F| over the mean
  normal contact force (the DEM's unbalanced ratio), max |F| [dyn] (GEM's residual, with
  the moment residual as the third component), the largest moment residual alone;
- the walls' balance: left against right (no body force along x), bottom against top plus
  the grains' weight, each over the mean wall force.

`evaluate_run(path, k)` does it for recorded step k of any run file (GEM, DEM, pymunk:
for pymunk the forces are recomputed with the scene's kn, so its rigid contacts are
measured as springs; the result says so).

    >>> from comparisons.evaluate import evaluate_run                  # doctest: +SKIP
    >>> evaluate_run("reports/iso_dem.h5", -1)["unbalanced_ratio"]
"""
from __future__ import annotations

import copy
import dataclasses

import numpy as np

from granular import analysis
from granular.contact.kernels import reset_forces
from granular.solvers import SOLVERS
from granular.contact.law import law_table
from granular.state import State

__all__ = ["evaluate", "evaluate_run", "stress_difference"]


def evaluate(state: State, law) -> dict:
    """Equilibrium measures of `state` with its forces recomputed (see the module); the
    state itself is not changed."""
    N = state.n
    p = copy.copy(state.pairs)
    p.fn, p.ft = state.pairs.fn.copy(), state.pairs.ft.copy()
    reset_forces(p.delta, p.j, p.n, N, law, p.fn, p.ft)
    recomputed = dataclasses.replace(state, pairs=p)
    # the fixing forces F = sum T^t P - B (granular.analysis): minus the resultants
    F = analysis.residuals(recomputed)
    a = p.active()
    pn = p.fn[a]
    nc = analysis.contacts_per_grain(p.i[a], p.j[a], N)
    free = ~state.kinematic & (nc > 0)
    mean_fn = float(pn.mean()) if pn.size else 0.0
    fxy = np.hypot(F[:, 0], F[:, 1])
    f3 = np.sqrt((F ** 2).sum(axis=1))
    out = {
        "contacts": int(a.size),
        "mean_contact_force": mean_fn,
        "unbalanced_ratio": float(fxy[free].mean() / mean_fn) if mean_fn > 0 else 0.0,
        "max_unbalanced_ratio": float(fxy[free].max() / mean_fn) if mean_fn > 0 else 0.0,
        "residual": float(f3[~state.kinematic].max()) if N else 0.0,
        "worst_grain": int(np.argmax(np.where(state.kinematic, -1.0, f3))) if N else -1,
        "max_moment_residual": float(np.abs(F[~state.kinematic, 2]).max()) if N else 0.0,
    }
    if state.has_walls:
        w = analysis.boundary_forces(recomputed)
        mean_w = float(w.mean())
        weight = float(-state.body[:, 1].sum())
        out["wall_forces"] = w.tolist()
        out["wall_balance_x"] = float((w[0] - w[1]) / mean_w) if mean_w > 0 else 0.0
        out["wall_balance_y"] = float((w[2] - w[3] - weight) / mean_w) if mean_w > 0 else 0.0
    return out


def stress_difference(state: State, reference: State) -> float:
    """The stress difference from a reference state of the same grains (a tightly converged
    solution of the same loading): max |sigma - sigma_ref| over the components (xx, yy,
    xy) of the contact stress (Love-Weber, from the forces as recorded), over the
    reference's mean stress (sigma_xx + sigma_yy) / 2."""
    s = analysis.contact_stress(state)
    ref = analysis.contact_stress(reference)
    mean = 0.5 * abs(ref[0] + ref[1])
    return float(np.abs(s - ref).max() / mean) if mean > 0 else float(np.abs(s - ref).max())


def evaluate_run(path, k: int = -1) -> dict:
    """`evaluate` of recorded step k (0-based, negative from the end) of a run file, with
    the law of the stage that step belongs to."""
    from granular.runfile import open_run
    from granular.scene import parse_scene
    from granular.start import state_from_run
    with open_run(path) as rf:
        scene = parse_scene(rf.scene_text, src=str(path))
        row = rf.steps.iloc[k]
        kind = rf.attrs.get("solver_kind", "gem")
    stage = scene.stages[int(row["stage"])]
    state = state_from_run(scene, path, k)
    out = evaluate(state, law_table(scene, stage.friction))
    out["solver_kind"] = kind
    entry = SOLVERS.get(kind)
    if entry is not None and not entry.elastic_contacts:
        out["note"] = f"{kind}'s rigid contacts measured as springs of the scene's kn"
    return out
