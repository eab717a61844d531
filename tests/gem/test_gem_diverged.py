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
from granular.start import initial_state

from conftest import shipped

ROOT = Path(__file__).resolve().parents[2]


def test_a_diverging_release_stops_with_a_solver_error():
    text = shipped("isotropic_paper", {"specimen.n_discs": 24})
    scene = parse_scene(text)
    scene = replace(scene, solver=replace(scene.solver, alpha=4.0, max_iter=200_000))
    st = initial_state(scene)
    with pytest.raises(SolverError, match="diverged.*smaller radius"):
        GEMSolver(scene).solve_step_inplace(st, next(iter(programme(scene))))


def test_the_divergence_message_says_what_was_measured():
    """At alpha far above its range the message advises a lower alpha; at a load whose
    equilibrium needs overlaps of 2 sigma / kn = 2.0 radii (sigma = kn = 1e8: beyond any
    equilibrium, OVERLAP_MAX = 0.5) it says the load is beyond the stiffness instead."""
    text = shipped("isotropic_paper", {"specimen.n_discs": 24})
    scene = parse_scene(text)
    scene = replace(scene, solver=replace(scene.solver, alpha=4.0, max_iter=200_000,
                                          divergence_retries=0))
    with pytest.raises(SolverError, match="lower solver.alpha") as e:
        GEMSolver(scene).solve_step_inplace(initial_state(scene), next(iter(programme(scene))))
    assert "beyond the stiffness" not in str(e.value)
    heavy = parse_scene(shipped("isotropic_paper", {
        "specimen.n_discs": 24, "stages.0.pressures": [1e8, 3.75e4, 7.5e4, 1.125e5, 1.5e5]}))
    heavy = replace(heavy, solver=replace(heavy.solver, max_iter=200_000,
                                          divergence_retries=0))
    with pytest.raises(SolverError, match=r"beyond the stiffness.*2 sigma / kn = 2 of a "
                                          r"radius.*raise kn or lower the load"):
        GEMSolver(heavy).solve_step_inplace(initial_state(heavy), next(iter(programme(heavy))))
