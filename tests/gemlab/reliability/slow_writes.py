"""Run the gemlab command with every HDF5 dataset write slowed and marked, so that a test
that kills the process lands kills inside writes and can tell that it did.

    python tests/gemlab/reliability/slow_writes.py SECONDS run SCENE --out RUN.h5 ...

Before each write "W" and after it "w" go to stdout (unbuffered): a kill that leaves a
"W" last on the pipe landed during a write. Only the test uses this; nothing in gemlab
knows about it.
"""
import os
import sys
import time

import h5py

DELAY = float(sys.argv[1])
_setitem = h5py.Dataset.__setitem__
_resize = h5py.Dataset.resize


def _mark(c: bytes) -> None:
    os.write(1, c)


def setitem(self, key, value):
    _mark(b"W")
    time.sleep(DELAY)
    _setitem(self, key, value)
    time.sleep(DELAY)
    _mark(b"w")


def resize(self, *args, **kw):
    _mark(b"W")
    time.sleep(DELAY)
    _resize(self, *args, **kw)
    _mark(b"w")


h5py.Dataset.__setitem__ = setitem
h5py.Dataset.resize = resize

if __name__ == "__main__":
    from gemlab.cli import main
    sys.exit(main(sys.argv[2:]))
