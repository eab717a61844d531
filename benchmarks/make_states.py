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

The states are not the paper's preparation (their void ratio is what the squeeze and the
relaxation give, printed), only consolidated specimens of its materials at its pressure.

Each state is a run file benchmarks/states/iso_N.h5 (its last step is the state); a
benchmark reads it with specimen.from_run. Existing files are kept.

    python benchmarks/make_states.py [--sizes 500 2000 8000] [--out benchmarks/states]
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from gemlab import api
from granular.packing import Packing, polydisperse, write_csv
from granular.scene import parse_scene
from granular.variant import scene_variant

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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/make_states.py --sizes 500 2000")
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 8000, 10000, 32000])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "states")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    for n in a.sizes:
        make(n, a.out)


if __name__ == "__main__":
    main()
