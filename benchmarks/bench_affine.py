"""The affine start (solver.predictor = "affine") against the paper's boundary-only start,
on a strain-controlled scene: iterations and Coulomb slip per step.

The scene is a generated packing of N discs (the paper's three sizes, solid fraction 0.6,
seed 5) inside a frame of boundary discs of 0.9 cm, compressed isotropically by d_eps per
step (strain control, Eq. 16), with the Table 1 materials and the submerged weight; the
first step also compacts the loose packing. Each release runs the same steps with and
without the affine start, in turn, in this process.

    python benchmarks/bench_affine.py [--discs 400] [--steps 10] [--d-eps 1e-3]
        [--methods jacobi fire] [--json out.json]
"""
from __future__ import annotations

import argparse

from gem.solver import GEMSolver
from granular.analysis import boundary_stress
from granular.contact.kernels import SLIP
from granular.protocols import programme
from granular.scene import parse_scene
from granular.start import initial_state
import results_io

SCENE = """
[scene]
name = "frame"
[specimen]
generator = "polydisperse"
n_discs = {n}
diameters = [0.6, 0.9, 1.2]
solid_fraction = 0.6
seed = 5
boundary_disc_diameter = 0.9
[materials]
disc_disc = {{ kn = 1e8, kt = 7e7, friction_deg = 25.0 }}
disc_wall = {{ kn = 1e8, kt = 7e7, friction_deg = 0.0 }}
[body_force]
weight_per_area = 1.5e3
[boundary]
kind = "discs"
[[stages]]
kind = "strain"
d_eps_x = {de}
d_eps_y = {de}
steps = {steps}
[solver]
method = "{method}"
predictor = "{predictor}"
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/bench_affine.py "
                                        "--discs 200 --steps 5")
    ap.add_argument("--discs", type=int, default=400)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--d-eps", type=float, default=1e-3)
    ap.add_argument("--methods", nargs="+", default=["jacobi", "fire"],
                    choices=["jacobi", "twolevel", "fire"])
    ap.add_argument("--json", help="write the rows as JSON here")
    a = ap.parse_args(argv)
    rows = []
    for m in a.methods:
        for pred in ("none", "affine"):
            sc = parse_scene(SCENE.format(n=a.discs, de=a.d_eps, steps=a.steps, method=m,
                                          predictor=pred))
            st = initial_state(sc)
            solver = GEMSolver(sc)
            its, slip = [], []
            for step in programme(sc):
                s = solver.solve_step_inplace(st, step)
                its.append(s.iterations)
                slip.append(float(st.pairs.acc[:st.pairs.n, SLIP].sum()))
            sig = boundary_stress(st)
            rows.append({"method": m, "predictor": pred, "iterations": its, "slip_cm": slip,
                         "sigma_xx": float(sig[0]), "sigma_yy": float(sig[1])})
            print(f"{m:>8} {pred:>6}: {sum(its):10,d} iterations (first step {its[0]:,}, "
                  f"the others {sum(its[1:]):,}); slip {sum(slip):.4g} cm (the others "
                  f"{sum(slip[1:]):.4g}); sigma {sig[0]:.4g} {sig[1]:.4g} dyn/cm", flush=True)
    if a.json:
        results_io.save(a.json, "affine", rows)


if __name__ == "__main__":
    main()
