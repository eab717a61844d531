"""`gemlab compare` end to end on a tiny instance: every section's table, the Markdown and
HTML report, and the HTML page rendered in headless Chromium with every figure loaded."""
import re
import shutil
import subprocess
from pathlib import Path

import pandas as pd
import pytest

from conftest import gemlab
from gemlab.compare import Plan, run_compare

ROOT = Path(__file__).resolve().parents[2]
TINY = Plan(discs=24, cycles=1, sweep_steps=3, gem_sweep=((300.0, 0.75), (30.0, 0.75)),
            dem_sweep=((0.1, "local", 1e-2), (0.1, "local", 1e-3)), suite=("base",),
            scans=("base",), gem_alphas=(0.75, 4.0), dem_factors=(0.1, 0.9), quick=True)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp")
    res = run_compare(out, TINY, scene_path=ROOT / "scenes" / "undrained_cyclic_paper.toml",
                      progress=False)
    return out, res


@pytest.mark.slow
def test_every_section_writes_its_table(report):
    out, res = report
    for f in ("cyclic_steps.csv", "cyclic_summary.csv", "cyclic_differences.csv",
              "directions_grains.csv", "directions_summary.csv", "error_vs_time.csv",
              "time_to_accuracy.csv", "suite.csv", "report.md", "report.html",
              "headline.json"):
        assert (out / f).stat().st_size > 0, f
    d = pd.read_csv(out / "directions_summary.csv")
    assert set(d["comparison"]) >= {"trial: GEM vs DEM", "GEM vs DEM"}
    assert d["state"].nunique() == 3                     # isotropic, mid-way, before onset
    ok = d[d["comparison"] == "GEM vs DEM"]
    assert ((ok["median_deg"] >= 0) & (ok["median_deg"] <= 180)).all()
    # shear strain counted from the consolidated state every cyclic run starts from
    from granular.runfile import open_run
    with open_run(out / "runs" / "base_gem.h5") as rf:
        g_base = float(rf.steps["gamma"].iloc[-1])
    cyc = pd.read_csv(out / "cyclic_steps.csv")
    for solver in ("gem", "dem"):
        with open_run(out / "runs" / f"undrained_{solver}.h5") as rf:
            g1 = float(rf.steps["gamma"].iloc[0])
        first = cyc[(cyc["mode"] == "undrained") & (cyc["solver"] == solver)].iloc[0]
        assert first["gamma"] == pytest.approx(g1 - g_base, rel=1e-9, abs=1e-15)
    # undrained cyclic simple shear in the cell: GEM and the DEM from GEM's consolidated
    # cell, pymunk refused in one line naming why
    cs = pd.read_csv(out / "cyclic_summary.csv").set_index(["mode", "solver"])
    for solver in ("gem", "dem"):
        assert cs.loc[("simple_shear", solver), "steps"] == 40 * TINY.cycles
        with open_run(out / "runs" / f"simple_shear_{solver}.h5") as rf:
            assert rf.scene_text.count("periodic_cell") == 1 and rf.steps["gamma_xy"].size
    assert "walls only" in cs.loc[("simple_shear", "pymunk"), "reason"]
    assert (out / "fig_cyclic_simple_shear.png").stat().st_size > 0
    sw = pd.read_csv(out / "error_vs_time.csv")
    assert set(sw["solver"]) == {"gem", "dem"} and sw["reference"].sum() == 2
    ref = sw[sw["reference"]]
    assert (ref["stress_error"] == 0).all()              # the reference against itself
    s = pd.read_csv(out / "suite.csv")
    assert set(s["solver"]) == {"gem", "dem", "pymunk"}
    # pymunk is a reference: it has no pass/fail verdict
    assert s[s["solver"] == "pymunk"]["verdict"].str.startswith("reference").all()
    assert not s[s["solver"] != "pymunk"]["verdict"].str.startswith("FAIL").any()
    # the scans start at the scene's own values (alpha 0.75, dt 0.1 of the critical step),
    # which converge, and go upwards: the DEM's finds its boundary below a far larger value;
    # GEM's release here is FIRE (the default), which carries alpha = 4 as well (its step
    # dt adapts and restarts where the power turns; the paper's release fails there,
    # docs/comparison.md), so its scan ends at the largest value tried
    g = s[s["solver"] == "gem"].iloc[0]
    d = s[s["solver"] == "dem"].iloc[0]
    assert TINY.method == "fire"
    assert g["largest_stable_alpha"] == 4.0 and pd.isna(g["first_unstable_alpha"])
    assert d["largest_stable_dt_factor"] == 0.1 and d["first_unstable_dt_factor"] == 0.9


@pytest.mark.slow
def test_the_report_opens_with_a_verdict_and_the_headline_table(report):
    out, _ = report
    md = (out / "report.md").read_text()
    heads = re.findall(r"(?m)^## (.*)$", md)
    assert heads[:2] == ["Verdict", "Headline numbers"]
    assert "rigid-contact reference" in md
    for png in re.findall(r"\]\((fig_[a-z_]+\.png)\)", md):
        assert (out / png).stat().st_size > 10_000


@pytest.mark.slow
def test_the_html_page_loads_every_figure_in_chromium(report):
    out, _ = report
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("no chromium on this machine (Debian: apt-get install chromium); "
                    ".ci/run installs it")
    page = out / "report.html"
    n_img = page.read_text().count("<img ")
    assert n_img >= 5
    r = subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu",
                        "--virtual-time-budget=10000", "--dump-dom", page.as_uri()],
                       capture_output=True, text=True, timeout=120)
    m = re.search(r"figures loaded: (\d+) of (\d+)", r.stdout)
    assert m, r.stdout[-500:] + r.stderr[-500:]
    assert int(m.group(1)) == int(m.group(2)) == n_img


def test_bad_arguments_exit_2_with_one_line(tmp_path):
    r = gemlab("compare", "--discs", "3", "--out", str(tmp_path / "c"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--discs" in r.stderr
    r = gemlab("compare", "--scene", str(tmp_path / "none.toml"), "--out", str(tmp_path / "c"))
    assert r.returncode == 2 and "scene not found" in r.stderr
    assert not (tmp_path / "c").exists()
    r = gemlab("compare", "--scene", str(ROOT / "scenes" / "isotropic_paper.toml"),
               "--out", str(tmp_path / "c"))
    assert r.returncode == 2 and "undrained" in r.stderr
    assert not (tmp_path / "c").exists()
    h = gemlab("compare", "--help")
    assert h.returncode == 0 and "example" in h.stdout


@pytest.mark.slow
def test_the_report_is_written_again_from_the_results_alone(report):
    out, _ = report
    (out / "report.md").unlink()
    r = gemlab("compare", "--report-only", "--out", str(out))
    assert r.returncode == 0, r.stderr
    md = (out / "report.md").read_text()
    assert "## Verdict" in md and "largest unbalanced ratio" in md
    acc = pd.read_csv(out / "accuracy.csv")
    # GEM stops at max |F| <= a = 100 dyn on every step; the evaluator finds it again
    assert (acc[acc["solver"] == "gem"]["max_residual"] <= 100.0 + 1e-6).all()
    r = gemlab("compare", "--report-only", "--out", str(out / "nothing"))
    assert r.returncode == 2 and "results.pkl" in r.stderr


def test_the_comparison_scenes_carry_the_papers_material_and_programme(tmp_path):
    """The small twin of the end-to-end report above: every scene the comparison runs
    (consolidation, the two cyclic modes, the error-against-time problem) holds the paper
    scene's materials, body force and stopping test, and its own stage and specimen."""
    from gemlab.compare import Scenes
    from granular.scene import load_scene
    paper = load_scene(ROOT / "scenes" / "undrained_cyclic_paper.toml")
    sc = Scenes(paper, TINY, tmp_path)
    run = tmp_path / "base.h5"
    scenes = {"base": sc.parse(sc.base(), "base"),
              "undrained": sc.parse(sc.text("u", sc.from_run(run), sc.cyclic_stage(
                  "undrained_shear"), water=True), "u"),
              "cv": sc.parse(sc.text("c", sc.from_run(run, 3), sc.cyclic_stage(
                  "constant_volume_shear")), "c"),
              "sweep": sc.parse(sc.text("s", sc.from_run(run), sc.cyclic_stage(
                  "undrained_shear", steps=3), water=True, solver={"accuracy": 30.0},
                  dem={"safety": 0.1}), "s")}
    for name, s in scenes.items():
        assert s.materials == paper.materials, name
        assert s.body_force == paper.body_force, name
        assert s.solver.stress_tol == paper.solver.stress_tol, name
    assert scenes["base"].specimen.n_discs == TINY.discs
    assert scenes["base"].stages[0].values["pressures"] == paper.stages[0].values["pressures"]
    u = scenes["undrained"]
    assert u.pore_water == paper.pore_water and u.specimen.from_run == run.resolve()
    assert u.stages[0].values["cyclic"]["cycles"] == TINY.cycles
    assert scenes["cv"].pore_water is None and scenes["cv"].specimen.from_step == 3
    cell = sc.parse(sc.base("periodic_cell"), "base_cell")
    ss = sc.parse(sc.text("css", sc.from_run(run), sc.cyclic_stage("simple_shear"),
                          water=True, boundary="periodic_cell"), "css")
    for s in (cell, ss):
        assert s.boundary.kind == "periodic_cell" and s.body_force is None
        assert s.materials == paper.materials and s.solver.stress_tol == paper.solver.stress_tol
    v = ss.stages[0].values
    assert (v["normal"], v["sigma_n"]) == ("undrained", sc.sigma0)
    assert v["cyclic"] == u.stages[0].values["cyclic"]  # the same targets, for tau
    sw = scenes["sweep"]
    assert len(sw.stages[0].values["q"]) == 3 and sw.solver.accuracy == 30.0
    assert sw.settings_of("dem").safety == 0.1


def test_the_comparison_runs_the_release_it_is_asked_for(tmp_path):
    """`gemlab compare` (default --method fire): the comparison's scenes run FIRE with the
    landing on a specimen consolidated by the paper's release (as `gemlab paper`), and the
    suite's cases, which are preparation stages, FIRE throughout; --method jacobi is the
    paper's release everywhere."""
    from dataclasses import replace

    from comparisons import suite as S
    from gemlab.compare import Scenes
    from granular.scene import load_scene
    paper = load_scene(ROOT / "scenes" / "undrained_cyclic_paper.toml")
    assert Plan().method == TINY.method == "fire"
    sc = Scenes(paper, TINY, tmp_path)
    base = sc.parse(sc.base(), "base")
    assert (base.solver.method, base.solver.landing, base.solver.prepare_with) == \
        ("fire", True, "paper")
    jacobi = replace(TINY, method="jacobi")
    jac = Scenes(paper, jacobi, tmp_path).parse(Scenes(paper, jacobi, tmp_path).base(), "j")
    assert (jac.solver.method, jac.solver.landing) == ("jacobi", False)
    kt0 = [c for c in S.CASES if c.name == "kt_0"][0]
    case = load_scene(S.write_case(kt0, tmp_path, method="fire"))
    assert (case.solver.method, case.solver.landing, case.solver.prepare_with) == \
        ("fire", True, "method")
    assert load_scene(S.write_case(kt0, tmp_path / "d")).solver.method == "jacobi"


def test_a_stop_listed_for_gem_is_the_papers_release():
    """The suite's listed stops for "gem" are the Jacobi release's (kn / sigma_0 = 1e6: it
    carries the mechanism at |F| / kn an iteration); FIRE with the landing converges there
    (docs/results.md), so under --method fire GEM is listed to stop nowhere, and a case
    converging is a pass, not "converged but expected to stop"."""
    from comparisons import suite as S
    stiff = [c for c in S.CASES if c.name == "kn_1e6"][0]
    assert S.expected_stop(stiff, "gem") and S.expected_stop(stiff, "gem", "jacobi")
    assert S.expected_stop(stiff, "gem", "fire") == ""
    undrained = [c for c in S.CASES if c.name == "kw_1e14"][0]
    assert S.expected_stop(undrained, "pymunk", "fire")  # other solvers' stops stay
