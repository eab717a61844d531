"""The paper's experiment as a measured distribution: a study sweep run and read by cell.

Runs a sweep of the paper's scene (default sweeps/paper_study_small.toml: 100 and 200
discs, the paper's release and FIRE with the landing, seeds 1-5; a sweep started again
skips its finished runs and resumes a cut one), then reads it as `gemlab report` does
(gemlab.study_report): per cell the median and range over the seeds of the onset cycle and
of Table 2's figures, against the paper's. Prints the table and writes its rows as JSON.

    python benchmarks/bench_paper_study.py [--sweep sweeps/paper_study_small.toml]
        [--out reports/sweeps/paper_study_small] [--workers 2] [--json FILE]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import results_io
from gemlab.study_report import study_report, study_table
from gemlab.sweep import load_sweep, run_sweep
from gemlab.sweep_report import read_results

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="example:\n  python benchmarks/bench_paper_study.py "
                                        "--workers 2 --json out.json")
    ap.add_argument("--sweep", type=Path, default=ROOT / "sweeps" / "paper_study_small.toml")
    ap.add_argument("--out", type=Path, default=None,
                    help="the sweep's folder (default reports/sweeps/NAME)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--read-only", action="store_true",
                    help="read a finished sweep's folder; run nothing")
    ap.add_argument("--json", help="write the rows here (benchmarks/results_io envelope)")
    a = ap.parse_args(argv)
    sw = load_sweep(a.sweep)
    out = a.out or ROOT / "reports" / "sweeps" / sw.name
    t0 = time.perf_counter()
    if not a.read_only:
        run_sweep(sw, out, workers=a.workers, progress=True)
    wall = time.perf_counter() - t0
    res = read_results(out)
    study_report(out)
    tab = study_table(res)
    print((out / "study.md").read_text())
    cells = [c for c in tab.columns if c.startswith("param_")]
    rows = []
    for _, r in tab.iterrows():
        row = {c.removeprefix("param_"): (r[c].item() if hasattr(r[c], "item") else r[c])
               for c in cells}
        row.update({k: (None if isinstance(v, float) and np.isnan(v) else
                        (v.item() if hasattr(v, "item") else v))
                    for k, v in r.items() if not k.startswith("param_")})
        rows.append(row)
    runs = [{k: (None if isinstance(v, float) and np.isnan(v) else
                 (v.item() if hasattr(v, "item") else v)) for k, v in r.items()
             if k.startswith("param_") or k in ("status", "ru_0.9_cycle", "top_dD",
                                                 "dD_20th", "pmax_high", "solver_seconds")}
            for r in res.to_dict("records")]
    if a.json:
        results_io.save(a.json, "paper_study", {"cells": rows, "runs": runs,
                                                "sweep": str(a.sweep.relative_to(ROOT)
                                                             if a.sweep.is_absolute() and
                                                             ROOT in a.sweep.parents
                                                             else a.sweep),
                                                "wall_seconds": round(wall, 1),
                                                "workers": a.workers})
    return 0


if __name__ == "__main__":
    sys.exit(main())
