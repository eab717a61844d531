"""Cost of the deformable periodic cell per DEM time step, against the fixed periodic box.

A hexagonal crystal of equal discs (radius 0.5 cm, prestressed to p_n = 2e5 dyn, friction
25 deg, local damping 0.7), shaken by random moves of a tenth of its overlap, is stepped
for --steps time steps with the boundary held (`DEMSolver.advance_inplace`, pair-list
rebuilds included) in three boundaries: the fixed box (`periodic`), the cell untilted
(`periodic_cell`) and the cell tilted by a quarter of its width in whole spacings (the
same crystal; the contacts across its top and bottom meet images shifted along x). The
variants run interleaved, --repeats times each, and the ratios are of their medians.

    python benchmarks/bench_cell.py [--n 64] [--steps 2000] [--repeats 5] [--json FILE]

The code before the cell is measured by running this script with PYTHONPATH at that
commit's src (`--variants box`): its box against this commit's box is the cell's cost to
scenes without a cell.
"""
from __future__ import annotations

import argparse
import copy
import math
import sys
import time

import numpy as np

import results_io
from dem_reference.solver import DEMSolver
from granular.packing import Packing
from granular.scene import parse_scene
from granular.start import initial_state

R, DELTA0 = 0.5, 2e-3
SCENE = """
[specimen]
packing = "unused.csv"
[materials]
disc_disc = {{ kn = 1e8, kt = 7e7, friction_deg = 25.0 }}
disc_wall = {{ kn = 1e8, kt = 7e7, friction_deg = 0.0 }}
density = 2.53
[boundary]
kind = "{kind}"
[[stages]]
kind = "strain"
d_eps_x = 0.0
d_eps_y = 0.0
steps = 1
"""


def crystal(n: int, kind: str, tilt_share: float = 0.0):
    """(scene, state) of the shaken n x n hexagonal crystal in a periodic box or cell."""
    d = 2 * R - DELTA0
    x = np.array([((i + 0.5 * (j % 2)) * d, j * d * math.sqrt(3) / 2) for j in range(n)
                  for i in range(n)])
    x += np.random.default_rng(5).uniform(-DELTA0 / 10, DELTA0 / 10, x.shape)
    box = (-0.25 * d, (n - 0.25) * d, -0.5 * d, -0.5 * d + n * d * math.sqrt(3) / 2)
    s = parse_scene(SCENE.format(kind=kind))
    st = initial_state(s, Packing(x, np.full(len(x), R), np.zeros(len(x), bool), box))
    if tilt_share:  # a tilt of whole spacings: the same crystal, images shifted along x
        from granular.contact.law import law_table
        from granular.contact.pairs import rebuild
        st.period[2] = round(tilt_share * n) * d
        st.pairs = rebuild(None, st.x, st.r, st.wall_pos, 0, 0.2 * R,
                           law_table(s, "test"), st.period)
    return s, st


VARIANTS = {"box": ("periodic", 0.0), "cell": ("periodic_cell", 0.0),
            "cell_tilted": ("periodic_cell", 0.25)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="example:\n  python benchmarks/bench_cell.py --n 64 "
                                        "--steps 2000 --repeats 5 --json out.json")
    ap.add_argument("--n", type=int, default=64, help="discs per row (n x n discs)")
    ap.add_argument("--steps", type=int, default=2000, help="time steps per timing")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--json", help="write the rows here (benchmarks/results_io envelope)")
    ap.add_argument("--note", default="", help="a line for the envelope (e.g. which code ran)")
    a = ap.parse_args(argv)
    made = {}
    for v in a.variants:
        kind, tilt = VARIANTS[v]
        if kind == "periodic_cell" and "periodic_cell" not in _kinds():
            print(f"{v}: this commit has no periodic cell", file=sys.stderr)
            continue
        s, st = crystal(a.n, kind, tilt)
        sol = DEMSolver(s, st)
        sol.advance_inplace(copy.deepcopy(st), 10)  # compile
        made[v] = (s, st, sol)
    times = {v: [] for v in made}
    for _ in range(a.repeats):
        for v, (s, st, sol) in made.items():
            work = copy.deepcopy(st)
            t0 = time.perf_counter()
            sol.advance_inplace(work, a.steps)
            times[v].append(time.perf_counter() - t0)
    rows = []
    ref = float(np.median(times["box"])) if "box" in times else None
    for v, ts in times.items():
        st = made[v][1]
        med = float(np.median(ts))
        p = st.pairs
        tilt = float(st.period[2] / st.period[0]) if len(st.period) > 2 else 0.0
        rows.append({"variant": v, "discs": st.n, "tilt_over_width": round(tilt, 4),
                     "contacts": int(np.sum(p.delta[:p.n] > 0)),
                     "us_per_step": 1e6 * med / a.steps, "over_box": med / ref if ref else None,
                     "spread": (max(ts) - min(ts)) / med})
        print(f"{v:12s} {st.n} discs: {1e6 * med / a.steps:8.1f} us a time step "
              f"(spread {rows[-1]['spread']:.0%})"
              + (f", {med / ref:.3f} of the box" if ref else ""))
    if a.json:
        results_io.save(a.json, "cell_cost", {"rows": rows, "steps": a.steps,
                                              "repeats": a.repeats}, note=a.note)
    return 0


def _kinds():
    try:
        from granular.state import PERIODIC_KINDS
        return PERIODIC_KINDS
    except ImportError:
        return ("periodic",)


if __name__ == "__main__":
    sys.exit(main())
