"""Codec: spec validation against the DBC, decoding, rejection reasons, filters, CiA 402."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import can
import pytest
from cantools.database.can import Database
from hypothesis import given, settings
from hypothesis import strategies as st

from vcs_edge.errors import ConfigError, FrameError
from vcs_edge.frames import (
    Codec,
    CodecSpec,
    FramePart,
    FrameRejected,
    Pairer,
    PairingConfig,
    RejectReason,
    SignalRef,
    can_filters_for,
    default_spec,
    load_database,
)

from .conftest import CIA_RATED_A, DEFAULT_DBC, cia402_spec, dbc_from_text, passes


def config_error(db: Database, spec: CodecSpec) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        Codec(db, spec)
    return info.value


# --- spec validation ---------------------------------------------------------------------


def test_unknown_message_names_near_matches(db: Database) -> None:
    spec = default_spec(6)
    bad = dataclasses.replace(
        spec, measured=(SignalRef("VCS_MeasCurent1", "I_J1"), *spec.measured[1:])
    )
    err = config_error(db, bad)
    assert err.key == "measured[0].message"
    assert "'VCS_MeasCurent1' is not in the DBC" in str(err)
    assert "near matches: VCS_MeasCurrent1" in str(err)


def test_unknown_signal_names_near_matches_and_where_it_lives(db: Database) -> None:
    spec = default_spec(6)
    typo = (*spec.feedforward[:2], SignalRef("VCS_FfCurrent1", "Iff_j3"), *spec.feedforward[3:])
    err = config_error(db, dataclasses.replace(spec, feedforward=typo))
    assert err.key == "feedforward[2].signal"
    assert "VCS_FfCurrent1 has no signal 'Iff_j3'" in str(err)
    assert "Iff_J3" in str(err)
    wrong_frame = (*spec.measured[:4], SignalRef("VCS_MeasCurrent1", "I_J5"), spec.measured[5])
    err = config_error(db, dataclasses.replace(spec, measured=wrong_frame))
    assert "a signal of that name is in VCS_MeasCurrent2" in str(err)


def test_signal_used_twice(db: Database) -> None:
    spec = default_spec(2)
    err = config_error(db, dataclasses.replace(spec, measured=(spec.measured[0],) * 2))
    assert err.key == "measured[1]"
    assert "already used by measured[0]" in str(err)


def test_joint_counts_must_agree(db: Database) -> None:
    spec = default_spec(3)
    assert (
        config_error(db, dataclasses.replace(spec, feedforward=spec.feedforward[:2])).key
        == "feedforward"
    )
    assert config_error(db, CodecSpec((), ())).key == "measured"


@pytest.mark.parametrize("scale", [0.0, math.inf, math.nan])
def test_scale_must_be_finite_and_non_zero(db: Database, scale: float) -> None:
    spec = default_spec(1)
    bad = dataclasses.replace(spec, measured=(SignalRef("VCS_MeasCurrent1", "I_J1", scale),))
    assert config_error(db, bad).key == "measured[0].scale"


def test_every_message_needs_a_counter_when_counters_are_used(db: Database) -> None:
    spec = default_spec(6)
    err = config_error(db, dataclasses.replace(spec, cycle_counters=spec.cycle_counters[:-1]))
    assert "missing for VCS_FfCurrent2" in str(err)


def test_counter_on_a_message_outside_the_cycle(db: Database) -> None:
    spec = default_spec(4)
    extra = (*spec.cycle_counters, SignalRef("VCS_MeasCurrent3", "CycleCounter"))
    assert "pairs nothing" in str(config_error(db, dataclasses.replace(spec, cycle_counters=extra)))


def test_counter_must_be_unsigned_integer_without_scaling(db: Database) -> None:
    spec = default_spec(1)
    counters = (SignalRef("VCS_MeasCurrent1", "I_J2"), spec.cycle_counters[1])
    err = config_error(db, dataclasses.replace(spec, cycle_counters=counters))
    assert "must be unsigned with scale 1" in str(err)


def test_counters_must_have_one_width(db: Database) -> None:
    text = (
        load_text()
        .replace("BO_ 272 VCS_FfCurrent1: 8 RC", "BO_ 272 VCS_FfCurrent1: 8 RC")
        .replace(
            ' SG_ CycleCounter : 56|6@1+ (1,0) [0|63] "" VCS\n SG_ Armed',
            ' SG_ CycleCounter : 56|5@1+ (1,0) [0|31] "" VCS\n SG_ Armed',
        )
    )
    err = config_error(dbc_from_text(text), default_spec(4))
    assert "cycle counters differ in width: 5 bits (VCS_FfCurrent1.CycleCounter), 6 bits" in str(
        err
    )


def test_default_spec_joint_range() -> None:
    with pytest.raises(ConfigError):
        default_spec(13)
    with pytest.raises(ConfigError):
        default_spec(2, signs=(1, 2))


def test_load_database_errors(tmp_path: Path) -> None:
    base = tmp_path
    with pytest.raises(ConfigError, match="not found"):
        load_database(base / "missing.dbc")
    broken = base / "broken.dbc"
    broken.write_text('VERSION ""\nBO_ 1 M: 1 X\n SG_ A : 0|16@1+ (1,0) [0|1] "" X\n')
    with pytest.raises(ConfigError) as info:
        load_database(broken)
    assert info.value.path == str(broken)


def load_text() -> str:
    return DEFAULT_DBC.read_text()


# --- layout and filters ------------------------------------------------------------------


def test_six_joint_layout_uses_two_plus_two_frames(codec6: Codec) -> None:
    layout = codec6.layout
    assert [s.frame_id for s in layout.slots] == [0x100, 0x101, 0x110, 0x111]
    assert layout.slots[1].measured_joints == (3, 4, 5)
    assert layout.slots[2].has_armed and layout.slots[2].has_cycle_start
    assert all(s.has_e2e for s in layout.slots)
    assert layout.counter_modulus == 64
    assert layout.complete_mask == 0b1111


def test_twelve_joints_take_four_plus_four_frames(db: Database) -> None:
    codec = Codec(db, default_spec(12))
    assert [s.frame_id for s in codec.layout.slots] == [
        *range(0x100, 0x104),
        *range(0x110, 0x114),
    ]


def test_can_filters_pass_exactly_the_codec_frames(codec6: Codec) -> None:
    # 0x100, 0x101, 0x110, 0x111: bits 0 and 4 free
    filters = can_filters_for(codec6.frames)  # as the daemon's receive_filters builds them
    assert filters == [{"can_id": 0x100, "can_mask": 0x7EE, "extended": False}]
    # 0x102 is a current frame of the protocol, not of a six-joint robot
    with (
        can.Bus(interface="virtual", channel="vcs-frames-test", receive_own_messages=False) as tx,
        can.Bus(
            interface="virtual", channel="vcs-frames-test", can_filters=filters
        ) as rx,
    ):
        for fid, ext in [
            (0x100, False),
            (0x102, False),
            (0x111, False),
            (0x100, True),
            (0x080, False),
        ]:
            tx.send(can.Message(arbitration_id=fid, is_extended_id=ext, data=bytes(8)))
        got = []
        while (m := rx.recv(timeout=0.05)) is not None:
            got.append((m.arbitration_id, m.is_extended_id))
    assert got == [(0x100, False), (0x111, False)]


@settings(max_examples=200, deadline=None)
@given(
    frames=st.lists(
        st.one_of(
            st.tuples(st.integers(0, 0x7FF), st.just(False)),
            st.tuples(st.integers(0x1FFF_FFF0, 0x1FFF_FFFF), st.just(True)),
            st.tuples(st.integers(0x100, 0x11F), st.booleans()),
        ),
        max_size=24,
    ),
    probes=st.lists(st.tuples(st.integers(0, 0x1FFF_FFFF), st.booleans()), max_size=20),
)
def test_merged_can_filters_pass_exactly_the_frames_given(
    frames: list[tuple[int, bool]], probes: list[tuple[int, bool]]
) -> None:
    filters = can_filters_for(frames)
    assert len(filters) <= len(set(frames))
    for fid, ext in [*frames, *probes, *[(f ^ 1, e) for f, e in frames]]:
        if not ext and fid > 0x7FF:
            continue  # no such standard ID
        assert passes(filters, fid, ext) is ((fid, ext) in set(frames)), (fid, ext, filters)


def test_can_filters_merge_a_block_of_ids_into_one() -> None:
    assert can_filters_for([(0x100 + k, False) for k in range(8)]) == [
        {"can_id": 0x100, "can_mask": 0x7F8, "extended": False}
    ]
    # 0x100 and 0x103 differ in two bits: no single filter holds exactly both
    assert len(can_filters_for([(0x100, False), (0x103, False)])) == 2


# --- decoding ----------------------------------------------------------------------------


def test_decode_applies_scale_and_sign(db: Database) -> None:
    spec = default_spec(2, signs=(1, -1))
    codec = Codec(db, spec)
    frames = codec.encode_cycle(
        [1.25, -3.5], [0.5, 2.0], counter=9, armed=False, cycle_start=True, t=2.5
    )
    meas = codec.decode(frames[0])
    ff = codec.decode(frames[1])
    assert meas.measured == pytest.approx((1.25, -3.5))
    assert meas.counter == 9 and meas.t == 2.5 and meas.armed is None
    assert ff.feedforward == pytest.approx((0.5, 2.0))
    assert ff.armed is False and ff.cycle_start is True
    # The wire carries the drive's sign: joint 2 raw is +3.5 A / 0.005 = 700.
    raw = db.get_message_by_name("VCS_MeasCurrent1").decode_simple(
        bytes(frames[0].data), scaling=False
    )
    assert raw["I_J2"] == 700


def reject(codec: Codec, msg: can.Message) -> RejectReason:
    with pytest.raises(FrameRejected) as info:
        codec.decode(msg)
    assert isinstance(info.value, FrameError)
    assert info.value.frame_id == msg.arbitration_id
    return info.value.reason


def test_rejections(codec6: Codec) -> None:
    good = codec6.encode_cycle([0.0] * 6, [0.0] * 6)[0]
    data = bytes(good.data)
    std = {"is_extended_id": False}
    assert (
        reject(codec6, can.Message(arbitration_id=0x102, data=data, **std))
        is RejectReason.UNKNOWN_ID
    )
    assert (
        reject(codec6, can.Message(arbitration_id=0x100, data=data, is_extended_id=True))
        is RejectReason.UNKNOWN_ID
    )
    assert (
        reject(codec6, can.Message(arbitration_id=0x100, data=data[:7], **std))
        is RejectReason.WRONG_DLC
    )
    remote = can.Message(arbitration_id=0x100, is_remote_frame=True, dlc=8, **std)
    assert reject(codec6, remote) is RejectReason.NOT_DATA_FRAME
    error = can.Message(arbitration_id=0x100, is_error_frame=True, data=data, **std)
    assert reject(codec6, error) is RejectReason.NOT_DATA_FRAME
    fd = can.Message(arbitration_id=0x100, is_fd=True, data=data, **std)
    assert reject(codec6, fd) is RejectReason.NOT_DATA_FRAME


def _outcome(decode: Callable[[], object]) -> object:
    """The part's fields, or the rejection's reason and text."""
    try:
        part = decode()
    except FrameRejected as exc:
        return ("rejected", exc.reason, exc.frame_id, str(exc))
    assert isinstance(part, FramePart)
    return dataclasses.astuple(part)


_CURRENT_IDS = (0x100, 0x101, 0x110, 0x111)


@settings(max_examples=300, deadline=None)
@given(
    frame_id=st.sampled_from((*_CURRENT_IDS, 0x102, 0x7FF, 0x1FFFFFFF)),
    is_extended=st.booleans(),
    data=st.binary(max_size=8),
    valid=st.booleans(),
    t=st.floats(0.0, 1e10),
)
def test_decode_frame_from_fields_equals_decode_of_the_message(
    codec6: Codec, frame_id: int, is_extended: bool, data: bytes, valid: bool, t: float
) -> None:
    """The replay's Message-free path (decode_frame) gives what decode gives the classic data
    frame: the same part, or the same rejection with the same text."""
    payload = bytearray(data)
    if valid and frame_id in _CURRENT_IDS and not is_extended:
        payload = bytearray(data.ljust(8, b"\0"))  # a frame of the right length, sealed
        codec6.seal(frame_id, payload)
    msg = can.Message(
        timestamp=t, arbitration_id=frame_id, is_extended_id=is_extended, data=payload
    )
    assert _outcome(lambda: codec6.decode_frame(frame_id, is_extended, payload, t)) == _outcome(
        lambda: codec6.decode(msg)
    )


def sealed(codec: Codec, frame_id: int, data: bytes) -> can.Message:
    out = bytearray(data)
    codec.seal(frame_id, out)
    return can.Message(arbitration_id=frame_id, is_extended_id=False, data=out)


def test_not_available_marker_is_out_of_range(db: Database, codec6: Codec) -> None:
    message = db.get_message_by_name("VCS_MeasCurrent1")
    values = {"CRC": 0, "I_J1": 0, "I_J2": -8192, "I_J3": 0, "CycleCounter": 1}  # -8192 = n/a
    data = message.encode(values, scaling=False, strict=False)
    assert reject(codec6, sealed(codec6, 0x100, data)) is RejectReason.OUT_OF_RANGE
    values["I_J2"] = -8191  # the most negative valid value
    data = message.encode(values, scaling=False, strict=False)
    part = codec6.decode(sealed(codec6, 0x100, data))
    assert part.measured[1] == pytest.approx(-40.955)


# --- E2E of the current frames -----------------------------------------------------------


def test_current_frames_carry_the_e2e_crc_by_hand(codec6: Codec) -> None:
    """CRC-8/SAE-J1850 over the data ID (LE) and bytes 1..7, as docs/protocol.md says."""
    from vcs_edge.frames import crc8_sae_j1850

    ids = {0x100: 0x5C10, 0x101: 0x5C11, 0x110: 0x5C20, 0x111: 0x5C21}
    for msg in codec6.encode_cycle([1.0] * 6, [-2.0] * 6, counter=17, armed=True):
        d = bytes(msg.data)
        data_id = ids[msg.arbitration_id]
        assert d[0] == crc8_sae_j1850(bytes([data_id & 0xFF, data_id >> 8]) + d[1:])
        assert codec6.decode(msg).counter == 17


def test_a_corrupted_or_misrouted_current_frame_is_bad_crc(codec6: Codec) -> None:
    good = codec6.encode_cycle([1.0] * 6, [-2.0] * 6, counter=3)
    for bit in range(64):
        data = bytearray(good[0].data)
        data[bit // 8] ^= 1 << (bit % 8)
        msg = can.Message(arbitration_id=0x100, is_extended_id=False, data=data)
        assert reject(codec6, msg) is RejectReason.BAD_CRC, bit
    # the same layout on another protected ID: its data ID differs
    moved = can.Message(arbitration_id=0x101, is_extended_id=False, data=good[0].data)
    assert reject(codec6, moved) is RejectReason.BAD_CRC


def test_seal_fills_in_the_crc_after_a_patch(codec6: Codec) -> None:
    msg = codec6.encode_cycle([0.5] * 6, [0.5] * 6, counter=1)[2]
    data = bytearray(msg.data)
    data[7] = (data[7] & 0xC0) | 42
    codec6.seal(0x110, data)
    part = codec6.decode(can.Message(arbitration_id=0x110, is_extended_id=False, data=data))
    assert part.counter == 42
    with pytest.raises(KeyError):
        codec6.seal(0x102, data)


def test_a_half_protected_message_is_a_config_error(db: Database) -> None:
    from .conftest import DEFAULT_DBC

    text = DEFAULT_DBC.read_text()
    no_id = text.replace('BA_ "VcsE2EDataID" BO_ 256 23568;\n', "")
    with pytest.raises(ConfigError, match="CRC signal but no VcsE2EDataID"):
        Codec(dbc_from_text(no_id), default_spec(6))
    no_crc = text.replace(' SG_ CRC : 0|8@1+ (1,0) [0|255] "" VCS\n SG_ I_J1', " SG_ I_J1", 1)
    with pytest.raises(ConfigError, match="VcsE2EDataID but no CRC"):
        Codec(dbc_from_text(no_crc), default_spec(6))


def test_two_protected_messages_cannot_share_a_data_id() -> None:
    from .conftest import DEFAULT_DBC

    text = DEFAULT_DBC.read_text().replace(
        'BA_ "VcsE2EDataID" BO_ 272 23584;', 'BA_ "VcsE2EDataID" BO_ 272 23568;'
    )
    with pytest.raises(ConfigError, match="VCS_MeasCurrent1 and VCS_FfCurrent1 have the same"):
        Codec(dbc_from_text(text), default_spec(6))


def test_the_cia402_example_has_no_e2e(cia_db: Database) -> None:
    assert not any(s.has_e2e for s in Codec(cia_db, cia402_spec()).layout.slots)


def test_encode_refuses_values_the_dbc_cannot_carry(codec6: Codec) -> None:
    with pytest.raises(ValueError, match="VCS_MeasCurrent1"):
        codec6.encode_cycle([41.0] + [0.0] * 5, [0.0] * 6)


# --- CiA 402 -----------------------------------------------------------------------------


def test_cia402_permille_scaling(cia_db: Database) -> None:
    codec = Codec(cia_db, cia402_spec(signs=(1, -1, 1, 1, 1, 1)))
    layout = codec.layout
    assert layout.counter_modulus is None
    assert len(layout.slots) == 13  # 6 TPDO1 + 6 RPDO2 + Controller_State
    tpdo = cia_db.get_message_by_name("Drive1_TPDO1")
    # 800 per mille of 12.5 A rated = 10 A
    frame = can.Message(
        arbitration_id=0x181,
        is_extended_id=False,
        data=tpdo.encode({"Statusword": 0x0027, "CurrentActual": 800}),
    )
    assert codec.decode(frame).measured == pytest.approx((10.0,))
    frame2 = can.Message(
        arbitration_id=0x182,
        is_extended_id=False,
        data=cia_db.get_message_by_name("Drive2_TPDO1").encode(
            {"Statusword": 0x27, "CurrentActual": -1000}
        ),
    )
    assert codec.decode(frame2).measured == pytest.approx((12.5,))  # sign flipped
    rpdo = cia_db.get_message_by_name("Drive3_RPDO2")
    frame3 = can.Message(
        arbitration_id=0x303, is_extended_id=False, data=rpdo.encode({"TorqueOffset": 250})
    )
    assert codec.decode(frame3).feedforward == pytest.approx((2.0,))  # 250 per mille of 8 A


def test_cia402_cycle_pairs_by_time_window(cia_db: Database) -> None:
    codec = Codec(cia_db, cia402_spec())
    measured = [r * 0.1 for r in CIA_RATED_A]
    feedforward = [-r * 0.2 for r in CIA_RATED_A]
    pairer = Pairer(codec.layout, PairingConfig(window_s=0.001))
    samples = []
    for k in range(3):
        for i, frame in enumerate(
            codec.encode_cycle(measured, feedforward, armed=True, cycle_start=k == 0)
        ):
            frame.timestamp = k * 0.002 + i * 60e-6  # 13 frames in ~0.8 ms after SYNC, 2 ms period
            if (s := pairer.push(codec.decode(frame))) is not None:
                samples.append(s)
    assert len(samples) == 3
    assert samples[0].measured == pytest.approx(measured, abs=CIA_RATED_A[0] / 1000)
    assert samples[0].feedforward == pytest.approx(feedforward, abs=CIA_RATED_A[0] / 1000)
    assert [s.cycle_start for s in samples] == [True, False, False]
    assert all(s.armed and s.counter is None for s in samples)
