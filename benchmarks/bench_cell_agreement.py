"""GEM and the DEM on the same strain increment of a random packing in the periodic cell.

A generated polydisperse packing (diameters 0.6, 0.9, 1.2 cm, kn = 1e8, kt = 7e7 dyn/cm)
is consolidated in a periodic cell to sigma_0 = 1e5 dyn/cm by GEM (FIRE with the landing,
preparation friction 25 deg, a = --accuracy). From that one state, each increment (a
simple shear d_gamma_xy, an axial d_eps_y) is solved by GEM and by the DEM (local damping,
--unbalanced-tol, --kinetic-tol) with the test friction --friction: high friction keeps
every contact elastic, so both must reach the one equilibrium of the same springs, and
their contact-stress increments (Love-Weber) may differ by their stopping tests only. The
error is max |dsigma_DEM - dsigma_GEM| over max |dsigma_GEM| over the three components.
The issue's target: 0.1% at 1,000 discs.

    python benchmarks/bench_cell_agreement.py [--n 1000] [--friction 80 25] [--json FILE]
"""
from __future__ import annotations

import argparse
import copy
import sys
import time

import numpy as np

import results_io
from dem_reference.solver import DEMSolver
from gem.solver import GEMSolver
from granular import analysis
from granular.protocols import programme
from granular.scene import parse_scene
from granular.start import initial_state

SCENE = """
[scene]
name = "cell_agreement"
[specimen]
generator = "polydisperse"
n_discs = {n}
diameters = [0.6, 0.9, 1.2]
solid_fraction = 0.55
seed = {seed}
numbering = "cells"
[materials]
disc_disc = {{ kn = 1e8, kt = 7e7, friction_deg = {friction} }}
disc_wall = {{ kn = 1e8, kt = 7e7, friction_deg = 0.0 }}
preparation_friction_deg = 25.0
density = 2.53
[boundary]
kind = "periodic_cell"
[[stages]]
kind = "isotropic"
friction = "preparation"
pressures = [1e5]
[[stages]]
kind = "strain"
{increment}
steps = 1
[solver]
method = "fire"
landing = true
accuracy = {accuracy}
stress_tol = 0.1
[dem]
unbalanced_tol = {unbalanced}
kinetic_tol = {kinetic}
max_steps = 50000000
"""

INCREMENTS = {"shear": "d_gamma_xy = {size}", "axial": "d_eps_y = {size}"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="example:\n  python benchmarks/bench_cell_agreement.py "
                                        "--n 1000 --friction 80 25 --json out.json")
    ap.add_argument("--n", type=int, default=1000, help="discs")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--size", type=float, default=1e-4, help="the strain increment [-]")
    ap.add_argument("--increments", nargs="+", default=list(INCREMENTS),
                    choices=list(INCREMENTS))
    ap.add_argument("--friction", type=float, nargs="+", default=[80.0],
                    help="test friction angles [deg] (80: every contact elastic)")
    ap.add_argument("--accuracy", type=float, default=1e-3, help="GEM's a [dyn]")
    ap.add_argument("--unbalanced-tol", type=float, default=1e-8)
    ap.add_argument("--kinetic-tol", type=float, default=1e-10)
    ap.add_argument("--json", help="write the rows here (benchmarks/results_io envelope)")
    ap.add_argument("--note", default="")
    a = ap.parse_args(argv)
    rows = []
    for friction in a.friction:
        for inc in a.increments:
            text = SCENE.format(n=a.n, seed=a.seed, friction=friction, accuracy=a.accuracy,
                                unbalanced=a.unbalanced_tol, kinetic=a.kinetic_tol,
                                increment=INCREMENTS[inc].format(size=a.size))
            s = parse_scene(text)
            st = initial_state(s)
            steps = list(programme(s))
            t0 = time.perf_counter()
            for step in steps[:-1]:  # the same consolidated state for every row
                GEMSolver(s).solve_step_inplace(st, step)
            t_prep = time.perf_counter() - t0
            s0 = analysis.contact_stress(st)
            g, d = copy.deepcopy(st), copy.deepcopy(st)
            t0 = time.perf_counter()
            gs = GEMSolver(s).solve_step_inplace(g, steps[-1])
            t_gem = time.perf_counter() - t0
            t0 = time.perf_counter()
            ds = DEMSolver(s, d).solve_step_inplace(d, steps[-1])
            t_dem = time.perf_counter() - t0
            dg = analysis.contact_stress(g) - s0
            dd = analysis.contact_stress(d) - s0
            err = float(np.max(np.abs(dd - dg)) / np.max(np.abs(dg)))
            row = {"discs": st.n, "increment": inc, "size": a.size, "friction_deg": friction,
                   "contacts": int(np.sum(st.pairs.delta[:st.pairs.n] > 0)),
                   "gem_dsigma": [float(v) for v in dg], "dem_dsigma": [float(v) for v in dd],
                   "error": err, "gem_iterations": int(gs.iterations),
                   "dem_time_steps": int(ds.iterations), "prepare_s": round(t_prep, 2),
                   "gem_s": round(t_gem, 2), "dem_s": round(t_dem, 2)}
            rows.append(row)
            print(f"{st.n} discs, {inc} {a.size:g} at {friction:g} deg: GEM dsigma "
                  f"{np.round(dg, 2).tolist()} ({gs.iterations} it, {t_gem:.1f} s), DEM "
                  f"{np.round(dd, 2).tolist()} ({ds.iterations} steps, {t_dem:.1f} s): "
                  f"error {err:.2e}", flush=True)
    if a.json:
        results_io.save(a.json, "cell_agreement",
                        {"rows": rows, "accuracy": a.accuracy,
                         "unbalanced_tol": a.unbalanced_tol, "kinetic_tol": a.kinetic_tol},
                        note=a.note)
    return 0


if __name__ == "__main__":
    sys.exit(main())
