"""The solvers as the rest of gemlab sees them: what a solver provides (`Solver`, a
protocol), what it declares (its record columns on its step-statistics type, its
capabilities, the scene table of its settings), and the one registry that names them.

A solver is its own package (`gem`; `dem_reference` holds the DEM and pymunk). The registry
below names each solver's class, statistics type and settings parser by import path, as a
plugin's entry point is named, and loads them when they are first used, so that `granular`
depends on no solver package (ARCHITECTURE.md, the import rule). `make_solver`, the scene's
`solver.name`, `gemlab run --solver`, the sweeps' `solver` parameter and the record all
read SOLVERS; a third solver is its own package plus one `SolverKind` line here.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Protocol

import numpy as np

from granular.errors import InputError

if TYPE_CHECKING:  # type names only: granular.scene and granular.record import this module
    from granular.protocols import LoadStep
    from granular.record import StepStats
    from granular.scene import Scene
    from granular.state import State


class Solver(Protocol):
    """What every solver provides: built by its SolverKind as `cls(scene, state)` (the
    scene validated, the state it starts from), then one call a loading step.

    name: what the run file records as its solver (e.g. "gem-fire", "dem-leapfrog").
    solve_step_inplace(state, step, progress=None): runs one loading step on `state`,
        mutating it to the step's end, and returns the step's statistics (a subclass of
        granular.record.StepStats whose COLUMNS are the solver's own record columns);
        `progress(iterations, residual [dyn], stress_error [dyn/cm])`, when given, is
        called now and then. It raises granular.errors.ConvergenceError when the step does
        not meet its stopping test within its cap, never returning unconverged numbers.
    """
    name: str

    def solve_step_inplace(self, state: "State", step: "LoadStep",
                           progress: Callable | None = None) -> "StepStats": ...


#: record columns every time-stepping solver reports: name -> (unit, meaning, dtype)
DYNAMIC_COLUMNS = {
    "dt": ("s", "time step", np.float64),
    "time": ("s", "simulated time of the step", np.float64),
    "kinetic_energy": ("erg", "kinetic energy at the end of the step (per unit depth)", np.float64),
    "servo_capped": ("-", "time steps in which the servo's wall travel hit servo_step_max", np.int64),
}


@dataclass(frozen=True)
class SolverKind:
    """One solver as the registry names it.

    name: the scene's `solver.name` and `--solver` value; solver, stats: "module:attribute"
    of its class (a `Solver`) and of its StepStats type (whose COLUMNS and columns(scene)
    declare its record columns); table, settings: the scene table of its own settings
    ([dem]) and "module:function" parsing it (the function takes that table, or None for
    the defaults, and returns a frozen settings object; None: the solver has no table);
    dynamic: it steps in time, so its state and record carry velocities and it needs the
    start state's masses to be built; wall_velocity: its walls move with a recorded
    velocity (the DEM's servo); elastic_contacts: its contacts are springs that store
    elastic energy, so the energy guard applies (pymunk's rigid contacts carry impulses);
    summary: one line for --help and the documents.
    """
    name: str
    solver: str
    stats: str
    summary: str
    table: str | None = None
    settings: str | None = None
    dynamic: bool = False
    wall_velocity: bool = False
    elastic_contacts: bool = True


SOLVERS = {k.name: k for k in (
    SolverKind("gem", "gem.solver:GEMSolver", "gem.solver:StepStats",
               "the granular element method (Kishino), quasi-static"),
    SolverKind("dem", "dem_reference.solver:DEMSolver", "dem_reference.solver:DEMStepStats",
               "the damped explicit DEM reference", table="dem",
               settings="dem_reference.settings:parse_dem", dynamic=True, wall_velocity=True),
    SolverKind("pymunk", "dem_reference.pymunk_solver:PymunkSolver",
               "dem_reference.pymunk_solver:PymunkStepStats",
               "pymunk (Chipmunk2D), a rigid-contact reference", table="pymunk",
               settings="dem_reference.settings:parse_pymunk", dynamic=True,
               elastic_contacts=False),
)}

def tables() -> dict:
    """The scene tables of the solvers' own settings: table name -> SolverKind."""
    return {k.table: k for k in SOLVERS.values() if k.table is not None}


def kind(name: str, what: str = "solver") -> SolverKind:
    """The registered solver `name`; InputError naming the known ones otherwise."""
    try:
        return SOLVERS[name]
    except KeyError:
        raise InputError(f"{what}: unknown solver \"{name}\" (known: "
                         f"{', '.join(SOLVERS)})") from None


def kind_of(scene: "Scene") -> SolverKind:
    """The solver that runs `scene` (its solver.name)."""
    return SOLVERS[scene.solver.name]


def load(ref: str):
    """The attribute that "module:attribute" names, its module imported on first use."""
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


def stats_type(k: SolverKind) -> type:
    """The StepStats type of solver kind `k`."""
    return load(k.stats)


def columns(scene: "Scene") -> dict:
    """The solver's own record columns of `scene`: name -> (unit, meaning, dtype), as its
    StepStats type declares them for the scene's options."""
    return stats_type(kind_of(scene)).columns(scene)


def parse_settings(k: SolverKind, table):
    """The settings of solver kind `k` from its scene table (None: the defaults)."""
    return load(k.settings)(table)


def make_solver(scene: "Scene", state: "State | None") -> Solver:
    """The solver the scene names, for a run from `state` (a dynamic solver takes its
    masses and critical time step from it; GEM takes None too)."""
    k = kind_of(scene)
    if state is None and k.dynamic:
        raise ValueError(f"{k.name}: a dynamic solver is built from the state it starts from")
    return load(k.solver)(scene, state)
