"""One envelope for every benchmark's JSON: what was measured, when, on which machine, by
which command and at which commit, around the benchmark's own rows.

    save(path, kind, data)   # benchmarks call this for --json
    load(path) -> dict       # the envelope: kind, date, machine, command, commit, data

`python benchmarks/results.py` renders every envelope in benchmarks/results/ into
docs/results.md, so a figure measured again is one command and one commit.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORMAT = 1


def machine() -> dict:
    """This machine, as a reader of a figure needs it: cores, CPU model, memory, Python, and
    its load average over the last minute when the figure was written (seconds measured
    beside other work are slower)."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = 0
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        pass
    try:
        load = round(os.getloadavg()[0], 2)
    except OSError:
        load = None
    return {"cores": os.cpu_count(), "cpu": model or platform.processor(), "load_average": load,
            "memory_gb": round(mem / 2 ** 30, 1), "python": platform.python_version(),
            "system": platform.system()}


def commit() -> str:
    """The checkout's commit, with "+changes" when the tree differs from it."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short=10", "HEAD"], cwd=ROOT,
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=ROOT, capture_output=True, text=True).stdout.strip()
        return head + ("+changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def command(argv=None) -> str:
    """The command that was run, as a reader would type it from the project's root."""
    argv = sys.argv if argv is None else argv
    script = Path(argv[0])
    try:
        script = script.resolve().relative_to(ROOT)
    except ValueError:
        pass
    return " ".join(["python", str(script), *argv[1:]])


def envelope(kind: str, data, *, cmd: str | None = None, date: str | None = None,
             note: str = "") -> dict:
    return {"format": FORMAT, "kind": kind,
            "date": date or _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": machine(), "command": cmd or command(), "commit": commit(),
            "note": note, "data": data}


def repo_path(path) -> str:
    """`path` as a results file names it: relative to the repository when inside it."""
    p = Path(path).resolve()
    return str(p.relative_to(ROOT) if p.is_relative_to(ROOT) else p)


def save(path, kind: str, data, *, note: str = "") -> Path:
    """Write `data` in its envelope to `path`, whole or not at all (a temporary beside it,
    then renamed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(envelope(kind, data, note=note), indent=1) + "\n")
    os.replace(tmp, path)
    return path


def load(path) -> dict:
    """The envelope of `path`; ValueError naming the file when it has none."""
    d = json.loads(Path(path).read_text())
    if not isinstance(d, dict) or d.get("format") != FORMAT or "kind" not in d:
        raise ValueError(f"{path}: not a benchmark result (no envelope of format {FORMAT}; "
                         "write it with benchmarks/results_io.save)")
    return d
