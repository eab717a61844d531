"""Peak memory per disc of a run, for each solver: the slope of the peak resident set size
of `gemlab run` against the disc count (the constant part, Python and the libraries, falls
out), measured on the first loading step of the paper's isotropic scene, cut short after a
few iterations (the arrays are all allocated by then; only their count matters here).

    python benchmarks/bench_memory.py                       # 2,000 and 8,000 discs
    python benchmarks/bench_memory.py --sizes 2000 32000 --json mem.json

Prints a table (peak RSS per run, and the bytes per disc between the sizes) and writes
JSON. Each run is its own process (its peak is its own).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from granular.variant import scene_variant
import results_io

ROOT = Path(__file__).resolve().parents[1]
CAPS = {"gem": {"solver.max_iter": 300}, "dem": {"dem.max_steps": 300},
        "pymunk": {"pymunk.max_steps": 30}}


def scene_text(n: int, solver: str) -> str:
    return scene_variant((ROOT / "scenes" / "isotropic_paper.toml").read_text(),
                         {"specimen.n_discs": n, **CAPS[solver]})


def peak_rss(n: int, solver: str, d: Path) -> int:
    """Peak RSS [bytes] of one capped run (it stops with 'not converged', exit 1)."""
    f = d / f"s{n}_{solver}.toml"
    f.write_text(scene_text(n, solver))
    code = ("import resource, sys\n"
            "from gemlab.cli import main\n"
            f"main(['run', {str(f)!r}, '--solver', {solver!r}, '--out', "
            f"{str(d / f'r{n}_{solver}.h5')!r}, '--quiet', '--overwrite'])\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT)
    return int(res.stdout.strip().splitlines()[-1]) * 1024  # ru_maxrss is in KiB on Linux


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="example:\n  python benchmarks/bench_memory.py "
                                        "--sizes 2000 8000")
    ap.add_argument("--sizes", type=int, nargs=2, default=[2000, 8000])
    ap.add_argument("--solvers", nargs="+", default=["gem", "dem", "pymunk"])
    ap.add_argument("--json", default=None, help="write the figures here")
    a = ap.parse_args(argv)
    n1, n2 = a.sizes
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        print(f"{'solver':8} {'peak RSS at ' + str(n1):>18} {'peak RSS at ' + str(n2):>18} "
              f"{'bytes per disc':>15}")
        for s in a.solvers:
            r1, r2 = peak_rss(n1, s, d), peak_rss(n2, s, d)
            per = (r2 - r1) / (n2 - n1)
            rows.append(dict(solver=s, n1=n1, n2=n2, rss1=r1, rss2=r2, bytes_per_disc=per))
            print(f"{s:8} {r1 / 2**20:15.1f} MiB {r2 / 2**20:15.1f} MiB {per:15.0f}")
    if a.json:
        results_io.save(a.json, "memory", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
