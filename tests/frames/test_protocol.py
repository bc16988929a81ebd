"""Stop, status, counters and command frames; the command validator."""

from __future__ import annotations

from pathlib import Path

import can
import pytest
from cantools.database.can import Database
from hypothesis import given, settings
from hypothesis import strategies as st

from vcs_edge.config import load_config
from vcs_edge.daemon import receive_filters
from vcs_edge.detector import SensitivityState
from vcs_edge.errors import ConfigError, FrameError
from vcs_edge.frames import (
    Command,
    CommandCode,
    CommandResult,
    CommandValidator,
    DaemonState,
    FrameRejected,
    Protocol,
    ProtocolNames,
    RejectReason,
    Status,
    StatusCounters,
    StopFrame,
    StopReason,
    load_database,
)
from vcs_edge.frames.e2e import e2e_crc

from .conftest import CIA402_DBC, CONFIGS, DEFAULT_DBC, dbc_from_text, passes


def msg(frame_id: int, data: bytes, **kw: object) -> can.Message:
    return can.Message(arbitration_id=frame_id, is_extended_id=False, data=data, **kw)  # type: ignore[arg-type]


# --- stop ------------------------------------------------------------------------------------


def test_stop_frame_bytes_match_hand_computation(protocol: Protocol) -> None:
    # Joints 1 and 3, COLLISION, counter 3, first copy. By the DBC layout (Intel order):
    #   byte1 = AliveCounter 3 | RepeatIndex 0 << 4 = 0x03
    #   byte2..3 = JointMask 0x0005 little-endian = 05 00, byte4 = Reason 1
    #   byte0 = CRC-8/SAE-J1850 over data ID 0x5C01 (01 5C) then 03 05 00 01 = 0x2D
    out = protocol.encode_stop(StopFrame(joint_mask=0b101, reason=StopReason.COLLISION, counter=3))
    assert out.arbitration_id == 0x080
    assert not out.is_extended_id
    assert bytes(out.data) == bytes.fromhex("2D 03 05 00 01")


def test_stop_copies_keep_counter_and_number_repeats(protocol: Protocol) -> None:
    """The daemon's K copies of one stop event: encode_stop with RepeatIndex 0..K-1."""
    burst = [protocol.encode_stop(StopFrame(0x3F, StopReason.FAULT_BUS, 17, k)) for k in range(3)]
    decoded = [protocol.decode_stop(m) for m in burst]
    assert [d.counter for d in decoded] == [1, 1, 1]  # 17 mod 16
    assert [d.repeat for d in decoded] == [0, 1, 2]
    assert {d.joint_mask for d in decoded} == {0x3F}
    assert {d.reason for d in decoded} == {StopReason.FAULT_BUS}
    assert len({bytes(m.data) for m in burst}) == 3  # each copy has its own CRC


@pytest.mark.parametrize("repeats", [0, 17])
def test_stop_repeat_counts_the_frame_cannot_number_are_refused(
    protocol: Protocol, tmp_path: Path, repeats: int
) -> None:
    assert protocol.max_repeats == 16  # RepeatIndex: 4 bits
    path = tmp_path / "robot.yaml"
    path.write_text(
        "robot: {joints: 6}\nbus: {interface: virtual, channel: x}\n"
        f"dbc: {DEFAULT_DBC}\nprotocol:\n  stop: {{repeats: {repeats}}}\n"
    )
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key == "protocol.stop.repeats"


def test_stop_mask_wider_than_the_frame_is_refused(protocol: Protocol) -> None:
    with pytest.raises(ValueError, match="joint_mask"):
        protocol.encode_stop(StopFrame(1 << 16, StopReason.COLLISION, 0))


@settings(deadline=None)  # shared 2-core CI machine: no per-example deadline
@given(
    mask=st.integers(0, 0xFFFF),
    reason=st.sampled_from(StopReason),
    counter=st.integers(0, 15),
    repeat=st.integers(0, 15),
)
def test_stop_round_trip(
    protocol: Protocol, mask: int, reason: StopReason, counter: int, repeat: int
) -> None:
    stop = StopFrame(mask, reason, counter, repeat)
    assert protocol.decode_stop(protocol.encode_stop(stop)) == stop


def test_stop_with_unknown_reason_is_out_of_range(protocol: Protocol) -> None:
    raw = {"AliveCounter": 0, "RepeatIndex": 0, "JointMask": 1, "Reason": 1}
    good = protocol.stop.encode(raw)
    # Re-encode Reason 9 with a valid CRC: only the range check can catch it.
    payload = protocol.stop.message.encode(
        {**raw, "Reason": 9, "CRC": 0}, scaling=False, strict=False
    )
    crc = e2e_crc(protocol.stop.data_id, payload, protocol.stop.crc_byte)
    bad = protocol.stop.message.encode(
        {**raw, "Reason": 9, "CRC": crc}, scaling=False, strict=False
    )
    assert protocol.decode_stop(good).reason is StopReason.COLLISION
    with pytest.raises(FrameRejected) as info:
        protocol.decode_stop(msg(0x080, bad))
    assert info.value.reason is RejectReason.OUT_OF_RANGE


# --- status and counters -----------------------------------------------------------------


@settings(deadline=None)  # shared 2-core CI machine: no per-example deadline
@given(
    state=st.sampled_from(DaemonState),
    sensitivity=st.sampled_from(SensitivityState),
    armed=st.booleans(),
    profile=st.integers(0, 15),
    bias=st.integers(0, 0xFFFF),
    counter=st.integers(0, 15),
    last_stop=st.none() | st.sampled_from(StopReason),
    cmd_counter=st.integers(0, 15),
    cmd_result=st.sampled_from(CommandResult),
    run=st.integers(0, 255),
)
def test_status_round_trip(
    protocol: Protocol,
    state: DaemonState,
    sensitivity: SensitivityState,
    armed: bool,
    profile: int,
    bias: int,
    counter: int,
    last_stop: StopReason | None,
    cmd_counter: int,
    cmd_result: CommandResult,
    run: int,
) -> None:
    status = Status(
        state, sensitivity, armed, profile, bias, counter, last_stop, cmd_counter, cmd_result, run
    )
    frame = protocol.encode_status(status)
    assert frame.arbitration_id == 0x1A0
    assert protocol.decode_status(frame) == status


def test_status_flags_round_trip_and_are_optional(protocol: Protocol, db: Database) -> None:
    status = Status(
        DaemonState.MONITORING,
        SensitivityState.IDLE,
        True,
        0,
        3,
        1,
        last_stop_reason=StopReason.FAULT_FOREIGN_TX,
        state_rejected=True,
        mute_budget_used=True,
    )
    assert protocol.decode_status(protocol.encode_status(status)) == status
    # an integrator's DBC without the two flags still works; they read as False
    text = DEFAULT_DBC.read_text()
    for name in ("StateRejected", "MuteBudgetUsed"):
        text = "\n".join(line for line in text.split("\n") if name not in line)
    plain = Protocol(dbc_from_text(text), ProtocolNames())
    got = plain.decode_status(plain.encode_status(status))
    assert not got.state_rejected and not got.mute_budget_used
    assert got.last_stop_reason is StopReason.FAULT_FOREIGN_TX


def test_status_wraps_bias_generation_and_saturates_incomplete_run(protocol: Protocol) -> None:
    status = Status(
        DaemonState.MONITORING, SensitivityState.ADAPT, True, 2, 0x1_0003, 21, incomplete_run=1000
    )
    back = protocol.decode_status(protocol.encode_status(status))
    assert back.bias_generation == 3
    assert back.incomplete_run == 255
    assert back.counter == 5


def test_status_profile_beyond_the_field_is_refused(protocol: Protocol) -> None:
    with pytest.raises(ValueError, match="profile"):
        protocol.encode_status(Status(DaemonState.IDLE, SensitivityState.IDLE, False, 16, 0, 0))


def test_sensitivity_state_is_the_detectors_enum(protocol: Protocol) -> None:
    """One enum: the status frame carries the detector's SensitivityState (no name mapping)."""
    import typing

    import vcs_edge.detector

    assert typing.get_type_hints(Status)["sensitivity"] is SensitivityState
    assert {e.name: e.value for e in SensitivityState} == {
        "IDLE": 0,
        "INIT": 1,
        "LEARNING": 2,
        "ADAPT": 3,
    }
    detector = vcs_edge.detector.Detector(2, vcs_edge.detector.DetectorParams())
    status = Status(DaemonState.IDLE, detector.sensitivity, False, 0, 0, 0)
    frame = protocol.encode_status(status)
    assert frame.data[2] & 0x07 == 0  # SensitivityState: start bit 16, 3 bits
    assert protocol.decode_status(frame).sensitivity is detector.sensitivity
    # The raw wire value is accepted too, and reads back as the member.
    raw = protocol.encode_status(Status(DaemonState.IDLE, 3, False, 0, 0, 0))  # type: ignore[arg-type]
    assert protocol.decode_status(raw).sensitivity is SensitivityState.ADAPT


def test_counters_wrap_modulo_65536(protocol: Protocol) -> None:
    frame = protocol.encode_counters(
        StatusCounters(frames=70_000, rejected=65_535, incomplete=65_536, counter=2)
    )
    assert frame.arbitration_id == 0x1A1
    assert protocol.decode_counters(frame) == StatusCounters(70_000 - 65_536, 65_535, 0, 2)


def test_status_with_a_bad_crc_is_rejected(protocol: Protocol) -> None:
    frame = protocol.encode_status(Status(DaemonState.FAULT, SensitivityState.IDLE, False, 0, 0, 0))
    data = bytearray(frame.data)
    data[3] ^= 0x10
    with pytest.raises(FrameRejected) as info:
        protocol.decode_status(msg(0x1A0, bytes(data)))
    assert info.value.reason is RejectReason.BAD_CRC


# --- command validation ------------------------------------------------------------------


def command(protocol: Protocol, code: CommandCode, counter: int, argument: int = 0) -> can.Message:
    return protocol.encode_command(Command(code, argument, counter))


def result(validator: CommandValidator) -> CommandResult:
    return validator.last_result


def rejected(validator: CommandValidator, frame: can.Message) -> RejectReason:
    with pytest.raises(FrameRejected) as info:
        validator.validate(frame)
    assert isinstance(info.value, FrameError)
    return info.value.reason


def test_command_accepted_and_counter_must_advance(protocol: Protocol) -> None:
    v = CommandValidator(protocol)
    assert v.validate(command(protocol, CommandCode.MUTE, 7)) == Command(CommandCode.MUTE, 0, 7)
    assert result(v) is CommandResult.ACCEPTED
    assert rejected(v, command(protocol, CommandCode.MUTE, 7)) is RejectReason.REPLAYED
    assert result(v) is CommandResult.REPLAYED
    assert rejected(v, command(protocol, CommandCode.UNMUTE, 6)) is RejectReason.COUNTER_JUMP
    assert rejected(v, command(protocol, CommandCode.UNMUTE, 11)) is RejectReason.COUNTER_JUMP  # +4
    assert v.validate(command(protocol, CommandCode.UNMUTE, 10)).code is CommandCode.UNMUTE  # +3
    assert v.validate(command(protocol, CommandCode.RESET, 11)).counter == 11  # +1
    assert v.accepted == 3
    assert v.rejected[RejectReason.REPLAYED] == 1
    assert v.rejected[RejectReason.COUNTER_JUMP] == 2


def test_validator_starts_without_a_result(protocol: Protocol) -> None:
    v = CommandValidator(protocol)
    assert (v.last_result, v.last_counter, v.accepted) == (CommandResult.NONE, None, 0)
    assert set(v.rejected.values()) == {0}


def test_command_counter_wraps(protocol: Protocol) -> None:
    v = CommandValidator(protocol, max_delta=1)
    for counter in [14, 15, 0, 1]:
        v.validate(command(protocol, CommandCode.ADAPT_REQ, counter))
    assert v.accepted == 4
    assert rejected(v, command(protocol, CommandCode.ADAPT_REQ, 3)) is RejectReason.COUNTER_JUMP


def test_command_reset_forgets_the_counter(protocol: Protocol) -> None:
    v = CommandValidator(protocol)
    v.validate(command(protocol, CommandCode.MUTE, 9))
    assert rejected(v, command(protocol, CommandCode.MUTE, 0)) is RejectReason.COUNTER_JUMP
    v.reset()
    assert v.validate(command(protocol, CommandCode.MUTE, 0)).counter == 0


def test_command_bad_crc(protocol: Protocol) -> None:
    v = CommandValidator(protocol)
    good = command(protocol, CommandCode.PROFILE, 1, argument=2)
    data = bytearray(good.data)
    data[0] ^= 0xFF
    assert rejected(v, msg(0x0A0, bytes(data))) is RejectReason.BAD_CRC
    assert v.last_counter is None  # a bad frame does not move the counter
    assert v.validate(good).argument == 2


def test_command_from_the_wrong_id(protocol: Protocol) -> None:
    v = CommandValidator(protocol)
    good = command(protocol, CommandCode.RESET, 1)
    assert rejected(v, msg(0x0A1, bytes(good.data))) is RejectReason.WRONG_ID
    extended = can.Message(arbitration_id=0x0A0, is_extended_id=True, data=good.data)
    assert rejected(v, extended) is RejectReason.WRONG_ID
    assert result(v) is CommandResult.WRONG_ID
    assert v.rejected[RejectReason.WRONG_ID] == 2
    assert v.accepted == 0


def test_command_wrong_dlc_and_remote_frame(protocol: Protocol) -> None:
    v = CommandValidator(protocol)
    good = command(protocol, CommandCode.RESET, 1)
    assert rejected(v, msg(0x0A0, bytes(good.data) + b"\x00")) is RejectReason.WRONG_DLC
    assert rejected(v, msg(0x0A0, bytes(good.data)[:3])) is RejectReason.WRONG_DLC
    remote = can.Message(arbitration_id=0x0A0, is_extended_id=False, is_remote_frame=True, dlc=4)
    assert rejected(v, remote) is RejectReason.NOT_DATA_FRAME


@settings(deadline=None)  # shared 2-core CI machine: no per-example deadline
@given(st.data())
def test_any_garbled_command_is_rejected(protocol: Protocol, data: st.DataObject) -> None:
    v = CommandValidator(protocol)
    good = bytes(command(protocol, CommandCode.PROFILE, 4, argument=3).data)
    bit = data.draw(st.integers(0, 8 * len(good) - 1))
    garbled = bytearray(good)
    garbled[bit // 8] ^= 1 << (bit % 8)
    assert rejected(v, msg(0x0A0, bytes(garbled))) is RejectReason.BAD_CRC
    assert v.validate(msg(0x0A0, good)).argument == 3


def test_a_stray_unknown_command_does_not_use_up_the_plc_s_next_counter(
    protocol: Protocol,
) -> None:
    """Issue 15: a valid-CRC frame with an unknown code (a faulty node, fuzz) at the PLC's next
    counter; the PLC's own command with that counter is still accepted."""
    v = CommandValidator(protocol)
    assert v.validate(command(protocol, CommandCode.RESET, 4)).counter == 4
    frame = protocol.command
    raw = {"AliveCounter": 5, "Command": 9, "Argument": 0, "CRC": 0}
    payload = frame.message.encode(raw, scaling=False, strict=False)
    raw["CRC"] = e2e_crc(frame.data_id, payload, frame.crc_byte)
    unknown = msg(0x0A0, frame.message.encode(raw, scaling=False, strict=False))
    assert rejected(v, unknown) is RejectReason.UNKNOWN_COMMAND
    assert result(v) is CommandResult.UNKNOWN_COMMAND
    assert v.last_seen_counter == 5 and v.last_counter == 4
    assert v.validate(command(protocol, CommandCode.RESET, 5)).counter == 5


@pytest.mark.parametrize("max_delta", [1, 3])
def test_the_plc_s_refused_arguments_do_not_lock_it_out(protocol: Protocol, max_delta: int) -> None:
    """A known code with a bad argument is the PLC's own frame: it uses up its counter, so any
    number of such refusals in a row leaves the PLC's next command acceptable."""
    v = CommandValidator(protocol, max_delta=max_delta, n_profiles=4)
    assert v.validate(command(protocol, CommandCode.RESET, 1)).counter == 1
    for counter in range(2, 2 + 2 * max_delta + 1):
        bad = command(protocol, CommandCode.PROFILE, counter, argument=9)
        assert rejected(v, bad) is RejectReason.BAD_ARGUMENT
    nxt = 2 + 2 * max_delta + 1
    assert v.validate(command(protocol, CommandCode.RESET, nxt)).counter == nxt % 16


def test_command_arguments(protocol: Protocol) -> None:
    v = CommandValidator(protocol, n_profiles=4)
    assert v.validate(command(protocol, CommandCode.PROFILE, 1, argument=3)).argument == 3
    assert (
        rejected(v, command(protocol, CommandCode.PROFILE, 2, argument=4))
        is RejectReason.BAD_ARGUMENT
    )
    assert (
        rejected(v, command(protocol, CommandCode.MUTE, 3, argument=1)) is RejectReason.BAD_ARGUMENT
    )
    assert result(v) is CommandResult.BAD_ARGUMENT


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"max_delta": 0}, "max_delta"),
        ({"max_delta": 8}, "max_delta"),
        ({"n_profiles": 17}, "n_profiles"),
    ],
)
def test_validator_parameters_are_checked(
    protocol: Protocol, kwargs: dict[str, int], key: str
) -> None:
    with pytest.raises(ConfigError) as info:
        CommandValidator(protocol, **kwargs)
    assert info.value.key == key


def test_daemon_filters_receive_the_command_frame_and_no_other_protocol_frame() -> None:
    config = load_config(CONFIGS / "ns12.yaml")
    filters = receive_filters(config)
    protocol = config.protocol_frames()
    assert passes(filters, protocol.command.frame_id, False)
    for frame in (protocol.stop, protocol.status):
        assert not passes(filters, frame.frame_id, frame.is_extended)


# --- the DBCs and the enums agree --------------------------------------------------------


@pytest.mark.parametrize("path", [DEFAULT_DBC, CIA402_DBC])
def test_value_tables_match_enums(path: object) -> None:
    db = load_database(path)  # type: ignore[arg-type]
    names = ProtocolNames()
    tables = {
        (names.stop, "Reason"): {e.value: e.name for e in StopReason},
        (names.command, "Command"): {e.value: e.name for e in CommandCode},
        (names.status, "DaemonState"): {e.value: e.name for e in DaemonState},
        (names.status, "SensitivityState"): {e.value: e.name for e in SensitivityState},
        (names.status, "LastCmdResult"): {e.value: e.name for e in CommandResult},
        (names.status, "LastStopReason"): {0: "NONE"} | {e.value: e.name for e in StopReason},
    }
    for (message, signal), expected in tables.items():
        sig = db.get_message_by_name(message).get_signal_by_name(signal)
        assert {int(k): str(v) for k, v in (sig.choices or {}).items()} == expected, signal
        assert sig.maximum == max(expected)


def test_protocol_in_the_cia402_example_uses_canopen_safe_ids(cia_db: Database) -> None:
    p = Protocol(cia_db)
    assert p.stop.frame_id == 0x010  # CiA 301 keeps 0x001..0x07F free; beats SYNC 0x080
    assert p.command.frame_id == 0x27D and p.status.frame_id == 0x1FD
    stop = StopFrame(0b11, StopReason.COLLISION, 3)
    assert p.decode_stop(p.encode_stop(stop)) == stop


def test_protocol_reports_missing_pieces(db: Database) -> None:
    with pytest.raises(ConfigError, match=r"VCS_Stp.*near matches: VCS_Stop"):
        Protocol(db, ProtocolNames(stop="VCS_Stp"))
    with pytest.raises(ConfigError, match="no signal 'JointMask'"):
        Protocol(db, ProtocolNames(stop="VCS_Command"))
    text = DEFAULT_DBC.read_text().replace('BA_ "VcsE2EDataID" BO_ 417 23556;', "")
    with pytest.raises(ConfigError, match="VCS_StatusCounters needs a DBC attribute VcsE2EDataID"):
        Protocol(dbc_from_text(text))
    text = DEFAULT_DBC.read_text().replace("BO_ 417 23556;", "BO_ 417 23555;")
    with pytest.raises(ConfigError, match="data IDs must differ"):
        Protocol(dbc_from_text(text))
