"""Run files: round trip, status, bad files and crash safety under SIGKILL."""

import os
import random
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from granular.errors import InputError
from granular.runfile import (FORMAT, FORMAT_VERSION, RunDamageError, RunIndexError, RunWriter,
                              open_run)

# Deterministic content of step k, shared by the in-process tests and the killed writer.
STEP_SOURCE = textwrap.dedent(
    """
    import numpy as np

    N_GRAINS = 50
    SCALARS = {"iterations": np.int64, "residual": np.float64, "sigma_xx": np.float64}
    GRAINS = {"x": ((2,), np.float64), "w": ((), np.float64)}
    CONTACTS = {"i": ((), np.int32), "j": ((), np.int32), "fn": ((), np.float64),
                "n": ((2,), np.float64)}
    WALLS = {"position": ((4,), np.float64), "force": ((4, 2), np.float64)}

    def n_contacts(k):
        return 0 if k % 5 == 2 else (37 * k) % 211 + 1

    def make_step(k):
        m = n_contacts(k)
        rows = np.arange(m)
        return {
            "scalars": {"iterations": k * 3 + 1, "residual": 1.0 / (k + 1), "sigma_xx": -0.5 * k},
            "grains": {
                "x": np.arange(2 * N_GRAINS, dtype=np.float64).reshape(N_GRAINS, 2) + k,
                "w": np.full(N_GRAINS, 0.01 * k),
            },
            "contacts": {
                "i": (rows + k) % N_GRAINS,
                "j": (rows * 7 + k) % N_GRAINS,
                "fn": np.sqrt(rows + k + 0.5),
                "n": np.stack([np.cos(rows + k), np.sin(rows + k)], axis=1),
            },
            "walls": {
                "position": np.array([0.0, 1.0, 2.0, 3.0]) * (k + 1),
                "force": np.arange(8.0).reshape(4, 2) - k,
            },
        }

    def writer(path, **kw):
        from granular.runfile import RunWriter
        return RunWriter(
            path, scene_text="# scene\\n[packing]\\nn = 50\\n", attrs={"solver": "gem", "seed": 7},
            n_grains=N_GRAINS, scalar_fields=SCALARS, grain_fields=GRAINS,
            contact_fields=CONTACTS, wall_fields=WALLS,
            static={"r": np.linspace(1.0, 2.0, N_GRAINS)}, **kw)
    """
)
S = {}
exec(STEP_SOURCE, S)

KILLED_WRITER = STEP_SOURCE + textwrap.dedent(
    """
    import sys
    w = writer(sys.argv[1])
    k = 0
    while True:
        w.append_step(**make_step(k))
        k += 1
    """
)


def write_run(path, n_steps, status="complete", reason=""):
    with S["writer"](path) as w:
        for k in range(n_steps):
            assert w.append_step(**S["make_step"](k)) == k
        if status is not None:
            w.finish(status, reason)


def assert_step_equal(run, k, written=None):
    """Step `k` of `run` holds exactly what `make_step` gave for step `written` (= k)."""
    got, want = run.step(k), S["make_step"](k if written is None else written)
    assert set(got) == {"scalars", "grains", "contacts", "walls"}
    for group in want:
        assert set(got[group]) == set(want[group])
        for name, value in want[group].items():
            declared = {**S["GRAINS"], **S["CONTACTS"], **S["WALLS"]}
            dtype = S["SCALARS"][name] if group == "scalars" else declared[name][1]
            expected = np.asarray(value, dtype=dtype)
            assert got[group][name].dtype == expected.dtype, (group, name)
            np.testing.assert_array_equal(got[group][name], expected, err_msg=f"{k} {group}/{name}")


# --------------------------------------------------------------------------- round trip


def test_round_trip(tmp_path):
    path = tmp_path / "run.h5"
    write_run(path, 8)
    with open_run(path) as run:
        assert run.n_steps == 8
        assert run.status == "complete" and run.reason == ""
        assert run.n_grains == S["N_GRAINS"]
        assert run.scene_text == "# scene\n[packing]\nn = 50\n"
        assert run.attrs == {"solver": "gem", "seed": 7}
        np.testing.assert_array_equal(run.static["r"], np.linspace(1.0, 2.0, S["N_GRAINS"]))
        counts = [S["n_contacts"](k) for k in range(8)]
        assert 0 in counts and len(set(counts)) > 3
        np.testing.assert_array_equal(run.contact_offsets, np.concatenate([[0], np.cumsum(counts)]))
        for k in range(8):
            assert_step_equal(run, k)
            assert len(run.step(k)["contacts"]["fn"]) == counts[k]
        assert run.step(-1)["scalars"]["iterations"] == 22
        x = run.field("grains", "x")
        assert x.shape == (8, S["N_GRAINS"], 2)
        want = np.stack([S["make_step"](k)["grains"]["x"] for k in range(8)])
        np.testing.assert_array_equal(x, want)
        assert run.field("walls", "force").shape == (8, 4, 2)
        assert run.field("scalars", "residual").shape == (8,)
        assert run.field("contacts", "n").shape == (sum(counts), 2)
        assert run.fields["contacts"] == sorted(S["CONTACTS"])


def test_steps_dataframe(tmp_path):
    path = tmp_path / "run.h5"
    write_run(path, 5)
    with open_run(path) as run:
        df = run.steps
        assert list(df.columns) == ["step", "iterations", "residual", "sigma_xx"]
        assert list(df.index) == list(range(5))
        assert list(df["step"]) == list(range(5))
        assert list(df["iterations"]) == [3 * k + 1 for k in range(5)]
        np.testing.assert_array_equal(df["residual"], [1.0 / (k + 1) for k in range(5)])
        assert df["iterations"].dtype == np.int64


def test_step_out_of_range(tmp_path):
    path = tmp_path / "run.h5"
    write_run(path, 3)
    with open_run(path) as run:
        assert_step_equal(run, -3, written=0)
        assert_step_equal(run, -1, written=2)
        for k in (3, -4):
            with pytest.raises(RunIndexError, match="out of range"):
                run.step(k)
        with pytest.raises(IndexError):
            run.step(3)
        with pytest.raises(InputError, match="no grains field"):
            run.field("grains", "nope")


def test_empty_field_sets_and_zero_steps(tmp_path):
    path = tmp_path / "dry.h5"
    with RunWriter(path, scene_text="", attrs={}, n_grains=3, scalar_fields={},
                   grain_fields={"x": ((2,), np.float64)}, contact_fields={},
                   wall_fields={}, static={}) as w:
        with open_run(path) as live:  # opened while the writer is live
            assert live.n_steps == 0 and live.status == "running"
        for k in range(3):
            w.append_step(scalars={}, grains={"x": np.full((3, 2), k)}, contacts={}, walls={})
        w.finish("complete")
    with open_run(path) as run:
        assert run.n_steps == 3
        assert list(run.steps.columns) == ["step"]
        step = run.step(1)
        assert (step["contacts"], step["walls"], step["scalars"]) == ({}, {}, {})
        np.testing.assert_array_equal(step["grains"]["x"], np.ones((3, 2)))
        assert run.static == {} and run.attrs == {}
        np.testing.assert_array_equal(run.contact_offsets, [0, 0, 0, 0])
    with h5py.File(path, "r") as f:
        assert set(f) == {"scene", "status", "reason", "index", "static",
                          "scalars", "grains", "contacts", "walls", "host"}


def test_append_validation(tmp_path):
    path = tmp_path / "run.h5"
    with S["writer"](path) as w:
        good = S["make_step"](0)
        bad_shape = S["make_step"](0)
        bad_shape["grains"]["x"] = np.zeros((S["N_GRAINS"], 3))
        missing = S["make_step"](0)
        del missing["walls"]["force"]
        ragged = S["make_step"](0)
        ragged["contacts"]["fn"] = ragged["contacts"]["fn"][:-1]
        bad_dtype = S["make_step"](0)
        bad_dtype["contacts"]["i"] = bad_dtype["contacts"]["i"] + 0.5
        for step in (bad_shape, missing, ragged, bad_dtype):
            with pytest.raises(ValueError):
                w.append_step(**step)
        assert w.append_step(**good) == 0
        assert w.append_step(**S["make_step"](1)) == 1
        w.finish("complete")
        with pytest.raises(RuntimeError):
            w.append_step(**S["make_step"](2))
    with open_run(path) as run:
        assert run.n_steps == 2
        assert_step_equal(run, 0)
        assert_step_equal(run, 1)


def test_bad_declarations(tmp_path):
    def make(**overrides):
        kw = dict(scene_text="", attrs={}, n_grains=1, scalar_fields={}, grain_fields={},
                  contact_fields={}, wall_fields={}, static={})
        return RunWriter(tmp_path / "bad.h5", **{**kw, **overrides})

    with pytest.raises(ValueError, match="reserved"):
        make(attrs={"format": "x"})
    with pytest.raises(ValueError, match="not a str, int"):
        make(attrs={"when": object()})
    with pytest.raises(ValueError, match="dataset name"):
        make(scalar_fields={"a/b": np.float64})
    with pytest.raises(ValueError, match="tail shape"):
        make(grain_fields={"x": ((0,), np.float64)})
    with pytest.raises(ValueError, match="n_grains"):
        make(n_grains=0)
    assert not (tmp_path / "bad.h5").exists()


# --------------------------------------------------------------------------- status


def test_status_running_then_complete(tmp_path):
    path = tmp_path / "run.h5"
    w = S["writer"](path)
    w.append_step(**S["make_step"](0))
    with open_run(path) as run:
        assert run.status == "running" and run.n_steps == 1
    w.append_step(**S["make_step"](1))
    w.finish("complete", "reached the last step")
    with open_run(path) as run:  # finished but still open: readable in SWMR mode
        assert run.status == "complete" and run.n_steps == 2
    w.close()
    with open_run(path) as run:
        assert (run.status, run.reason, run.n_steps) == ("complete", "reached the last step", 2)


def test_closed_without_finish_stays_running(tmp_path):
    path = tmp_path / "run.h5"
    write_run(path, 2, status=None)
    with open_run(path) as run:
        assert run.status == "running" and run.n_steps == 2


def test_exception_records_failed(tmp_path):
    path = tmp_path / "run.h5"
    with pytest.raises(ZeroDivisionError):
        with S["writer"](path) as w:
            w.append_step(**S["make_step"](0))
            1 / 0
    with open_run(path) as run:
        assert run.status == "failed"
        assert run.reason == "ZeroDivisionError: division by zero"
        assert run.n_steps == 1


def test_keyboard_interrupt_records_interrupted(tmp_path):
    path = tmp_path / "run.h5"
    with pytest.raises(KeyboardInterrupt):
        with S["writer"](path):
            raise KeyboardInterrupt
    with open_run(path) as run:
        assert run.status == "interrupted" and run.n_steps == 0


def test_finish_failed_with_long_reason(tmp_path):
    path = tmp_path / "run.h5"
    with S["writer"](path) as w:
        w.finish("failed", "no convergence\nat step 3 " + "é" * 2000)
        with pytest.raises(RuntimeError):
            w.finish("complete")
    with open_run(path) as run:
        assert run.status == "failed"
        assert run.reason.startswith("no convergence at step 3 é")
        assert len(run.reason.encode()) <= 1024
    with S["writer"](tmp_path / "other.h5") as w, pytest.raises(ValueError):
        w.finish("done")


# --------------------------------------------------------------------------- bad files


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        open_run(tmp_path / "nope.h5")


def test_text_file(tmp_path):
    path = tmp_path / "run.h5"
    path.write_text("this is not HDF5\n")
    with pytest.raises(InputError, match=r"run\.h5: not an HDF5 file"):
        open_run(path)


def test_hdf5_without_format(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f["data"] = np.arange(3)
    with pytest.raises(InputError, match="not a gemlab run file"):
        open_run(path)
    with h5py.File(path, "a") as f:
        f.attrs["format"] = "someone-else"
    with pytest.raises(InputError, match="someone-else"):
        open_run(path)


def test_unknown_format_version(tmp_path):
    path = tmp_path / "run.h5"
    write_run(path, 1)
    with h5py.File(path, "a") as f:
        f.attrs["format_version"] = FORMAT_VERSION + 1
    with pytest.raises(InputError, match=f"format_version {FORMAT_VERSION + 1}"):
        open_run(path)


def test_format_without_datasets(tmp_path):
    path = tmp_path / "run.h5"
    with h5py.File(path, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
    with pytest.raises(InputError, match="corrupted run file"):
        open_run(path)


def test_counter_beyond_data_is_damage(tmp_path):
    """A counter or offsets that contradict the data of a file its writer closed are
    damage, refused naming the dataset; never a silently shorter run (issue 24). (Only a
    writer killed while it ran may leave a counter ahead of nothing: it writes it last.)"""
    path = tmp_path / "run.h5"
    write_run(path, 4)
    with h5py.File(path, "a") as f:
        f["index/n_complete"][0] = 10
    with pytest.raises(RunDamageError, match=r"scalars/\w+: 4 steps, the index counts 10"):
        open_run(path)
    write_run(path, 4)
    with h5py.File(path, "a") as f:
        f["index/contact_offsets"][3] = -1  # as if the step-3 entry never reached the disk
    with pytest.raises(RunDamageError, match=r"index/contact_offsets: entry 3 \(-1\)"):
        open_run(path)


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9, 0.99])
def test_truncated_file(tmp_path, fraction):
    path = tmp_path / "run.h5"
    write_run(path, 20)
    cut = tmp_path / "cut.h5"
    shutil.copy(path, cut)
    with open(cut, "r+b") as fh:
        fh.truncate(int(os.path.getsize(path) * fraction))
    with pytest.raises(InputError, match=r"cut\.h5: (truncated|corrupted|not an HDF5)"):
        open_run(cut)


def test_flipped_bytes(tmp_path):
    path = tmp_path / "run.h5"
    write_run(path, 3)
    data = bytearray(path.read_bytes())
    data[48:400] = bytes(352)  # wipe the metadata after the superblock
    path.write_bytes(bytes(data))
    with pytest.raises(InputError):
        open_run(path)


# --------------------------------------------------------------------------- crash safety


def _spawn_writer(path):
    return subprocess.Popen([sys.executable, "-c", KILLED_WRITER, str(path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _wait_for_steps(proc, path, n, timeout=10.0):
    """Poll the live file until it has `n` complete steps; return the count seen."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"writer exited: {proc.stderr.read().decode()}")
        try:
            with open_run(path) as run:
                assert run.status == "running"
                if run.n_steps >= n:
                    for k in range(run.n_steps):  # readable while the writer runs
                        assert_step_equal(run, k)
                    return run.n_steps
        except InputError:
            pass  # not created yet, or still being set up before SWMR mode
        time.sleep(0.02)
    raise AssertionError("writer too slow")


@pytest.mark.slow
def test_sigkill_keeps_complete_steps(tmp_path):
    rng = random.Random(20240611)
    truncated_once = False
    for attempt in range(5):
        path = tmp_path / f"killed{attempt}.h5"
        proc = _spawn_writer(path)
        try:
            seen = _wait_for_steps(proc, path, 3)
            time.sleep(rng.uniform(0.0, 0.3))
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            proc.stderr.close()
        assert proc.returncode == -signal.SIGKILL
        with open_run(path) as run:
            assert run.status == "running"
            assert run.n_steps >= seen
            for k in range(run.n_steps):
                assert_step_equal(run, k)
            assert run.field("grains", "x").shape == (run.n_steps, S["N_GRAINS"], 2)
            assert list(run.steps["step"]) == list(range(run.n_steps))
            n_steps = run.n_steps
        if not truncated_once and n_steps >= 10:
            # A truncated copy of a killed (never closed) file is caught too.
            cut = tmp_path / "cut.h5"
            shutil.copy(path, cut)
            with open(cut, "r+b") as fh:
                fh.truncate(os.path.getsize(path) // 2)
            with pytest.raises(InputError, match=r"cut\.h5: (truncated|corrupted)"):
                open_run(cut)
            truncated_once = True
    assert truncated_once
