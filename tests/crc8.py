"""The CRC-8/SAE-J1850 reference of the tests, written by hand from docs/protocol.md (poly 0x1D,
init 0xFF, final XOR 0xFF, not reflected): a shift register, one bit at a time, no table."""

from __future__ import annotations

STOP_DATA_ID = bytes([0x01, 0x5C])
"""The stop frame's E2E data ID 0x5C01 (default DBC), low byte first, as the CRC covers it."""


def crc8_by_hand(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def stop_crc_ok(data: bytes) -> bool:
    """A stop frame's byte 0 is the CRC over its data ID and its other bytes."""
    return data[0] == crc8_by_hand(STOP_DATA_ID + data[1:])
