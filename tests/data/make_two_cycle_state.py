"""Makes two_cycle_state.npz: a state on which the paper's Jacobi release (alpha = 0.75)
locks into a two-cycle (max |F| about 8.9e3 dyn for ever, grains 134 and 233 chattering).

Provenance: scene two_cycle_scene.toml (isotropic_paper.toml with preparation friction 25
deg and seed 3), step 1 solved to equilibrium (default settings), then step 2 run for
600,000 iterations with solver.cycle_guard = false (gemlab 0.1.0, 2026-12-13). The state stored is the one after
those iterations. Run from the repository root:

    python tests/data/make_two_cycle_state.py
"""
from dataclasses import replace
from pathlib import Path

import numpy as np

from gem.solver import GEMSolver
from granular.errors import ConvergenceError
from granular.protocols import programme
from granular.scene import load_scene
from granular.start import initial_state

HERE = Path(__file__).parent


def main():
    scene = load_scene(HERE / "two_cycle_scene.toml")
    st = initial_state(scene)
    steps = list(programme(scene))
    GEMSolver(scene).solve_step_inplace(st, steps[0])
    pure = replace(scene, solver=replace(scene.solver, max_iter=600_000, cycle_guard=False))
    solver = GEMSolver(pure)
    try:
        solver.solve_step_inplace(st, steps[1])
    except ConvergenceError as e:
        print(e)
    p = st.pairs
    np.savez_compressed(HERE / "two_cycle_state.npz", x=st.x, w=st.w, r=st.r,
                        wall_pos=st.wall_pos, i=p.i[:p.n], j=p.j[:p.n], ft=p.ft[:p.n])


if __name__ == "__main__":
    main()
