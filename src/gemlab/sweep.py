"""`gemlab sweep SWEEP.toml`: many independent runs of one base scene, on Dask distributed.

A sweep file names a base scene, the settings every run shares (`[set]`) and the
parameters that vary, as a grid (`[grid]`: every combination) or a list (`[[runs]]`):

    [sweep]
    name = "liquefaction_curve"
    scene = "../scenes/undrained_cyclic_paper.toml"   # relative to the sweep file
    [set]
    method = "twolevel"
    [grid]
    csr = [0.2, 0.25, 0.3]
    seed = [1, 2, 3]

Each run's scene is the base scene's TOML with the parameters set, written out in full
(`runs/ID.toml`) and kept in its run file (`runs/ID.h5`). Runs go to a Dask cluster: a
local one of worker processes by default, or an existing scheduler (`--scheduler
tcp://HOST:PORT`; its workers must have gemlab installed and see the output folder). A
run that is complete, or failed, is not run again when the sweep is started again; a run
that was cut short (a worker killed, the sweep stopped) goes on from its last complete
step (gemlab run --resume), also when Dask gives a killed worker's run to another worker.
One row per run gathers into `results.csv` and `results.parquet`.

    >>> from gemlab.sweep import load_sweep, run_sweep               # doctest: +SKIP
    >>> table = run_sweep(load_sweep("sweeps/liquefaction_curve.toml"), "reports/sweep")
"""
from __future__ import annotations

import itertools
import math
import os
import re
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from granular.errors import GemlabError, InputError
from granular.protocols import STAGE_KINDS
from granular.runfile import open_run
from granular.scene import METHODS, parse_scene, release_keys
from granular.solvers import SOLVERS
from granular.variant import set_values, write_scene

__all__ = ["PARAMETERS", "Run", "Sweep", "load_sweep", "run_outcome", "run_sweep", "scene_text"]

# name: (dotted path in the scene, or None where the name is worked out below; meaning)
PARAMETERS = {
    "csr": (None, "cyclic stress ratio: amplitude of q over p of the last shear stage, or "
                  "of a simple shear's tau over its sigma_n (its steps per quarter cycle "
                  "are kept) [-]"),
    "cycles": (None, "cycles of the last shear stage's cyclic programme"),
    "seed": ("specimen.seed", "packing seed"),
    "n_discs": ("specimen.n_discs", "number of discs"),
    "initial_void_ratio": (None, "void ratio of the artificial packing before consolidation, "
                                 "e0 = 1 / solid_fraction - 1 [-]"),
    "solid_fraction": ("specimen.solid_fraction",
                       "solid fraction of the artificial packing [-] (with "
                       "preparation_friction_deg, what sets the void ratio)"),
    "preparation_friction_deg": ("materials.preparation_friction_deg",
                                 "friction during consolidation [deg]: decides the "
                                 "consolidated void ratio"),
    "friction_deg": ("materials.disc_disc.friction_deg", "disc-disc friction angle [deg]"),
    "Kw": ("pore_water.bulk_modulus", "bulk modulus of the pore water [dyn/cm^2]"),
    "solver": (None, ", ".join(SOLVERS)),
    "method": ("solver.method", "GEM's release: jacobi (the paper's), twolevel, or fire "
                          "(FIRE with the landing, preparation by the paper's release), "
                          "as gemlab paper's --method"),
    "alpha": ("solver.alpha", "GEM's modification factor alpha [-]"),
    "accuracy": ("solver.accuracy", "GEM's accuracy a [dyn]"),
    "stress_tol": ("solver.stress_tol", "allowed boundary stress error [dyn/cm]"),
}
MAX_RUNS = 10_000


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its id, parameters (shared settings included), scene text and
    solver (None: the scene's)."""
    id: str
    params: dict
    text: str
    solver: str | None


@dataclass(frozen=True)
class Sweep:
    """A sweep read from its file: name, the base scene (path and text), its runs, and the
    sweep file's own text."""
    name: str
    path: Path
    scene_path: Path
    scene_text: str
    runs: tuple[Run, ...]
    text: str


def _fail(src, why):
    raise InputError(f"{src}: {why}")


def load_sweep(path) -> Sweep:
    """Read and check a sweep file: every parameter name known, every run's scene valid."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise InputError(f"{p}: sweep file not found") from None
    except UnicodeDecodeError as e:
        raise InputError(f"{p}: not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise InputError(f"{p}: cannot read sweep file ({e.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{p}: not valid TOML ({str(e).splitlines()[0]})") from None
    unknown = sorted(set(data) - {"sweep", "set", "grid", "runs"})
    if unknown:
        _fail(p, f"[{unknown[0]}]: unknown table (known: sweep, set, grid, runs)")
    head = data.get("sweep")
    if not isinstance(head, dict) or not isinstance(head.get("scene"), str):
        _fail(p, "[sweep] needs scene = \"BASE.toml\" (the base scene, relative to this file)")
    extra = sorted(set(head) - {"name", "scene", "description"})
    if extra:
        _fail(p, f"sweep.{extra[0]}: unknown key (known: name, scene, description)")
    name = head.get("name", p.stem)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]{1,80}", name):
        _fail(p, f"sweep.name: letters, digits, '_', '.', '-' only, got {name!r}")
    scene_path = (p.parent / head["scene"]).resolve()
    try:
        base_text = scene_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        _fail(p, f"sweep.scene: cannot read {scene_path} ({getattr(e, 'strerror', e)})")
    shared = data.get("set", {})
    if not isinstance(shared, dict):
        _fail(p, "[set] must be a table of parameter = value")
    if ("grid" in data) == ("runs" in data):
        _fail(p, "give the varied parameters as [grid] (every combination) or as [[runs]] "
                 "(a list), one of the two")
    if "grid" in data:
        grid = data["grid"]
        if not isinstance(grid, dict) or not grid:
            _fail(p, "[grid] is empty: give each varied parameter a list of values")
        for k, v in grid.items():
            if not isinstance(v, list) or not v:
                _fail(p, f"grid.{k}: expected a non-empty list of values, got {v!r}")
        n = math.prod(len(v) for v in grid.values())
        if n > MAX_RUNS:
            _fail(p, f"[grid] makes {n:,} runs; at most {MAX_RUNS:,} in one sweep")
        combos = [dict(zip(grid, vals)) for vals in itertools.product(*grid.values())]
    else:
        combos = data["runs"]
        if not isinstance(combos, list) or not combos or \
                not all(isinstance(c, dict) and c for c in combos):
            _fail(p, "[[runs]]: expected a list of tables of parameter = value")
        if len(combos) > MAX_RUNS:
            _fail(p, f"[[runs]] lists {len(combos):,} runs; at most {MAX_RUNS:,}")
    runs, seen = [], {}
    for combo in combos:
        params = {**shared, **combo}
        rid = run_id(combo)
        if rid in seen:
            _fail(p, f"two runs have the same parameters ({rid})")
        seen[rid] = True
        text_k, solver = scene_text(base_text, params, src=f"{p}: run {rid}",
                                    base=scene_path.parent)
        runs.append(Run(rid, params, text_k, solver))
    return Sweep(name, p, scene_path, base_text, tuple(runs), text)


def run_id(params: dict) -> str:
    """A file name from a run's varied parameters, e.g. csr0.2_seed1."""
    parts = []
    for k, v in params.items():
        s = re.sub(r"[^A-Za-z0-9.+-]", "", f"{v:g}" if isinstance(v, float) else str(v))
        parts.append(re.sub(r"[^A-Za-z0-9]", "", k.split(".")[-1]) + s)
    return "_".join(parts)[:150] or "run"


def _shear_stage(data, src) -> dict:
    """The last shear stage of a scene's data: the paper's shear kinds, or a periodic
    cell's simple shear (its tau programme)."""
    stages = [s for s in data.get("stages", [])
              if isinstance(s.get("kind"), str) and s["kind"] in STAGE_KINDS
              and (STAGE_KINDS[s["kind"]].shear or STAGE_KINDS[s["kind"]].cell_shear)]
    if not stages or "cyclic" not in stages[-1]:
        _fail(src, "csr and cycles need a shear stage with a cyclic = {...} programme")
    return stages[-1]


def _sigma0(stage) -> float:
    """sigma_0 of a shear stage's stress ratio: undrained_shear's p, simple shear's
    sigma_n (NaN for neither: constant volume states no sigma_0)."""
    return float(stage.get("p", stage.get("sigma_n", math.nan)))


def scene_text(base_text: str, params: dict, src="<sweep>", base: Path | None = None):
    """(scene TOML text, solver name or None) of one run: the base scene with the
    parameters set; the text is parsed back as a scene, so a bad value fails here."""
    data = tomllib.loads(base_text)
    solver = None
    for name, value in params.items():
        if name == "solver":
            if value not in SOLVERS:
                _fail(src, f"solver: unknown solver {value!r} (known: {', '.join(SOLVERS)})")
            solver = value
        elif name in ("csr", "cycles"):
            stage = _shear_stage(data, src)
            c = dict(stage["cyclic"])
            if name == "cycles":
                c["cycles"] = value
            else:
                if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                        not 0 < value < 10:
                    _fail(src, f"csr: expected a number between 0 and 10, got {value!r}")
                if math.isnan(_sigma0(stage)):
                    _fail(src, "csr needs a stage that states sigma_0: undrained_shear's p, "
                               "or simple_shear's sigma_n (normal = \"undrained\" or "
                               "\"constant_stress\")")
                m = round(c["amplitude"] / c["increment"])  # steps per quarter cycle
                c["amplitude"] = float(value) * _sigma0(stage)
                c["increment"] = c["amplitude"] / m
            stage["cyclic"] = c
        elif name == "method":  # as the commands' --method (granular.scene.release_keys)
            if value not in METHODS:
                _fail(src, f"method: unknown method {value!r} (known: {', '.join(METHODS)})")
            set_values(data, {f"solver.{k}": v for k, v in release_keys(value).items()},
                       src=src, what="the base scene")
        elif name == "initial_void_ratio":
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
                _fail(src, f"initial_void_ratio: expected a positive number, got {value!r}")
            set_values(data, {"specimen.solid_fraction": 1.0 / (1.0 + value)}, src=src,
                       what="the base scene")
        elif name in PARAMETERS or "." in name:
            path = PARAMETERS[name][0] if name in PARAMETERS else name
            set_values(data, {path: value}, src=src, what="the base scene")
        else:
            _fail(src, f"unknown parameter {name!r} (known: {', '.join(PARAMETERS)}, or a "
                       "dotted scene path such as materials.disc_disc.kt)")
    text = write_scene(data, header="made by gemlab sweep from the base scene and the run's "
                       "parameters:\n" + ", ".join(f"{k} = {v!r}" for k, v in params.items()))
    parse_scene(text, src=src, base=base)
    return text, solver


def run_outcome(path) -> dict:
    """One row of the results table from a run file: status, onsets, cost (see
    gemlab.paper.seed_outcome), and the cycles to each onset criterion (fractional: the
    onset's step in the shear stage over its steps per cycle)."""
    from gemlab.paper import seed_outcome
    row = seed_outcome(path)
    with open_run(path) as rf:
        data = tomllib.loads(rf.scene_text)
        row["solver"] = rf.attrs.get("solver", "")
    try:
        stage = _shear_stage(data, path)
    except InputError:
        return row
    c = stage["cyclic"]
    per_cycle = 4 * round(c["amplitude"] / c["increment"])
    row.update(steps_per_cycle=per_cycle, programme_cycles=int(c["cycles"]),
               csr_programme=c["amplitude"] / _sigma0(stage))
    for key in ("ru_0.9", "da_5pct"):
        k = row.get(key)
        row[f"N_{key}"] = k / per_cycle if k else math.nan
    both = [row[f"N_{key}"] for key in ("ru_0.9", "da_5pct") if not math.isnan(row[f"N_{key}"])]
    row["N_onset"] = min(both) if both else math.nan
    return row


def _task(text: str, src: str, base: str, out: str, solver) -> dict:
    """On a worker: one run, resumed from its file when there is one."""
    from gemlab.api import run
    try:
        run(parse_scene(text, src=src, base=Path(base)), out, progress=False, solver=solver,
            resume=True)
        return {"worker_status": "complete", "worker_reason": ""}
    except GemlabError as e:
        return {"worker_status": "failed", "worker_reason": str(e)}


def _finished(path: Path, text: str) -> str | None:
    """"complete" or "failed" for a run file that holds this run and has ended; None for
    one that has not (to run or resume) or holds another run."""
    if not path.exists():
        return None
    try:
        with open_run(path) as rf:
            ended = rf.scene_text == text and rf.status in ("complete", "failed")
            return rf.status if ended else None
    except InputError:
        return None


def _client(scheduler: str | None, workers: int):
    import logging

    from dask.distributed import Client, LocalCluster
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
        return Client(cluster), cluster
    if not re.fullmatch(r"(tcp|tls|inproc|ws|wss)://[^\s/]+(:\d+)?", scheduler):
        raise InputError(f"--scheduler: expected an address such as tcp://HOST:8786, got "
                         f"{scheduler!r}")
    try:
        return Client(scheduler, timeout="5s"), None
    except (OSError, TimeoutError) as e:
        raise InputError(f"--scheduler {scheduler}: no Dask scheduler answers there "
                         f"({' '.join(str(e).split())[:120]})") from None


def run_sweep(sweep: Sweep, out_dir, *, scheduler: str | None = None, workers: int = 2,
              retry_failed: bool = False, progress: bool = True) -> pd.DataFrame:
    """Run every run of the sweep not yet finished; returns the results table (also
    written as results.csv and results.parquet in out_dir)."""
    out = Path(out_dir)
    runs_dir = out / "runs"
    todo, skipped = [], []
    for r in sweep.runs:
        h5 = runs_dir / f"{r.id}.h5"
        ended = _finished(h5, r.text)
        if ended == "complete" or (ended == "failed" and not retry_failed):
            skipped.append(r.id)
        else:  # a failed run run again starts afresh
            todo.append((r.id, r.text, r.solver, h5, ended == "failed"))
    # the cluster first: a scheduler that does not answer leaves nothing written
    client, cluster = _client(scheduler, workers) if todo else (None, None)
    try:
        runs_dir.mkdir(parents=True, exist_ok=True)
        _write(out / "sweep.toml", sweep.text)
        for r in sweep.runs:
            scene_file = runs_dir / f"{r.id}.toml"
            if not scene_file.exists() or scene_file.read_text(encoding="utf-8") != r.text:
                _write(scene_file, r.text)
        worker_rows = _run_all(client, sweep, todo, len(skipped), progress)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    return results_table(sweep, out, worker_rows)


def _run_all(client, sweep, todo, skipped: int, progress: bool) -> dict:
    """Submit the runs left to the cluster and wait for them, with progress; returns
    {run id: what its task said} (a task that died: failed, with the reason)."""
    from dask.distributed import as_completed
    from tqdm import tqdm
    worker_rows: dict[str, dict] = {}
    if not todo:
        return worker_rows
    for *_, h5, afresh in todo:
        if afresh:
            h5.unlink()
    bar = tqdm(total=len(sweep.runs), initial=skipped, unit="run", file=sys.stderr,
               disable=not progress, dynamic_ncols=True, desc=sweep.name)
    try:
        futures = {client.submit(_task, text, f"{sweep.path}: run {rid}",
                                 str(sweep.scene_path.parent), str(h5), solver,
                                 key=f"gemlab-{sweep.name}-{rid}", pure=False): rid
                   for rid, text, solver, h5, _ in todo}
        failed = 0

        def show():  # tasks on workers, at most one a worker thread (others wait there)
            running = min(sum(len(v) for v in client.processing().values()),
                          sum(client.nthreads().values()))
            bar.set_postfix_str(f"done {bar.n - skipped - failed}, running {running}, "
                                f"failed {failed}, skipped {skipped}")
        show()
        for fut in as_completed(futures):
            rid = futures[fut]
            try:
                worker_rows[rid] = fut.result()
            except Exception as e:  # KilledWorker and the like: the run, not the sweep
                worker_rows[rid] = {"worker_status": "failed",
                                    "worker_reason": f"{type(e).__name__}: "
                                                     f"{' '.join(str(e).split())[:300]}"}
            failed += worker_rows[rid]["worker_status"] == "failed"
            bar.update(1)
            show()
    finally:
        bar.close()
    return worker_rows


def results_table(sweep: Sweep, out: Path, worker_rows: dict | None = None) -> pd.DataFrame:
    """One row per run of the sweep, from the run files (and what the workers said of runs
    whose file could not be read); written as results.csv and results.parquet."""
    rows = []
    for r in sweep.runs:
        h5 = out / "runs" / f"{r.id}.h5"
        row = {"run_id": r.id, **{f"param_{k}": v for k, v in r.params.items()}}
        w = (worker_rows or {}).get(r.id, {})
        try:
            row.update(run_outcome(h5))
        except InputError as e:
            row.update(status=w.get("worker_status", "not run"),
                       reason=w.get("worker_reason") or str(e))
        else:
            if w.get("worker_status") == "failed" and row.get("status") != "failed":
                row.update(status="failed", reason=w["worker_reason"])
        rows.append(row)
    table = pd.DataFrame(rows)
    for col in table.columns:  # one type a column, for Parquet
        if table[col].dtype == object:
            table[col] = table[col].map(
                lambda v: "" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v))
    _write(out / "results.csv", table.to_csv(index=False))
    tmp = out / "results.parquet.part"
    table.to_parquet(tmp, index=False)
    os.replace(tmp, out / "results.parquet")
    return table


def _write(path: Path, text: str) -> None:
    """Write a text file whole or not at all (a temporary file renamed over it)."""
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
