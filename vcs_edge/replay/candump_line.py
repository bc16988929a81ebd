"""One ``candump -L`` line to the fields of its classic data frame (compiled, issue 14).

The line that makes up nearly all of a robot's log::

    (1700000000.123456) vcan0 123#DEADBEEF
    (1700000000.123456) vcan0 12345678#0102 R

parsed with ``str.split``, ``float``, ``int(id, 16)`` and ``bytearray.fromhex``: the values
python-can's :class:`can.CanutilsLogReader` computes for it (it builds the payload with
``int(data[i:i+2], 16)`` per byte). :func:`parse_data_frame` returns ``None`` for every other
line (blank, remote ``#R``, CAN FD ``##``, error frames and any ID with a bit above the 29 ID
bits, payloads longer than 8 bytes or not plain hex pairs, lower-case or tab-separated rx/tx
flags, anything unusual or malformed): the caller hands those to python-can's own reader, so
their message, or their exception, is exactly python-can's.

No :class:`can.Message` here: the replay decodes the fields directly
(:meth:`~vcs_edge.pipeline.Pipeline.feed_frame`), :class:`~vcs_edge.replay.candump.CandumpLogReader`
builds the message from them.
"""

from __future__ import annotations

from typing import Final

_ID_MASK: Final = 0x1FFFFFFF  # CAN_EFF_MASK; CAN_ERR_FLAG (0x20000000) and above: python-can's


class LoggedFrame:
    """A classic data frame of a candump log (not remote, not an error frame, not FD)."""

    __slots__ = ("can_id", "channel", "data", "is_extended", "is_rx", "t")

    def __init__(
        self,
        t: float,
        can_id: int,
        is_extended: bool,
        data: bytearray,
        channel: int | str,
        is_rx: bool,
    ) -> None:
        self.t = t
        self.can_id = can_id
        self.is_extended = is_extended
        self.data = data
        self.channel = channel
        self.is_rx = is_rx


def parse_data_frame(line: str) -> LoggedFrame | None:
    """The classic data frame on ``line``, or ``None`` for python-can to parse the line."""
    parts = line.split()  # the fields of line.strip().split(), as python-can splits
    n = len(parts)
    # python-can: a line ending in " r"/" t" (case-insensitive, a space before it) has 4
    # fields, the flag last; any other line 3 fields and is_rx = True. A 3-field line ending so
    # has the flag as its frame field, which has no "#": python-can's path.
    if n == 3:
        is_rx = True
    elif n == 4 and (parts[3] == "R" or parts[3] == "T") and line.rstrip()[-2] == " ":
        is_rx = parts[3] == "R"
    else:
        return None
    id_string, sep, hex_data = parts[2].partition("#")
    if not sep or len(hex_data) > 16:
        return None
    # fromhex fails on remote ("R"), FD ("#") and non-hex or odd-length data; the fields of
    # str.split hold no whitespace that fromhex would skip.
    try:
        data = bytearray.fromhex(hex_data)
        stamp = parts[0]
        t = float(stamp[1:-1])
        can_id = int(id_string, 16)
    except ValueError:
        return None  # python-can raises its own error (or parses it its way)
    if can_id & ~_ID_MASK or 2 * len(data) != len(hex_data):
        return None
    channel_string = parts[1]
    channel: int | str = int(channel_string) if channel_string.isdigit() else channel_string
    return LoggedFrame(t, can_id, len(id_string) > 3, data, channel, is_rx)
