"""Where one Jacobi iteration of GEM spends its time: each kernel of the iteration timed alone.

On a stored consolidated state (benchmarks/states/iso_N.h5, made by
benchmarks/make_states.py) with the pair list of the issue's isotropic increment, each
piece of `gem.kernels.iterate` is called in a loop on the same arrays, in turn, several
rounds, and the least time per call is kept: the assembly of F and S with the residual
(`residuals`), the wall update (`boundary_update`), the release (`release`), the move and
the contact update (`move_and_update`, with and without the energy bookkeeping) and the
pair list's test (`list_outdated`). The move is timed with dX = 0, which does the same
arithmetic as any other move and leaves the state as it was. Beside the sum, the whole
kernel (`iterate`, 200 iterations a call, no convergence test passed) is timed the same
way, so the two can be compared. Printed per size: microseconds per call, the share of
the sum, nanoseconds per pair or grain as each piece loops over them.

    python benchmarks/bench_iteration_pieces.py [--sizes 2000 8000] [--rounds 5]
        [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from bench_gem_methods import STATES, require_states, scene_for
from gem import kernels as K
from gem.solver import GEMSolver
from granular.arrays import contacts_of, grains_of
from granular.boundary import step_boundary
from granular.contact import kernels as C
from granular.contact.pairs import rebuild
from granular.protocols import programme
from granular.contact.law import law_table
from granular.start import state_from_run
from granular.state import N_WALLS, default_skin

WHOLE = 200  # iterations per call of the whole kernel


def pieces(n: int, rounds: int) -> dict:
    path = STATES / f"iso_{n}.h5"
    scene = scene_for(path, "jacobi")
    st = state_from_run(scene, path)
    step = next(iter(programme(scene)))
    sv = GEMSolver(scene)
    sv._buffers(st.n)
    law = law_table(scene, step.friction)
    skin = scene.solver.skin or default_skin(st.r)
    p = st.pairs = rebuild(st.pairs, st.x, st.r, st.wall_pos, N_WALLS, skin, law, st.period)
    Minv = np.linalg.inv(step.M)
    boundary, water = step_boundary(st, step)
    cases = np.zeros(4, np.int64)
    zero = np.zeros((st.n, 3))
    nowall = np.zeros(N_WALLS)
    x_ref = st.x.copy()
    wall_ref = st.wall_pos.copy()
    energy = scene.output.energy

    def move(e):
        return lambda: C.move_and_update(grains_of(st), contacts_of(p, law), zero, nowall,
                                         st.wall_pos, st.period, e)

    ft_copy = p.ft.copy()  # case c zeroes a p_t, which would change the state timed next
    acc_copy = p.acc.copy()
    calls = {
        "residuals": lambda: K.residuals(grains_of(st), contacts_of(p, law), sv.work()),
        "boundary_update": lambda: K.boundary_update(boundary, sv.wall_force, sv.wall_k,
                                                     st.wall_pos.copy(), Minv,
                                                     step.stress_mode, step.target, sv.wparams,
                                                     water, sv.sigma, sv.err, sv.dwall),
        "release": lambda: K.release(grains_of(st), contacts_of(p, law)._replace(
                                         ft=ft_copy, acc=acc_copy), sv.params,
                                     sv.work(cases), energy),
        "move_and_update": move(energy),
        "move_and_update, energy off": move(False),
        "list_outdated": lambda: C.list_outdated(st.x, x_ref, st.wall_pos, wall_ref,
                                                 0.5 * skin),
    }
    # what each piece loops over: pairs, grains, or nothing (None)
    unit = {"residuals": "pair", "boundary_update": None, "release": "grain",
            "move_and_update": "pair", "move_and_update, energy off": "pair",
            "list_outdated": "grain"}
    count = {"pair": p.n, "grain": st.n, None: 1}
    reps = max(20, int(2e5 / max(p.n, 1)))
    best = {k: np.inf for k in calls}
    for fn in calls.values():
        fn()  # numba cache load
    for _ in range(rounds):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            for _ in range(reps):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / reps)

    sv.a2 = 0.0  # no grain reaches F^t F <= 0: every call runs its WHOLE iterations

    def whole():  # the solver's own call of the kernel; an infinite skin: no rebuild
        sv._iterate(st, step, law, Minv, sv.params, WHOLE, x_ref, wall_ref, np.inf, cases)

    contacts = int((p.delta[:p.n] > 0.0).sum())  # before the whole kernel moves the grains
    whole()
    t_whole = np.inf
    calls_whole = max(1, reps // WHOLE)
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(calls_whole):
            whole()
        t_whole = min(t_whole, (time.perf_counter() - t0) / (calls_whole * WHOLE))
    return {"n_discs": st.n, "pairs": int(p.n), "contacts": contacts,
            "us": {k: 1e6 * v for k, v in best.items()},
            "unit": unit, "ns_per_item": {k: 1e9 * best[k] / count[unit[k]] for k in best},
            "us_whole_iteration": 1e6 * t_whole,
            "grain_iterations_per_s": st.n / t_whole}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/bench_iteration_pieces.py "
                                        "--sizes 2000 --rounds 5")
    ap.add_argument("--sizes", type=int, nargs="+", default=[2000, 8000])
    ap.add_argument("--rounds", type=int, default=5, help="rounds of timing; the least kept")
    ap.add_argument("--json", help="write the rows as JSON here")
    args = ap.parse_args(argv)
    require_states(args.sizes)
    rows = []
    for n in args.sizes:
        r = pieces(n, args.rounds)
        rows.append(r)
        summed = sum(v for k, v in r["us"].items() if k != "move_and_update, energy off")
        print(f"\n{r['n_discs']} discs, {r['pairs']} pairs, {r['contacts']} in contact")
        print(f"  {'piece':30s} {'us/call':>9} {'share':>6} {'ns/item':>8}")
        for k, v in r["us"].items():
            share = "" if k == "move_and_update, energy off" else f"{100 * v / summed:5.1f}%"
            item = r["unit"][k]
            per_item = "" if item is None else f"{r['ns_per_item'][k]:8.1f} a {item}"
            print(f"  {k:30s} {v:9.1f} {share:>6} {per_item}")
        print(f"  {'sum of the pieces':30s} {summed:9.1f}")
        print(f"  {'whole iteration (iterate)':30s} {r['us_whole_iteration']:9.1f}"
              f"   {r['grain_iterations_per_s']:.3g} grain-iterations/s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
