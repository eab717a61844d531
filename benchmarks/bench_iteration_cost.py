"""Cost of one GEM (Jacobi) iteration against the size of the assembly.

For N = 500, 2,000 and 8,000 discs (Table 1 sizes and constants) the script builds a dense,
non-equilibrated state the way the paper starts a consolidation: a random packing (random
sequential addition at solid fraction 0.55) squeezed affinely to solid fraction 0.80, so
that neighbours overlap as in an artificial packing. It then runs the first isotropic
loading step for a fixed number of iterations (pair-list rebuilds included) and prints
contacts x iterations per second and grain-iterations per second. Linear cost means both
stay flat as N grows. The first call of each size also pays numba's cache load or
compilation: printed apart as "first call". B/disc is the solver's array memory (state,
pair list with its capacity, work buffers) per disc.

    python benchmarks/bench_iteration_cost.py [--iterations 2000] [--json out.json]
        [--energy-off]     # each size also with [output] energy = false
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from gem.solver import GEMSolver
from granular.errors import ConvergenceError
from granular.packing import Packing, polydisperse
from granular.protocols import programme
from granular.scene import parse_scene
from granular.start import initial_state
import results_io

SCENE = """
[specimen]
packing = "unused.csv"
[materials]
disc_disc = {{ kn = 1e8, kt = 7e7, friction_deg = 25.0 }}
disc_wall = {{ kn = 1e8, kt = 7e7, friction_deg = 0.0 }}
[body_force]
weight_per_area = 1.5e3
[[stages]]
kind = "isotropic"
pressures = [1.5e5]
[solver]
max_iter = {iters}
"""


def dense_state(n, iters, seed=1, energy=True):
    pk = polydisperse(n, [0.6, 0.9, 1.2], solid_fraction=0.55, seed=seed)
    s = math.sqrt(0.55 / 0.80)
    x0, x1, y0, y1 = pk.box
    pk = Packing(pk.x * s, pk.r, pk.boundary, (x0 * s, x1 * s, y0 * s, y1 * s))
    scene = parse_scene(SCENE.format(iters=iters)
                        + ("" if energy else "[output]\nenergy = false\n"))
    return scene, initial_state(scene, pk)


def measure(n, iters, energy=True):
    scene, st = dense_state(n, iters, energy=energy)
    step = next(iter(programme(scene)))
    solver = GEMSolver(scene)
    t0 = time.perf_counter()
    try:
        solver.solve_step_inplace(st, step)
        done = None
    except ConvergenceError:
        done = iters
    dt = time.perf_counter() - t0
    if done is None:  # converged early: take what the stats say
        raise SystemExit(f"N={n}: converged before {iters} iterations; raise --iterations")
    contacts = int(st.pairs.active().size)
    arrays = [v for v in vars(st).values() if isinstance(v, np.ndarray)]
    arrays += [v for v in vars(st.pairs).values() if isinstance(v, np.ndarray)]
    arrays += [v for v in vars(solver).values() if isinstance(v, np.ndarray)]
    mem = sum(a.nbytes for a in arrays)
    return {"bytes_per_disc": mem / n, "n_discs": n, "iterations": done, "seconds": dt, "pairs": int(st.pairs.n),
            "contacts": contacts,
            "contact_iterations_per_s": contacts * done / dt,
            "grain_iterations_per_s": n * done / dt,
            "us_per_iteration": 1e6 * dt / done}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 8000])
    ap.add_argument("--json", help="write the table as JSON here")
    ap.add_argument("--energy-off", action="store_true",
                    help="also time each size with [output] energy = false, right after")
    args = ap.parse_args()
    t0 = time.perf_counter()
    measure(50, 10)  # numba cache load / compile
    first = time.perf_counter() - t0
    print(f"first call (numba cache load or compile, 50 discs x 10 iterations): {first:.2f} s")
    rows = []
    for n in args.sizes:
        rows.append(measure(n, args.iterations))
        if args.energy_off:
            off = measure(n, args.iterations, energy=False)
            rows[-1]["us_per_iteration_energy_off"] = off["us_per_iteration"]
    print(f"{'discs':>7} {'pairs':>8} {'contacts':>9} {'us/iter':>9} "
          f"{'contact-it/s':>13} {'grain-it/s':>12} {'B/disc':>7}")
    for r in rows:
        off = (f"  energy off: {r['us_per_iteration_energy_off']:.1f} us/iter"
               if "us_per_iteration_energy_off" in r else "")
        print(f"{r['n_discs']:7d} {r['pairs']:8d} {r['contacts']:9d} {r['us_per_iteration']:9.1f} "
              f"{r['contact_iterations_per_s']:13.3e} {r['grain_iterations_per_s']:12.3e} "
              f"{r['bytes_per_disc']:7.0f}{off}")
    base = rows[0]["contact_iterations_per_s"]
    print("contact-iterations/s relative to the smallest size: "
          + ", ".join(f"{r['n_discs']}: {r['contact_iterations_per_s'] / base:.2f}" for r in rows))
    if args.json:
        results_io.save(args.json, "iteration_cost", {"first_call_s": first, "rows": rows})


if __name__ == "__main__":
    main()
