"""Shared test helpers: small scenes built from TOML text and hand-made packings."""
import numpy as np
import pytest

from granular.packing import Packing
from granular.scene import parse_scene
from granular.start import initial_state

KN = 1e8
KT = 7e7


def scene_text(stages, *, kn=KN, kt=KT, phi=25.0, kn_w=KN, kt_w=KT, phi_w=0.0,
               weight=None, solver="", boundary_kind="walls", extra=""):
    body = f"[body_force]\nweight_per_area = {weight}\n" if weight is not None else ""
    return f"""
[scene]
name = "test"
[specimen]
packing = "unused.csv"
[materials]
disc_disc = {{ kn = {kn}, kt = {kt}, friction_deg = {phi} }}
disc_wall = {{ kn = {kn_w}, kt = {kt_w}, friction_deg = {phi_w} }}
{extra}
{body}
[boundary]
kind = "{boundary_kind}"
{stages}
[solver]
{solver}
"""


def make(stages, x, r, box=None, boundary=None, **kw):
    """(scene, state) for a hand-made packing."""
    scene = parse_scene(scene_text(stages, **kw))
    x = np.asarray(x, float).reshape(-1, 2)
    r = np.asarray(r, float).reshape(-1)
    b = np.zeros(len(r), bool) if boundary is None else np.asarray(boundary, bool)
    pk = Packing(x, r, b, box)
    return scene, initial_state(scene, pk)


@pytest.fixture
def make_case():
    return make


def gemlab(*args, cwd=None, timeout=600):
    """The `gemlab` command in a subprocess, as a user runs it: CompletedProcess with text."""
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-m", "gemlab", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


class Ran:
    """Exit status and output of a command run in this process (`gemlab_here`)."""
    def __init__(self, code, out, err):
        self.returncode, self.stdout, self.stderr = code, out, err


def gemlab_here(*args):
    """The `gemlab` command in this process (its numba cache already warm): a Ran with the
    exit status, stdout and stderr; for tests that run it many times."""
    import io
    from contextlib import redirect_stderr, redirect_stdout

    from gemlab.cli import main
    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        try:
            code = main([str(a) for a in args])
        except SystemExit as e:  # argparse: --help, or a usage error
            code = e.code if isinstance(e.code, int) else int(e.code is not None)
    return Ran(code, out.getvalue(), err.getvalue())


def run_steps(scene, state):
    """Solve every loading step of the scene in place; returns the StepStats list."""
    from gem.solver import GEMSolver
    from granular.protocols import programme
    solver = GEMSolver(scene)
    return [solver.solve_step_inplace(state, step) for step in programme(scene)]


def support_forces(st):
    """(p_n, p_t) of disc 0's two contacts (a disc on two supports), left support first."""
    p = st.pairs
    a = p.active()
    a = a[p.i[a] == 0]
    a = a[np.argsort(p.j[a])]
    assert len(a) == 2
    return p.fn[a], p.ft[a]


def strain_stage(dex=0.0, dey=0.0, steps=1):
    return f"[[stages]]\nkind = \"strain\"\nd_eps_x = {dex}\nd_eps_y = {dey}\nsteps = {steps}\n"


def wall_forces(state):
    """Normal force on each wall [dyn] from the state's pairs."""
    from granular.analysis import boundary_forces
    return boundary_forces(state)


def solve_all(scene):
    """Build a scene's initial state and solve every loading step; returns the state."""
    from gem.solver import GEMSolver
    from granular.protocols import programme
    st = initial_state(scene)
    solver = GEMSolver(scene)
    for step in programme(scene):
        solver.solve_step_inplace(st, step)
    return st


def continue_from(state, scene):
    """Solve the loading steps after the first stage of `scene` on a copy of `state` (a
    state that went through that first stage), strain counted from the copy; returns the
    copy and the StepStats list. Pore water, if the scene has it, starts drained."""
    import copy

    from gem.solver import GEMSolver
    from granular.packing import Packing
    from granular.protocols import programme
    st = copy.deepcopy(state)
    st.eps[:] = 0.0
    if scene.pore_water is not None:
        pk = Packing(st.x, st.r, st.kinematic, tuple(st.wall_pos))
        st.water = initial_state(scene, pk).water
    solver = GEMSolver(scene)
    stats = [solver.solve_step_inplace(st, step) for step in programme(scene) if step.stage > 0]
    return st, stats


# a 40-disc packing consolidated with 20 deg and tested with 80 deg (no contact near its
# Coulomb limit: small increments are elastic), for the undrained tests of every solver;
# {water}, {stages} and {extra} are filled in by the tests
UNDRAINED_BASE = """
[specimen]
generator = "polydisperse"
n_discs = 40
diameters = [0.6, 0.9, 1.2]
solid_fraction = 0.55
seed = 2
[materials]
disc_disc = {{ kn = 1e8, kt = 7e7, friction_deg = 80.0 }}
disc_wall = {{ kn = 1e8, kt = 7e7, friction_deg = 0.0 }}
preparation_friction_deg = 20.0
{extra}
{water}
[[stages]]
kind = "isotropic"
friction = "preparation"
pressures = [2.5e4, 5e4]
{stages}
[solver]
accuracy = 0.5
stress_tol = 0.5
"""


def full_disk_after_first_step(scene, ref, **kw):
    """Run `scene` into the run file `ref` (gemlab.api.run; keywords passed on) and return
    a preexec function for a subprocess whose files may not grow past `ref`'s size after
    its first step: RLIMIT_FSIZE, with SIGXFSZ ignored, makes the write that grows the file
    fail, as a full disk would (EFBIG instead of ENOSPC)."""
    import os
    import resource
    import signal

    from gemlab.api import run
    sizes = []

    def size(done, total, *_):
        if len(sizes) < done:
            sizes.append(os.path.getsize(ref))
    run(scene, ref, progress=False, monitor=size, **kw)
    assert sizes[-1] > sizes[0]            # the file grows after its first step
    limit = sizes[0] + 1

    def small_disk():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    return small_disk


ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def shipped(name, changes=None, **kw) -> str:
    """The text of the shipped scene scenes/<name>.toml with the dotted keys of `changes`
    set (granular.variant.scene_variant; None removes a key): the one way the tests make a
    variant of a shipped scene, e.g. shipped("isotropic_paper", {"specimen.n_discs": 40})."""
    from granular.variant import scene_variant
    text = (ROOT / "scenes" / f"{name}.toml").read_text()
    return scene_variant(text, changes or {}, header=f"test variant of {name}: {changes}", **kw)


def small_cyclic_run(folder, discs=40, cycles=1):
    """(scene, run file): the paper's undrained cyclic scene at `discs` discs and `cycles`
    cycles, run with the gemlab command into `folder`; for tests that read a real run."""
    import subprocess
    import sys
    text = shipped("undrained_cyclic_paper", {"specimen.n_discs": discs,
                                              "stages.-1.cyclic.cycles": cycles})
    scene = folder / "c.toml"
    scene.write_text(text)
    out = folder / "c.h5"
    res = subprocess.run([sys.executable, "-m", "gemlab", "run", str(scene), "--out", str(out),
                          "--quiet"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    return scene, out


@pytest.fixture(scope="session")
def shared_cyclic_run(tmp_path_factory):
    """(scene, run file) of `small_cyclic_run` at its defaults, made once for the whole
    test run, every xdist worker included (under a lock, in the run's common temporary
    folder). Read only: a test that changes it works on a copy."""
    import fcntl
    import os
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the folder the workers' own folders share
    folder = root / "shared_cyclic_run"
    with open(root / "shared_cyclic_run.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (folder / "made").exists():
            folder.mkdir(exist_ok=True)
            small_cyclic_run(folder)
            (folder / "made").write_text("")
    return folder / "c.toml", folder / "c.h5"
