"""A faster reader of ``candump -L`` logs (python-can's ``.log`` format), equal to python-can's.

:class:`CandumpLogReader` is :class:`can.CanutilsLogReader` (same file opening, ``stop``,
context manager) with a fast path for the line that makes up nearly all of a robot's log, a
classic data frame, parsed by :func:`~vcs_edge.replay.candump_line.parse_data_frame` into the
values python-can computes; every other line is parsed by python-can's own reader on that one
line, so its message, or its exception (``ValueError``), is exactly python-can's.
:meth:`CandumpLogReader.frames` skips even the :class:`can.Message` of a data frame (the
replay's path).
"""

from __future__ import annotations

import inspect
from collections.abc import Generator, Iterator
from typing import TextIO, cast

import can

from vcs_edge.replay.candump_line import LoggedFrame, parse_data_frame

__all__ = ["CandumpLogReader", "message_of", "parse_line_python_can"]

# can.Message(...) by position takes half the time of by keyword (~0.45 vs ~0.95 µs, the largest
# cost of a line); used only if python-can's parameter order is the one of python-can 4.x.
_POSITIONAL = tuple(inspect.signature(can.Message).parameters)[:10] == (
    "timestamp",
    "arbitration_id",
    "is_extended_id",
    "is_remote_frame",
    "is_error_frame",
    "channel",
    "dlc",
    "data",
    "is_fd",
    "is_rx",
)


class _OneLine:
    """A one-line text "file" for python-can's reader (no re-splitting of the line)."""

    def __init__(self, line: str) -> None:
        self._line = line

    def __iter__(self) -> Iterator[str]:
        yield self._line

    def close(self) -> None:
        pass


def parse_line_python_can(line: str) -> can.Message:
    """python-can's own parsing of one (non-blank) line of a ``candump -L`` log; raises what
    python-can raises on it."""
    for msg in can.CanutilsLogReader(cast(TextIO, _OneLine(line))):
        return msg
    raise ValueError(f"no CAN frame in line {line!r}")  # a blank line: never passed here


def message_of(frame: LoggedFrame) -> can.Message:
    """The :class:`can.Message` python-can's reader builds for this frame's line."""
    if _POSITIONAL:
        # remote, error frame and FD False, as python-can passes them
        return can.Message(
            frame.t,
            frame.can_id,
            frame.is_extended,
            False,
            False,
            frame.channel,
            len(frame.data),
            frame.data,
            False,
            frame.is_rx,
        )
    return can.Message(
        timestamp=frame.t,
        arbitration_id=frame.can_id,
        is_extended_id=frame.is_extended,
        is_rx=frame.is_rx,
        dlc=len(frame.data),
        data=frame.data,
        channel=frame.channel,
    )


class CandumpLogReader(can.CanutilsLogReader):
    """:class:`can.CanutilsLogReader` with a fast path for classic data frames; every message
    equals python-can's (all attributes), and malformed lines raise python-can's exceptions."""

    def __iter__(self) -> Generator[can.Message, None, None]:
        # The replay reads the lines itself (replay.candump_feed); this is for everyone else.
        for line in self.file:
            frame = parse_data_frame(line)
            if frame is not None:
                yield message_of(frame)
            elif line and not line.isspace():  # python-can skips blank lines
                yield parse_line_python_can(line)
        self.stop()
