"""FIRE as a run uses it: the preparation by the paper's release (solver.prepare_with), a
run stopped and resumed, and the record's own columns."""
import numpy as np
import pytest

from conftest import UNDRAINED_BASE, full_disk_after_first_step, gemlab, shipped
from granular.runfile import open_run
from granular.scene import parse_scene

STAGE = ('[[stages]]\nkind = "undrained_shear"\np = 5e4\n'
         'cyclic = { increment = 1e3, amplitude = 4e3, cycles = 1 }\n')


def _text(solver=""):
    water = "[pore_water]\nbulk_modulus = 1e10\n"
    text = UNDRAINED_BASE.format(stages=STAGE, water=water, extra="")
    return text.replace("friction_deg = 80.0", "friction_deg = 25.0") + solver


def _run(scene_text, tmp_path, name):
    from conftest import run_steps
    from granular.start import initial_state
    scene = parse_scene(scene_text)
    st = initial_state(scene)
    return scene, st, run_steps(scene, st)


def test_prepare_with_paper_consolidates_exactly_as_the_jacobi_release(tmp_path):
    """The preparation stage under prepare_with = "paper" is the Jacobi release's, to the
    bit; the cyclic stage is FIRE's (restarts counted, landing on)."""
    from gem.solver import GEMSolver
    from granular.protocols import programme
    from granular.start import initial_state
    fire = parse_scene(_text('method = "fire"\nlanding = true\nprepare_with = "paper"\n'))
    jac = parse_scene(_text())
    a, b = initial_state(fire), initial_state(jac)
    sa, sb = GEMSolver(fire), GEMSolver(jac)
    for step_f, step_j in zip(programme(fire), programme(jac)):
        if step_f.stage > 0:
            break
        ra, rb = sa.solve_step_inplace(a, step_f), sb.solve_step_inplace(b, step_j)
        assert ra.iterations == rb.iterations and ra.fire_restarts == 0 and ra.landed == 0
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.pairs.ft[:a.pairs.n], b.pairs.ft[:b.pairs.n])
    r = sa.solve_step_inplace(a, step_f)
    assert r.fire_restarts > 0 and r.residual <= fire.solver.accuracy
    assert fire.solver.release == "fire, landing, preparation by the paper's release"


@pytest.mark.slow
def test_a_fire_run_stopped_and_resumed_is_the_uninterrupted_run(tmp_path):
    """FIRE keeps nothing from one loading step to the next, so a run stopped after a
    recorded step (here by a file-size limit, as a full disk stops it) and resumed is the
    uninterrupted run, bit for bit (content digest)."""
    import subprocess
    import sys
    text = shipped("undrained_cyclic_paper", {
        "specimen.n_discs": 50, "solver.method": "fire", "solver.landing": True,
        "solver.prepare_with": "paper"})
    f = tmp_path / "s.toml"
    f.write_text(text)
    ref = tmp_path / "ref.h5"
    small_disk = full_disk_after_first_step(parse_scene(text, path=f), ref)
    out = tmp_path / "cut.h5"
    res = subprocess.run([sys.executable, "-m", "gemlab", "run", str(f), "--out", str(out),
                          "--quiet"], preexec_fn=small_disk, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 1, res.stderr
    with open_run(out) as rf, open_run(ref) as r0:
        assert 1 <= rf.n_steps < r0.n_steps
    res = gemlab("run", f, "--out", out, "--quiet", "--resume")
    assert res.returncode == 0, res.stderr
    with open_run(out) as rf, open_run(ref) as r0:
        assert rf.digest() == r0.digest()
        cols = set(rf.steps.columns)
        assert {"fire_restarts", "fire_dt", "fire_capped", "landed"} <= cols
        assert rf.steps["fire_restarts"].sum() > 0


def test_jacobi_runs_record_no_fire_columns(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(_text())
    out = tmp_path / "j.h5"
    assert gemlab("run", f, "--out", out, "--quiet").returncode == 0
    with open_run(out) as rf:
        assert not {"fire_restarts", "fire_dt", "fire_capped", "landed"} & set(rf.steps.columns)
