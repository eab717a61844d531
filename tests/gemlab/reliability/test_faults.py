"""Fault injection for the run file: the disk fills up, or the file system turns read-only,
during a run. The program says so in one line (exit 1, no traceback), the steps written
before stay readable and exact, and --resume, once there is room, completes the run as if
nothing had happened."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gemlab.api import run
from granular.errors import RunFileError
from granular.runfile import open_run

from conftest import full_disk_after_first_step, shipped

ROOT = Path(__file__).resolve().parents[3]
HERE = Path(__file__).parent


def cyclic50(tmp_path, cycles=4) -> Path:
    text = shipped("undrained_cyclic_paper", {"specimen.n_discs": 50,
                                              "stages.-1.cyclic.cycles": cycles})
    f = tmp_path / "c.toml"
    f.write_text(text)
    return f


def same_steps(a, b, n):
    for k in range(n):
        sa, sb = a.step(k), b.step(k)
        for g in sa:
            for name in sa[g]:
                np.testing.assert_array_equal(sa[g][name], sb[g][name], err_msg=f"{g}/{name}")


@pytest.mark.slow
def test_disk_full_during_a_run_keeps_the_steps_and_resume_completes_it(tmp_path):
    """A real failed write(): the file size limit (RLIMIT_FSIZE, with SIGXFSZ ignored)
    makes the kernel refuse the write that grows the file past the first step's size, as a
    full disk would (EFBIG instead of ENOSPC), inside HDF5."""
    scene = cyclic50(tmp_path)
    ref = tmp_path / "ref.h5"
    small_disk = full_disk_after_first_step(scene, ref, solver="dem")
    out = tmp_path / "full.h5"
    res = subprocess.run([sys.executable, "-m", "gemlab", "run", str(scene), "--solver", "dem",
                          "--out", str(out), "--quiet"], preexec_fn=small_disk,
                         capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert "the disk is full" in lines[0] and "stay readable" in lines[0]
    with open_run(out) as rf, open_run(ref) as r0:
        assert 1 <= rf.n_steps < r0.n_steps
        assert f"the {rf.n_steps} steps recorded before it" in lines[0]
        same_steps(rf, r0, rf.n_steps)
    # room again: the run goes on, to the uninterrupted run
    res = subprocess.run([sys.executable, "-m", "gemlab", "run", str(scene), "--solver", "dem",
                          "--out", str(out), "--quiet", "--resume"], capture_output=True,
                         text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stderr
    with open_run(out) as rf, open_run(ref) as r0:
        assert rf.digest() == r0.digest()


def test_read_only_file_system_during_a_run_keeps_the_steps(tmp_path):
    """The writes of the run file fail with EROFS from the 400th dataset write on (a few
    steps into the run)."""
    scene = cyclic50(tmp_path, cycles=1)
    out = tmp_path / "ro.h5"
    res = subprocess.run([sys.executable, str(HERE / "fail_writes.py"), "400", "run",
                          str(scene), "--out", str(out), "--quiet"], capture_output=True,
                         text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert "the file became read-only: Read-only file system" in lines[0]
    with open_run(out) as rf:
        assert rf.n_steps >= 2 and rf.status == "running"
        n = rf.n_steps
        x = rf.field("grains", "x")
        assert np.isfinite(x).all() and x.shape[0] == n


def test_a_disk_with_no_room_is_seen_before_the_step_is_written(tmp_path, monkeypatch):
    """The free space is checked before each step: a disk without room for it stops the
    run cleanly, the file records "failed" with the reason and closes whole."""
    scene = cyclic50(tmp_path, cycles=1)
    out = tmp_path / "nospace.h5"
    real = os.statvfs
    calls = [0]

    class Full:
        f_bavail, f_frsize = 10, 4096

    def statvfs(path):
        calls[0] += 1
        return Full() if calls[0] > 3 else real(path)
    monkeypatch.setattr(os, "statvfs", statvfs)
    try:
        run(scene, out, progress=False)
    except RunFileError as e:
        assert not e.broken and "No space left on device" in str(e)
    else:
        raise AssertionError("the run went on without room")
    monkeypatch.undo()
    with open_run(out) as rf:
        assert rf.n_steps == 3 and rf.status == "failed"
        assert "No space left on device" in rf.reason


@pytest.mark.slow
def test_resume_on_a_full_disk_says_so_in_one_line_and_keeps_the_file(tmp_path):
    """--resume copies the complete steps beside the run file first; on a disk with no room
    for the copy it says so in one line of ours (no HDF5 text), exit 1, and the run file is
    byte for byte as it was."""
    scene = cyclic50(tmp_path)
    ref = tmp_path / "ref.h5"
    small_disk = full_disk_after_first_step(scene, ref, solver="dem")
    out = tmp_path / "full.h5"
    cmd = [sys.executable, "-m", "gemlab", "run", str(scene), "--solver", "dem", "--out",
           str(out), "--quiet"]
    res = subprocess.run(cmd, preexec_fn=small_disk, capture_output=True, text=True, cwd=ROOT,
                         timeout=600)
    assert res.returncode == 1, res.stderr
    before = out.read_bytes()
    res = subprocess.run(cmd + ["--resume"], preexec_fn=small_disk, capture_output=True,
                         text=True, cwd=ROOT, timeout=600)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 1 and len(lines) == 1, res.stderr
    assert "--resume cannot copy" in lines[0] and "the disk is full" in lines[0], lines[0]
    assert "HDF5" not in lines[0] and "errno" not in lines[0], lines[0]
    assert out.read_bytes() == before
    assert not out.with_name(out.name + ".resume-tmp").exists()
