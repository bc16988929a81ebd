"""End-to-end protection of the stop, status, command and (where their DBC has it, as the default
one does) current frames (AUTOSAR E2E profile 1 style).

Rule, for a frame with 16-bit data ID ``D`` and payload bytes ``p[0..n-1]`` whose CRC signal
occupies byte ``k``::

    CRC = CRC-8/SAE-J1850(D & 0xFF, D >> 8, p[0..k-1], p[k+1..n-1])

CRC-8/SAE-J1850: polynomial 0x1D, initial value 0xFF, final XOR 0xFF, no reflection; check value
for ASCII "123456789" is 0x4B. The data ID is the DBC message attribute ``VcsE2EDataID`` and is
never sent: a frame from another protected message (a gateway mix-up, a wrong DBC) fails the
CRC even if its layout matches. This is protection against corruption and stale or repeated
senders, not against an attacker: there is no key.

It follows profile 1's byte layout (CRC in byte 0, 4-bit counter in the low nibble of byte 1,
data ID low byte then high byte in front) with the SAE J1850 start and final XOR of 0xFF
applied once over the whole sequence; it is not claimed bit-exact to any AUTOSAR release.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Final


def _table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_J1850 = _table(0x1D)
_J1850_BYTES: Final = bytes(_J1850)


def crc8_sae_j1850(data: Iterable[int], *, init: int = 0xFF, xor_out: int = 0xFF) -> int:
    """CRC-8/SAE-J1850 of ``data`` (poly 0x1D). ``crc8_sae_j1850(b"123456789") == 0x4B``."""
    crc = init
    table = _J1850
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ xor_out


def e2e_crc(data_id: int, payload: bytes | bytearray, crc_byte: int) -> int:
    """The E2E CRC of ``payload`` (the CRC byte ``crc_byte`` itself is skipped)."""
    return crc8_sae_j1850(
        (data_id & 0xFF, data_id >> 8, *payload[:crc_byte], *payload[crc_byte + 1 :])
    )


class FrameCrc:
    """``e2e_crc(data_id, payload, crc_byte)`` for payloads of ``length`` bytes, with the data
    ID's part precomputed (one per current frame on the daemon's hot path). A class over a
    ``bytes`` table, not a closure over a tuple: compiled, its loop indexes bytes natively."""

    __slots__ = ("crc_byte", "length", "start")

    def __init__(self, data_id: int, crc_byte: int, length: int) -> None:
        table = _J1850
        self.start = table[table[0xFF ^ (data_id & 0xFF)] ^ (data_id >> 8)]
        self.crc_byte = crc_byte
        self.length = length

    def of(self, payload: bytearray) -> int:
        """The CRC of a payload of ``length`` bytes (its CRC byte skipped)."""
        table = _J1850_BYTES
        skip = self.crc_byte
        c = self.start
        for i in range(self.length):
            if i != skip:
                c = table[c ^ payload[i]]
        return c ^ 0xFF


DATA_ID_ATTRIBUTE = "VcsE2EDataID"  # the DBC message attribute with the 16-bit data ID
CRC_SIGNAL = "CRC"
COUNTER_MODULUS = 16  # 4-bit alive counter


def counter_delta(new: int, old: int) -> int:
    """How far ``new`` is ahead of ``old`` modulo 16 (0..15)."""
    return (new - old) % COUNTER_MODULUS
