"""FIRE's parameters, one at a time off their defaults, on the isotropic increment.

From the stored consolidated states (benchmarks/make_states.py) each variant runs the
issue's isotropic increment of sigma_0 / 10 with FIRE and the landing (as
bench_gem_methods's "fire+landing"), changing one [solver] key; printed per size and
variant: iterations (deterministic), FIRE's restarts, landings and seconds. This is how the
defaults of docs/scene.md were checked: a variant that wins at one size and loses at
another is no default.

    python benchmarks/bench_fire_params.py [--sizes 2000 8000] [--json out.json]
"""
from __future__ import annotations

import argparse
import time

from bench_gem_methods import STATES, require_states, scene_text
from gem.solver import GEMSolver
from granular.protocols import programme
from granular.scene import parse_scene
from granular.start import state_from_run
from granular.variant import scene_variant
import results_io

VARIANTS = [{}, {"solver.fire_n_delay": 20}, {"solver.fire_n_delay": 2},
            {"solver.fire_dt_max": 1.5}, {"solver.fire_dt_max": 1.1},
            {"solver.fire_a_start": 0.25}, {"solver.fire_f_a": 0.9},
            {"solver.fire_f_dec": 0.7}, {"solver.fire_f_dec": 0.8}]


def one(n: int, change: dict) -> dict:
    f = STATES / f"iso_{n}.h5"
    scene = parse_scene(scene_variant(scene_text(f, "fire+landing"), change))
    st = state_from_run(scene, f)
    t0 = time.perf_counter()
    s = GEMSolver(scene).solve_step_inplace(st, next(iter(programme(scene))))
    label = ", ".join(f"{k.split('.')[-1]} = {v:g}" for k, v in change.items()) or "defaults"
    return {"discs": n, "variant": label, "iterations": s.iterations,
            "restarts": s.fire_restarts, "landed": s.landed,
            "seconds": time.perf_counter() - t0}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/bench_fire_params.py "
                                        "--sizes 2000")
    ap.add_argument("--sizes", type=int, nargs="+", default=[2000, 8000])
    ap.add_argument("--json", help="write the rows as JSON here")
    a = ap.parse_args(argv)
    require_states(a.sizes)
    one(min(a.sizes), {})  # numba's cache and first calls, not measured
    rows = []
    for n in a.sizes:
        for change in VARIANTS:
            r = one(n, change)
            rows.append(r)
            print(f"{n:6d} {r['variant']:>22} {r['iterations']:8d} it {r['restarts']:5d} "
                  f"restarts {r['landed']:8d} landed {r['seconds']:7.1f} s", flush=True)
    if a.json:
        results_io.save(a.json, "fire_params", rows)


if __name__ == "__main__":
    main()
