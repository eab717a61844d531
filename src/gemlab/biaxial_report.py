"""`gemlab report RUN.h5` for a run whose last stage is a biaxial test.

From the stage's recorded steps (y the axial, sigma_1 axis; compression positive; strains
counted from the stage's start):
- the stress ratio q / p' = (sigma_y - sigma_x) / (sigma_x + sigma_y) (effective), its peak
  and the mobilised friction angle asin(q / p') there;
- the residual stress ratio: the mean over the last RESIDUAL_SHARE of the stage's steps
  (at least one), where a test run far enough has reached its critical state;
- the dilatancy -d eps_v / d eps_y, step by step: at the peak and its largest value
  (positive: the specimen dilates; eps_v = eps_x + eps_y, compression positive);
- for an undrained test, the pore pressure u instead of the volume change.
Writes biaxial.png (stress ratio and volumetric strain, or u, against axial strain),
steps.csv and summary.md.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from granular.errors import InputError
from granular.runfile import open_run

#: share of the stage's last steps whose mean stress ratio is its residual one
RESIDUAL_SHARE = 0.1


def biaxial_table(rf):
    """The biaxial stage's steps with the report's columns (eps_a, eps_vol, ratio,
    dilatancy); raises InputError when the run's last stage is not a complete biaxial."""
    from granular.scene import parse_scene
    stages = parse_scene(rf.scene_text, src=str(rf.path)).stages
    if stages[-1].kind != "biaxial":
        raise InputError(f"{rf.path}: the run's last stage is \"{stages[-1].kind}\", not "
                         "\"biaxial\"")
    st = rf.steps
    last = len(stages) - 1
    d = st[st["stage"] == last].copy()
    if len(d) < 2:
        raise InputError(f"{rf.path}: the biaxial stage has fewer than two recorded steps "
                         f"(status {rf.status})")
    before = st[st["stage"] < last]
    e0 = (before[["eps_x", "eps_y"]].iloc[-1].to_numpy() if len(before)
          else np.zeros(2))
    d["eps_a"] = d["eps_y"] - e0[1]
    d["eps_vol"] = d["eps_x"] + d["eps_y"] - e0.sum()
    d["ratio"] = (d["sigma_yy"] - d["sigma_xx"]) / (d["sigma_yy"] + d["sigma_xx"])
    ea = np.concatenate([[0.0], d["eps_a"].to_numpy()])
    ev = np.concatenate([[0.0], d["eps_vol"].to_numpy()])
    d["dilatancy"] = -np.diff(ev) / np.diff(ea)
    d.attrs["undrained"] = bool(stages[-1].values.get("undrained"))
    d.attrs["complete"] = rf.status == "complete"
    return d


def summary(d) -> dict:
    """Peak and residual stress ratio, friction angles, dilatancy (module docstring)."""
    ratio = d["ratio"].to_numpy()
    k = int(np.argmax(ratio))
    n_res = max(1, int(math.ceil(RESIDUAL_SHARE * len(d))))
    res = float(np.mean(ratio[-n_res:]))
    return {"peak_ratio": float(ratio[k]), "peak_step": k + 1,
            "peak_eps_a": float(d["eps_a"].iloc[k]),
            "peak_phi_deg": math.degrees(math.asin(min(1.0, max(-1.0, ratio[k])))),
            "residual_ratio": res, "residual_steps": n_res,
            "residual_phi_deg": math.degrees(math.asin(min(1.0, max(-1.0, res)))),
            "dilatancy_at_peak": float(d["dilatancy"].iloc[k]),
            "dilatancy_max": float(d["dilatancy"].max()),
            "eps_a_end": float(d["eps_a"].iloc[-1])}


def biaxial_report(run_path, out_dir) -> dict:
    """Write biaxial.png, steps.csv and summary.md of a biaxial run; returns summary()."""
    from gemlab.report import _plt
    plt = _plt()
    out = Path(out_dir)
    with open_run(run_path) as rf:
        d = biaxial_table(rf)
        name = Path(run_path).name
    n = summary(d)
    out.mkdir(parents=True, exist_ok=True)
    d.to_csv(out / "steps.csv", index=False)
    fig, axs = plt.subplots(2, 1, figsize=(6, 6.5), sharex=True)
    axs[0].plot(100 * d["eps_a"], d["ratio"], "-o", ms=2, lw=0.8)
    axs[0].axhline(n["residual_ratio"], color="0.6", ls="--", lw=0.8)
    axs[0].set_ylabel("stress ratio q / p' [-]")
    axs[0].set_title(f"Biaxial test ({name}): peak {n['peak_ratio']:.3f}, residual "
                     f"{n['residual_ratio']:.3f} (dashed)", fontsize=9)
    if d.attrs["undrained"]:
        axs[1].plot(100 * d["eps_a"], d["u"], "-o", ms=2, lw=0.8)
        axs[1].set_ylabel("pore pressure u [dyn/cm]")
    else:
        axs[1].plot(100 * d["eps_a"], 100 * d["eps_vol"], "-o", ms=2, lw=0.8)
        axs[1].set_ylabel("volumetric strain eps_v [%]")
    axs[1].set_xlabel("axial strain eps_y from the stage's start [%] (compression +)")
    fig.tight_layout()
    tmp = out / "biaxial.png.part"
    fig.savefig(tmp, dpi=150, format="png")
    plt.close(fig)
    tmp.replace(out / "biaxial.png")
    lines = [f"# Biaxial test: {name}", "",
             "| quantity | value |", "|---|---|",
             f"| peak stress ratio q / p' | {n['peak_ratio']:.4f} at step {n['peak_step']} "
             f"(axial strain {100 * n['peak_eps_a']:.3f}%), friction angle "
             f"{n['peak_phi_deg']:.2f} deg |",
             f"| residual stress ratio (mean of the last {n['residual_steps']} steps) | "
             f"{n['residual_ratio']:.4f}, friction angle {n['residual_phi_deg']:.2f} deg |",
             f"| dilatancy -d eps_v / d eps_y at the peak | {n['dilatancy_at_peak']:.4f} |",
             f"| largest dilatancy | {n['dilatancy_max']:.4f} |",
             f"| axial strain reached | {100 * n['eps_a_end']:.3f}% "
             f"({'complete' if d.attrs['complete'] else 'the run did not finish'}) |", ""]
    if d.attrs["undrained"]:
        lines.append("Undrained: the volume is held by the pore water, so the dilatancy shows "
                     "as the pore pressure u (biaxial.png), not as eps_v.")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    return n
