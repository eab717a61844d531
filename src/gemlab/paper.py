"""`gemlab paper`: the paper's undrained cyclic test over several seeds of one preparation.

The onset cycle of a 400-disc specimen is decided by its preparation (the friction during
consolidation, hence the coordination number) more than by its void ratio, and it varies
from seed to seed (NOTES.md). So the paper's experiment is run for several seeds of the
shipped preparation, in parallel: the first seed's run gives the figures and Table 2, every
seed gives a row of the seed table in summary.md (`seeds.csv`).

    >>> from gemlab.paper import run_paper                        # doctest: +SKIP
    >>> run_paper("scenes/undrained_cyclic_paper.toml", "reports/paper", seeds=[1, 2, 3])

A seed whose run stops (no convergence within `solver.max_iter`) keeps its completed steps;
its row says where it stopped and what it reached before. Variants of the scene (seed,
preparation friction, release) are made by granular.variant.scene_variant, so each run file
holds the exact scene it ran.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import queue as _queue
import sys
from pathlib import Path

import pandas as pd

from gemlab.report import SHEAR_KINDS, cyclic_report, cyclic_table, events, table2
from granular.errors import GemlabError, InputError
from granular.runfile import open_run
from granular.scene import Scene, load_scene, parse_scene, release_keys
from granular.variant import scene_variant

__all__ = ["variant_text", "seed_outcome", "run_paper", "parse_seeds"]


def parse_seeds(text: str) -> list[int]:
    """'1-5' or '1,3,7' or '2' -> list of distinct non-negative seeds, in the given order."""
    out: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                a, b = (int(v) for v in part.split("-"))
                if b < a:
                    raise ValueError
                out.extend(range(a, b + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise InputError(f"--seeds: expected a list such as 1-5 or 1,3,7, got {text!r}") from None
    if not out or min(out) < 0:
        raise InputError(f"--seeds: seeds are non-negative integers, got {text!r}")
    if len(set(out)) != len(out):
        raise InputError(f"--seeds: a seed is listed twice in {text!r}")
    if len(out) > 100:
        raise InputError(f"--seeds: {len(out)} seeds; at most 100 in one command")
    return out


def variant_text(scene: Scene, seed: int | None = None,
                 preparation_friction: float | None = None, method: str | None = None) -> str:
    """The scene's text with another specimen seed, preparation friction and/or GEM
    release method (solver.method; "jacobi" is the paper's release as it stands, so it also
    turns solver.landing and solver.predictor off; "fire" turns the landing on and
    consolidates with the paper's release, solver.prepare_with = "paper"), made by
    granular.variant.scene_variant (written with tomli-w and parsed back)."""
    src = scene.path or "<scene>"
    changes, said = {}, []
    if method is not None:  # fire: gemlab paper's default (docs/performance.md, "Defaults")
        changes.update({f"solver.{k}": v for k, v in release_keys(method).items()})
        said.append(f"release {method}")
    if seed is not None:
        if scene.specimen.packing is not None:
            raise InputError(f"{src}: the specimen is read from a CSV packing; --seeds needs a "
                             "generated specimen")
        changes["specimen.seed"] = int(seed)
        said.append(f"seed {int(seed)}")
    if preparation_friction is not None:
        changes["materials.preparation_friction_deg"] = float(preparation_friction)
        said.append(f"preparation friction {float(preparation_friction):g} deg")
    if not changes:
        return scene.text
    base = Path(scene.path).parent if scene.path else None
    return scene_variant(scene.text, changes, src=src, base=base,
                         header=f"gemlab paper: {src} with {', '.join(said)}")


def seed_outcome(path) -> dict:
    """One row of the seed table from a run file, complete or stopped."""
    row = {"run": str(path)}
    with open_run(path) as rf:
        sc = parse_scene(rf.scene_text, src=str(path))
        last = sc.stages[-1].values
        if "cyclic" in last:
            row["programme_cycles"] = int(last["cyclic"]["cycles"])
        row.update(seed=sc.specimen.seed,
                   release=sc.solver.release if sc.solver.name == "gem" else sc.solver.name,
                   preparation_friction_deg=sc.materials.preparation_friction_deg,
                   status=rf.status, reason=rf.reason or "", steps=rf.n_steps)
        st = rf.steps
        if len(st):
            row["iterations"] = int(st["iterations"].sum())
            row["solver_seconds"] = float(st["seconds"].sum())
        prep = st[st["stage"] == 0]
        if len(prep) and len(sc.stages) > 1 and st["stage"].max() > 0:
            last = prep.iloc[-1]
            row.update(void_ratio=float(last["void_ratio"]),
                       coordination=float(last["coordination"]),
                       coordination_nr=float(last["coordination_nr"]),
                       rattlers=int(last["rattlers"]))
        try:
            d = cyclic_table(rf)
        except InputError:
            return row
        ev = events(d)
        row.update(cyclic_steps=int(len(d)), final_ru=float(d["ru"].iloc[-1]),
                   max_ru=float(d["ru"].max()),
                   top_dD_step=(int(d.loc[d["dD"].idxmax(), "k"]) if "dD" in d.columns
                                else None))  # None: a run without [output] energy
        for key in ("ru_0.9", "ru_0.95", "da_5pct", "large_strain"):
            row[key] = ev[key]
            row[key + "_cycle"] = ev[key + "_cycle"]
        if "dD" in d.columns and len(d) >= 20:
            row.update(table2_numbers(rf, d, ev))
        if rf.status == "failed":
            row["stopped_at"] = int(len(d)) + 1
    return row


def table2_numbers(rf, d, ev) -> dict:
    """A run's Table 2 as the paper's is read (issue 22): the top and the 20th step
    dissipation dD / sigma_0, the range of P_max over the 20 steps and how many exceed
    50%, how many of them fall in cycle 1, the step of the largest dissipation and whether
    it is the first large-strain step (or the one next to it)."""
    t2 = table2(rf, d)
    top = int(t2["step"].iloc[0])
    big = ev.get("large_strain")
    return {"top_dD": float(t2["dD/sigma0"].iloc[0]),
            "dD_20th": float(t2["dD/sigma0"].iloc[-1]),
            "pmax_low": float(t2["P_max %"].min()), "pmax_high": float(t2["P_max %"].max()),
            "pmax_over_50": int((t2["P_max %"] > 50).sum()),
            "top20_cycle1": int((t2["cycle"] == 1).sum()),
            "top_dD_at_large_strain": bool(big is not None and abs(top - big) <= 1)}


def _run_one(text, src, base, out, key, q):
    """Worker: one run (key: its (friction, seed)); progress goes to the parent through q."""
    from gemlab.api import run
    scene = parse_scene(text, src=src, base=base)

    def monitor(done, total, it, res, serr):
        q.put((key, done, total, it, res, serr))
    try:
        run(scene, out, progress=False, overwrite=True, monitor=monitor)
        return key, None
    except GemlabError as e:
        return key, str(e)


# NOTE: gemlab paper's release unless --method says otherwise: FIRE on the paper's moves
# with the landing, the specimen consolidated by the paper's Jacobi release (solver.
# prepare_with = "paper"). Measured (docs/performance.md, "Defaults"): over the paper's 160
# cyclic steps from the same states 4.2 times fewer iterations than the Jacobi release, the
# pore pressure within 0.0013 sigma_0 up to the first collapse step; FIRE's own
# consolidation packs other specimens (seeds 1 and 2 then do not liquefy in four cycles),
# so the preparation stays the paper's. --method jacobi is the paper's release throughout.
DEFAULT_METHOD = "fire"


def run_paper(scene_path, out_dir, *, seeds: list[int] | None = None, jobs: int = 2,
              preparation_friction=None, method: str | None = None,
              progress: bool = True) -> dict:
    """Run the scene for each seed and preparation friction (a number, a list of numbers, or
    None for the scene's own), in `jobs` processes, and write the report of the first run
    with the seed table of every preparation. The first run's file is DIR/<scene>.h5, the
    other seeds of the first preparation DIR/seeds/seed_<k>.h5, those of further
    preparations DIR/seeds/prep_<deg>_seed_<k>.h5. Returns the report's key numbers plus
    "seeds" (the table rows) and "failed" (run label -> reason). method: GEM's release
    for every run instead of the scene's solver.method: "jacobi", the paper's release as it
    stands, without the landing or the affine start; "twolevel"; "fire" (None, the
    default: DEFAULT_METHOD), FIRE with the landing on a specimen consolidated by the
    paper's release."""
    scene = load_scene(scene_path)
    # NOTE: checked before anything runs or is written: the report needs a cyclic stage last
    last = scene.stages[-1]
    if last.kind not in SHEAR_KINDS or "cyclic" not in last.values:
        raise InputError(f"{scene.path or scene.name}: gemlab paper runs the paper's undrained "
                         f"cyclic test; this scene's last stage is \"{last.kind}\""
                         f"{'' if last.kind not in SHEAR_KINDS else ' without cyclic'}, and "
                         f"the report needs a cyclic {' or '.join(SHEAR_KINDS)} stage last")
    if method is None:
        method = DEFAULT_METHOD
    if seeds is None:
        seeds = [scene.specimen.seed + k for k in range(5)]
    if jobs < 1:
        raise InputError(f"--jobs: must be at least 1, got {jobs}")
    if preparation_friction is None or isinstance(preparation_friction, (int, float)):
        frictions = [preparation_friction]
    else:
        frictions = list(preparation_friction)
    if len(set(frictions)) != len(frictions):
        raise InputError("--preparation-friction: a friction is listed twice")
    keys = [(f, s) for f in frictions for s in seeds]
    texts = {k: variant_text(scene, seed=k[1], preparation_friction=k[0], method=method)
             for k in keys}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for n, (f, s) in enumerate(keys):
        if n == 0:
            paths[(f, s)] = out / f"{Path(scene_path).stem}.h5"
        elif f == frictions[0]:
            paths[(f, s)] = out / "seeds" / f"seed_{s}.h5"
        else:
            paths[(f, s)] = out / "seeds" / f"prep_{f:g}_seed_{s}.h5"
    if len(keys) > 1:
        (out / "seeds").mkdir(exist_ok=True)
    labels = {k: (f"seed {k[1]}" if len(frictions) == 1 else
                  f"{k[0] if k[0] is not None else 'scene'} deg, seed {k[1]}") for k in keys}
    base = Path(scene.path).parent if scene.path else None
    failed = _run_all(texts, paths, labels, base, scene.path or "<scene>", jobs, progress)
    rows = [seed_outcome(paths[k]) for k in keys]
    table = pd.DataFrame(rows)
    table.to_csv(out / "seeds.csv", index=False)
    n = cyclic_report(paths[keys[0]], out, seeds=rows)
    n["seeds"], n["failed"] = rows, failed
    return n


def _run_all(texts, paths, labels, base, src, jobs, progress) -> dict:
    from tqdm import tqdm
    order = list(texts)
    bars = {}  # made at a run's first report, when its number of steps is known

    def bar(key, total):
        if progress and key not in bars:
            bars[key] = tqdm(total=total, position=order.index(key), unit="step",
                              file=sys.stderr, dynamic_ncols=True, desc=labels[key],
                              leave=True)
        return bars.get(key)
    failed: dict[str, str] = {}
    ctx = mp.get_context("spawn")  # numba and h5py are not fork-safe
    with ctx.Manager() as manager:
        q = manager.Queue()
        with cf.ProcessPoolExecutor(max_workers=min(jobs, len(order)), mp_context=ctx) as ex:
            futs = [ex.submit(_run_one, texts[s], src, base, paths[s], s, q) for s in order]
            pending = set(futs)
            try:
                while pending:
                    try:
                        key, done, total, it, res, serr = q.get(timeout=0.5)
                        b = bar(key, total)
                        if b is not None:
                            b.update(done - b.n)
                            now = "done" if done >= total else f"step {done + 1}"
                            b.set_postfix_str(f"{now}: {it} it, |F| {res:.3g} dyn, "
                                              f"stress err {serr:.3g}", refresh=True)
                    except _queue.Empty:
                        pass
                    for f in [f for f in pending if f.done()]:
                        pending.discard(f)
                        key, err = f.result()
                        if err:
                            failed[labels[key]] = err
                            if key in bars:
                                bars[key].set_postfix_str("stopped: " + err[:60], refresh=True)
            except KeyboardInterrupt:
                for f in pending:
                    f.cancel()
                raise
            finally:
                for b in bars.values():
                    b.close()
    return failed
