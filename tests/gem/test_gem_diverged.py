"""A release that diverges (alpha far above its stable range) stops with a SolverError that
names the step, the grain and the overlap; it never reaches the pair-list rebuild with
exploded positions (which failed with a ValueError of numpy before)."""
from dataclasses import replace
from pathlib import Path

import pytest

from gem.solver import GEMSolver
from granular.errors import SolverError
from granular.protocols import programme
from granular.scene import parse_scene
from granular.state import initial_state

ROOT = Path(__file__).resolve().parents[2]


def test_a_diverging_release_stops_with_a_solver_error():
    text = (ROOT / "scenes" / "isotropic_paper.toml").read_text().replace(
        "n_discs = 400 ", "n_discs = 24 ")
    scene = parse_scene(text)
    scene = replace(scene, solver=replace(scene.solver, alpha=4.0, max_iter=200_000))
    st = initial_state(scene)
    with pytest.raises(SolverError, match="diverged.*smaller radius"):
        GEMSolver(scene).solve_step_inplace(st, next(iter(programme(scene))))
