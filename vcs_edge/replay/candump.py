"""A faster reader of ``candump -L`` logs (python-can's ``.log`` format), equal to python-can's.

:class:`CandumpLogReader` is :class:`can.CanutilsLogReader` (same file opening, ``stop``,
context manager) with a fast path for the line that makes up nearly all of a robot's log, a
classic data frame::

    (1700000000.123456) vcan0 123#DEADBEEF
    (1700000000.123456) vcan0 12345678#0102 R

parsed with ``str.split``, ``float``, ``int(id, 16)``, ``bytearray.fromhex`` and one
:class:`can.Message`, the same values python-can computes (python-can builds the payload with
``int(data[i:i+2], 16)`` per byte, about 3.7 µs a line). Every other line (remote frames
``#R``, CAN FD ``##``, error frames and any ID with a bit above the 29 ID bits, payloads
longer than 8 bytes or not plain hex pairs, lower-case or tab-separated rx/tx flags, anything
unusual or malformed) is parsed by python-can's own reader on that one line, so its message,
or its exception (``ValueError``), is exactly python-can's.
"""

from __future__ import annotations

import inspect
from collections.abc import Generator, Iterator
from typing import TextIO, cast

import can

__all__ = ["CandumpLogReader", "parse_line_python_can"]

_ID_MASK = 0x1FFFFFFF  # CAN_EFF_MASK; CAN_ERR_FLAG (0x20000000) and above go to python-can
_RX_FLAG = {"R": True, "T": False}  # python-can also takes "r"/"t": those go to python-can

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


class CandumpLogReader(can.CanutilsLogReader):
    """:class:`can.CanutilsLogReader` with a fast path for classic data frames; every message
    equals python-can's (all attributes), and malformed lines raise python-can's exceptions."""

    def __iter__(self) -> Generator[can.Message, None, None]:
        message = can.Message
        fromhex = bytearray.fromhex
        rx_flag = _RX_FLAG
        positional = _POSITIONAL
        for line in self.file:
            parts = line.split()  # the fields of line.strip().split(), as python-can splits
            if not parts:
                continue  # python-can skips blank lines
            msg = None
            n = len(parts)
            # python-can: a line ending in " r"/" t" (case-insensitive, a space before it) has
            # 4 fields, the flag last; any other line 3 fields and is_rx = True. A 3-field line
            # ending so has the flag as its frame field, which has no "#": python-can's path.
            if n == 3 or (n == 4 and parts[3] in rx_flag and line.rstrip()[-2] == " "):
                id_string, sep, data = parts[2].partition("#")
                # fromhex fails on remote ("R"), FD ("#") and non-hex or odd-length data;
                # the fields of str.split hold no whitespace that fromhex would skip.
                if sep and len(data) <= 16:
                    try:
                        payload = fromhex(data)  # first: it is what fails on remote and FD
                        timestamp = float(parts[0][1:-1])
                        can_id = int(id_string, 16)
                        channel_string = parts[1]
                        channel: int | str = (
                            int(channel_string) if channel_string.isdigit() else channel_string
                        )
                    except ValueError:
                        pass  # python-can raises its own error (or parses it its way)
                    else:
                        if not can_id & ~_ID_MASK and 2 * len(payload) == len(data):
                            is_rx = n == 3 or rx_flag[parts[3]]
                            if positional:
                                # remote, error frame and FD False, as python-can passes them
                                msg = message(
                                    timestamp,
                                    can_id,
                                    len(id_string) > 3,
                                    False,
                                    False,
                                    channel,
                                    len(payload),
                                    payload,
                                    False,
                                    is_rx,
                                )
                            else:
                                msg = message(
                                    timestamp=timestamp,
                                    arbitration_id=can_id,
                                    is_extended_id=len(id_string) > 3,
                                    is_rx=is_rx,
                                    dlc=len(payload),
                                    data=payload,
                                    channel=channel,
                                )
            yield msg if msg is not None else parse_line_python_can(line)
        self.stop()
