"""Output paths that never destroy inputs, and the lock that keeps one writer on a run file.

Every command that writes checks its output path here before it reads or writes anything
(`check_output_file`, `check_output_dir`): an empty path, a path that is not a regular
file (a folder, a device node, a pipe), or a file that is one of the command's inputs
(compared by device and inode, so that a hard link or a symbolic link is caught too) is
refused with one line, an `InputError` (exit status 2 in the command).

A run file is written by one process at a time (`RunLock`): an exclusive OS lock
(`fcntl.flock`) on ``RUN.h5.lock`` beside it, taken before the run file is looked at and
held until the run ends, by a run, a `--resume` and an `--overwrite` alike. The lock file
names its holder (process id, host, start time, command). The kernel releases the lock of a
process that dies however it dies, so a lock file left by a dead process is not held, and
the next writer takes it over.
"""
from __future__ import annotations

import datetime
import os
import socket
import stat
import sys
from pathlib import Path

from granular.errors import InputError

__all__ = ["check_output_file", "check_output_dir", "same_file", "RunLock"]


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISFIFO(mode):
        return "a pipe"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def same_file(a, b) -> bool:
    """Whether paths `a` and `b` name the same existing file (device and inode)."""
    try:
        sa, sb = os.stat(a), os.stat(b)
    except (OSError, ValueError):
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def _empty(path, option: str) -> None:
    if path is None or os.fspath(path) == "":
        raise InputError(f"{option}: an empty path; name the file or folder to write")


def check_output_file(path, *, inputs: dict, option: str = "--out",
                      what: str = "output file") -> Path:
    """The output file `path`, checked: not empty, not anything but a regular file when it
    exists, and none of `inputs` (a dict of what each input is, e.g. "the scene file", to
    its path; None values are skipped). Returns it as a Path; raises InputError."""
    _empty(path, option)
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise InputError(f"{p}: cannot look at the {what} ({e.strerror or e})") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise InputError(f"{p}: is {_kind(st.st_mode)}, not a {what}; {option} names the "
                         f"{what} to write")
    if st is not None:
        for name, q in inputs.items():
            if q is not None and same_file(p, q):
                raise InputError(f"{p}: is {name} of this command ({q}); writing the {what} "
                                 f"there would destroy it; choose another {option}")
    return p


def check_output_dir(path, *, option: str = "--out", what: str = "output folder") -> Path:
    """The output folder `path`, checked: not empty, a folder when it exists."""
    _empty(path, option)
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        return p
    except OSError as e:
        raise InputError(f"{p}: cannot look at the {what} ({e.strerror or e})") from None
    if not stat.S_ISDIR(st.st_mode):
        kind = "a file" if stat.S_ISREG(st.st_mode) else _kind(st.st_mode)
        raise InputError(f"{p}: is {kind}, not a folder; {option} names the {what} to write "
                         "into")
    return p


class RunLock:
    """The exclusive lock of one run file; a context manager.

    >>> with RunLock("run.h5"):   # doctest: +SKIP
    ...     ...                   # the only writer of run.h5 until the block ends

    Raises InputError on entry when another live process holds it, naming that process.
    """

    def __init__(self, run_path):
        self.run_path = Path(run_path)
        self.path = self.run_path.with_name(self.run_path.name + ".lock")
        self._fd = None

    def acquire(self) -> None:
        import fcntl
        for _ in range(20):  # the holder may remove the lock file between open and lock
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as e:
                raise InputError(f"{self.run_path}: cannot take the run file's lock "
                                 f"{self.path} ({e.strerror or e})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(fd)
                os.close(fd)
                raise InputError(f"{self.run_path}: in use by {holder}; wait for it to end "
                                 f"or stop it (its lock: {self.path})") from None
            except OSError as e:
                os.close(fd)
                raise InputError(f"{self.run_path}: cannot take the run file's lock "
                                 f"{self.path} ({e.strerror or e})") from None
            try:  # the file locked must still be the one at the path
                if os.fstat(fd).st_ino == os.stat(self.path).st_ino:
                    break
            except FileNotFoundError:
                pass
            os.close(fd)
        else:
            raise InputError(f"{self.run_path}: cannot take the run file's lock {self.path} "
                             "(it keeps being replaced)")
        started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        command = " ".join(os.path.basename(a) if k == 0 else a
                           for k, a in enumerate(sys.argv))[:300]
        text = f"{os.getpid()}\n{socket.gethostname()}\n{started}\n{command}\n"
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, text.encode("utf-8", "replace"), 0)
        except OSError:
            pass  # a full disk: the lock holds without its note
        self._fd = fd

    def release(self) -> None:
        """Remove the lock file and let the lock go; idempotent."""
        if self._fd is None:
            return
        try:
            os.unlink(self.path)  # while held: the next writer locks a new file
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> "RunLock":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _read_holder(fd: int) -> str:
    """"process PID (COMMAND, on HOST since TIME)" from a held lock file."""
    try:
        text = os.pread(fd, 2000, 0).decode("utf-8", "replace")
    except OSError:
        text = ""
    lines = text.splitlines()
    if not lines or not lines[0].strip().isdigit():
        return "another process (it has just started)"
    pid = lines[0].strip()
    host, since, cmd = (lines + ["", "", ""])[1:4]
    bits = [b for b in (cmd and f"{cmd}", host and f"on {host}", since and f"since {since}")
            if b]
    return f"process {pid}" + (f" ({', '.join(bits)})" if bits else "")
