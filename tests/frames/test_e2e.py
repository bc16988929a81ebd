"""CRC-8/SAE-J1850 and the E2E CRC rule."""

from __future__ import annotations

import crccheck.crc  # independent implementation, installed with cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.crc8 import crc8_by_hand
from vcs_edge.frames import crc8_sae_j1850, e2e_crc
from vcs_edge.frames.e2e import counter_delta

# AUTOSAR SWS CRC Library, CRC8 (SAE J1850) check table, plus the catalogue check value.
VECTORS = [
    ("313233343536373839", 0x4B),  # "123456789"
    ("00000000", 0x59),
    ("F20183", 0x37),
    ("0FAA0055", 0x79),
    ("00FF5511", 0xB8),
    ("332255AABBCCDDEEFF", 0xCB),
    ("926B55", 0x8C),
    ("FFFFFFFF", 0x74),
]


@pytest.mark.parametrize(("hexdata", "expected"), VECTORS)
def test_crc8_vectors(hexdata: str, expected: int) -> None:
    assert crc8_sae_j1850(bytes.fromhex(hexdata)) == expected
    assert crc8_by_hand(bytes.fromhex(hexdata)) == expected  # the tests' reference


def test_crc8_check_string() -> None:
    assert crc8_sae_j1850(b"123456789") == 0x4B


def test_crc8_empty_is_init_xor_out() -> None:
    assert crc8_sae_j1850(b"") == 0x00


@settings(deadline=None)  # shared 2-core CI machine: no per-example deadline
@given(st.binary(max_size=64))
def test_crc8_matches_references(data: bytes) -> None:
    assert crc8_sae_j1850(data) == crc8_by_hand(data) == crccheck.crc.Crc8SaeJ1850.calc(data)


def test_e2e_crc_covers_data_id_then_payload_without_crc_byte() -> None:
    payload = bytes([0xEE, 0x03, 0x05, 0x00, 0x01])  # byte 0 is the CRC slot, its value ignored
    assert e2e_crc(0x5C01, payload, 0) == crc8_sae_j1850(
        bytes([0x01, 0x5C, 0x03, 0x05, 0x00, 0x01])
    )
    assert e2e_crc(0x5C01, payload, 0) == e2e_crc(0x5C01, b"\x00" + payload[1:], 0)
    assert e2e_crc(0x5C01, payload, 0) != e2e_crc(0x5C02, payload, 0)


@settings(deadline=None)  # shared 2-core CI machine: no per-example deadline
@given(st.binary(min_size=2, max_size=8), st.integers(0, 0xFFFF), st.data())
def test_e2e_crc_detects_every_single_bit_flip(
    payload: bytes, data_id: int, data: st.DataObject
) -> None:
    crc_byte = data.draw(st.integers(0, len(payload) - 1))
    bit = data.draw(st.integers(0, 8 * len(payload) - 1).filter(lambda b: b // 8 != crc_byte))
    flipped = bytearray(payload)
    flipped[bit // 8] ^= 1 << (bit % 8)
    assert e2e_crc(data_id, flipped, crc_byte) != e2e_crc(data_id, payload, crc_byte)


def test_counter_delta_wraps_modulo_16() -> None:
    assert counter_delta(0, 15) == 1
    assert counter_delta(3, 3) == 0
    assert counter_delta(2, 3) == 15
