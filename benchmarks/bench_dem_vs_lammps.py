"""The explicit DEM reference beside LAMMPS (gran/hooke/history) on one periodic 2D packing.

Both codes run the same start, one of two (--packing):
- "jammed" (the default, the speed issue's): a jammed bidisperse packing, diameters 0.6 and
  0.84 cm in equal areas, made once by our DEM (random placement at solid fraction 0.5 in a
  periodic box, then the box squeezed affinely by 0.01 of solid fraction at a time, 1,500
  time steps of relaxation after each squeeze, up to 0.86, and 20,000 time steps at rest
  there), numbered in cell order (as LAMMPS sorts its atoms), and stored in
  benchmarks/states/jammed_N.npz; coordination near 4 (printed);
- "crystal": a hexagonal crystal of equal discs (r = 0.3 cm), spacing 2r - 1e-3 cm (six
  contacts each), whose relaxed pressure is exact: sqrt(3) kn delta / d.
Density 2.53 g/cm^3, kn = 1e8 dyn/cm, frictionless (kt = 0, tan phi = 0); every disc shaken
by the same random velocity (5 cm/s rms); normal viscous damping at 0.1 of critical (ours:
dashpot 2 zeta sqrt(m_eff kn); LAMMPS: gamma_n = 2 zeta sqrt(kn / m_eff), limit_damping,
with m_eff of two small discs: the same for equal discs; for the jammed packing LAMMPS's
dashpots are 0.71 to 1 times ours on the pairs with a large disc), the same time step (0.1
of ours critical), skin (0.2 r_min) and neighbour check every step, one core each (numba is
single-threaded; LAMMPS serial), runs interleaved. Our scene declares only what the
comparison needs ([output] energy = false, no walls, no water), as LAMMPS's input does.

Printed: particle-steps per second of both and their ratio (the median over the repeats),
then the physics side by side every `--every` steps: kinetic energy, pressure
(virial, 2D: sum r.f / 2A, ours the contact stress) and coordination number.

    python benchmarks/bench_dem_vs_lammps.py [--sizes 1024 4096] [--steps 5000] [--repeats 2]
        [--packing jammed|crystal] [--json out.json]

Needs the `lmp` executable (Debian: apt-get install lammps); without it, prints ours only.
"""
from __future__ import annotations

import argparse
import math
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from dem_reference.solver import DEMSolver
from granular import analysis
from granular.packing import Packing, polydisperse
from granular.scene import parse_scene
from granular.start import initial_state
import results_io

R, DELTA, RHO, KN, ZETA, V_RMS = 0.3, 1e-3, 2.53, 1e8, 0.1, 5.0
R_BIG = 0.42                       # the jammed packing's large discs [cm]
STATES = Path(__file__).resolve().parent / "states"

SCENE = f"""
[specimen]
packing = "unused.csv"
[materials]
disc_disc = {{ kn = {KN}, kt = 0.0, friction_deg = 0.0 }}
disc_wall = {{ kn = {KN}, kt = 0.0, friction_deg = 0.0 }}
density = {RHO}
[boundary]
kind = "periodic"
[output]
energy = false
[[stages]]
kind = "strain"
steps = 1
[dem]
damping = "viscous"
viscous_ratio = {ZETA}
safety = 0.1
"""


def crystal(n_side: int, seed: int = 1):
    d = 2 * R - DELTA
    nx = ny = n_side
    pts = np.array([((i + 0.5 * (j % 2) + 0.25) * d, (j + 0.5) * d * math.sqrt(3) / 2)
                    for j in range(ny) for i in range(nx)])
    box = (0.0, nx * d, 0.0, ny * d * math.sqrt(3) / 2)
    v = np.random.default_rng(seed).normal(0.0, V_RMS / math.sqrt(2), (nx * ny, 2))
    v -= v.mean(axis=0)
    return pts, np.full(len(pts), R), box, v


def _shake(n, seed):
    v = np.random.default_rng(seed + 1000).normal(0.0, V_RMS / math.sqrt(2), (n, 2))
    return v - v.mean(axis=0)


def jammed(n: int, seed: int = 1):
    """(positions, radii, box, velocities) of the jammed packing of about n discs, made
    once (see the module docstring) and stored in benchmarks/states/jammed_N.npz."""
    path = STATES / f"jammed_{n}.npz"
    if path.exists():
        z = np.load(path)
        return z["x"], z["r"], tuple(z["box"]), _shake(len(z["r"]), seed)
    t0 = time.perf_counter()
    pk = polydisperse(n, (2 * R, 2 * R_BIG), solid_fraction=0.5, seed=seed)
    scene = parse_scene(SCENE.replace("viscous_ratio = 0.1", "viscous_ratio = 0.5"))
    st = initial_state(scene, pk)
    sol = DEMSolver(scene, st)
    solid = float(np.sum(np.pi * pk.r ** 2))
    phi = solid / st.area()
    while phi < 0.86 - 1e-9:
        new = min(phi + 0.01, 0.86)
        f = math.sqrt(phi / new)       # affine squeeze about the box's corner
        st.x *= f
        st.wall_pos *= f
        st.period *= f
        st.centre *= f
        st.v[:] = 0.0
        sol.advance_inplace(st, 1500)
        phi = new
    st.v[:] = 0.0
    sol.advance_inplace(st, 20000)
    L = st.period
    x = st.x - L * np.floor((st.x - st.wall_pos[[0, 2]]) / L)   # wrapped into the box
    box = np.array(st.wall_pos, float)
    # numbered in cell order (rows of cells of the large diameter), as LAMMPS's atom sort
    # keeps its atoms (atom_modify sort, on by default every 1,000 steps): neighbours sit
    # near one another in memory in both codes
    cx = np.floor((x[:, 0] - box[0]) / (2 * R_BIG)).astype(int)
    cy = np.floor((x[:, 1] - box[2]) / (2 * R_BIG)).astype(int)
    order = np.lexsort((cx, cy))
    STATES.mkdir(parents=True, exist_ok=True)
    np.savez(path, x=x[order], r=st.r[order], box=box)
    x, r = x[order], st.r[order]
    z = 2 * int(np.sum(st.pairs.delta[:st.pairs.n] > 0)) / st.n
    print(f"made {path} in {time.perf_counter() - t0:.0f} s: {st.n} discs, solid fraction "
          f"0.86, coordination {z:.2f}")
    return x, r, tuple(box), _shake(st.n, seed)


def ours(pts, radii, box, v, steps, every):
    scene = parse_scene(SCENE)
    st = initial_state(scene, Packing(pts, radii, np.zeros(len(pts), bool), box))
    sol = DEMSolver(scene, st)
    st.v[:] = v
    rows = []

    def row(k):
        p = st.pairs
        ke = 0.5 * float(np.sum(sol.m[:, None] * st.v ** 2))
        s = analysis.contact_stress(st)
        rows.append((k, ke, 0.5 * (s[0] + s[1]), 2 * int(np.sum(p.delta[:p.n] > 0)) / st.n))
    row(0)
    t = time.perf_counter()
    for k in range(every, steps + 1, every):
        sol.advance_inplace(st, every)
        row(k)
    return time.perf_counter() - t, rows, sol.dt


def lammps(lmp, pts, radii, box, v, steps, every, dt, work: Path):
    N = len(pts)
    m_eff = 0.5 * RHO * math.pi * R * R
    gamma_n = 2 * ZETA * math.sqrt(KN / m_eff)
    lines = ["LAMMPS data file: gemlab periodic crystal", "", f"{N} atoms", "1 atom types", "",
             f"{box[0]} {box[1]} xlo xhi", f"{box[2]} {box[3]} ylo yhi", "-0.5 0.5 zlo zhi", "",
             "Atoms # sphere", ""]
    lines += [f"{k + 1} 1 {2 * rk:.15g} {RHO} {x:.15g} {y:.15g} 0.0"
              for k, ((x, y), rk) in enumerate(zip(pts, radii))]
    lines += ["", "Velocities", ""]
    lines += [f"{k + 1} {a:.15g} {b:.15g} 0.0 0.0 0.0 0.0" for k, (a, b) in enumerate(v)]
    (work / "data.crystal").write_text("\n".join(lines) + "\n")
    (work / "in.crystal").write_text(f"""units cgs
dimension 2
atom_style sphere
boundary p p p
read_data data.crystal
set group all density/disc {RHO}
pair_style gran/hooke/history {KN} 0.0 {gamma_n} 0.0 0.0 0 limit_damping
pair_coeff * *
comm_modify vel yes
neighbor {0.2 * R} bin
neigh_modify delay 0 every 1 check yes
fix 1 all nve/sphere disc
fix 2 all enforce2d
compute p all pressure NULL virial
compute c all contact/atom
compute cn all reduce ave c_c
thermo_style custom step ke c_p c_cn
thermo_modify norm no format float %.10g
thermo {every}
timestep {dt}
run {steps}
""")
    res = subprocess.run([lmp, "-in", "in.crystal", "-log", "log.crystal", "-screen", "none"],
                         cwd=work, capture_output=True, text=True)
    log = (work / "log.crystal").read_text()
    if res.returncode != 0:
        raise RuntimeError(f"lmp failed: {log[-400:]}")
    loop = float(re.search(r"Loop time of ([0-9.eE+-]+) on", log).group(1))
    rows = []
    block = log.split("Step")[1].split("Loop time")[0].splitlines()[1:]
    for ln in block:
        f = ln.split()
        if len(f) == 4:
            rows.append((int(f[0]), float(f[1]), float(f[2]), float(f[3])))
    return loop, rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/bench_dem_vs_lammps.py "
                                        "--sizes 4096 --steps 5000 --repeats 3")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 4096],
                    help="discs (crystal: squares 32 x 32, 64 x 64)")
    ap.add_argument("--packing", choices=("jammed", "crystal"), default="jammed")
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--every", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args()
    lmp = shutil.which("lmp") or shutil.which("lmp_serial")
    if lmp is None:
        print("lmp not found (apt-get install lammps): ours only")
    out = []
    for n in a.sizes:
        if a.packing == "crystal":
            side = int(round(math.sqrt(n)))
            side += side % 2
            pts, radii, box, v = crystal(side)
        else:
            pts, radii, box, v = jammed(n)
        N = len(pts)
        t = time.perf_counter()
        ours(pts, radii, box, v, 200, 100)              # compile (or load the cache), warm up
        cold = time.perf_counter() - t
        t_o, t_l = [], []
        for _ in range(a.repeats):
            t, rows_o, dt = ours(pts, radii, box, v, a.steps, a.every)
            t_o.append(t)
            if lmp:
                with tempfile.TemporaryDirectory() as tmp:
                    t, rows_l = lammps(lmp, pts, radii, box, v, a.steps, a.every, dt,
                                       Path(tmp))
                t_l.append(t)
        po = N * a.steps / float(np.median(t_o))
        line = (f"{a.packing}, {N} discs, {a.steps} steps, dt = {dt:.3g} s: ours {po:.3g} "
                f"particle-steps/s")
        row = {"packing": a.packing, "discs": N, "steps": a.steps, "dt": dt,
               "ours_particle_steps_per_s": po, "ours_seconds": t_o,
               "first_call_seconds": cold}
        if lmp:
            pl = N * a.steps / float(np.median(t_l))
            line += f", LAMMPS {pl:.3g}; ratio ours / LAMMPS {po / pl:.2f}"
            row.update(lammps_particle_steps_per_s=pl, lammps_seconds=t_l, ratio=po / pl)
        print(line + f" (first call, 200 steps: {cold:.2f} s)")
        if a.packing == "crystal":
            exact = math.sqrt(3) * KN * DELTA / (2 * R - DELTA)
            print(f"  relaxed pressure, exact: {exact:.6g} dyn/cm")
        print(f"  {'step':>6} {'KE ours [erg]':>14} {'KE LAMMPS':>12} {'p ours [dyn/cm]':>16} "
              f"{'p LAMMPS':>12} {'Z ours':>7} {'Z LAMMPS':>8}")
        lam = {r[0]: r for r in rows_l} if lmp else {}
        for k, ke, p, z in rows_o:
            lk = lam.get(k)
            print(f"  {k:6d} {ke:14.6g} {lk[1] if lk else float('nan'):12.6g} {p:16.6g} "
                  f"{lk[2] if lk else float('nan'):12.6g} {z:7.3f} "
                  f"{lk[3] if lk else float('nan'):8.3f}")
        row["physics"] = [{"step": k, "ke_ours": ke, "p_ours": p, "z_ours": z,
                           **({"ke_lammps": lam[k][1], "p_lammps": lam[k][2],
                               "z_lammps": lam[k][3]} if k in lam else {})}
                          for k, ke, p, z in rows_o]
        out.append(row)
    if a.json:
        results_io.save(a.json, "dem_vs_lammps", out)


if __name__ == "__main__":
    main()
