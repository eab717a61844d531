"""Cost of one loading step against the size of the packing: GEM's two releases and the DEM.

For each size N the state is benchmarks/states/iso_N.h5 (made once by
benchmarks/make_states.py: the paper's material, DEM-consolidated and brought to GEM's
equilibrium at sigma_0 = 1.5e5 dyn/cm; the script says how long that took). The step is
the issue's isotropic increment of sigma_0 / 10 (to 1.65e5 dyn/cm, both walls
stress-controlled, the preparation friction), run in turn from the same state by
1. GEM, the paper's Jacobi release, to a = 100 dyn and stress_tol = 25 dyn/cm;
2. GEM, the accelerated release (solver.method = "twolevel"), to the same criterion;
3. the DEM reference (its defaults: local damping 0.7, 0.1 of the critical time step),
   to the unbalanced-force ratio (mean |F| of the free grains with contacts over the mean
   normal contact force, `comparisons.evaluate`) that Jacobi GEM's end state has, the same
   stress tolerance, and the DEM's kinetic-energy test (kinetic / elastic <= 1e-6).
A run that does not end within `--budget` wall seconds is stopped at an iteration (time
step) cap set from its measured rate, and reported as such with what it reached.

Printed: one row per size and solver (iterations or time steps, seconds, seconds per
iteration, the unbalanced ratio reached), then for each solver the exponent of a power law
fitted to its seconds per step against N (over the sizes that finished). Timings are with a
warm numba cache; the cold time (cache load, first calls on the smallest state) is printed
apart.

    python benchmarks/bench_scaling.py [--sizes 500 2000 8000 32000] [--budget 1800]
        [--json out.json]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bench_gem_methods import STATES, require_states, scene_text
from comparisons.evaluate import evaluate
from dem_reference.solver import DEMSolver
from gem.solver import GEMSolver
from granular.errors import ConvergenceError
from granular.protocols import programme
from granular.scene import parse_scene
from granular.variant import scene_variant
from granular.contact.law import law_table
from granular.start import state_from_run
import results_io

SOLVERS = ("jacobi", "twolevel", "dem")


def solver_scene_text(state_file: Path, solver: str, cap: int, ratio: float = 1e-3) -> str:
    """bench_gem_methods' scene of the step, capped at `cap` iterations (time steps); the
    DEM's with its unbalanced-force ratio."""
    changes = {"solver.max_iter": cap}
    if solver == "dem":
        changes.update({"solver.method": None, "solver.name": "dem",
                        "dem": {"unbalanced_tol": ratio, "max_steps": cap}})
    return scene_variant(scene_text(state_file, "jacobi" if solver == "dem" else solver),
                         changes)


def run(state_file: Path, solver: str, cap: int, ratio: float = 1e-3):
    """(row, end state) of one solver on the step, stopped at `cap` iterations."""
    scene = parse_scene(solver_scene_text(state_file, solver, cap, ratio))
    st = state_from_run(scene, state_file)
    sol = DEMSolver(scene, st) if solver == "dem" else GEMSolver(scene)
    step = next(iter(programme(scene)))
    t0 = time.perf_counter()
    done = True
    try:
        s = sol.solve_step_inplace(st, step)
        its = s.iterations
    except ConvergenceError:
        done, its = False, cap
    sec = time.perf_counter() - t0
    ev = evaluate(st, law_table(scene, step.friction))
    return ({"solver": solver, "discs": st.n, "converged": done, "iterations": int(its),
             "seconds": sec, "seconds_per_iteration": sec / max(its, 1),
             "unbalanced_ratio": ev["unbalanced_ratio"],
             "residual_dyn": ev["residual"]}, st)


def rate(state_file: Path, solver: str, probe: int) -> float:
    """Seconds per iteration (time step) of a short run capped at `probe`."""
    row, _ = run(state_file, solver, probe)
    return row["seconds_per_iteration"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/bench_scaling.py "
                                        "--sizes 500 2000 --budget 600")
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 8000, 32000])
    ap.add_argument("--budget", type=float, default=1800.0,
                    help="wall seconds allowed to one solver on one size")
    ap.add_argument("--solvers", nargs="+", default=list(SOLVERS), choices=SOLVERS)
    ap.add_argument("--json", help="write the rows as JSON here")
    a = ap.parse_args(argv)
    require_states(a.sizes)
    small = STATES / f"iso_{min(a.sizes)}.h5"
    t0 = time.perf_counter()
    for s in a.solvers:
        run(small, s, 50)
    cold = time.perf_counter() - t0
    print(f"cold (numba cache load, first calls at {min(a.sizes)} discs): {cold:.2f} s")
    print(f"{'discs':>6} {'solver':>9} {'done':>5} {'iterations':>11} {'seconds':>9} "
          f"{'us/iter':>9} {'unbalanced':>10}")
    rows = []
    for n in a.sizes:
        f = STATES / f"iso_{n}.h5"
        target = None
        for s in a.solvers:
            cap = max(1000, int(a.budget / rate(f, s, 500 if s != "dem" else 2000)))
            if s == "dem" and target is None:  # no GEM run: the DEM's default ratio
                target = 1e-3
            row, st = run(f, s, cap, target if s == "dem" else 1e-3)
            if s == "jacobi":
                target = row["unbalanced_ratio"]
            row["cap"] = cap
            rows.append(row)
            print(f"{n:6d} {s:>9} {'yes' if row['converged'] else 'CAP':>5} "
                  f"{row['iterations']:11d} {row['seconds']:9.2f} "
                  f"{1e6 * row['seconds_per_iteration']:9.1f} "
                  f"{row['unbalanced_ratio']:10.3g}", flush=True)
    fits = {}
    for s in a.solvers:
        r = [x for x in rows if x["solver"] == s and x["converged"]]
        if len(r) >= 2:
            ln = np.log([x["discs"] for x in r])
            fits[s] = {k: float(np.polyfit(ln, np.log([x[k] for x in r]), 1)[0])
                       for k in ("seconds", "iterations", "seconds_per_iteration")}
            print(f"{s}: seconds per step ~ N^{fits[s]['seconds']:.2f} (iterations "
                  f"~ N^{fits[s]['iterations']:.2f}, one iteration ~ "
                  f"N^{fits[s]['seconds_per_iteration']:.2f}), over "
                  f"{[x['discs'] for x in r]}")
    if a.json:
        results_io.save(a.json, "scaling", {"cold_s": cold, "budget_s": a.budget,
                                            "rows": rows, "exponents": fits})


if __name__ == "__main__":
    main()
