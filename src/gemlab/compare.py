"""`gemlab compare`: GEM against the damped explicit DEM (and pymunk) on one packing.

One packing of the paper's material (scenes/undrained_cyclic_paper.toml, with fewer discs
by default so that the whole comparison runs in minutes) is consolidated by GEM; every
solver starts from that recorded state. The sections, each writing its CSV tables:

1. directions (`comparisons.directions`): the trial direction of GEM and the DEM from one
   unbalanced state, and each method's converged increment after one frictional strain
   increment, against the linear solve of the global stiffness, at three states of the
   cyclic test: isotropic, mid-way, the last before the onset of liquefaction;
2. accuracy (`comparisons.evaluate`): every result measured by the one evaluator;
3. error against run time: sweeps of GEM's a and alpha and the DEM's time-step factor,
   damping and stopping tolerance, on one load increment and on the cyclic run up to its
   first collapse step, against a tightly converged GEM reference;
4. the cyclic undrained (and constant-volume) response of GEM, the DEM and pymunk, and
   undrained cyclic simple shear of the same packing consolidated in a periodic cell;
5. the stiff and extreme suite (`comparisons.suite`) with the stability boundaries.

pymunk is a rigid-contact reference: it is reported beside the others and enters no
verdict. `gemlab.compare_report` writes report.md and report.html from the results.

    >>> from gemlab.compare import Plan, run_compare                  # doctest: +SKIP
    >>> run_compare("reports/comparison", Plan(discs=150, cycles=2))
"""
from __future__ import annotations

import copy
import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from comparisons import directions as D
from comparisons import suite as S
from comparisons.evaluate import evaluate, stress_difference
from comparisons.stiffness import elastic_increment
from gemlab.api import make_solver, run
from gemlab.compare_report import REFERENCE_A, REFERENCE_STRESS_TOL, write_report
from gemlab.report import cyclic_table, events
from granular.contact.kernels import reset_forces
from granular.errors import GemlabError, InputError
from granular.protocols import STAGE_KINDS, programme
from granular.runfile import open_run
from granular.scene import Scene, load_scene, parse_scene, release_keys
from granular.variant import write_scene
from granular.contact.law import law_table
from granular.start import state_from_run

PAPER_SCENE = Path("scenes/undrained_cyclic_paper.toml")
D_GAMMA_TRIAL = 1e-5     # shear strain of the unbalanced state of item 1(a)
D_GAMMA_STEP = 1e-4      # shear strain of the frictional increment of item 1(b)


@dataclass(frozen=True)
class Plan:
    """What `gemlab compare` runs. discs: packing size; cycles: of the paper's cyclic
    programme; seed: of the packing; sweep_steps: the longest short cyclic run of the
    sweeps; gem_sweep, dem_sweep: the settings swept; suite: case names (None: all);
    scans: the cases that get stability scans (None: all); method: GEM's release
    (granular.scene.release_keys: "fire", the default, FIRE with the landing on the paper's
    specimen and FIRE throughout the suite's cases; "jacobi" the paper's release)."""
    discs: int = 150
    cycles: int = 2
    seed: int = 1
    sweep_steps: int = 20
    gem_sweep: tuple = tuple((a, al) for a in (1000.0, 300.0, 100.0, 30.0, 10.0)
                             for al in (0.5, 0.75))
    dem_sweep: tuple = tuple((sf, dmp, tol) for sf in (0.1, 0.2, 0.4)
                             for dmp in ("local", "viscous") for tol in (1e-2, 1e-3, 1e-4))
    suite: tuple | None = None
    scans: tuple | None = None
    gem_alphas: tuple = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0)
    dem_factors: tuple = (0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.6)
    quick: bool = False
    # NOTE: the default is FIRE with the landing since 2026-12-21: it converges on every
    # case of the suite where the paper's release stops on one, and reaches each accuracy
    # sooner than the DEM (docs/comparison.md); --method jacobi is the paper's release.
    method: str = "fire"


QUICK = Plan(discs=40, cycles=1, sweep_steps=6,
             gem_sweep=((1000.0, 0.75), (100.0, 0.75), (10.0, 0.75)),
             dem_sweep=((0.2, "local", 1e-2), (0.2, "local", 1e-3), (0.4, "viscous", 1e-3)),
             suite=("base", "kn_1e2", "kt_0", "kw_1e14", "hex_crystal"), scans=("base",),
             gem_alphas=(0.75, 1.5), dem_factors=(0.1, 0.4), quick=True)


# ---------------------------------------------------------------------------- scenes

def _materials(sc: Scene) -> dict:
    m = sc.materials

    def law(x):
        return dict(kn=x.kn, kt=x.kt, friction_deg=x.friction_deg, cohesion=x.cohesion)
    out = dict(disc_disc=law(m.disc_disc), disc_wall=law(m.disc_wall))
    if m.preparation_friction_deg is not None:
        out["preparation_friction_deg"] = m.preparation_friction_deg
    out["density"] = m.density
    return out


def _solver(sc: Scene, **over) -> dict:
    s = sc.solver
    v = dict(alpha=s.alpha, alpha1=s.alpha1, beta=s.beta, beta1=s.beta1, accuracy=s.accuracy,
             stress_tol=s.stress_tol, max_iter=s.max_iter, wall_alpha=s.wall_alpha,
             wall_step_max=s.wall_step_max)
    v.update(over)
    return v


class Scenes:
    """The comparison's scenes, all made from the paper scene's material and programme
    (scene data written by granular.variant.write_scene)."""

    def __init__(self, paper: Scene, plan: Plan, folder: Path):
        self.paper, self.plan, self.folder = paper, plan, folder
        cyc = [s for s in paper.stages if STAGE_KINDS[s.kind].undrained][0].values
        self.sigma0 = float(cyc["p"])
        c = cyc["cyclic"]
        self.cyclic = dict(increment=c["increment"], amplitude=c["amplitude"],
                           cycles=plan.cycles)
        self.kw = paper.pore_water.bulk_modulus

    def text(self, name, specimen: dict, stages: dict, water=False, solver=None, dem=None,
             boundary="walls"):
        """A scene's text: `specimen` the [specimen] table, `stages` its one stage; boundary:
        "walls" (the paper's box) or "periodic_cell" (no body force there)."""
        sc = self.paper
        data = {"scene": {"name": name}, "specimen": specimen, "materials": _materials(sc)}
        if sc.body_force is not None and boundary == "walls":
            data["body_force"] = {"weight_per_area": sc.body_force.weight_per_area,
                                  "direction": list(sc.body_force.direction)}
        data["boundary"] = {"kind": boundary}
        if water:
            data["pore_water"] = {"bulk_modulus": self.kw}
        data["stages"] = [stages]
        data["solver"] = _solver(sc, **release_keys(self.plan.method), **(solver or {}))
        if dem:
            data["dem"] = dict(dem)
        return write_scene(data, header=f"made by gemlab compare from {sc.path or sc.name}")

    def base(self, boundary="walls") -> str:
        """The consolidation of the packing, in the paper's walls or in a periodic cell."""
        sp = self.paper.specimen
        iso = [s for s in self.paper.stages if s.kind == "isotropic"][0].values["pressures"]
        spec = dict(generator="polydisperse", n_discs=self.plan.discs,
                    diameters=list(sp.diameters), solid_fraction=sp.solid_fraction,
                    aspect=sp.aspect, seed=self.plan.seed)
        st = dict(kind="isotropic", friction="preparation", pressures=list(iso))
        name = "compare_base" if boundary == "walls" else "compare_base_cell"
        return self.text(name, spec, st, boundary=boundary)

    def from_run(self, run, step=-1) -> dict:
        return {"from_run": str(Path(run).resolve()), "from_step": step}

    def cyclic_stage(self, kind, steps=None) -> dict:
        """The paper's cyclic programme as a stage of `kind`: its q targets, or a periodic
        cell's undrained simple shear with the same targets for tau at sigma_n = sigma_0."""
        c = self.cyclic
        st = {"kind": kind}
        if STAGE_KINDS[kind].undrained:
            st["p"] = self.sigma0
        if STAGE_KINDS[kind].cell_shear:
            st.update(normal="undrained", sigma_n=self.sigma0)
        if steps is not None:
            from granular.protocols import cyclic_targets
            st["q"] = [float(q) for q in
                       cyclic_targets(c["increment"], c["amplitude"], c["cycles"])[:steps]]
        else:
            st["cyclic"] = {"increment": c["increment"], "amplitude": c["amplitude"],
                            "cycles": c["cycles"]}
        return st

    def parse(self, text, name) -> Scene:
        f = self.folder / f"{name}.toml"
        f.write_text(text)
        return parse_scene(text, src=str(f), base=self.folder, path=f)


# --------------------------------------------------------------------------- solving

@dataclass
class Outcome:
    """One solver on one programme, in process: the end state, wall seconds in the solver,
    iterations or time steps, the last step's own residual, GEM's steps started again
    after a divergence (solver.divergence_retries), and how it ended."""
    solver: str
    state: object = None
    seconds: float = 0.0
    iterations: int = 0
    steps: int = 0
    retries: int = 0
    residual: float = float("nan")
    status: str = "converged"
    error: str = ""
    error_type: str = ""


def solve(scene: Scene, state, solver_name: str, steps=None) -> Outcome:
    """Run the scene's programme (or its first `steps` loading steps) on a copy of
    `state` with one solver; a typed stop is recorded, never raised."""
    sc = scene.with_solver(solver_name)
    st = copy.deepcopy(state)
    out = Outcome(solver_name)
    try:
        solver = make_solver(sc, st)
        for n, step in enumerate(programme(sc)):
            if steps is not None and n >= steps:
                break
            t0 = time.perf_counter()
            try:
                stats = solver.solve_step_inplace(st, step)
            finally:
                out.seconds += time.perf_counter() - t0
            out.iterations += int(stats.iterations)
            out.retries += int(getattr(stats, "retries", 0))
            out.steps += 1
            out.residual = float(stats.residual)
    except GemlabError as e:
        out.status = "refused" if isinstance(e, InputError) else "stopped"
        out.error, out.error_type = str(e), type(e).__name__
    out.state = st
    return out


def _finite(state) -> bool:
    return bool(np.isfinite(state.x).all() and np.isfinite(state.w).all()
                and np.isfinite(state.pairs.fn[:state.pairs.n]).all()
                and np.isfinite(state.pairs.ft[:state.pairs.n]).all())


# ------------------------------------------------------------------------ the sections

#: the cyclic cases: mode -> (stage kind, with pore water, boundary)
CYCLIC_MODES = {"undrained": ("undrained_shear", True, "walls"),
                "constant_volume": ("constant_volume_shear", False, "walls"),
                "simple_shear": ("simple_shear", True, "periodic_cell")}


def cyclic_runs(sc: Scenes, base_run: Path, runs: Path, progress,
                base_cell: Path | None = None) -> dict:
    """Item 4: the paper's undrained programme by GEM and the DEM, and constant volume by
    GEM, the DEM and pymunk, each from the recorded base state; with `base_cell` (the same
    packing consolidated in a periodic cell), undrained cyclic simple shear at the same
    tau programme by GEM and the DEM, and pymunk's refusal. Run files in `runs`."""
    out = {}
    plans = [("undrained", "gem"), ("undrained", "dem"), ("constant_volume", "gem"),
             ("constant_volume", "dem"), ("constant_volume", "pymunk")]
    if base_cell is not None:
        plans += [("simple_shear", "gem"), ("simple_shear", "dem"), ("simple_shear", "pymunk")]
    for mode, solver in plans:
        kind, water, boundary = CYCLIC_MODES[mode]
        start = base_cell if boundary == "periodic_cell" else base_run
        text = sc.text(f"compare_{mode}", sc.from_run(start), sc.cyclic_stage(kind),
                       water=water, boundary=boundary)
        scene = sc.parse(text, f"{mode}")
        f = runs / f"{mode}_{solver}.h5"
        t0 = time.perf_counter()
        status, reason = "complete", ""
        try:
            run(scene, f, progress=progress, overwrite=True, solver=solver)
        except GemlabError as e:
            status, reason = "stopped", str(e)
        out[(mode, solver)] = dict(path=f, status=status, reason=reason,
                                   wall_seconds=time.perf_counter() - t0)
    return out


def cyclic_tables(runs: dict, sigma0: float) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per step of every cyclic run (long table) and per run its onset and totals. Shear
    strain is counted from the start of the cyclic stage (gemlab.report.cyclic_table).
    For constant volume the pore pressure ratio is the equivalent one, 1 - p' / sigma_0
    (what incompressible water would carry)."""
    rows, summ = [], []
    for (mode, solver), r in runs.items():
        try:
            with open_run(r["path"]) as rf:
                if rf.n_steps == 0:
                    raise InputError(f"{r['path']}: no step completed ({r['reason']})")
                d = cyclic_table(rf)
                status = rf.status
        except (InputError, OSError) as e:  # a refused run says why it was refused
            summ.append(dict(mode=mode, solver=solver, status="no cyclic steps",
                             reason=r["reason"] or str(e)))
            continue
        if mode == "constant_volume":
            d["ru"] = 1.0 - d["p"] / sigma0
        ev = events(d)
        for _, x in d.iterrows():
            rows.append(dict(mode=mode, solver=solver, step=int(x["k"]), cycle=int(x["cycle"]),
                             q=float(x["q"]), p_eff=float(x["p"]), gamma=float(x["gamma_c"]),
                             ru=float(x["ru"]), iterations=int(x["iterations"]),
                             seconds=float(x["seconds"])))
        summ.append(dict(mode=mode, solver=solver, status=status, reason=r["reason"],
                         steps=int(len(d)), onset_step=ev["ru_0.9"],
                         onset_cycle=ev["ru_0.9_cycle"], da5_step=ev["da_5pct"],
                         da5_cycle=ev["da_5pct_cycle"], collapse_step=ev["large_strain"],
                         final_ru=float(d["ru"].iloc[-1]),
                         solver_seconds=float(d["seconds"].sum()),
                         wall_seconds=r["wall_seconds"],
                         iterations=int(d["iterations"].sum())))
    return pd.DataFrame(rows), pd.DataFrame(summ)


def cyclic_differences(steps: pd.DataFrame, summary: pd.DataFrame, sigma0: float) -> list:
    """GEM against the DEM (and pymunk, as a reference) per mode, step by step up to the
    earlier onset: the largest |p'| and |gamma| differences, and the onset cycles."""
    out = []
    for mode in CYCLIC_MODES:
        if steps.empty:
            break
        g = steps[(steps["mode"] == mode) & (steps["solver"] == "gem")].set_index("step")
        for other in ("dem", "pymunk"):
            o = steps[(steps["mode"] == mode) & (steps["solver"] == other)].set_index("step")
            if g.empty or o.empty:
                continue
            sg = summary[(summary["mode"] == mode) & (summary["solver"] == "gem")].iloc[0]
            so = summary[(summary["mode"] == mode) & (summary["solver"] == other)].iloc[0]
            ons = [v for v in (sg.get("onset_step"), so.get("onset_step")) if pd.notna(v)]
            upto = int(min(ons)) - 1 if ons else None
            common = g.index.intersection(o.index)
            if upto is not None:
                common = common[common <= max(upto, 1)]
            dp = (g.loc[common, "p_eff"] - o.loc[common, "p_eff"]).abs() / sigma0
            dgam = (g.loc[common, "gamma"] - o.loc[common, "gamma"]).abs()
            out.append(dict(mode=mode, pair=f"gem-{other}", steps_compared=int(len(common)),
                            max_dp_over_s0=float(dp.max()) if len(dp) else float("nan"),
                            mean_dp_over_s0=float(dp.mean()) if len(dp) else float("nan"),
                            max_dgamma=float(dgam.max()) if len(dgam) else float("nan"),
                            gem_onset_cycle=sg.get("onset_cycle"),
                            other_onset_cycle=so.get("onset_cycle")))
    return out


def run_accuracy(runs: dict) -> pd.DataFrame:
    """Item 2 on the cyclic runs: every recorded step of every run measured by the one
    evaluator (forces recomputed from positions and history); per run the largest
    unbalanced ratios, residual, moment residual and wall imbalance over its steps (NaN
    in a periodic cell, which has no walls)."""
    from comparisons.evaluate import evaluate_run
    rows = []
    for (mode, solver), r in runs.items():
        try:
            with open_run(r["path"]) as rf:
                n = rf.n_steps
        except (InputError, OSError):
            continue
        ev = [evaluate_run(r["path"], k) for k in range(n)]
        if not ev:
            continue
        rows.append(dict(
            mode=mode, solver=solver, steps=n,
            mean_unbalanced_ratio=float(np.mean([e["unbalanced_ratio"] for e in ev])),
            max_unbalanced_ratio=float(max(e["unbalanced_ratio"] for e in ev)),
            max_grain_unbalanced_ratio=float(max(e["max_unbalanced_ratio"] for e in ev)),
            max_residual=float(max(e["residual"] for e in ev)),
            max_moment_residual=float(max(e["max_moment_residual"] for e in ev)),
            # a periodic cell has no walls to balance: NaN
            max_wall_imbalance=float(max(max(abs(e["wall_balance_x"]), abs(e["wall_balance_y"]))
                                         for e in ev)) if "wall_balance_x" in ev[0]
            else float("nan")))
    return pd.DataFrame(rows)


def direction_states(base_run: Path, cyc: dict, summary: pd.DataFrame) -> list:
    """(label, run file, 0-based step) of the three states of item 1."""
    f = cyc[("undrained", "gem")]["path"]
    with open_run(f) as rf:
        n = rf.n_steps
    row = summary[(summary["mode"] == "undrained") & (summary["solver"] == "gem")]
    onset = row["onset_step"].iloc[0] if len(row) else None
    out = [("isotropic", base_run, -1)]
    if n >= 2:
        out.append((f"mid-way (cyclic step {n // 2})", f, n // 2 - 1))
    if onset is not None and pd.notna(onset) and int(onset) >= 2:
        out.append((f"last before liquefaction (cyclic step {int(onset) - 1})", f,
                    int(onset) - 2))
    else:
        out.append((f"last cyclic step ({n}; no onset)", f, n - 1))
    return out


def directions(sc: Scenes, states: list, progress) -> tuple:
    """Item 1 at each state: (a) trial directions; (b) converged increments of GEM, the DEM
    and pymunk after a shear strain increment D_GAMMA_STEP, against the linear solve."""
    from dem_reference.solver import DEMSolver
    per_grain, summ, networks = [], [], []
    de_a = np.array([-0.5, 0.5]) * D_GAMMA_TRIAL
    de_b = np.array([-0.5, 0.5]) * D_GAMMA_STEP
    stage = {"kind": "strain", "d_eps_x": float(de_b[0]), "d_eps_y": float(de_b[1]),
             "steps": 1}
    for label, run_file, k in _bar(states, progress, "directions"):
        scene = sc.parse(sc.text("compare_increment", sc.from_run(run_file, k), stage,
                                 dem={"unbalanced_tol": 1e-5, "kinetic_tol": 1e-10}),
                         "increment")
        st = state_from_run(scene, run_file, k)
        law = law_table(scene)
        p = st.pairs
        reset_forces(p.delta, p.j, p.n, st.n, law, p.fn, p.ft)  # the test's law from here
        dem = DEMSolver(scene.with_solver("dem"), st)           # its masses and time step
        t = D.trial_directions(D.unbalanced(st, law, de_a), law, dem.m, dt=dem.dt)
        lin, _ = elastic_increment(st, law, de_b)
        res = {name: solve(scene, st, name) for name in ("gem", "dem", "pymunk")}
        inc = {n: D.increment(st, o.state) for n, o in res.items() if o.status == "converged"}
        floor = 1e-6 * max(np.linalg.norm(lin, axis=1).max(), 1e-300)
        g = dict(state=label, grain=np.arange(st.n), x=st.x[:, 0], y=st.x[:, 1], r=st.r,
                 contacts=t["contacts"], trial_angle=t["angle"], trial_ratio=t["ratio"])
        for n, v in inc.items():
            g[f"{n}_vs_linear_angle"] = D.angle_deg(v, lin, floor)
            g[f"{n}_vs_linear_ratio"] = D.length_ratio(v, lin)
        if "gem" in inc and "dem" in inc:
            g["gem_vs_dem_angle"] = D.angle_deg(inc["gem"], inc["dem"], floor)
            g["gem_vs_dem_ratio"] = D.length_ratio(inc["gem"], inc["dem"])
        gdf = pd.DataFrame(g)
        per_grain.append(gdf)
        a = p.active()
        networks.append(dict(state=label, x=st.x.copy(), r=st.r.copy(), i=p.i[a].copy(),
                             j=p.j[a].copy(), fn=p.fn[a].copy(), wall_pos=st.wall_pos.copy(),
                             angle=gdf.get("gem_vs_dem_angle", gdf["trial_angle"]).to_numpy(),
                             trial=gdf["trial_angle"].to_numpy()))
        sliding = _sliding_share(res.get("gem"), law)
        rows = {"trial: GEM vs DEM": D.summary(t["angle"], t["ratio"])}
        for key in ("gem_vs_linear", "dem_vs_linear", "pymunk_vs_linear", "gem_vs_dem"):
            if f"{key}_angle" in gdf:
                rows[key.replace("_vs_", " vs ").replace("gem", "GEM").replace(
                    "dem", "DEM").replace("linear", "linear solve")] = D.summary(
                    gdf[f"{key}_angle"].to_numpy(), gdf[f"{key}_ratio"].to_numpy())
        for what, s in rows.items():
            summ.append(dict(state=label, comparison=what, **s,
                             sliding_share_gem=sliding))
        for n, o in res.items():
            if o.status != "converged":
                summ.append(dict(state=label, comparison=f"{n} stopped", grains=0,
                                 note=o.error))
    return pd.concat(per_grain, ignore_index=True), pd.DataFrame(summ), networks


def _sliding_share(out: Outcome | None, law) -> float:
    """Share of the touching disc-disc contacts at the Coulomb limit after the increment."""
    if out is None or out.state is None:
        return float("nan")
    p = out.state.pairs
    a = p.active()
    disc = p.j[a] < out.state.n
    if not disc.any():
        return 0.0
    cap = law[0, 2] * p.fn[a][disc] + law[0, 3]
    return float(np.mean(np.abs(p.ft[a][disc]) >= (1 - 1e-9) * cap))


def sweeps(sc: Scenes, plan: Plan, base_run: Path, collapse_step: int | None,
           progress) -> tuple[pd.DataFrame, dict]:
    """Item 3: error against wall time on (A) one undrained load increment and (B) the
    cyclic run up to its first collapse step (at most plan.sweep_steps steps)."""
    n_b = min(collapse_step or plan.sweep_steps, plan.sweep_steps)
    problems = [("one load increment", 1),
                (f"cyclic run to step {n_b}" + ("" if collapse_step and collapse_step <= n_b
                                                else " (before the first collapse step)"),
                 n_b)]
    meta = {"collapse_step": collapse_step, "short_run_steps": n_b}
    rows = []
    jobs = []
    for prob, n in problems:
        jobs.append((prob, n, "gem", {"accuracy": REFERENCE_A,
                                      "stress_tol": REFERENCE_STRESS_TOL}, None, True))
        for a, al in plan.gem_sweep:
            jobs.append((prob, n, "gem", {"accuracy": a, "alpha": al,
                                          "stress_tol": a / 4.0}, None, False))
        for sf, dmp, tol in plan.dem_sweep:
            jobs.append((prob, n, "dem", {"stress_tol": 250.0 * tol / 1e-2},
                         {"safety": sf, "damping": dmp, "unbalanced_tol": tol,
                          "kinetic_tol": tol * tol / 100.0}, False))
    refs = {}
    for prob, n, name, solver, dem, is_ref in _bar(jobs, progress, "error vs run time"):
        text = sc.text("compare_sweep", sc.from_run(base_run),
                       sc.cyclic_stage("undrained_shear", steps=n), water=True,
                       solver=solver, dem=dem)
        scene = sc.parse(text, "sweep")
        st = state_from_run(scene, base_run, -1)
        o = solve(scene, st, name)
        row = dict(problem=prob, solver=name, reference=is_ref, status=o.status,
                   seconds=o.seconds, iterations=o.iterations, steps=o.steps,
                   accuracy=solver.get("accuracy"), alpha=solver.get("alpha"),
                   safety=(dem or {}).get("safety"), damping=(dem or {}).get("damping"),
                   unbalanced_tol=(dem or {}).get("unbalanced_tol"), error=o.error)
        if o.status == "converged":
            ev = evaluate(o.state, law_table(scene))
            row.update(unbalanced_ratio=ev["unbalanced_ratio"], residual=ev["residual"],
                       max_unbalanced_ratio=ev["max_unbalanced_ratio"],
                       moment_residual=ev["max_moment_residual"],
                       wall_balance_x=ev["wall_balance_x"], wall_balance_y=ev["wall_balance_y"])
            if is_ref:
                refs[prob] = o.state
            row["stress_error"] = stress_difference(o.state, refs[prob]) if prob in refs \
                else float("nan")
        rows.append(row)
    df = pd.DataFrame(rows)
    df["pareto"] = False
    for (prob, name), g in df[(~df["reference"]) & (df["status"] == "converged")].groupby(
            ["problem", "solver"]):
        df.loc[pareto_front(g), "pareto"] = True
    return df, meta


def pareto_front(g: pd.DataFrame) -> list:
    """Index labels of the rows no other row beats in both seconds and stress_error."""
    keep = []
    for i, r in g.iterrows():
        dominated = ((g["seconds"] <= r["seconds"]) & (g["stress_error"] <= r["stress_error"])
                     & ((g["seconds"] < r["seconds"]) | (g["stress_error"] < r["stress_error"])))
        if not dominated.any():
            keep.append(i)
    return keep


def time_to_accuracy(df: pd.DataFrame, levels=(1e-2, 1e-3, 1e-4)) -> pd.DataFrame:
    """Per problem and error level, the least wall time each solver needed to reach it,
    and the ratio DEM / GEM (above 1: GEM is faster)."""
    rows = []
    ok = df[(~df["reference"]) & (df["status"] == "converged")]
    for prob, g in ok.groupby("problem", sort=False):
        for lev in levels:
            t = {}
            for name in ("gem", "dem"):
                h = g[(g["solver"] == name) & (g["stress_error"] <= lev)]
                t[name] = float(h["seconds"].min()) if len(h) else float("nan")
            rows.append(dict(problem=prob, error_level=lev, gem_seconds=t["gem"],
                             dem_seconds=t["dem"], dem_over_gem=t["dem"] / t["gem"]
                             if np.isfinite(t["gem"]) and np.isfinite(t["dem"])
                             else float("nan")))
    return pd.DataFrame(rows)


def run_suite(plan: Plan, folder: Path, progress) -> pd.DataFrame:
    """Item 5: every case by every solver, then the stability scans (GEM's alpha, the
    DEM's time-step factor over the critical step) on the cases of plan.scans."""
    cases = [c for c in S.CASES if plan.suite is None or c.name in plan.suite]
    rows = []
    jobs = [(c, s) for c in cases for s in ("gem", "dem", "pymunk")]
    scenes = {}
    base_run = None
    if any(c.consolidated for c in cases):
        base_run = folder / "base_consolidated_gem.h5"
        run(load_scene(S.write_case(S.CASES[0], folder, method=plan.method)), base_run,
            progress=False, overwrite=True)
    for c, name in _bar(jobs, progress, "stiff and extreme cases"):
        if c.name not in scenes:
            from granular.start import initial_state
            scene = load_scene(S.write_case(c, folder, base_run=base_run,
                                            method=plan.method))
            scenes[c.name] = (scene, initial_state(scene))
        scene, st0 = scenes[c.name]
        o = solve(scene, st0, name)
        row = dict(case=c.name, what=c.vary, solver=name, status=o.status,
                   expected_stop=S.expected_stop(c, name, plan.method), seconds=o.seconds,
                   iterations=o.iterations, steps=o.steps, retries=o.retries,
                   own_residual=o.residual,
                   error_type=o.error_type, error=o.error, finite=_finite(o.state))
        if o.status == "converged":
            # the law of the case's last stage (the very loose case ends with its 45 deg)
            ev = evaluate(o.state, law_table(scene, scene.stages[-1].friction))
            row.update(residual=ev["residual"], unbalanced_ratio=ev["unbalanced_ratio"],
                       n_discs=o.state.n)
        row["verdict"] = _verdict(row)
        rows.append(row)
    df = pd.DataFrame(rows)
    scans = [c for c in cases if plan.scans is None or c.name in plan.scans]
    stab = []
    sjobs = [(c, "gem") for c in scans] + [(c, "dem") for c in scans]
    own = {(r["case"], r["solver"]): r for r in rows}
    for c, name in _bar(sjobs, progress, "stability scans"):
        scene, st0 = scenes[c.name]
        r = own[(c.name, name)]
        if S.expected_stop(c, name, plan.method):  # listed to stop at its own setting
            stab.append(dict(case=c.name, solver=name, scan="not scanned: expected stop"))
            continue
        per_step = r["iterations"] / max(r["steps"], 1) if r["status"] == "converged" else 0
        budget = int(max(SCAN_BUDGET[name], 2 * per_step))
        stab.append(dict(case=c.name, solver=name, **_scan(scene, st0, name, plan, budget)))
    if stab:
        df = df.merge(pd.DataFrame(stab), on=["case", "solver"], how="left")
    return df


def _verdict(row) -> str:
    if not row["finite"]:
        return "FAIL: non-finite state"
    if row["solver"] == "pymunk":  # the rigid-contact reference enters no pass/fail check
        return f"reference: {row['status']}"
    if row["status"] == "converged":
        return "FAIL: converged but expected to stop" if row["expected_stop"] else "pass"
    if row["expected_stop"]:
        return "expected stop"
    return f"FAIL: unexpected stop ({row['error_type']})"


SCAN_BUDGET = {"gem": 400_000, "dem": 2_000_000}  # iterations / time steps a loading step


def _scan(scene: Scene, st0, name: str, plan: Plan, budget: int) -> dict:
    """The stability boundary among the plan's values of alpha (GEM) or of dt over the
    critical step (DEM): from the scene's own value upwards until the first value that
    does not converge within `budget` iterations or time steps a loading step (twice the
    case's own, at least SCAN_BUDGET), or, when the scene's own value does not, downwards
    until one does. why: SolverError (it blew up) or ConvergenceError (did not settle)."""
    values = sorted(plan.gem_alphas if name == "gem" else plan.dem_factors)
    own = (scene.solver.alpha if name == "gem"
           else scene.with_solver("dem").settings_of("dem").safety)
    start = min(range(len(values)), key=lambda k: abs(values[k] - own))

    def ok(v):
        if name == "gem":  # no retry at a lower alpha: the boundary of alpha itself
            s = replace(scene, solver=replace(scene.solver, alpha=v, max_iter=budget,
                                              divergence_retries=0))
        else:
            s = scene.with_solver("dem")
            s = s.with_settings("dem", replace(s.settings_of("dem"), safety=v,
                                               max_steps=budget))
        o = solve(s, st0, name)
        good = o.status == "converged" and _finite(o.state)
        return good, ("" if good else (o.error_type or "non-finite"))

    tried = {}
    best, first_bad, why = None, None, ""
    good, w = ok(values[start])
    tried[values[start]] = good
    if good:
        best = values[start]
        for v in values[start + 1:]:
            good, w = ok(v)
            tried[v] = good
            if not good:
                first_bad, why = v, w
                break
            best = v
    else:
        first_bad, why = values[start], w
        for v in reversed(values[:start]):
            good, w2 = ok(v)
            tried[v] = good
            if good:
                best = v
                break
            first_bad, why = v, w2
    key = "alpha" if name == "gem" else "dt_factor"
    return {f"largest_stable_{key}": best, f"first_unstable_{key}": first_bad,
            "unstable_because": why, "scan_budget": budget,
            "scan": ", ".join(f"{v:g} {'ok' if g else 'no'}" for v, g in sorted(tried.items()))}


def _bar(items, progress, desc):
    from tqdm import tqdm
    import sys
    return tqdm(items, desc=desc, disable=not progress, file=sys.stderr, dynamic_ncols=True)


# ------------------------------------------------------------------------------ main

def rewrite_report(out) -> dict:
    """Write the report of a finished `gemlab compare` folder again from its results.pkl
    (after a change of the report, without running anything); tables that the results
    lack are measured from the folder's run files."""
    import pickle
    out = Path(out)
    f = out / "results.pkl"
    if not f.exists():
        raise InputError(f"{out}: no results.pkl (not a finished gemlab compare folder)")
    with open(f, "rb") as fh:
        res = pickle.load(fh)
    if "accuracy" not in res:
        runs = {}
        for mode in CYCLIC_MODES:
            for solver in ("gem", "dem", "pymunk"):
                p = out / "runs" / f"{mode}_{solver}.h5"
                if p.exists():
                    runs[(mode, solver)] = dict(path=p)
        res["accuracy"] = run_accuracy(runs)
        res["accuracy"].to_csv(out / "accuracy.csv", index=False)
    res["report"] = write_report(out, res)
    (out / "headline.json").write_text(json.dumps(res["headline"], indent=2, default=str))
    return res


def run_compare(out, plan: Plan = Plan(), *, scene_path=PAPER_SCENE, progress=True) -> dict:
    """Run every section and write the report into `out` (see the module); returns the
    results. Completed sections' tables stay on disk if a later one fails."""
    out = Path(out)
    paper = load_scene(scene_path)
    if paper.pore_water is None or not any(STAGE_KINDS[s.kind].undrained for s in paper.stages):
        raise InputError(f"{scene_path}: gemlab compare needs the paper's undrained cyclic "
                         "scene (pore water and an undrained_shear stage)")
    out.mkdir(parents=True, exist_ok=True)
    work = out / "scenes"
    runs = out / "runs"
    work.mkdir(exist_ok=True)
    runs.mkdir(exist_ok=True)
    t_start = time.perf_counter()
    sc = Scenes(paper, plan, work)
    res: dict = {"plan": asdict(plan), "sigma0": sc.sigma0}
    base = runs / "base_gem.h5"
    t0 = time.perf_counter()
    base_scene = sc.parse(sc.base(), "base")
    res["release"] = base_scene.solver.release  # GEM's release in words, for the report
    run(base_scene, base, progress=progress, overwrite=True)
    res["base_seconds"] = time.perf_counter() - t0
    with open_run(base) as rf:
        last = rf.steps.iloc[-1]
        res["base"] = dict(n=int(rf.static["r"].shape[0]), void_ratio=float(last["void_ratio"]),
                           coordination=float(last["coordination"]))

    base_cell = runs / "base_cell_gem.h5"
    t0 = time.perf_counter()
    run(sc.parse(sc.base("periodic_cell"), "base_cell"), base_cell, progress=progress,
        overwrite=True)
    res["base_cell_seconds"] = time.perf_counter() - t0
    with open_run(base_cell) as rf:
        last = rf.steps.iloc[-1]
        res["base_cell"] = dict(void_ratio=float(last["void_ratio"]),
                                coordination=float(last["coordination"]))
    cyc = cyclic_runs(sc, base, runs, progress, base_cell)
    steps, summ = cyclic_tables(cyc, sc.sigma0)
    steps.to_csv(out / "cyclic_steps.csv", index=False)
    summ.to_csv(out / "cyclic_summary.csv", index=False)
    res["cyclic"] = summ
    res["cyclic_steps"] = steps
    res["cyclic_differences"] = pd.DataFrame(cyclic_differences(steps, summ, sc.sigma0))
    res["cyclic_differences"].to_csv(out / "cyclic_differences.csv", index=False)
    res["cyclic_runs"] = {f"{m}_{s}": dict(v, path=str(v["path"])) for (m, s), v in cyc.items()}
    res["accuracy"] = run_accuracy(cyc)
    res["accuracy"].to_csv(out / "accuracy.csv", index=False)

    states = direction_states(base, cyc, summ)
    grains, dsum, res["direction_networks"] = directions(sc, states, progress)
    grains.to_csv(out / "directions_grains.csv", index=False)
    dsum.to_csv(out / "directions_summary.csv", index=False)
    res["directions"], res["directions_grains"] = dsum, grains
    res["direction_states"] = [(lab, str(r), k) for lab, r, k in states]

    g = summ[(summ["mode"] == "undrained") & (summ["solver"] == "gem")]
    collapse = g["collapse_step"].iloc[0] if len(g) else None
    collapse = int(collapse) if collapse is not None and pd.notna(collapse) else None
    sw, meta = sweeps(sc, plan, base, collapse, progress)
    sw.to_csv(out / "error_vs_time.csv", index=False)
    tta = time_to_accuracy(sw)
    tta.to_csv(out / "time_to_accuracy.csv", index=False)
    res["sweeps"], res["sweep_meta"], res["time_to_accuracy"] = sw, meta, tta

    suite = run_suite(plan, out / "suite", progress)
    suite.to_csv(out / "suite.csv", index=False)
    res["suite"] = suite
    res["total_seconds"] = time.perf_counter() - t_start

    import pickle
    with open(out / "results.pkl", "wb") as f:  # the report can be made again from it
        pickle.dump(res, f)
    res["report"] = write_report(out, res)
    (out / "headline.json").write_text(json.dumps(res["headline"], indent=2, default=str))
    return res
