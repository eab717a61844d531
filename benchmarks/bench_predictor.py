"""What a strain predictor could gain on stress-controlled steps (issue 20, part 3).

On stress-controlled steps the paper's release starts from the last equilibrium and the
walls find the step's strain during the iterations. A predictor would move the walls and
every grain by the affine map of a predicted strain increment before the release starts
(as solver.predictor = "affine" does for strain-controlled increments). Two predictors are
measured from the same state at each step, FIRE with the landing, against no predictor:
- the oracle: the step's own final strain (from the run without predictor), the best that
  any predictor of the strain increment can do; not a method;
- the previous step's response: its strain increment per mode scaled by the change of the
  mode targets (undrained cyclic steps: shear reverses at the turns).
Programmes: six isotropic increments of sigma_0 / 10 from a stored state (--discs), and
the first --steps steps of the paper's cyclic stage from a run file (--from).

    python benchmarks/bench_predictor.py [--discs 2000] [--from ISO.h5 --steps 40]
        [--json out.json]
"""
from __future__ import annotations

import argparse
import copy
from pathlib import Path

import numpy as np

from bench_gem_cyclic import scene_for as cyclic_scene
from bench_gem_methods import STATES, from_run, method_changes, require_states
from gem import kernels as K
from gem.solver import GEMSolver
from granular.arrays import contacts_of, grains_of
from granular.protocols import programme
from granular.scene import parse_scene
from granular.start import state_from_run
from granular.state import boundary_increment
from granular.variant import scene_variant
import results_io

ROOT = Path(__file__).resolve().parents[1]


def affine_start(de):
    """A replacement of GEMSolver's boundary increment: the affine map of `de`."""
    def apply(state, step, law, affine=False):
        if not np.any(de):
            return
        dX, dwall = boundary_increment(state, de, True)
        p = state.pairs
        K.move_and_update(grains_of(state), contacts_of(p, law), dX, dwall, state.wall_pos,
                          state.period, True)
    return apply


def compare(scene, st, label: str, n_steps: int) -> list[dict]:
    """Per step: FIRE's iterations without a predictor, from the oracle and from the
    previous step's response, each from the same state (the run without predictor carries
    on). The target before the first step is taken one increment back (2 T1 - T2), so the
    second step's prediction is the first step's strain scaled by the targets' change."""
    steps = [s for _, s in zip(range(n_steps), programme(scene))]
    plain, pred = GEMSolver(scene), GEMSolver(scene)
    targets = [2 * steps[0].target - steps[1].target] if len(steps) > 1 else [steps[0].target]
    rows, last_de = [], None
    for k, step in enumerate(steps):
        e0 = st.eps.copy()
        c = copy.deepcopy(st)
        s0 = plain.solve_step_inplace(c, step)
        de = c.eps - e0
        out = {"programme": label, "step": k + 1, "plain": s0.iterations}
        guess = {"oracle": de, "previous": np.zeros(2)}
        if last_de is not None:
            dT, dTp = step.target - targets[-1], targets[-1] - targets[-2]
            dzp = step.M @ last_de
            dz = np.where(dTp != 0, dzp * dT / np.where(dTp == 0, 1.0, dTp), 0.0)
            guess["previous"] = np.linalg.solve(step.M, dz)
        for name, g in guess.items():
            t = copy.deepcopy(st)
            pred._apply_boundary_increment_inplace = affine_start(g)
            out[name] = pred.solve_step_inplace(t, step).iterations
        targets.append(step.target.copy())
        last_de = de
        rows.append(out)
        print(f"{label} {k + 1:3d}: {out['plain']:8d} without, {out['oracle']:8d} oracle, "
              f"{out['previous']:8d} previous step", flush=True)
        st = c
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/bench_predictor.py "
                                        "--discs 2000 --from ISO_2.h5 --steps 40")
    ap.add_argument("--discs", type=int, default=2000)
    ap.add_argument("--from", dest="src", type=Path, default=None, metavar="RUN.h5",
                    help="a consolidated run of the paper scene for the cyclic programme")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    require_states([a.discs])
    f = STATES / f"iso_{a.discs}.h5"
    scene = parse_scene(scene_variant((ROOT / "scenes" / "isotropic_paper.toml").read_text(),
                                      {**from_run(f), "stages.0.pressures":
                                       [1.5e5 + 1.5e4 * k for k in range(1, 7)],
                                       **method_changes("fire+landing")}))
    rows = compare(scene, state_from_run(scene, f), f"isotropic, {a.discs} discs", 6)
    if a.src is not None:
        sc = cyclic_scene(a.src, "fire+landing")
        rows += compare(sc, state_from_run(sc, a.src), f"cyclic, {a.src.name}", a.steps)
    for label in dict.fromkeys(r["programme"] for r in rows):
        g = [r for r in rows if r["programme"] == label]
        t = {k: sum(r[k] for r in g) for k in ("plain", "oracle", "previous")}
        print(f"{label}: {t['plain']} without, oracle {t['plain'] / t['oracle']:.2f}x, "
              f"previous step {t['plain'] / t['previous']:.2f}x")
    if a.json:
        results_io.save(a.json, "predictor", rows)


if __name__ == "__main__":
    main()
