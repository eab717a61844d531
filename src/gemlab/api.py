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

from granular import energy, guards, record, solvers
from granular.errors import GemlabError, InputError, RunFileError
from granular.protocols import STAGE_KINDS, programme, until_met
from granular.files import RunLock, check_output_file
from granular.runfile import RunWriter, open_run, require_record
from granular.scene import Scene, load_scene
from granular.contact.law import DISC_DISC, KN, law_table
from granular.start import initial_state, restore_state

__all__ = ["load_scene", "run", "open_run", "make_solver"]


def make_solver(scene: Scene, state=None):
    """The solver the scene names (`solver.name`, one of granular.solvers.SOLVERS: gem, dem
    or pymunk), for a run from `state` (a dynamic solver takes its masses and critical
    time step from it; None: the scene's initial state)."""
    if state is None and solvers.kind_of(scene).dynamic:
        state = initial_state(scene)
    return solvers.make_solver(scene, state)


def _versions() -> dict:
    """The package's version and those of every dependency that can change a result."""
    from importlib.metadata import PackageNotFoundError, version
    out = {}
    for key, dist in (("gemlab_version", "gemlab"), ("numpy", "numpy"), ("numba", "numba"),
                      ("llvmlite", "llvmlite"), ("scipy", "scipy"), ("h5py", "h5py"),
                      ("pymunk", "pymunk"), ("pandas", "pandas")):
        try:
            out[key] = version(dist)
        except PackageNotFoundError:
            out[key] = "unknown"
    import h5py
    out["hdf5"] = h5py.version.hdf5_version
    out["python"] = platform.python_version()
    return out


def _host() -> dict:
    """What differs between two runs of one scene: stored apart from the run's content."""
    import datetime
    import socket
    return {"hostname": socket.gethostname(), "platform": platform.platform(),
            "started_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(
                timespec="seconds"),
            "command": " ".join(sys.argv)[:1000]}


def run(scene: Scene | str | os.PathLike, out: str | os.PathLike, *, progress: bool = True,
        overwrite: bool = False, monitor=None, solver: str | None = None,
        resume: bool = False):
    """Run a scene and write its run file; returns the path of the run file.

    Parameters
    ----------
    scene : a Scene, or the path of a scene file
    out : path of the HDF5 run file to write
    progress : show a progress bar (loading steps, with iterations and residual)
    overwrite : replace an existing run file
    solver : run with this solver instead of the scene's (gem, dem, pymunk)
    resume : go on with the run file `out` from its last complete step (a run that was
        killed, interrupted or failed), or start it when there is none. The resumed run
        file is, outside its host group, the one an uninterrupted run writes, bit for bit.
    monitor : optional callable(done, total, iterations, residual, stress_error), called
        about twice a second during a step and once after each step (done = completed
        loading steps); for progress shown by another process

    Every step starts from its state as read back from the run file
    (granular.start.restore_state), in an uninterrupted run too: that is what makes a
    resumed run the same. Bad input raises InputError before any file is written. A
    solver failure raises after marking the run file "failed" with its reason; completed
    steps stay readable. A file that cannot be written (a full disk, a read-only file
    system) raises RunFileError; the steps written before stay readable.
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    if solver is not None:
        scene = scene.with_solver(solver)
    sp = scene.specimen
    out = check_output_file(out, what="run file", inputs={
        "the scene file": scene.path, "the scene's packing file": sp.packing,
        "the run file it starts from (specimen.from_run or --from)": sp.from_run})
    if not out.parent.exists():
        raise InputError(f"{out}: folder {out.parent} does not exist")
    steps = list(programme(scene))
    # NOTE: one writer per run file: the lock is taken before the file is looked at and
    # held until the run ends (granular.files.RunLock)
    with RunLock(out):
        if resume and out.exists():
            opened = _reopen(scene, out, steps)
            if opened is None:  # complete already
                return out
        else:
            if out.exists() and not overwrite and not resume:
                raise InputError(f"{out}: run file exists (pass --overwrite to replace it, "
                                 "or --resume to go on with it)")
            if out.exists():
                _check_replaceable(out)
            opened = _create(scene, out, len(steps))
        return _walk(scene, out, steps, opened, progress, monitor)


def _check_replaceable(out: Path) -> None:
    """--overwrite replaces a gemlab run file only."""
    try:
        with open_run(out):
            pass
    except InputError as e:
        why = str(e).removeprefix(f"{out}: ")
        raise InputError(f"{out}: --overwrite replaces only a gemlab run file, and this file "
                         f"is not one ({why}); remove it yourself if it should go") from None


def _walk(scene, out: Path, steps, opened, progress, monitor) -> Path:
    """The loading steps not yet done, each solved and appended to the run file."""
    total = len(steps)
    writer, state, done, static, solver = opened
    bar = tqdm(total=total, initial=done, unit="step", disable=not progress, file=sys.stderr,
               dynamic_ncols=True, desc=scene.name)
    triggers = {k: s.values["until"] for k, s in enumerate(scene.stages) if "until" in s.values}
    history = _stage_history(writer, triggers)  # of the recorded steps, a resume's too
    # stage -> the loading step after which its trigger ended it
    ended = {k: int(history[k]["loading_step"][-1]) for k in triggers
             if _until_met(scene, k, triggers, history)}
    try:
        for step in steps[done:]:
            if step.stage in ended:  # its until trigger has ended the stage
                state.step += 1
                bar.update(1)
                continue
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
            start = energy.snapshot(state, law) if scene.output.energy else None
            kinetic = guards.kinetic_energy(state, getattr(solver, "m", None))
            stats = solver.solve_step_inplace(
                state, step, progress=report if (progress or monitor) else None)
            en = energy.step_energy(start, state, law) if start is not None else None
            # NOTE: pymunk's rigid contacts store no elastic energy (its forces are impulses
            # over dt), so its energy balance is no guard; its velocities are checked
            guards.check_state(state, state.step,
                               en[1] if en is not None
                               and solvers.kind_of(scene).elastic_contacts else None,
                               guards.stopping_energy(state, stats.residual, law[DISC_DISC, KN]),
                               kinetic)
            if (state.step % scene.output.every == 0) or step.last_of_stage:
                rec = record.measure(scene, state, step, stats, law, en)
                record.check_finite(rec, state.step)
                k = _append(writer, out, rec, state.step)
                # the next step starts from the state as stored, as a resumed run does
                data = writer.read_step(k)
                state = restore_state(scene, static, data, step.friction)
                if step.stage in triggers:
                    _add_history(history, data["scalars"])
                    if _until_met(scene, step.stage, triggers, history):
                        ended[step.stage] = state.step
            bar.update(1)
            if monitor is not None:
                monitor(state.step, total, stats.iterations, stats.residual, stats.stress_error)
        writer.finish("complete", "; ".join(
            f"stage {k + 1} ({scene.stages[k].kind}) ended by its until trigger after "
            f"loading step {at} of {total}" for k, at in ended.items()))
    except GemlabError as e:
        _finish_quietly(writer, "failed", str(e))
        raise
    except KeyboardInterrupt:
        _finish_quietly(writer, "interrupted", "interrupted by the user")
        raise
    finally:
        bar.close()
        try:
            writer.close()
        except OSError:  # the disk that refused the step refuses the close too
            pass
    return out


def _stage_history(writer, triggers) -> dict:
    """The recorded values that stages' until triggers look at (q, gamma, u), per stage,
    from the steps already in the run file (a resumed run's)."""
    history: dict = {}
    if triggers:
        for k in range(writer.n_steps):
            _add_history(history, writer.read_step(k)["scalars"])
    return history


def _add_history(history: dict, sc: dict) -> None:
    h = history.setdefault(int(sc["stage"]), {"q": [], "gamma": [], "u": [], "loading_step": [],
                                              "sigma_xy": [], "gamma_xy": []})
    for name in h:
        if name in sc:
            h[name].append(float(sc[name]))


def _until_met(scene, k: int, triggers: dict, history: dict) -> bool:
    """Whether stage k's until trigger is met by its recorded steps. NOTE: it sees recorded
    steps only (output.every), so that a resumed run decides as the uninterrupted one."""
    h = history.get(k)
    if k not in triggers or not h or not h["q"]:
        return False
    stage = scene.stages[k]
    if STAGE_KINDS[stage.kind].cell_shear:  # a cell's simple shear: tau against gamma_xy
        return until_met(triggers[k], stage.values.get("sigma_n", 1.0),
                         [-t for t in h["sigma_xy"]], h["gamma_xy"], h["u"] or None)
    sigma0 = stage.values.get("p", 1.0)
    return until_met(triggers[k], sigma0, h["q"], h["gamma"], h["u"] or None)


def _append(writer, out, rec, step_no) -> int:
    try:
        return writer.append_step(**rec)
    except OSError as e:
        n = writer.n_steps
        raise RunFileError(f"{out}: cannot write loading step {step_no} "
                           f"({_os_reason(e)}); the {n} step{'s' if n != 1 else ''} "
                           "recorded before it stay readable", broken=writer.broken) from None


def _os_reason(e: BaseException) -> str:
    import errno
    import re
    text = " ".join((getattr(e, "strerror", None) or str(e)).split())
    if len(text) > 200:
        text = text[:197] + "..."
    code = getattr(e, "errno", None)
    if not code:  # HDF5's own text of a failed write(): "... errno = 27, error message ..."
        m = re.search(r"errno = (\d+)", str(e))
        code = int(m.group(1)) if m else None
    if code in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
        return f"the disk is full: {os.strerror(code)}"
    if code in (errno.EROFS, errno.EACCES, errno.EPERM):
        return f"the file became read-only: {os.strerror(code)}"
    return text


def _finish_quietly(writer, status, reason) -> None:
    """Record how the run ended when the file still takes it (not on a full disk)."""
    try:
        writer.finish(status, reason)
    except (OSError, RuntimeError):
        pass


def _attrs(scene, solver, state, total) -> dict:
    attrs = {"solver": solver.name, "solver_kind": scene.solver.name, "scene_name": scene.name,
             "total_steps": total, **_versions()}
    if scene.specimen.from_run is not None:
        attrs["started_from"] = f"{scene.specimen.from_run} step {scene.specimen.from_step}"
        # the recorded state's shear strain, from which this run's own stages count theirs
        attrs["start_gamma"] = float(state.eps[1] - state.eps[0])
        if state.cell:  # and a periodic cell's shear, which its simple shear counts from
            attrs["start_gamma_xy"] = float(state.gamma_xy)
    return attrs


def _reopen(scene, out: Path, steps):
    """The run file `out` made ready to go on: (writer, state, loading steps done, static,
    solver), or None when the run is complete. The complete steps are copied to a new file beside
    it, which replaces it when the copy is whole; a kill during the copy leaves `out` as it
    was."""
    from granular.runfile import HOST
    with open_run(out) as rf:
        require_record(rf)
        # NOTE: a complete file gets the same identity checks as an unfinished one: a
        # resume with another scene, solver or versions is refused, never "nothing to do"
        if rf.scene_text != scene.text:
            raise InputError(f"{out}: --resume: the run file was made from another scene "
                             "text than this one (start again with --overwrite)")
        if rf.format_version < 2 or "loading_step" not in rf.fields["scalars"]:
            raise InputError(f"{out}: --resume: the run file was written by an older gemlab "
                             "that did not keep what a run goes on from")
        if rf.n_steps == 0 and rf.status != "complete":  # killed before its first step
            rf.close()
            out.unlink()
            return _create(scene, out, len(steps))
        vers = _versions()
        changed = [f"{k} {rf.attrs.get(k)} -> {v}" for k, v in vers.items()
                   if rf.attrs.get(k) != v]
        if changed:
            raise InputError(f"{out}: --resume: versions changed since the run began "
                             f"({', '.join(changed)}); the resumed run would not be the same "
                             "run (start again with --overwrite)")
        n = rf.n_steps
        if n == 0:  # complete with no step recorded: nothing to check it against
            return _nothing_to_resume(out, n)
        last = rf.step(n - 1)
        done = int(last["scalars"]["loading_step"])
        if not 1 <= done <= len(steps):
            raise InputError(f"{out}: --resume: its last step says {done} loading steps "
                             f"were done, the scene has {len(steps)}")
        static = dict(rf.static)
        state = restore_state(scene, static, last, steps[done - 1].friction)
        solver = make_solver(scene, state)
        if rf.attrs.get("solver") != solver.name:
            raise InputError(f"{out}: --resume: the run file is a {rf.attrs.get('solver')} "
                             f"run, this one would be {solver.name}")
        decl = record.fields(scene, state)
        for g, key in (("scalars", "scalar_fields"), ("grains", "grain_fields"),
                       ("contacts", "contact_fields"), ("walls", "wall_fields")):
            if sorted(rf.fields[g]) != sorted(decl[key]):
                raise InputError(f"{out}: --resume: its {g} fields are not those this scene "
                                 "records (start again with --overwrite)")
        if rf.status == "complete":
            return _nothing_to_resume(out, n)
        host = dict(rf.host)
        host["resumes"] = int(host.get("resumes", 0)) + 1
        host[f"resumed_{host['resumes']}"] = (f"{_host()['started_utc']} after step {n} "
                                              f"(loading step {done})")
        tmp = out.with_name(out.name + ".resume-tmp")
        decl["static"] = static

        def refused(e, broken=False):
            return RunFileError(f"{out}: --resume cannot copy its {n} complete steps to "
                                f"{tmp.name} beside it ({_os_reason(e)}); the run file is "
                                "as it was", broken=broken)
        try:
            writer = RunWriter(tmp, scene_text=rf.scene_text, attrs=dict(rf.attrs),
                               host_attrs=host, **decl)
        except (OSError, RuntimeError) as e:  # a full disk, inside HDF5: one line of ours
            tmp.unlink(missing_ok=True)
            raise refused(e) from None
        try:
            host_fields = {name: rf.field(HOST, name) for name in rf.fields.get(HOST, [])}
            for k in range(n):
                writer.append_step(**rf.step(k),
                                   host={name: v[k] for name, v in host_fields.items()})
        except (OSError, RuntimeError) as e:
            broken = writer.broken
            writer.close()
            tmp.unlink(missing_ok=True)
            raise refused(e, broken) from None
        except BaseException:
            writer.close()
            tmp.unlink(missing_ok=True)
            raise
    os.replace(tmp, out)  # the copy is whole: it becomes the run file
    writer.path = out
    return writer, state, done, static, solver


def _nothing_to_resume(out: Path, n: int) -> None:
    sys.stderr.write(f"gemlab: {out}: the run is complete ({n} steps); nothing to resume\n")


def _create(scene, out: Path, total: int):
    """A new run file for the scene, from its initial state: (writer, state, 0 loading
    steps done, static, solver). The file says "running" until finish(): a crash never
    leaves it looking complete."""
    state = initial_state(scene)
    solver = make_solver(scene, state)
    decl = record.fields(scene, state)
    try:
        writer = RunWriter(out, scene_text=scene.text,
                           attrs=_attrs(scene, solver, state, total), host_attrs=_host(),
                           **decl)
    except OSError as e:
        raise InputError(f"{out}: cannot create the run file ({e.strerror or e})") from None
    return writer, state, 0, decl["static"], solver
