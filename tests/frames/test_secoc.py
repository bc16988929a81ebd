"""Authenticated command frames (frames/secoc.py, issue 15 item 4): the MAC computed by hand
from docs/protocol.md, forgery and replay refused, the freshness value kept across restarts."""

from __future__ import annotations

import hashlib
import hmac
import os
from pathlib import Path

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vcs_edge.command_auth import FreshnessFile, freshness_file, load_key
from vcs_edge.errors import ConfigError
from vcs_edge.frames import (
    Command,
    CommandCode,
    CommandResult,
    CommandValidator,
    FrameRejected,
    Protocol,
    ProtocolNames,
    RejectReason,
    load_database,
)
from vcs_edge.frames.e2e import e2e_crc
from vcs_edge.frames.secoc import next_freshness

from .conftest import DEFAULT_DBC

KEY = bytes(range(32))
DATA_ID = 0x5C05  # VCS_CommandAuth's VcsE2EDataID (23557)


@pytest.fixture(scope="module")
def protocol() -> Protocol:
    return Protocol(load_database(DEFAULT_DBC), ProtocolNames(command="VCS_CommandAuth"))


def signed(protocol: Protocol, code: CommandCode, fv: int, argument: int = 0, key=KEY):
    cmd = Command(code, argument, fv % 16)
    return protocol.encode_command(cmd, protocol.command_auth(key), fv)


def validator(protocol: Protocol, last: int = 0, saved: list[int] | None = None):
    return CommandValidator(
        protocol,
        auth=protocol.command_auth(KEY),
        freshness=last,
        on_freshness=None if saved is None else saved.append,
    )


def test_the_frame_is_the_one_docs_protocol_md_describes(protocol):
    """Bytes by hand: counter, code, argument; MAC = HMAC-SHA256(key, data ID LE ‖ bytes 1..3
    ‖ FV BE)[0:4] in bytes 4..7; CRC-8 over data ID and bytes 1..7 in byte 0."""
    fv = 0x0001_0007
    msg = signed(protocol, CommandCode.MUTE, fv)
    body = bytes([fv % 16, int(CommandCode.MUTE), 0])
    text = DATA_ID.to_bytes(2, "little") + body + fv.to_bytes(4, "big")
    mac = hmac.new(KEY, text, hashlib.sha256)
    want = bytearray(bytes([0]) + body + mac.digest()[:4])
    want[0] = e2e_crc(DATA_ID, want, 0)
    assert msg.arbitration_id == 0x0A1 and bytes(msg.data) == bytes(want)


def test_a_signed_command_is_accepted_and_its_freshness_kept(protocol):
    saved: list[int] = []
    v = validator(protocol, last=41, saved=saved)
    cmd = v.validate(signed(protocol, CommandCode.RESET, 42))
    assert cmd.code is CommandCode.RESET and v.freshness == 42 and saved == [42]
    assert v.validate(signed(protocol, CommandCode.MUTE, 44)).code is CommandCode.MUTE  # +2


def test_a_forged_frame_is_bad_mac(protocol):
    """Counter and CRC right (anyone can compute them), key wrong."""
    v = validator(protocol)
    with pytest.raises(FrameRejected) as exc:
        v.validate(signed(protocol, CommandCode.MUTE, 1, key=b"\x55" * 32))
    assert exc.value.reason is RejectReason.BAD_MAC
    assert v.last_result is CommandResult.BAD_MAC and v.freshness == 0
    v.validate(signed(protocol, CommandCode.MUTE, 1))  # the PLC's next command still works


def test_a_flipped_mac_bit_is_bad_mac(protocol):
    v = validator(protocol)
    msg = signed(protocol, CommandCode.RESET, 1)
    data = bytearray(msg.data)
    data[6] ^= 0x10
    data[0] = e2e_crc(DATA_ID, data, 0)
    with pytest.raises(FrameRejected) as exc:
        v.validate(can.Message(arbitration_id=0x0A1, is_extended_id=False, data=data))
    assert exc.value.reason is RejectReason.BAD_MAC


def test_replays_are_refused_at_once_after_a_wrap_and_after_a_restart(protocol, tmp_path):
    saved: list[int] = []
    v = validator(protocol, saved=saved)
    mute = signed(protocol, CommandCode.MUTE, 1)
    v.validate(mute)
    with pytest.raises(FrameRejected) as exc:  # at once: the counter repeats
        v.validate(mute)
    assert exc.value.reason is RejectReason.REPLAYED
    for fv in range(2, 17):  # 15 more commands: the 4-bit counter is 1 again
        v.validate(signed(protocol, CommandCode.RESET, fv))
    with pytest.raises(FrameRejected) as exc:  # the counter fits, the freshness does not
        v.validate(mute)
    assert exc.value.reason is RejectReason.BAD_MAC
    # a restart: the freshness comes back from the file
    fresh = freshness_file(tmp_path)
    fresh.save(saved[-1])
    last, error = fresh.load()
    assert (last, error) == (16, None)
    again = validator(protocol, last=last)
    with pytest.raises(FrameRejected) as exc:
        again.validate(signed(protocol, CommandCode.RESET, 16))
    assert exc.value.reason is RejectReason.REPLAYED
    again.reset()  # a PLC restart resets the counter history only without auth
    with pytest.raises(FrameRejected):
        again.validate(signed(protocol, CommandCode.RESET, 3))
    assert again.validate(signed(protocol, CommandCode.RESET, 17)).code is CommandCode.RESET


def test_a_frame_with_a_valid_mac_uses_up_its_freshness_even_if_refused_after(protocol):
    v = validator(protocol)
    with pytest.raises(FrameRejected) as exc:
        v.validate(signed(protocol, CommandCode.MUTE, 1, argument=3))
    assert exc.value.reason is RejectReason.BAD_ARGUMENT and v.freshness == 1


@given(last=st.integers(0, 2**32 - 1), step=st.integers(1, 3), code=st.sampled_from(CommandCode))
def test_sign_and_verify_round_trip(protocol, last, step, code):
    fv = (last + step) % 2**32
    arg = 2 if code is CommandCode.PROFILE else 0
    v = validator(protocol, last=last)
    assert v.validate(signed(protocol, code, fv, argument=arg)).code is code
    assert v.freshness == fv


def test_next_freshness():
    assert next_freshness(15, 0, 3) == 16
    assert next_freshness(2**32 - 1, 2, 3) == 2  # the 32-bit value wraps too
    assert next_freshness(5, 5, 3) is None and next_freshness(5, 9, 3) is None


def test_the_freshness_file(tmp_path):
    f = FreshnessFile(tmp_path / "fv.json")
    assert f.load() == (0, None)
    f.save(7)
    assert f.load() == (7, None)
    f.path.write_text('{"freshness": "7"}')
    last, error = f.load(move_aside=False)
    assert last == 0 and "corrupt" in error and f.path.exists()
    last, error = f.load()
    assert last == 0 and "moved to fv.json.corrupt" in error and not f.path.exists()


def key_file(tmp_path: Path, text: str, mode: int = 0o600) -> Path:
    path = tmp_path / "robot.key"
    path.write_text(text)
    os.chmod(path, mode)
    return path


def test_the_key_file_rules(tmp_path):
    assert load_key(key_file(tmp_path, KEY.hex() + "\n"), key="k") == KEY
    with pytest.raises(ConfigError, match=r"can be read by others .*0644"):
        load_key(key_file(tmp_path, KEY.hex(), 0o644), key="k")
    with pytest.raises(ConfigError, match="hexadecimal"):
        load_key(key_file(tmp_path, "not hex"), key="k")
    with pytest.raises(ConfigError, match="at least 16"):
        load_key(key_file(tmp_path, "00" * 8), key="k")
    with pytest.raises(ConfigError, match="cannot read"):
        load_key(tmp_path / "missing.key", key="k")
