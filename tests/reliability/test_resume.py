"""Runs that survive: SIGKILL at random points, in and between writes, then --resume.

Every kill must leave a run file whose complete steps are exactly the uninterrupted run's
(bit for bit, as read back), with no half-written step counted, and the resumed run's file
must have the uninterrupted run's content digest (granular.runfile.RunFile.digest: every
value outside the host group).
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from granular.runfile import open_run

ROOT = Path(__file__).resolve().parents[2]
DRIVER = Path(__file__).with_name("slow_writes.py")


def small_cyclic(tmp_path) -> Path:
    """The paper's undrained cyclic scene at 50 discs and one cycle (45 loading steps)."""
    text = (ROOT / "scenes" / "undrained_cyclic_paper.toml").read_text()
    text = text.replace("n_discs = 400 ", "n_discs = 50 ").replace("cycles = 4 }", "cycles = 1 }")
    assert "n_discs = 50 " in text and "cycles = 1 }" in text
    f = tmp_path / "cyclic50.toml"
    f.write_text(text)
    return f


def gemlab(*args, delay=None, **kw):
    cmd = [sys.executable, "-m", "gemlab", *args] if delay is None else \
        [sys.executable, str(DRIVER), str(delay), *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                            **kw)


def same_steps(a, b, n):
    """Steps 0..n-1 of run files a and b hold the same values, bit for bit."""
    for k in range(n):
        sa, sb = a.step(k), b.step(k)
        for g in sa:
            assert sa[g].keys() == sb[g].keys()
            for name in sa[g]:
                np.testing.assert_array_equal(sa[g][name], sb[g][name], err_msg=f"{g}/{name}")


def kill_and_resume(scene, out, solver, kills, rng, reference, span):
    """Kill `kills` times at random moments of the run (half of them with slowed writes),
    resuming each time; returns (kills that landed inside a write, kills that found a
    file). span: the run's duration after its file is made [s]."""
    in_write = checked = 0
    for n in range(kills):
        delay = 0.002 if n % 2 else None
        pr = gemlab("run", str(scene), "--solver", solver, "--out", str(out), "--quiet",
                    "--resume", delay=delay)
        # the kill at a random moment of the run proper (after start-up: imports, the
        # numba cache, the packing), timed from when the run file is there
        while not out.exists() and pr.poll() is None:
            time.sleep(0.01)
        try:
            pr.wait(timeout=rng.uniform(0.0, span))
        except subprocess.TimeoutExpired:
            pr.send_signal(signal.SIGKILL)
        marks, err = pr.communicate()
        if pr.returncode == 0:  # it finished before the kill: nothing to check here
            continue
        assert pr.returncode == -signal.SIGKILL, err.decode()
        in_write += marks.rstrip(b"w").endswith(b"W") and marks.count(b"W") > marks.count(b"w")
        if not out.exists():  # killed before the file was made (it appears whole, renamed)
            continue
        checked += 1
        with open_run(out) as rf, open_run(reference) as ref:
            # killed while it ran, or after it finished and before the process ended
            assert rf.status == "running" or (rf.status == "complete"
                                              and rf.digest() == ref.digest())
            assert rf.n_steps <= ref.n_steps
            same_steps(rf, ref, rf.n_steps)
    return in_write, checked


@pytest.mark.parametrize("solver, kills, seed", [("gem", 10, 1), ("dem", 10, 2)])
def test_sigkill_at_random_points_then_resume_gives_the_uninterrupted_run(tmp_path, solver,
                                                                          kills, seed):
    scene = small_cyclic(tmp_path)
    ref = tmp_path / "ref.h5"
    pr = gemlab("run", str(scene), "--solver", solver, "--out", str(ref), "--quiet")
    while not ref.exists() and pr.poll() is None:
        time.sleep(0.01)
    t0 = time.perf_counter()
    assert pr.wait() == 0, pr.stderr.read().decode()
    span = 1.2 * (time.perf_counter() - t0)  # the run proper, from its file's creation
    out = tmp_path / "killed.h5"
    rng = np.random.default_rng(seed)
    in_write, checked = kill_and_resume(scene, out, solver, kills, rng, ref, span)
    pr = gemlab("run", str(scene), "--solver", solver, "--out", str(out), "--quiet",
                "--resume")
    assert pr.wait() == 0, pr.stderr.read().decode()
    with open_run(out) as rf, open_run(ref) as r0:
        assert rf.status == "complete" and rf.n_steps == r0.n_steps == 45
        assert rf.digest() == r0.digest()
        assert rf.host.get("resumes", 0) >= 1
    print(f"{solver}: {kills} kills, {checked} with a file checked, {in_write} inside a write")
    assert checked >= kills // 2
    assert in_write >= 1
