"""Consolidated isotropic states of the paper's specimen at any size, made once and stored.

The GEM Jacobi release needs about 1.3 million iterations to consolidate the 400-disc
specimen from its artificial packing (loose, random placement at solid fraction 0.55); at
10,000 discs that would take hours. The damped explicit DEM (dem_reference, local damping,
masses scaled) is the fastest solver for this compaction, so it makes the states:

1. the paper's artificial packing (scenes/isotropic_paper.toml: diameters 0.6, 0.9, 1.2 cm,
   random placement at solid fraction 0.55, seed 1) with N discs, squeezed affinely to
   solid fraction 0.68 (the most the packing file accepts: no overlap above half the
   smaller radius), so that neighbours overlap;
2. the DEM relaxes it at sigma_0 = 1.5e5 dyn/cm, the walls stress-controlled, with the
   Table 1 materials, the preparation friction (17.5 deg) and the submerged weight
   (stopping when the mean unbalanced force is 1e-4 of the mean contact force);
3. GEM (method "twolevel") then brings that state to GEM's own equilibrium at sigma_0
   (a = 100 dyn, stress_tol = 25 dyn/cm), so that every benchmark starts from an
   equilibrium by GEM's criterion.

The recipe "fire" (`--recipe fire`, into benchmarks/states/fire) skips the DEM: GEM's FIRE
release with the landing takes the squeezed packing of step 1 to its equilibrium at
sigma_0 in one stress-controlled step (same materials, preparation friction, weight and
stopping test). It makes 500 to 8,000 discs in minutes; at 32,000 discs neither the DEM
consolidation of step 2 nor this FIRE step ended within an hour (docs/results.md), so the
recipe "tile" (`--recipe tile`, same folder) puts four copies of the folder's state of
N / 4 discs side by side in a box of twice its size and brings them to equilibrium by the
same FIRE step. `--json` records each state's iterations, seconds, void ratio and
coordination (docs/results.md).

The states are not the paper's preparation (their void ratio is what the squeeze and the
relaxation give, printed), only consolidated specimens of its materials at its pressure.

Each state is a run file benchmarks/states/iso_N.h5 (its last step is the state); a
benchmark reads it with specimen.from_run. Existing files are kept.

    python benchmarks/make_states.py [--sizes 500 2000 8000] [--out benchmarks/states]
    python benchmarks/make_states.py --recipe fire --sizes 500 2000 8000
    python benchmarks/make_states.py --recipe tile --sizes 32000   # from iso_8000.h5
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from gemlab import api
from granular.packing import Packing, polydisperse, write_csv
from granular.runfile import open_run
from granular.scene import parse_scene
from granular.variant import scene_variant
import results_io

ROOT = Path(__file__).resolve().parents[1]
PAPER = (ROOT / "scenes" / "isotropic_paper.toml").read_text()


SQUEEZE_TO = 0.68


def squeezed_packing(n: int, path: Path) -> None:
    pk = polydisperse(n, [0.6, 0.9, 1.2], solid_fraction=0.55, seed=1)
    s = math.sqrt(0.55 / SQUEEZE_TO)
    x0, x1, y0, y1 = pk.box
    write_csv(path, Packing(pk.x * s, pk.r, pk.boundary, (x0 * s, x1 * s, y0 * s, y1 * s)))


def paper_scene(n: int, solver: str, from_run: str | None = None, packing: str | None = None,
                pressures=(1.5e5,)) -> str:
    changes = {"specimen": {"from_run": from_run} if from_run is not None else
               {"packing": packing},
               "solver.name": solver, "solver.method": "twolevel"}
    if pressures is not None:
        changes["stages.0.pressures"] = list(pressures)
    if solver == "dem":
        changes["dem"] = {"mass_scale": 100.0, "unbalanced_tol": 1e-4, "max_steps": 20000000,
                          "servo_step_max": 1e-4}
    return scene_variant(PAPER, changes, header=f"make_states: {n} discs, {solver}")


def fire_scene(n: int, packing: str) -> str:
    """The paper's isotropic scene on `packing`, one step to sigma_0, FIRE with the landing
    (the recipe "fire")."""
    return scene_variant(PAPER, {"specimen": {"packing": packing},
                                 "stages.0.pressures": [1.5e5], "solver.method": "fire",
                                 "solver.landing": True, "solver.max_iter": 50000000},
                         header=f"make_states: {n} discs, GEM by FIRE from the squeeze")


def _by_fire(n: int, out: Path, write_packing, what: str) -> Path:
    """iso_n.h5 in `out`: the packing `write_packing(path)` writes, brought by FIRE with the
    landing to its equilibrium at sigma_0 in one step (kept when it exists)."""
    final = out / f"iso_{n}.h5"
    if final.exists():
        print(f"{final}: exists, kept")
        return final
    pack = out / f"pack_{n}.csv"
    write_packing(pack)
    t0 = time.perf_counter()
    tmp = out / f"iso_{n}.partial.h5"
    api.run(parse_scene(fire_scene(n, str(pack))), tmp, progress=True, overwrite=True)
    tmp.rename(final)
    print(f"{final}: {n} discs, {what}, GEM by FIRE {time.perf_counter() - t0:.0f} s")
    return final


def make_fire(n: int, out: Path) -> Path:
    """The recipe "fire": the squeezed packing, brought to sigma_0 by FIRE."""
    return _by_fire(n, out, lambda p: squeezed_packing(n, p), "from the squeeze")


def tiled_packing(src: Path, path: Path) -> None:
    """Four copies of the last recorded state of `src` side by side (2 x 2) in a box of
    twice its wall distances, written as the packing CSV `path` (the recipe "tile")."""
    with open_run(src) as rf:
        data = rf.step(-1)
        r = np.asarray(rf.static["r"], float)
        x = np.asarray(data["grains"]["x"], float)
        x0, x1, y0, y1 = (float(v) for v in data["walls"]["position"])
    W, H = x1 - x0, y1 - y0
    shifts = [(0.0, 0.0), (W, 0.0), (0.0, H), (W, H)]
    xs = np.concatenate([x + np.array(d) for d in shifts])
    write_csv(path, Packing(xs, np.tile(r, 4), np.zeros(len(xs), bool),
                            (x0, x0 + 2 * W, y0, y0 + 2 * H)))


def make_tile(n: int, out: Path) -> Path:
    """The recipe "tile": the state of n / 4 discs of the same folder, four times, brought
    by FIRE with the landing to its equilibrium at sigma_0 in one step."""
    quarter = out / f"iso_{n // 4}.h5"
    if not (out / f"iso_{n}.h5").exists() and (n % 4 or not quarter.exists()):
        raise SystemExit(f"recipe tile: {n} discs needs {quarter} (n a multiple of 4)")
    return _by_fire(n, out, lambda p: tiled_packing(quarter, p),
                    f"four copies of {quarter.name}")


def make(n: int, out: Path) -> Path:
    final = out / f"iso_{n}.h5"
    if final.exists():
        print(f"{final}: exists, kept")
        return final
    dem = out / f"iso_{n}_dem.h5"
    t0 = time.perf_counter()
    if not dem.exists():
        pack = out / f"pack_{n}.csv"
        squeezed_packing(n, pack)
        api.run(parse_scene(paper_scene(n, "dem", packing=str(pack))), dem, progress=True)
    t1 = time.perf_counter()
    tmp = out / f"iso_{n}.partial.h5"
    api.run(parse_scene(paper_scene(n, "gem", from_run=str(dem))), tmp, progress=True,
            overwrite=True)
    tmp.rename(final)
    print(f"{final}: {n} discs, DEM consolidation {t1 - t0:.0f} s, GEM equilibrium "
          f"{time.perf_counter() - t1:.0f} s")
    return final


def describe(path: Path, recipe: str) -> dict:
    """What the state file `path` records of its making: GEM's iterations and seconds over
    its steps (the FIRE step of the recipe fire; GEM's equilibrium after the DEM in the
    recipe dem), its void ratio and coordination."""
    with open_run(path) as rf:
        st = rf.steps
        return {"recipe": recipe, "discs": rf.n_grains,
                "iterations": int(st["iterations"].sum()),
                "gem_seconds": float(st["seconds"].sum()),
                "void_ratio": float(st["void_ratio"].iloc[-1]),
                "coordination": float(st["coordination"].iloc[-1])}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/make_states.py --sizes 500 2000\n"
                                        "         python benchmarks/make_states.py --recipe fire "
                                        "--sizes 32000",
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 8000, 10000, 32000])
    ap.add_argument("--recipe", choices=("dem", "fire", "tile"), default="dem",
                    help="dem: the DEM consolidates, GEM (twolevel) ends it; fire: GEM by FIRE "
                         "with the landing alone; tile: four copies of the folder's state of "
                         "N / 4 discs, brought to equilibrium by FIRE (default dem)")
    ap.add_argument("--out", type=Path, default=None,
                    help="folder (default benchmarks/states, or benchmarks/states/fire for "
                         "the recipe fire)")
    ap.add_argument("--json", help="write what each state records of its making here")
    ap.add_argument("--note", default="", help="a sentence for the JSON (e.g. what ran beside)")
    a = ap.parse_args(argv)
    out = a.out or (ROOT / "benchmarks" / "states" / ("" if a.recipe == "dem" else "fire"))
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for n in a.sizes:
        f = {"dem": make, "fire": make_fire, "tile": make_tile}[a.recipe](n, out)
        rows.append(describe(f, a.recipe))
        print(f"{n} discs: {rows[-1]['iterations']:,} GEM iterations, "
              f"{rows[-1]['gem_seconds']:.0f} s, e = {rows[-1]['void_ratio']:.3f}, "
              f"Z = {rows[-1]['coordination']:.2f}")
    if a.json:
        results_io.save(a.json, "states", {"recipe": a.recipe,
                                           "folder": results_io.repo_path(out), "rows": rows},
                        note=a.note)


if __name__ == "__main__":
    main()
