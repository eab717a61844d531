"""One writer per run file: a second process on the same path is refused, in every
combination (run/run, run/resume, resume/resume, run/overwrite), and the file ends exactly
as the uninterrupted run's (content digest). A lock left by a killed process is taken over.

The first writer is stopped (SIGSTOP) once it holds the lock, so that the second one
certainly meets it, whatever the machine's load, and continued after.
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from granular.files import RunLock
from granular.runfile import open_run
from granular.variant import scene_variant

from test_resume import small_cyclic

ROOT = Path(__file__).resolve().parents[3]


def gemlab_popen(*args):
    return subprocess.Popen([sys.executable, "-m", "gemlab", *args, "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)


def gemlab_run(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "gemlab", *args, "--quiet"],
                          capture_output=True, text=True, cwd=ROOT, timeout=timeout)


def holds_lock(pr, out: Path, timeout=120.0) -> None:
    """Wait until process pr has taken out's lock (its pid written in the lock file)."""
    lock = out.with_name(out.name + ".lock")
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        assert pr.poll() is None, pr.communicate()
        try:
            if lock.read_text().split("\n", 1)[0] == str(pr.pid):
                return
        except FileNotFoundError:
            pass
        time.sleep(0.005)
    raise AssertionError("the first writer never took the lock")


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    d = tmp_path_factory.mktemp("writers")
    scene = small_cyclic(d)
    other = d / "other.toml"  # another scene on the same run file
    other.write_text(scene_variant(scene.read_text(), {"specimen.seed": 2}))
    assert other.read_text() != scene.read_text()
    ref = d / "reference.h5"
    res = gemlab_run("run", str(scene), "--out", str(ref))
    assert res.returncode == 0, res.stderr
    with open_run(ref) as rf:
        digest = rf.digest()
    return scene, other, digest


def killed_run(scene: Path, out: Path, steps=3) -> None:
    """A run file killed (SIGKILL) after at least `steps` complete steps; its lock file is
    left behind, naming the dead process. Its writes are slowed (slow_writes.py, 5 ms
    each, about 1 s a step), so that the kill lands long before the run's end."""
    pr = subprocess.Popen([sys.executable, str(Path(__file__).with_name("slow_writes.py")),
                           "0.005", "run", str(scene), "--out", str(out), "--quiet"],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
    while True:
        assert pr.poll() is None, pr.communicate()
        if out.exists():
            with open_run(out) as rf:
                if rf.n_steps >= steps:
                    break
        time.sleep(0.02)
    pr.send_signal(signal.SIGKILL)
    pr.wait()
    assert pr.returncode == -signal.SIGKILL, pr.stderr.read()
    assert out.with_name(out.name + ".lock").exists()
    with open_run(out) as rf:
        assert rf.status == "running"


COMBINATIONS = {
    # first writer's arguments, second writer's arguments (S: the scene, O: another scene)
    "run/run": (["run", "S"], ["run", "O"]),
    "run/resume": (["run", "S"], ["run", "S", "--resume"]),
    "resume/resume": (["run", "S", "--resume"], ["run", "S", "--resume"]),
    "run/overwrite": (["run", "S"], ["run", "O", "--overwrite"]),
    "overwrite/run": (["run", "S", "--overwrite"], ["run", "S", "--resume"]),
}


# run/run and run/resume in the default run; the three that restart a killed or finished
# run (20 to 40 s each) in the slow one
SLOW_COMBINATIONS = ("resume/resume", "run/overwrite", "overwrite/run")


@pytest.mark.parametrize("combination", [
    pytest.param(c, marks=pytest.mark.slow) if c in SLOW_COMBINATIONS else c
    for c in COMBINATIONS])
def test_a_second_writer_is_refused_and_the_first_ends_as_the_uninterrupted_run(
        tmp_path, scenes, combination):
    scene, other, digest = scenes
    first, second = COMBINATIONS[combination]
    out = tmp_path / "run.h5"
    if combination == "resume/resume":
        killed_run(scene, out)  # and its stale lock is taken over by the first writer
    if combination == "overwrite/run":
        killed_run(other, out)  # a file of another run, replaced
    sub = {"S": str(scene), "O": str(other)}
    a = gemlab_popen(*[sub.get(w, w) for w in first], "--out", str(out))
    try:
        holds_lock(a, out)
        a.send_signal(signal.SIGSTOP)
        b = gemlab_run(*[sub.get(w, w) for w in second], "--out", str(out), timeout=60)
        assert b.returncode == 2, (b.stdout, b.stderr)
        lines = b.stderr.strip().splitlines()
        assert len(lines) == 1 and f"in use by process {a.pid}" in lines[0], b.stderr
    finally:
        a.send_signal(signal.SIGCONT)
    _, err = a.communicate(timeout=300)
    assert a.returncode == 0, err.decode()
    with open_run(out) as rf:
        assert rf.status == "complete" and rf.digest() == digest
    assert not out.with_name(out.name + ".lock").exists()
    assert not out.with_name(out.name + ".part").exists()
    assert not out.with_name(out.name + ".resume-tmp").exists()


def test_a_lock_file_of_a_dead_process_is_taken_over(tmp_path, scenes):
    scene, _, digest = scenes
    out = tmp_path / "run.h5"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    out.with_name("run.h5.lock").write_text(f"{dead}\nhost\n2026-01-01\ngemlab run\n")
    res = gemlab_run("run", str(scene), "--out", str(out))
    assert res.returncode == 0, res.stderr
    with open_run(out) as rf:
        assert rf.digest() == digest


def test_the_lock_names_its_holder_and_goes_with_it(tmp_path):
    out = tmp_path / "x.h5"
    with RunLock(out) as lock:
        assert lock.path.read_text().split("\n")[0] == str(os.getpid())
        code = ("import sys\nfrom granular.files import RunLock\nfrom granular.errors import "
                "InputError\ntry:\n    RunLock(sys.argv[1]).acquire()\nexcept InputError as e:"
                "\n    print(e)\n    sys.exit(2)\n")
        res = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True,
                             text=True)
        assert res.returncode == 2 and f"in use by process {os.getpid()}" in res.stdout
    assert not lock.path.exists()
    with RunLock(out):  # taken again once released
        pass
