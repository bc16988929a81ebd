"""The one exception root of vcs-edge and its families.

Every error the package raises on purpose derives from :class:`VcsEdgeError`, so a caller can
tell "vcs-edge refused this input" from a bug. The CLI maps :class:`BusFault` and
:class:`EnvironmentProblem` to exit code 3 (the environment), the others to 2 (bad usage or
input), and everything else to 1 (internal error); see :mod:`vcs_edge.cli.exits`.
"""

from __future__ import annotations


class VcsEdgeError(Exception):
    """Root of every error raised on purpose by vcs-edge."""


class ConfigError(VcsEdgeError):
    """A configuration file or parameter set is invalid.

    ``path``, ``line`` and ``key`` locate the problem; ``str()`` gives a one-line message of the
    form ``FILE:LINE: KEY.PATH: what was expected``.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        line: int | None = None,
        key: str | None = None,
    ) -> None:
        self.message = message
        self.path = path
        self.line = line
        self.key = key
        super().__init__(str(self))

    def __str__(self) -> str:
        where = ""
        if self.path is not None:
            where = self.path if self.line is None else f"{self.path}:{self.line}"
            where += ": "
        key = f"{self.key}: " if self.key else ""
        return f"{where}{key}{self.message}"


class InputError(VcsEdgeError):
    """A recorded input file (CSV, CAN log) cannot be read as asked.

    ``str()`` names the file, the row and the column when they are known.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        row: int | None = None,
        column: str | None = None,
    ) -> None:
        self.message = message
        self.path = path
        self.row = row
        self.column = column
        super().__init__(str(self))

    def __str__(self) -> str:
        parts = []
        if self.path is not None:
            parts.append(self.path)
        if self.row is not None:
            parts.append(f"row {self.row}")
        if self.column is not None:
            parts.append(f"column {self.column!r}")
        prefix = ", ".join(parts)
        return f"{prefix}: {self.message}" if prefix else self.message


class FrameError(VcsEdgeError):
    """A CAN frame could not be decoded, or failed its length, counter or CRC check."""


class BusFault(VcsEdgeError):
    """The CAN bus cannot be opened, went down, or reported bus-off/error frames."""


class EnvironmentProblem(VcsEdgeError):
    """The machine lacks what a command needs, not the input: an extra that is not installed
    (MuJoCo, matplotlib), or no daemon answering on the bus."""
