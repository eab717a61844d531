"""gemlab sweep: run scenes from a base scene and parameters, on a local Dask cluster; a
worker killed mid-run, a sweep killed and started again, a failed run among good ones;
the curve of the finished sweep; bad input."""
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import gemlab

from gemlab.api import run
from gemlab.sweep import load_sweep, scene_text
from granular.protocols import count_steps
from granular.runfile import open_run
from granular.scene import parse_scene

ROOT = Path(__file__).resolve().parents[2]
CYCLIC = ROOT / "scenes" / "undrained_cyclic_paper.toml"


def write_sweep(tmp_path, body, name="tiny") -> Path:
    f = tmp_path / f"{name}.toml"
    f.write_text(f'[sweep]\nname = "{name}"\nscene = "{CYCLIC}"\n' + body)
    return f


def test_parameters_set_what_they_name(tmp_path):
    base = CYCLIC.read_text()
    text, solver = scene_text(base, {"csr": 0.2, "seed": 7, "n_discs": 60, "Kw": 1e12,
                                     "materials.disc_disc.kt": 3e7, "solver": "dem",
                                     "stages.1.until": {"ru": 0.9}}, base=ROOT / "scenes")
    sc = parse_scene(text, base=ROOT / "scenes")
    assert solver == "dem"
    c = sc.stages[1].values["cyclic"]
    # CSR 0.2 of sigma_0 = 1.5e5 dyn/cm; 10 steps a quarter cycle, as the base scene's
    assert c["amplitude"] == pytest.approx(0.2 * 1.5e5) and c["increment"] == pytest.approx(3e3)
    assert (sc.specimen.seed, sc.specimen.n_discs) == (7, 60)
    assert sc.pore_water.bulk_modulus == 1e12 and sc.materials.disc_disc.kt == 3e7
    assert sc.stages[1].values["until"] == {"ru": 0.9}
    # what is not named stays the base scene's
    b = parse_scene(base, base=ROOT / "scenes")
    assert sc.materials.disc_wall == b.materials.disc_wall and sc.solver == b.solver
    assert count_steps(sc) == count_steps(b)
    text, _ = scene_text(base, {"initial_void_ratio": 0.8}, base=ROOT / "scenes")
    assert parse_scene(text, base=ROOT / "scenes").specimen.solid_fraction == 1 / 1.8


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "sweeps").glob("*.toml")))
def test_every_shipped_sweep_is_valid(name):
    sw = load_sweep(ROOT / "sweeps" / name)
    assert len(sw.runs) >= 2


def test_a_simple_shear_curve_sets_tau_over_sigma_n_and_reads_its_onset(tmp_path):
    """The liquefaction curve swept in a periodic cell: csr is the simple shear's tau
    amplitude over its sigma_n, and a run's row reads the onset the record shows (the first
    step with u / sigma_n >= 0.9, counted from the cyclic stage's start)."""
    from gemlab.sweep import run_outcome
    from granular.errors import InputError
    base = (ROOT / "scenes" / "cyclic_simple_shear.toml").read_text()
    text, _ = scene_text(base, {"csr": 0.3, "n_discs": 40, "cycles": 3, "seed": 2,
                                "stages.1.until": {"ru": 0.9}}, base=ROOT / "scenes")
    sc = parse_scene(text, base=ROOT / "scenes")
    c = sc.stages[1].values["cyclic"]
    assert c["amplitude"] == pytest.approx(0.3 * 1.5e5) and c["increment"] == \
        pytest.approx(0.3 * 1.5e5 / 10)
    run(sc, tmp_path / "css.h5", progress=False)
    row = run_outcome(tmp_path / "css.h5")
    with open_run(tmp_path / "css.h5") as rf:
        st = rf.steps
    ru = (st[st["stage"] == 1]["u"] / 1.5e5).to_numpy()
    assert row["csr_programme"] == pytest.approx(0.3) and row["steps_per_cycle"] == 40
    assert row["ru_0.9"] == int(np.flatnonzero(ru >= 0.9)[0]) + 1
    assert row["N_ru_0.9"] == pytest.approx(row["ru_0.9"] / 40)
    # a simple shear at constant volume states no sigma_0: csr is refused in one line
    cv = base.replace('normal = "undrained"', 'normal = "constant_volume"').replace(
        "sigma_n = 1.5e5", "")
    with pytest.raises(InputError, match="csr needs a stage that states sigma_0"):
        scene_text(cv, {"csr": 0.2}, base=ROOT / "scenes")


def test_a_method_means_what_it_means_on_the_command_line():
    """A sweep's method is the commands' --method (granular.scene.release_keys): fire is
    FIRE with the landing on a specimen consolidated by the paper's release, jacobi the
    paper's release as it stands; an unknown one is named."""
    from granular.errors import InputError
    base = CYCLIC.read_text()
    fire = parse_scene(scene_text(base, {"method": "fire"}, base=ROOT / "scenes")[0],
                       base=ROOT / "scenes").solver
    assert (fire.method, fire.landing, fire.prepare_with) == ("fire", True, "paper")
    jac = parse_scene(scene_text(base, {"method": "jacobi"}, base=ROOT / "scenes")[0],
                      base=ROOT / "scenes").solver
    assert (jac.method, jac.landing, jac.predictor) == ("jacobi", False, "none")
    with pytest.raises(InputError, match="method: unknown method 'newton'"):
        scene_text(base, {"method": "newton"}, base=ROOT / "scenes")


@pytest.mark.parametrize("body, message", [
    ('[grid]\nvoid_ratio_target = [0.2]\n', "unknown parameter 'void_ratio_target'"),
    ('[grid]\n', "[grid] is empty"),
    ('[grid]\nseed = []\n', "grid.seed: expected a non-empty list"),
    ('[grid]\nseed = [1]\n[[runs]]\nseed = 2\n', "one of the two"),
    ('[grid]\n"materials.nothing.kn" = [1.0]\n', "the base scene has no materials.nothing"),
    ('[grid]\ncsr = [-0.1]\n', "csr: expected a number between 0 and 10"),
    ('[grid]\nsolver = ["lammps"]\n', "unknown solver 'lammps'"),
    ('[grid]\nseed = [1, 1]\n', "two runs have the same parameters"),
])
def test_bad_sweeps_get_one_line_and_status_2(tmp_path, body, message):
    f = write_sweep(tmp_path, body)
    res = gemlab("sweep", f, "--out", tmp_path / "out", timeout=60)
    assert res.returncode == 2, res.stderr
    assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.stderr and not (tmp_path / "out").exists()


def test_a_scheduler_that_does_not_answer_is_named_within_seconds(tmp_path):
    f = write_sweep(tmp_path, '[set]\nn_discs = 30\n[grid]\nseed = [1]\n')
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    res = gemlab("sweep", f, "--out", tmp_path / "out", "--scheduler",
                 f"tcp://127.0.0.1:{port}", timeout=60)
    took = time.perf_counter() - t0
    assert res.returncode == 2 and "no Dask scheduler answers there" in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and took < 30, took
    assert not (tmp_path / "out").exists()  # nothing written for a sweep that did not run


TINY = """
[set]
n_discs = 40
method = "twolevel"
cycles = 2
"stages.1.until" = { ru = 0.9, double_amplitude = 0.05 }
[[runs]]
csr = 0.2
seed = 1
[[runs]]
csr = 0.35
seed = 1
[[runs]]
csr = 0.2
seed = 2
[[runs]]
csr = 0.35
seed = 2
[[runs]]
csr = 0.35
seed = 3
"solver.max_iter" = 300
"""


def _workers_with_a_run_open(pid, runs):
    """(process, run file) for the child processes of the sweep (its Dask workers) that
    have a run file open."""
    import psutil
    found = []
    for child in psutil.Process(pid).children(recursive=True):
        try:
            found += [(child, Path(f.path)) for f in child.open_files()
                      if Path(f.path).parent == runs and f.path.endswith(".h5")][:1]
        except psutil.Error:
            pass
    return found


@pytest.mark.slow
def test_sweep_on_a_local_cluster_survives_a_killed_worker_and_a_killed_sweep(tmp_path):
    f = write_sweep(tmp_path, TINY)
    out = tmp_path / "out"
    runs = out / "runs"
    cmd = [sys.executable, "-m", "gemlab", "sweep", str(f), "--out", str(out), "--workers",
           "2"]
    pr = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          start_new_session=True)
    # 1. a worker killed in the middle of a run: Dask gives the run to another worker,
    #    which goes on from its run file (a kill that comes after the run's end, which a
    #    short run can reach between the look and the kill, is not counted: try again)
    killed_run, deadline = None, time.monotonic() + 300
    while killed_run is None and pr.poll() is None and time.monotonic() < deadline:
        for w, h5 in _workers_with_a_run_open(pr.pid, runs):
            if _steps(h5) >= 8:
                import psutil
                try:
                    w.send_signal(signal.SIGKILL)
                    w.wait(timeout=30)
                except psutil.NoSuchProcess:  # it ended between the look and the kill
                    break
                if _status(h5) == "running":
                    killed_run = h5
                break
        time.sleep(0.2)
    assert killed_run is not None, "no worker was killed in the middle of a run"
    # 2. the whole sweep killed while runs are left
    while pr.poll() is None:
        done = [h for h in runs.glob("*.h5") if _status(h) in ("complete", "failed")]
        if len(done) >= 2:
            os.killpg(pr.pid, signal.SIGKILL)
            break
        time.sleep(0.2)
    pr.communicate()
    assert not (out / "results.csv").exists() or pr.returncode != -signal.SIGKILL
    finished = {h.name: (h.stat().st_ino, h.stat().st_mtime_ns) for h in runs.glob("*.h5")
                if _status(h) in ("complete", "failed")}
    # 3. started again: runs finished before are not touched, the others go on
    res = subprocess.run(cmd + ["--quiet"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 1, res.stderr  # one run fails (max_iter), by design
    assert "5 runs (4 complete, 1 failed)" in res.stdout, res.stdout
    for name, stamp in finished.items():
        h = runs / name
        assert (h.stat().st_ino, h.stat().st_mtime_ns) == stamp, name
    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == 5
    csv = pd.read_csv(out / "results.csv")
    assert list(csv["run_id"]) == list(table["run_id"])
    bad = table[table["status"] == "failed"]
    assert list(bad["run_id"]) == ["csr0.35_seed3_maxiter300"]
    assert "not converged after" in bad["reason"].iloc[0]
    # every complete run, the killed ones too, is the run made in one go
    sweep = load_sweep(f)
    for r in sweep.runs:
        rid = r.id
        if rid == "csr0.35_seed3_maxiter300":
            continue
        ref = tmp_path / f"ref_{rid}.h5"
        run(parse_scene(r.text, base=CYCLIC.parent), ref, progress=False, solver=r.solver)
        with open_run(runs / f"{rid}.h5") as a, open_run(ref) as b:
            assert a.status == "complete" and a.digest() == b.digest(), rid
    with open_run(killed_run) as rf:
        assert rf.host.get("resumes", 0) >= 1
    # 4. a third start has nothing left to do
    t0 = time.perf_counter()
    res = subprocess.run(cmd + ["--quiet"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 1 and "5 runs (4 complete, 1 failed)" in res.stdout
    assert pd.read_parquet(out / "results.parquet").equals(table)
    print(f"a sweep with nothing to run took {time.perf_counter() - t0:.1f} s")
    # 5. the curve from the finished sweep
    res = gemlab("report", out, "--out", tmp_path / "curve", timeout=300)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "curve" / "liquefaction_curve.png").stat().st_size > 10_000
    curve = pd.read_csv(tmp_path / "curve" / "curve.csv")
    onset = curve[curve["criterion"] == "N_onset"]
    assert set(onset["csr"].round(6)) == {0.2, 0.35} and (onset["runs"] == 2).all()
    ok = table[table["status"] == "complete"]
    for _, r in onset.iterrows():  # the curve's numbers are the runs' numbers
        g = ok[np.isclose(ok["csr_programme"], r["csr"])]
        n = np.where(g["N_onset"].isna(), g["programme_cycles"], g["N_onset"])
        assert r["N_median"] == pytest.approx(np.median(n))
        assert r["runouts"] == int(g["N_onset"].isna().sum())
    assert "csr0.35_seed3_maxiter300: failed" in (tmp_path / "curve" / "curve.md").read_text()


def _steps(h5):
    try:
        with open_run(h5) as rf:
            return rf.n_steps
    except Exception:  # being written, or not yet whole
        return 0


def _status(h5):
    try:
        with open_run(h5) as rf:
            return rf.status
    except Exception:  # being written, or not yet whole
        return "?"


@pytest.mark.slow
def test_the_same_sweep_runs_on_an_existing_cluster(tmp_path):
    """A scheduler and a worker started as a user starts them on a cluster (the dask
    command), and the sweep pointed at it with --scheduler: no change to the sweep."""
    import json
    f = write_sweep(tmp_path, '[set]\nn_discs = 30\ncycles = 1\n[grid]\nseed = [1, 2]\n')
    info = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen(dask + ["--scheduler-file", str(info), "--port", "0",
                                      "--dashboard-address", ":0"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
             str(info), "--nthreads", "1", "--nworkers", "2"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        res = gemlab("sweep", f, "--out", tmp_path / "out", "--scheduler", address,
                     "--quiet", timeout=600)
        assert res.returncode == 0, res.stderr
        assert "2 runs (2 complete)" in res.stdout
        table = pd.read_csv(tmp_path / "out" / "results.csv")
        assert list(table["param_seed"]) == [1, 2] and (table["status"] == "complete").all()
    finally:
        for p in procs[::-1]:
            p.terminate()
            p.wait(timeout=30)


def test_the_curve_counts_run_outs_and_failed_runs_as_it_says():
    """curve_table on a made-up results table: a run-out counts at its programme's cycles,
    a run that failed after its onset keeps it, one that failed before says nothing."""
    from gemlab.sweep_report import curve_table
    nan = float("nan")
    rows = [("complete", 0.5, 0.25, 0.25), ("complete", nan, nan, nan),
            ("failed", 2.0, nan, 2.0), ("failed", nan, nan, nan), ("complete", 1.5, 1.0, 1.0)]
    res = pd.DataFrame([{"solver": "gem", "status": s, "csr_programme": 0.2,
                         "programme_cycles": 15, "N_ru_0.9": ru, "N_da_5pct": da,
                         "N_onset": onset} for s, ru, da, onset in rows])
    t = curve_table(res).set_index("criterion")
    ru = t.loc["N_ru_0.9"]  # 0.5, 15 (run-out), 2.0 (failed after), 1.5
    assert (ru["runs"], ru["liquefied"], ru["runouts"]) == (4, 3, 1)
    assert ru["N_median"] == pytest.approx(1.75) and ru["N_max"] == 15
    assert not ru["median_is_runout"]
    da = t.loc["N_da_5pct"]  # 0.25, 15 (run-out), 1.0: the failed runs had not met it
    assert (da["runs"], da["runouts"], da["N_median"]) == (3, 1, 1.0)


def test_the_study_reads_each_cell_against_the_papers_figures(tmp_path):
    """gemlab report on a sweep that does not vary csr: per cell (the varied parameters but
    the seed) the median and range over seeds of each of the paper's figures; a seed that
    ran its programme without an onset counts as later than its last cycle."""
    from gemlab.study_report import study_report
    rows = []
    for n, tops, onsets in ((100, [1e-3, 3e-3, 5e-3], [2, 3, None]),
                            (200, [4e-3, 6e-3, 8e-3], [2, 2, 2])):
        for seed, (top, onset) in enumerate(zip(tops, onsets), 1):
            rows.append({"param_n_discs": n, "param_seed": seed, "status": "complete",
                         "programme_cycles": 4, "ru_0.9_cycle": onset, "top_dD": top,
                         "dD_20th": top / 10, "pmax_low": 5.0, "pmax_high": 30.0 + seed,
                         "pmax_over_50": 0, "top20_cycle1": seed,
                         "top_dD_at_large_strain": seed == 1})
    d = tmp_path / "sw"
    d.mkdir()
    pd.DataFrame(rows).to_csv(d / "results.csv", index=False)
    files = study_report(d)
    tab = pd.read_csv(files["table"]).set_index("param_n_discs")
    assert files["cells"] == 2 and list(tab["runs"]) == [3, 3]
    assert tab.loc[100, "top_dD_median"] == 3e-3 and tab.loc[200, "top_dD_min"] == 4e-3
    assert tab.loc[100, "ru_0.9_cycle_median"] == 3 and tab.loc[100, "ru_0.9_cycle_max"] == 5
    assert tab.loc[100, "top_dD_at_large_strain_share"] == pytest.approx(1 / 3)
    md = (d / "study.md").read_text()
    line100 = next(x for x in md.splitlines() if x.startswith("| n_discs 100"))
    line200 = next(x for x in md.splitlines() if x.startswith("| n_discs 200"))
    assert "3 [2, > 4]*" in line100 and "2 [2, 2] |" in line200  # the paper's cycle 3
    assert "3.000e-03 [1.000e-03, 5.000e-03]*" in line100           # holds 2.739e-3
    assert "6.000e-03 [4.000e-03, 8.000e-03] |" in line200          # does not
    assert (d / "study.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = gemlab("report", d, timeout=120)
    assert r.returncode == 0 and "over 2 cells" in r.stdout, r.stderr
