"""The comparison report of `gemlab compare`: report.md and a self-contained report.html
(figures embedded as PNG data) from the results of `gemlab.compare.run_compare`.

Both are rendered from one list of blocks (heading, paragraph, table, figure), so that they
say the same thing. The HTML page checks on load that every figure decoded and writes the
count into the element `#figure-check` (the test reads it from headless Chromium).
"""
from __future__ import annotations

import base64
import html
import math
from pathlib import Path

import numpy as np
import pandas as pd

from gemlab.report import _plt, _save

# the tight GEM reference of the error-against-time section (item 3): gemlab.compare runs
# it with these settings and this report names them (kept here so that the report imports
# nothing of the run that made its results)
REFERENCE_A = 1.0        # [dyn] GEM's accuracy a
REFERENCE_STRESS_TOL = 1.0  # [dyn/cm]

RIGID = "pymunk (rigid-contact reference, no pass/fail)"


def _fmt(v, digits=3):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if v == 0:
            return "0"
        if abs(v) >= 1e4 or abs(v) < 1e-3:
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits}g}"
    return str(v)


# --------------------------------------------------------------------------- figures

DPI = 110  # lighter than the paper's figures: the HTML page embeds them


def fig_cyclic(out: Path, steps: pd.DataFrame, mode: str, sigma0: float):
    plt = _plt()
    d = steps[steps["mode"] == mode]
    if d.empty:
        return None
    fig, ax = plt.subplots(1, 3, figsize=(14, 4.2))
    style = {"gem": ("C0", "-", "GEM"), "dem": ("C3", "--", "explicit DEM"),
             "pymunk": ("C2", ":", "pymunk (rigid reference)")}
    for name, g in d.groupby("solver"):
        c, ls, lab = style[name]
        ax[0].plot(g["p_eff"] / 1e3, g["q"] / 1e3, color=c, ls=ls, marker=".", label=lab)
        ax[1].plot(100 * g["gamma"], g["q"] / 1e3, color=c, ls=ls, marker=".", label=lab)
        ax[2].plot(g["step"], g["ru"], color=c, ls=ls, marker=".", label=lab)
    ax[0].set(xlabel="effective mean stress p' [10^3 dyn/cm]",
              ylabel="shear stress q [10^3 dyn/cm]", title="stress path")
    ax[1].set(xlabel="shear strain gamma [%]", ylabel="shear stress q [10^3 dyn/cm]",
              title="stress-strain")
    what = "1 - p' / sigma_0 (equivalent u / sigma_0)" if mode == "constant_volume" \
        else "u / sigma_0"
    ax[2].axhline(0.9, color="grey", lw=0.8, ls="--")
    ax[2].set(xlabel="cyclic loading step", ylabel=what, title="pore pressure ratio")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    if mode == "simple_shear":  # the cell's shear: tau = -sigma_xy against gamma_xy
        ax[0].set(ylabel="shear stress tau = -sigma_xy [10^3 dyn/cm]")
        ax[1].set(xlabel="shear strain gamma_xy [%]",
                  ylabel="shear stress tau = -sigma_xy [10^3 dyn/cm]")
    title = {"undrained": "undrained cyclic shear (walls)",
             "constant_volume": "constant-volume cyclic shear (walls)",
             "simple_shear": "undrained cyclic simple shear (periodic cell)"}[mode]
    fig.suptitle(f"{title}, sigma_0 = {sigma0:.3g} dyn/cm")
    return _save(plt, fig, out / f"fig_cyclic_{mode}.png", dpi=DPI)


def fig_direction_hist(out: Path, grains: pd.DataFrame):
    plt = _plt()
    states = list(dict.fromkeys(grains["state"]))
    fig, ax = plt.subplots(1, len(states), figsize=(5 * len(states), 4), squeeze=False)
    cols = [("trial_angle", "trial: GEM vs DEM", "C1"), ("gem_vs_dem_angle",
            "converged: GEM vs DEM", "C0"), ("gem_vs_linear_angle", "converged GEM vs linear",
            "C4"), ("dem_vs_linear_angle", "converged DEM vs linear", "C3")]
    bins = np.linspace(0, 180, 37)
    for k, s in enumerate(states):
        g = grains[grains["state"] == s]
        a = ax[0, k]
        for col, lab, c in cols:
            if col in g:
                v = g[col].dropna()
                if len(v):
                    a.hist(v, bins=bins, histtype="step", color=c, lw=1.5,
                           label=f"{lab} (median {np.median(v):.1f} deg)")
        a.set(xlabel="angle between the two directions [deg]", ylabel="grains", title=s)
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    return _save(plt, fig, out / "fig_directions_hist.png", dpi=DPI)


def fig_direction_network(out: Path, networks: list):
    plt = _plt()
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.patches import Circle
    n = len(networks)
    fig, ax = plt.subplots(2, n, figsize=(4.6 * n, 9), squeeze=False)
    for k, net in enumerate(networks):
        x, r = net["x"], net["r"]
        N = len(r)
        disc = net["j"] < N
        seg = np.stack([x[net["i"][disc]], x[net["j"][disc]]], axis=1)
        fmax = max(float(net["fn"][disc].max()) if disc.any() else 1.0, 1e-300)
        for row, (key, what) in enumerate((("trial", "trial direction"),
                                           ("angle", "converged increment"))):
            a = ax[row, k]
            cmap = plt.get_cmap("viridis").with_extremes(bad="lightgrey")
            col = PatchCollection([Circle(tuple(c), rr) for c, rr in zip(x, r)],
                                  cmap=cmap, edgecolor="none", alpha=0.85)
            v = np.asarray(net[key], float)
            col.set_array(np.where(np.isfinite(v), v, np.nan))
            col.set_clim(0, 90)
            a.add_collection(col)
            a.add_collection(LineCollection(seg, colors="k",
                                            linewidths=0.3 + 2.5 * net["fn"][disc] / fmax))
            w = net["wall_pos"]
            a.set_xlim(w[0] - 0.5, w[1] + 0.5)
            a.set_ylim(w[2] - 0.5, w[3] + 0.5)
            a.set_aspect("equal")
            a.set(xlabel="x [cm]", ylabel="y [cm]",
                  title=f"{net['state']}\n{what}: GEM vs DEM angle")
            fig.colorbar(col, ax=a, shrink=0.7, label="angle [deg] (grey: not measured)")
    return _save(plt, fig, out / "fig_directions_network.png", dpi=DPI)


def fig_error_vs_time(out: Path, sw: pd.DataFrame):
    plt = _plt()
    probs = list(dict.fromkeys(sw["problem"]))
    fig, ax = plt.subplots(1, len(probs), figsize=(6.5 * len(probs), 4.6), squeeze=False)
    style = {"gem": ("C0", "o", "GEM (a, alpha)"), "dem": ("C3", "s",
                                                           "DEM (dt factor, damping, tol)")}
    for k, prob in enumerate(probs):
        a = ax[0, k]
        g = sw[(sw["problem"] == prob) & (~sw["reference"]) & (sw["status"] == "converged")]
        floor = 1e-7
        for name, h in g.groupby("solver"):
            c, m, lab = style[name]
            e = np.maximum(h["stress_error"], floor)
            a.scatter(h["seconds"], e, color=c, marker=m, alpha=0.6, label=lab)
            f = h[h["pareto"]].sort_values("seconds")
            a.step(f["seconds"], np.maximum(f["stress_error"], floor), where="post", color=c,
                   lw=1.5, label=f"{name.upper()} Pareto front")
        a.set(xscale="log", yscale="log", xlabel="wall time in the solver [s]",
              ylabel="stress error |sigma - sigma_ref| / sigma_ref,mean [-]",
              title=f"{prob}\n(reference: GEM, a = {REFERENCE_A:g} dyn)")
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7)
    return _save(plt, fig, out / "fig_error_vs_time.png", dpi=DPI)


# ---------------------------------------------------------------------------- blocks

def _table(df: pd.DataFrame, cols=None, names=None) -> tuple:
    if df is None or df.empty:
        return ("p", "(no rows: nothing of this was measured)")
    if cols is not None:
        df = df[[c for c in cols if c in df]]
    head = [names.get(c, c) if names else c for c in df.columns]
    rows = [[_fmt(v) for v in r] for r in df.itertuples(index=False)]
    return ("table", head, rows)


def _headline(res) -> tuple[list, dict]:
    """(rows of the headline table, the same as a dict for headline.json)."""
    h = {}
    dsum = res["directions"]
    t = dsum[dsum["comparison"] == "trial: GEM vs DEM"]
    c = dsum[dsum["comparison"] == "GEM vs DEM"]
    for _, r in t.iterrows():
        h[f"trial angle GEM-DEM, median [deg], {r['state']}"] = r["median_deg"]
    for _, r in c.iterrows():
        h[f"converged-increment angle GEM-DEM, median [deg], {r['state']}"] = r["median_deg"]
    for _, r in res["cyclic"].iterrows():
        h[f"onset cycle (u/s0 >= 0.9), {r['mode']}, {r['solver']}"] = r.get("onset_cycle")
        h[f"solver seconds, {r['mode']}, {r['solver']}"] = r.get("solver_seconds")
    for _, r in res["cyclic_differences"].iterrows():
        h[f"max |dp'|/s0 before onset, {r['mode']}, {r['pair']}"] = r["max_dp_over_s0"]
    for _, r in res["time_to_accuracy"].iterrows():
        h[f"DEM / GEM time to stress error {r['error_level']:g}, {r['problem']}"] = \
            r["dem_over_gem"]
    s = res["suite"]
    j = s[s["solver"] != "pymunk"]
    h["suite: GEM and DEM runs"] = int(len(j))
    h["suite: converged"] = int((j["verdict"] == "pass").sum())
    h["suite: expected stops"] = int((j["verdict"] == "expected stop").sum())
    h["suite: failures"] = int(j["verdict"].str.startswith("FAIL").sum())
    h["suite: pymunk (reference) converged"] = int((s["verdict"] == "reference: converged")
                                                   .sum())
    rows = [[k, _fmt(v)] for k, v in h.items()]
    return rows, h


def _verdict(res) -> str:
    """The opening paragraph: each sentence follows from the numbers of the run."""
    dsum = res["directions"]
    t = dsum[dsum["comparison"] == "trial: GEM vs DEM"]
    c = dsum[dsum["comparison"] == "GEM vs DEM"]
    parts = []
    if len(t):
        lo, hi = t["median_deg"].min(), t["median_deg"].max()
        within = 100 * t["share_under_10"].mean()
        differ = lo > 5.0 and within < 90.0
        parts.append(
            f"From the same unbalanced state, GEM's trial moves (-alpha S^-1 F) and the DEM's "
            f"accelerations (F / m) differ in direction by a median {_fmt(lo)} to {_fmt(hi)} "
            f"deg over the {len(t)} states; {_fmt(within, 2)}% of the grains are within "
            f"10 deg. " + ("The paper's statement that they do not generally coincide holds."
                           if differ else "Here they mostly coincide, against the paper's "
                           "statement."))
    if len(c) and len(t):
        lo, hi = c["median_deg"].min(), c["median_deg"].max()
        closer = hi < t["median_deg"].min()
        parts.append(
            f"After the same frictional strain increment the converged increments of GEM and "
            f"the DEM differ by a median {_fmt(lo)} to {_fmt(hi)} deg: "
            + ("closer than the trial directions; the end state depends less on the method "
               "than the first move." if closer else "no closer than the trial directions: "
               "where contacts slide, each method's path leads to its own end state."))
    cs = res["cyclic"]
    u = cs[cs["mode"] == "undrained"].set_index("solver")

    def onset(name):
        v = u.loc[name, "onset_cycle"]
        return (f"in cycle {_fmt(v)}" if pd.notna(v) else
                f"not at all in {res['plan']['cycles']} cycles (u/sigma_0 at most "
                f"{_fmt(u.loc[name, 'final_ru'])} at the end)")
    if {"gem", "dem"} <= set(u.index) and "onset_cycle" in u:
        parts.append(
            f"Under the paper's undrained programme GEM liquefies (u/sigma_0 >= 0.9) "
            f"{onset('gem')}, the DEM {onset('dem')}; GEM took "
            f"{_fmt(u.loc['gem', 'solver_seconds'])} s in the solver, the DEM "
            f"{_fmt(u.loc['dem', 'solver_seconds'])} s.")
    tta = res["time_to_accuracy"]
    lines = []
    for prob, g in tta.groupby("problem", sort=False):
        for _, r in g.iterrows():
            if np.isfinite(r["dem_over_gem"]):
                who = "GEM" if r["dem_over_gem"] > 1 else "the DEM"
                f = r["dem_over_gem"] if r["dem_over_gem"] > 1 else 1 / r["dem_over_gem"]
                lines.append(f"{who} by {_fmt(f, 2)}x to {r['error_level']:g}")
        if lines:
            parts.append(f"First to a given stress error on {prob}: " + ", ".join(lines) + ".")
            lines = []
    s = res["suite"]
    judged = s[s["solver"] != "pymunk"]
    fails = judged[judged["verdict"].str.startswith("FAIL")]
    exp = judged[judged["verdict"] == "expected stop"]
    parts.append(
        f"Stiff and extreme cases (GEM and the DEM): {int((judged['verdict'] == 'pass').sum())}"
        f" of {len(judged)} runs converged, "
        f"{len(exp)} stopped as listed beforehand"
        + (" (" + ", ".join(f"{r['solver']} on {r['case']}" for _, r in exp.iterrows())
           + ": a method's known limit, with its reason in the suite's table)" if len(exp)
           else "")
        + f", {len(fails)} failed"
        + (": " + ", ".join(f"{r['solver']} on {r['case']}" for _, r in fails.iterrows())
           if len(fails) else "") + ".")
    return " ".join(parts)


def blocks(out: Path, res) -> list:
    plan = res["plan"]
    b = [("h1", "GEM against the damped explicit DEM (and pymunk)"),
         ("p", f"{res['base']['n']} discs of the paper's material, consolidated by GEM to "
               f"sigma_0 = {res['sigma0']:.4g} dyn/cm (e = {res['base']['void_ratio']:.3f}, "
               f"Z = {res['base']['coordination']:.2f}); every solver starts from that "
               f"recorded state. {plan['cycles']} cycle{'s' if plan['cycles'] != 1 else ''}"
               f" of the paper's programme. GEM's release: "
               + res.get("release", plan.get("method", "jacobi"))
               + ("; the suite's cases by it throughout, preparation included"
                  if plan.get("method", "jacobi") != "jacobi" else "")
               + f". Made by `gemlab compare` in "
               f"{res['total_seconds'] / 60:.1f} min"
               + (" (--quick: a small instance, not for conclusions)" if plan["quick"] else "")
               + ". pymunk is a rigid-contact reference: shown beside the others, it enters "
                 "no verdict."),
         ("h2", "Verdict"), ("p", _verdict(res))]
    rows, res["headline"] = _headline(res)
    b += [("h2", "Headline numbers"), ("table", ["quantity", "value"], rows)]

    b += [("h2", "1. Incremental movement directions"),
          ("p", "(a) Trial direction from one unbalanced state (the walls moved by a shear "
                "strain of 1e-5, no release yet): GEM's -alpha S^-1 F against the DEM's "
                "acceleration F / m, in GEM's DOFs (dx, dy, r dw), for the grains whose S is "
                "regular. (b) Converged increment after a shear strain increment of 1e-4 with "
                "the test friction, each against the linear solve of the global stiffness "
                "(no sliding). Angle per grain; ratio = length of the first over the second."),
          _table(res["directions"], ["state", "comparison", "grains", "median_deg",
                                     "share_under_10", "share_under_45", "median_ratio",
                                     "sliding_share_gem"],
                 {"median_deg": "median angle [deg]", "share_under_10": "share < 10 deg",
                  "share_under_45": "share < 45 deg", "median_ratio": "median length ratio",
                  "sliding_share_gem": "sliding contacts after (b), GEM"}),
          ("fig", fig_direction_hist(out, res["directions_grains"]),
           "Angles between the directions, per state."),
          ("fig", fig_direction_network(out, res["direction_networks"]),
           "Where the directions differ: grains coloured by the GEM-DEM angle (top: trial, "
           "bottom: converged), contact network with line width by normal force.")]

    sw = res["sweeps"]
    collapse = _fmt(res["sweep_meta"]["collapse_step"])
    b += [("h2", "2-3. Equilibrium accuracy and error against run time"),
          ("p", "Every result is measured by one evaluator (comparisons.evaluate), which "
                "recomputes the forces from positions and contact history. Stress error: "
                "largest component of the contact-stress difference from a tightly converged "
                f"GEM reference (a = {REFERENCE_A:g} dyn), over its mean stress. Short "
                f"cyclic run: {res['sweep_meta']['short_run_steps']} undrained cyclic steps "
                f"(GEM's first collapse step in the cyclic run: {collapse})."),
          ("p", "Every recorded step of the cyclic runs (section 4), measured alike: the "
                "largest over the steps of the mean and the largest grain's unbalanced force "
                "over the mean contact force, of the residual |F| and of |M / r|, and the "
                "walls' imbalance over the mean wall force."),
          _table(res.get("accuracy", pd.DataFrame()),
                 names={"mean_unbalanced_ratio": "mean unbalanced ratio",
                        "max_unbalanced_ratio": "largest unbalanced ratio",
                        "max_grain_unbalanced_ratio": "largest grain's ratio",
                        "max_residual": "largest |F| [dyn]",
                        "max_moment_residual": "largest |M / r| [dyn]",
                        "max_wall_imbalance": "largest wall imbalance"}),
          ("fig", fig_error_vs_time(out, sw), "Stress error against wall time, with each "
                                               "solver's Pareto front."),
          _table(res["time_to_accuracy"], names={"dem_over_gem": "DEM / GEM time"}),
          _table(sw, ["problem", "solver", "reference", "accuracy", "alpha", "safety",
                      "damping", "unbalanced_tol", "status", "seconds", "iterations",
                      "unbalanced_ratio", "max_unbalanced_ratio", "residual",
                      "moment_residual", "wall_balance_x", "wall_balance_y", "stress_error",
                      "pareto"],
                 {"accuracy": "a [dyn]", "safety": "dt / dt_crit",
                  "max_unbalanced_ratio": "max unbalanced ratio",
                  "residual": "max |F| [dyn]", "moment_residual": "max |M / r| [dyn]",
                  "wall_balance_x": "wall balance x", "wall_balance_y": "wall balance y"})]

    b += [("h2", "4. Cyclic undrained and constant-volume response"),
          ("p", "The paper's programme from the same consolidated state. Under constant "
                "volume the pore pressure ratio is the equivalent 1 - p'/sigma_0. pymunk "
                "cannot run undrained (rigid contacts); it joins at constant volume as the "
                + RIGID + ". The third case is undrained cyclic simple shear in a periodic "
                "cell, without the walls' boundary layer: the same packing consolidated in "
                "the cell by GEM, then tau = -sigma_xy through the same targets as q with the "
                "total sigma_yy held at sigma_0 (the DEM starts from GEM's consolidated "
                "cell; pymunk has no periodic cell)."),
          _table(res["cyclic"], ["mode", "solver", "status", "steps", "onset_step",
                                 "onset_cycle", "da5_step", "collapse_step", "final_ru",
                                 "solver_seconds", "iterations"],
                 {"onset_step": "u/s0 >= 0.9 step", "onset_cycle": "cycle",
                  "da5_step": "DA >= 5% step", "collapse_step": "first collapse step",
                  "iterations": "iterations / time steps"}),
          _table(res["cyclic_differences"], names={"max_dp_over_s0": "max |dp'|/s0",
                                                   "mean_dp_over_s0": "mean |dp'|/s0"}),
          ("fig", fig_cyclic(out, res["cyclic_steps"], "undrained", res["sigma0"]),
           "Undrained: GEM and the explicit DEM."),
          ("fig", fig_cyclic(out, res["cyclic_steps"], "constant_volume", res["sigma0"]),
           "Constant volume: GEM, the explicit DEM and pymunk."),
          ("fig", fig_cyclic(out, res["cyclic_steps"], "simple_shear", res["sigma0"]),
           "Undrained cyclic simple shear in a periodic cell (the same packing consolidated "
           "in the cell; tau = -sigma_xy through the same targets as q, at sigma_n = "
           "sigma_0): GEM and the explicit DEM from GEM's consolidated cell. pymunk has no "
           "periodic cell and is refused.")]

    s = res["suite"]
    b += [("h2", "5. Stiff and extreme cases"),
          ("p", "Each case varies one thing from the paper's material (comparisons.suite); "
                "expected stops were listed with their reason before the suite ran. Stability "
                "boundary: the largest value of GEM's alpha and of the DEM's time step over "
                "its critical step (2 sqrt(m_min / k_max)) that converged, scanned from the "
                "scene's own value upwards until the first that did not (or downwards when "
                "that one did not; SolverError: it blew up; ConvergenceError: it did not "
                "settle within the scan's budget). pymunk's residual is its rigid "
                "contacts measured as springs of the scene's kn (its overlaps are Chipmunk's "
                "slop, not elastic): it is not comparable with the others'."),
          _table(s, ["case", "solver", "verdict", "status", "seconds", "iterations",
                     "retries", "residual", "unbalanced_ratio", "largest_stable_alpha",
                     "first_unstable_alpha", "largest_stable_dt_factor",
                     "first_unstable_dt_factor", "unstable_because", "scan", "scan_budget",
                     "error"],
                 {"iterations": "iterations / time steps", "residual": "max |F| [dyn]",
                  "retries": "steps started again at a lower alpha",
                  "largest_stable_alpha": "largest converged alpha",
                  "first_unstable_alpha": "first failing alpha",
                  "largest_stable_dt_factor": "largest converged dt / dt_crit",
                  "first_unstable_dt_factor": "first failing dt / dt_crit",
                  "unstable_because": "failing because", "scan": "values tried",
                  "scan_budget": "scan budget a step"})]
    listed = s[(s["solver"] != "pymunk") & (s["expected_stop"].fillna("") != "")]
    for _, r in listed.iterrows():
        b.append(("p", f"Listed beforehand: {r['solver']} on {r['case']} "
                       f"({r['verdict']}): {r['expected_stop']}."))
    b += [("h2", "Files"), ("p", "Tables: accuracy.csv, cyclic_steps.csv, cyclic_summary.csv, "
                                 "cyclic_differences.csv, directions_grains.csv, "
                                 "directions_summary.csv, error_vs_time.csv, "
                                 "time_to_accuracy.csv, suite.csv; run files in runs/, scenes "
                                 "in scenes/ and suite/.")]
    return [x for x in b if not (x[0] == "fig" and x[1] is None)]


def _md(b) -> str:
    out = []
    for x in b:
        if x[0] == "h1":
            out.append(f"# {x[1]}\n")
        elif x[0] == "h2":
            out.append(f"## {x[1]}\n")
        elif x[0] == "p":
            out.append(x[1] + "\n")
        elif x[0] == "table":
            head, rows = x[1], x[2]
            cell = [str(h).replace("|", "/") for h in head]
            out.append("| " + " | ".join(cell) + " |\n|" + "---|" * len(head) + "\n"
                       + "".join("| " + " | ".join(str(c).replace("|", "/").replace("\n", " ")
                                                   for c in r) + " |\n" for r in rows))
        elif x[0] == "fig":
            out.append(f"![{x[2]}]({Path(x[1]).name})\n\n*{x[2]}*\n")
    return "\n".join(out)


def _html(b) -> str:
    e = html.escape
    body = []
    for x in b:
        if x[0] in ("h1", "h2"):
            body.append(f"<{x[0]}>{e(x[1])}</{x[0]}>")
        elif x[0] == "p":
            body.append(f"<p>{e(x[1])}</p>")
        elif x[0] == "table":
            head = "".join(f"<th>{e(str(h))}</th>" for h in x[1])
            rows = "".join("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>"
                           for r in x[2])
            body.append(f"<div class='t'><table><tr>{head}</tr>{rows}</table></div>")
        elif x[0] == "fig":
            data = base64.b64encode(Path(x[1]).read_bytes()).decode("ascii")
            body.append(f"<figure><img alt='{e(x[2])}' src='data:image/png;base64,{data}'>"
                        f"<figcaption>{e(x[2])}</figcaption></figure>")
    script = """<script>
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0;
  for (var k = 0; k < imgs.length; k++)
    if (imgs[k].complete && imgs[k].naturalWidth > 0) ok++;
  document.getElementById('figure-check').textContent =
    'figures loaded: ' + ok + ' of ' + imgs.length;
});
</script>"""
    css = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;"
           "line-height:1.4}table{border-collapse:collapse;font-size:12px}td,th{border:1px "
           "solid #ccc;padding:2px 6px;text-align:right}th{background:#eee}.t{overflow-x:auto;"
           "margin:1em 0}img{max-width:100%}figcaption{font-style:italic;font-size:13px}"
           "#figure-check{color:#666;font-size:12px}")
    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            "<title>gemlab comparison</title>"
            f"<style>{css}</style></head><body>\n<p id='figure-check'>figures not checked "
            "(JavaScript off)</p>\n" + "\n".join(body) + f"\n{script}\n</body></html>\n")


def write_report(out, res) -> Path:
    """Write report.md and report.html into `out` (figures beside them); returns report.md."""
    out = Path(out)
    b = blocks(out, res)
    md = out / "report.md"
    for path, text in ((md, _md(b)), (out / "report.html", _html(b))):
        tmp = path.with_suffix(path.suffix + ".part")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    return md
