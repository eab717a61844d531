"""Disc packings: the paper's artificial polydisperse packing, CSV input/output, area measures.

A packing is plain arrays (`Packing`).  Input is validated here, once, where it enters: every
problem raises `granular.errors.InputError` with a one-line message naming the file (and the
line, for CSV) or the argument, and what is wrong.

Units are CGS throughout: lengths in cm, areas in cm^2.
"""

from __future__ import annotations

import math
import operator
import os
import re
from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial import cKDTree

from granular.errors import InputError

__all__ = [
    "Packing",
    "class_counts",
    "polydisperse",
    "read_csv",
    "write_csv",
    "solid_area",
    "void_ratio",
    "MAX_DISCS",
    "MAX_ATTEMPTS",
    "MAX_LENGTH",
    "MAX_SOLID_FRACTION",
]

MAX_DISCS = 2_000_000
"""Largest number of discs accepted from a file or generated [-]."""

MAX_ATTEMPTS = 1_000_000
"""Random positions tried for one disc before random sequential addition gives up [-]."""

MAX_SOLID_FRACTION = 0.7
"""Largest solid fraction `polydisperse` accepts (RSA jams well below it) [-]."""

MAX_LENGTH = 1.0e12
"""Largest |coordinate| or radius accepted [cm]; radii must also be >= 1 / MAX_LENGTH.  Keeps
squared distances far from overflow; no granular packing comes near it."""

_RSA_BLOCK = 65_536
"""Uniform pairs drawn from the generator per refill.  Part of the reproducibility contract:
changing it changes the packing produced for a given seed."""

_OVERLAP_LIMIT = 0.5
"""A file disc may overlap a neighbour or a wall by at most this fraction of the (smaller)
radius; more is taken as bad data [-]."""


@dataclass(frozen=True)
class Packing:
    """A disc packing: plain arrays.

    Parameters
    ----------
    x : (N, 2) centres [cm]
    r : (N,) radii [cm]
    boundary : (N,) bool, True for boundary discs (paper Fig. 4: boundary elements with the
        shape of granular elements, moved by the boundary control); all False when none [-]
    box : (xmin, xmax, ymin, ymax), the inside faces of the four straight walls, or None [cm]
    v : (N, 2) initial velocities [cm/s] and om : (N,) spins [rad/s, counter-clockwise], a
        file's vx, vy, omega columns (None: the file has none)
    """

    x: np.ndarray
    r: np.ndarray
    boundary: np.ndarray
    box: tuple[float, float, float, float] | None
    v: np.ndarray | None = None
    om: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of discs [-]."""
        return int(self.r.shape[0])


# --------------------------------------------------------------------------------------------
# argument validation (function inputs)
# --------------------------------------------------------------------------------------------


def _count(value, name: str) -> int:
    """An integer argument in [1, MAX_DISCS], else InputError."""
    lo, hi = 1, MAX_DISCS
    if isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be an integer, got {value!r}")
    try:
        k = operator.index(value)
    except TypeError:
        raise InputError(f"{name} must be an integer, got {value!r}") from None
    if k < lo or k > hi:
        raise InputError(f"{name} = {k} must be between {lo} and {hi:_}")
    return k


def _positive(value, name: str) -> float:
    """A positive finite real argument, else InputError."""
    if isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise InputError(f"{name} = {v!r} must be positive and finite")
    return v


def _list(d: np.ndarray, limit: int = 6) -> str:
    """A short printable form of an array of values."""
    if d.size <= limit:
        return str(d.tolist())
    return f"{d[:limit].tolist()[:-1]} ... ({d.size} values)".replace("] ...", ", ...]")


def _diameters(diameters) -> np.ndarray:
    """Diameter classes as a 1-D float array, positive and finite, else InputError."""
    try:
        d = np.asarray(diameters, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"diameters must be numbers in cm, got {diameters!r}") from None
    d = np.atleast_1d(d)
    if d.ndim != 1 or d.size == 0:
        raise InputError(f"diameters must be a non-empty 1-D list of numbers, got shape {d.shape}")
    if not np.all(np.isfinite(d)) or np.any(d <= 0.0):
        raise InputError(f"diameters must be positive and finite [cm], got {_list(d)}")
    if np.any(d > MAX_LENGTH) or np.any(d < 1.0 / MAX_LENGTH):
        raise InputError(f"diameters must be within [{1.0 / MAX_LENGTH:g}, {MAX_LENGTH:g}] cm, "
                         f"got {_list(d)}")
    return d


# --------------------------------------------------------------------------------------------
# class counts and the artificial packing
# --------------------------------------------------------------------------------------------


def class_counts(n: int, diameters) -> np.ndarray:
    """Disc counts per diameter class with (as nearly as integers allow) equal total area.

    The ideal count of class k is q_k = n (1/d_k^2) / sum_j (1/d_j^2); the counts are the
    floors of q_k plus one for each of the largest fractional remainders (ties to the earlier
    class) so that they sum exactly to n.  Every class gets at least one disc (taken, if needed,
    from the class furthest above its ideal count).

    Parameters
    ----------
    n : total number of discs, len(diameters) <= n <= 2_000_000 [-]
    diameters : (K,) class diameters [cm]

    Returns
    -------
    counts : (K,) int64 discs per class, in the order of `diameters`, summing to n [-]
    """
    d = _diameters(diameters)
    n = _count(n, "n")
    if n < d.size:
        raise InputError(f"n = {n} is smaller than the number of diameter classes ({d.size})")
    w = 1.0 / d**2
    q = n * w / w.sum()
    counts = np.floor(q).astype(np.int64)
    short = n - int(counts.sum())
    if short > 0:
        order = np.argsort(-(q - counts), kind="stable")
        counts[order[:short]] += 1
    while np.any(counts == 0):
        k0 = int(np.argmax(counts == 0))
        donors = np.where(counts > 1, counts - q, -np.inf)
        counts[int(np.argmax(donors))] -= 1
        counts[k0] += 1
    return counts


@numba.njit(cache=True)
def _rsa_fill(u, pos, r, i, i_end, attempts, max_attempts, xmin, xmax, ymin, ymax,
              xs, ys, rs, head, nxt, h, nx, ny):  # pragma: no cover - compiled
    """Place discs i..i_end-1 of radius r by random sequential addition.

    Consumes rows of the uniform block u from row pos on; a disc is accepted at the first
    candidate that lies fully inside the box and overlaps no disc already placed (touching is
    allowed).  Returns (i, pos, attempts, status): status 1 = all placed, 0 = block used up
    (refill and call again), 2 = disc i failed max_attempts times in a row.
    """
    spanx = (xmax - xmin) - 2.0 * r
    spany = (ymax - ymin) - 2.0 * r
    m = u.shape[0]
    while i < i_end:
        if attempts >= max_attempts:
            return i, pos, attempts, 2
        if pos >= m:
            return i, pos, attempts, 0
        cx = xmin + r + u[pos, 0] * spanx
        cy = ymin + r + u[pos, 1] * spany
        pos += 1
        attempts += 1
        if cx - r < xmin or cx + r > xmax or cy - r < ymin or cy + r > ymax:
            continue  # rounding at the edge: keep the disc exactly inside
        ix = min(int((cx - xmin) / h), nx - 1)
        iy = min(int((cy - ymin) / h), ny - 1)
        free = True
        for jx in range(max(ix - 1, 0), min(ix + 2, nx)):
            for jy in range(max(iy - 1, 0), min(iy + 2, ny)):
                j = head[jx * ny + jy]
                while j >= 0:
                    dx = xs[j] - cx
                    dy = ys[j] - cy
                    s = rs[j] + r
                    if dx * dx + dy * dy < s * s:
                        free = False
                        break
                    j = nxt[j]
                if not free:
                    break
            if not free:
                break
        if free:
            xs[i] = cx
            ys[i] = cy
            rs[i] = r
            c = ix * ny + iy
            nxt[i] = head[c]
            head[c] = i
            i += 1
            attempts = 0
    return i, pos, attempts, 1


def polydisperse(n: int, diameters, *, solid_fraction: float, aspect: float = 1.0,
                 seed: int) -> Packing:
    """The paper's artificial packing: discs placed at random without overlap in a box.

    n discs of the given diameters, with equal total area per class (`class_counts`), are
    placed by random sequential addition, largest discs first, in the box [0, W] x [0, H] with
    H = aspect W and W chosen so that total disc area / (W H) = solid_fraction.  Each disc is
    tried at uniform positions with the disc fully inside the box until it overlaps no disc
    already placed (touching allowed), at most `MAX_ATTEMPTS` times.  The only randomness is
    ``numpy.random.default_rng(seed)``: the same arguments give a bit-identical packing.

    Parameters
    ----------
    n : number of discs, 1 <= n <= 2_000_000 [-]
    diameters : (K,) class diameters, e.g. (0.6, 0.9, 1.2) [cm]
    solid_fraction : total disc area / box area, in (0, 0.7]; random placement jams around
        0.55-0.65 for the paper's polydispersity [-]
    aspect : box height / width H / W [-]
    seed : seed of numpy.random.default_rng, an integer >= 0 [-]

    Returns
    -------
    Packing with discs in placement order (largest class first), no boundary discs, and
    box = (0, W, 0, H) [cm].

    Raises
    ------
    InputError : bad arguments, a box too small for the largest disc, or a disc that cannot be
        placed after `MAX_ATTEMPTS` tries (solid fraction too high for random placement).
    """
    d = _diameters(diameters)
    n = _count(n, "n")
    phi = _positive(solid_fraction, "solid_fraction")
    if phi > MAX_SOLID_FRACTION:
        raise InputError(
            f"solid_fraction = {phi!r} must be in (0, {MAX_SOLID_FRACTION}]; random placement "
            f"jams around 0.55-0.65"
        )
    aspect = _positive(aspect, "aspect")
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    counts = class_counts(n, d)

    order = np.argsort(-d, kind="stable")  # largest first
    radii = 0.5 * d[order]
    counts = counts[order]
    r_all = np.repeat(radii, counts)
    a_solid = solid_area(r_all)
    width = math.sqrt(a_solid / (phi * aspect))
    height = aspect * width
    rmax = float(radii[0])
    if not max(width, height) <= MAX_LENGTH:
        raise InputError(
            f"box {width:.6g} x {height:.6g} cm is too large (sides <= {MAX_LENGTH:g} cm): "
            f"solid_fraction = {phi!r} or aspect = {aspect!r} is too extreme"
        )
    if 2.0 * rmax > min(width, height):
        raise InputError(
            f"box {width:.6g} x {height:.6g} cm is too small for a disc of diameter "
            f"{2.0 * rmax:.6g} cm (n = {n}, solid_fraction = {phi}, aspect = {aspect}); "
            f"use more discs, a lower solid_fraction or an aspect nearer 1"
        )

    h = 2.0 * rmax  # cell side >= any contact distance: neighbours lie in the 3 x 3 cells
    cap = 4 * n + 64  # at most this many cells (dilute packings): fewer, larger cells
    nx = max(1, min(int(width / h), cap))
    ny = max(1, min(int(height / h), cap // nx))
    head = np.full(nx * ny, -1, dtype=np.int64)
    nxt = np.full(n, -1, dtype=np.int64)
    xs = np.zeros(n)
    ys = np.zeros(n)
    rs = np.zeros(n)

    rng = np.random.default_rng(seed)
    u = rng.random((_RSA_BLOCK, 2))
    pos = 0
    i = 0
    for r_k, c_k in zip(radii.tolist(), counts.tolist()):
        i_end = i + c_k
        attempts = 0
        while True:
            i, pos, attempts, status = _rsa_fill(
                u, pos, r_k, i, i_end, attempts, MAX_ATTEMPTS, 0.0, width, 0.0, height,
                xs, ys, rs, head, nxt, h, nx, ny)
            if status == 1:
                break
            if status == 0:
                u = rng.random((_RSA_BLOCK, 2))
                pos = 0
                continue
            reached = solid_area(rs[:i]) / (width * height)
            raise InputError(
                f"solid_fraction = {phi} is too high for random placement: disc {i + 1} of {n} "
                f"(diameter {2.0 * r_k:g} cm) found no free place in {MAX_ATTEMPTS:_} attempts, "
                f"solid fraction reached {reached:.4f} (random sequential addition jams around "
                f"0.55-0.65 for this polydispersity); lower solid_fraction"
            )

    x = np.column_stack((xs, ys))
    return Packing(x=x, r=r_all, boundary=np.zeros(n, dtype=bool),
                   box=(0.0, float(width), 0.0, float(height)))


# --------------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------------

_BOX_RE = re.compile(r"#\s*box\s*:(.*)\Z", re.IGNORECASE)
_COLS = ("x", "y", "r", "boundary")
#: the columns a header may name after x, y, r, each at most once, in any order: the
#: boundary flag and a dynamic solver's initial velocities [cm/s] and spin [rad/s]
_OPTIONAL = ("boundary", "vx", "vy", "omega")
_TRUE = {"1", "1.0", "true"}
_FALSE = {"0", "0.0", "false"}


def _show(text: str, limit: int = 40) -> str:
    """A field as it appears in the file, quoted, escaped and cut to one short line."""
    s = repr(text)
    return s if len(s) <= limit else s[: limit - 4] + "...'"


def _number(field: str, where: str, col: str) -> float:
    """One numeric CSV field, finite, else InputError."""
    s = field.strip()
    if not s:
        raise InputError(f"{where}: {col} is empty")
    try:
        if "_" in s:
            raise ValueError
        v = float(s)
    except ValueError:
        raise InputError(f"{where}: {col} = {_show(s)} is not a number") from None
    if not math.isfinite(v):
        raise InputError(f"{where}: {col} = {s} is not finite")
    if abs(v) > MAX_LENGTH:
        raise InputError(f"{where}: {col} = {s} is out of range (|{col}| <= {MAX_LENGTH:g} cm)")
    return v


def _row_values(fields: list[str], where: str) -> tuple[float, float, float]:
    """x, y, r of one disc row, finite and r > 0, else InputError (the precise message)."""
    vx = _number(fields[0], where, "x")
    vy = _number(fields[1], where, "y")
    vr = _number(fields[2], where, "r")
    if vr <= 0.0:
        raise InputError(f"{where}: radius r = {fields[2].strip()} must be > 0")
    if vr < 1.0 / MAX_LENGTH:
        raise InputError(f"{where}: radius r = {fields[2].strip()} is too small "
                         f"(r >= {1.0 / MAX_LENGTH:g} cm)")
    return vx, vy, vr


def _read_text(path, name: str) -> str:
    """The file's text, strict UTF-8 (a leading BOM is dropped), else InputError."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except FileNotFoundError:
        raise InputError(f"{name}: file not found") from None
    except IsADirectoryError:
        raise InputError(f"{name}: is a directory, not a packing file") from None
    except PermissionError:
        raise InputError(f"{name}: permission denied") from None
    except OSError as exc:
        raise InputError(f"{name}: cannot read: {exc.strerror or exc}") from None
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise InputError(
            f"{name}: line {line}: not UTF-8 text (byte {raw[exc.start]:#04x}); "
            f"save the file as plain UTF-8 CSV"
        ) from None


def _parse_box(body: str, where: str) -> tuple[float, float, float, float]:
    """The four numbers of a '# box: xmin xmax ymin ymax' line, else InputError."""
    parts = body.replace(",", " ").split()
    if len(parts) != 4:
        raise InputError(
            f"{where}: malformed box line: expected '# box: xmin xmax ymin ymax' (4 numbers "
            f"in cm), got {len(parts)} values"
        )
    vals = []
    for name, p in zip(("xmin", "xmax", "ymin", "ymax"), parts):
        try:
            if "_" in p:
                raise ValueError
            v = float(p)
        except ValueError:
            raise InputError(
                f"{where}: malformed box line: {name} = {_show(p)} is not a number"
            ) from None
        if not math.isfinite(v) or abs(v) > MAX_LENGTH:
            raise InputError(f"{where}: malformed box line: {name} = {p} is not finite "
                             f"or out of range (|{name}| <= {MAX_LENGTH:g} cm)")
        vals.append(v)
    xmin, xmax, ymin, ymax = vals
    if not (xmin < xmax and ymin < ymax):
        raise InputError(
            f"{where}: malformed box line: need xmin < xmax and ymin < ymax, got "
            f"{xmin!r} {xmax!r} {ymin!r} {ymax!r}"
        )
    return (xmin, xmax, ymin, ymax)


def _check_box(name: str, x: np.ndarray, r: np.ndarray, boundary: np.ndarray,
               lines: np.ndarray, box: tuple[float, float, float, float], box_line: int) -> None:
    """Every granular disc centre inside the box and no wall overlap beyond half the radius.

    Boundary discs are the boundary itself (they frame the specimen, against or outside the
    walls, as `granular.state.frame_discs` places them) and are not checked.
    """
    xmin, xmax, ymin, ymax = box
    # signed distance from the centre to each wall inside face, positive inside
    gaps = np.column_stack((x[:, 0] - xmin, xmax - x[:, 0], x[:, 1] - ymin, ymax - x[:, 1]))
    bad = np.any(gaps < (_OVERLAP_LIMIT * r)[:, None], axis=1) & ~boundary
    if not np.any(bad):
        return
    k = int(np.argmax(bad))
    wall = int(np.argmin(gaps[k]))
    walls = (f"x = {xmin!r}", f"x = {xmax!r}", f"y = {ymin!r}", f"y = {ymax!r}")
    disc = f"disc at ({float(x[k, 0])!r}, {float(x[k, 1])!r}) with r = {float(r[k])!r}"
    if gaps[k, wall] < 0.0:
        what = f"has its centre outside the box of line {box_line}, beyond the wall {walls[wall]}"
    else:
        ov = float(r[k] - gaps[k, wall])
        what = (f"overlaps the wall {walls[wall]} (box of line {box_line}) by {ov:.6g} cm, "
                f"more than half its radius")
    raise InputError(f"{name}: line {lines[k]}: {disc} {what}")


def _first_duplicate(x: np.ndarray) -> tuple[int, int] | None:
    """(i, j), j < i, of the earliest disc i whose centre equals that of an earlier disc j."""
    order = np.lexsort((np.arange(x.shape[0]), x[:, 1], x[:, 0]))
    xs = x[order]
    same = np.all(xs[1:] == xs[:-1], axis=1)
    if not same.any():
        return None
    # in a run of equal centres the indices ascend: the first of the run is its earliest disc
    run_start = np.concatenate(([0], np.nonzero(~same)[0] + 1))
    first_of_run = np.repeat(order[run_start], np.diff(np.append(run_start, x.shape[0])))
    dup = np.nonzero(np.concatenate(([False], same)))[0]
    k = dup[np.argmin(order[dup])]
    return int(order[k]), int(first_of_run[k])


def _check_pairs(name: str, x: np.ndarray, r: np.ndarray, boundary: np.ndarray,
                 lines: np.ndarray) -> None:
    """No duplicate centres and no pair overlapping by more than half the smaller radius.

    Pairs of two boundary discs are exempt from the overlap test (a frame of boundary discs
    may overlap at its corners or on a short side); duplicate centres are rejected for all.

    A pair (i, j) is bad when |x_i - x_j| < r_i + r_j - 0.5 min(r_i, r_j) = max + 0.5 min,
    which is <= 1.5 max(r_i, r_j): every bad pair lies inside the ball of radius 1.5 r of its
    larger disc, so one ball query per disc finds them all.  Reports the bad pair whose later
    disc comes first in the file.  Exact duplicates are found first by sorting, and the ball
    queries run over the discs before the first duplicate only, in file order, stopping as soon
    as no later pair can come earlier: repeated rows cost O(N log N), not O(N^2).
    """
    n = x.shape[0]
    if n < 2:
        return
    best = None  # (later disc, earlier disc, distance)
    dup = _first_duplicate(x)
    if dup is not None:
        best = (dup[0], dup[1], 0.0)
    m = n if dup is None else dup[0]  # discs [0, m) have distinct centres
    tree = cKDTree(x[:m])
    reach = 1.5 * r[:m]
    chunk = 64  # grows to 16_384: bad data with many close discs stops after a small chunk
    max_pairs = 4_000_000
    start = 0
    while start < m:
        if best is not None and best[0] < start:
            break  # a bad pair found from later discs would have its later disc >= start
        idx = np.arange(start, min(start + chunk, m))
        start += chunk
        chunk = min(2 * chunk, 16_384)
        lengths = np.asarray(tree.query_ball_point(x[idx], reach[idx], return_length=True),
                             dtype=np.int64)
        cand = idx[lengths > 1]
        cl = lengths[lengths > 1]
        lo_k = 0
        while lo_k < cand.size:
            fit = int(np.searchsorted(np.cumsum(cl[lo_k:]), max_pairs, side="right"))
            hi_k = lo_k + max(1, fit)
            ii = cand[lo_k:hi_k]
            lists = tree.query_ball_point(x[ii], reach[ii])
            sizes = np.fromiter((len(a) for a in lists), dtype=np.int64, count=len(lists))
            jj = np.concatenate([np.asarray(a, dtype=np.int64) for a in lists])
            ii = np.repeat(ii, sizes)
            keep = ii != jj
            ii, jj = ii[keep], jj[keep]
            dist = np.hypot(x[ii, 0] - x[jj, 0], x[ii, 1] - x[jj, 1])
            lo = np.minimum(r[ii], r[jj])
            hi = np.maximum(r[ii], r[jj])
            badm = (dist < hi + (1.0 - _OVERLAP_LIMIT) * lo) & ~(boundary[ii] & boundary[jj])
            if np.any(badm):
                ii, jj, dist = ii[badm], jj[badm], dist[badm]
                later = np.maximum(ii, jj)
                k = int(np.argmin(later))
                found = (int(later[k]), int(ii[k] + jj[k] - later[k]), float(dist[k]))
                if best is None or found[0] < best[0]:
                    best = found
            lo_k = hi_k
    if best is None:
        return
    i, j, dist = best
    if dist == 0.0:
        raise InputError(
            f"{name}: line {lines[i]}: duplicate disc: same centre ({float(x[i, 0])!r}, "
            f"{float(x[i, 1])!r}) as the disc on line {lines[j]}"
        )
    ov = float(r[i] + r[j] - dist)
    raise InputError(
        f"{name}: line {lines[i]}: disc overlaps the disc on line {lines[j]} by {ov:.6g} cm, "
        f"more than half the smaller radius ({float(min(r[i], r[j])):.6g} cm)"
    )


def _check_values(name: str, rows: list[str], xs: list[float], ys: list[float],
                  rs: list[float], lines: list[int]):
    """Arrays x (N, 2), r (N,), line numbers (N,) of the parsed discs, after the checks the
    fast parsing path defers (finite, in range, r > 0); InputError for the first bad line."""
    x = np.column_stack((np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)))
    r = np.asarray(rs, dtype=float)
    line_arr = np.asarray(lines, dtype=np.int64)
    ok = (np.isfinite(x).all(axis=1) & np.isfinite(r) & (np.abs(x) <= MAX_LENGTH).all(axis=1)
          & (r <= MAX_LENGTH) & (r >= 1.0 / MAX_LENGTH))
    if not ok.all():
        k = int(line_arr[int(np.argmin(ok))])
        _row_values(rows[k - 1].rstrip("\r").strip().split(","), f"{name}: line {k}")
    return x, r, line_arr


def read_csv(path) -> Packing:
    """Read a packing from plain CSV.

    Accepted: blank lines and comment lines starting with '#' anywhere; at most one
    '# box: xmin xmax ymin ymax' comment (wall inside faces [cm]); an optional header line
    'x,y,r' or 'x,y,r,boundary' (whitespace and case tolerant) before the first disc, or one
    naming x,y,r and then any of boundary, vx, vy, omega (each at most once: a dynamic
    solver's initial velocities [cm/s] and spins [rad/s]); then one disc per line, 3
    numbers x,y,r [cm] or 4 with boundary 0/1 (also true/false), or the header's columns,
    all rows the same width.  A UTF-8 byte order mark is ignored.

    Parameters
    ----------
    path : the CSV file, str or os.PathLike [-]

    Returns
    -------
    Packing with x (N, 2) [cm], r (N,) [cm], boundary (N,) bool, box or None [cm].

    Raises
    ------
    InputError : one line naming the file, the line number and the reason: missing or
        unreadable file, non-UTF-8 bytes, no discs, wrong column count, a non-numeric or
        non-finite value, r <= 0, a boundary flag other than 0/1, a malformed box line,
        duplicate centres, two discs overlapping by more than half the smaller radius (not
        checked between two boundary discs), a granular disc whose centre is outside the box
        or that overlaps a wall by more than half its radius (boundary discs frame the box and
        are not checked against it), more than `MAX_DISCS` discs.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"packing file path must be a str or path, got {path!r}")
    name = os.fspath(path)
    text = _read_text(path, name)
    rows = text.split("\n")
    if rows and rows[-1] == "":
        rows.pop()  # final newline
    if not rows:
        raise InputError(f"{name}: the file is empty (no discs)")

    box = None
    box_line = 0
    ncol = 0  # 0 until the header or the first disc fixes it
    names: list[str] = []  # the columns, as the header or the first disc fixes them
    extra: dict[str, list[float]] = {}  # vx, vy, omega columns
    ncol_line = 0
    seen_header = False
    xs: list[float] = []
    ys: list[float] = []
    rs: list[float] = []
    bs: list[bool] = []
    lines: list[int] = []
    try:
        for lineno, raw in enumerate(rows, start=1):
            line = raw.rstrip("\r").strip()
            if not line:
                continue
            where = f"{name}: line {lineno}"
            if line.startswith("#"):
                m = _BOX_RE.match(line)
                if m:
                    if box is not None:
                        raise InputError(
                            f"{where}: a second box line (the first is on line {box_line})"
                        )
                    box = _parse_box(m.group(1), where)
                    box_line = lineno
                continue
            fields = line.split(",")
            if not lines and not seen_header:
                try:
                    float(fields[0].strip())
                except ValueError:
                    key = "".join(line.split()).lower()
                    names = _header(key, where, line)
                    ncol, ncol_line, seen_header = len(names), lineno, True
                    extra = {n: [] for n in names if n in ("vx", "vy", "omega")}
                    continue
            if ncol == 0:
                if len(fields) not in (3, 4):
                    raise InputError(
                        f"{where}: expected 3 values x,y,r or 4 values x,y,r,boundary, "
                        f"got {len(fields)}"
                    )
                ncol, ncol_line = len(fields), lineno
                names = list(_COLS[:ncol])
            elif len(fields) != ncol:
                cols = ",".join(names)
                src = "the header" if seen_header else "the first disc"
                key = "".join(line.split()).lower()
                if key.split(",")[:3] == ["x", "y", "r"]:
                    raise InputError(f"{where}: a second header line")
                raise InputError(
                    f"{where}: expected {ncol} values {cols} (as set by {src} on line "
                    f"{ncol_line}), got {len(fields)}"
                )
            if len(lines) >= MAX_DISCS:
                raise InputError(f"{where}: more than {MAX_DISCS:_} discs")
            try:  # fast path; finiteness and r > 0 are checked on the arrays below
                if "_" in line:
                    raise ValueError
                vx = float(fields[0])
                vy = float(fields[1])
                vr = float(fields[2])
            except ValueError:
                key = "".join(line.split()).lower()
                if key.split(",")[:3] == ["x", "y", "r"]:
                    raise InputError(
                        f"{where}: a second header line, or a header after the first disc"
                    ) from None
                vx, vy, vr = _row_values(fields, where)  # raises the precise message
            for k in range(3, ncol):
                col = names[k]
                if col != "boundary":
                    extra[col].append(_number(fields[k], where, col))
                    continue
                flag = fields[k].strip().lower()
                if flag in _TRUE:
                    bs.append(True)
                elif flag in _FALSE:
                    bs.append(False)
                else:
                    raise InputError(
                        f"{where}: boundary = {_show(fields[k].strip())} must be 0 or 1"
                    )
            xs.append(vx)
            ys.append(vy)
            rs.append(vr)
            lines.append(lineno)
    except InputError:
        _check_values(name, rows, xs, ys, rs, lines)  # an earlier line's error comes first
        raise

    if not lines:
        raise InputError(
            f"{name}: line {len(rows)}: no discs by the end of the file; it holds only "
            f"comments, blank lines or a header"
        )
    x, r, line_arr = _check_values(name, rows, xs, ys, rs, lines)
    boundary = np.asarray(bs, dtype=bool) if "boundary" in names else \
        np.zeros(r.size, dtype=bool)
    if box is not None:
        _check_box(name, x, r, boundary, line_arr, box, box_line)
    _check_pairs(name, x, r, boundary, line_arr)
    v = om = None
    if extra:
        zero = np.zeros(r.size)
        if "vx" in extra or "vy" in extra:
            v = np.column_stack((np.asarray(extra.get("vx", zero), float),
                                 np.asarray(extra.get("vy", zero), float)))
        if "omega" in extra:
            om = np.asarray(extra["omega"], float)
    return Packing(x=x, r=r, boundary=boundary, box=box, v=v, om=om)


def _header(key: str, where: str, line: str) -> list[str]:
    """The columns a header line names: x,y,r, then any of _OPTIONAL once each."""
    names = key.split(",")
    if names[:3] != ["x", "y", "r"]:
        raise InputError(
            f"{where}: expected the header 'x,y,r' or 'x,y,r,boundary' (then any of vx, vy, "
            f"omega) or a disc row of numbers, got {_show(line)}"
        )
    for n in names[3:]:
        if n not in _OPTIONAL:
            raise InputError(f"{where}: unknown column {_show(n)} in the header (known after "
                             f"x,y,r: {', '.join(_OPTIONAL)})")
    dup = [n for n in set(names) if names.count(n) > 1]
    if dup:
        raise InputError(f"{where}: column {dup[0]} named twice in the header")
    return names


_MAGIC = b"# gemlab packing"


def write_csv(path, packing: Packing) -> None:
    """Write a packing as plain CSV that `read_csv` reads back exactly.

    Layout::

        # gemlab packing, units: x, y, r in cm
        # box: xmin xmax ymin ymax          (only when packing.box is not None)
        x,y,r[,boundary][,vx,vy][,omega]    (',boundary' only when any boundary disc;
                                             the velocities when the packing has them)
        <one disc per line, floats at repr precision, boundary 0/1>

    Parameters
    ----------
    path : the file to write (overwritten), str or os.PathLike [-]
    packing : the packing; x (N, 2) [cm], r (N,) [cm], boundary (N,) bool, box [cm] or None

    Raises
    ------
    InputError : arrays of inconsistent shape, or the file cannot be written.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"packing file path must be a str or path, got {path!r}")
    name = os.fspath(path)
    x = np.asarray(packing.x, dtype=float)
    r = np.asarray(packing.r, dtype=float)
    b = np.asarray(packing.boundary, dtype=bool)
    if r.ndim != 1 or x.shape != (r.size, 2) or b.shape != r.shape:
        raise InputError(
            f"{name}: cannot write packing: shapes x {x.shape}, r {r.shape}, boundary {b.shape} "
            f"do not match (N, 2), (N,), (N,)"
        )
    out = ["# gemlab packing, units: x, y, r in cm"]
    if packing.box is not None:
        if len(packing.box) != 4:
            raise InputError(f"{name}: cannot write packing: box must be (xmin, xmax, ymin, ymax)")
        out.append("# box: " + " ".join(repr(float(v)) for v in packing.box))
    with_flags = bool(b.any())
    cols = [x[:, 0].tolist(), x[:, 1].tolist(), r.tolist()]
    head = ["x", "y", "r"]
    if with_flags:
        head.append("boundary")
        cols.append([str(int(f)) for f in b.tolist()])
    if packing.v is not None:
        head += ["vx", "vy"]
        cols += [np.asarray(packing.v, float)[:, 0].tolist(),
                 np.asarray(packing.v, float)[:, 1].tolist()]
    if packing.om is not None:
        head.append("omega")
        cols.append(np.asarray(packing.om, float).tolist())
    out.append(",".join(head))
    out.extend(",".join(v if isinstance(v, str) else repr(v) for v in row)
               for row in zip(*cols))
    out.append("")
    # written under a temporary name and renamed when whole: a kill or a full disk never
    # leaves a cut packing that looks complete
    tmp = f"{name}.part"
    try:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write("\n".join(out))
        os.replace(tmp, name)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise InputError(f"{name}: cannot write: {exc.strerror or exc}") from None


def is_packing_csv(path) -> bool:
    """Whether `path` starts as a packing file that `write_csv` writes."""
    try:
        with open(path, "rb") as fh:
            return fh.read(len(_MAGIC)) == _MAGIC
    except OSError:
        return False


# --------------------------------------------------------------------------------------------
# area measures
def cell_order(pk: Packing) -> Packing:
    """The same discs numbered in cell order: rows of square cells of the largest
    diameter, bottom to top, each row left to right (in a cell, the discs keep their order).

    Neighbours then sit near one another in memory, which a solver's pass over the pairs
    reads faster once a packing's arrays outgrow the processor's cache (16 to 25% a GEM
    iteration at 8,000 discs: docs/performance.md). Boundary flags move with their discs.
    """
    n = len(pk.r)
    if n == 0:
        return pk
    h = 2.0 * float(pk.r.max())
    x0, y0 = pk.x.min(axis=0)
    cx = np.floor((pk.x[:, 0] - x0) / h)
    cy = np.floor((pk.x[:, 1] - y0) / h)
    order = np.lexsort((np.arange(n), cx, cy))
    return Packing(pk.x[order].copy(), pk.r[order].copy(), pk.boundary[order].copy(), pk.box,
                   None if pk.v is None else pk.v[order].copy(),
                   None if pk.om is None else pk.om[order].copy())


# --------------------------------------------------------------------------------------------


def solid_area(r) -> float:
    """Total disc area sum pi r^2.

    Parameters
    ----------
    r : (N,) radii [cm]

    Returns
    -------
    area : total solid area [cm^2]
    """
    r = np.asarray(r, dtype=float)
    return float(np.pi * np.sum(r * r))


def void_ratio(r, area: float) -> float:
    """Void ratio e = (A - A_solid) / A_solid.

    Parameters
    ----------
    r : (N,) radii [cm]
    area : area inside the walls A [cm^2]

    Returns
    -------
    e : void ratio [-]
    """
    a_solid = solid_area(r)
    if a_solid <= 0.0:
        raise InputError("void_ratio: no solid area (no discs)")
    return (float(area) - a_solid) / a_solid
