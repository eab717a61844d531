"""Run the gemlab command with the run file's writes failing from the N-th dataset write on,
as on a file system that became read-only during the run:

    python tests/gemlab/reliability/fail_writes.py N run SCENE --out RUN.h5 ...

Only the test uses this; nothing in gemlab knows about it.
"""
import errno
import os
import sys

import h5py

N = int(sys.argv[1])
_setitem = h5py.Dataset.__setitem__
calls = [0]


def setitem(self, key, value):
    calls[0] += 1
    if calls[0] >= N:
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))
    _setitem(self, key, value)


h5py.Dataset.__setitem__ = setitem

if __name__ == "__main__":
    from gemlab.cli import main
    sys.exit(main(sys.argv[2:]))
