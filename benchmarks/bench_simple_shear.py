"""The shipped undrained cyclic simple shear in a periodic cell over seeds: onset and cost.

Runs `scenes/cyclic_simple_shear.toml` (the paper's grains and sigma_0 consolidated in a
periodic cell, then undrained cyclic simple shear at tau = +-2.5e4 dyn/cm) with GEM for
each seed, one after another, and reads each run as `gemlab report` does: the void ratio
at sigma_0, the largest u / sigma_0 and double-amplitude gamma_xy, the onset steps
(u / sigma_0 >= 0.9, double amplitude >= 5%, the first large shear strain) and the wall
time; with --dem the cyclic stage again by the DEM from GEM's consolidated cell
(specimen.from_run; its e column is then empty). A chaotic result: each seed is one draw.

    python benchmarks/bench_simple_shear.py [--seeds 1 2 3 4 5] [--n-discs 400] [--json FILE]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import results_io
from gemlab import api
from granular.errors import GemlabError
from gemlab.report import cyclic_table, events
from granular.runfile import open_run
from granular.scene import parse_scene
from granular.variant import scene_variant

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "cyclic_simple_shear.toml"


def _run(scene, out, solver):
    """api.run; a run that stops (a solver that cannot go on) keeps its steps, and its
    file's status and reason say why."""
    try:
        api.run(scene, out, progress=False, solver=solver)
    except GemlabError as e:
        print(f"{Path(scene).name}: {e}", flush=True)
    return out


def _row(h5, seed, solver, n, wall) -> dict:
    with open_run(h5) as rf:
        st = rf.steps
        d = cyclic_table(rf)
        ev = events(d)
        before = st[st["stage"] < int(st["stage"].max())]
        e = float(before["void_ratio"].iloc[-1]) if len(before) else float("nan")
        return {"seed": seed, "solver": solver, "discs": n, "e_at_sigma0": e,
                "max_ru": float(d["ru"].max()),
                "max_double_amplitude": float(d["double_amplitude"].max()),
                "ru_0.9_step": ev["ru_0.9"], "da_5pct_step": ev["da_5pct"],
                "large_strain_step": ev["large_strain"],
                "large_strain_cycle": ev["large_strain_cycle"],
                "iterations": int(st["iterations"].sum()), "seconds": wall,
                "status": rf.status if rf.status == "complete" else
                f"{rf.status} at step {rf.n_steps + 1}: {str(rf.reason)[:120]}"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="example:\n  python benchmarks/bench_simple_shear.py "
                                        "--seeds 1 2 3 4 5 --json out.json")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--n-discs", type=int, default=400)
    ap.add_argument("--dem", action="store_true",
                    help="also run the cyclic stage by the DEM from GEM's consolidated cell")
    ap.add_argument("--json", help="write the rows here (benchmarks/results_io envelope)")
    a = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in a.seeds:
            text = scene_variant(SCENE.read_text(), {"specimen.seed": seed,
                                                     "specimen.n_discs": a.n_discs},
                                 header=f"seed {seed}")
            path = Path(tmp) / f"css_{seed}.toml"
            path.write_text(text)
            runs = [("gem", path, None)]
            t0 = time.perf_counter()
            out = _run(path, Path(tmp) / f"css_{seed}.h5", None)
            walls = [time.perf_counter() - t0]
            if a.dem:  # the cyclic stage by the DEM, from GEM's consolidated cell
                dem = Path(tmp) / f"css_{seed}_dem.toml"
                n_iso = len(parse_scene(text).stages[0].values["pressures"])
                dem.write_text(scene_variant(text, {
                    "specimen": {"from_run": str(out), "from_step": n_iso - 1},
                    "stages": tomllib.loads(text)["stages"][1:]}, header="the DEM"))
                t0 = time.perf_counter()
                _run(dem, Path(tmp) / f"css_{seed}_dem.h5", "dem")
                walls.append(time.perf_counter() - t0)
                runs.append(("dem", dem, None))
            for (solver, _, _), wall in zip(runs, walls):
                h5 = Path(tmp) / (f"css_{seed}.h5" if solver == "gem" else f"css_{seed}_dem.h5")
                rows.append(_row(h5, seed, solver, a.n_discs, wall))
                r = rows[-1]
                print(f"seed {seed} {solver}: max u/sigma_0 {r['max_ru']:.3f}, max double "
                      f"amplitude {100 * r['max_double_amplitude']:.2f}%, onset "
                      f"{r['ru_0.9_step']}, {wall:.1f} s", flush=True)
    if a.json:
        results_io.save(a.json, "simple_shear", {"rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
