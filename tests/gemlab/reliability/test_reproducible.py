"""Reproducibility: one scene, seed and solver give the same run file content (outside the
host group) run after run, and an interrupted run resumed in process is the same run."""
from pathlib import Path

import pytest

from gemlab.api import run
from granular.runfile import RunDamageError, open_run
from granular.scene import load_scene
from granular.variant import scene_variant

from conftest import shipped

ROOT = Path(__file__).resolve().parents[3]


def isotropic(tmp_path, n=30, extra="") -> Path:
    text = shipped("isotropic_paper", {"specimen.n_discs": n})
    f = tmp_path / "iso.toml"
    f.write_text(text + extra)
    return f


class Stop(KeyboardInterrupt):
    pass


@pytest.mark.parametrize("solver, method", [("gem", "jacobi"), ("gem", "twolevel"),
                                            ("dem", None),
                                            pytest.param("pymunk", None, marks=pytest.mark.slow)])
def test_repeated_runs_are_identical_and_an_interrupted_run_resumes_to_the_same(
        tmp_path, solver, method):
    f = isotropic(tmp_path)
    text = f.read_text()
    if method == "twolevel":  # the scene's own [solver] table takes the method
        f.write_text(scene_variant(text, {"solver.method": method}))
    scene = load_scene(f)
    a, b, c = (tmp_path / f"{k}.h5" for k in "abc")
    run(scene, a, progress=False, solver=solver)
    run(scene, b, progress=False, solver=solver)

    def stop_after_two(done, total, *_):
        if done == 2:
            raise Stop()
    with pytest.raises(Stop):
        run(scene, c, progress=False, solver=solver, monitor=stop_after_two)
    with open_run(c) as rc:
        assert rc.status == "interrupted" and rc.n_steps == 2
    run(scene, c, progress=False, solver=solver, resume=True)
    with open_run(a) as ra, open_run(b) as rb, open_run(c) as rc:
        assert ra.n_steps == 5 and ra.status == "complete"
        assert ra.digest() == rb.digest() == rc.digest()
        assert ra.host["started_utc"] and rc.host["resumes"] == 1
        # the versions and the scene are recorded with the run
        assert ra.attrs["gemlab_version"] and ra.attrs["numba"] and ra.attrs["h5py"]
        assert ra.scene_text == scene.text
        # wall times are kept, apart
        assert (ra.steps["seconds"] > 0).all()


def test_digest_sees_a_change_of_one_bit(tmp_path):
    """The digest is not blind: one recorded position changed by one ulp changes it."""
    import h5py
    import numpy as np
    f = isotropic(tmp_path, n=20)
    a = tmp_path / "a.h5"
    run(load_scene(f), a, progress=False)
    with open_run(a) as ra:
        d0 = ra.digest()
    with h5py.File(a, "a") as h:
        x = h["grains/x"]
        x[1, 3, 0] = np.nextafter(x[1, 3, 0], np.inf)
    # the step's checksum sees it first (issue 24): refused, naming the dataset and step
    with pytest.raises(RunDamageError, match=r"grains/x: step 1: the data do not match"):
        with open_run(a) as ra:
            ra.step(1)
    # a change forged with its checksum: the digest still sees it
    from granular.kernels import step_hash
    with h5py.File(a, "a") as h:
        sums = h["index/checksums"]
        col = sums.attrs["fields"].split().index("grains/x")
        sums[1, col] = np.uint64(step_hash(h["grains/x"][1])[0])
    with open_run(a) as ra:
        assert ra.digest() != d0
