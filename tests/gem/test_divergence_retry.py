"""The divergence guard: a loading step whose release diverges is started again from its
start with alpha lowered by a third (solver.divergence_retries), and a step that does not
diverge runs exactly as without the guard.

The diverging step is the suite's kt / kn = 0 case (comparisons.suite): with no
tangential stiffness the paper's alpha = 0.75 (and 0.6) diverges in the first
consolidation step, 0.5 converges (docs/comparison.md)."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from comparisons import suite as S
from gem.solver import Diverged, GEMSolver
from granular.errors import InputError, SolverError
from granular.protocols import programme
from granular.scene import load_scene, parse_scene
from granular.start import initial_state


def _first_step(tmp_path, name, **solver):
    case = {c.name: c for c in S.CASES}[name]
    sc = load_scene(S.write_case(case, tmp_path))
    sc = replace(sc, solver=replace(sc.solver, **solver))
    st = initial_state(sc)
    return GEMSolver(sc), st, next(iter(programme(sc)))


def test_a_diverging_step_is_started_again_at_a_lower_alpha(tmp_path):
    solver, st, step = _first_step(tmp_path, "kt_0", divergence_retries=0)
    with pytest.raises(Diverged, match="the release diverged"):
        solver.solve_step_inplace(st, step)
    assert issubclass(Diverged, SolverError)          # a typed stop, as before the guard

    solver, st, step = _first_step(tmp_path, "kt_0")   # the default: two retries
    stats = solver.solve_step_inplace(st, step)
    assert stats.retries == 1 and stats.alpha == pytest.approx(0.75 * 2 / 3)
    assert stats.residual <= 100.0 and stats.stress_error <= 25.0
    assert np.isfinite(st.x).all()
    # the retry began from the step's own start: the same as a run at alpha = 0.5
    solver, st2, step = _first_step(tmp_path, "kt_0", alpha=0.5, divergence_retries=0)
    s2 = solver.solve_step_inplace(st2, step)
    assert s2.iterations == stats.iterations
    np.testing.assert_array_equal(st2.x, st.x)
    np.testing.assert_array_equal(st2.pairs.acc[:st2.pairs.n], st.pairs.acc[:st.pairs.n])


def test_a_step_that_does_not_diverge_is_the_same_with_or_without_the_guard(tmp_path):
    runs = []
    for retries in (0, 2):
        solver, st, step = _first_step(tmp_path, "base", divergence_retries=retries)
        stats = solver.solve_step_inplace(st, step)
        assert stats.retries == 0
        runs.append((stats.iterations, st.x.copy(), st.pairs.ft[:st.pairs.n].copy()))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    np.testing.assert_array_equal(runs[0][2], runs[1][2])


@pytest.mark.parametrize("value", ["-1", "11", "1.5", '"two"'])
def test_bad_retry_counts_are_named(value):
    paper = Path(__file__).resolve().parents[2] / "scenes" / "isotropic_paper.toml"
    text = paper.read_text().replace("[solver]\n", f"[solver]\ndivergence_retries = {value}\n")
    assert f"divergence_retries = {value}" in text
    with pytest.raises(InputError, match="divergence_retries"):
        parse_scene(text, base=paper.parent)
