"""`gemlab export RUN.h5 --vtk DIR`: a run as VTK PolyData files and a ParaView time series.

For every recorded step k it writes, in VTK's own XML format (written plainly, base64
binary, so that no VTK package is needed):
- `grains_k.vtp`: one point a grain (z = 0) with `radius` [cm], `rotation` [rad], `id`,
  `displacement` since the first recorded step [cm] (a vector), and where the run records
  them `rattler`, `velocity` [cm/s] and `angular_velocity` [rad/s];
- `contacts_k.vtp`: one line a contact, from grain i's centre to grain j's (the nearest
  image in a periodic cell) or to the wall it touches, with `force` (the force i exerts on
  j, p_n n + p_t t) [dyn], `normal_force` p_n and `tangential_force` p_t [dyn],
  `dissipation` (Eq. 24, of the step) [dyn cm] and `kind` (0 kept, 1 new, 2 opened, 3
  touched and opened in the step), when the run records contacts;
- `walls_k.vtp`: the four walls as lines with their `force` [dyn], when there are walls;
- `cell_k.vtp`: the periodic cell's outline (its four sides) as the step left it, in a
  run with a periodic cell;
- `NAME.pvd`: the collection ParaView opens, one time value a step (its loading step).
Glyph the grains with a sphere scaled by `radius` to see discs, as with a YADE export.
"""
from __future__ import annotations

import base64
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from granular.analysis import cell_outline, nearest_images
from granular.contact.kernels import WALL_NX, WALL_NY
from granular.errors import InputError, RunFileError
from granular.files import same_file
from granular.record import recorded_cell
from granular.runfile import open_run, require_record

__all__ = ["export_vtk"]

_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.int64): "Int64",
          np.dtype(np.int8): "Int8", np.dtype(np.uint8): "UInt8"}


def _array(name: str | None, a: np.ndarray, components: int = 1) -> str:
    """A DataArray in VTK's inline binary format: base64 of a UInt64 byte count followed
    by the little-endian values."""
    a = np.ascontiguousarray(a)
    if a.dtype == bool:
        a = a.astype(np.uint8)
    elif a.dtype.kind == "f":
        a = a.astype("<f8")
    elif a.dtype.kind in "iu" and a.dtype not in _TYPES:
        a = a.astype("<i8")
    raw = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
    data = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    label = f' Name="{name}"' if name else ""
    return (f'<DataArray type="{_TYPES[np.dtype(a.dtype.str.lstrip("<|"))]}"{label} '
            f'NumberOfComponents="{components}" format="binary">{data}</DataArray>')


def _xyz(p: np.ndarray) -> np.ndarray:
    return np.column_stack([p, np.zeros(len(p))]) if len(p) else np.zeros((0, 3))


def _polydata(points: np.ndarray, kind: str, point_data: dict, cell_data: dict) -> str:
    """A PolyData file: points (n, 2) and either one vertex a point or one line a pair of
    consecutive points (kind "verts" or "lines"); data: name -> (values, components)."""
    n = len(points)
    cells = n if kind == "verts" else n // 2
    size = 1 if kind == "verts" else 2
    conn = np.arange(n, dtype=np.int64)
    offs = np.arange(1, cells + 1, dtype=np.int64) * size

    def block(tag, data):
        if not data:
            return ""
        return f"<{tag}>" + "".join(_array(k, v, c) for k, (v, c) in data.items()) + \
            f"</{tag}>"
    counts = {"verts": 0, "lines": 0}
    counts[kind] = cells
    return ('<?xml version="1.0"?>\n<VTKFile type="PolyData" version="1.0" '
            'byte_order="LittleEndian" header_type="UInt64"><PolyData>'
            f'<Piece NumberOfPoints="{n}" NumberOfVerts="{counts["verts"]}" '
            f'NumberOfLines="{counts["lines"]}" NumberOfStrips="0" NumberOfPolys="0">'
            + block("PointData", point_data) + block("CellData", cell_data)
            + f"<Points>{_array(None, _xyz(points), 3)}</Points>"
            + f"<{kind.capitalize()}>{_array('connectivity', conn)}"
            + f"{_array('offsets', offs)}</{kind.capitalize()}>"
            + "</Piece></PolyData></VTKFile>\n")


def _contact_lines(x, r, c, period):
    """(2M, 2) line ends and (M, 2) unit normals n of the step's contacts."""
    i, j = c["i"].astype(np.int64), c["j"].astype(np.int64)
    n_grains = len(x)
    wall = j >= n_grains
    xi = x[i]
    branch = np.zeros_like(xi)
    jj = np.where(wall, 0, j)
    branch[~wall] = x[jj[~wall]] - xi[~wall]
    if period[0] > 0:  # the nearest image across a periodic box or cell
        branch[:, 0], branch[:, 1] = nearest_images(branch[:, 0], branch[:, 1], period)
    k = np.where(wall, j - n_grains, 0)
    nw = np.column_stack([WALL_NX[k], WALL_NY[k]])
    branch[wall] = r[i[wall], None] * nw[wall]
    norm = np.linalg.norm(branch, axis=1)
    n = branch / np.where(norm > 0, norm, 1.0)[:, None]
    ends = np.empty((2 * len(i), 2))
    ends[0::2], ends[1::2] = xi, xi + branch
    return ends, n


def _wall_lines(position):
    xl, xr, yb, yt = position
    corners = {"left": ((xl, yb), (xl, yt)), "right": ((xr, yb), (xr, yt)),
               "bottom": ((xl, yb), (xr, yb)), "top": ((xl, yt), (xr, yt))}
    return np.array([p for a in corners.values() for p in a], float)


def export_vtk(run_path, out_dir) -> tuple[Path, int]:
    """Write the run's recorded steps as VTK files and a .pvd series; returns (the .pvd
    path, steps written). The .pvd is written last: a cut-short export has none."""
    out = Path(out_dir)
    with open_run(run_path) as rf:
        require_record(rf)
        if rf.n_steps == 0:
            raise InputError(f"{run_path}: the run file has no recorded step to export")
        made = not out.exists()
        out.mkdir(parents=True, exist_ok=True)
        # NOTE: the steps go to a temporary folder inside `out` and are moved in once every
        # step has been read (and so checked): damage met on the way leaves `out` as it was
        tmp = Path(tempfile.mkdtemp(prefix=".export-", dir=out))
        try:
            entries = _write_steps(rf, tmp)
            for _, _, f in entries:
                _not_the_run(out / f, run_path)
            for _, _, f in entries:
                os.replace(tmp / f, out / f)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            if made:
                shutil.rmtree(out, ignore_errors=True)
            raise
        shutil.rmtree(tmp, ignore_errors=True)
    name = str(rf.attrs.get("scene_name", Path(run_path).stem))
    pvd = _not_the_run(out / f"{name}.pvd", run_path)
    body = "".join(f'<DataSet timestep="{t}" group="{part}" part="{n}" file="{f}"/>\n'
                   for t, part, f in entries
                   for n in [("grains", "contacts", "walls", "cell").index(part)])
    _write(pvd, '<?xml version="1.0"?>\n<VTKFile type="Collection" version="1.0" '
                f'byte_order="LittleEndian">\n<Collection>\n{body}</Collection>\n</VTKFile>\n')
    return pvd, rf.n_steps


def _write_steps(rf, out: Path) -> list:
    """Every recorded step's VTK files in `out` (each step read, and so checked, as it
    goes); returns the .pvd entries (loading step, part, file name)."""
    static = dict(rf.static)
    r = np.asarray(static["r"], float)
    period = np.asarray(static.get("period", np.zeros(2)), float)
    corner = np.asarray(static["box"], float)[[0, 2]] if "box" in static else None
    loading = rf.steps["loading_step"].to_numpy() if "loading_step" in rf.steps \
        else np.arange(1, rf.n_steps + 1)
    x0 = None
    entries = []
    for k in range(rf.n_steps):
        s = rf.step(k)
        g = s["grains"]
        x = np.asarray(g["x"], float)
        x0 = x if x0 is None else x0
        pd_ = {"radius": (r, 1), "rotation": (np.asarray(g["w"], float), 1),
               "id": (np.arange(len(x), dtype=np.int64), 1),
               "displacement": (_xyz(x - x0), 3)}
        if "rattler" in g:
            pd_["rattler"] = (np.asarray(g["rattler"], bool), 1)
        if "v" in g:
            pd_["velocity"] = (_xyz(np.asarray(g["v"], float)), 3)
        if "om" in g:
            pd_["angular_velocity"] = (np.asarray(g["om"], float), 1)
        files = {"grains": _polydata(x, "verts", pd_, {})}
        cell = recorded_cell(s["scalars"])
        if cell is not None:  # a periodic cell: this step's cell, its four sides as lines
            if corner is None:
                raise RunFileError(f"{rf.path}: static/box is missing: the periodic cell's "
                                   "corner is unknown")
            period = cell
            outline = cell_outline(corner, period)
            files["cell"] = _polydata(np.repeat(outline, 2, axis=0)[1:-1], "lines", {}, {})
        c = s["contacts"]
        if "fn" in c:
            ends, n = _contact_lines(x, r, c, period)
            t = np.column_stack([-n[:, 1], n[:, 0]])
            fn, ft = np.asarray(c["fn"], float), np.asarray(c["ft"], float)
            cd = {"force": (_xyz(fn[:, None] * n + ft[:, None] * t), 3),
                  "normal_force": (fn, 1), "tangential_force": (ft, 1)}
            if "dd" in c:
                cd["dissipation"] = (np.asarray(c["dd"], float), 1)
            if "kind" in c:
                cd["kind"] = (np.asarray(c["kind"], np.int8), 1)
            cd["i"], cd["j"] = (c["i"].astype(np.int64), 1), (c["j"].astype(np.int64), 1)
            files["contacts"] = _polydata(ends, "lines", {}, cd)
        w = s.get("walls", {})
        if "position" in w and np.asarray(w["position"]).shape == (4,):
            wd = {"force": (np.asarray(w["force"], float), 1)} if "force" in w else {}
            files["walls"] = _polydata(_wall_lines(np.asarray(w["position"], float)),
                                       "lines", {}, wd)
        for part, text in files.items():
            f = out / f"{part}_{k:05d}.vtp"
            _write(f, text)
            entries.append((int(loading[k]), part, f.name))
    return entries


def _not_the_run(path: Path, run_path) -> Path:
    """`path`, refused when it is the run file being exported."""
    if same_file(path, run_path):
        raise InputError(f"{path}: is the run file being exported; choose another --vtk")
    return path


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text, encoding="ascii")
    os.replace(tmp, path)
