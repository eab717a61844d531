"""Throughput of the explicit DEM reference: particle-steps per second on one core.

For N = 1,000 and 4,000 discs (Table 1 sizes and constants, density 2.53 g/cm^3, local
damping 0.7, safety 0.2) the script makes a dense packing by the DEM itself (random
sequential addition at solid fraction 0.55, then one isotropic loading step to
sigma_0 = 1.5e5 dyn/cm with the servo walls), then times a fixed number of time steps of
that packing with the walls held (pair-list rebuilds included). numba runs single-threaded, so
this is one core. It prints particle-steps per second, contact-steps per second and the
mean contacts per disc during the timed steps.

    python benchmarks/bench_dem_throughput.py [--steps 2000] [--sizes 1000 4000]

The pymunk column steps the same consolidated packing (the same discs, walls held)
through pymunk's own engine (`dem_reference.pymunk_solver`, 50 solver iterations a step,
its default) for --pymunk-steps steps. LAMMPS: benchmarks/bench_dem_vs_lammps.py.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from dem_reference.solver import DEMSolver
from granular.packing import Packing, polydisperse
from granular.protocols import programme
from granular.scene import parse_scene
from granular.start import initial_state

SCENE = """
[specimen]
packing = "unused.csv"
[materials]
disc_disc = { kn = 1e8, kt = 7e7, friction_deg = 25.0 }
disc_wall = { kn = 1e8, kt = 7e7, friction_deg = 0.0 }
density = 2.53
[body_force]
weight_per_area = 1.5e3
[[stages]]
kind = "isotropic"
pressures = [1.5e5]
[dem]
damping = "local"
"""


def dense_state(n, seed=1):
    """(scene, state, solver, seconds, steps) of a packing consolidated by the DEM."""
    scene = parse_scene(SCENE)
    pk = polydisperse(n, [0.6, 0.9, 1.2], solid_fraction=0.55, seed=seed)
    st = initial_state(scene, Packing(pk.x, pk.r, pk.boundary, pk.box))
    sol = DEMSolver(scene, st)
    t = time.perf_counter()
    stats = sol.solve_step_inplace(st, next(iter(programme(scene))))
    return scene, st, sol, time.perf_counter() - t, stats.iterations


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000])
    ap.add_argument("--pymunk-steps", type=int, default=300)
    a = ap.parse_args()
    print(f"{'discs':>7} {'consolidation':>22} {'contacts/disc':>13} {'particle-steps/s':>17} "
          f"{'contact-steps/s':>16} {'us/step':>8} {'pymunk p-steps/s':>17} {'ratio':>6}")
    for n in a.sizes:
        scene, st, sol, secs, steps = dense_state(n)
        cons = f"{steps} steps, {secs:.1f} s"
        p = st.pairs
        contacts = []
        t = time.perf_counter()
        done = 0
        while done < a.steps:
            k = min(500, a.steps - done)
            sol.advance_inplace(st, k)
            done += k
            contacts.append(int(np.sum(p.delta[:p.n] > 0)) if p is st.pairs else
                            int(np.sum(st.pairs.delta[:st.pairs.n] > 0)))
            p = st.pairs
        dt = time.perf_counter() - t
        c = float(np.mean(contacts))
        from dem_reference.pymunk_solver import PymunkSolver
        pm = PymunkSolver(scene.with_solver("pymunk"), st)
        pm._build(st)
        pm.space.step(pm.settings.dt)
        t = time.perf_counter()
        for _ in range(a.pymunk_steps):
            pm.space.step(pm.settings.dt)
        tp = time.perf_counter() - t
        ours = n * a.steps / dt
        theirs = n * a.pymunk_steps / tp if a.pymunk_steps else float("nan")
        print(f"{n:7d} {cons:>22} {2 * c / n:13.2f} {ours:17.3g} "
              f"{c * a.steps / dt:16.3g} {1e6 * dt / a.steps:8.1f} {theirs:17.3g} "
              f"{ours / theirs:6.0f}")


if __name__ == "__main__":
    main()
