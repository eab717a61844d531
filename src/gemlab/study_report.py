"""The paper's experiment as a measured distribution (issue 22): a finished sweep of the
paper's scene read cell by cell against the paper's figures.

A cell is one combination of the sweep's parameters other than the seed (e.g. a disc
count, a preparation friction and a release); its seeds give a distribution of each of
the paper's figures (`gemlab.report.PAPER_FIGURES`: the onset cycle, Table 2's top and
20th step dissipation, the range of P_max and the steps above 50%, the top-20 steps in
cycle 1) and the share of seeds whose largest dissipation falls on the first large-strain
step. `study_report(sweep_dir, out_dir)` reads the sweep's results table only and writes
`study.csv` (one row per cell: runs, and per quantity the median, minimum and maximum),
`study.md` (the same with the paper's value in each header and whether it lies within
each cell's range) and `study.png` (small multiples: one panel per quantity, every seed a
dot, the cell's median a bar, the paper's value a dashed line).

A seed that ran its programme without an onset counts as later than its last cycle; a
failed run counts only with what it reached (as in the seed table of `gemlab paper`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from gemlab.report import PAPER_FIGURES
from gemlab.sweep_report import read_results
from granular.errors import InputError

__all__ = ["study_table", "study_report"]


def _cells(res: pd.DataFrame) -> list[str]:
    """The parameter columns that make a cell: every varied param_* but the seed."""
    return [c for c in res.columns if c.startswith("param_") and c != "param_seed"
            and res[c].nunique(dropna=False) > 1]


def _values(g: pd.DataFrame, key: str) -> np.ndarray:
    if key not in g.columns:
        return np.array([])
    v = pd.to_numeric(g[key], errors="coerce")
    if key == "ru_0.9_cycle":  # no onset in a complete programme: later than its end
        late = v.isna() & (g["status"] == "complete")
        cycles = pd.to_numeric(g.get("programme_cycles", 4), errors="coerce")
        v = v.where(~late, cycles + 1)
    return v.dropna().to_numpy(float)


def study_table(res: pd.DataFrame) -> pd.DataFrame:
    """One row per cell: its parameters, runs, and per quantity median, min and max."""
    cells = _cells(res)
    groups = res.groupby(cells, dropna=False, sort=True) if cells else [((), res)]
    rows = []
    for key, g in groups:
        key = key if isinstance(key, tuple) else (key,)
        row = dict(zip(cells, key))
        row["runs"] = int(len(g))
        row["complete"] = int((g["status"] == "complete").sum())
        for _, _, q, _ in PAPER_FIGURES:
            v = _values(g, q)
            row[f"{q}_median"] = float(np.median(v)) if v.size else np.nan
            row[f"{q}_min"] = float(v.min()) if v.size else np.nan
            row[f"{q}_max"] = float(v.max()) if v.size else np.nan
        at = g["top_dD_at_large_strain"].dropna() if "top_dD_at_large_strain" in g else []
        row["top_dD_at_large_strain_share"] = float(np.mean(at.astype(bool))) if len(at) \
            else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def _label(row, cells) -> str:
    return ", ".join(f"{c.removeprefix('param_')} {row[c]:g}" if isinstance(row[c], float)
                     else f"{c.removeprefix('param_')} {row[c]}" for c in cells) or "all runs"


def _markdown(tab: pd.DataFrame, cells, cycles: int) -> str:
    head = ["cell", "runs"] + [f"{name} (paper {format(paper, fmt)})"
                               for name, paper, _, fmt in PAPER_FIGURES] + \
        ["largest dD on the first large strain (paper: yes)"]
    lines = ["# The paper's figures by cell, over seeds", "",
             "Each entry: median [min, max] over the cell's seeds; * marks a cell whose range "
             "holds the paper's value. A seed without an onset in its programme counts as "
             "later than its last cycle (shown > N).", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, r in tab.iterrows():
        out = [_label(r, cells), f"{int(r['runs'])} ({int(r['complete'])} complete)"]
        for _, paper, q, fmt in PAPER_FIGURES:
            lo, med, hi = r[f"{q}_min"], r[f"{q}_median"], r[f"{q}_max"]
            if np.isnan(med):
                out.append("-")
                continue

            def show(v):
                if q == "ru_0.9_cycle" and v > cycles:
                    return f"> {cycles}"
                return format(int(round(v)) if fmt == "d" else v, fmt)
            star = "*" if lo <= paper <= hi else ""
            out.append(f"{show(med)} [{show(lo)}, {show(hi)}]{star}")
        s = r["top_dD_at_large_strain_share"]
        out.append("-" if np.isnan(s) else f"{100 * s:.0f}% of seeds")
        lines.append("| " + " | ".join(out) + " |")
    return "\n".join(lines) + "\n"


def _figure(res, tab, cells, path: Path):
    from gemlab.report import _plt, _save
    plt = _plt()
    n = len(PAPER_FIGURES)
    cols = 4
    rows_ = int(np.ceil(n / cols))
    fig, axs = plt.subplots(rows_, cols, figsize=(4.2 * cols, 3.4 * rows_), squeeze=False)
    labels = [_label(r, cells) for _, r in tab.iterrows()]
    groups = [g for _, g in (res.groupby(cells, dropna=False, sort=True) if cells
                             else [((), res)])]
    rng = np.random.default_rng(0)  # the dots' sideways jitter only
    for k, (name, paper, q, _) in enumerate(PAPER_FIGURES):
        ax = axs[k // cols, k % cols]
        for x, g in enumerate(groups):
            v = _values(g, q)
            ax.plot(x + rng.uniform(-0.15, 0.15, v.size), v, ".", color="C0", alpha=0.7)
            if v.size:
                ax.plot([x - 0.3, x + 0.3], [np.median(v)] * 2, "-", color="C1", lw=2)
        ax.axhline(paper, color="C3", ls="--", lw=1, label="the paper")
        if q in ("top_dD", "dD_20th"):
            ax.set_yscale("log")
        ax.set_title(name, fontsize=9)
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels, rotation=30, ha="right", fontsize=7)
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(fontsize=7)
    for k in range(n, rows_ * cols):
        axs[k // cols, k % cols].axis("off")
    fig.suptitle("The paper's figures by cell: dots are seeds, bars medians, dashed the "
                 "paper's value", fontsize=11)
    return _save(plt, fig, path)


def study_report(sweep_dir, out_dir=None) -> dict:
    """Write study.csv, study.md and study.png of a finished sweep (see the module)."""
    d = Path(sweep_dir)
    res = read_results(d)
    if "top_dD" not in res.columns and "ru_0.9_cycle" not in res.columns:
        raise InputError(f"{d}: the sweep's results have no onset or Table 2 columns: a "
                         "study needs runs of a scene ending in a cyclic shear stage")
    out = Path(out_dir) if out_dir is not None else d
    out.mkdir(parents=True, exist_ok=True)
    cells = _cells(res)
    tab = study_table(res)
    tab.to_csv(out / "study.csv", index=False)
    cycles = int(pd.to_numeric(res["programme_cycles"], errors="coerce").max()) \
        if "programme_cycles" in res and res["programme_cycles"].notna().any() else 4
    (out / "study.md").write_text(_markdown(tab, cells, cycles))
    fig = _figure(res, tab, cells, out / "study.png")
    return {"table": out / "study.csv", "summary": out / "study.md", "figure": fig,
            "cells": int(len(tab))}
