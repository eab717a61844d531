"""The `gemlab` command (also `python -m gem` and `python -m gemlab`): a thin layer over the API.

Exit status: 0 done; 1 a run that could not finish (the run file keeps every completed
step and says why); 2 bad input (one line on stderr naming what is wrong).
"""
from __future__ import annotations

import argparse
import sys

from granular.errors import GemlabError, InputError, RunFileError
from granular.scene import METHODS
from granular.solvers import SOLVERS

EXAMPLES = {
    "run": "examples:\n  gemlab run scenes/isotropic_paper.toml --out reports/iso.h5\n"
           "  gemlab run scenes/isotropic_paper.toml --solver dem --out reports/iso_dem.h5\n"
           "  gemlab run shear.toml --solver dem --from reports/iso.h5 --out shear_dem.h5\n"
           "  gemlab run scenes/undrained_cyclic_paper.toml --method twolevel --out cyc.h5\n"
           "  gemlab run scenes/undrained_cyclic_paper.toml --out cyc.h5 --resume  # after a crash",
    "check": "example:\n  gemlab check scenes/isotropic_paper.toml",
    "info": "examples:\n  gemlab info reports/iso.h5\n"
            "  gemlab info reports/iso.h5 --verify   # read and check every step",
    "pack": "example:\n  gemlab pack scenes/isotropic_paper.toml --out packing.csv",
    "report": "example:\n  gemlab report reports/paper/undrained_cyclic_paper.h5 --out reports/paper",
    "paper": "examples:\n  gemlab paper --out reports/paper\n"
             "  gemlab paper --seeds 1 --out reports/paper1          # one seed only\n"
             "  gemlab paper --preparation-friction 15 --seeds 1-5 --out reports/prep15\n"
             "  gemlab paper --preparation-friction 17.5,15 --out reports/preps\n"
             "  gemlab paper --seeds 1 --method jacobi --out reports/paper_jacobi  # the paper's release",
    "sweep": "examples:\n  gemlab sweep sweeps/liquefaction_curve.toml      # reports/sweeps/liquefaction_curve\n"
             "  gemlab sweep sweeps/liquefaction_curve.toml --scheduler tcp://head:8786\n"
             "  gemlab report reports/sweeps/liquefaction_curve   # the curve of a finished sweep",
    "export": "example:\n  gemlab export reports/paper/undrained_cyclic_paper.h5 --vtk reports/vtk\n"
              "  paraview reports/vtk/undrained_cyclic_paper.pvd",
    "compare": "examples:\n  gemlab compare                         # reports/comparison\n"
               "  gemlab compare --quick --out /tmp/cmp  # a small instance, about 5 min\n"
               "  gemlab compare --discs 400 --cycles 4 --out reports/comparison400\n"
               "  gemlab compare --method jacobi --out reports/comparison_jacobi  # the paper's release\n"
               "  gemlab compare --report-only --out reports/comparison  # the report again",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # usage errors: one line, status 2
        sys.stderr.write(f"gemlab: {message} (see gemlab --help)\n")
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="gemlab", formatter_class=argparse.RawDescriptionHelpFormatter,
                 description="Granular element method (Kishino) for 2D disc assemblies.",
                 epilog="example:\n  gemlab run scenes/isotropic_paper.toml --out iso.h5\n"
                        "  gemlab info iso.h5")
    sub = ap.add_subparsers(dest="cmd", metavar="COMMAND", parser_class=_Parser)
    fmt = argparse.RawDescriptionHelpFormatter

    p = sub.add_parser("run", help="run a scene, write an HDF5 run file", epilog=EXAMPLES["run"],
                       formatter_class=fmt,
                       description="Bring the scene's packing through its loading programme "
                                   "and write each loading step's equilibrium state.")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--out", required=True, help="run file to write (HDF5)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run file")
    p.add_argument("--resume", action="store_true",
                   help="go on with --out from its last complete step (after a kill, crash "
                        "or failure; with the same scene and options), or start it when it "
                        "does not exist; the result is the uninterrupted run's, bit for bit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--solver", choices=tuple(SOLVERS), default=None,
                   help="run with this solver instead of the scene's solver.name: " + "; ".join(
                       f"{k.name}, {k.summary}" for k in SOLVERS.values()))
    p.add_argument("--method", choices=METHODS, default=None,
                   help="GEM's release instead of the scene's solver.method (the run file's "
                        "scene text says which): jacobi, the paper's release as it stands "
                        "(landing and affine start off); twolevel; fire, FIRE with the "
                        "landing, the preparation stages by the paper's release")
    p.add_argument("--from", dest="from_run", metavar="RUN.h5", default=None,
                   help="start from a recorded step of this run file (any solver's) instead "
                        "of the scene's specimen")
    p.add_argument("--from-step", type=int, default=-1, metavar="K",
                   help="with --from: the recorded step, 0-based, negative from the end "
                        "(default -1, the last)")

    p = sub.add_parser("check", help="validate a scene file", epilog=EXAMPLES["check"],
                       formatter_class=fmt, description="Validate a scene and build its packing; "
                       "print the disc count, void ratio and loading steps.")
    p.add_argument("scene", help="scene file (TOML)")

    p = sub.add_parser("info", help="describe a run file", epilog=EXAMPLES["info"],
                       formatter_class=fmt,
                       description="Print a run file's status and progress, the versions "
                       "it was made with, its host, its content digest (equal for runs that "
                       "are bit-identical), its last steps and its scene.")
    p.add_argument("run", help="run file (HDF5)")
    p.add_argument("--verify", action="store_true",
                   help="read every step of every dataset and check it: the checksums, the "
                        "attributes against the arrays, every value within what its writer "
                        "declared (finite, indices within the grains); exit 2 naming the "
                        "step and dataset of the first damage")
    p.add_argument("--quiet", action="store_true", help="no progress bar (with --verify)")

    p = sub.add_parser("pack", help="write a scene's packing as CSV", epilog=EXAMPLES["pack"],
                       formatter_class=fmt, description="Generate the scene's artificial packing "
                       "and write it as CSV (x, y, r in cm; the wall box in the header).")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--out", required=True, help="CSV file to write")

    p = sub.add_parser("report", help="figures and tables of a finished cyclic or biaxial "
                       "run",
                       epilog=EXAMPLES["report"], formatter_class=fmt,
                       description="Rebuild the paper's figures (5-10), Table 2 and summary.md "
                       "from a run file, without rerunning it; for a run whose last stage is "
                       "biaxial, its stress ratio, volume change and summary (peak, residual, "
                       "dilatancy).")
    p.add_argument("run", help="run file (HDF5) of a scene ending in a cyclic or biaxial "
                                "stage, or the folder of a finished sweep (the liquefaction "
                                "resistance curve)")
    p.add_argument("--out", help="folder for the report (default: beside the run file)")
    p.add_argument("--seeds", nargs="+", metavar="RUN.h5", default=None,
                   help="run files of the other seeds of the same preparation, for the seed "
                        "table of summary.md (gemlab paper writes them to DIR/seeds/)")
    p.add_argument("--no-animation", action="store_true",
                   help="leave out animation.gif (the force network and the stress path step "
                        "by step; about a quarter of a second a frame)")

    p = sub.add_parser("paper", help="run the paper's undrained cyclic test and report it",
                       epilog=EXAMPLES["paper"], formatter_class=fmt,
                       description="Run scenes/undrained_cyclic_paper.toml (or --scene) for "
                       "several seeds of its preparation, in parallel with progress shown; "
                       "write the first seed's figures and Table 2, and summary.md with the "
                       "onset of every seed. A seed that stops (no convergence) keeps its "
                       "completed steps and is reported as stopped.")
    p.add_argument("--out", default="reports/paper", help="output folder (default reports/paper)")
    p.add_argument("--scene", default=None, help="scene to run instead of the paper's")
    p.add_argument("--seeds", default=None,
                   help="specimen seeds, e.g. 1-5 or 1,3,7 (default: the scene's seed and the "
                        "next four); the first gives the figures")
    p.add_argument("--jobs", type=int, default=None,
                   help="runs at once (default: the number of cores, at most the seeds)")
    p.add_argument("--preparation-friction", default=None, metavar="DEG[,DEG...]",
                   help="replace the scene's materials.preparation_friction_deg [deg]; a list "
                        "runs every seed of each preparation, side by side in summary.md")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="GEM's release (default fire: FIRE on the paper's moves with the "
                        "landing, the specimen consolidated by the paper's release; "
                        "docs/performance.md, Defaults); jacobi: the paper's release "
                        "throughout, as it stands; twolevel")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("sweep", help="many runs of one base scene on Dask: a parameter study",
                       epilog=EXAMPLES["sweep"], formatter_class=fmt,
                       description="Run every combination ([grid]) or every entry ([[runs]]) "
                       "of a sweep file's parameters on a Dask cluster (local worker processes "
                       "by default), one run file each; runs finished before are skipped, runs "
                       "cut short go on from their last step. Writes results.csv and "
                       "results.parquet, one row per run (docs/sweeps.md).")
    p.add_argument("sweep", help="sweep file (TOML)")
    p.add_argument("--out", default=None,
                   help="output folder (default reports/sweeps/NAME)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler instead of a local cluster")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the local cluster (default: the number of cores)")
    p.add_argument("--retry-failed", action="store_true",
                   help="run again the runs that failed (by default they are kept, with "
                        "their reason)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("export", help="a run as VTK files for ParaView",
                       epilog=EXAMPLES["export"], formatter_class=fmt,
                       description="Write every recorded step of a run file as VTK PolyData "
                       "files (grains as points, contacts as lines between centres, the walls) "
                       "and a .pvd time series that ParaView opens (docs/export.md).")
    p.add_argument("run", help="run file (HDF5)")
    p.add_argument("--vtk", required=True, metavar="DIR", help="folder to write the files to")

    p = sub.add_parser("compare", help="GEM against the DEM and pymunk: the comparison report",
                       epilog=EXAMPLES["compare"], formatter_class=fmt,
                       description="Consolidate one packing of the paper's material with GEM, "
                       "then compare GEM, the explicit DEM and pymunk from that state: "
                       "movement directions, equilibrium accuracy, error against run time, "
                       "the cyclic undrained response, and the stiff and extreme cases. "
                       "Writes report.md, report.html and the CSV tables behind them.")
    p.add_argument("--out", default="reports/comparison",
                   help="output folder (default reports/comparison)")
    p.add_argument("--scene", default=None,
                   help="the undrained cyclic scene whose material and programme are used "
                        "(default scenes/undrained_cyclic_paper.toml)")
    p.add_argument("--discs", type=int, default=None, help="packing size (default 150)")
    p.add_argument("--cycles", type=int, default=None,
                   help="cycles of the paper's programme (default 2)")
    p.add_argument("--seed", type=int, default=None, help="packing seed (default 1)")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="GEM's release (default fire: FIRE with the landing on the paper's "
                        "specimen, and FIRE throughout the suite; jacobi: the paper's release)")
    p.add_argument("--quick", action="store_true",
                   help="a small instance (40 discs, 1 cycle, short sweeps, 5 suite cases)")
    p.add_argument("--report-only", action="store_true",
                   help="write the report of a finished --out folder again (from its "
                        "results.pkl), running nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def main(argv=None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    if args.cmd is None:
        ap.print_help()
        return 2
    try:
        return _COMMANDS[args.cmd](args)
    except InputError as e:
        sys.stderr.write(f"gemlab: {e}\n")
        return 2
    except RunFileError as e:
        sys.stderr.write(f"gemlab: {e}\n")
        if e.broken:  # HDF5 would crash in its exit clean-up of the file it failed to write
            import os
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(1)
        return 1
    except GemlabError as e:
        sys.stderr.write(f"gemlab: {e}\n")
        return 1
    except BrokenPipeError:  # e.g. gemlab info RUN.h5 | head
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:  # the disk, not the input: a file that cannot be read or written
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        sys.stderr.write(f"gemlab: {where}{e.strerror or e}\n")
        return 1
    except KeyboardInterrupt:
        sys.stderr.write("gemlab: interrupted\n")
        return 130


def _run(args) -> int:
    from gemlab.api import run
    from granular.runfile import open_run
    scene = args.scene
    if args.method is not None or args.from_run is not None:
        from dataclasses import replace
        from pathlib import Path

        from gemlab.paper import variant_text
        from granular.scene import load_scene, parse_scene
        scene = load_scene(args.scene)
        if args.method is not None:
            scene = parse_scene(variant_text(scene, method=args.method), src=str(args.scene),
                                base=Path(scene.path).parent, path=Path(scene.path))
        if args.from_run is not None:
            scene = replace(scene, specimen=replace(scene.specimen,
                                                    from_run=Path(args.from_run),
                                                    from_step=args.from_step))
    if args.resume and args.overwrite:
        raise InputError("--resume and --overwrite: choose one")
    out = run(scene, args.out, progress=not args.quiet, overwrite=args.overwrite,
              solver=args.solver, resume=args.resume)
    with open_run(out) as rf:
        last = rf.steps.iloc[-1]
        print(f"{out}: {rf.n_steps} steps, status {rf.status}; last step: p = {last['p']:.5g} "
              f"dyn/cm, q = {last['q']:.4g} dyn/cm, e = {last['void_ratio']:.4f}, "
              f"Z = {last['coordination']:.3f} (non-rattlers {last['coordination_nr']:.3f}), "
              f"{int(rf.steps['iterations'].sum())} iterations, "
              f"{rf.steps['seconds'].sum():.1f} s")
    return 0


def _check(args) -> int:
    from granular.protocols import count_steps
    from granular.scene import load_scene
    from granular.start import initial_state
    from granular import analysis
    scene = load_scene(args.scene)
    st = initial_state(scene)
    free = int((~st.kinematic).sum())
    print(f"{args.scene}: scene \"{scene.name}\" is valid: {free} discs"
          f"{f' + {int(st.kinematic.sum())} boundary discs' if st.kinematic.any() else ''}, "
          f"initial void ratio {analysis.void_ratio(st):.4f}, {len(scene.stages)} stages, "
          f"{count_steps(scene)} loading steps")
    return 0


def _info(args) -> int:
    from granular.runfile import open_run, require_record
    with open_run(args.run) as rf:
        if args.verify:
            require_record(rf)
            _verify(rf, args)
            return 0
        steps = rf.steps
        done = int(steps["loading_step"].iloc[-1]) if rf.n_steps and "loading_step" in steps \
            else rf.n_steps
        total = rf.attrs.get("total_steps")
        where = f"loading step {done}" + (f" of {total}" if total else "")
        status = {"complete": "complete" + (f" ({rf.reason})" if rf.reason else ""),
                  "running": f"interrupted at {where} (the writer never finished: killed, "
                             "crashed, or still running); go on with gemlab run SCENE --out "
                             f"{args.run} --resume",
                  "interrupted": f"interrupted at {where}: {rf.reason}",
                  "failed": f"failed after {where}: {rf.reason}"}[rf.status]
        print(f"{args.run}: {rf.attrs.get('solver', '?')} run of scene "
              f"\"{rf.attrs.get('scene_name', '?')}\", {rf.n_grains} discs")
        print(f"status: {status}")
        print(f"progress: {rf.n_steps} steps recorded, {done} loading steps done"
              + (f" of {total} ({100.0 * done / total:.0f}%)" if total else ""))
        if "started_from" in rf.attrs:
            print(f"started from: {rf.attrs['started_from']}")
        skip = {"solver", "solver_kind", "scene_name", "total_steps", "started_from",
                "start_gamma", "start_gamma_xy"}
        vers = ", ".join(f"{k.removesuffix('_version')} {v}" for k, v in rf.attrs.items()
                         if k not in skip)
        print(f"versions: {vers}")
        if rf.host:
            print("host (not part of the content): " + ", ".join(
                f"{k} {v}" for k, v in rf.host.items()))
        print(f"content digest: {rf.digest()}")
        if rf.n_steps:
            cols = [c for c in ("loading_step", "stage", "iterations", "residual",
                                "unbalanced_ratio", "p", "q", "u", "void_ratio",
                                "coordination", "seconds") if c in steps]
            print(steps[cols].tail(10).to_string())
        print("scene:")
        print("    " + rf.scene_text.rstrip("\n").replace("\n", "\n    "))
    return 0


def _verify(rf, args) -> None:
    """gemlab info --verify: read every step of every dataset, checking it."""
    from tqdm import tqdm
    with tqdm(total=rf.n_steps, unit="step", disable=args.quiet, file=sys.stderr,
              desc="verify") as bar:
        n = rf.verify(progress=lambda k, total: bar.update(1))
    how = ("every step's checksums (one a field; SHA-256 of the scene and static arrays), "
           if n["checksums"] else
           (f"no checksums (a run file of format {rf.format_version}, from before them), "
            if rf.format_version < 3 else "no checksums (written without them), "))
    print(f"{args.run}: verified, {rf.status}: {n['steps']} steps, {n['contact_rows']} contact "
          f"rows, {n['values']:,} values read; {how}the attributes against the arrays, every "
          f"value within what its writer declared; content digest {rf.digest()}")


def _pack(args) -> int:
    from granular.files import check_output_file
    from granular.packing import is_packing_csv, write_csv
    from granular.scene import load_scene
    from granular.state import specimen_packing
    scene = load_scene(args.scene)
    out = check_output_file(args.out, what="packing file", inputs={
        "the scene file": args.scene, "the scene's packing file": scene.specimen.packing})
    if out.exists() and not is_packing_csv(out):
        raise InputError(f"{out}: exists and is not a gemlab packing file; pack replaces only "
                         "its own output (remove it yourself if it should go)")
    pk = specimen_packing(scene)
    write_csv(out, pk)
    print(f"{args.out}: {pk.n} discs")
    return 0


def _report(args) -> int:
    from pathlib import Path
    from gemlab.report import cyclic_report
    from granular.runfile import open_run, require_record
    from gemlab.sweep_report import curve_report, is_sweep_dir
    from granular.files import check_output_dir
    if args.out is not None:
        check_output_dir(args.out, what="report folder")
    if is_sweep_dir(args.run):
        if args.seeds:
            raise InputError("--seeds: a sweep's curve takes its seeds from the sweep")
        from gemlab.study_report import study_report
        from gemlab.sweep_report import read_results
        res = read_results(args.run)
        # NOTE: a sweep over the cyclic stress ratio gives the liquefaction curve; any
        # other sweep of a cyclic scene, the study of the paper's figures by cell
        if "param_csr" in res.columns and res["param_csr"].nunique() > 1:
            files = curve_report(args.run, args.out)
            print(f"{files['figure']}: liquefaction resistance curve written (tables "
                  f"{files['table']}, {files['summary']})")
        else:
            files = study_report(args.run, args.out)
            print(f"{files['figure']}: the paper's figures over {files['cells']} cells "
                  f"written (tables {files['table']}, {files['summary']})")
        return 0
    out = Path(args.out) if args.out is not None else Path(args.run).with_suffix("")
    rows = None
    for f in [args.run, *(args.seeds or [])]:
        # a missing, unreadable or damaged file: one line, before any output
        with open_run(f) as rf:
            require_record(rf)
            rf.verify()
            if f is args.run:
                last_kind = _last_stage_kind(rf)
    if last_kind == "biaxial":
        if args.seeds:
            raise InputError("--seeds: a biaxial report is of one run")
        from gemlab.biaxial_report import biaxial_report
        n = biaxial_report(args.run, out)
        print(f"{out}: report written; peak stress ratio {n['peak_ratio']:.4f} (friction "
              f"angle {n['peak_phi_deg']:.1f} deg), residual {n['residual_ratio']:.4f}, "
              f"dilatancy at the peak {n['dilatancy_at_peak']:.3f}")
        return 0
    if args.seeds:
        from gemlab.paper import seed_outcome
        rows = [seed_outcome(f) for f in [args.run, *args.seeds]]
    from gemlab.animation import write_animation
    n = cyclic_report(args.run, out, seeds=rows,
                      animation=None if args.no_animation else write_animation)
    _print_report(out, n)
    return 0


def _last_stage_kind(rf) -> str:
    from granular.scene import parse_scene
    return parse_scene(rf.scene_text, src=str(rf.path)).stages[-1].kind


def _print_report(out, n):
    def at(key):
        k = n[key]
        return f"step {k} (cycle {n[key + '_cycle']})" if k else "not reached"
    print(f"{out}: report written; u/sigma_0 >= 0.9 at {at('ru_0.9')}, double-amplitude "
          f"shear strain >= 5% at {at('da_5pct')}, first large shear strain at "
          f"{at('large_strain')}; "
          + ("top steps of Table 2: " + ", ".join(str(r["step"]) for r in n["table2_top3"])
             if n["table2_top3"] is not None
             else "no Table 2: the run has no energy ([output] energy = false)"))


def _paper(args) -> int:
    import os
    from pathlib import Path
    from gemlab.paper import parse_seeds, run_paper
    from granular.files import check_output_dir
    check_output_dir(args.out, what="report folder")
    scene = Path(args.scene or "scenes/undrained_cyclic_paper.toml")
    if not scene.exists():
        raise InputError(f"{scene}: scene not found (run from the repository root, or pass "
                         "--scene)")
    seeds = parse_seeds(args.seeds) if args.seeds is not None else None
    frictions = None
    if args.preparation_friction is not None:
        try:
            frictions = [float(v) for v in args.preparation_friction.split(",")]
        except ValueError:
            raise InputError(f"--preparation-friction: expected numbers such as 15 or 17.5,15, "
                             f"got {args.preparation_friction!r}") from None
        bad = [f for f in frictions if not 0 <= f < 90]
        if bad:
            raise InputError(f"--preparation-friction: must be in [0, 90) deg, got {bad[0]:g}")
    jobs = args.jobs if args.jobs is not None else max(1, os.cpu_count() or 1)
    n = run_paper(scene, args.out, seeds=seeds, jobs=jobs, preparation_friction=frictions,
                  method=args.method, progress=not args.quiet)
    out = Path(args.out)
    _print_report(out, n)
    for row in n["seeds"]:
        f = row.get("preparation_friction_deg")
        print(f"  {f:g} deg, seed {row['seed']}: " + _seed_line(row) if f is not None else
              f"  seed {row['seed']}: " + _seed_line(row))
    first = n["seeds"][0]
    if first["status"] != "complete":
        sys.stderr.write(f"gemlab: the figures' run (seed {first['seed']}) stopped: "
                         f"{first['reason']}\n")
        return 1
    return 0


def _seed_line(r) -> str:
    def at(key):
        k = r.get(key)
        return f"step {k} (cycle {r[key + '_cycle']})" if k else "not reached"
    if "cyclic_steps" not in r:
        return f"{r['status']}: {r['reason']}"
    stop = (f"; stopped in cyclic step {r['stopped_at']} (not converged)"
            if r.get("stopped_at") else "")
    return (f"e {r['void_ratio']:.3f}, Z {r['coordination']:.2f}; u/sigma_0 >= 0.9 at "
            f"{at('ru_0.9')}; DA >= 5% at {at('da_5pct')}{stop}")


def _compare(args) -> int:
    from dataclasses import replace
    from pathlib import Path
    from gemlab.compare import PAPER_SCENE, QUICK, Plan, rewrite_report, run_compare
    if args.report_only:
        res = rewrite_report(args.out)
        print(f"{res['report']}: comparison report written again")
        return 0
    from granular.files import check_output_dir
    check_output_dir(args.out, what="comparison folder")
    scene = Path(args.scene) if args.scene else PAPER_SCENE
    if not scene.exists():
        raise InputError(f"{scene}: scene not found (run from the repository root, or pass "
                         "--scene)")
    plan = QUICK if args.quick else Plan()
    for key, lo, hi in (("discs", 10, 20000), ("cycles", 1, 20), ("seed", 0, 2 ** 31)):
        v = getattr(args, key)
        if v is not None:
            if not lo <= v <= hi:
                raise InputError(f"--{key}: must be in [{lo}, {hi}], got {v}")
            plan = replace(plan, **{key: v})
    if args.method is not None:
        plan = replace(plan, method=args.method)
    res = run_compare(args.out, plan, scene_path=scene, progress=not args.quiet)
    print(f"{res['report']}: comparison written ({res['total_seconds'] / 60:.1f} min); "
          f"also {Path(args.out) / 'report.html'}")
    fails = res["suite"][res["suite"]["verdict"].str.startswith("FAIL")]
    for _, r in fails.iterrows():
        print(f"  suite: {r['solver']} on {r['case']}: {r['verdict']}")
    return 0


def _sweep(args) -> int:
    import os
    from pathlib import Path
    from gemlab.sweep import load_sweep, run_sweep
    sweep = load_sweep(args.sweep)
    if args.workers is not None and not 1 <= args.workers <= 512:
        raise InputError(f"--workers: between 1 and 512, got {args.workers}")
    if args.scheduler is not None and args.workers is not None:
        raise InputError("--workers: the workers of an existing --scheduler are its own")
    from granular.files import check_output_dir
    out = check_output_dir(args.out, what="sweep folder") if args.out is not None else \
        Path("reports") / "sweeps" / sweep.name
    table = run_sweep(sweep, out, scheduler=args.scheduler,
                      workers=args.workers or min(os.cpu_count() or 1, len(sweep.runs)),
                      retry_failed=args.retry_failed, progress=not args.quiet)
    counts = table["status"].value_counts().to_dict()
    print(f"{out}: {len(table)} runs ("
          + ", ".join(f"{v} {k}" for k, v in sorted(counts.items()))
          + f"); results.csv, results.parquet; the curve: gemlab report {out}")
    return 0 if counts.get("complete", 0) == len(table) else 1


def _export(args) -> int:
    from gemlab.export import export_vtk
    from granular.files import check_output_dir
    check_output_dir(args.vtk, option="--vtk", what="VTK folder")
    pvd, n = export_vtk(args.run, args.vtk)
    print(f"{pvd}: {n} steps written as VTK PolyData (grains, contacts, walls); open it in "
          "ParaView")
    return 0


_COMMANDS = {"run": _run, "check": _check, "info": _info, "pack": _pack, "report": _report,
             "paper": _paper, "compare": _compare, "sweep": _sweep, "export": _export}
