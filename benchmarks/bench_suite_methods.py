"""GEM's releases on the comparison suite's stiff and extreme cases (comparisons.suite).

Each case's scene (about 40 discs; consolidation in two isotropic steps, and two undrained
or constant-volume shear steps for the pore-water cases) is run by GEM with each release
asked for, one after the other in this process; the consolidated cases start from the base
case consolidated by the Jacobi release, as in `gemlab compare`. Printed per case and
release: how the run ended (complete, or the first line of its error), the iterations and
seconds of all its steps, and whether the stop was listed beforehand (Case.expected).

    python benchmarks/bench_suite_methods.py [--methods jacobi fire fire+landing]
        [--cases base kt_0 ...] [--skip kn_1e6] [--json out.json]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from bench_gem_methods import method_changes
from comparisons import suite as S
from gemlab.api import load_scene, open_run, run
from granular.errors import GemlabError
from granular.variant import scene_variant
import results_io


def with_method(path: Path, method: str) -> Path:
    """A copy of the case's scene file whose [solver] runs `method` (bench_gem_methods's
    names: fire, fire+landing, ...)."""
    text = scene_variant(path.read_text(), method_changes(method), base=path.parent,
                         header=f"{path.name} with the release {method}")
    out = path.with_name(f"{path.stem}_{method.replace('+', '_')}.toml")
    out.write_text(text)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/bench_suite_methods.py "
                                        "--methods jacobi fire --skip kn_1e6")
    ap.add_argument("--methods", nargs="+", default=["jacobi", "fire", "fire+landing"])
    ap.add_argument("--cases", nargs="+", default=None, help="case names (default: all)")
    ap.add_argument("--skip", nargs="+", default=[], help="case names left out")
    ap.add_argument("--json", help="write the rows as JSON here")
    a = ap.parse_args(argv)
    known = {c.name for c in S.CASES}
    for name in (a.cases or []) + a.skip:
        if name not in known:
            ap.error(f"unknown case {name!r} (known: {', '.join(sorted(known))})")
    cases = [c for c in S.CASES if (a.cases is None or c.name in a.cases)
             and c.name not in a.skip]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        base_run = folder / "base_consolidated.h5"
        run(load_scene(S.write_case(S.CASES[0], folder)), base_run, progress=False)
        for case in cases:
            src = S.write_case(case, folder, base_run=base_run)
            for m in a.methods:
                out = folder / f"{case.name}_{m.replace('+', '_')}.h5"
                t0 = time.perf_counter()
                try:
                    run(load_scene(with_method(src, m)), out, progress=False)
                    end = "complete"
                except GemlabError as e:
                    end = str(e).splitlines()[0]
                secs = time.perf_counter() - t0
                with open_run(out) as rf:
                    its = int(rf.steps["iterations"].sum()) if rf.n_steps else 0
                    steps = rf.n_steps
                listed = "gem" in case.expected
                row = {"case": case.name, "method": m, "end": end, "steps": steps,
                       "iterations": its, "seconds": secs, "stop_listed": listed}
                rows.append(row)
                flag = "" if (end == "complete") != listed else "  <- unexpected"
                print(f"{case.name:>16} {m:>14} {steps:2d} steps {its:11,d} it "
                      f"{secs:8.1f} s  {end[:90]}{flag}", flush=True)
    if a.json:
        results_io.save(a.json, "suite_methods", rows)


if __name__ == "__main__":
    main()
