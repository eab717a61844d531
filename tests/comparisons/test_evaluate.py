"""The shared evaluator agrees with each solver's own convergence report (issue 5, item 6),
recomputing every force from the recorded positions and tangential history."""
from pathlib import Path

import pytest

from comparisons.evaluate import evaluate_run
from granular.runfile import open_run
from conftest import gemlab, shipped

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("eval")
    text = shipped("isotropic_paper", {"specimen.n_discs": 40})
    f = tmp / "s.toml"
    f.write_text(text)
    out = {}
    for solver in ("gem", "dem"):
        out[solver] = tmp / f"{solver}.h5"
        res = gemlab("run", str(f), "--solver", solver, "--out", str(out[solver]), "--quiet")
        assert res.returncode == 0, res.stderr
    return out


def test_the_evaluator_finds_gem_s_own_residual(runs):
    with open_run(runs["gem"]) as rf:
        own = rf.steps
    for k in range(len(own)):
        ev = evaluate_run(runs["gem"], k)
        assert ev["residual"] == pytest.approx(float(own["residual"].iloc[k]), rel=1e-9)
        assert ev["residual"] <= 100.0                          # a = 100 dyn
        assert abs(ev["wall_balance_x"]) < 1e-2 and abs(ev["wall_balance_y"]) < 1e-2


def test_the_evaluator_finds_the_dem_s_own_unbalanced_ratio(runs):
    with open_run(runs["dem"]) as rf:
        own = rf.steps
    for k in range(len(own)):
        ev = evaluate_run(runs["dem"], k)
        assert ev["unbalanced_ratio"] == pytest.approx(float(own["unbalanced_ratio"].iloc[k]),
                                                       rel=1e-6)
        assert ev["unbalanced_ratio"] <= 1e-3
    assert ev["solver_kind"] == "dem"
