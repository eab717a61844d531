"""What the run file's checks cost: a checksum of every step and field (gemlab-h64-2,
docs/runfile.md), SHA-256 of the scene and static arrays, and the reader's checks of every
value (finite, indices within the grains), against the same file written and read without
them.

A synthetic record with the layout of a GEM run of the paper's scene (the fields of
`granular.record.fields` for an undrained run with energy: 40 scalars, positions,
rotations and rattler flags, 2.2 contacts a disc with their 12 fields, the walls) at N
discs, K steps. Write: RunWriter over K steps (each step flushed, as a run does). Read:
open, then every step (`RunFile.step`, what export, report and resume do). The two
variants alternate, `--repeats` times each; the ratio is of medians.

    python benchmarks/bench_runfile_checks.py [--discs 32000] [--steps 20] [--repeats 5]
        [--json benchmarks/results/runfile_checks.json]
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from granular.runfile import RunWriter, open_run
import results_io

SCALARS = [f"s{k}" for k in range(40)]
CONTACT_FLOATS = ["fn", "ft", "slip", "du_e", "du_t", "du_d", "dd", "dd_iter", "overlap",
                  "un"]


def declaration(n: int) -> dict:
    return dict(
        n_grains=n, scalar_fields={k: np.float64 for k in SCALARS},
        grain_fields={"x": ((2,), np.float64), "w": ((), np.float64),
                      "rattler": ((), np.bool_)},
        contact_fields={"i": ((), np.int64), "j": ((), np.int64), "kind": ((), np.int8),
                        **{k: ((), np.float64) for k in CONTACT_FLOATS}},
        wall_fields={"position": ((4,), np.float64), "force": ((4,), np.float64)},
        static={"r": np.full(n, 0.3), "boundary": np.zeros(n, np.int8),
                "centre": np.zeros(2), "box": np.zeros(4), "period": np.zeros(2)},
        host_fields={"seconds": np.float64},
        ranges={"i": (0, n), "j": (0, n + 4)})


def steps(n: int, k: int, seed=1) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for s in range(k):
        m = int(2.2 * n) + s
        out.append(dict(
            scalars={name: rng.normal() for name in SCALARS},
            grains={"x": rng.uniform(0, 100, (n, 2)), "w": rng.normal(size=n),
                    "rattler": rng.random(n) < 0.1},
            contacts={"i": rng.integers(0, n, m), "j": rng.integers(0, n + 4, m),
                      "kind": rng.integers(0, 4, m).astype(np.int8),
                      **{c: rng.normal(size=m) for c in CONTACT_FLOATS}},
            walls={"position": rng.normal(size=4), "force": rng.normal(size=4)},
            host={"seconds": 1.0}))
    return out


def write(path: Path, decl: dict, data: list[dict], checksums: bool) -> float:
    t0 = time.perf_counter()
    with RunWriter(path, scene_text="[scene]\nname = 'bench'\n" * 40, attrs={"solver": "gem"},
                   checksums=checksums, **decl) as w:
        for d in data:
            w.append_step(**d)
        w.finish("complete")
    return time.perf_counter() - t0


def read(path: Path) -> float:
    t0 = time.perf_counter()
    with open_run(path) as rf:
        for k in range(rf.n_steps):
            rf.step(k)
    return time.perf_counter() - t0


def drop_caches() -> bool:
    """Empty the kernel's page cache (root only), so that the next read is from the disk."""
    try:
        os.sync()
        with open("/proc/sys/vm/drop_caches", "w") as fh:
            fh.write("3\n")
        return True
    except OSError:
        return False


def write_synced(path: Path, decl: dict, data: list[dict], checksums: bool) -> float:
    """Write, and sync the file to the disk (what a run pays in the end)."""
    t0 = time.perf_counter()
    write(path, decl, data, checksums)
    fd = os.open(path, os.O_RDONLY)
    os.fsync(fd)
    os.close(fd)
    return time.perf_counter() - t0


def export(path: Path, out: Path) -> float:
    from gemlab.export import export_vtk
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    export_vtk(path, out)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="example:\n  python benchmarks/bench_runfile_checks.py "
                                        "--discs 32000 --steps 20 --repeats 5")
    ap.add_argument("--discs", type=int, default=32000)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", type=Path, default=Path("benchmarks/results/runfile_checks.json"))
    args = ap.parse_args()
    decl = declaration(args.discs)
    data = steps(args.discs, args.steps)
    ops = ("write", "write+fsync", "read (cached)", "read (from disk)", "export")
    times = {(op, c): [] for op in ops for c in (True, False)}
    cold = drop_caches()
    with tempfile.TemporaryDirectory() as d:
        for rep in range(args.repeats):
            for c in ((True, False) if rep % 2 == 0 else (False, True)):
                f = Path(d) / f"run_{c}.h5"
                times[("write", c)].append(write(f, decl, data, c))
                times[("write+fsync", c)].append(write_synced(f, decl, data, c))
                times[("read (cached)", c)].append(read(f))
                if cold and drop_caches():
                    times[("read (from disk)", c)].append(read(f))
                times[("export", c)].append(export(f, Path(d) / "vtk"))
        size = {c: (Path(d) / f"run_{c}.h5").stat().st_size for c in (True, False)}
    res = {"discs": args.discs, "steps": args.steps, "repeats": args.repeats,
           "bytes": {"checked": size[True], "unchecked": size[False]},
           "note": "checked: a checksum per step and field (gemlab-h64-2), SHA-256 of scene "
                   "and static, value checks on read; unchecked: the same file written with "
                   "checksums=False"}
    for op in ops:
        if not times[(op, True)]:
            continue
        on, off = np.median(times[(op, True)]), np.median(times[(op, False)])
        res[op] = {"checked_s": float(on), "unchecked_s": float(off),
                   "ratio": float(on / off), "all_checked_s": times[(op, True)],
                   "all_unchecked_s": times[(op, False)]}
        print(f"{op}: {on:.3f} s checked, {off:.3f} s without checks (medians of "
              f"{len(times[(op, True)])}), ratio {on / off:.3f}")
    print(f"file: {size[True]:,} bytes checked, {size[False]:,} without")
    results_io.save(args.json, "runfile_checks", res)
    print(f"{args.json}: written")


if __name__ == "__main__":
    main()
