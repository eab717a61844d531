"""docs/results.md from the benchmarks' JSON: every measured figure in one home.

Each file in benchmarks/results/ is one benchmark's output in its envelope
(benchmarks/results_io.py: kind, date, machine, command, commit, data). This script renders
them, grouped by kind in the order of SECTIONS, each table with the date, the machine and
the command that made it, so that measuring again is the command beside the figure and
then this script (and one commit). Iterations are deterministic; seconds are one run on a
shared machine and are only compared within one file.

    python benchmarks/results.py [--check]   # --check: exit 1 when docs/results.md is stale
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import results_io

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
DOC = ROOT / "docs" / "results.md"


def _f(x, fmt="{:,}"):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    if isinstance(x, float) and fmt == "{:,}":
        fmt = "{:.3g}"
    return fmt.format(x)


def table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def provenance(env: dict, name: str) -> str:
    m = env["machine"]
    load = (f", load average {m['load_average']:.1f} at the end"
            if m.get("load_average") is not None else "")
    line = (f"*{name}: measured {env['date']} on {m['cores']} cores ({m['cpu']}, "
            f"{m['memory_gb']} GB{load}), commit {env['commit']}: `{env['command']}`.*")
    return line + (f" {env['note']}" if env.get("note") else "")


def paper(envs):
    out = []
    for name, e in envs:
        d = e["data"]
        rows = [[s["seed"], s["release"], _f(s["void_ratio"], "{:.3f}"),
                 _f(s["coordination"], "{:.2f}"), _f(s["iterations"]),
                 f"{_f(s['ru_0.9'], '{:.0f}')} (cycle {_f(s['ru_0.9_cycle'], '{:.0f}')})",
                 f"{_f(s['da_5pct'], '{:.0f}')} (cycle {_f(s['da_5pct_cycle'], '{:.0f}')})",
                 s["status"]] for s in d["seeds"]]
        w = d["wall_seconds"]
        out.append(f"Wall time **{int(w // 60)} min {w % 60:.0f} s** for the five seeds, two "
                   f"at a time (load average {d['load_before']:.2f} before, "
                   f"{d['load_after']:.2f} after; numba's cache "
                   f"{'warm' if d['numba_cache_before'] else 'cold'}).")
        out.append(table(["seed", "release", "e at sigma_0", "Z", "iterations",
                          "u/sigma_0 >= 0.9 at step", "double-amplitude gamma >= 5% at step",
                          "status"], rows))
        out.append(provenance(e, name))
    return out


def cyclic_same_start(envs):
    rows = []
    for name, e in envs:
        d = e["data"]
        r = d["rows"]
        ij = np.array([x["jacobi"]["iterations"] for x in r])
        io = np.array([x["twolevel"]["iterations"] for x in r])  # the other method's slot
        more = np.flatnonzero(io > 1.1 * ij)
        worst = "; ".join(f"step {int(k) + 1}, {io[k] / ij[k]:.2f}x" for k in more[:4])
        u = np.array([x["jacobi"]["u"] for x in r]) / 1.5e5
        on = np.flatnonzero(u >= 0.9)
        rows.append([name, d["against"], len(r), _f(int(ij.sum())), _f(int(io.sum())),
                     f"{ij.sum() / io.sum():.2f}x", f"{len(more)}" + (f" ({worst})" if worst
                                                                      else ""),
                     f"step {int(on[0]) + 1}" if on.size else "none"])
    if len(envs) > 1:
        tj = sum(sum(x["jacobi"]["iterations"] for x in e["data"]["rows"]) for _, e in envs)
        to = sum(sum(x["twolevel"]["iterations"] for x in e["data"]["rows"]) for _, e in envs)
        rows.append(["all", "", sum(len(e["data"]["rows"]) for _, e in envs), _f(tj), _f(to),
                     f"{tj / to:.2f}x", "", ""])
    out = [table(["file", "release", "steps", "Jacobi iterations", "its iterations",
                  "fewer", "steps with > 10% more iterations", "Jacobi's onset"], rows)]
    out += [provenance(e, name) for name, e in envs]
    return out


def gem_methods(envs):
    out = []
    for name, e in envs:
        d = e["data"]
        rows = [[r["discs"], r["method"], _f(r["iterations"]),
                 f"{r['iterations_ratio']:.2f}", f"{r['seconds']:.2f}",
                 f"{r['seconds_ratio']:.2f}"] for r in d["rows"]]
        ref = d["rows"][0]["method"]
        # the files written before the folder was recorded ran on the DEM-made states
        out.append(f"From the states in `{d.get('states', 'benchmarks/states')}`.")
        out.append(table(["discs", "release", "iterations", f"{ref} / it (iterations)",
                          "seconds", f"{ref} / it (seconds)"], rows))
        if d.get("exponents"):
            out.append("Power laws fitted over the sizes: " + "; ".join(
                f"{m}: iterations N^{x['iterations']:.2f}, seconds N^{x['seconds']:.2f}"
                for m, x in d["exponents"].items()) + ".")
        out.append(provenance(e, name))
    return out


def states(envs):
    out = []
    for name, e in envs:
        d = e["data"]
        rows = [[r["discs"], _f(r["iterations"]), f"{r['gem_seconds']:.0f}",
                 f"{r['void_ratio']:.3f}", f"{r['coordination']:.2f}"] for r in d["rows"]]
        out.append(f"Recipe `{d['recipe']}`, in `{d['folder']}`.")
        out.append(table(["discs", "GEM iterations", "GEM seconds", "void ratio e",
                          "coordination Z"], rows))
        out.append(provenance(e, name))
    return out


def suite_methods(envs):
    out = []
    for name, e in envs:
        rows = [[r["case"], r["method"], r["end"] if len(r["end"]) < 90 else
                 r["end"][:87] + "...", r["steps"], _f(r["iterations"]),
                 f"{r['seconds']:.1f}", "yes" if r["stop_listed"] else "no"]
                for r in e["data"]]
        out.append(table(["case", "release", "end", "steps", "iterations", "seconds",
                          "a stop listed for the Jacobi release"], rows))
        out.append(provenance(e, name))
    return out


def fire_params(envs):
    out = []
    for name, e in envs:
        rows = [[r["discs"], r["variant"], _f(r["iterations"]), _f(r["restarts"]),
                 _f(r["landed"]), f"{r['seconds']:.1f}"] for r in e["data"]]
        out.append(table(["discs", "FIRE parameter", "iterations", "restarts", "landings",
                          "seconds"], rows))
        out.append(provenance(e, name))
    return out


def predictor(envs):
    out = []
    for name, e in envs:
        rows = []
        for label in dict.fromkeys(r["programme"] for r in e["data"]):
            g = [r for r in e["data"] if r["programme"] == label]
            t = {k: sum(r[k] for r in g) for k in ("plain", "oracle", "previous")}
            rows.append([label, len(g), _f(t["plain"]),
                         f"{_f(t['oracle'])} ({t['plain'] / t['oracle']:.2f}x)",
                         f"{_f(t['previous'])} ({t['plain'] / t['previous']:.2f}x)"])
        out.append(table(["programme", "steps", "iterations without a predictor",
                          "the oracle (each step's own final strain)",
                          "the previous step's response"], rows))
        out.append(provenance(e, name))
    return out


def runfile_checks(envs):
    out = []
    for name, e in envs:
        d = e["data"]
        ops = [k for k, v in d.items() if isinstance(v, dict) and "ratio" in v]
        rows = [[op, f"{d[op]['checked_s']:.3f}", f"{d[op]['unchecked_s']:.3f}",
                 f"{d[op]['ratio']:.3f}"] for op in ops]
        out.append(f"{d.get('discs', '?')} discs, {d.get('steps', '?')} steps, medians of "
                   f"{d.get('repeats', '?')} runs. {d.get('note', '')}")
        out.append(table(["operation", "checked [s]", "unchecked [s]", "ratio"], rows))
        out.append(provenance(e, name))
    return out


def cell_agreement(envs):
    out = []
    for name, e in envs:
        rows = e["data"]["rows"]
        body = []
        for r in rows:
            g, d = r["gem_dsigma"], r["dem_dsigma"]
            body.append([r["discs"], r["increment"], f"{r['size']:g}",
                         f"{r['friction_deg']:g}", r["contacts"],
                         ", ".join(f"{v:.4g}" for v in g), ", ".join(f"{v:.4g}" for v in d),
                         f"{r['error']:.2g}", _f(r["gem_iterations"]),
                         _f(r["dem_time_steps"]), r["gem_s"], r["dem_s"]])
        out.append(table(["discs", "increment", "size", "test friction [deg]", "contacts",
                          "GEM dsigma xx, yy, xy [dyn/cm]", "DEM dsigma xx, yy, xy [dyn/cm]",
                          "error", "GEM iterations", "DEM time steps", "GEM s", "DEM s"],
                         body))
        out.append(provenance(e, name))
    return out


#: the paper's figures of a study cell: (column stem, heading, the paper's value, format)
STUDY = (("ru_0.9_cycle", "onset cycle", 3, "d"), ("top_dD", "top dD/s0", 2.739e-3, ".2e"),
         ("dD_20th", "20th dD/s0", 0.113e-3, ".2e"), ("pmax_low", "min P_max %", 10.2, ".1f"),
         ("pmax_high", "max P_max %", 62.2, ".1f"),
         ("pmax_over_50", "P_max > 50%", 2, "d"), ("top20_cycle1", "top-20 in cycle 1", 7, "d"))


def paper_study(envs):
    out = []
    for name, e in envs:
        cells = e["data"]["cells"]
        keys = [k for k in cells[0] if k not in ("runs", "complete") and not any(
            k.startswith(s + "_") for s, *_ in STUDY) and k != "top_dD_at_large_strain_share"]
        body = []
        if not keys:  # one cell: the sweep varies the seed alone
            for c in cells:
                c["sweep"] = Path(e["data"]["sweep"]).stem
            keys = ["sweep"]
        for c in cells:
            row = [str(c[k]) for k in keys] + [f"{int(c['runs'])} ({int(c['complete'])})"]
            for stem, _, paper, fmt in STUDY:
                lo, med, hi = (c.get(f"{stem}_{s}") for s in ("min", "median", "max"))
                if med is None:
                    row.append("-")
                    continue

                def show(v):
                    if stem == "ru_0.9_cycle" and v > 4:
                        return "> 4"
                    return format(int(round(v)) if fmt == "d" else v, fmt)
                row.append(f"{show(med)} [{show(lo)}, {show(hi)}]"
                           + ("*" if lo <= paper <= hi else ""))
            s = c.get("top_dD_at_large_strain_share")
            row.append("-" if s is None else f"{100 * s:.0f}%")
            body.append(row)
        head = keys + ["runs (complete)"] + [f"{h} (paper {format(p, f)})"
                                             for _, h, p, f in STUDY] + \
            ["top dD at the first large strain (paper: yes)"]
        out.append(table(head, body))
        runs = e["data"]["runs"]
        secs = sum(r.get("solver_seconds") or 0.0 for r in runs)
        workers = e["data"].get("workers")
        out.append(f"{len(runs)} runs of {Path(e['data']['sweep']).name}, {secs:,.0f} s in "
                   "the solvers altogether"
                   + (f" ({workers} workers)." if workers else "."))
        out.append(provenance(e, name))
    return out


def generic(envs):
    out = []
    for name, e in envs:
        d = e["data"]
        rows = d if isinstance(d, list) else d.get("rows", [])
        if rows and isinstance(rows[0], dict):
            keys = [k for k, v in rows[0].items() if not isinstance(v, (dict, list))]
            out.append(table(keys, [[_f(r.get(k)) if not isinstance(r.get(k), str)
                                     else r.get(k) for k in keys] for r in rows]))
        out.append(provenance(e, name))
    return out


# (kind, heading, what it is, renderer), in the order of docs/results.md
SECTIONS = [
    ("paper", "The main job: `gemlab paper`",
     "The paper's undrained cyclic test, 400 discs, seeds 1-5 of the shipped preparation "
     "(17.5 deg), with its default release; the figures and Table 2 of seed 1 are in its "
     "report's summary.md. Chaotic runs: each seed's onset is one draw of a distribution.",
     paper),
    ("gem_cyclic_same_start", "FIRE against the Jacobi release over the paper's cyclic stage",
     "All 160 undrained steps of each seed; the Jacobi release carries the run and each step "
     "is also solved by the other release from a copy of the same state. Iterations are "
     "deterministic.", cyclic_same_start),
    ("gem_methods", "GEM's releases on one isotropic increment",
     "sigma_0 / 10 from the stored consolidated states (benchmarks/make_states.py: "
     "benchmarks/states, made by the DEM, or benchmarks/states/fire, made by FIRE alone and "
     "by tiling), a = 100 dyn; the first release of each size is the reference of the "
     "ratios.",
     gem_methods),
    ("states", "The stored consolidated states",
     "What GEM spent to make each benchmark state (benchmarks/make_states.py; the recipe "
     "fire: FIRE with the landing from the squeezed packing to sigma_0 in one step; tile: "
     "four copies of the folder's state of N / 4 discs side by side, brought to sigma_0 by "
     "the same step), and the state it made. Seconds are from the run file, measured when "
     "it was made.", states),
    ("fire_params", "FIRE's parameters off their defaults",
     "One [solver] key changed at a time, FIRE with the landing, the isotropic increment.",
     fire_params),
    ("predictor", "A strain predictor on stress-controlled steps",
     "FIRE with the landing from the same state at each step, started from the affine map "
     "of a predicted strain increment (benchmarks/bench_predictor.py); the oracle bounds "
     "what any predictor of the strain increment can gain.", predictor),
    ("suite_methods", "The comparison suite's stiff and extreme cases by GEM's releases",
     "About 40 discs each (comparisons.suite); whether GEM's stop was listed beforehand in "
     "the case (docs/comparison.md).", suite_methods),
    ("runfile_checks", "Cost of the run file's checksums", "Writing and reading with the "
     "checksums of docs/runfile.md against without.", runfile_checks),
    ("simple_shear", "Undrained cyclic simple shear in a periodic cell",
     "scenes/cyclic_simple_shear.toml by GEM (FIRE with the landing) for each seed: the "
     "paper's grains and sigma_0 consolidated in the cell, then tau = +-2.5e4 dyn/cm (CSR "
     "0.167), 40 steps a cycle, 4 cycles (benchmarks/bench_simple_shear.py); the dem rows "
     "run the cyclic stage by the DEM from GEM's consolidated cell (specimen.from_run, so "
     "no e of their own), and a run that stopped keeps the steps before, its status says "
     "why. Steps count from the start of the cyclic stage; chaotic runs, each seed one "
     "draw.", generic),
    ("paper_study", "The paper's experiment as a distribution over seeds, by cell",
     "A sweep of the paper's undrained cyclic scene (benchmarks/bench_paper_study.py, "
     "gemlab.study_report): each entry is the median [min, max] over the cell's seeds; * "
     "where the range holds the paper's value; a seed without an onset in its 4 cycles "
     "counts as later (> 4). Chaotic runs: each seed one draw.", paper_study),
    ("cell_agreement", "GEM and the DEM on one strain increment in the periodic cell",
     "A generated packing consolidated in the cell by GEM to sigma_0 = 1e5 dyn/cm "
     "(preparation friction 25 deg), then the same increment (simple shear d_gamma_xy or "
     "axial d_eps_y) by GEM (a = 1e-3 dyn) and by the DEM (unbalanced ratio 1e-8, kinetic "
     "1e-10) from that one state (benchmarks/bench_cell_agreement.py); error = max |dsigma "
     "DEM - dsigma GEM| / max |dsigma GEM|. At 80 deg test friction every contact stays "
     "elastic and both reach the one equilibrium of the same springs; at 25 deg contacts "
     "slide, and each method's path (GEM's affine move at once, the DEM's ramp) leads to "
     "its own end state. Larger increments open and close contacts (a frictional packing "
     "near isostatic: 1,429 contacts on 1,000 grains, coordination 2.9 with the "
     "rattlers), which parts them too: 1e-5 keeps the contact set, 1e-4 does not.",
     cell_agreement),
    ("cell_cost", "The periodic cell's cost per DEM time step",
     "A shaken hexagonal crystal stepped with the boundary held (benchmarks/bench_cell.py) in "
     "the fixed periodic box, the cell, and the cell tilted by a quarter of its width (the "
     "same crystal); interleaved, medians of the repeats. A file measured with the code "
     "before the cell holds its box only.", generic),
]


def render() -> str:
    envs: dict[str, list] = {}
    for f in sorted(RESULTS.glob("*.json")):
        e = results_io.load(f)
        envs.setdefault(e["kind"], []).append((f.name, e))
    parts = ["# Measured results",
             "",
             "Generated by `python benchmarks/results.py` from the JSON in "
             "`benchmarks/results/`; do not edit by hand. Each table says when, on which "
             "machine and by which command it was measured: run that command with "
             "`--json benchmarks/results/FILE.json`, then this script. Iterations are "
             "deterministic; seconds are one run on a shared machine.", ""]
    known = {k for k, *_ in SECTIONS}
    order = SECTIONS + [(k, k, "", generic) for k in sorted(envs) if k not in known]
    for kind, heading, what, fn in order:
        if kind not in envs:
            continue
        parts += [f"## {heading}", ""] + ([what, ""] if what else [])
        for block in fn(envs[kind]):
            parts += [block, ""]
    return "\n".join(parts).rstrip() + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="example: python benchmarks/results.py")
    ap.add_argument("--check", action="store_true",
                    help="write nothing; exit 1 when docs/results.md differs from the JSON")
    a = ap.parse_args(argv)
    text = render()
    if a.check:
        if not DOC.exists() or DOC.read_text() != text:
            print(f"{DOC}: stale; run python benchmarks/results.py", file=sys.stderr)
            return 1
        print(f"{DOC}: up to date")
        return 0
    DOC.write_text(text)
    print(f"{DOC}: written from {len(list(RESULTS.glob('*.json')))} files")
    return 0


if __name__ == "__main__":
    sys.exit(main())
