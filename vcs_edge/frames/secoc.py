"""Authenticated command frames, in the manner of AUTOSAR SecOC (issue 15, item 4).

The command frame's CRC and 4-bit alive counter catch corruption and simple repeats, but anyone
on the bus can compute them: a MUTE can be forged from the status frame's LastCmdCounter and
the public CRC rule, and a recorded one replays after 16 commands. With
``protocol.command.auth_key_file`` set, a command frame also carries a truncated MAC (the DBC's
``Mac`` signal: 32 bits in ``VCS_CommandAuth``):

    MAC = HMAC-SHA256(key, data ID (2 bytes, little endian) ‖ payload without the CRC and Mac
          bytes ‖ freshness (4 bytes, big endian)), its first ``len(Mac)`` bytes

The **freshness value** is a 32-bit count of the PLC's commands; the frame carries its low 4
bits as the AliveCounter (SecOC's truncated freshness). The receiver takes the one value 1..
``max_delta`` after the last accepted one whose low bits match, and checks the MAC with it;
the last accepted value is kept across daemon restarts
(:class:`vcs_edge.command_auth.FreshnessFile`), so a recorded
frame never becomes valid again, neither after a counter wrap nor after a restart. HMAC-SHA256
from the standard library (``hmac``, ``hashlib``): a kept library, nothing to add. CMAC-AES
would need one (``cryptography``) and gives no more here.
"""

from __future__ import annotations

import hashlib
import hmac

MAC_SIGNAL = "Mac"
FRESHNESS_MODULUS = 1 << 32


class CommandAuth:
    """The MAC of one command message layout: ``mac_bytes`` bytes at ``mac_byte`` of the
    payload, the CRC byte at ``crc_byte`` (both left out of the MAC)."""

    def __init__(
        self, key: bytes, data_id: int, *, crc_byte: int, mac_byte: int, mac_bytes: int
    ) -> None:
        self._key = key
        self._prefix = data_id.to_bytes(2, "little")
        self.crc_byte = crc_byte
        self.mac_byte = mac_byte
        self.mac_bytes = mac_bytes

    def mac(self, payload: bytes | bytearray, freshness: int) -> bytes:
        lo, hi = self.mac_byte, self.mac_byte + self.mac_bytes
        body = bytes(b for i, b in enumerate(payload) if i != self.crc_byte and not lo <= i < hi)
        digest = hmac.new(
            self._key,
            self._prefix + body + (freshness % FRESHNESS_MODULUS).to_bytes(4, "big"),
            hashlib.sha256,
        ).digest()
        return digest[: self.mac_bytes]

    def verify(self, payload: bytes | bytearray, freshness: int) -> bool:
        lo = self.mac_byte
        got = bytes(payload[lo : lo + self.mac_bytes])
        return hmac.compare_digest(got, self.mac(payload, freshness))

    def mac_value(self, payload: bytes | bytearray, freshness: int) -> int:
        """The MAC as the raw value of a little-endian ``Mac`` signal (for the encoder)."""
        return int.from_bytes(self.mac(payload, freshness), "little")


def next_freshness(last: int, counter: int, max_delta: int) -> int | None:
    """The freshness value 1..``max_delta`` after ``last`` whose low 4 bits are ``counter``
    (``None``: there is none, the frame is a replay or jumped too far)."""
    delta = (counter - last) % 16
    if not 1 <= delta <= max_delta:
        return None
    return (last + delta) % FRESHNESS_MODULUS


__all__ = ["FRESHNESS_MODULUS", "MAC_SIGNAL", "CommandAuth", "next_freshness"]
