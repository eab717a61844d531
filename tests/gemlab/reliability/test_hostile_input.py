"""Hostile input, property-based (hypothesis): mutated scene files, made-up packing CSVs,
and broken run files given to `gemlab report`. Each gets exit status 0 (it was valid after
all) or 2 with one line naming what is wrong: never a traceback, never a hang, never an
output left behind."""
import io
import shutil
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import shipped
from gemlab.cli import main

ROOT = Path(__file__).resolve().parents[3]
BASE = shipped("isotropic_paper", {"specimen.n_discs": 20})
TRIED = {"scenes": 0, "csv": 0, "runs": 0}
SETTINGS = dict(deadline=20_000, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                        HealthCheck.too_slow])


def gemlab(*args) -> tuple[int, str]:
    """The command in process: (exit status, stderr)."""
    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        code = main([str(a) for a in args])
    return code, err.getvalue()


def one_clear_line(code, err):
    assert code in (0, 2), err
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("gemlab: "), err
        assert "Traceback" not in err


BAD_VALUES = ["nan", "inf", "-inf", "1e400", "0", "-1", "1e20", "100000000000000000000",
              '"text"', "[1, 2]", "true", "{}", "[]", '""', "0.0", "-0.0", "1e-300"]


@st.composite
def mutated_scene(draw) -> bytes:
    text = BASE
    kind = draw(st.sampled_from(["value", "truncate", "bytes", "drop_line", "dup_line",
                                 "deep", "bom"]))
    if kind == "bom":  # a UTF-8 byte-order mark, as some editors write: accepted
        return b"\xef\xbb\xbf" + text.encode()
    if kind == "deep":  # arrays or inline tables nested up to 3,000 deep, anywhere
        depth = draw(st.integers(1, 3000))
        opening, closing = draw(st.sampled_from([("[", "]"), ("{a = ", "}")]))
        value = opening * depth + "1" + closing * depth
        lines = text.split("\n")
        k = draw(st.integers(0, len(lines)))
        key = draw(st.sampled_from(["x", "diameters", "n_discs", "pressures"]))
        lines.insert(k, f"{key} = {value}")
        return "\n".join(lines).encode()
    if kind == "value":
        import re
        nums = [m.span() for m in re.finditer(r"(?<![\w.])-?\d[\d.e+-]*", text)]
        a, b = draw(st.sampled_from(nums))
        text = text[:a] + draw(st.sampled_from(BAD_VALUES)) + text[b:]
        return text.encode()
    raw = text.encode()
    if kind == "truncate":
        return raw[:draw(st.integers(0, len(raw) - 1))]
    if kind == "bytes":
        at = draw(st.integers(0, len(raw)))
        return raw[:at] + draw(st.binary(min_size=1, max_size=8)) + raw[at:]
    lines = raw.split(b"\n")
    k = draw(st.integers(0, len(lines) - 1))
    if kind == "drop_line":
        del lines[k]
    else:
        lines.insert(k, lines[k])
    return b"\n".join(lines)


@settings(max_examples=300, **SETTINGS)
@given(data=mutated_scene())
def test_a_mutated_scene_is_valid_or_refused_in_one_line(tmp_path, data):
    TRIED["scenes"] += 1
    f = tmp_path / "scene.toml"
    f.write_bytes(data)
    code, err = gemlab("check", f)
    one_clear_line(code, err)
    if code == 2:  # and a run of it writes nothing
        out = tmp_path / "never.h5"
        code, err = gemlab("run", f, "--out", out, "--quiet")
        one_clear_line(code, err)
        assert code == 2 and not out.exists() and not list(tmp_path.glob("never.h5*"))


FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                   st.floats(0.05, 9.0), st.sampled_from([0.0, -0.5, 1e308, 5e-324]))


@st.composite
def packing_csv(draw) -> bytes:
    n = draw(st.integers(0, 12))
    rows = []
    for _ in range(n):
        x, y, r = draw(FLOATS), draw(FLOATS), draw(st.one_of(FLOATS, st.floats(0.2, 0.6)))
        rows.append(f"{x!r},{y!r},{r!r}")
    if rows and draw(st.booleans()):
        rows.append(rows[draw(st.integers(0, len(rows) - 1))])      # a duplicate disc
    if draw(st.booleans()):
        rows.append(draw(st.sampled_from(["1,2", "a,b,c", "1,2,3,4,5", "1;2;3", ",,",
                                          "1,2,0.5,2", "1e999,1,1"])))
    box = draw(st.sampled_from(["# box: 0 10 0 10", "# box: 0 10 0 10", "# box: 10 0 0 10",
                                "# box: 0 nan 0 10", "# box: 0 10", ""]))
    text = "\n".join([box, "x,y,r", *rows]).encode()
    if draw(st.booleans()):
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.binary(min_size=1, max_size=4)) + text[at:]
    return text


def csv_scene(tmp_path, csv: Path) -> Path:
    text = shipped("isotropic_paper", {"specimen": {"packing": str(csv)}})
    f = tmp_path / "from_csv.toml"
    f.write_text(text)
    return f


@settings(max_examples=300, **SETTINGS)
@given(data=packing_csv())
def test_a_made_up_packing_csv_is_valid_or_refused_in_one_line(tmp_path, data):
    TRIED["csv"] += 1
    csv = tmp_path / "p.csv"
    csv.write_bytes(data)
    code, err = gemlab("check", csv_scene(tmp_path, csv))
    one_clear_line(code, err)


def test_discs_outside_the_walls_and_duplicates_are_named(tmp_path):
    """Two of the cases by hand, with the reason each must give."""
    for rows, reason in ((["1,1,0.5", "12,5,0.5"], "outside"),
                         (["1,1,0.5", "1,1,0.5", "5,5,0.5"], "duplicate")):
        csv = tmp_path / "p.csv"
        csv.write_text("# box: 0 10 0 10\nx,y,r\n" + "\n".join(rows) + "\n")
        code, err = gemlab("check", csv_scene(tmp_path, csv))
        assert code == 2 and reason in err, err


@pytest.fixture(scope="module")
def cyclic_run(shared_cyclic_run):
    return shared_cyclic_run[1]


@st.composite
def broken_run_file(draw, good: bytes):
    kind = draw(st.sampled_from(["truncated", "random", "other_hdf5", "flipped"]))
    if kind == "truncated":
        return kind, good[:draw(st.integers(0, len(good) - 1))]
    if kind == "random":
        return kind, draw(st.binary(min_size=0, max_size=4096))
    if kind == "flipped":  # bytes of the superblock or the first metadata changed
        b = bytearray(good)
        at = draw(st.integers(0, min(4095, len(b) - 1)))
        b[at] ^= draw(st.integers(1, 255))
        return kind, bytes(b)
    return kind, b"other"


@settings(max_examples=100, **SETTINGS)
@given(data=st.data())
def test_a_broken_run_file_given_to_report_is_refused_in_one_line(tmp_path, cyclic_run, data):
    TRIED["runs"] += 1
    good = cyclic_run.read_bytes()
    kind, raw = data.draw(broken_run_file(good))
    f = tmp_path / "bad.h5"
    if kind == "other_hdf5":  # an HDF5 file of another program
        f.unlink(missing_ok=True)
        with h5py.File(f, "w") as h:
            h["data"] = np.arange(data.draw(st.integers(0, 50)))
            h.attrs["format"] = data.draw(st.sampled_from(["netcdf", "x", "gemlab"]))
    else:
        f.write_bytes(raw)
    out = tmp_path / "report"
    shutil.rmtree(out, ignore_errors=True)
    code, err = gemlab("report", f, "--out", out)
    if kind == "flipped" and code == 0:  # a byte HDF5 never reads (free space, padding)
        return
    assert code == 2, err
    one_clear_line(code, err)
    assert not out.exists()


@st.composite
def changed_run_file(draw, good: Path, tmp: Path) -> Path:
    """The good run file with one dataset, group or attribute removed or renamed."""
    f = tmp / "changed.h5"
    shutil.copy(good, f)
    with h5py.File(f, "r+") as h:
        names = []
        h.visit(names.append)
        attrs = [("/", a) for a in h.attrs] + [(n, a) for n in names for a in h[n].attrs]
        what = draw(st.sampled_from(["remove", "rename", "remove_attr"]))
        if what == "remove_attr":
            where, a = draw(st.sampled_from(attrs))
            del h[where].attrs[a]
        else:
            name = draw(st.sampled_from(names))
            if what == "rename":
                h.move(name, name + "_renamed")
            else:
                del h[name]
    return f


# each example runs four commands, one of them a 45-step run from the changed file: 20
# examples in the slow run, 2 in the default one
@pytest.mark.slow
@settings(max_examples=20, **{**SETTINGS, "deadline": None})
@given(data=st.data())
def test_a_run_file_with_a_part_removed_or_renamed_is_refused_in_one_line(tmp_path, cyclic_run,
                                                                         data):
    """report, export, info --verify and run --from: exit 0 (the part was not needed) or 2
    with one line, never a traceback, and nothing left behind."""
    removed_or_renamed(tmp_path, cyclic_run, data)


@settings(max_examples=2, **{**SETTINGS, "deadline": None})
@given(data=st.data())
def test_a_run_file_with_a_part_removed_or_renamed_is_refused_a_few_times(tmp_path, cyclic_run,
                                                                         data):
    """The small twin of the test above."""
    removed_or_renamed(tmp_path, cyclic_run, data)


def removed_or_renamed(tmp_path, cyclic_run, data):
    TRIED["runs"] += 1
    f = data.draw(changed_run_file(cyclic_run, tmp_path))
    scene = cyclic_run.with_suffix(".toml")
    for argv, made in ((["report", f, "--out", tmp_path / "rep"], tmp_path / "rep"),
                       (["export", f, "--vtk", tmp_path / "vtk"], tmp_path / "vtk"),
                       (["info", f, "--verify", "--quiet"], None),
                       (["run", scene, "--from", f, "--out", tmp_path / "from.h5", "--quiet"],
                        tmp_path / "from.h5")):
        code, err = gemlab(*argv)
        one_clear_line(code, err)
        if made is not None:
            if code == 2:
                assert not made.exists(), (argv, err)
            elif made.is_dir():
                shutil.rmtree(made)
            elif made.exists():
                made.unlink()


ODD_PATHS = ["", ".", "..", "/", "DIR", "DIR/", "FIFO", "SCENE", "missing/folder/x.h5",
             "x" * 300 + ".h5", "new\nline.h5", " ", "-", "a/../SCENE"]


@settings(max_examples=40, **SETTINGS)
@given(data=st.data())
def test_odd_output_paths_are_written_or_refused_in_one_line(tmp_path, data):
    """run, pack, export and report with odd --out paths: written, or refused with exit 2
    and one line; the scene is never changed, a folder or pipe never replaced."""
    import os
    TRIED["paths"] = TRIED.get("paths", 0) + 1
    scene = tmp_path / "s.toml"
    if not scene.exists():
        scene.write_text(BASE)
        (tmp_path / "DIR").mkdir()
        os.mkfifo(tmp_path / "FIFO")
        (tmp_path / "a").mkdir()
    before = scene.read_bytes()
    odd = data.draw(st.sampled_from(ODD_PATHS))
    path = {"SCENE": str(scene), "DIR": str(tmp_path / "DIR"), "DIR/": f"{tmp_path}/DIR/",
            "FIFO": str(tmp_path / "FIFO"), "a/../SCENE": f"{tmp_path}/a/../s.toml"}.get(
        odd, str(tmp_path / odd) if odd not in ("", "/", ".", "..") else odd)
    cmd = data.draw(st.sampled_from(["run", "run --overwrite", "pack", "report", "export"]))
    argv = {"run": ["run", scene, "--out", path, "--quiet"],
            "run --overwrite": ["run", scene, "--out", path, "--quiet", "--overwrite"],
            "pack": ["pack", scene, "--out", path],
            "report": ["report", tmp_path / "none.h5", "--out", path],
            "export": ["export", tmp_path / "none.h5", "--vtk", path]}[cmd]
    code, err = gemlab(*argv)
    one_clear_line(code, err)
    assert scene.read_bytes() == before
    assert (tmp_path / "DIR").is_dir() and (tmp_path / "FIFO").exists()
    assert not (tmp_path / "FIFO").is_file()
    if code == 0:
        Path(path).unlink()


def test_report_of_the_good_file_works(cyclic_run, tmp_path):
    """The broken files above are refused for what is wrong with them: the good one passes."""
    code, err = gemlab("report", cyclic_run, "--out", tmp_path / "r")
    assert code == 0, err


def test_zzz_inputs_tried(capsys):
    """Prints how many inputs the property tests above tried (run with -s)."""
    with capsys.disabled():
        print(f"\nhostile inputs tried: {TRIED}")
    assert sum(TRIED.values()) > 0
