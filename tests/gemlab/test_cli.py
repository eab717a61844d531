"""The gemlab command end to end: run, info, check, pack; exit statuses; what is left behind."""
import subprocess
import sys
from pathlib import Path

import pytest

from granular.runfile import open_run
from conftest import gemlab, gemlab_here, shipped

ROOT = Path(__file__).resolve().parents[2]
PAPER = (ROOT / "scenes" / "isotropic_paper.toml").read_text()


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    scene = d / "small.toml"
    scene.write_text(shipped("isotropic_paper", {"specimen.n_discs": 40}))
    out = d / "small.h5"
    res = gemlab("run", scene, "--out", out, "--quiet")
    return scene, out, res


def test_run_writes_a_complete_run_file(small):
    scene, out, res = small
    assert res.returncode == 0, res.stderr
    with open_run(out) as rf:
        assert rf.status == "complete"
        assert rf.n_steps == 5
        st = rf.steps
        assert (st["residual"] <= 100.0).all()
        assert (st["stress_error"] <= 25.0).all()
        assert abs(st["p"].iloc[-1] - 1.5e5) <= 25.0
        assert "isotropic_paper" in rf.scene_text
        last = rf.step(-1)
        assert last["grains"]["x"].shape == (40, 2)
        assert "w" in last["grains"]                       # kt > 0: rotations stored
        assert set(last["contacts"]) >= {"i", "j", "fn", "ft"}
        assert last["walls"]["position"].shape == (4,)


def test_run_with_the_accelerated_release(small, tmp_path):
    """--method twolevel: the run file's scene text and solver say so, every step meets the
    same stopping test, and the steps record their corrections."""
    scene, _, _ = small
    out = tmp_path / "tl.h5"
    res = gemlab("run", scene, "--out", out, "--quiet", "--method", "twolevel")
    assert res.returncode == 0, res.stderr
    with open_run(out) as rf:
        assert rf.status == "complete" and rf.n_steps == 5
        assert 'method = "twolevel"' in rf.scene_text
        st = rf.steps
        assert (st["residual"] <= 100.0).all() and (st["stress_error"] <= 25.0).all()
        assert st["corrections_tried"].sum() >= 1
        assert (st["corrections"] <= st["corrections_tried"]).all()


def test_info_and_check(small):
    scene, out, _ = small
    res = gemlab("info", out)
    assert res.returncode == 0 and "status: complete" in res.stdout
    out_text = res.stdout
    assert "progress: 5 steps recorded, 5 loading steps done of 5 (100%)" in out_text
    for dep in ("gemlab 0.1.0", "numpy ", "numba ", "h5py ", "scipy ", "python "):
        assert dep in out_text
    assert "content digest: sha256:" in out_text and "hostname" in out_text
    assert 'name = "isotropic_paper"' in out_text          # the scene text itself
    res = gemlab("check", scene)
    assert res.returncode == 0 and "40 discs" in res.stdout


def test_info_says_interrupted_at_step_k_and_failed_with_the_reason(small, tmp_path):
    """A run file cut short (its writer never finished) and a failed one, made with the
    writer directly: info names the step reached and the reason."""
    import numpy as np
    from granular.runfile import RunWriter
    for status in ("running", "failed"):
        f = tmp_path / f"{status}.h5"
        w = RunWriter(f, scene_text="x = 1", attrs={"solver": "gem-jacobi", "total_steps": 9},
                      n_grains=1, scalar_fields={"loading_step": np.int64}, grain_fields={},
                      contact_fields={}, wall_fields={}, static={})
        for k in range(3):
            w.append_step(scalars={"loading_step": k + 1}, grains={}, contacts={}, walls={})
        if status == "failed":
            w.finish("failed", "loading step 4: not converged after 12 iterations")
        w.close()
        res = gemlab("info", f)
        assert res.returncode == 0, res.stderr
        if status == "running":
            assert "status: interrupted at loading step 3 of 9" in res.stdout
            assert "--resume" in res.stdout
        else:
            assert ("status: failed after loading step 3 of 9: loading step 4: not converged"
                    in res.stdout)
        assert "progress: 3 steps recorded, 3 loading steps done of 9 (33%)" in res.stdout


def test_pack_round_trip(small, tmp_path):
    scene, _, _ = small
    csv = tmp_path / "p.csv"
    assert gemlab("pack", scene, "--out", csv).returncode == 0
    text = shipped("isotropic_paper", {"specimen": {"packing": str(csv)}})
    s2 = tmp_path / "from_csv.toml"
    s2.write_text(text)
    res = gemlab("check", s2)
    assert res.returncode == 0, res.stderr
    assert "40 discs" in res.stdout


def test_bad_scene_exit_2_one_line_no_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER.replace("kn = 1e8, kt = 7e7, friction_deg = 25.0",
                                 "kn = 1e8, kt = -7e7, friction_deg = 25.0"))
    out = tmp_path / "out.h5"
    res = gemlab("run", bad, "--out", out)
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0
    assert "materials.disc_disc.kt: must be non-negative" in res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists()


def test_missing_arguments_and_help():
    res = gemlab("run")  # the command itself, in its own process
    assert res.returncode == 2 and "Traceback" not in res.stderr
    for cmd in ("run", "check", "info", "pack", "report", "paper"):
        res = gemlab_here(cmd, "--help")  # its parser, in this one
        assert res.returncode == 0 and ("example:" in res.stdout or "examples:" in res.stdout)
        assert gemlab_here(cmd, "--no-such-option").returncode == 2


def test_unconverged_step_fails_clearly_and_keeps_completed_steps(small, tmp_path):
    # restart from the consolidated specimen (positions and walls as a packing file): step 1
    # re-equilibrates at sigma_0, step 2 quadruples the pressure and needs more iterations;
    # a cap between the two stops step 2
    import numpy as np
    from granular.packing import Packing, write_csv
    _, out0, _ = small
    with open_run(out0) as rf:
        last = rf.step(-1)
        r = rf.static["r"]
    wall = last["walls"]["position"]
    csv = tmp_path / "consolidated.csv"
    write_csv(csv, Packing(last["grains"]["x"], r, np.zeros(len(r), bool), tuple(wall)))
    changes = {"stages.0.pressures": [1.5e5, 6e5], "specimen": {"packing": str(csv)}}
    text = shipped("isotropic_paper", changes)
    scene = tmp_path / "capped.toml"
    scene.write_text(text)
    out = tmp_path / "capped.h5"
    assert gemlab("run", scene, "--out", out, "--quiet").returncode == 0
    with open_run(out) as rf:
        its = list(rf.steps["iterations"])
    assert its[1] > its[0] + 10, its          # the premise of this test
    cap = (its[0] + its[1]) // 2
    scene.write_text(shipped("isotropic_paper", {**changes, "solver.max_iter": cap}))
    res = gemlab("run", scene, "--out", out, "--quiet", "--overwrite")
    assert res.returncode == 1
    assert "loading step 2" in res.stderr and f"not converged after {cap} iterations" in res.stderr
    assert "at grain" in res.stderr and "Traceback" not in res.stderr
    with open_run(out) as rf:
        assert rf.status == "failed"
        assert "not converged" in rf.reason
        assert rf.n_steps == 1
        assert rf.steps["residual"].iloc[0] <= 100.0


def test_python_dash_m_gem_is_the_same_command():
    res = subprocess.run([sys.executable, "-m", "gem", "--help"], capture_output=True, text=True)
    assert res.returncode == 0 and "gemlab" in res.stdout
