"""The Python API: load a scene, run it, open a run file.

    >>> import gemlab
    >>> scene = gemlab.load_scene("scenes/isotropic_paper.toml")   # doctest: +SKIP
    >>> gemlab.run(scene, "iso.h5")                                 # doctest: +SKIP
    >>> with gemlab.open_run("iso.h5") as rf:                       # doctest: +SKIP
    ...     print(rf.steps[["p", "void_ratio", "iterations"]])
    ...     x = rf.step(-1)["grains"]["x"]

A run is Scene + Protocol + Solver -> Record: `run` builds the initial state, walks the
scene's loading programme, lets the solver bring each step to equilibrium and appends the
shared record of it to the run file. A failure keeps every completed step.
"""
from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

from tqdm import tqdm

from granular import energy, record
from granular.errors import GemlabError, InputError
from granular.protocols import count_steps, programme
from granular.runfile import RunWriter, open_run
from granular.scene import Scene, load_scene
from granular.state import initial_state, law_table

__all__ = ["load_scene", "run", "open_run", "make_solver"]


def make_solver(scene: Scene, state=None):
    """The solver the scene names (`solver.name`: gem, dem or pymunk), for a run from
    `state` (the DEM takes its masses and critical time step from it)."""
    name = scene.solver.name
    if name == "gem":
        from gem.solver import GEMSolver
        return GEMSolver(scene)
    if name == "dem":
        from dem_reference.solver import DEMSolver
        if state is None:
            state = initial_state(scene)
        return DEMSolver(scene, state)
    from dem_reference.pymunk_solver import PymunkSolver
    if state is None:
        state = initial_state(scene)
    return PymunkSolver(scene, state)


def _versions() -> dict:
    import h5py
    import numba
    import numpy
    import scipy
    from importlib.metadata import PackageNotFoundError, version
    try:
        own = version("gemlab")
    except PackageNotFoundError:
        own = "unknown"
    return {"gemlab_version": own, "python": platform.python_version(),
            "numpy": numpy.__version__, "numba": numba.__version__, "scipy": scipy.__version__,
            "h5py": h5py.__version__}


def run(scene: Scene | str | os.PathLike, out: str | os.PathLike, *, progress: bool = True,
        overwrite: bool = False, monitor=None, solver: str | None = None):
    """Run a scene and write its run file; returns the path of the run file.

    Parameters
    ----------
    scene : a Scene, or the path of a scene file
    out : path of the HDF5 run file to write
    progress : show a progress bar (loading steps, with iterations and residual)
    overwrite : replace an existing run file
    solver : run with this solver instead of the scene's (gem, dem, pymunk)
    monitor : optional callable(done, total, iterations, residual, stress_error), called
        about twice a second during a step and once after each step (done = completed
        loading steps); for progress shown by another process

    Bad input raises InputError before any file is written. A solver failure raises after
    marking the run file "failed" with its reason; completed steps stay readable.
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    if solver is not None:
        scene = scene.with_solver(solver)
    out = Path(out)
    if out.exists() and not overwrite:
        raise InputError(f"{out}: run file exists (pass --overwrite to replace it)")
    if not out.parent.exists():
        raise InputError(f"{out}: folder {out.parent} does not exist")
    state = initial_state(scene)
    solver = make_solver(scene, state)
    total = count_steps(scene)
    attrs = {"solver": solver.name, "solver_kind": scene.solver.name, "scene_name": scene.name,
             **_versions()}
    if scene.specimen.from_run is not None:
        attrs["started_from"] = f"{scene.specimen.from_run} step {scene.specimen.from_step}"
        # the recorded state's shear strain, from which this run's own stages count theirs
        attrs["start_gamma"] = float(state.eps[1] - state.eps[0])
    # the file says "running" until finish(): a crash never leaves it looking complete
    try:
        writer = RunWriter(out, scene_text=scene.text, attrs=attrs, **record.fields(scene, state))
    except OSError as e:
        raise InputError(f"{out}: cannot create the run file ({e.strerror or e})") from None
    bar = tqdm(total=total, unit="step", disable=not progress, file=sys.stderr,
               dynamic_ncols=True, desc=scene.name)
    try:
        for step in programme(scene):
            bar.set_postfix_str(f"stage {step.stage + 1} {step.kind}")

            def report(it, res, serr, bar=bar, shown=[0.0], done=state.step):
                now = time.monotonic()
                if now - shown[0] > 0.5:  # throttle: a step may report thousands of times
                    shown[0] = now
                    if progress:
                        bar.set_postfix_str(f"stage {step.stage + 1} {step.kind}: {it} it, "
                                            f"|F| {res:.3g} dyn, stress err {serr:.3g}")
                    if monitor is not None:
                        monitor(done, total, it, res, serr)
            law = law_table(scene, step.friction)
            start = energy.snapshot(state, law)
            stats = solver.solve_step_inplace(
                state, step, progress=report if (progress or monitor) else None)
            if (state.step % scene.output.every == 0) or step.last_of_stage:
                en = energy.step_energy(start, state, law)
                rec = record.measure(scene, state, step, stats, law, en)
                record.check_finite(rec, state.step)
                writer.append_step(**rec)
            bar.update(1)
            if monitor is not None:
                monitor(state.step, total, stats.iterations, stats.residual, stats.stress_error)
        writer.finish("complete")
    except GemlabError as e:
        writer.finish("failed", str(e))
        raise
    except KeyboardInterrupt:
        writer.finish("interrupted", "interrupted by the user")
        raise
    finally:
        bar.close()
        writer.close()
    return out
