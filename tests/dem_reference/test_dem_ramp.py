"""The DEM applies a strain step's whole increment, for every ramp length and check
interval (issue 21, the lost ramp move): the walls' log strain after the step equals the
scene's increment to round-off, and equals the strain the record says.

Before the mend, a step that converged at the check falling on the ramp's last time step
dropped that step's move: 199/200 of the increment with the defaults (ramp_steps = 200,
check_every = 100), nothing at all with ramp_steps = check_every = 1 on a packing that
starts in equilibrium.
"""
import copy

import numpy as np
import pytest

from conftest import make
from dem_reference.solver import DEMSolver
from granular.protocols import programme

R, N_SIDE, OVERLAP = 0.5, 3, 1e-4
DEX, DEY = 1e-5, 2e-5


def lattice(ramp, check, tol):
    """A square lattice of equal discs in walls, every contact overlapped alike, so that
    it starts in equilibrium; one strain-controlled step of (DEX, DEY)."""
    d = 2 * R - OVERLAP
    x = [[R - OVERLAP + i * d, R - OVERLAP + j * d] for j in range(N_SIDE)
         for i in range(N_SIDE)]
    L = (N_SIDE - 1) * d + 2 * (R - OVERLAP)
    stage = f'[[stages]]\nkind = "strain"\nd_eps_x = {DEX}\nd_eps_y = {DEY}\nsteps = 1\n'
    return make(stage, x, np.full(N_SIDE ** 2, R), box=(0.0, L, 0.0, L), phi=30.0,
                phi_w=30.0, solver="accuracy = 1e-3",
                extra=f"density = 2.53\n[dem]\nramp_steps = {ramp}\ncheck_every = {check}\n"
                      f"unbalanced_tol = {tol[0]}\nkinetic_tol = {tol[1]}\n")


# loose: the step converges at the first check the ramp allows (the one that fell on its
# last time step lost that step's move); tight: it runs on well past the ramp
@pytest.mark.parametrize("tol", [(10.0, 1e6), (1e-3, 1e-6)], ids=["loose", "tight"])
@pytest.mark.parametrize("ramp", [1, 2, 3, 7, 200])
@pytest.mark.parametrize("check", [1, 2, 3, 7, 100])
def test_the_whole_increment_reaches_the_walls(ramp, check, tol):
    scene, st = lattice(ramp, check, tol)
    d = scene.settings_of("dem")
    assert d.ramp_steps == ramp and d.check_every == check
    c = copy.deepcopy(st)
    w0 = c.wall_pos.copy()
    eps0 = c.eps.copy()
    step = next(iter(programme(scene)))
    DEMSolver(scene, c).solve_step_inplace(c, step)
    w = c.wall_pos
    ex = np.log((w0[1] - w0[0]) / (w[1] - w[0]))  # compression positive, log strain
    ey = np.log((w0[3] - w0[2]) / (w[3] - w[2]))
    # round-off: wall positions near 3 cm carry a rounding of about 3e-11 of an increment
    # each move, so up to 200 moves stay below 1e-7 of it; the lost move is 1/ramp of it
    assert abs(ex - DEX) <= 1e-7 * DEX, (ex, DEX)
    assert abs(ey - DEY) <= 1e-7 * DEY, (ey, DEY)
    # the record's strain is the strain applied
    np.testing.assert_allclose(c.eps[:2] - eps0[:2], [ex, ey], rtol=1e-7)
