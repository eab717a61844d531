"""The record: what every solver writes for a loading step, the same for all of them.

`fields(scene, state)` declares the run file's datasets for a scene (only what the scene
needs: no rotations without tangential stiffness, no contact list when the output asks for
none); `measure(state, step, stats)` produces one step's values. Comparisons and reports
read these records, never a solver's internals.

Per-step scalars and their units are listed in SCALARS; docs/runfile.md lists them too.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from granular.contact.law import COHESION, TAN_PHI
from granular import analysis, solvers
from granular.boundary.kernels import U, V_REF
from granular.errors import SolverError
from granular.protocols import LoadStep
from granular.scene import Scene
from granular.state import N_WALLS, State

# name: (unit, meaning)
SCALARS = {
    "stage": ("-", "stage index (0-based)"),
    "stage_step": ("-", "step index within its stage (0-based)"),
    "iterations": ("-", "solver iterations of the step (GEM: Jacobi iterations; DEM: time steps)"),
    "residual": ("dyn", "max sqrt(F^t F) over free grains at the end of the step, F = (f_x, f_y, moment / r) unbalanced"),
    "worst_grain": ("-", "grain with the largest residual"),
    "stress_error": ("dyn/cm", "largest abs(target - s) over stress-controlled modes"),
    "rebuilds": ("-", "pair-list rebuilds in the step"),
    "loading_step": ("-", "loading steps completed (1-based number of this step in the programme)"),
    "sigma_xx": ("dyn/cm", "boundary stress, Eq. 19, compression positive"),
    "sigma_yy": ("dyn/cm", "boundary stress, Eq. 19"),
    "sigma_xy": ("dyn/cm", "boundary stress, Eq. 19"),
    "sigma_c_xx": ("dyn/cm", "stress averaged over all contacts (Love-Weber)"),
    "sigma_c_yy": ("dyn/cm", "stress averaged over all contacts"),
    "sigma_c_xy": ("dyn/cm", "stress averaged over all contacts"),
    "sigma_b_xx": ("dyn/cm", "body-force term: sigma = sigma_c + sigma_b at equilibrium"),
    "sigma_b_yy": ("dyn/cm", "body-force term"),
    "sigma_b_xy": ("dyn/cm", "body-force term"),
    "p": ("dyn/cm", "mean stress (sigma_xx + sigma_yy) / 2"),
    "q": ("dyn/cm", "shear stress (sigma_yy - sigma_xx) / 2, y vertical = sigma_1"),
    "eps_x": ("-", "axis strain, logarithmic, compression positive"),
    "eps_y": ("-", "axis strain"),
    "eps_v": ("-", "volumetric strain eps_x + eps_y"),
    "gamma": ("-", "shear strain eps_y - eps_x"),
    "area": ("cm^2", "area inside the boundary"),
    "void_ratio": ("-", "e = (A - A_solid) / A_solid"),
    "coordination": ("-", "mean contacts per free grain"),
    "coordination_nr": ("-", "mean contacts per non-rattler"),
    "rattlers": ("-", "number of rattlers"),
    "contacts": ("-", "force-carrying contacts"),
    "sliding": ("-", "contacts at the Coulomb limit"),
    "fabric_xx": ("-", "fabric tensor of disc-disc contact normals"),
    "fabric_yy": ("-", "fabric tensor"),
    "fabric_xy": ("-", "fabric tensor"),
}

# what differs from run to run of the same scene: stored apart (run file group "host"),
# outside the run's content digest
HOST_SCALARS = {
    "seconds": ("s", "wall time of the step"),
}

# energy of the step (granular.energy; paper Eqs. 21-26), densities per area inside the boundary
ENERGY_SCALARS = {
    "dD": ("dyn/cm", "dissipation of the step, Eq. 25 (sum of Eq. 24 over contacts) / A"),
    "dD_iter": ("dyn/cm", "dissipation of the step from the slip summed per iteration / A"),
    "dD_balance": ("dyn/cm", "work minus change of stored energy: dW + dW_body (+ dW_water) - de_contacts (- de_water)"),
    "dW": ("dyn/cm", "external work of the boundary forces on the grains, Eq. 26"),
    "dW_body": ("dyn/cm", "work of the body forces"),
    "e_contacts": ("dyn/cm", "elastic energy of the contact springs / A at the step's end"),
    "de_contacts": ("dyn/cm", "its change over the step"),
}
ENERGY_WATER_SCALARS = {
    "dW_water": ("dyn/cm", "work of the boundary on the pore water, -u dV / A"),
    "e_water": ("dyn/cm", "energy stored in the pore water / A"),
    "de_water": ("dyn/cm", "its change over the step"),
}

# only in scenes with pore water
WATER_SCALARS = {
    "u": ("dyn/cm", "pore pressure (per unit depth); 0 in drained steps"),
    "p_total": ("dyn/cm", "total mean stress p + u (p, q, sigma_* are effective stresses)"),
    "v_ref": ("cm^2", "void area at which u = 0 (NaN while drained): what an undrained run goes on from"),
}

# only in scenes with a periodic cell (boundary.kind = "periodic_cell"): its matrix h, columns
# the cell vectors a1 = (h_xx, h_yx), a2 = (h_xy, h_yy), and its shear strain
CELL_SCALARS = {
    "h_xx": ("cm", "the periodic cell's matrix h: x of its first vector a1"),
    "h_xy": ("cm", "x of its second vector a2 (the tilt, kept within +-h_xx / 2)"),
    "h_yx": ("cm", "y of a1 (0: the cell is kept upper triangular)"),
    "h_yy": ("cm", "y of a2 (the cell's height)"),
    "gamma_xy": ("-", "the cell's shear strain: its tilt over its height, counted through the tilt's remaps"),
}


def recorded_cell(scalars) -> np.ndarray | None:
    """(Lx, Ly, tilt) of the periodic cell a recorded step's scalars hold (CELL_SCALARS),
    None for a step without a cell [cm]."""
    if "h_xx" not in scalars:
        return None
    return np.array([float(scalars["h_xx"]), float(scalars["h_yy"]), float(scalars["h_xy"])])


CONTACT_FLOATS = ("fn", "ft", "slip", "du_t", "du_e", "du_d", "dd", "dd_iter")


@dataclass(frozen=True)
class StepStats:
    """What every solver reports about one loading step; each solver's own class adds its
    fields and declares them once, as COLUMNS: name -> (unit, meaning, dtype), a field or
    property of the same name holding each value (granular.solvers); a step's record
    reads the values of `columns(scene)` by name.

    iterations (GEM: Jacobi iterations; DEM, pymunk: time steps); residual: max
    sqrt(F^t F) over free grains [dyn]; worst_grain; stress_error: largest |target - s| of
    stress-controlled modes [dyn/cm]; rebuilds: pair-list rebuilds; seconds: wall time.
    """
    iterations: int
    residual: float
    worst_grain: int
    stress_error: float
    rebuilds: int
    seconds: float

    COLUMNS: ClassVar[dict] = {}

    @classmethod
    def columns(cls, scene: Scene) -> dict:
        """The columns of COLUMNS that a run of `scene` records (all, unless the solver's
        type leaves some out for the scene's options)."""
        return cls.COLUMNS


def fields(scene: Scene, state: State) -> dict:
    """Keyword arguments for `RunWriter` declaring this scene's datasets."""
    scalars = {k: np.int64 if k in ("stage", "stage_step", "iterations", "worst_grain",
                                    "rebuilds", "rattlers", "contacts", "sliding",
                                    "loading_step")
               else np.float64 for k in SCALARS}
    scalars.update({k: v[2] for k, v in solver_scalars(scene).items()})
    if scene.output.energy:
        scalars.update({k: np.float64 for k in ENERGY_SCALARS})
    if state.cell:
        scalars.update({k: np.float64 for k in CELL_SCALARS})
    if state.water is not None:
        scalars.update({k: np.float64 for k in WATER_SCALARS})
        if scene.output.energy:
            scalars.update({k: np.float64 for k in ENERGY_WATER_SCALARS})
    grains = {"x": ((2,), np.float64), "rattler": ((), np.bool_)}
    if scene.needs_rotation:
        grains["w"] = ((), np.float64)
    if _dynamic(scene):
        grains["v"] = ((2,), np.float64)
        grains["om"] = ((), np.float64)
    contacts = {}
    if scene.output.contacts and scene.output.energy:
        contacts = {"i": ((), np.int64), "j": ((), np.int64), "kind": ((), np.int8)}
        contacts.update({k: ((), np.float64) for k in CONTACT_FLOATS})
    elif scene.output.contacts:  # the touching contacts, without the step's energy terms
        contacts = {k: ((), dtype) for k, dtype in TOUCHING_FIELDS.items()}
    elif scene.needs_rotation:
        # NOTE: without [output] contacts the tangential forces are still kept: they are
        # the contact history a run goes on from (granular.start.restore_state)
        contacts = {"i": ((), np.int64), "j": ((), np.int64), "ft": ((), np.float64)}
    walls = {}
    if state.has_walls:
        walls = {"position": ((4,), np.float64), "force": ((4,), np.float64)}
        if solvers.kind_of(scene).wall_velocity:
            walls["velocity"] = ((4,), np.float64)
    static = {"r": state.r, "boundary": state.kinematic.astype(np.int8),
              "centre": state.centre, "box": state.wall_pos.copy(),
              "period": state.period[:2].copy()}  # a cell's tilt and h: step scalars
    # what a reader checks of every value it reads (granular.runfile.RunFile): the floats
    # finite but for NAN_MEANS, contact members within the grains and the four walls
    ranges = {"i": (0, state.n), "j": (0, state.n + N_WALLS)} if contacts else {}
    return dict(n_grains=state.n, scalar_fields=scalars, grain_fields=grains,
                contact_fields=contacts, wall_fields=walls, static=static,
                host_fields={k: np.float64 for k in HOST_SCALARS},
                may_be_nan=frozenset(NAN_MEANS), ranges=ranges)


def solver_scalars(scene: Scene) -> dict:
    """The solver's own columns of this scene, as its StepStats type declares them."""
    return solvers.columns(scene)


#: the contact list of a scene without [output] energy: name -> dtype
TOUCHING_FIELDS = {"i": np.int64, "j": np.int64, "fn": np.float64, "ft": np.float64}


def contact_rows(state: State) -> dict:
    """The touching contacts (TOUCHING_FIELDS), in pair order: the contact list of a scene
    without [output] energy, whose step has no energy terms to list the opened ones by."""
    p = state.pairs
    act = p.active()
    return {k: getattr(p, k)[act].copy() for k in TOUCHING_FIELDS}


def _dynamic(scene: Scene) -> bool:
    """Whether the scene's solver steps in time (and its state has velocities)."""
    return solvers.kind_of(scene).dynamic


def measure(scene: Scene, state: State, step: LoadStep, stats, law, energy) -> dict:
    """One loading step's record: keyword arguments for `RunWriter.append_step`.

    `energy` is what `granular.energy.step_energy` returned for the step: its contact rows
    become the step's contact list (every contact of the step, those that opened included,
    with fn = ft = 0), its scalars join the step's scalars. None for a scene without
    [output] energy: the contact list is then the touching contacts (`contact_rows`).
    """
    sb = analysis.boundary_stress(state)
    sc = analysis.contact_stress(state)
    sbf = analysis.body_force_stress(state)
    rat = analysis.rattlers(state)
    z, znr = analysis.coordination(state, rat)
    fab = analysis.fabric(state)
    p = state.pairs
    act = p.active()
    N = state.n
    cls = (p.j[act] >= N).astype(int)
    cap = p.fn[act] * law[cls, TAN_PHI] + law[cls, COHESION]
    sliding = int(np.sum((np.abs(p.ft[act]) >= cap * (1 - 1e-12)) & (cap > 0)))
    eps = state.eps
    own = solver_scalars(scene)
    s = {
        "stage": step.stage, "stage_step": step.index, "iterations": stats.iterations,
        "residual": stats.residual, "worst_grain": stats.worst_grain,
        "stress_error": stats.stress_error, "rebuilds": stats.rebuilds,
        "loading_step": state.step,
        **{k: getattr(stats, k) for k in own},
        "sigma_xx": sb[0], "sigma_yy": sb[1], "sigma_xy": sb[2],
        "sigma_c_xx": sc[0], "sigma_c_yy": sc[1], "sigma_c_xy": sc[2],
        "sigma_b_xx": sbf[0], "sigma_b_yy": sbf[1], "sigma_b_xy": sbf[2],
        "p": 0.5 * (sb[0] + sb[1]), "q": 0.5 * (sb[1] - sb[0]),
        "eps_x": eps[0], "eps_y": eps[1], "eps_v": eps[0] + eps[1], "gamma": eps[1] - eps[0],
        "area": state.area(), "void_ratio": analysis.void_ratio(state),
        "coordination": z, "coordination_nr": znr, "rattlers": int(rat.sum()),
        "contacts": int(act.size), "sliding": sliding,
        "fabric_xx": fab[0], "fabric_yy": fab[1], "fabric_xy": fab[2],
    }
    if energy is not None:
        rows, esc = energy
        s.update(esc)
    else:
        rows = contact_rows(state)
    if state.cell:
        h = state.h
        s.update({"h_xx": h[0, 0], "h_xy": h[0, 1], "h_yx": h[1, 0], "h_yy": h[1, 1],
                  "gamma_xy": state.gamma_xy})
    if state.water is not None:
        u = float(state.water[U])
        s["u"] = u
        s["p_total"] = s["p"] + u
        s["v_ref"] = float(state.water[V_REF])
    grains = {"x": state.x.copy(), "rattler": rat}
    if scene.needs_rotation:
        grains["w"] = state.w.copy()
    if _dynamic(scene):
        grains["v"] = state.v.copy() if state.v is not None else np.zeros((state.n, 2))
        grains["om"] = state.om.copy() if state.om is not None else np.zeros(state.n)
    contacts = {}
    if scene.output.contacts and energy is not None:
        contacts = {k: rows[k] for k in ("i", "j", *CONTACT_FLOATS)}
        contacts["kind"] = rows["kind"].astype(np.int8)
    elif scene.output.contacts:
        contacts = rows
    elif scene.needs_rotation:
        contacts = {k: rows[k] for k in ("i", "j", "ft")}
    walls = {}
    if state.has_walls:
        walls = {"position": state.wall_pos.copy(), "force": analysis.boundary_forces(state)}
        if solvers.kind_of(scene).wall_velocity:
            walls["velocity"] = (state.wall_vel.copy() if state.wall_vel is not None
                                 else np.zeros(4))
    return dict(scalars=s, grains=grains, contacts=contacts, walls=walls,
                host={"seconds": stats.seconds})


#: fields whose NaN is a value: v_ref is NaN while the water is drained (no reference yet)
NAN_MEANS = {"v_ref"}


def check_finite(rec: dict, step: int) -> None:
    """Refuse to record a non-finite value: a solver never writes NaN as a result."""
    for group, values in rec.items():
        for name, v in values.items():
            if name in NAN_MEANS:
                continue
            a = np.asarray(v)
            if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                where = "" if a.ndim == 0 else f" (first at index {int(np.flatnonzero(~np.isfinite(a.ravel()))[0])})"
                raise SolverError(f"loading step {step}: {group} field {name} is not finite{where}")


