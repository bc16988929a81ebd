"""The exit codes of every ``vcs-edge`` command (the README's table; tests/unit/test_exit_codes.py).

One table for all commands: what a command found (a collision, no stop frame, a rejected
command) is its output, not its exit code, except where ``--strict`` asks for it.
"""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    OK = 0
    """Success, whatever was detected."""
    INTERNAL = 1
    """An internal error: a bug (``--debug`` shows the traceback)."""
    USAGE = 2
    """Bad usage or input: a one-line message naming the file, row and column; with
    ``--strict``, also a warning about a result that would mislead."""
    ENVIRONMENT = 3
    """An environment problem: no CAN support, the bus cannot be opened, no daemon answers, a
    missing extra (MuJoCo, matplotlib)."""
    INTERRUPTED = 130
    """Interrupted (SIGINT, or SIGTERM where a command handles it as an early end)."""
