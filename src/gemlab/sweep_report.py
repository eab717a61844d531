"""The liquefaction resistance curve of a finished sweep: cyclic stress ratio against the
number of cycles to liquefaction, one line per solver, with the spread across seeds.

`curve_report(sweep_dir, out_dir)` reads the sweep's results table only (results.parquet,
or results.csv; every value in it was read from the run files) and writes
`liquefaction_curve.png`, `curve.csv` and `curve.md`.

Definitions:
- the cyclic stress ratio CSR is the amplitude of q over sigma_0 (the stage's total mean
  stress p);
- N, the cycles to liquefaction, is fractional: the onset's step in the cyclic stage over
  the steps of one cycle (the first cycle's first step is 1/40 at the paper's programme);
- onset: the first step with u/sigma_0 >= 0.9 or double-amplitude shear strain >= 5%
  (the first of the two); each criterion is also drawn alone;
- a run that reaches neither within its programme is a run-out, drawn at its number of
  cycles with an arrow; a seed's run-out enters the median as that number (a lower bound),
  and a median that is a run-out is drawn hollow;
- a failed run (the solver stopped) counts for the criteria it had met before it stopped,
  and is left out for the others (it might have liquefied later); curve.md lists it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from granular.errors import InputError

CRITERIA = {"N_onset": "onset: u/sigma_0 >= 0.9 or double amplitude >= 5%",
            "N_ru_0.9": "u/sigma_0 >= 0.9 alone",
            "N_da_5pct": "double-amplitude shear strain >= 5% alone"}


def read_results(sweep_dir) -> pd.DataFrame:
    d = Path(sweep_dir)
    for name, read in (("results.parquet", pd.read_parquet), ("results.csv", pd.read_csv)):
        f = d / name
        if f.exists():
            try:
                return read(f)
            except Exception as e:  # a damaged table: one line, not a traceback
                raise InputError(f"{f}: cannot read the sweep's results "
                                 f"({type(e).__name__})") from None
    raise InputError(f"{d}: not a finished sweep folder (no results.parquet or results.csv; "
                     "gemlab sweep writes them)")


def curve_table(res: pd.DataFrame) -> pd.DataFrame:
    """One row per (solver, criterion, CSR): runs, liquefied, run-outs and N's median,
    minimum and maximum over the seeds (run-outs at their programme's cycles)."""
    need = {"solver", "status", "csr_programme", "programme_cycles", *CRITERIA}
    missing = sorted(need - set(res.columns))
    if missing:
        raise InputError(f"the sweep's results have no {missing[0]} column: the curve needs "
                         "runs of a scene ending in a cyclic shear stage")
    rows = []
    columns = ["solver", "criterion", "csr", "runs", "liquefied", "runouts", "N_median",
               "N_min", "N_max", "median_is_runout"]
    for crit in CRITERIA:
        ok = usable(res, crit)
        for (solver, csr), g in ok.groupby(["solver", ok["csr_programme"].round(6)]):
            n = g[crit].to_numpy(float)
            cap = g["programme_cycles"].to_numpy(float)
            out = np.isnan(n)
            val = np.where(out, cap, n)
            med = float(np.median(val))
            rows.append({"solver": solver, "criterion": crit, "csr": float(csr),
                         "runs": len(g), "liquefied": int((~out).sum()),
                         "runouts": int(out.sum()), "N_median": med,
                         "N_min": float(val.min()), "N_max": float(val.max()),
                         # run-outs are the largest values: the median is one when
                         # they are at least half of the runs
                         "median_is_runout": bool(out.sum() >= max(1, -(-len(val) // 2)))})
    return pd.DataFrame(rows, columns=columns).sort_values(["criterion", "solver", "csr"],
                                                            kind="stable")


def usable(res: pd.DataFrame, crit: str) -> pd.DataFrame:
    """The runs that say something about criterion crit: complete runs (liquefied or run
    out), and failed runs that met it before they stopped (their N stands; a failed run
    without it says nothing: it might have liquefied later)."""
    return res[(res["status"] == "complete") | ((res["status"] == "failed") & res[crit].notna())]


def curve_report(sweep_dir, out_dir=None) -> dict:
    """Write the curve figure and tables; returns their paths."""
    from gemlab.report import _plt, _save
    res = read_results(sweep_dir)
    tab = curve_table(res)
    if tab.empty:
        raise InputError(f"{sweep_dir}: no run in the sweep to draw a curve from (none "
                         "complete, none failed after an onset)")
    out = Path(out_dir) if out_dir else Path(sweep_dir)
    out.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), sharey=True)
    solvers = sorted(tab["solver"].unique())
    colours = dict(zip(solvers, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    for ax, (crit, label) in zip(axes, CRITERIA.items()):
        for s in solvers:
            c = colours[s]
            runs = usable(res, crit)
            runs = runs[runs["solver"] == s]
            n = runs[crit].to_numpy(float)
            out_ = np.isnan(n)
            ax.scatter(n[~out_], runs["csr_programme"][~out_], s=14, color=c, alpha=0.5)
            ax.scatter(runs["programme_cycles"][out_], runs["csr_programme"][out_], s=40,
                       marker=">", facecolors="none", edgecolors=c, alpha=0.8)
            t = tab[(tab["solver"] == s) & (tab["criterion"] == crit)].sort_values("csr")
            ax.plot(t["N_median"], t["csr"], "-", color=c, label=f"{s} (median of seeds)")
            ax.hlines(t["csr"], t["N_min"], t["N_max"], color=c, alpha=0.35, lw=4)
            hollow = t["median_is_runout"].to_numpy(bool)
            ax.scatter(t["N_median"][~hollow], t["csr"][~hollow], color=c, s=36, zorder=3)
            ax.scatter(t["N_median"][hollow], t["csr"][hollow], facecolors="white",
                       edgecolors=c, s=36, zorder=3)
        ax.set_xscale("log")
        ax.xaxis.set_major_formatter(plt.FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
        ax.set_xlabel("cycles to liquefaction N [-]")
        ax.set_title(label, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("cyclic stress ratio q_amp / sigma_0 [-]")
    axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle("Liquefaction resistance: dots are runs, > run-outs (no onset within the "
                 "programme), bars the spread over seeds", fontsize=10)
    png = out / "liquefaction_curve.png"
    _save(plt, fig, png)
    csv = out / "curve.csv"
    tab.to_csv(csv, index=False)
    md = out / "curve.md"
    md.write_text(_markdown(res, tab), encoding="utf-8", errors="backslashreplace")
    return {"figure": png, "table": csv, "summary": md}


def _markdown(res: pd.DataFrame, tab: pd.DataFrame) -> str:
    lines = ["# Liquefaction resistance curve", "",
             "CSR = amplitude of q / sigma_0; N = cycles to liquefaction (the onset's step in "
             "the cyclic stage over the steps of a cycle). Medians over seeds, run-outs (no "
             "onset within the programme) counted at the programme's cycles; a median written >= "
             "is a lower bound (at least half of the seeds ran out).", ""]
    for crit, label in CRITERIA.items():
        lines += [f"## {label}", "", "| solver | CSR | runs | liquefied | run-outs | N median "
                  "| N min | N max |", "|---|---|---|---|---|---|---|---|"]
        for _, r in tab[tab["criterion"] == crit].sort_values(["solver", "csr"]).iterrows():
            med = (">= " if r["median_is_runout"] else "") + f"{r['N_median']:.3g}"
            lines.append(f"| {r['solver']} | {r['csr']:.4g} | {r['runs']} | {r['liquefied']} "
                         f"| {r['runouts']} | {med} | {r['N_min']:.3g} | {r['N_max']:.3g} |")
        lines.append("")
    bad = res[res["status"] != "complete"]
    if len(bad):
        lines += ["## Runs not complete", "", "A failed run's onsets reached before it "
                  "stopped stand in the curve; the criteria it had not met leave it out.", ""]
        for _, r in bad.iterrows():
            lines.append(f"- {r['run_id']}: {r['status']}: {r.get('reason', '')}")
        lines.append("")
    if "solver_seconds" in res and res["solver_seconds"].notna().any():
        lines.append(f"Solver time of the runs, summed (from their run files): "
                     f"{res['solver_seconds'].sum():.0f} s.")
    return "\n".join(lines) + "\n"


def is_sweep_dir(path) -> bool:
    p = Path(path)
    return p.is_dir() and any((p / f).exists() for f in ("results.parquet", "results.csv",
                                                          "sweep.toml"))


__all__ = ["CRITERIA", "curve_report", "curve_table", "is_sweep_dir", "read_results"]
