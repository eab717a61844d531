"""Tests of granular.packing: class counts, the RSA packing, CSV input/output, area measures."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

import granular.packing as gp
from granular.errors import InputError
from granular.packing import (
    Packing,
    class_counts,
    polydisperse,
    read_csv,
    solid_area,
    void_ratio,
    write_csv,
)

D_PAPER = (0.6, 0.9, 1.2)  # 6, 9, 12 mm [cm]


# ------------------------------------------------------------------------------- class counts


def test_class_counts_equal_area_and_sum():
    d = np.array(D_PAPER)
    counts = class_counts(400, d)
    assert counts.sum() == 400
    assert counts.tolist() == [236, 105, 59]
    areas = counts * np.pi * d**2 / 4.0
    one_disc = np.pi * d.max() ** 2 / 4.0
    assert areas.max() - areas.min() <= one_disc


@pytest.mark.parametrize("n", [3, 4, 7, 10, 101, 999, 8000])
def test_class_counts_sum_and_at_least_one(n):
    counts = class_counts(n, D_PAPER)
    assert counts.sum() == n
    assert counts.min() >= 1


def test_class_counts_every_class_gets_one():
    # ideal count of the 10 cm class is far below 1: it still gets one disc
    counts = class_counts(3, (0.1, 0.2, 10.0))
    assert counts.tolist() == [1, 1, 1]
    counts = class_counts(5, (0.1, 10.0))
    assert counts.sum() == 5 and counts[1] == 1


@pytest.mark.parametrize(
    "n, d",
    [(2, D_PAPER), (0, D_PAPER), (3.0, D_PAPER), (True, D_PAPER), (10, ()), (10, (0.6, -1.0)),
     (10, (0.6, float("nan"))), (10, ("a",)), (gp.MAX_DISCS + 1, D_PAPER)],
)
def test_class_counts_bad(n, d):
    with pytest.raises(InputError):
        class_counts(n, d)


# ------------------------------------------------------------------------------- polydisperse


def _assert_valid(p: Packing, phi: float):
    xmin, xmax, ymin, ymax = p.box
    x, r = p.x, p.r
    assert x.shape == (p.n, 2) and r.shape == (p.n,) and p.boundary.shape == (p.n,)
    assert p.boundary.dtype == bool and not p.boundary.any()
    # fully inside the box
    assert np.all(x[:, 0] - r >= xmin) and np.all(x[:, 0] + r <= xmax)
    assert np.all(x[:, 1] - r >= ymin) and np.all(x[:, 1] + r <= ymax)
    # no overlaps, all pairs within reach checked independently
    pairs = cKDTree(x).query_pairs(2.0 * r.max() * (1 + 1e-9), output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    dist = np.hypot(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1])
    assert np.all(dist >= (r[i] + r[j]) * (1 - 1e-12))
    # solid fraction by construction of W
    area = (xmax - xmin) * (ymax - ymin)
    assert abs(solid_area(r) / area - phi) <= 1e-12


def test_polydisperse_valid_and_reproducible():
    phi = 0.55
    a = polydisperse(400, D_PAPER, solid_fraction=phi, seed=7)
    b = polydisperse(400, D_PAPER, solid_fraction=phi, seed=7)
    c = polydisperse(400, D_PAPER, solid_fraction=phi, seed=8)
    _assert_valid(a, phi)
    _assert_valid(c, phi)
    assert a.n == 400
    assert a.x.tobytes() == b.x.tobytes() and a.r.tobytes() == b.r.tobytes()
    assert a.box == b.box
    assert not np.array_equal(a.x, c.x)
    # class counts as class_counts, largest discs first
    counts = class_counts(400, D_PAPER)
    assert np.sum(a.r == 0.6) == counts[2]
    assert np.sum(a.r == 0.45) == counts[1]
    assert np.sum(a.r == 0.3) == counts[0]
    assert np.all(np.diff(a.r) <= 0.0)


def test_polydisperse_aspect_and_dense():
    phi = 0.6
    p = polydisperse(2000, D_PAPER, solid_fraction=phi, aspect=2.0, seed=1)
    _assert_valid(p, phi)
    xmin, xmax, ymin, ymax = p.box
    assert (xmin, ymin) == (0.0, 0.0)
    assert ymax == pytest.approx(2.0 * xmax, rel=1e-15)


def test_polydisperse_monodisperse_scalar_diameter():
    p = polydisperse(50, 1.0, solid_fraction=0.3, seed=0)
    _assert_valid(p, 0.3)
    assert np.all(p.r == 0.5)


def test_polydisperse_too_dense_raises(monkeypatch):
    monkeypatch.setattr(gp, "MAX_ATTEMPTS", 2_000)  # keep the failing run short
    with pytest.raises(InputError, match="too high for random placement.*reached 0\\.[0-9]+"):
        polydisperse(400, D_PAPER, solid_fraction=0.7, seed=0)


@pytest.mark.parametrize(
    "kwargs",
    [dict(n=0), dict(n=2.5), dict(n=gp.MAX_DISCS + 1), dict(solid_fraction=0.0),
     dict(solid_fraction=0.71), dict(solid_fraction=float("nan")), dict(aspect=0.0),
     dict(aspect=float("inf")), dict(diameters=(0.6, 0.0)), dict(seed=-1), dict(seed=1.5),
     dict(n=2, diameters=D_PAPER), dict(n=1, diameters=(1.0,), aspect=0.01)],
)
def test_polydisperse_bad_arguments(kwargs):
    args = dict(n=100, diameters=D_PAPER, solid_fraction=0.5, aspect=1.0, seed=0)
    args.update(kwargs)
    with pytest.raises(InputError) as exc:
        polydisperse(args.pop("n"), args.pop("diameters"), **args)
    assert "\n" not in str(exc.value)


# ------------------------------------------------------------------------------- CSV


def test_csv_round_trip_exact(tmp_path):
    rng = np.random.default_rng(3)
    n = 50
    r = 1.0 + rng.random(n) * 0.3  # [cm]
    x = np.column_stack((3.0 + np.arange(n) * 3.0 + rng.random(n), 2.0 * r + rng.random(n) / 3))
    boundary = rng.random(n) < 0.3
    box = (-0.1 / 3, 160.0 + math.pi, 1.0e-7 / 7, float(x[:, 1].max() + 2.0))
    p = Packing(x=x, r=r, boundary=boundary, box=box)
    path = tmp_path / "p.csv"
    write_csv(path, p)
    text = path.read_text()
    assert text.startswith("# gemlab packing, units: x, y, r in cm\n# box: ")
    assert "\nx,y,r,boundary\n" in text
    q = read_csv(path)
    assert q.x.tobytes() == x.tobytes()
    assert q.r.tobytes() == r.tobytes()
    assert np.array_equal(q.boundary, boundary)
    assert q.box == box
    # and write(read(write(p))) gives the same file
    path2 = tmp_path / "p2.csv"
    write_csv(path2, q)
    assert path2.read_bytes() == path.read_bytes()


def test_csv_round_trip_generated_no_box_no_boundary(tmp_path):
    p = polydisperse(300, D_PAPER, solid_fraction=0.5, seed=2)
    path = tmp_path / "gen.csv"
    write_csv(path, p)
    q = read_csv(str(path))
    assert q.x.tobytes() == p.x.tobytes() and q.r.tobytes() == p.r.tobytes()
    assert q.box == p.box and not q.boundary.any()
    assert "boundary" not in path.read_text()

    bare = Packing(x=p.x, r=p.r, boundary=p.boundary, box=None)
    write_csv(path, bare)
    text = path.read_text()
    assert "# box" not in text and text.splitlines()[1] == "x,y,r"
    q = read_csv(path)
    assert q.box is None and q.x.tobytes() == p.x.tobytes()


@pytest.mark.parametrize(
    "content",
    [
        "0,0,1\n3,0,1\n",  # no header, no comment
        " x , y , r \n0,0,1\n3,0,1\n",  # header with whitespace
        "X,Y,R\r\n0, 0, 1\r\n3 ,0 ,1\r\n",  # CRLF, case, spaces
        "\ufeff# made elsewhere\n\n# box: -2 5 -2 2\nx,y,r,boundary\n0,0,1,1\n3,0,1,0\n",
        "x,y,r,boundary\n0,0,1,true\n3,0,1,False\n",
        "0,0,1\n1.8,0,1\n",  # overlap 0.2 cm < half the radius: accepted
    ],
)
def test_csv_accepts(tmp_path, content):
    path = tmp_path / "ok.csv"
    path.write_bytes(content.encode("utf-8"))
    p = read_csv(path)
    assert p.n == 2 and p.x[0].tolist() == [0.0, 0.0] and p.r.tolist() == [1.0, 1.0]


def test_csv_box_and_flags_read(tmp_path):
    path = tmp_path / "ok.csv"
    path.write_text("# box: -2 5 -2 2\nx,y,r,boundary\n0,0,1,1\n3,0,1,0\n")
    p = read_csv(path)
    assert p.box == (-2.0, 5.0, -2.0, 2.0)
    assert p.boundary.tolist() == [True, False]


def test_csv_boundary_frame_outside_box_accepted(tmp_path):
    # boundary discs frame the box from outside and may overlap each other at a corner;
    # the granular discs inside are checked as usual
    path = tmp_path / "frame.csv"
    path.write_text("# box: 0 4 0 4\nx,y,r,boundary\n2,2,1,0\n-0.5,-0.5,0.5,1\n"
                    "0.1,-0.5,0.5,1\n4.5,2,0.5,1\n")
    p = read_csv(path)
    assert p.boundary.tolist() == [False, True, True, True]


BAD_CSV = [
    # id, bytes, line number expected in the message, a word of the reason
    ("non-utf8", b"x,y,r\n0,0,1\n\xff\xfe,0,1\n", 3, "UTF-8"),
    ("empty", b"# nothing\n\nx,y,r\n", 3, "no discs"),
    ("columns-2", b"0,0,1\n5,5\n", 2, "got 2"),
    ("columns-5", b"0,0,1,0,7\n", 1, "got 5"),
    ("columns-vs-header", b"x,y,r\n0,0,1\n5,5,1,0\n", 3, "got 4"),
    ("columns-trailing-comma", b"0,0,1\n5,5,1,\n", 2, "got 4"),
    ("non-numeric", b"0,0,1\n5,abc,1\n", 2, "not a number"),
    ("empty-field", b"0,0,1\n5,,1\n", 2, "empty"),
    ("underscore", b"0,0,1\n5,1_0,1\n", 2, "not a number"),
    ("bad-header", b"# c\na,b,c\n0,0,1\n", 2, "header"),
    ("second-header", b"x,y,r\n0,0,1\nx,y,r\n", 3, "header"),
    ("nan", b"0,0,1\n5,nan,1\n", 2, "not finite"),
    ("inf", b"0,0,1\n5,0,inf\n", 2, "not finite"),
    ("nan-after-bad-r", b"0,0,1\n5,nan,1\n9,0,-1\n", 2, "not finite"),
    ("out-of-range", b"0,0,1\n1e13,0,1\n", 2, "out of range"),
    ("r-tiny", b"0,0,1e-300\n", 1, "too small"),
    ("r-zero", b"0,0,0\n", 1, "must be > 0"),
    ("nan-before-bad-flag", b"0,0,1,0\n5,nan,1,0\n9,0,1,7\n", 2, "not finite"),
    ("nan-before-bad-columns", b"0,0,1\n5,0,inf\n9,0\n", 2, "not finite"),
    ("underscore-in-flag", b"x,y,r,boundary\n0,0,1,1_0\n", 2, "0 or 1"),
    ("r-negative", b"# c\n0,0,1\n5,0,-0.5\n", 3, "must be > 0"),
    ("boundary-flag", b"x,y,r,boundary\n0,0,1,0\n5,0,1,2\n", 3, "0 or 1"),
    ("duplicate", b"0,0,1\n5,5,1\n0,0,1\n", 3, "duplicate"),
    ("duplicate-block", b"0,0,1\n5,5,1\n" * 500, 3, "(0.0, 0.0) as the disc on line 1"),
    ("duplicate-centre-other-r", b"0,0,1\n5,5,1\n7,7,1\n5,5,0.5\n", 4, "duplicate"),
    ("overlap", b"0,0,1\n10,0,1\n1.2,0,1\n", 3, "overlaps the disc on line 1"),
    ("overlap-small-in-large", b"0,0,2\n1.0,0,0.5\n", 2, "overlaps"),
    ("box-centre-outside", b"# box: 0 10 0 10\n5,5,1\n11,5,1\n", 3, "centre outside the box"),
    ("box-wall-overlap", b"# box: 0 10 0 10\n5,5,1\n5,9.6,1\n", 3, "overlaps the wall y = 10"),
    ("box-malformed-count", b"# box: 0 10 0\n5,5,1\n", 1, "box"),
    ("box-malformed-number", b"# c\n# box: 0 ten 0 10\n5,5,1\n", 2, "xmax"),
    ("box-malformed-order", b"# box: 10 0 0 10\n5,5,1\n", 1, "xmin < xmax"),
    ("box-malformed-inf", b"# box: 0 inf 0 10\n5,5,1\n", 1, "not finite"),
    ("box-granular-outside", b"# box: 0 4 0 4\n-0.5,2,0.5,1\n2,5,0.5,0\n", 3, "centre outside"),
    ("boundary-duplicate", b"# box: 0 4 0 4\n-0.5,2,0.5,1\n-0.5,2,0.5,1\n", 3, "duplicate"),
    ("boundary-granular-overlap", b"x,y,r,boundary\n0,0,1,1\n1,0,1,0\n", 3, "overlaps"),
    ("box-twice", b"# box: 0 10 0 10\n# box: 0 10 0 10\n5,5,1\n", 2, "second box"),
    ("unknown-column", b"x,y,r,vz\n0,0,1,2\n", 1, "unknown column 'vz'"),
    ("column-twice", b"x,y,r,vx,vx\n0,0,1,2,2\n", 1, "vx named twice"),
    ("velocity-nan", b"x,y,r,vx,vy\n0,0,1,2,3\n5,5,1,nan,0\n", 3, "vx = nan is not finite"),
    ("velocity-text", b"x,y,r,omega\n0,0,1,fast\n", 2, "omega = 'fast' is not a number"),
    ("velocity-columns", b"x,y,r,vx,vy\n0,0,1,2\n", 2, "x,y,r,vx,vy"),
    ("second-velocity-header", b"x,y,r,omega\n0,0,1,2\nx,y,r,omega\n", 3, "header"),
]


@pytest.mark.parametrize(
    "data, line, reason", [c[1:] for c in BAD_CSV], ids=[c[0] for c in BAD_CSV]
)
def test_csv_rejects(tmp_path, data, line, reason):
    path = tmp_path / "bad.csv"
    path.write_bytes(data)
    with pytest.raises(InputError) as exc:
        read_csv(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: line {line}:"), msg
    assert reason in msg, msg


def test_csv_velocity_columns_round_trip(tmp_path):
    """A header may name vx, vy, omega after x,y,r (any order, each once); write_csv writes
    them back when the packing has them."""
    path = tmp_path / "v.csv"
    path.write_text("# box: 0 10 0 10\nx, y, r, omega, boundary, vy\n5,5,1,2.5,0,-3\n"
                    "0.5,5,0.5,0,1,0\n")
    p = read_csv(path)
    assert p.v.tolist() == [[0.0, -3.0], [0.0, 0.0]] and p.om.tolist() == [2.5, 0.0]
    assert p.boundary.tolist() == [False, True]
    write_csv(tmp_path / "w.csv", p)
    q = read_csv(tmp_path / "w.csv")
    for a in ("x", "r", "boundary", "v", "om"):
        assert np.array_equal(getattr(p, a), getattr(q, a))
    assert read_csv(tmp_path / "w.csv").box == p.box
    plain = tmp_path / "p.csv"
    plain.write_text("x,y,r\n5,5,1\n")
    assert read_csv(plain).v is None and read_csv(plain).om is None


def test_csv_rejects_too_many_discs(tmp_path, monkeypatch):
    monkeypatch.setattr(gp, "MAX_DISCS", 3)
    path = tmp_path / "big.csv"
    path.write_text("x,y,r\n" + "".join(f"{3 * k},0,1\n" for k in range(4)))
    with pytest.raises(InputError, match=r"big\.csv: line 5: more than 3 discs"):
        read_csv(path)


def test_csv_rejects_missing_and_empty_file(tmp_path):
    missing = tmp_path / "nope.csv"
    with pytest.raises(InputError, match=r"nope\.csv: file not found"):
        read_csv(missing)
    empty = tmp_path / "empty.csv"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match=r"empty\.csv: the file is empty"):
        read_csv(empty)
    with pytest.raises(InputError, match="is a directory"):
        read_csv(tmp_path)


# ------------------------------------------------------------------------------- areas


def test_solid_area_and_void_ratio_hand_example():
    r = np.array([1.0, 1.0])  # A_solid = 2 pi
    assert solid_area(r) == 2.0 * np.pi
    assert void_ratio(r, 4.0 * np.pi) == 1.0  # (4 pi - 2 pi) / 2 pi
    assert void_ratio(r, 2.0 * np.pi) == 0.0
    # 4 x 4 cm box with discs of radius 1 and 0.5: e = (16 - 1.25 pi) / (1.25 pi)
    r = [1.0, 0.5]
    assert void_ratio(r, 16.0) == pytest.approx(16.0 / (1.25 * np.pi) - 1.0, rel=1e-15)


def test_cell_order_renumbers_the_same_discs_row_by_row():
    pk = polydisperse(300, (0.6, 0.9, 1.2), solid_fraction=0.55, seed=2)
    c = gp.cell_order(pk)
    # the same discs: every (x, y, r) row once
    key = lambda p: np.lexsort((p.r, p.x[:, 1], p.x[:, 0]))  # noqa: E731
    a, b = key(pk), key(c)
    assert np.array_equal(pk.x[a], c.x[b]) and np.array_equal(pk.r[a], c.r[b])
    assert c.box == pk.box
    # rows of cells of the largest diameter, bottom to top, left to right in a row
    h = 2 * pk.r.max()
    x0, y0 = pk.x.min(axis=0)
    cell = np.floor((c.x[:, 1] - y0) / h) * 1e6 + np.floor((c.x[:, 0] - x0) / h)
    assert (np.diff(cell) >= 0).all() and np.diff(cell).max() > 0
    # neighbours near in number: the mean index gap of touching-range pairs shrinks
    def gap(p):
        i, j = np.array(sorted(cKDTree(p.x).query_pairs(2.4 * h / 2))).T
        return np.abs(i - j).mean()
    assert gap(c) < 0.2 * gap(pk)
    again = gp.cell_order(c)
    assert np.array_equal(again.x, c.x)


def test_scene_numbering_cells_gives_the_same_packing_and_forces_renumbered():
    from granular import analysis
    from granular.scene import parse_scene
    from granular.start import initial_state
    from conftest import shipped
    plain = parse_scene(shipped("isotropic_paper", {"specimen.n_discs": 200}))
    cells = parse_scene(shipped("isotropic_paper", {"specimen.n_discs": 200,
                                                    "specimen.numbering": "cells"}))
    assert plain.specimen.numbering == "placement" and cells.specimen.numbering == "cells"
    s0, s1 = initial_state(plain), initial_state(cells)
    # disc k of the cells numbering is disc perm[k] of the placement one
    where = {tuple(v): k for k, v in enumerate(s0.x)}
    perm = np.array([where[tuple(v)] for v in s1.x])
    assert sorted(perm) == list(range(s0.n))
    assert np.array_equal(s1.r, s0.r[perm])
    # squeezed so that discs overlap: the same contact forces, summed in another order
    for st in (s0, s1):
        st.x[:] = st.x * 0.9
        st.pairs = None
    from granular.contact.pairs import rebuild
    law = np.array([[1e8, 7e7, math.tan(math.radians(25)), 0.0], [1e8, 7e7, 0.0, 0.0]])
    for st in (s0, s1):
        st.pairs = rebuild(None, st.x, st.r, st.wall_pos, 4, 0.06, law, st.period)
    F0, F1 = analysis.residuals(s0), analysis.residuals(s1)
    assert s0.pairs.active().size == s1.pairs.active().size > 100
    assert np.allclose(F1, F0[perm], rtol=1e-12, atol=1e-9 * np.abs(F0).max())


def test_scene_numbering_unknown_is_refused():
    from pathlib import Path

    from granular.scene import parse_scene
    text = (Path(__file__).resolve().parents[2] / "scenes" / "isotropic_paper.toml").read_text()
    with pytest.raises(InputError, match="specimen.numbering: unknown numbering \"hilbert\""):
        parse_scene(text.replace("seed = 1", "seed = 1\nnumbering = \"hilbert\""))
