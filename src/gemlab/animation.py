"""A cyclic run as a reader would rather watch it: an animation of the force network and
the stress path, one frame per recorded step of the cyclic stage (issue 22, part 5).

Each frame shows, on the left, the force network of the step (the paper's bars through
the contacts, width proportional to the normal force, as Figs. 5 and 8) and, on the right,
the effective stress path so far with the step marked; its title gives the step, its
cycle, u / sigma_0 and the step's dissipation dD / sigma_0 (when the run recorded its
energy). Written as a GIF through matplotlib's Pillow writer, under a temporary name and
renamed when whole.

    >>> write_animation(rf, d, Path("out/animation.gif"))   # doctest: +SKIP
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

#: at most this many frames (evenly spread over the steps, the first and last kept)
MAX_FRAMES = 160
FPS = 6      # frames a second: a 40-step cycle in about 7 s
DPI = 64


def frames(n_steps: int, most: int = MAX_FRAMES) -> np.ndarray:
    """The step positions (0-based) that get a frame: all of them up to `most`, else
    `most` evenly spread, the first and the last included."""
    if n_steps <= most:
        return np.arange(n_steps)
    return np.unique(np.linspace(0, n_steps - 1, most).round().astype(int))


def write_animation(rf, d, path: Path, most: int = MAX_FRAMES) -> Path:
    """The animation of run `rf` (an open run file) over its cyclic table `d`
    (gemlab.report.cyclic_table), written to `path` (GIF). The artists are made once and
    updated frame by frame (the discs' centres, the bars and their widths, the outline)."""
    from matplotlib.animation import PillowWriter
    from matplotlib.collections import EllipseCollection, LineCollection

    from gemlab.report import _plt, bar_widths, network, network_title
    plt = _plt()
    path = Path(path)
    sigma0 = d.attrs["sigma0"]
    _, shear_name, _ = d.attrs["labels"]
    idx = d.index.to_list()
    take = frames(len(idx), most)
    p, q = d["p"].to_numpy() / 1e3, d["q"].to_numpy() / 1e3
    energy = "dD" in d.columns
    fig, (ax, sp) = plt.subplots(1, 2, figsize=(10.5, 5.0),
                                 gridspec_kw={"width_ratios": [1.0, 1.1]})
    first = network(rf, idx[take[0]])
    last = network(rf, idx[take[-1]])
    # one view for every frame (the boundary's extent at the first and last frames; walls
    # and cell move little in an undrained test): the axes are not laid out again
    lo = [min(first["limits"][0], last["limits"][0]), max(first["limits"][1], last["limits"][1]),
          min(first["limits"][2], last["limits"][2]), max(first["limits"][3], last["limits"][3])]
    r = first["r"]
    discs = EllipseCollection(2 * r, 2 * r, 0.0, units="xy", offsets=first["x"],
                              offset_transform=ax.transData, facecolors="none",
                              edgecolors="0.7", linewidths=0.4)
    ax.add_collection(discs)
    bars = LineCollection(first["segments"], colors="k")
    ax.add_collection(bars)
    (outline,) = ax.plot([], [], "k--" if first["cell"] else "k-", lw=1)
    ax.set_aspect("equal")
    ax.set_xlim(lo[0], lo[1])
    ax.set_ylim(lo[2], lo[3])
    ax.set_xlabel("x [cm]")
    ax.set_ylabel("y [cm]")
    sp.plot(p, q, color="0.85", lw=0.8)  # the whole path, faint
    (done,) = sp.plot([], [], "C0-", lw=1.0)
    (now,) = sp.plot([], [], "o", color="C3", ms=6)
    sp.set_xlim(0.0, 1.05 * max(float(p.max()), 1e-9))
    lim = 1.1 * max(float(np.abs(q).max()), 1e-9)
    sp.set_ylim(-lim, lim)
    sp.set_xlabel("effective mean stress p' [10^3 dyn/cm]")
    sp.set_ylabel(f"shear stress {shear_name} [10^3 dyn/cm]")
    sp.set_title("effective stress path", fontsize=9)
    sp.grid(alpha=0.3)
    writer = PillowWriter(fps=FPS)
    tmp = path.with_name(f".{path.stem}.part{path.suffix}")
    try:
        with writer.saving(fig, str(tmp), DPI):
            for n in take:
                row = d.iloc[n]
                net = {take[0]: first, take[-1]: last}.get(n) or network(rf, idx[n])
                discs.set_offsets(net["x"])
                bars.set_segments(net["segments"])
                bars.set_linewidths(bar_widths(net["fn"]))
                outline.set_data(net["outline"][:, 0], net["outline"][:, 1])
                ax.set_title(network_title(f"force network, step {int(row['k'])}",
                                           net["fn"]), fontsize=9)
                done.set_data(p[:n + 1], q[:n + 1])
                now.set_data([p[n]], [q[n]])
                title = (f"step {int(row['k'])}, cycle {int(row['cycle'])}: u / sigma_0 = "
                         f"{float(row['ru']):.2f}")
                if energy:
                    title += f", dD / sigma_0 = {float(row['dD']) / sigma0:.2e}"
                fig.suptitle(title, fontsize=11)
                if n == take[0]:
                    fig.tight_layout()
                writer.grab_frame()
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if tmp.exists():
            tmp.unlink()
    return path
