"""GEM's releases side by side on one loading step: the paper's Jacobi release, the
accelerated twolevel release (gem.twolevel) and FIRE on the paper's moves
(solver.method = "fire"), from the same consolidated state.

The states are benchmarks/states/iso_N.h5 (made once by benchmarks/make_states.py: the
paper's material, DEM-consolidated and brought to GEM's equilibrium at sigma_0 =
1.5e5 dyn/cm). The step is the issue's isotropic increment of sigma_0 / 10 (to 1.65e5
dyn/cm, both walls stress-controlled, the preparation friction 17.5 deg) to a = 100 dyn.
Each method runs it once in this process, in turn, after a warm-up call that loads
numba's cache (printed apart as the cold time). Printed per size: iterations, global
corrections kept / made, factorisations, wall seconds of each method and their ratio;
then the exponent of a power law fitted to each method's seconds (and iterations) against
the number of discs.

`--states benchmarks/states/fire` runs on the family that GEM's FIRE made alone
(make_states.py --recipe fire), the one that reaches 32,000 discs.

    python benchmarks/bench_gem_methods.py [--sizes 500 2000 8000]
        [--methods jacobi twolevel fire] [--states DIR] [--json out.json]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from gem.solver import GEMSolver
from granular.protocols import programme
from granular.scene import parse_scene
from granular.start import state_from_run
from granular.variant import scene_variant
import results_io

ROOT = Path(__file__).resolve().parents[1]
STATES = ROOT / "benchmarks" / "states"


def from_run(state_file: Path, from_step: int = -1) -> dict:
    """The scene changes (granular.variant) whose [specimen] is recorded step `from_step`
    of `state_file`."""
    return {"specimen": {"from_run": str(state_file), "from_step": from_step}}


def method_changes(method: str) -> dict:
    """The [solver] keys of a method name: "jacobi", "twolevel" or "fire", with "+landing",
    "+affine" (the predictor) or "+coarse" (FIRE's global corrections) after it."""
    base, *opts = method.split("+")
    out = {"solver.method": base}
    for o in opts:
        out.update({"landing": {"solver.landing": True},
                    "affine": {"solver.predictor": "affine"},
                    "coarse": {"solver.coarse": True}}[o])
    return out


def scene_text(state_file: Path, method: str, pressure: float = 1.65e5) -> str:
    """The paper's isotropic scene from the stored state, one pressure step, GEM's method."""
    return scene_variant((ROOT / "scenes" / "isotropic_paper.toml").read_text(),
                         {**from_run(state_file), "stages.0.pressures": [pressure],
                          **method_changes(method)}, header=f"bench_gem_methods: {method}")


def scene_for(state_file: Path, method: str, pressure: float = 1.65e5):
    return parse_scene(scene_text(state_file, method, pressure))


def require_states(sizes, states: Path = STATES) -> None:
    """Stop, naming the command that makes them, when a size has no stored state."""
    missing = [n for n in sizes if not (states / f"iso_{n}.h5").exists()]
    if missing:
        recipe = (" --recipe fire (or --recipe tile: four copies of a stored quarter)"
                  if states.name == "fire" else "")
        raise SystemExit(f"no stored state for {missing} discs in {states}: run python "
                         f"benchmarks/make_states.py --sizes {' '.join(map(str, missing))}"
                         f"{recipe}")


def one_step(state_file: Path, method: str) -> dict:
    scene = scene_for(state_file, method)
    st = state_from_run(scene, state_file)
    solver = GEMSolver(scene)
    step = next(iter(programme(scene)))
    t0 = time.perf_counter()
    s = solver.solve_step_inplace(st, step)
    return {"method": method, "discs": st.n, "iterations": s.iterations,
            "corrections": s.corrections, "tried": s.tried,
            "factorisations": s.factorisations, "restarts": s.fire_restarts,
            "seconds": time.perf_counter() - t0,
            "residual": s.residual, "stress_error": s.stress_error}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/bench_gem_methods.py "
                                        "--sizes 500 2000")
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 8000])
    ap.add_argument("--methods", nargs="+", default=["jacobi", "twolevel"],
                    help="the releases to run, in this order at each size (the first is the "
                         "reference of the ratios): jacobi, twolevel, fire, with options after "
                         "+ (fire+landing, fire+landing+coarse)")
    ap.add_argument("--states", type=Path, default=STATES,
                    help="folder of the stored states iso_N.h5 (default benchmarks/states; "
                         "benchmarks/states/fire: the family made by FIRE alone)")
    ap.add_argument("--json", help="write the rows as JSON here")
    a = ap.parse_args(argv)
    methods = a.methods
    states = a.states.resolve()
    require_states(a.sizes, states)
    # numba cache load and first calls, on the smallest stored state (not a size measured)
    small = min(int(f.stem.split("_")[1]) for f in states.glob("iso_*.h5")
                if f.stem.split("_")[1].isdigit())
    t0 = time.perf_counter()
    for m in methods:
        one_step(states / f"iso_{small}.h5", m)
    cold = time.perf_counter() - t0
    print(f"cold (numba cache load, first calls, every method at {small} discs): "
          f"{cold:.2f} s")
    rows = []
    ref = methods[0]
    print(f"{'discs':>6} {'method':>20} {'iterations':>10} {'corr kept/made':>15} "
          f"{'LU':>4} {'restarts':>8} {'seconds':>8} {ref + '/method':>16} {'it ratio':>9}")
    for n in a.sizes:
        f = states / f"iso_{n}.h5"
        group = [one_step(f, m) for m in methods]
        for r in group:
            r["seconds_ratio"] = group[0]["seconds"] / r["seconds"]
            r["iterations_ratio"] = group[0]["iterations"] / r["iterations"]
            if r["method"] == "twolevel" and ref == "jacobi":
                r["ratio_jacobi_over_twolevel"] = r["seconds_ratio"]
            tail = f"{r['seconds_ratio']:.2f}" if r is not group[0] else ""
            it_tail = f"{r['iterations_ratio']:.2f}" if r is not group[0] else ""
            rows.append(r)
            print(f"{n:6d} {r['method']:>20} {r['iterations']:10d} "
                  f"{r['corrections']:7d}/{r['tried']:<7d} {r['factorisations']:4d} "
                  f"{r['restarts']:8d} {r['seconds']:8.2f} {tail:>16} {it_tail:>9}")
    fits = {}
    if len(a.sizes) >= 2:
        for m in methods:
            r = [x for x in rows if x["method"] == m]
            n = np.log([x["discs"] for x in r])
            fits[m] = {k: float(np.polyfit(n, np.log([x[k] for x in r]), 1)[0])
                       for k in ("iterations", "seconds")}
            print(f"{m}: cost per step ~ N^{fits[m]['seconds']:.2f} "
                  f"(iterations ~ N^{fits[m]['iterations']:.2f}), fitted over {a.sizes}")
    if a.json:
        results_io.save(a.json, "gem_methods", {
            "cold_s": cold, "rows": rows, "exponents": fits,
            "states": results_io.repo_path(states)})


if __name__ == "__main__":
    main()
