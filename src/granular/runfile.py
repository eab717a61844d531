"""Crash-safe run files: one HDF5 file per solver run, appended to step by step.

A run file holds the scene text, the run's attributes, per-grain data written once
(``static``), and per loading step: scalars (one value per step), grain fields (one row
per grain), contact fields (a ragged number of rows per step) and wall fields (fixed
shape).  The layout is documented for h5py users in ``docs/runfile.md``.

Crash safety
------------
The writer uses HDF5's single-writer/multiple-reader (SWMR) mode: every dataset is
created up front (chunked, resizable along axis 0), then the file is switched to SWMR
mode, in which the library orders its metadata writes so that the file on disk is
consistent at every moment.  A step is made complete by writing, in this order, all of
its data (then flush), its entry of ``index/contact_offsets`` (then flush) and finally
the counter ``index/n_complete`` (then flush).  A reader trusts nothing beyond
``n_complete`` (and nothing beyond what the offsets and dataset lengths support), so a
writer killed at any point, even mid-write, leaves every completed step readable and no
half-written step counted.  The status (``running`` until ``finish``) is a dataset too,
because attributes cannot be changed in SWMR mode.

Examples
--------
>>> with RunWriter("run.h5", scene_text=text, attrs={"solver": "gem"}, n_grains=n,
...                scalar_fields={"residual": np.float64},
...                grain_fields={"x": ((2,), np.float64)},
...                contact_fields={"i": ((), np.int32), "fn": ((), np.float64)},
...                wall_fields={}, static={"r": radii}) as w:   # doctest: +SKIP
...     w.append_step(scalars={"residual": 1e-9}, grains={"x": x},
...                   contacts={"i": i, "fn": fn}, walls={})
...     w.finish("complete")
>>> with open_run("run.h5") as run:                              # doctest: +SKIP
...     run.steps, run.step(-1)["grains"]["x"], run.field("grains", "x")
"""

from __future__ import annotations

import json
import math
import operator
import os
from pathlib import Path

import h5py
import numpy as np
import pandas as pd

from granular.errors import InputError
from granular.kernels import first_outside, row_hashes, step_hash

__all__ = [
    "FORMAT",
    "HOST",
    "FORMAT_VERSION",
    "STATUSES",
    "RunWriter",
    "RunFile",
    "RunIndexError",
    "open_run",
]

FORMAT = "gemlab-run"
FORMAT_VERSION = 3
#: Versions this reader opens: 1 had no ``host`` group (its wall times were scalars); 2 had
#: no checksums (one per step and field in ``index/checksums``, SHA-256 of the scene and of
#: the static arrays) and no declared ranges of its values.
READ_VERSIONS = (1, 2, 3)
#: The group of what differs between two runs of the same scene on the same machine: wall
#: times per step (``host/<name>``) and host attributes (machine, start time, resumes).
#: It is kept apart so that `RunFile.digest` of repeated runs is the same.
HOST = "host"

#: Values of ``status``: ``running`` is written at creation and means, once the writer is
#: gone, that the run was killed or crashed before it could record an end.
STATUSES = ("running", "complete", "failed", "interrupted")

_GROUPS = ("scalars", "grains", "contacts", "walls")
_RESERVED_ATTRS = ("format", "format_version", "n_grains", "checksums")
_STATUS_DTYPE = np.dtype("S16")
_REASON_BYTES = 1024
_REASON_DTYPE = np.dtype(f"S{_REASON_BYTES}")

# Chunking: per-step datasets aim at ~64 KiB chunks (at least one step, at most 1024
# steps per chunk); ragged contact datasets at ~256 KiB (1024 to 65536 rows per chunk).
_STEP_CHUNK_BYTES = 64 * 1024
_STEP_CHUNK_MAX_ROWS = 1024
_CONTACT_CHUNK_BYTES = 256 * 1024
_CONTACT_CHUNK_ROWS = (1024, 65536)
_CHUNK_CACHE_BYTES = 8 * 1024 * 1024
# The file format of HDF5 1.10, the oldest that supports SWMR (its "latest" format at
# the time), pinned so that files stay readable by any HDF5 >= 1.10.
_LIBVER = ("v110", "v110")
# Room a step needs beyond twice its data before it is written (chunk allocation, metadata)
_SPACE_MARGIN = 4 * 1024 * 1024


class RunIndexError(InputError, IndexError):
    """A step index outside the complete steps of a run file."""


class RunDamageError(InputError):
    """A run file whose data were changed after they were written: a checksum that fails,
    a value outside what its writer declared (a NaN, an index past the grains), or
    attributes and arrays that contradict one another. Names the dataset and the step."""


def _sha256(arr) -> str:
    import hashlib
    a = np.ascontiguousarray(np.asarray(arr))
    h = hashlib.sha256(f"{a.dtype.str}|{a.shape}|".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def _read_error(exc: BaseException) -> str:
    """What h5py says of raw data it cannot read, in one short line."""
    return f"it cannot be read: {' '.join(str(exc).split())[:160]}"


#: The checksum of ``index/checksums`` (granular.kernels.step_hash), named in its attribute
HASH_NAME = "gemlab-h64-2"
#: The checksums a reader checks: their names, to `step_hash`'s version (gemlab-h64-1: files
#: written before 2026-12-21 evening)
HASH_VERSIONS = {"gemlab-h64-1": 1, "gemlab-h64-2": 2}


# --------------------------------------------------------------------------- helpers


def _one_line(text: str, limit: int = 300) -> str:
    """Collapse `text` to one line of at most `limit` characters."""
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _encode_reason(reason: str) -> bytes:
    """UTF-8 bytes of `reason`, cut at a character boundary to fit the reason dataset."""
    raw = _one_line(reason, limit=_REASON_BYTES).encode("utf-8")
    if len(raw) > _REASON_BYTES:
        raw = raw[:_REASON_BYTES].decode("utf-8", errors="ignore").encode("utf-8")
    return raw


def _decode(value) -> str:
    """Text of a fixed-length bytes value, without its NUL padding."""
    if isinstance(value, np.ndarray):
        value = value.reshape(-1)[0]
    if isinstance(value, bytes | np.bytes_):
        return bytes(value).rstrip(b"\0").decode("utf-8", errors="replace")
    return str(value)


def _errno_of(exc: BaseException) -> int:
    """The errno of a failed write, from an OSError or HDF5's text ("errno = 28")."""
    import errno
    import re
    if isinstance(exc, OSError) and exc.errno:
        return exc.errno
    m = re.search(r"errno = (\d+)", str(exc))
    return int(m.group(1)) if m else errno.EIO


def _step_data(ds: dict, k: int, lo: int, hi: int) -> dict:
    """Step `k` of the datasets `ds` ({group: {name: dataset}}), its contact rows lo:hi, as
    `RunFile.step` returns it (the host group left out)."""
    return {
        "grains": {name: d[k] for name, d in ds["grains"].items()},
        "contacts": {name: d[lo:hi] for name, d in ds["contacts"].items()},
        "walls": {name: d[k] for name, d in ds["walls"].items()},
        "scalars": {name: d[k] for name, d in ds["scalars"].items()},
    }


def _check_name(name, what: str) -> str:
    if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
        raise ValueError(f"{what} name {name!r} is not a valid dataset name")
    return name


def _check_fields(fields: dict, what: str) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Normalise a ``{name: (tail_shape, dtype)}`` declaration."""
    out = {}
    for name, spec in dict(fields).items():
        _check_name(name, what)
        try:
            tail, dtype = spec
            tail = tuple(operator.index(d) for d in tail)
            dtype = np.dtype(dtype)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"{what} {name!r}: expected (tail_shape, dtype), got {spec!r}"
            ) from exc
        if any(d < 1 for d in tail):
            raise ValueError(f"{what} {name!r}: tail shape {tail} has a dimension < 1")
        if dtype.hasobject or dtype.kind not in "biufcSV":
            raise ValueError(f"{what} {name!r}: dtype {dtype} cannot be stored")
        out[name] = (tail, dtype)
    return out


def _step_chunk_rows(row_bytes: int) -> int:
    return max(1, min(_STEP_CHUNK_MAX_ROWS, _STEP_CHUNK_BYTES // max(1, row_bytes)))


def _contact_chunk_rows(row_bytes: int) -> int:
    lo, hi = _CONTACT_CHUNK_ROWS
    return max(lo, min(hi, _CONTACT_CHUNK_BYTES // max(1, row_bytes)))


def _as_field(value, shape: tuple, dtype: np.dtype, what: str) -> np.ndarray:
    """`value` as an array of exactly `shape`, cast to `dtype` (same-kind casts only)."""
    arr = np.asarray(value)
    if arr.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got {arr.shape}")
    if not np.can_cast(arr.dtype, dtype, casting="same_kind"):
        raise ValueError(f"{what}: cannot store dtype {arr.dtype} as {dtype}")
    return arr.astype(dtype, copy=False)


def _check_keys(given: dict, declared: dict, what: str) -> None:
    given_keys, declared_keys = set(given), set(declared)
    if given_keys != declared_keys:
        missing = sorted(declared_keys - given_keys)
        extra = sorted(given_keys - declared_keys)
        raise ValueError(f"{what}: missing fields {missing}, undeclared fields {extra}")


def _attr_value(value):
    """Check a run attribute; return it in a form h5py stores as a plain attribute."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool | int | float | str):
        return value
    raise ValueError(f"run attribute value {value!r} is not a str, int, float or bool")


# --------------------------------------------------------------------------- writer


class RunWriter:
    """Append-only, crash-safe writer of one run file.

    The file is created (an existing file at `path` is replaced), every dataset is
    created, the static data and the scene are written, and the file is switched to
    SWMR mode, all in the constructor.  From then on a reader may open the file at any
    time, and a writer killed at any point leaves every completed step readable.

    Parameters
    ----------
    path : str or os.PathLike
        File to create.
    scene_text : str
        Full text of the scene the run was made from.
    attrs : dict
        Run attributes (package version, solver, ...): str, int, float or bool values,
        stored as HDF5 attributes of the root group.  The names ``format``,
        ``format_version`` and ``n_grains`` are reserved.
    n_grains : int
        Number of grains (>= 1): the leading dimension of every grain field.
    scalar_fields : dict of str to dtype
        One value per step, e.g. ``{"iterations": np.int64, "residual": np.float64}``.
    grain_fields : dict of str to (tuple, dtype)
        Per step, shape ``(n_grains, *tail)``, e.g. ``{"x": ((2,), np.float64)}``.
    contact_fields : dict of str to (tuple, dtype)
        Per step, shape ``(n_contacts, *tail)`` with ``n_contacts`` varying from step to
        step but common to all contact fields of one step.
    wall_fields : dict of str to (tuple, dtype)
        Per step, fixed shape ``tail``, e.g. ``{"force": ((4, 2), np.float64)}``.
    static : dict of str to array_like
        Written once, any shape, e.g. ``{"r": radii}``.
    may_be_nan : names of float fields whose NaN is a value; every other float field is
        declared finite, and a reader refuses a non-finite value in it as damage.
    ranges : dict of field name to (lower, upper): integer fields whose values lie in
        ``[lower, upper)`` (e.g. contact indices); a reader refuses others as damage.
    checksums : a checksum of every field of every step (``index/checksums``, written
        before the step is counted) and the SHA-256 of the scene and of each static
        array (default). False only for the benchmark of their cost.

    Raises
    ------
    ValueError
        For an invalid field declaration, attribute or static array (before any file is
        created).
    OSError
        When the file cannot be created.

    Notes
    -----
    Any field set may be empty.  Use as a context manager: leaving the block on an
    exception without `finish` records ``failed`` (``interrupted`` for
    ``KeyboardInterrupt``/``SystemExit``) with the exception's one-line text.
    """

    def __init__(
        self,
        path,
        *,
        scene_text: str,
        attrs: dict,
        n_grains: int,
        scalar_fields: dict,
        grain_fields: dict,
        contact_fields: dict,
        wall_fields: dict,
        static: dict,
        host_fields: dict | None = None,
        host_attrs: dict | None = None,
        may_be_nan: tuple | set | frozenset = (),
        ranges: dict | None = None,
        checksums: bool = True,
    ):
        self.path = Path(path)
        n_grains = operator.index(n_grains)
        if n_grains < 1:
            raise ValueError(f"n_grains must be >= 1, got {n_grains}")
        if not isinstance(scene_text, str):
            raise ValueError("scene_text must be a str")
        run_attrs = {}
        for key, value in dict(attrs).items():
            if not isinstance(key, str) or not key:
                raise ValueError(f"run attribute name {key!r} is not a non-empty str")
            if key in _RESERVED_ATTRS:
                raise ValueError(f"run attribute name {key!r} is reserved")
            run_attrs[key] = _attr_value(value)
        self._n_grains = n_grains
        self._scalars = _check_fields(
            {name: ((), dt) for name, dt in dict(scalar_fields).items()}, "scalar field"
        )
        self._grains = _check_fields(grain_fields, "grain field")
        self._contacts = _check_fields(contact_fields, "contact field")
        self._walls = _check_fields(wall_fields, "wall field")
        self._host = _check_fields(
            {name: ((), dt) for name, dt in dict(host_fields or {}).items()}, "host field"
        )
        host_attrs = {_check_name(k, "host attribute"): _attr_value(v)
                      for k, v in dict(host_attrs or {}).items()}
        static_arrays = {}
        for name, value in dict(static).items():
            arr = np.asarray(value)
            if arr.dtype.hasobject or arr.dtype.kind not in "biufcSV":
                raise ValueError(f"static {name!r}: dtype {arr.dtype} cannot be stored")
            static_arrays[_check_name(name, "static")] = arr

        self._nan_ok = frozenset(may_be_nan)
        self._ranges = {name: (int(lo), int(hi)) for name, (lo, hi) in dict(ranges or {}).items()}
        self._declared = {"finite": [], "ranges": {}}  # what _declare wrote, for the summary
        self._checked = bool(checksums)
        self._file = None
        self._broken = False
        self._n_complete = 0
        self._n_rows = 0  # contact rows of the complete steps
        self._finished = False
        # NOTE: made under a temporary name and renamed once it is a valid SWMR file with
        # no steps, so that `path` is never a file that a kill left unreadable
        part = self.path.with_name(self.path.name + ".part")
        f = h5py.File(part, "w", libver=_LIBVER, rdcc_nbytes=_CHUNK_CACHE_BYTES)
        self._file = f
        try:
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = np.int64(FORMAT_VERSION)
            f.attrs["n_grains"] = np.int64(n_grains)
            f.attrs["checksums"] = self._checked
            for key, value in run_attrs.items():
                f.attrs[key] = value
            scene = f.create_dataset("scene", data=scene_text, dtype=h5py.string_dtype("utf-8"))
            if self._checked:
                scene.attrs["sha256"] = _sha256(np.frombuffer(scene_text.encode("utf-8"),
                                                              np.uint8))
            # Written now so that their storage exists before SWMR mode.
            self._status = f.create_dataset("status", data=np.array([b"running"], _STATUS_DTYPE))
            self._reason = f.create_dataset("reason", data=np.array([b""], _REASON_DTYPE))
            index = f.create_group("index")
            self._counter = index.create_dataset("n_complete", data=np.zeros(1, np.int64))
            self._offsets = index.create_dataset(
                "contact_offsets", shape=(1,), maxshape=(None,), chunks=(1024,),
                dtype=np.int64, fillvalue=-1,
            )
            self._offsets[0] = 0
            group = f.create_group("static")
            for name, arr in static_arrays.items():
                d = group.create_dataset(name, data=arr)
                if self._checked:
                    d.attrs["sha256"] = _sha256(arr)
            self._ds = {g: {} for g in (*_GROUPS, HOST)}
            for g, fields, lead in (
                ("scalars", self._scalars, ()),
                ("grains", self._grains, (n_grains,)),
                ("walls", self._walls, ()),
                (HOST, self._host, ()),
            ):
                group = f.create_group(g)
                if g == HOST:
                    for key, value in host_attrs.items():
                        group.attrs[key] = value
                for name, (tail, dtype) in fields.items():
                    row = lead + tail
                    rows = _step_chunk_rows(math.prod(row) * dtype.itemsize)
                    self._ds[g][name] = group.create_dataset(
                        name, shape=(0, *row), maxshape=(None, *row),
                        chunks=(rows, *row), dtype=dtype,
                    )
                    self._declare(self._ds[g][name], name, dtype)
            group = f.create_group("contacts")
            for name, (tail, dtype) in self._contacts.items():
                rows = _contact_chunk_rows(math.prod(tail) * dtype.itemsize)
                self._ds["contacts"][name] = group.create_dataset(
                    name, shape=(0, *tail), maxshape=(None, *tail),
                    chunks=(rows, *tail), dtype=dtype,
                )
                self._declare(self._ds["contacts"][name], name, dtype)
            # one checksum per step and field, in the order of the attribute "fields"
            self._sums = None
            if self._checked:
                self._sum_fields = [(g, name) for g in (*_GROUPS, HOST) for name in self._ds[g]]
                cols = max(1, len(self._sum_fields))
                self._sums = index.create_dataset(
                    "checksums", shape=(0, cols), maxshape=(None, cols),
                    chunks=(_step_chunk_rows(8 * cols), cols), dtype=np.uint64)
                self._sums.attrs["fields"] = " ".join(f"{g}/{n}" for g, n in self._sum_fields)
                self._sums.attrs["hash"] = HASH_NAME
                # the datasets' declarations again, in one attribute (one read, not 60)
                self._sums.attrs["checks"] = json.dumps(self._declared, sort_keys=True)
            f.flush()
            f.swmr_mode = True
            os.replace(part, self.path)
        except BaseException:
            f.close()
            self._file = None
            part.unlink(missing_ok=True)
            raise

    def _declare(self, ds, name: str, dtype: np.dtype) -> None:
        """What a reader may expect of the dataset's values: finite, within a range."""
        if not self._checked:
            return
        where = ds.name.lstrip("/")
        if dtype.kind in "fc" and name not in self._nan_ok:
            ds.attrs["finite"] = True
            self._declared["finite"].append(where)
        if name in self._ranges and dtype.kind in "iu":
            lo, hi = (int(v) for v in self._ranges[name])
            ds.attrs["lower"], ds.attrs["upper"] = np.int64(lo), np.int64(hi)
            self._declared["ranges"][where] = [lo, hi]

    # -- properties

    @property
    def n_steps(self) -> int:
        """Number of complete steps written so far."""
        return self._n_complete

    @property
    def broken(self) -> bool:
        """A write failed inside HDF5 (full disk, read-only file system): the steps before
        it are on disk and readable, but the HDF5 library cannot close this file safely,
        so `close` leaves it, and the process should end without HDF5's exit clean-up
        (gemlab's command does, with os._exit)."""
        return self._broken

    @property
    def status(self) -> str:
        """Status recorded in the file (``running`` until `finish`)."""
        return _decode(self._status[0]) if self._file is not None else "closed"

    # -- writing

    def _require_open(self) -> None:
        if self._broken:
            raise RuntimeError(f"{self.path}: run writer is broken by a failed write")
        if self._file is None:
            raise RuntimeError(f"{self.path}: run writer is closed")
        if self._finished:
            raise RuntimeError(f"{self.path}: run already finished")

    def append_step(self, *, scalars: dict, grains: dict, contacts: dict, walls: dict,
                    host: dict | None = None) -> int:
        """Write one step and make it complete.

        Parameters
        ----------
        scalars, grains, contacts, walls : dict of str to array_like
            One entry per declared field of the group, with the declared shape (contact
            fields: ``(n_contacts, *tail)``, the same ``n_contacts`` for all of them).
            Values are cast to the declared dtype (same-kind casts only).
        host : dict of str to float, optional
            One value per declared host field (wall times), stored apart from the data.

        Returns
        -------
        int
            0-based index of the step just made complete.

        Raises
        ------
        ValueError
            When the keys, shapes or dtypes do not match the declaration; nothing is
            written then.
        RuntimeError
            When the writer is closed or the run already finished.
        """
        self._require_open()
        data = {g: {} for g in (*_GROUPS, HOST)}
        host = {} if host is None else host
        _check_keys(host, self._host, "host")
        for name, (_, dtype) in self._host.items():
            data[HOST][name] = _as_field(host[name], (), dtype, f"host field {name!r}")
        _check_keys(scalars, self._scalars, "scalars")
        _check_keys(grains, self._grains, "grains")
        _check_keys(contacts, self._contacts, "contacts")
        _check_keys(walls, self._walls, "walls")
        for name, (_, dtype) in self._scalars.items():
            data["scalars"][name] = _as_field(scalars[name], (), dtype, f"scalar {name!r}")
        for name, (tail, dtype) in self._grains.items():
            data["grains"][name] = _as_field(
                grains[name], (self._n_grains, *tail), dtype, f"grain field {name!r}"
            )
        for name, (tail, dtype) in self._walls.items():
            data["walls"][name] = _as_field(walls[name], tail, dtype, f"wall field {name!r}")
        n_contacts = None
        for name, (tail, dtype) in self._contacts.items():
            arr = np.asarray(contacts[name])
            if n_contacts is None:
                n_contacts = arr.shape[0] if arr.ndim else -1
            data["contacts"][name] = _as_field(
                arr, (n_contacts, *tail), dtype, f"contact field {name!r}"
            )
        self._check_space(data)
        k = self._n_complete
        sums = None
        if self._sums is not None:
            sums = np.array([step_hash(data[g][name])[0] for g, name in self._sum_fields]
                            or [0], dtype=np.uint64)
        try:
            return self._write_inplace(k, data, sums)
        except (OSError, RuntimeError) as exc:
            # HDF5 reports a failed write() (full disk, quota, read-only file system) as
            # RuntimeError or OSError; after it the library cannot be trusted with this
            # file any more, so nothing else is written or flushed to it
            self._broken = True
            raise OSError(_errno_of(exc), _one_line(exc)) from None

    def _check_space(self, data: dict) -> None:
        """Refuse a step the disk has no room for, before writing any of it (the file then
        stays whole and closable): OSError(ENOSPC)."""
        import errno
        need = sum(np.asarray(a).nbytes for g in data.values() for a in g.values())
        need = 2 * need + _SPACE_MARGIN
        try:
            st = os.statvfs(self.path.parent)
        except OSError:
            return
        free = st.f_bavail * st.f_frsize
        if free < need:
            raise OSError(errno.ENOSPC, f"No space left on device ({free} bytes free, a step "
                                        f"needs about {need})")

    def _write_inplace(self, k: int, data: dict, sums=None) -> int:
        n_contacts = next((a.shape[0] for a in data["contacts"].values()), 0)
        # 1. The data, at positions derived from the complete steps only (a write cut
        #    short by an error is overwritten by the next step).  Datasets only grow:
        #    rows past the complete steps are ignored by readers.
        for g in ("scalars", "grains", "walls", HOST):
            for name, arr in data[g].items():
                ds = self._ds[g][name]
                if ds.shape[0] < k + 1:
                    ds.resize(k + 1, axis=0)
                ds[k] = arr
        start, stop = self._n_rows, self._n_rows + n_contacts
        for name, arr in data["contacts"].items():
            ds = self._ds["contacts"][name]
            if ds.shape[0] < stop:
                ds.resize(stop, axis=0)
            if n_contacts:
                ds[start:stop] = arr
        self._file.flush()
        # 2. The end of the step's contact rows, and the step's checksums.
        if self._offsets.shape[0] < k + 2:
            self._offsets.resize(k + 2, axis=0)
        self._offsets[k + 1] = stop
        if sums is not None:
            if self._sums.shape[0] < k + 1:
                self._sums.resize(k + 1, axis=0)
            self._sums[k] = sums
            self._sums.flush()
        self._offsets.flush()
        # 3. Last, the counter that makes the step complete.
        self._counter[0] = k + 1
        self._counter.flush()
        self._n_complete, self._n_rows = k + 1, stop
        return k

    def read_step(self, k: int) -> dict:
        """Complete step `k` as read back from the file (`RunFile.step`'s layout, without
        the host fields): what a run continues from, so that a run and its resumption
        start each step from the same stored values."""
        if self._file is None:
            raise RuntimeError(f"{self.path}: run writer is closed")
        if not 0 <= k < self._n_complete:
            raise IndexError(f"step {k} is not complete ({self._n_complete} steps)")
        lo, hi = int(self._offsets[k]), int(self._offsets[k + 1])
        return _step_data(self._ds, k, lo, hi)

    def finish(self, status: str, reason: str = "") -> None:
        """Record how the run ended, durably (the file stays open until `close`).

        Parameters
        ----------
        status : {"complete", "failed", "interrupted"}
        reason : str, optional
            One line explaining the status (kept to 1024 UTF-8 bytes).
        """
        if status not in STATUSES[1:]:
            raise ValueError(f"status must be one of {STATUSES[1:]}, got {status!r}")
        self._require_open()
        self._reason[0] = _encode_reason(reason)
        self._reason.flush()
        self._status[0] = status.encode("ascii")
        self._status.flush()
        self._finished = True

    def close(self) -> None:
        """Flush and close the file; idempotent.  Without `finish` the status stays
        ``running``, which readers take for a run that was cut short."""
        if self._file is not None and self._broken:
            self._file = None  # see `broken`: the library is not asked to write again
            return
        if self._file is not None:
            try:
                self._file.flush()
            finally:
                self._file.close()
                self._file = None

    def __enter__(self) -> "RunWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc is not None and self._file is not None and not self._finished:
                status = (
                    "interrupted"
                    if isinstance(exc, KeyboardInterrupt | SystemExit)
                    else "failed"
                )
                text = f"{exc_type.__name__}: {exc}" if str(exc) else exc_type.__name__
                try:
                    self.finish(status, text)
                except Exception:  # the file may be unusable: keep the original error
                    pass
        finally:
            self.close()

    def __repr__(self) -> str:
        return f"RunWriter({str(self.path)!r}, n_steps={self._n_complete})"


# --------------------------------------------------------------------------- reader


def require_record(rf) -> None:
    """Refuse a run file (granular.runfile.RunFile) that lacks what every gemlab record
    holds: the static radii and boundary flags, one per grain, and the positions of every
    step. RunDamageError (an InputError) names what is missing."""
    n = rf.n_grains
    for name in ("r", "boundary"):
        a = rf.static.get(name)
        if a is None:
            raise RunDamageError(f"{rf.path}: damaged run file: static/{name} is missing "
                                 "(every gemlab run file has it)")
        if np.shape(a) != (n,):
            raise RunDamageError(f"{rf.path}: damaged run file: static/{name} has shape "
                                 f"{np.shape(a)}, the run has {n} grains")
    if "x" not in rf.fields.get("grains", ()):
        raise RunDamageError(f"{rf.path}: damaged run file: grains/x is missing (every "
                             "gemlab run file has it)")


def open_run(path) -> "RunFile":
    """Open a run file for reading, whether its writer finished, crashed or still runs.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    RunFile

    Raises
    ------
    InputError
        One line naming the file and the reason: missing, not an HDF5 file, an HDF5 file
        of another program, an unsupported format version, truncated or corrupted.
    """
    return RunFile(path)


def _open_h5(path: Path) -> tuple[h5py.File, bool]:
    """Open `path` read-only; return the file and whether it was closed cleanly."""
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if not path.is_file():
        raise InputError(f"{path}: not a file")
    try:
        is_hdf5 = h5py.is_hdf5(path)
    except Exception as exc:
        raise InputError(f"{path}: cannot read ({_one_line(exc)})") from None
    if not is_hdf5:
        raise InputError(f"{path}: not an HDF5 file")
    try:
        # A cleanly closed file: the library checks it against truncation.
        return h5py.File(path, "r"), True
    except Exception as exc:
        first_error = _one_line(exc)
    truncated = "truncated file" in first_error
    if not _open_for_writing(path):
        # closed by its writer, yet unreadable: damaged after the fact (a cut copy, ...)
        if truncated:
            raise InputError(f"{path}: truncated HDF5 file ({first_error})")
        raise InputError(f"{path}: corrupted HDF5 file ({first_error})")
    if os.environ.get(_PROBE_ENV) != "1":
        _probe(path, "truncated HDF5 file" if truncated else "corrupted or incomplete HDF5 file")
    try:
        # A file whose SWMR writer still runs or was killed: only SWMR read opens it.
        f = h5py.File(path, "r", swmr=True)
    except Exception:
        if truncated:
            raise InputError(f"{path}: truncated HDF5 file ({first_error})") from None
        # E.g. a writer killed before its first step could be made crash-safe.
        raise InputError(f"{path}: corrupted or incomplete HDF5 file ({first_error})") from None
    if truncated:
        # NOTE: a writer that a full disk stopped leaves a file shorter than its superblock
        # says; its complete steps are on disk (checked by _check_data_on_disk). Any other
        # truncated file is refused.
        try:
            running = _decode(f["status"][0]) == "running"
        except Exception:
            running = False
        if not running:
            f.close()
            raise InputError(f"{path}: truncated HDF5 file ({first_error})")
    return f, False


def _open_for_writing(path: Path) -> bool:
    """Whether the superblock (version 2 or later, at the start of the file) has its file
    consistency flags set: a writer opened the file and never closed it (killed, crashed,
    still running, or stopped by a full disk)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(12)
    except OSError:
        return False
    return len(head) == 12 and head[:8] == b"\x89HDF\r\n\x1a\n" and head[8] >= 2 \
        and head[11] != 0


_PROBE_ENV = "GEMLAB_RUNFILE_PROBE"
#: Longest a probe of a file that was not closed cleanly may take [s].
PROBE_SECONDS = 10.0


def _probe(path: Path, what: str) -> None:
    """Open a file that was not closed cleanly in a child process first, with a time limit.

    NOTE: HDF5's SWMR reader takes data missing past the end of a file for data a live
    writer has not written yet, and waits for it without end (a file cut to 97 bytes
    did). A file killed while written is whole up to its last flush and opens at once; a
    truncated or corrupted one may not, and only a separate process can be stopped.
    """
    import subprocess
    import sys
    code = ("import sys\n"
            "from granular.errors import InputError\n"
            "from granular.runfile import open_run\n"
            "try:\n"
            "    open_run(sys.argv[1]).close()\n"
            "except InputError as e:\n"
            "    sys.stderr.write(str(e))\n"
            "    sys.exit(2)\n")
    env = {**os.environ, _PROBE_ENV: "1"}
    try:
        res = subprocess.run([sys.executable, "-c", code, str(path)], env=env,
                             capture_output=True, text=True, timeout=PROBE_SECONDS)
    except subprocess.TimeoutExpired:
        raise InputError(f"{path}: {what} (reading it does not end: HDF5 waits for data past "
                         "the end of the file)") from None
    if res.returncode == 2:
        raise InputError(_one_line(res.stderr))
    if res.returncode != 0:
        last = res.stderr.strip().splitlines()[-1:] or ["no message"]
        raise InputError(f"{path}: {what} ({_one_line(last[0])})")


class RunFile:
    """A run file opened for reading; see `open_run`.

    Only complete steps are visible: ``n_steps`` is fixed when the file is opened (open
    it again to see steps a live writer added since).

    Attributes
    ----------
    path : pathlib.Path
    scene_text : str
    attrs : dict
        Run attributes given to the writer (without ``format``, ``format_version`` and
        ``n_grains``).
    n_grains : int
    n_steps : int
        Number of complete steps.
    status : str
        ``complete``, ``failed``, ``interrupted``, or ``running`` when the writer never
        finished (killed or crashed, or still running).
    reason : str
    static : dict of str to numpy.ndarray
    steps : pandas.DataFrame
        One row per complete step: column ``step`` (0-based, also the index) and one
        column per scalar field.
    fields : dict of str to list of str
        Field names of each group (``scalars``, ``grains``, ``contacts``, ``walls``).
    contact_offsets : numpy.ndarray
        int64, length ``n_steps + 1``: the contact rows of step k are
        ``contact_offsets[k]:contact_offsets[k + 1]``.
    """

    def __init__(self, path):
        self.path = Path(path)
        self._file = None
        f, clean = _open_h5(self.path)
        self._file = f
        try:
            self._check_format()
            self._read(clean)
        except InputError:
            self.close()
            raise
        except Exception as exc:  # whatever a damaged file makes h5py raise
            self.close()
            raise InputError(
                f"{self.path}: corrupted run file ({type(exc).__name__}: {_one_line(exc)})"
            ) from None

    def _check_format(self) -> None:
        attrs = self._file.attrs
        fmt = attrs.get("format")
        if fmt is None:
            raise InputError(f"{self.path}: not a gemlab run file (no 'format' attribute)")
        fmt = _decode(fmt) if isinstance(fmt, bytes | np.bytes_ | np.ndarray) else str(fmt)
        if fmt != FORMAT:
            raise InputError(
                f"{self.path}: not a gemlab run file (format {fmt!r}, expected {FORMAT!r})"
            )
        version = attrs.get("format_version")
        try:
            version = operator.index(np.asarray(version).item())
        except (TypeError, ValueError):
            raise InputError(
                f"{self.path}: missing or invalid 'format_version' attribute"
            ) from None
        if version not in READ_VERSIONS:
            raise InputError(
                f"{self.path}: unsupported run-file format_version {version} "
                f"(this gemlab reads versions {', '.join(map(str, READ_VERSIONS))})"
            )
        self.format_version = version

    def _damage(self, where: str, why: str) -> RunDamageError:
        return RunDamageError(f"{self.path}: damaged run file: {where}: {why}")

    def _get(self, ds, sel, where: str):
        """ds[sel], a read that fails named as damage of `where`."""
        try:
            return ds[sel]
        except OSError as exc:
            raise self._damage(where, _read_error(exc)) from None

    def _read(self, clean: bool) -> None:
        f = self._file
        # The counter first: everything it counts was on disk before it was written.
        counter = f["index/n_complete"]
        n = int(self._get(counter, 0, "index/n_complete"))
        if n < 0:
            raise InputError(f"{self.path}: corrupted run file (n_complete = {n})")
        self.status = _decode(self._get(f["status"], 0, "status"))
        # NOTE: only a writer killed while it ran (status running, never closed) may leave
        # datasets or offsets short of its counter; in any other file that is damage
        settled = clean or self.status != "running"
        n_counted = n
        self._ds = {}
        groups = (*_GROUPS, HOST) if HOST in f else _GROUPS
        for g in groups:
            self._ds[g] = {}
            for name, obj in f[g].items():
                if isinstance(obj, h5py.Dataset):
                    if not clean:
                        obj.refresh()
                    self._ds[g][name] = obj
        offsets_ds = f["index/contact_offsets"]
        if not clean:
            offsets_ds.refresh()
        self.n_grains = int(np.asarray(f.attrs["n_grains"]).item())
        for name, ds in self._ds["grains"].items():
            if ds.ndim < 2 or ds.shape[1] != self.n_grains:
                held = ds.shape[1] if ds.ndim >= 2 else "no"
                raise self._damage(f"grains/{name}", f"it holds {held} grains, the attribute "
                                   f"n_grains says {self.n_grains}")
        for g in ("scalars", "grains", "walls", HOST):
            for name, ds in self._ds.get(g, {}).items():
                if settled and ds.shape[0] < n_counted:
                    raise self._damage(f"{g}/{name}", f"{ds.shape[0]} steps, the index counts "
                                       f"{n_counted} complete")
                n = min(n, ds.shape[0])
        offsets = np.asarray(self._get(offsets_ds, slice(0, n + 1), "index/contact_offsets"),
                             dtype=np.int64)
        if settled and offsets.shape[0] < n_counted + 1:
            raise self._damage("index/contact_offsets", f"{offsets.shape[0]} entries, the index "
                               f"counts {n_counted} complete steps")
        n = min(n, offsets.shape[0] - 1)
        # The longest prefix of steps whose contact rows exist.
        rows = min((ds.shape[0] for ds in self._ds["contacts"].values()), default=None)
        good = offsets >= 0
        if offsets.size:
            good[0] = offsets[0] == 0
        good[1:] &= np.diff(offsets) >= 0
        if rows is not None:
            good &= offsets <= rows
        bad = np.flatnonzero(~good)
        if bad.size and settled:
            k = int(bad[0])
            raise self._damage("index/contact_offsets", f"entry {k} ({int(offsets[k])}) does "
                               "not follow from the entries before it and the contact rows "
                               f"stored (step {max(k - 1, 0)})")
        if bad.size:
            n = min(n, int(bad[0]) - 1)
        self._sum_col, self._sums, self._last_step_rows = {}, None, None
        self.checksums = bool(f.attrs.get("checksums", False))
        if self.checksums:
            n = self._read_checksums(n, n_counted, settled, clean)
        if n < 0:
            raise InputError(f"{self.path}: corrupted run file (inconsistent contact offsets)")
        self.n_steps = n
        self.contact_offsets = offsets[: n + 1].copy()
        if not clean:
            self._check_data_on_disk()

        self.reason = _decode(self._get(f["reason"], 0, "reason"))
        if self.status not in STATUSES:
            raise InputError(f"{self.path}: corrupted run file (status {self.status!r})")
        self.attrs = {
            key: (value.item() if isinstance(value, np.generic) else value)
            for key, value in f.attrs.items()
            if key not in _RESERVED_ATTRS
        }
        self.scene_text = f["scene"].asstr()[()]
        if self.checksums:  # format 3: every checksum must be there
            for where, ds in (("scene", f["scene"]), *((f"static/{k}", d)
                                                       for k, d in f["static"].items())):
                if "sha256" not in ds.attrs:
                    raise self._damage(where, "its SHA-256 is missing")
        want = f["scene"].attrs.get("sha256")
        if want is not None and _sha256(np.frombuffer(self.scene_text.encode("utf-8"),
                                                      np.uint8)) != _decode(want):
            raise self._damage("scene", "the scene text does not match its SHA-256")
        self.static = {}
        for name, ds in f["static"].items():
            arr = self._get(ds, (), f"static/{name}")
            want = ds.attrs.get("sha256")
            if want is not None and _sha256(arr) != _decode(want):
                raise self._damage(f"static/{name}", "it does not match its SHA-256")
            self.static[name] = arr
        self._checks = self._read_declarations()
        self.host = ({key: (v.item() if isinstance(v, np.generic) else v)
                      for key, v in f[HOST].attrs.items()} if HOST in f else {})
        self.fields = {g: list(self._ds[g]) for g in self._ds}
        columns = {"step": np.arange(n, dtype=np.int64)}
        for g in ("scalars", HOST):
            for name, ds in self._ds.get(g, {}).items():
                columns[name] = self._rows(g, name, 0, n)
        # the scalars of every step, read and checked once here; `step` serves them
        self._scalars = {name: columns[name] for name in self._ds.get("scalars", {})}
        self.steps = pd.DataFrame(columns, index=pd.RangeIndex(n))

    def _read_declarations(self) -> dict:
        """What each dataset's writer declared of its values (files of format 3): {(group,
        name): (finite, (lower, upper) or None)}. From the one attribute ``checks`` of
        index/checksums where the writer wrote it (an attribute read costs about 0.1 ms),
        otherwise from each dataset's attributes ``finite``, ``lower`` and ``upper``."""
        checks = {}
        summary = self._file["index/checksums"].attrs.get("checks") if self.checksums \
            else None
        if summary is not None:
            try:
                declared = json.loads(_decode(summary))
                finite = {tuple(w.split("/", 1)) for w in declared["finite"]}
                ranges = {tuple(w.split("/", 1)): (int(lo), int(hi))
                          for w, (lo, hi) in declared["ranges"].items()}
            except (ValueError, KeyError, TypeError, AttributeError):
                raise self._damage("index/checksums", "its attribute 'checks' is not the "
                                   "declaration a writer writes") from None
            for key in finite | set(ranges):
                if key[1:] == () or key[1] not in self._ds.get(key[0], {}):
                    raise self._damage("index/checksums", f"its attribute 'checks' names "
                                       f"{'/'.join(key)}, which the file does not hold")
                checks[key] = (key in finite, ranges.get(key))
            return checks
        for g, datasets in self._ds.items():
            for name, ds in datasets.items():
                a = ds.attrs
                finite = bool(a.get("finite", False))
                rng = (int(a["lower"]), int(a["upper"])) if "lower" in a and "upper" in a \
                    else None
                if finite or rng:
                    checks[(g, name)] = (finite, rng)
        return checks

    def _read_checksums(self, n: int, n_counted: int, settled: bool, clean: bool) -> int:
        """Read index/checksums (one per complete step and field); returns the steps they
        cover (n, or fewer for a killed writer's file)."""
        f = self._file
        if "index/checksums" not in f:
            raise self._damage("index/checksums", "missing (the file says it has checksums)")
        ds = f["index/checksums"]
        if not clean:
            ds.refresh()
        kind = _decode(ds.attrs.get("hash", b""))
        if kind not in HASH_VERSIONS:
            raise self._damage("index/checksums", f"checksums of an unknown kind {kind!r}")
        self._hash_version = HASH_VERSIONS[kind]
        names = _decode(ds.attrs.get("fields", b"")).split()
        self._sum_col = {tuple(name.split("/", 1)): k for k, name in enumerate(names)}
        for g in self._ds:
            for name in self._ds[g]:
                if (g, name) not in self._sum_col:
                    raise self._damage(f"{g}/{name}", "its checksums are missing")
        for g, name in self._sum_col:
            if name not in self._ds.get(g, {}):
                raise self._damage(f"{g}/{name}", "missing (its writer wrote it: "
                                   "index/checksums lists it)")
        if settled and ds.shape[0] < n_counted:
            raise self._damage("index/checksums", f"{ds.shape[0]} steps, the index counts "
                               f"{n_counted} complete")
        n = min(n, ds.shape[0])
        self._sums = np.asarray(self._get(ds, slice(0, n), "index/checksums"), np.uint64)
        return n

    def _check_data_on_disk(self) -> None:
        """Raise InputError if data of a complete step lies past the end of the file.

        A file never closed by its writer is opened in SWMR mode, in which HDF5 does not
        compare the file's length with its allocated space and reads zeros past the end
        of a truncated file.  (A killed writer does not truncate: whatever it wrote is in
        the file.)  Metadata past the end fails HDF5's checksums; raw data has none, so
        check that every chunk holding rows of complete steps, and every contiguous
        dataset, ends inside the file.
        """
        f, size = self._file, os.path.getsize(self.path)
        n_rows = int(self.contact_offsets[-1])
        chunked = [("index/contact_offsets", f["index/contact_offsets"], self.n_steps + 1)]
        for g, datasets in self._ds.items():
            needed = n_rows if g == "contacts" else self.n_steps
            chunked += [(f"{g}/{name}", ds, needed) for name, ds in datasets.items()]
        for where, ds, needed in chunked:
            beyond = []

            def visit(info, beyond=beyond, needed=needed):
                if info.chunk_offset[0] < needed and info.byte_offset + info.size > size:
                    beyond.append(info)

            if needed and hasattr(ds.id, "chunk_iter"):
                ds.id.chunk_iter(visit)
            elif needed:
                for i in range(ds.id.get_num_chunks()):
                    visit(ds.id.get_chunk_info(i))
            if beyond:
                self._truncated(where, size)
        contiguous = [("status", f["status"]), ("reason", f["reason"]),
                      ("index/n_complete", f["index/n_complete"])]
        contiguous += [(f"static/{name}", ds) for name, ds in f["static"].items()]
        for where, ds in contiguous:
            offset = ds.id.get_offset() if ds.chunks is None else None
            if offset is not None and offset + ds.id.get_storage_size() > size:
                self._truncated(where, size)

    def _truncated(self, where: str, size: int):
        raise InputError(
            f"{self.path}: truncated run file ({where} has data past the end of the file "
            f"at {size} bytes)"
        )

    # -- access

    def _require_open(self) -> None:
        if self._file is None:
            raise RuntimeError(f"{self.path}: run file is closed")

    def step(self, k) -> dict:
        """Data of complete step `k`.

        Parameters
        ----------
        k : int
            0-based step index; negative values count from the end.

        Returns
        -------
        dict
            ``{"grains": {...}, "contacts": {...}, "walls": {...}, "scalars": {...}}``,
            each a dict of field name to numpy array (scalars as numpy scalars).

        Raises
        ------
        RunIndexError
            (an `InputError` and an `IndexError`) for `k` outside the complete steps.
        """
        self._require_open()
        k_in = operator.index(k)
        k = k_in + self.n_steps if k_in < 0 else k_in
        if not 0 <= k < self.n_steps:
            raise RunIndexError(
                f"{self.path}: step {k_in} out of range (the run has {self.n_steps} complete steps)"
            )
        lo, hi = int(self.contact_offsets[k]), int(self.contact_offsets[k + 1])
        out = {"scalars": {name: v[k] for name, v in self._scalars.items()}}
        for g in _GROUPS[1:]:
            a, b = (lo, hi) if g == "contacts" else (k, k + 1)
            out[g] = {name: (v if g == "contacts" else v[0])
                      for name in self._ds[g] for v in [self._rows(g, name, a, b)]}
        return out

    def _step_of_row(self, g: str, row: int) -> int:
        """The step that row `row` of a dataset of group g belongs to."""
        if g != "contacts":
            return row
        return int(np.searchsorted(self.contact_offsets, row, side="right")) - 1

    def _rows(self, g: str, name: str, a: int, b: int) -> np.ndarray:
        """Rows a:b of dataset g/name, checked: its checksum, and what its writer declared
        of its values (finite, within a range). Damage raises RunDamageError naming the
        dataset and the step."""
        arr = self._read_raw(g, name, a, b)
        self._check_rows(g, name, arr, a, b)
        return arr

    def _read_raw(self, g: str, name: str, a: int, b: int) -> np.ndarray:
        ds = self._ds[g][name]
        try:
            return ds[a:b]
        except OSError as exc:
            # the rows of the first chunk that fails (of the stored rows), to name its steps
            stored = int(self.contact_offsets[-1]) if g == "contacts" else self.n_steps
            lo, hi = a, max(a, b - 1)
            step = max(1, ds.chunks[0] if ds.chunks else 1)
            for r0 in range(a - a % step, b, step):
                try:
                    ds[max(r0, a):min(r0 + step, b)]
                except OSError:
                    lo, hi = r0, max(r0, min(r0 + step, stored) - 1)
                    break
            s0, s1 = self._step_of_row(g, lo), self._step_of_row(g, hi)
            where = f"step {s0}" if s0 == s1 else f"steps {s0} to {s1} (one chunk)"
            raise self._damage(f"{g}/{name}", f"{where}: {_read_error(exc)}") from None

    def _check_rows(self, g: str, name: str, arr: np.ndarray, a: int, b: int) -> None:
        finite, rng = self._checks.get((g, name), (False, None))
        col = self._sum_col.get((g, name))
        if col is not None:
            self._check_sums(g, name, arr, a, b, col, finite)
        elif finite and arr.size and not np.isfinite(np.add.reduce(arr, axis=None)):
            first = np.argwhere(~np.isfinite(arr))[0]
            self._not_finite(f"{g}/{name}", self._step_of_row(g, a + int(first[0])), arr)
        if rng is not None and (first := first_outside(arr, *rng)) >= 0:
            first = np.unravel_index(first, arr.shape)
            raise self._damage(f"{g}/{name}", f"step {self._step_of_row(g, a + int(first[0]))}"
                               f": value {arr[first].item()!r} is outside "
                               f"[{rng[0]}, {rng[1]})")

    def _one_step(self, a: int, b: int) -> int | None:
        """The step whose contact rows are exactly a:b, if any (the usual read)."""
        k = self._last_step_rows
        off = self.contact_offsets
        if k is None or not (k < len(off) - 1 and off[k] == a and off[k + 1] == b):
            k = int(np.searchsorted(off, a, side="right")) - 1
            if not (0 <= k < len(off) - 1 and off[k] == a and off[k + 1] == b):
                return None
            self._last_step_rows = k
        return k

    def _not_finite(self, where: str, step: int, part: np.ndarray):
        """Raise the damage of a non-finite value in `part`, the rows of `step`."""
        first = np.argwhere(~np.isfinite(part))[0]
        raise self._damage(where, f"step {step}: value {part[tuple(first)].item()!r} is not "
                           "finite")

    def _check_sums(self, g, name, arr, a, b, col, finite) -> None:
        """Each complete step within rows a:b of g/name against its stored checksum, and
        its floats finite where so declared: RunDamageError naming the step otherwise."""
        where = f"{g}/{name}"
        k = (a if b == a + 1 else None) if g != "contacts" else self._one_step(a, b)
        if k is not None:  # the usual read: one step
            h, bv = step_hash(arr, finite, self._hash_version)
            if h != int(self._sums[k, col]):
                raise self._damage(where, f"step {k}: the data do not match their checksum "
                                   "in index/checksums (one of the two was changed after it "
                                   "was written)")
            if bv >= 0:
                self._not_finite(where, k, arr)
            return
        if g != "contacts":
            got, nonfinite = row_hashes(arr, finite, self._hash_version)
            steps = np.arange(a, b)
            bad = np.flatnonzero(got != self._sums[a:b, col])
            bad_value = np.flatnonzero(nonfinite)
        else:
            off = self.contact_offsets
            s0 = int(np.searchsorted(off, a, side="left"))
            s1 = int(np.searchsorted(off, b, side="right")) - 1
            steps = np.arange(s0, s1)
            got = np.zeros(len(steps), np.uint64)
            nonfinite = np.zeros(len(steps), bool)
            for r, s in enumerate(steps):
                h, bv = step_hash(arr[off[s] - a:off[s + 1] - a], finite,
                                  self._hash_version)
                got[r], nonfinite[r] = h, bv >= 0
            bad = np.flatnonzero(got != self._sums[s0:s1, col])
            bad_value = np.flatnonzero(nonfinite)
        if bad.size:
            raise self._damage(where, f"step {int(steps[bad[0]])}: the data do not match "
                               "their checksum in index/checksums (one of the two was "
                               "changed after it was written)")
        if bad_value.size:
            s = int(steps[bad_value[0]])
            lo, hi = (s - a, s - a + 1) if g != "contacts" else \
                (int(self.contact_offsets[s]) - a, int(self.contact_offsets[s + 1]) - a)
            self._not_finite(where, s, arr[lo:hi])

    def verify(self, progress=None) -> dict:
        """Read every complete step of every dataset, checking it (see `_rows`); returns
        counts: {"steps", "values", "contact_rows", "checksums"} (checksums: whether the
        file has them, format 3). Raises RunDamageError at the first damage."""
        self._require_open()
        values = 0
        for k in range(self.n_steps):
            data = self.step(k)
            values += sum(np.size(v) for grp in data.values() for v in grp.values())
            if progress is not None:
                progress(k + 1, self.n_steps)
        for name in self._ds.get(HOST, {}):
            self._rows(HOST, name, 0, self.n_steps)
        return {"steps": self.n_steps, "values": values,
                "contact_rows": int(self.contact_offsets[-1]), "checksums": self.checksums}

    def field(self, group: str, name: str) -> np.ndarray:
        """One field over all complete steps.

        Parameters
        ----------
        group : {"grains", "walls", "scalars", "contacts"}
        name : str

        Returns
        -------
        numpy.ndarray
            Shape ``(n_steps, *shape_of_one_step)``, e.g. ``(n_steps, n_grains, 2)`` for
            ``field("grains", "x")``.  For ``contacts`` the rows of all complete steps
            concatenated, ``(contact_offsets[-1], *tail)``: split with
            ``contact_offsets``.

        Raises
        ------
        InputError
            For an unknown group or field.
        """
        self._require_open()
        if group not in self._ds:
            raise InputError(f"{self.path}: unknown group {group!r} (one of {list(_GROUPS)})")
        if name not in self._ds[group]:
            raise InputError(
                f"{self.path}: no {group} field {name!r} (fields: {sorted(self._ds[group])})"
            )
        stop = int(self.contact_offsets[-1]) if group == "contacts" else self.n_steps
        return self._rows(group, name, 0, stop)

    def digest(self) -> str:
        """SHA-256 of everything the run file holds outside the ``host`` group, as
        ``"sha256:<hex>"``: the attributes, scene, status and reason, and every dataset over
        the complete steps (each with its name, dtype and shape). Two runs of one scene,
        seed and solver on one machine have the same digest; a resumed run has the digest
        of the run that was never interrupted."""
        import hashlib
        self._require_open()
        f = self._file
        h = hashlib.sha256()

        def add(name: str, value) -> None:
            arr = np.ascontiguousarray(np.asarray(value))
            h.update(f"{name}|{arr.dtype.str}|{arr.shape}|".encode())
            h.update(arr.tobytes() if arr.dtype.kind != "O" else repr(arr.tolist()).encode())

        for key in sorted(f.attrs):
            add(f"attr/{key}", f.attrs[key])
        add("scene", self.scene_text.encode("utf-8"))
        add("status", self.status.encode())
        add("reason", self.reason.encode())
        add("index/n_complete", np.int64(self.n_steps))
        add("index/contact_offsets", self.contact_offsets)
        for name in sorted(f["static"]):
            add(f"static/{name}", f["static"][name][()])
        rows = int(self.contact_offsets[-1])
        for g in _GROUPS:
            stop = rows if g == "contacts" else self.n_steps
            for name in sorted(self._ds[g]):
                add(f"{g}/{name}", self._rows(g, name, 0, stop))
        return "sha256:" + h.hexdigest()

    def close(self) -> None:
        """Close the file; idempotent."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> "RunFile":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"RunFile({str(self.path)!r}, n_steps={self.n_steps}, status={self.status!r})"
            if hasattr(self, "status")
            else f"RunFile({str(self.path)!r})"
        )
