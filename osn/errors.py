"""What osn raises for its user: a bad value or command line, bad or missing data, no GPU. Each is one line: the CLI
prints it and exits 2, a notebook shows it as that line (IPython's _render_traceback_) instead of a traceback."""
from __future__ import annotations


class OsnError(Exception):
    """A problem of the input, not of osn: its message is all the user needs."""

    def _render_traceback_(self) -> list[str]:
        return [f"{type(self).__name__}: {self}"]


class UsageError(OsnError, ValueError):
    """A value, parameter or command line that osn cannot run."""


class NoGPU(UsageError):
    """A CUDA device asked for where torch sees none."""


class DataError(OsnError, ValueError):
    """A file or folder that is missing, unreadable or of the wrong shape."""


class MissingData(DataError):
    """Data that is not there, with the command that fetches it."""
