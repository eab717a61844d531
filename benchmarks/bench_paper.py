"""The main job measured: `gemlab paper` with its defaults, its wall time and every seed.

Runs `gemlab paper --out DIR` (five seeds of the shipped preparation, two at a time, the
figures and Table 2 of seed 1) in a child process, times it by the wall clock, and records
the seed table (seeds.csv: release, void ratio, coordination, iterations, the onsets) with
the machine's load average before and after, since the wall time is only comparable on an
otherwise idle machine, and whether numba's cache was there before (a cold cache adds its
compilation, about a minute).

    python benchmarks/bench_paper.py [--out reports/bench_paper] [--json out.json]
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

import results_io

COLUMNS = ["seed", "release", "status", "void_ratio", "coordination", "iterations",
           "ru_0.9", "ru_0.9_cycle", "da_5pct", "da_5pct_cycle"]


def gemlab(*args) -> None:
    subprocess.run([sys.executable, "-m", "gemlab", *args], check=True,
                   stdout=subprocess.DEVNULL)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/bench_paper.py "
                                        "--json benchmarks/results/paper.json")
    ap.add_argument("--out", type=Path, default=Path("reports/bench_paper"),
                    help="the report folder gemlab paper writes (replaced)")
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args(argv)
    import gem.kernels
    warm = any(Path(gem.kernels.__file__).parent.glob("__pycache__/kernels.*.nbi"))
    if a.out.exists():
        shutil.rmtree(a.out)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    gemlab("paper", "--out", str(a.out))
    wall = time.perf_counter() - t0
    load1 = os.getloadavg()
    seeds = pd.read_csv(a.out / "seeds.csv")
    rows = [{k: (None if pd.isna(r[k]) else r[k].item() if hasattr(r[k], "item") else r[k])
             for k in COLUMNS} for _, r in seeds.iterrows()]
    print(f"gemlab paper: {wall:.0f} s wall time ({wall / 60:.1f} min), load average "
          f"{load0[0]:.2f} before, {load1[0]:.2f} after")
    for r in rows:
        print(f"  seed {r['seed']}: e {r['void_ratio']:.3f}, {r['iterations']:,} iterations, "
              f"u/sigma_0 >= 0.9 at step {r['ru_0.9']} (cycle {r['ru_0.9_cycle']})")
    if a.json:
        results_io.save(a.json, "paper", {"wall_seconds": wall, "load_before": load0[0],
                                          "load_after": load1[0], "numba_cache_before": warm,
                                          "seeds": rows})


if __name__ == "__main__":
    main()
