"""Classic CAN frame lengths and bus load (for docs/protocol.md and config-time checks).

Bits of a data frame with ``s`` data bytes (Davis et al., "Controller Area Network (CAN)
schedulability analysis: refuted, revisited and revised", 2007)::

    g = 34 (11-bit ID) or 54 (29-bit ID)    bits from SOF to the end of the CRC sequence, minus data
    stuffable = g + 8 s                     only these bits are subject to bit stuffing
    worst     = stuffable + 13 + floor((stuffable - 1) / 4)
    nominal   = stuffable + 13

The 13 are CRC delimiter, ACK slot and delimiter, 7-bit EOF and the 3-bit interframe space.
11-bit ID, 8 bytes: 111 bits nominal, 135 worst case.
"""

from __future__ import annotations

from collections.abc import Iterable


def frame_bits(dlc: int, *, extended: bool = False, worst_case: bool = True) -> int:
    """Bits on the wire for one classic CAN data frame, including the interframe space."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN DLC is 0..8, got {dlc}")
    stuffable = (54 if extended else 34) + 8 * dlc
    stuff = (stuffable - 1) // 4 if worst_case else 0
    return stuffable + 13 + stuff


def bus_load(
    frames: Iterable[tuple[int, float]],
    bitrate: float,
    *,
    extended: bool = False,
    worst_case: bool = True,
) -> float:
    """Fraction of ``bitrate`` used by ``(dlc, frames_per_second)`` traffic."""
    bits = sum(
        frame_bits(dlc, extended=extended, worst_case=worst_case) * rate for dlc, rate in frames
    )
    return bits / bitrate
