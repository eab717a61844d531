"""gemlab export --vtk: the files read back with VTK's own reader hold the run file's
values, and the .pvd series names every step's files."""
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import gemlab, shipped

from granular.runfile import open_run

vtk = pytest.importorskip("vtk", reason="VTK's Python package reads the files back")
from vtk.util.numpy_support import vtk_to_numpy

ROOT = Path(__file__).resolve().parents[2]


def read(f):
    r = vtk.vtkXMLPolyDataReader()
    r.SetFileName(str(f))
    r.Update()
    assert r.GetErrorCode() == 0, f
    return r.GetOutput()


def arr(data, name):
    a = data.GetArray(name)
    assert a is not None, name
    return vtk_to_numpy(a)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    text = shipped("undrained_cyclic_paper", {"specimen.n_discs": 40,
                                              "stages.-1.cyclic.cycles": 1})
    scene = d / "c.toml"
    scene.write_text(text)
    run = d / "c.h5"
    res = gemlab("run", scene, "--out", run, "--method", "twolevel", "--quiet")
    assert res.returncode == 0, res.stderr
    res = gemlab("export", run, "--vtk", d / "vtk")
    assert res.returncode == 0, res.stderr
    return run, d / "vtk"


def test_grains_hold_positions_radii_rotations_and_displacements(exported):
    run, out = exported
    with open_run(run) as rf:
        r = rf.static["r"]
        x0 = rf.step(0)["grains"]["x"]
        for k in (0, rf.n_steps // 2, rf.n_steps - 1):
            g = rf.step(k)["grains"]
            p = read(out / f"grains_{k:05d}.vtp")
            assert p.GetNumberOfPoints() == p.GetNumberOfVerts() == rf.n_grains
            pts = vtk_to_numpy(p.GetPoints().GetData())
            np.testing.assert_array_equal(pts[:, :2], g["x"])
            assert (pts[:, 2] == 0).all()
            pd = p.GetPointData()
            np.testing.assert_array_equal(arr(pd, "radius"), r)
            np.testing.assert_array_equal(arr(pd, "rotation"), g["w"])
            np.testing.assert_array_equal(arr(pd, "displacement")[:, :2], g["x"] - x0)
            np.testing.assert_array_equal(arr(pd, "rattler"), g["rattler"].astype(np.uint8))


def test_contacts_are_lines_with_their_forces_and_dissipation(exported):
    run, out = exported
    with open_run(run) as rf:
        k = rf.n_steps - 1
        s = rf.step(k)
        x, c, n_g = s["grains"]["x"], s["contacts"], rf.n_grains
        p = read(out / f"contacts_{k:05d}.vtp")
        m = len(c["i"])
        assert p.GetNumberOfLines() == m and p.GetNumberOfPoints() == 2 * m
        pts = vtk_to_numpy(p.GetPoints().GetData())[:, :2]
        cd = p.GetCellData()
        np.testing.assert_array_equal(arr(cd, "normal_force"), c["fn"])
        np.testing.assert_array_equal(arr(cd, "tangential_force"), c["ft"])
        np.testing.assert_array_equal(arr(cd, "dissipation"), c["dd"])
        np.testing.assert_array_equal(pts[0::2], x[c["i"]])
        disc = c["j"] < n_g
        np.testing.assert_array_equal(pts[1::2][disc], x[c["j"][disc]])
        # the force i exerts on j: p_n along the line from i to j, p_t across it
        f = arr(cd, "force")[:, :2]
        line = pts[1::2] - pts[0::2]
        n = line / np.linalg.norm(line, axis=1)[:, None]
        np.testing.assert_allclose((f * n).sum(1), c["fn"], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(n[:, 0] * f[:, 1] - n[:, 1] * f[:, 0], c["ft"],
                                   rtol=1e-12, atol=1e-9)
        # walls: the line goes to the wall it touches (j - N: left, right, bottom, top)
        wall = ~disc
        assert wall.any()
        toward = {0: (-1, 0), 1: (1, 0), 2: (0, -1), 3: (0, 1)}
        for e, jj in zip(n[wall], c["j"][wall] - n_g):
            np.testing.assert_allclose(e, toward[int(jj)], atol=1e-12)


def test_walls_and_the_time_series(exported):
    run, out = exported
    with open_run(run) as rf:
        k = rf.n_steps - 1
        w = rf.step(k)["walls"]
        p = read(out / f"walls_{k:05d}.vtp")
        assert p.GetNumberOfLines() == 4
        np.testing.assert_array_equal(arr(p.GetCellData(), "force"), w["force"])
        pts = vtk_to_numpy(p.GetPoints().GetData())[:, :2]
        xl, xr, yb, yt = w["position"]
        assert pts[:, 0].min() == xl and pts[:, 0].max() == xr
        assert pts[:, 1].min() == yb and pts[:, 1].max() == yt
        loading = rf.steps["loading_step"].to_numpy()
        pvd = ET.parse(out / "undrained_cyclic_paper.pvd").getroot()
        sets = pvd.find("Collection").findall("DataSet")
        assert len(sets) == 3 * rf.n_steps
        for part in ("grains", "contacts", "walls"):
            mine = [d for d in sets if d.get("group") == part]
            assert [int(d.get("timestep")) for d in mine] == list(loading)
            for d in mine:
                assert (out / d.get("file")).exists()


def test_bad_run_files_get_one_line(tmp_path):
    bad = tmp_path / "x.h5"
    bad.write_bytes(b"not an hdf5 file at all")
    res = gemlab("export", bad, "--vtk", tmp_path / "v")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.stderr and not (tmp_path / "v").exists()
