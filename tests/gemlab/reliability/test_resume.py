"""Runs that survive: SIGKILL at random points, in and between writes, then --resume.

Every kill must leave a run file whose complete steps are exactly the uninterrupted run's
(bit for bit, as read back), with no half-written step counted, and the resumed run's file
must have the uninterrupted run's content digest (granular.runfile.RunFile.digest: every
value outside the host group).
"""
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from granular.runfile import open_run

ROOT = Path(__file__).resolve().parents[3]
DRIVER = Path(__file__).with_name("slow_writes.py")


def small_cyclic(tmp_path, solver="gem", discs=50, cycles=1) -> Path:
    """The paper's undrained cyclic scene at `discs` discs and `cycles` cycles (5 + 40 a
    cycle loading steps). For pymunk, whose rigid contacts cannot carry the undrained
    test, its Kw -> infinity limit (constant volume) at an amplitude of 5e3 dyn/cm
    (5 + 8 a cycle loading steps), so that the series stays within the suite's budget."""
    text = (ROOT / "scenes" / "undrained_cyclic_paper.toml").read_text()
    edits = [("n_discs = 400 ", f"n_discs = {discs} "), ("cycles = 4 }", f"cycles = {cycles} }}")]
    if solver == "pymunk":
        edits += [('kind = "undrained_shear"\np = 1.5e5', 'kind = "constant_volume_shear"'),
                  ("[pore_water]\nbulk_modulus = 1e10", ""),
                  ("amplitude = 2.5e4", "amplitude = 5e3")]
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    f = tmp_path / f"cyclic{discs}.toml"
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


def finished_as_the_reference(out, reference):
    """The run file out is complete and holds the reference run; returns its resumes."""
    with open_run(out) as rf, open_run(reference) as ref:
        assert rf.status == "complete" and rf.n_steps == ref.n_steps == rf.attrs["total_steps"]
        assert rf.digest() == ref.digest()
        return rf.host.get("resumes", 0)


WRITES_A_STEP = 130  # HDF5 dataset writes of one recorded step (1,732 for 13 steps)


def _read_marks(pipe, wait=0.0) -> bytes:
    """What the slowed process has printed so far (its write marks), waiting up to
    `wait` seconds for something."""
    out = b""
    while select.select([pipe], [], [], wait)[0]:
        chunk = os.read(pipe.fileno(), 65536)
        if not chunk:
            break
        out += chunk
        wait = 0.0
    return out


def kill_and_resume(scene, out, solver, kills, rng, reference, span, delay):
    """Kill the run `kills` times at random moments of what is left of it, resuming each
    time: half of the kills at a moment drawn as a step (evenly from those left) and a
    moment in it, the other half with slowed and marked writes, at a write drawn evenly
    from those left and a moment inside it (so that they land inside writes whatever the
    machine's load). A run that gets to its end is checked and started again. Returns (kills that landed inside a write, kills that found a file,
    runs resumed to their end). span: the run's duration after its file is made [s];
    delay: the slowing of each write, before and after it [s]."""
    with open_run(reference) as ref:  # each step's start and length in the run proper [s]
        seconds = ref.steps["seconds"].to_numpy() * span / ref.steps["seconds"].sum()
    start = np.r_[0.0, np.cumsum(seconds)]
    in_write = checked = sent = ended = 0
    while sent < kills:
        n_done, ino = 0, None
        if out.exists():
            with open_run(out) as rf:
                n_done = rf.n_steps
            ino = out.stat().st_ino
        pr = gemlab("run", str(scene), "--solver", solver, "--out", str(out), "--quiet",
                    "--resume", delay=delay if sent % 2 else None)
        # the kill at a random moment of what is left of the run proper (after start-up:
        # imports, the numba cache, the packing), timed from when the run file is made,
        # or remade by --resume (which renames a copy of the complete steps over it)
        while pr.poll() is None and not (out.exists() and out.stat().st_ino != ino):
            time.sleep(0.01)
        seen = b""
        if n_done == len(seconds):  # complete (killed before its process ended)
            pass
        elif sent % 2 == 0:  # by time: a step, then a moment in it
            k = rng.integers(n_done, len(seconds))
            try:
                pr.wait(timeout=start[k] - start[n_done] + rng.uniform(0.0, seconds[k]))
            except subprocess.TimeoutExpired:
                pr.send_signal(signal.SIGKILL)
        else:  # slowed writes: by write, one drawn from those left, then a moment in it
            seen = _read_marks(pr.stdout)  # the copy's writes, before the run proper
            m = rng.integers(1, WRITES_A_STEP * (len(seconds) - n_done) + 1)
            got = 0
            while pr.poll() is None and got < m:
                chunk = _read_marks(pr.stdout, 0.5)
                seen += chunk
                got += chunk.count(b"W")
            if pr.poll() is None:
                time.sleep(rng.uniform(0.0, 2.0 * delay))
                pr.send_signal(signal.SIGKILL)
        marks, err = pr.communicate()
        marks = seen + marks
        if pr.returncode == 0:  # it got to its end before the kill: check, start again
            ended += finished_as_the_reference(out, reference) >= 1
            out.unlink()
            continue
        assert pr.returncode == -signal.SIGKILL, err.decode()
        sent += 1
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
    return in_write, checked, ended


def check_kill_series(tmp_path, solver, kills, seed, delay, **scene_kw):
    scene = small_cyclic(tmp_path, solver, **scene_kw)
    ref = tmp_path / "ref.h5"
    pr = gemlab("run", str(scene), "--solver", solver, "--out", str(ref), "--quiet")
    while not ref.exists() and pr.poll() is None:
        time.sleep(0.01)
    t0 = time.perf_counter()
    assert pr.wait() == 0, pr.stderr.read().decode()
    span = 1.2 * (time.perf_counter() - t0)  # the run proper, from its file's creation
    out = tmp_path / "killed.h5"
    rng = np.random.default_rng(seed)
    in_write, checked, ended = kill_and_resume(scene, out, solver, kills, rng, ref, span,
                                               delay)
    pr = gemlab("run", str(scene), "--solver", solver, "--out", str(out), "--quiet",
                "--resume")
    assert pr.wait() == 0, pr.stderr.read().decode()
    ended += finished_as_the_reference(out, ref) >= 1
    print(f"{solver}: {kills} kills, {checked} with a file checked, {in_write} inside a "
          f"write, {ended} runs resumed to their end")
    assert checked >= kills // 2
    # at least half of the slowed half (the kills aimed inside a write) landed in one
    assert in_write >= max(1, (kills // 2 + 1) // 2) and ended >= 1


# (solver, kills, seed, write delay [s], discs). The delay is the window a kill aims at
# inside a write (before and after the write proper); pymunk's is wider since its steps
# take about 15 times GEM's (0.6 s at 30 discs against 0.04 s at 50), and it runs 30 discs
# so that its series stays within the suite's budget. Six kills a solver (half of them
# aimed inside a write), 12 to 16 s each kill with its restart; the long series (-m soak,
# LONG_SERIES: solver, kills, write delay) makes 60, 60 and 48 on a larger packing.
SERIES = [pytest.param("gem", 6, 1, 0.001, 50, marks=pytest.mark.slow),
          pytest.param("dem", 6, 2, 0.001, 50, marks=pytest.mark.slow),
          pytest.param("pymunk", 6, 3, 0.004, 30, marks=pytest.mark.slow),
          ("gem", 2, 4, 0.001, 30)]  # the small twin: one kill by time, one inside a write
LONG_SERIES = [("gem", 60, 0.001), ("dem", 60, 0.001), ("pymunk", 48, 0.004)]


@pytest.mark.parametrize("solver, kills, seed, delay, discs", SERIES)
def test_sigkill_at_random_points_then_resume_gives_the_uninterrupted_run(
        tmp_path, solver, kills, seed, delay, discs):
    check_kill_series(tmp_path, solver, kills, seed, delay, discs=discs)


@pytest.mark.soak
@pytest.mark.parametrize("solver, kills, seed, delay",
                         [(s, k, 10 + i, d) for i, (s, k, d) in enumerate(LONG_SERIES)])
def test_long_sigkill_series_on_a_larger_packing(tmp_path, solver, kills, seed, delay):
    """The long version (python -m pytest -m soak, about an hour): 100 discs, two cycles, 60, 60 and 48
    kills."""
    check_kill_series(tmp_path, solver, kills, seed, delay, discs=100, cycles=2)
