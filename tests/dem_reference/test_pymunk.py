"""pymunk as a qualitative reference: the wrapper's forces, units and refusals on a few discs."""
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import gemlab, make, shipped

ROOT = Path(__file__).resolve().parents[2]
HOLD = "[[stages]]\nkind = \"strain\"\nd_eps_x = 0.0\nd_eps_y = 0.0\nsteps = 1\n"


def _pm(x, r, box, stages=HOLD, **kw):
    from dem_reference.pymunk_solver import PymunkSolver
    s, st = make(stages, x, r, box=box, extra="density = 2.53\n", solver='name = "pymunk"',
                 **kw)
    return s, st, PymunkSolver(s, st)


def test_a_disc_resting_on_the_floor_carries_its_weight():
    from granular.analysis import boundary_forces
    from granular.protocols import programme
    s, st, sol = _pm([[2.0, 0.55]], [0.5], (0.0, 4.0, 0.0, 4.0), weight=1.5e3)
    stats = sol.solve_step_inplace(st, next(iter(programme(s))))
    weight = 1.5e3 * math.pi * 0.25
    p = st.pairs
    act = p.active()
    assert len(act) == 1 and p.j[act[0]] == 1 + 2             # on the bottom wall
    assert p.fn[act[0]] == pytest.approx(weight, rel=1e-3)     # pymunk's impulse / dt
    assert boundary_forces(st)[2] == pytest.approx(weight, rel=1e-3)
    assert stats.residual < 1e-3 * weight
    # Chipmunk resolves overlaps slowly (bias: the fraction left after one second), so
    # at the quasi-static end the overlap is still above the slop; a second later it is not
    assert 0.5 - st.x[0, 1] < 1e-3
    for _ in range(int(1.0 / sol.settings.dt)):
        sol.space.step(sol.settings.dt)
    assert 0.5 - sol.bodies[0].position.y <= 1.5 * sol.settings.slop


def test_a_stack_of_two_discs_passes_the_upper_weight_down():
    from granular.protocols import programme
    s, st, sol = _pm([[2.0, 0.55], [2.0, 1.56]], [0.5, 0.5], (1.5, 2.5, 0.0, 6.0), weight=1.5e3)
    sol.solve_step_inplace(st, next(iter(programme(s))))
    weight = 1.5e3 * math.pi * 0.25
    p = st.pairs
    fn = {(int(p.i[c]), int(p.j[c])): p.fn[c] for c in p.active()}
    assert fn[(0, 1)] == pytest.approx(weight, rel=2e-3)
    assert fn[(0, 2 + 2)] == pytest.approx(2 * weight, rel=2e-3)


def test_friction_of_each_contact_class_is_the_scenes():
    s, st, sol = _pm([[2.0, 2.0]], [0.5], (0.0, 4.0, 0.0, 4.0), phi=25.0, phi_w=10.0)
    from granular.contact.law import law_table
    sol._build(st)
    sol._set_friction(law_table(s))
    disc, wall = sol.discs[0].friction, sol.wall_shapes[0].friction
    assert disc * disc == pytest.approx(math.tan(math.radians(25.0)))
    assert disc * wall == pytest.approx(math.tan(math.radians(10.0)))


def test_pymunk_consolidation_meets_every_target_and_contact_stress_agrees(tmp_path):
    text = shipped("isotropic_paper", {"specimen.n_discs": 30})
    f = tmp_path / "s.toml"
    f.write_text(text)
    out = tmp_path / "pm.h5"
    res = gemlab("run", str(f), "--solver", "pymunk", "--out", str(out), "--quiet")
    assert res.returncode == 0, res.stderr
    assert_consolidated(out, 30)


def assert_consolidated(out, discs):
    """The pymunk run file `out` of the shipped isotropic scene meets its five targets
    within stress_tol, at rest, and its contacts carry the wall stress."""
    from granular.runfile import open_run
    with open_run(out) as rf:
        st = rf.steps
        assert rf.attrs["solver"] == "pymunk" and rf.static["r"].shape == (discs,)
        np.testing.assert_allclose(st["p"], [1.875e4, 3.75e4, 7.5e4, 1.125e5, 1.5e5], atol=25.0)
        # pymunk's impulses averaged over the contacts (Love-Weber) give the wall stress
        pc = 0.5 * (st["sigma_c_xx"] + st["sigma_c_yy"] + st["sigma_b_xx"] + st["sigma_b_yy"])
        np.testing.assert_allclose(pc, st["p"], rtol=0.01)
        assert (st["mean_speed"] <= 1e-3).all()


def test_pymunk_refuses_an_undrained_stage(tmp_path):
    f = tmp_path / "u.toml"
    f.write_text((ROOT / "scenes" / "undrained_cyclic_paper.toml").read_text())
    res = gemlab("run", str(f), "--solver", "pymunk", "--out", str(tmp_path / "o.h5"),
                 "--quiet", timeout=300)
    assert res.returncode == 2 and "constant_volume_shear" in res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "o.h5").exists()


def test_pymunk_constant_volume_cycle_and_its_report(tmp_path):
    """The cyclic test's Kw -> infinity limit with pymunk on a small packing: volume held,
    q reached at every step, and `gemlab report` reads the run as it reads GEM's."""
    from granular.runfile import open_run
    text = shipped("undrained_cyclic_paper", {
        "specimen.n_discs": 30, "stages.-1.kind": "constant_volume_shear", "stages.-1.p": None,
        "stages.-1.cyclic.amplitude": 5e3, "stages.-1.cyclic.cycles": 1, "pore_water": None})
    f = tmp_path / "cv.toml"
    f.write_text(text)
    out = tmp_path / "cv.h5"
    res = gemlab("run", str(f), "--solver", "pymunk", "--out", str(out), "--quiet")
    assert res.returncode == 0, res.stderr
    with open_run(out) as rf:
        st = rf.steps[rf.steps["stage"] == 1]
        assert len(st) == 8
        np.testing.assert_allclose(st["eps_v"], st["eps_v"].iloc[0], atol=1e-12)
        q = [2.5e3, 5e3, 2.5e3, 0.0, -2.5e3, -5e3, -2.5e3, 0.0]
        np.testing.assert_allclose(st["q"], q, atol=25.0)
    res = gemlab("report", str(out), "--out", str(tmp_path / "rep"), timeout=300)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "rep" / "fig6_stress_path.png").exists()


@pytest.mark.slow
def test_pymunk_consolidates_the_shipped_scene_at_its_own_size(tmp_path):
    """The README's example, `gemlab run scenes/isotropic_paper.toml --solver pymunk`, at
    the scene's 400 discs: with the raw impulses as the walls' forces it never reached the
    first target in 200,000 time steps (issue 21); averaged over force_window steps, every
    target is met and the contacts carry the wall stress."""
    out = tmp_path / "pm.h5"
    res = gemlab("run", str(ROOT / "scenes" / "isotropic_paper.toml"), "--solver", "pymunk",
                 "--out", str(out), "--quiet", timeout=1800)
    assert res.returncode == 0, res.stderr
    assert_consolidated(out, 400)
