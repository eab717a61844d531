"""Makes four_cycle_state.npz: a liquefied state on which the paper's Jacobi release
(alpha = 0.75) locks into an exact limit cycle of period 4 (max |F| 4.4e3 to 6.6e3 dyn at
grain 17, repeating every 4 iterations; contact 17-191 opening and closing), which the
two-cycle test (`back` < CYCLE_RATIO) does not see.

Provenance: scene four_cycle_scene.toml (undrained_cyclic_paper.toml with seed 2), loading
steps 1-73 solved with the default settings, then step 74 (cyclic step 69) run for 300,000
iterations with solver.cycle_guard = false (gemlab 0.1.0, 2026-12-13). The state stored is
the one after those iterations, with the target of step 74. About 4 minutes; run from the
repository root:

    python tests/data/make_four_cycle_state.py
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
STEP = 74


def main():
    scene = load_scene(HERE / "four_cycle_scene.toml")
    st = initial_state(scene)
    steps = list(programme(scene))
    solver = GEMSolver(scene)
    for step in steps[:STEP - 1]:
        solver.solve_step_inplace(st, step)
    pure = replace(scene, solver=replace(scene.solver, max_iter=300_000, cycle_guard=False))
    stuck = GEMSolver(pure)
    stuck._law_key = solver._law_key      # the same law as in the run: no reset
    try:
        stuck.solve_step_inplace(st, steps[STEP - 1])
    except ConvergenceError as e:
        print(e)
    p = st.pairs
    step = steps[STEP - 1]
    np.savez_compressed(HERE / "four_cycle_state.npz", x=st.x, w=st.w, r=st.r,
                        wall_pos=st.wall_pos, i=p.i[:p.n], j=p.j[:p.n], ft=p.ft[:p.n],
                        water=st.water, eps=st.eps, M=step.M, stress_mode=step.stress_mode,
                        target=step.target)


if __name__ == "__main__":
    main()
