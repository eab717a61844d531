"""Figures and tables of an undrained cyclic run, rebuilt from its run file alone.

`cyclic_report(run_path, out_dir)` writes the paper's figures and Table 2 for a run of
`scenes/undrained_cyclic_paper.toml` (or any scene whose last stage is an undrained or
constant-volume cyclic shear): PNG figures with units, CSV and Markdown tables, and
`summary.md` that puts each result beside the paper's statement; every step's dissipation
and P_max beside the paper's Table 2 (fig_dissipation_per_step.png,
dissipation_per_step.csv); with `animation` (gemlab.animation.write_animation),
animation.gif: the force network and the stress path step by step. It reads the record
only.

Definitions used (also printed in summary.md):
- steps are numbered from 1 at the first step of the cyclic stage, as in the paper;
- shear strain gamma = eps_y - eps_x counted from the start of the cyclic stage;
- onset of liquefaction: the first step with u/sigma_0 >= 0.9 (and 0.95), and separately the
  first with double-amplitude shear strain >= 5% within a cycle;
- the first large shear strain: the first step whose |d gamma| exceeds 1e-3 and ten times
  the median |d gamma| of the steps before it (the paper's step 110; Fig. 8a shows the step
  before it);
- P: a contact's share (%) of its step's dissipation, over the contacts with positive Eq. 24
  dissipation (Eq. 24 can be slightly negative at elastic contacts whose normal turns);
  N(P): the number of contacts whose share exceeds P; P_max: the largest share.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from granular.analysis import cell_outline, nearest_images
from granular.errors import InputError
from granular.protocols import STAGE_KINDS, cycle_of_steps, double_amplitude
from granular.record import recorded_cell
from granular.runfile import open_run


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


#: the stage kinds whose steps a cyclic report reads (a programme of shear targets)
SHEAR_KINDS = tuple(name for name, kind in STAGE_KINDS.items()
                    if kind.shear or kind.cell_shear)


def cyclic_table(rf) -> pd.DataFrame:
    """One row per step of the run's last stage, with the derived columns of the report."""
    from granular.scene import parse_scene
    kinds = [s.kind for s in parse_scene(rf.scene_text, src=str(rf.path)).stages]
    if kinds[-1] not in SHEAR_KINDS:
        raise InputError(f"{rf.path}: the run's last stage is \"{kinds[-1]}\"; a cyclic "
                         f"report needs one of {', '.join(SHEAR_KINDS)}")
    st = rf.steps
    if not len(st):
        raise InputError(f"{rf.path}: the run recorded no step (status {rf.status})")
    last = int(st["stage"].max())
    if last != len(kinds) - 1:
        raise InputError(f"{rf.path}: the run stopped before its cyclic stage "
                         f"({rf.n_steps} steps recorded, status {rf.status})")
    d = st[st["stage"] == last].copy()
    if len(d) < 2:
        raise InputError(f"{rf.path}: the last stage has fewer than two recorded steps")
    before = st[st["stage"] < last]
    # NOTE: a periodic cell's simple shear is read as the paper's shear is: its shear
    # stress tau = -sigma_xy as q, its shear strain gamma_xy as gamma
    if STAGE_KINDS[kinds[-1]].cell_shear:
        d["q"] = -d["sigma_xy"]
        d["gamma"] = d["gamma_xy"]
        before = before.assign(gamma=before["gamma_xy"])
        d.attrs["labels"] = ("tau", "tau = -sigma_xy", "gamma_xy")
    else:
        d.attrs["labels"] = ("q", "q = (s1 - s2)/2", "gamma = eps1 - eps2")
    # shear strain from the stage's start: the step before it, or for a run whose first
    # stage is the cyclic one the state it started from (0 for a generated packing)
    start = "start_gamma_xy" if STAGE_KINDS[kinds[-1]].cell_shear else "start_gamma"
    g0 = (float(before["gamma"].iloc[-1]) if len(before)
          else float(rf.attrs.get(start, 0.0)))
    d["k"] = np.arange(1, len(d) + 1)
    d["gamma_c"] = d["gamma"] - g0
    sigma0 = float(d["p_total"].iloc[0]) if "p_total" in d else float(d["p"].iloc[0])
    d.attrs["sigma0"] = sigma0
    d["ru"] = d["u"] / sigma0 if "u" in d else 0.0
    # cycles: q returns to 0 after a full programme cycle; the cycle of a step from the
    # count of q's upward zero crossings
    d["cycle"] = cycle_of_steps(d["q"].to_numpy())
    dg = np.abs(np.diff(np.concatenate([[0.0], d["gamma_c"].to_numpy()])))
    d["dgamma"] = dg
    d["double_amplitude"] = double_amplitude(d["gamma_c"].to_numpy(), d["cycle"].to_numpy())
    fab = np.sqrt((d["fabric_xx"] - d["fabric_yy"]) ** 2 + 4 * d["fabric_xy"] ** 2)
    d["fabric_anisotropy"] = fab
    return d


def first_step(d, mask):
    k = d["k"][mask]
    return int(k.iloc[0]) if len(k) else None


def events(d) -> dict:
    """Onset steps and the first large shear strain (see the module docstring)."""
    ev = {"ru_0.9": first_step(d, d["ru"] >= 0.9), "ru_0.95": first_step(d, d["ru"] >= 0.95),
          "da_5pct": first_step(d, d["double_amplitude"] >= 0.05)}
    dg = d["dgamma"].to_numpy()
    big = None
    for n in range(1, len(dg)):
        if dg[n] > 1e-3 and dg[n] > 10 * np.median(dg[:n]):
            big = n + 1
            break
    ev["large_strain"] = big
    for key in list(ev):
        k = ev[key]
        ev[key + "_cycle"] = int(d["cycle"].iloc[k - 1]) if k else None
    return ev


def shares(dd) -> np.ndarray:
    """Contacts' shares (%) of the positive Eq. 24 dissipation of a step, largest first."""
    pos = dd[dd > 0]
    if pos.size == 0:
        return np.zeros(0)
    return np.sort(pos / pos.sum() * 100.0)[::-1]


def powerlaw_fit(P):
    """Slope and R^2 of log N(P) against log P over the shares >= 0.1% (N = rank)."""
    P = P[P >= 0.1]
    if P.size < 5:
        return None, None
    N = np.arange(1, P.size + 1)
    x, y = np.log10(P), np.log10(N)
    A = np.vstack([x, np.ones_like(x)]).T
    (slope, icpt), res, *_ = np.linalg.lstsq(A, y, rcond=None)
    ss = np.sum((y - y.mean()) ** 2)
    r2 = 1 - (res[0] / ss if res.size and ss > 0 else 0.0)
    return float(slope), float(r2)


def table2(rf, d, top=20) -> pd.DataFrame:
    """The steps with the largest dD / sigma_0, with cycle and P_max (paper Table 2)."""
    sigma0 = d.attrs["sigma0"]
    t = d.sort_values("dD", ascending=False).head(top)
    rows = []
    for rank, (idx, r) in enumerate(t.iterrows(), 1):
        dd = rf.step(int(idx))["contacts"]["dd"]
        P = shares(dd)
        rows.append({"ranking": rank, "step": int(r["k"]), "cycle": int(r["cycle"]),
                     "dD/sigma0": r["dD"] / sigma0, "P_max %": float(P[0]) if P.size else 0.0,
                     "dD_iter/sigma0": r["dD_iter"] / sigma0,
                     "dD_balance/sigma0": r["dD_balance"] / sigma0})
    return pd.DataFrame(rows)


def network(rf, idx) -> dict:
    """The force network of recorded step `idx`: centres x (N, 2) and radii r [cm], the
    bars through the contact points (segments (M, 2, 2) [cm], the paper's answer A1: a
    bar as long as the sum of the radii) and their normal forces fn (M,) [dyn], and the
    boundary's outline (a closed polyline, (K, 2) [cm]) with the view's limits."""
    s = rf.step(int(idx))
    x = s["grains"]["x"]
    r = rf.static["r"]
    c = s["contacts"]
    N = len(r)
    keep = c["fn"] > 0
    i, j, fn = c["i"][keep], c["j"][keep], c["fn"][keep]
    period = recorded_cell(s["scalars"])  # a periodic cell: nearest images, its outline
    cell = period is not None
    segs = []
    for a, b in zip(i, j):
        if b < N:
            d = x[b] - x[a]
            if cell:
                d = np.array(nearest_images(d[0], d[1], period), float)
            L = np.hypot(*d)
            n = d / L
            cp = x[a] + n * (r[a] - 0.5 * (r[a] + r[b] - L))
            half = 0.5 * (r[a] + r[b])  # bar length = sum of radii (paper, answer A1)
            segs.append([cp - n * half, cp + n * half])
        else:
            wall = s["walls"]["position"]
            k = b - N
            nv = [(-1, 0), (1, 0), (0, -1), (0, 1)][k]
            cp = x[a].copy()
            cp[k // 2] = wall[k]
            segs.append([cp - np.array(nv) * r[a], cp])
    if cell:
        outline = cell_outline(np.asarray(rf.static["box"], float)[[0, 2]], period)
    else:
        w = s["walls"]["position"]
        outline = np.array([[w[0], w[2]], [w[1], w[2]], [w[1], w[3]], [w[0], w[3]],
                            [w[0], w[2]]])
    lims = (outline[:, 0].min() - 0.5, outline[:, 0].max() + 0.5,
            outline[:, 1].min() - 0.5, outline[:, 1].max() + 0.5)
    return {"x": x, "r": r, "segments": np.array(segs).reshape(-1, 2, 2), "fn": fn,
            "outline": outline, "cell": cell, "limits": lims}


def bar_widths(fn: np.ndarray) -> np.ndarray:
    """The bars' line widths [pt]: 0.2 plus 3 times the force over the step's largest."""
    fmax = fn.max() if fn.size else 1.0
    return 0.2 + 3.0 * fn / fmax


def network_title(title: str, fn: np.ndarray) -> str:
    fmax = fn.max() if fn.size else 1.0
    return f"{title}\nmax normal force {fmax:.3g} dyn (bar width proportional to force)"


#: the paper's Table 2 (Kishino): (ranking, step, cycle, dD / sigma_0, P_max [%]); the
#: column's later entries are printed without their 10^-3 (".767" is 0.767e-3: the 20th,
#: 0.113e-3, is below the first's 2.739e-3 as a ranking must be)
PAPER_TABLE2 = (
    (1, 110, 3, 2.739e-3, 17.9), (2, 121, 4, 0.767e-3, 28.4), (3, 8, 1, 0.524e-3, 29.5),
    (4, 2, 1, 0.429e-3, 59.4), (5, 69, 2, 0.299e-3, 16.9), (6, 26, 1, 0.285e-3, 47.8),
    (7, 47, 2, 0.282e-3, 20.3), (8, 45, 2, 0.224e-3, 26.0), (9, 122, 4, 0.205e-3, 20.9),
    (10, 142, 4, 0.180e-3, 13.6), (11, 27, 1, 0.178e-3, 36.5), (12, 126, 4, 0.176e-3, 23.3),
    (13, 30, 1, 0.174e-3, 30.7), (14, 70, 2, 0.172e-3, 15.7), (15, 141, 4, 0.163e-3, 20.9),
    (16, 6, 1, 0.160e-3, 31.9), (17, 5, 1, 0.157e-3, 17.0), (18, 68, 2, 0.155e-3, 32.7),
    (19, 50, 2, 0.150e-3, 10.2), (20, 139, 4, 0.113e-3, 62.2))


def dissipation_per_step(rf, d) -> pd.DataFrame:
    """Every step of the cyclic stage: dD / sigma_0 and P_max [%] (the largest contact's
    share of the step's dissipation, `shares`), from the record's per-contact dd."""
    sigma0 = d.attrs["sigma0"]
    rows = []
    for idx, r in d.iterrows():
        P = shares(rf.step(int(idx))["contacts"]["dd"])
        rows.append({"step": int(r["k"]), "cycle": int(r["cycle"]),
                     "dD/sigma0": float(r["dD"]) / sigma0,
                     "P_max %": float(P[0]) if P.size else 0.0})
    return pd.DataFrame(rows)


def _per_step_figure(plt, rf, d, out: Path) -> pd.DataFrame:
    """dD / sigma_0 and P_max of every step beside the paper's Table 2 (its 20 steps)."""
    per = dissipation_per_step(rf, d)
    per.to_csv(out / "dissipation_per_step.csv", index=False)
    paper = np.array([row[1:] for row in PAPER_TABLE2])
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax[0].bar(per["step"], per["dD/sigma0"], width=0.8, color="C0",
              label="this run, every step")
    ax[0].plot(paper[:, 0], paper[:, 2], "v", color="C3", ms=6,
               label="the paper's Table 2 (its 20 largest)")
    ax[0].set_yscale("log")
    ax[0].set_ylabel("step dissipation dD / sigma_0 [-]")
    ax[0].legend(fontsize=7)
    ax[0].set_title("Dissipation per step and its concentration, beside the paper's Table 2")
    ax[1].bar(per["step"], per["P_max %"], width=0.8, color="C0", label="this run")
    ax[1].plot(paper[:, 0], paper[:, 3], "v", color="C3", ms=6, label="the paper's Table 2")
    ax[1].axhline(50, color="0.6", ls="--", lw=0.8)
    ax[1].set_ylabel("P_max: largest contact's share [%]")
    ax[1].set_xlabel("loading step of the cyclic stage")
    ax[1].legend(fontsize=7)
    for a in ax:
        a.grid(alpha=0.3)
    _save(plt, fig, out / "fig_dissipation_per_step.png")
    return per


def _force_network(ax, rf, idx, title):
    """Bars through the contact points, thickness proportional to the normal force (Fig. 5)."""
    from matplotlib.collections import EllipseCollection, LineCollection
    net = network(rf, idx)
    x, r = net["x"], net["r"]
    ax.add_collection(EllipseCollection(2 * r, 2 * r, 0.0, units="xy", offsets=x,
                                        offset_transform=ax.transData, facecolors="none",
                                        edgecolors="0.7", linewidths=0.4))
    ax.add_collection(LineCollection(net["segments"], linewidths=bar_widths(net["fn"]),
                                     colors="k"))
    o = net["outline"]
    ax.plot(o[:, 0], o[:, 1], "k--" if net["cell"] else "k-", lw=1)
    lim = net["limits"]
    ax.set_aspect("equal")
    ax.set_xlim(lim[0], lim[1])
    ax.set_ylim(lim[2], lim[3])
    ax.set_title(network_title(title, net["fn"]), fontsize=9)
    ax.set_xlabel("x [cm]")
    ax.set_ylabel("y [cm]")


def _save(plt, fig, path, dpi=150):
    """Lay out, write and close a figure; returns its path."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _numbered(ax, xv, yv, ks, every=10):
    for xx, yy, k in zip(xv, yv, ks):
        if k % every == 0 or k == 1:
            ax.annotate(str(k), (xx, yy), fontsize=6, color="C3")


def cyclic_report(run_path, out_dir, seeds: list[dict] | None = None,
                  animation=None) -> dict:
    """Write the figures, Table 2 and summary.md of a cyclic run; returns the key numbers.

    seeds: rows of `gemlab.paper.seed_outcome` for every seed of the preparation (this
    run's included); summary.md then gives the onset of each. animation: None, or a
    function (rf, d, path) that writes animation.gif from the open run and its cyclic table
    (`gemlab.animation.write_animation`, which `gemlab report` passes unless
    --no-animation), made with the rest of the report.

    The report is made in a hidden folder beside `out_dir` and moved into it once whole:
    a report that fails half way leaves nothing behind."""
    import os
    import shutil
    import tempfile
    out = Path(out_dir)
    if not out.parent.exists():
        raise InputError(f"{out}: folder {out.parent} does not exist")
    stage = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-"))
    try:
        numbers = _cyclic_report(run_path, stage, seeds, animation)
        out.mkdir(parents=True, exist_ok=True)
        for f in sorted(stage.iterdir()):
            os.replace(f, out / f.name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return numbers


def _energy_figure(plt, d, sigma0, out: Path) -> None:
    """Fig. 9: the cumulative dissipation by three estimates beside the external work."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.plot(d["k"], np.cumsum(d["dD_balance"]) / sigma0, label="dissipation: work - stored energy")
    ax.plot(d["k"], np.cumsum(d["dD"]) / sigma0, label="dissipation: Eq. 25 (sum of Eq. 24)")
    ax.plot(d["k"], np.cumsum(d["dD_iter"]) / sigma0, ":", label="dissipation: slip per iteration")
    wt = d["dW"] + d["dW_body"] + (d["dW_water"] if "dW_water" in d else 0.0)
    ax.plot(d["k"], np.cumsum(wt) / sigma0, "k-", label="total external work (walls, weight, water)")
    ax.set_xlabel("loading step")
    ax.set_ylabel("energy per unit area / sigma_0 [-]")
    ax.set_title("Evolution of dissipation and work (Fig. 9)")
    ax.legend(fontsize=7)
    _save(plt, fig, out / "fig9_energy.png")


def _dissipation(plt, rf, d, ev, idx_all, out: Path):
    """Table 2 and Fig. 10; returns (Table 2, the power-law fits of Fig. 10)."""
    t2 = table2(rf, d)
    t2.to_csv(out / "table2.csv", index=False)
    (out / "table2.md").write_text(_markdown(t2))
    sel = list(t2["step"].head(6))
    for k in (2, ev["large_strain"]):
        if k and k not in sel and k <= len(d):
            sel.append(k)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    fits = {}
    for k in sel:
        P = shares(rf.step(int(idx_all[k - 1]))["contacts"]["dd"])
        if P.size == 0:
            continue
        ax.loglog(P, np.arange(1, P.size + 1), ".-", ms=3, lw=0.7, label=f"step {k}")
        fits[k] = powerlaw_fit(P)
    ax.set_xlabel("P: share of the step's dissipation at one contact [%]")
    ax.set_ylabel("N(P): contacts whose share exceeds P [-]")
    ax.set_title("Distribution of step dissipation (Fig. 10), positive Eq. 24 shares")
    ax.legend(fontsize=7)
    _save(plt, fig, out / "fig10_dissipation_distribution.png")
    return t2, fits


def _cyclic_report(run_path, out: Path, seeds, animation=None) -> dict:
    with open_run(run_path) as rf:
        if rf.n_steps < 3:
            raise InputError(f"{run_path}: {rf.n_steps} complete steps; a report needs a cyclic stage")
        d = cyclic_table(rf)
        sigma0 = d.attrs["sigma0"]
        ev = events(d)
        plt = _plt()
        d.to_csv(out / "steps.csv", index=False)
        # Fig. 6 and 7
        fig, ax = plt.subplots(figsize=(6, 4.5))
        ax.plot(d["p"], d["q"], "-o", ms=2, lw=0.8)
        _numbered(ax, d["p"], d["q"], d["k"])
        shear, shear_name, strain_name = d.attrs["labels"]
        ax.set_xlabel("effective mean stress p' = (s1' + s2')/2 [dyn/cm]")
        ax.set_ylabel(f"shear stress {shear_name} [dyn/cm]")
        ax.set_title("Effective stress path (Fig. 6); numbers: loading steps")
        ax.set_xlim(left=0)
        _save(plt, fig, out / "fig6_stress_path.png")
        fig, ax = plt.subplots(figsize=(6, 4.5))
        ax.plot(100 * d["gamma_c"], d["q"], "-o", ms=2, lw=0.8)
        _numbered(ax, 100 * d["gamma_c"], d["q"], d["k"])
        ax.set_xlabel(f"shear strain {strain_name} from the start of cycling [%]")
        ax.set_ylabel(f"shear stress {shear} [dyn/cm]")
        ax.set_title("Stress-strain relationship (Fig. 7); numbers: loading steps")
        _save(plt, fig, out / "fig7_stress_strain.png")
        # NOTE: a run whose scene left the energy out ([output] energy = false) has no
        # Fig. 9, Table 2 or Fig. 10; its summary says so
        energy = "dD" in d.columns
        if energy:
            _energy_figure(plt, d, sigma0, out)
        # u / sigma0, coordination, fabric
        fig, axs = plt.subplots(3, 1, figsize=(6, 7), sharex=True)
        axs[0].plot(d["k"], d["ru"])
        axs[0].axhline(0.9, color="0.6", ls="--", lw=0.8)
        axs[0].set_ylabel("u / sigma_0 [-]")
        axs[0].set_title("Pore pressure, coordination and fabric against loading step")
        axs[1].plot(d["k"], d["coordination"], label="all grains")
        axs[1].plot(d["k"], d["coordination_nr"], label="without rattlers")
        axs[1].set_ylabel("coordination number [-]")
        ax2 = axs[1].twinx()
        ax2.plot(d["k"], d["rattlers"], "C2:", label="rattlers")
        ax2.set_ylabel("rattlers [-]")
        axs[1].legend(fontsize=7, loc="lower left")
        axs[2].plot(d["k"], d["fabric_anisotropy"])
        axs[2].set_ylabel("fabric anisotropy [-]")
        axs[2].set_xlabel("loading step")
        _save(plt, fig, out / "pore_pressure_fabric.png")
        # force networks
        idx_all = d.index.to_list()
        first_idx = int(d.index[0]) - 1 if d.index[0] > 0 else int(d.index[0])
        pre = ev["large_strain"] - 1 if ev["large_strain"] and ev["large_strain"] > 1 else None
        nets = [(first_idx, "Initial state (Fig. 5)")]
        if pre:
            nets.append((idx_all[pre - 1], f"End of step {pre}, before the first large shear strain (Fig. 8a)"))
        nets.append((idx_all[-1], f"Final state, step {int(d['k'].iloc[-1])} (Fig. 8b)"))
        fig, axs = plt.subplots(1, len(nets), figsize=(5 * len(nets), 5.2))
        for ax, (i, t) in zip(np.atleast_1d(axs), nets):
            _force_network(ax, rf, i, t)
        _save(plt, fig, out / "fig5_fig8_force_networks.png")
        # Table 2 and Fig. 10
        t2, fits = _dissipation(plt, rf, d, ev, idx_all, out) if energy else (None, {})
        if energy:
            _per_step_figure(plt, rf, d, out)
        if animation is not None:
            animation(rf, d, out / "animation.gif")
        # global friction angle in cyclic mobility
        phi = None
        if ev["ru_0.9"]:
            after = d[(d["k"] >= ev["ru_0.9"]) & (d["p"] > 0.02 * sigma0)]
            if len(after):
                phi = math.degrees(math.asin(min(1.0, float((after["q"].abs() / after["p"]).max()))))
        numbers = {"sigma0": sigma0, "steps": int(len(d)), **ev, "phi_global_deg": phi,
                   "final_ru": float(d["ru"].iloc[-1]), "fits": fits,
                   "table2_top3": (t2.head(3)[["step", "cycle", "dD/sigma0", "P_max %"]]
                                   .to_dict("records") if energy else None),
                   "iterations": int(d["iterations"].sum()), "seconds": float(d["seconds"].sum()),
                   "max_iterations": int(d["iterations"].max()),
                   "pmax_over_50": int((t2["P_max %"] > 50).sum()) if energy else None}
        text = _summary(rf, d, numbers)
        if seeds:
            text += "\n" + seed_section(seeds)
        (out / "summary.md").write_text(text, encoding="utf-8", errors="backslashreplace")
    return numbers


def _markdown(df) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            cells.append(f"{v:.4g}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _summary(rf, d, n) -> str:
    def step(k):
        return f"step {k} (cycle {int(d['cycle'].iloc[k - 1])})" if k else "not reached"
    top = n["table2_top3"]
    fits = "; ".join(f"step {k}: slope {s:.2f}, R^2 {r2:.3f}" for k, (s, r2) in n["fits"].items()
                     if s is not None)
    energy = "dD" in d.columns
    if energy:
        wt = d["dW"] + d["dW_body"] + (d["dW_water"] if "dW_water" in d else 0.0)
        dis = float(np.sum(d["dD_balance"]))
        work = float(np.sum(wt))
    phi = f"{n['phi_global_deg']:.1f} deg" if n["phi_global_deg"] is not None else "not reached"
    stopped = "" if rf.status == "complete" else (
        f"\n**This run stopped in cyclic step {n['steps'] + 1}** ({rf.status}: {rf.reason}); "
        "everything below is from its completed steps.\n")
    if energy:
        energy_rows = f"""| dissipation grows monotonically and exceeds the external work | total dissipation (work - stored energy) {dis / n['sigma0']:.4g} sigma_0, total work {work / n['sigma0']:.4g} sigma_0 | {"yes" if dis > work else "no"} |
| largest step dissipation at the onset step (110, cycle 3) | top three steps: {", ".join(f"{r['step']} (cycle {r['cycle']}, dD/sigma_0 {r['dD/sigma0']:.3g}, P_max {r['P_max %']:.1f}%)" for r in top)} | {"yes" if n['large_strain'] and top and abs(top[0]['step'] - n['large_strain']) <= 1 else "no"} |
| in several steps one contact takes over 50% of the step's dissipation | {n['pmax_over_50']} of the 20 steps of Table 2 have P_max > 50% | {"yes" if n['pmax_over_50'] >= 2 else "no"} |
| early steps: N(P) log-log linear (power law) | {fits or "no fit"} | see fig10 |"""
    else:
        energy_rows = ("| dissipation, Table 2, Fig. 10 | not recorded: the scene leaves the "
                       "energy out ([output] energy = false) | - |")
    return f"""# Undrained cyclic test: our run beside the paper

Run file: `{rf.path}` ({rf.attrs.get('solver', '?')}, scene "{rf.attrs.get('scene_name', '?')}",
{rf.n_grains} discs), {n['steps']} cyclic steps, sigma_0 = {n['sigma0']:.4g} dyn/cm;
{n['iterations']:,} iterations in {n['seconds']:.0f} s (largest step: {n['max_iterations']:,}).
{stopped}
| the paper says | our run | agree? |
|---|---|---|
| onset of liquefaction (first large changes of p' and gamma) in the third cycle | u/sigma_0 >= 0.9 first at {step(n['ru_0.9'])}; >= 0.95 at {step(n['ru_0.95'])}; double-amplitude gamma >= 5% at {step(n['da_5pct'])}; first large shear strain at {step(n['large_strain'])} | {"yes" if n['ru_0.9_cycle'] == 3 else ("no: onset in cycle " + str(n['ru_0.9_cycle']) if n['ru_0.9_cycle'] else "no: no onset")} |
| cyclic mobility at the end, global friction angle below the grains' 25 deg | u/sigma_0 at the end {n['final_ru']:.3f}; largest q/p' after the onset gives {phi} | {"yes" if n['phi_global_deg'] is not None and n['phi_global_deg'] < 25 else "see the numbers"} |
{energy_rows}

Definitions: {__doc__.split('Definitions used (also printed in summary.md):')[1].strip()}

## Where we differ from the paper, and why
- **Onset cycle.** The paper reports one specimen. The onset cycle of ours depends on the
  specimen's preparation (the friction during consolidation, hence its coordination
  number) and, for one preparation, on the seed of the artificial packing: the seed table
  below gives every seed. A single run agreeing or not with "the third cycle" says little.
- **Largest step dissipation at the onset step.** Our largest step dissipations come in
  the steps of large strain after the onset of cyclic mobility, not in the first
  large-strain step: after the first collapse the sequence of steps depends on GEM's
  iteration path, so which step ranks first is not a stable quantity (NOTES.md).
- **P_max over 50%.** In our runs the dissipation of a large step is spread over many
  sliding contacts (P_max of a few percent in the steps of Table 2). Shares computed from
  Eq. 24 with its negative values kept can exceed 100% in small steps; we count positive
  shares only (stated above), which may explain part of the difference; we have not found
  a definition under which our top steps concentrate half their dissipation in one contact.

In collapse steps GEM's end state depends on its iteration path (alpha, wall relaxation):
GEM's iterations are not dynamics (NOTES.md).
"""


def seed_section(rows: list[dict], paper_cycle: int = 3) -> str:
    """The seed tables of summary.md, one per preparation friction, what each says about
    the onset cycle, and which preparations reproduce the paper's."""
    groups: dict = {}
    for r in rows:
        groups.setdefault(r.get("preparation_friction_deg"), []).append(r)
    parts, verdicts = [], []
    for f, rs in groups.items():
        text, n3, n = _one_preparation(f, rs, paper_cycle)
        parts.append(text)
        spread = spread_section(rs, paper_cycle)
        if spread:
            parts.append(spread)
        verdicts.append(f"{f:g} deg: {n3} of {n} seeds" if f is not None else
                        f"the scene's: {n3} of {n} seeds")
    tail = [f"Onset in cycle {paper_cycle}, as in the paper, by preparation: "
            + "; ".join(verdicts) + "."]
    if len(groups) == 1:
        tail.append("Other preparations: `gemlab paper --preparation-friction 17.5,15` runs "
                    "several side by side (docs/preparation.md has the study).")
    return "\n".join(parts) + "\n" + " ".join(tail) + "\n"


#: the paper's figures that a seed table is read against (Table 2 and the onset): quantity,
#: the paper's value, the seed rows' key (gemlab.paper.seed_outcome), how to show it
PAPER_FIGURES = (
    ("onset cycle (u/sigma_0 >= 0.9)", 3, "ru_0.9_cycle", "d"),
    ("largest step dissipation dD/sigma_0", 2.739e-3, "top_dD", ".3e"),
    ("20th largest dD/sigma_0", 0.113e-3, "dD_20th", ".3e"),
    ("smallest P_max of the top 20 [%]", 10.2, "pmax_low", ".1f"),
    ("largest P_max of the top 20 [%]", 62.2, "pmax_high", ".1f"),
    ("top-20 steps with P_max > 50%", 2, "pmax_over_50", "d"),
    ("top-20 steps in cycle 1", 7, "top20_cycle1", "d"),
)


def spread_section(rows: list[dict], paper_cycle: int = 3, cycles: int | None = None) -> str:
    """Our spread over the seeds against the paper's figures: per quantity the median, the
    range and whether the paper's value lies within it. A seed that ran its programme
    without an onset counts as later than its last cycle (median "> cycles" when that is
    where it falls); a failed seed counts only with what it reached, and a row without the
    quantity (no cyclic stage, no energy) not at all."""
    if len(rows) < 2:
        return ""
    if cycles is None:  # the programme's, as the seeds' scenes give it (the paper's 4)
        cycles = max([int(r["programme_cycles"]) for r in rows
                      if r.get("programme_cycles") is not None] or [4])
    lines = ["## The paper's figures within our spread over seeds", "",
             f"Over {len(rows)} seeds; a seed without an onset in the programme counts as "
             f"later than cycle {cycles}.", "",
             "| quantity | the paper | median over seeds | our range | the paper within it |",
             "|---|---|---|---|---|"]
    for name, paper, key, fmt in PAPER_FIGURES:
        vals = [r.get(key) for r in rows]
        if key == "ru_0.9_cycle":  # a seed that ran its programme without an onset
            vals = [cycles + 1 if (v is None or (isinstance(v, float) and np.isnan(v))) and
                    r.get("status") != "failed" else v for r, v in zip(rows, vals)
                    if key in r]
        vals = [float(v) for v in vals if v is not None and not
                (isinstance(v, float) and np.isnan(v))]
        if not vals:
            continue
        med, lo, hi = float(np.median(vals)), min(vals), max(vals)

        def show(v):
            if key == "ru_0.9_cycle" and v > cycles:
                return f"> {cycles}"
            return format(int(round(v)) if fmt == "d" else v, fmt)
        within = "yes" if lo <= paper <= hi else ("below ours" if paper < lo else "above ours")
        lines.append(f"| {name} | {format(paper, fmt)} | {show(med)} | {show(lo)} to "
                     f"{show(hi)} | {within} |")
    big = [r.get("top_dD_at_large_strain") for r in rows
           if r.get("top_dD_at_large_strain") is not None]
    if big:
        lines += ["", f"The largest step dissipation falls on (or next to) the first "
                      f"large-strain step in {sum(big)} of {len(big)} seeds (the paper: step "
                      f"110, its first large-strain step)."]
    return "\n".join(lines) + "\n"


def _one_preparation(friction, rows, paper_cycle):
    def at(r, key):
        k = r.get(key)
        if k is None or (isinstance(k, float) and np.isnan(k)):
            return "-"
        return f"{int(k)} (c{int(r[key + '_cycle'])})"

    def num(r, key, fmt):
        v = r.get(key)
        return "-" if v is None or (isinstance(v, float) and np.isnan(v)) else format(v, fmt)
    name = f"{friction:g} deg" if friction is not None else "the scene's"
    lines = [f"## Every seed of this preparation (preparation friction {name})", "",
             "Steps are cyclic steps (cycle in brackets). e, Z: at sigma_0 after consolidation; "
             "Z_nr: without rattlers.", "",
             "| seed | release | e | Z | Z_nr | rattlers | u/s0 >= 0.9 | u/s0 >= 0.95 | "
             "DA >= 5% | first large strain | max u/s0 | run |", "|" + "---|" * 12]
    for r in rows:
        if r.get("status") == "complete":
            how = f"complete, {r.get('iterations', 0):,} it, {r.get('solver_seconds', 0):.0f} s"
        elif r.get("stopped_at"):
            how = f"stopped in cyclic step {r['stopped_at']} (not converged)"
        else:
            how = f"{r.get('status')} after {r.get('steps', 0)} steps {r.get('reason', '')[:80]}"
        lines.append(f"| {r['seed']} | {r.get('release', '-')} | {num(r, 'void_ratio', '.3f')} | "
                     f"{num(r, 'coordination', '.2f')} | {num(r, 'coordination_nr', '.2f')} | "
                     f"{r.get('rattlers', '-')} | {at(r, 'ru_0.9')} | {at(r, 'ru_0.95')} | "
                     f"{at(r, 'da_5pct')} | {at(r, 'large_strain')} | "
                     f"{num(r, 'max_ru', '.2f')} | {how} |")
    cyc = [r.get("ru_0.9_cycle") for r in rows]
    reached = [int(c) for c in cyc if c is not None and not (isinstance(c, float) and np.isnan(c))]
    n3 = sum(c == paper_cycle for c in reached)
    counts = ", ".join(f"cycle {c}: {reached.count(c)}" for c in sorted(set(reached)))
    lines += ["", f"Onset (u/sigma_0 >= 0.9) in cycle {paper_cycle}, as in the paper: {n3} of "
              f"{len(rows)} seeds; onset cycles {counts or 'none'}; no onset in four cycles: "
              f"{len(rows) - len(reached)}. "
              + ("The onset cycle of this preparation is not a property of the preparation "
                 "alone: it moves with the seed." if len(set(reached)) > 1 or
                 (reached and len(reached) < len(rows)) else ""), ""]
    return "\n".join(lines), n3, len(rows)
