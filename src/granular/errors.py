"""Typed errors shared by every layer.

`InputError` is bad input (a scene, a packing file, a run file): the CLI prints its one-line
message and exits with status 2.  `SolverError` is a run that could not finish (no
convergence, a numerical guard): the CLI prints it and exits with status 1; every step
completed before it stays in the run file.
"""


class GemlabError(Exception):
    """Base of every error the project raises on purpose."""


class InputError(GemlabError):
    """Bad input: names the file or field and the reason, in one line."""


class SolverError(GemlabError):
    """A run that cannot go on: names the step, the quantity and where."""


class ConvergenceError(SolverError):
    """A loading step did not reach F^t F <= a^2 (and the stress tolerance) within its cap."""


class RunFileError(GemlabError):
    """A run file that cannot be written (disk full, read-only file system): the steps
    written before stay readable. `broken`: the failure was inside HDF5, which cannot then
    close the file safely (granular.runfile.RunWriter.broken)."""

    def __init__(self, message: str, broken: bool = False):
        super().__init__(message)
        self.broken = broken
