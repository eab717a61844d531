"""GEM's two releases on the paper's undrained cyclic test, step by step, from one state.

The cyclic stage of scenes/undrained_cyclic_paper.toml (160 undrained steps, 4 cycles)
from a consolidated specimen (default reports/isotropic_paper.h5, the last step of
`gemlab run scenes/isotropic_paper.toml --out reports/isotropic_paper.h5`), run by each
method asked for, one after the other in this process. Printed per step: iterations,
corrections kept / made and factorisations (twolevel), wall seconds, pore pressure; then
the totals, the steps where twolevel took more than 10% longer than Jacobi, the first
step where the pore pressures differ by more than 2% of sigma_0, and each method's onset
(first u / sigma_0 >= 0.9).

    python benchmarks/bench_gem_cyclic.py [--from RUN.h5 [--from-step K]] [--steps 160]
        [--methods jacobi twolevel] [--until-onset] [--json out.json]

After the first collapse step each method follows its own path, so that step k of one
run is not the state of step k of the other. --same-start compares the methods on the
same states instead: the Jacobi release carries the run, and before each of its steps
the twolevel release solves that step from a copy of the same state (both timed, the
shorter steps three times each, interleaved, the least time kept):

    python benchmarks/bench_gem_cyclic.py --same-start [--from RUN.h5 [--from-step K]]
        [--steps 160] [--json out.json]      (both methods always; --methods is not used)
"""
from __future__ import annotations

import argparse
import copy
import time
import tomllib
from pathlib import Path

import numpy as np

from bench_gem_methods import from_run, method_changes
from gem.solver import GEMSolver
from granular.protocols import programme
from granular.scene import parse_scene
from granular.start import state_from_run
from granular.variant import scene_variant
import results_io

ROOT = Path(__file__).resolve().parents[1]
SIGMA_0 = 1.5e5


def scene_for(state_file: Path, method: str, from_step: int = -1):
    text = (ROOT / "scenes" / "undrained_cyclic_paper.toml").read_text()
    stages = [s for s in tomllib.loads(text)["stages"] if s["kind"] != "isotropic"]
    return parse_scene(scene_variant(text, {**from_run(state_file, from_step), "stages": stages,
                                            **method_changes(method)}))


def run(state_file: Path, method: str, steps: int, from_step: int = -1,
        until_onset: bool = False) -> list[dict]:
    scene = scene_for(state_file, method, from_step)
    st = state_from_run(scene, state_file, from_step)
    solver = GEMSolver(scene)
    rows = []
    for k, step in enumerate(programme(scene)):
        if k >= steps:
            break
        t0 = time.perf_counter()
        s = solver.solve_step_inplace(st, step)
        rows.append({"step": k + 1, "iterations": s.iterations, "corrections": s.corrections,
                     "tried": s.tried, "factorisations": s.factorisations,
                     "seconds": time.perf_counter() - t0, "u": float(st.water[3])})
        r = rows[-1]
        print(f"{method:>9} {k + 1:4d} {r['iterations']:9d} {r['corrections']:5d}/"
              f"{r['tried']:<5d} {r['factorisations']:5d} {r['seconds']:8.3f} s "
              f"u/s0 {r['u'] / SIGMA_0:.4f}", flush=True)
        if until_onset and r["u"] >= 0.9 * SIGMA_0:
            break
    return rows


def same_start(state_file: Path, steps: int, from_step: int = -1, other: str = "twolevel",
               repeats_short: int = 3) -> list[dict]:
    """Per step of the Jacobi run: each method's iterations and least wall seconds from the
    same state (steps under 1 s timed `repeats_short` times each, in turn); `other` is the
    method set beside Jacobi (its rows are keyed "twolevel" in the JSON for either, with
    "method" naming it)."""
    scenes = {m: scene_for(state_file, m, from_step) for m in ("jacobi", other)}
    st = state_from_run(scenes["jacobi"], state_file, from_step)
    solvers = {m: GEMSolver(sc) for m, sc in scenes.items()}
    rows = []
    for k, (sj, stw) in enumerate(zip(programme(scenes["jacobi"]), programme(scenes[other]))):
        if k >= steps:
            break
        row = {"step": k + 1, "method": other}
        repeats, r = 1, 0
        while r < repeats:
            for m, step in ((other, stw), ("jacobi", sj)):
                c = copy.deepcopy(st)
                t0 = time.perf_counter()
                s = solvers[m].solve_step_inplace(c, step)
                t = time.perf_counter() - t0
                key = "jacobi" if m == "jacobi" else "twolevel"
                row[key] = {"iterations": s.iterations, "corrections": s.corrections,
                            "tried": s.tried, "factorisations": s.factorisations,
                            "restarts": s.fire_restarts,
                            "seconds": min(t, row[key]["seconds"]) if key in row else t,
                            "u": float(c.water[3])}
                if m == "jacobi":  # deterministic: every repeat ends in the same state
                    keep = c
            if r == 0 and row["jacobi"]["seconds"] < 1.0:
                repeats = repeats_short
            r += 1
        st = keep
        rows.append(row)
        j, t = row["jacobi"], row["twolevel"]
        print(f"{k + 1:4d} jacobi {j['iterations']:9d} {j['seconds']:8.3f} s | {other} "
              f"{t['iterations']:9d} {t['corrections']:5d}/{t['tried']:<5d} "
              f"{t['seconds']:8.3f} s | {t['seconds'] / j['seconds']:6.2f} | u/s0 "
              f"{j['u'] / SIGMA_0:.4f} {t['u'] / SIGMA_0:.4f}", flush=True)
    return rows


def describe(src: Path) -> str:
    """What the start file is, for the JSON's note: its scene's name, size and seed."""
    from granular.runfile import open_run
    with open_run(src) as rf:
        data = tomllib.loads(rf.scene_text)
    sp, name = data.get("specimen", {}), data.get("scene", {}).get("name", "?")
    return (f"{src.name}: scene {name}, {sp.get('n_discs', '?')} discs, seed "
            f"{sp.get('seed', '?')}, its last recorded step the start.")


def slower(tj, tt) -> str:
    """The steps where twolevel's seconds tt exceed Jacobi's tj by more than 10%: how many,
    the worst and the seconds they cost."""
    slow = np.flatnonzero(tt > 1.1 * tj)
    out = f"steps more than 10% slower: {len(slow)} of {len(tj)}"
    if len(slow):
        w = slow[np.argmax(tt[slow] / tj[slow])]
        out += (f" (worst {tt[w] / tj[w]:.2f}x at step {int(w) + 1}; "
                f"{tt[slow].sum() - tj[slow].sum():.1f} s in all)")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/bench_gem_cyclic.py "
                                        "--steps 40 --methods jacobi twolevel")
    ap.add_argument("--from", dest="src", type=Path, metavar="RUN.h5",
                    default=ROOT / "reports" / "isotropic_paper.h5",
                    help="the run file to start from (default reports/isotropic_paper.h5)")
    ap.add_argument("--steps", type=int, default=160)
    ap.add_argument("--methods", nargs="+", default=["jacobi", "twolevel"],
                    help="methods to run on their own paths (jacobi, twolevel, fire; options "
                         "after +, as for --against)")
    ap.add_argument("--against", default="twolevel",
                    help="with --same-start: the method beside Jacobi (default twolevel; "
                         "fire; options after +: fire+landing, fire+landing+coarse)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="with --same-start: timings of each step under 1 s (default 3; "
                         "iterations do not depend on it)")
    ap.add_argument("--from-step", type=int, default=-1,
                    help="the recorded step of --from to start from (0-based, negative from "
                         "the end; default the last)")
    ap.add_argument("--until-onset", action="store_true",
                    help="stop each method at its onset (the first u / sigma_0 >= 0.9)")
    ap.add_argument("--same-start", action="store_true",
                    help="both methods from the same state at every step (the Jacobi path)")
    ap.add_argument("--json", help="write the rows as JSON here")
    a = ap.parse_args(argv)
    if a.same_start and a.until_onset:
        ap.error("--same-start runs the given --steps of both methods; --until-onset is for "
                 "the runs of each method on its own path")
    if not a.src.exists():
        raise SystemExit(f"{a.src}: not found; make it with gemlab run "
                         "scenes/isotropic_paper.toml --out reports/isotropic_paper.h5")
    if a.same_start:
        rows = same_start(a.src, a.steps, a.from_step, a.against, a.repeats)
        tj = np.array([r["jacobi"]["seconds"] for r in rows])
        tt = np.array([r["twolevel"]["seconds"] for r in rows])
        ij = np.array([r["jacobi"]["iterations"] for r in rows])
        it = np.array([r["twolevel"]["iterations"] for r in rows])
        print(f"same start, {len(rows)} steps: jacobi {ij.sum()} iterations {tj.sum():.1f} s, "
              f"{a.against} {it.sum()} iterations {tt.sum():.1f} s (time ratio "
              f"{tt.sum() / tj.sum():.3f}); {slower(tj, tt)}")
        more = np.flatnonzero(it > 1.1 * ij)
        print(f"iterations: {a.against} / jacobi {it.sum() / ij.sum():.3f} over all steps; "
              f"steps with more than 10% more iterations: {len(more)} of {len(ij)}"
              + (f" (worst {np.max(it[more] / ij[more]):.2f}x at step "
                 f"{int(more[np.argmax(it[more] / ij[more])]) + 1})" if len(more) else ""))
        if a.json:
            results_io.save(a.json, "gem_cyclic_same_start", {"against": a.against, "rows": rows},
                            note=describe(a.src))
        return
    out = {m: run(a.src, m, a.steps, a.from_step, a.until_onset) for m in a.methods}
    for m, rows in out.items():
        u = np.array([r["u"] for r in rows]) / SIGMA_0
        on = np.flatnonzero(u >= 0.9)
        print(f"{m}: {sum(r['iterations'] for r in rows)} iterations, "
              f"{sum(r['seconds'] for r in rows):.1f} s, onset "
              f"{int(on[0]) + 1 if on.size else 'none'}")
    for other in ("twolevel", "fire"):
        if not {"jacobi", other} <= set(out):
            continue
        tj = np.array([r["seconds"] for r in out["jacobi"]])
        tt = np.array([r["seconds"] for r in out[other]])
        n = min(len(tj), len(tt))
        du = np.abs(np.array([r["u"] for r in out[other]][:n])
                    - np.array([r["u"] for r in out["jacobi"]][:n])) / SIGMA_0
        apart = np.flatnonzero(du > 0.02)
        print(f"{other} / jacobi time {tt[:n].sum() / tj[:n].sum():.3f}; "
              f"{slower(tj[:n], tt[:n])}; pore pressures first more than 2% of sigma_0 apart at step "
              f"{int(apart[0]) + 1 if apart.size else 'none'}")
    if a.json:
        results_io.save(a.json, "gem_cyclic_paths", out, note=describe(a.src))


if __name__ == "__main__":
    main()
