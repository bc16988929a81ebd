"""The precompiled decode (codec) and encode (E2E frames) equal cantools, and cantools takes
what they cannot do.

``precompiled_unpacker`` is derived from the DBC signal definitions (little-endian integer
signals: a shift, a mask, a sign extension). It must give cantools' raw values for every
payload, and the codec with it must decode and reject every frame exactly as the codec that
decodes through cantools (``Codec(..., precompile=False)``).
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Any

import can
import pytest
from cantools.database.can import Database, Message
from hypothesis import given, settings
from hypothesis import strategies as st

from vcs_edge.frames import (
    Codec,
    CodecSpec,
    FrameRejected,
    Protocol,
    SignalRef,
    StopFrame,
    StopReason,
    default_spec,
    load_database,
)
from vcs_edge.frames.codec import FramePart, precompiled_unpacker
from vcs_edge.frames.protocol import E2EFrame

from .conftest import (
    CIA402_DBC,
    DBC_HEAD,
    DEFAULT_DBC,
    SHIPPED_MESSAGES,
    cia402_spec,
    dbc_from_text,
    raw_range,
)


def _little_endian_ints(message: Message) -> list[str]:
    return [s.name for s in message.signals if s.byte_order == "little_endian" and not s.is_float]


@pytest.mark.parametrize("message", SHIPPED_MESSAGES)
@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_unpack_equals_cantools_for_every_message(message: Message, data: st.DataObject) -> None:
    names = _little_endian_ints(message)
    unpack = precompiled_unpacker(message, names)
    assert unpack is not None  # every signal of the shipped DBCs is a little-endian integer
    payload = data.draw(st.binary(min_size=message.length, max_size=message.length))
    expected = message.decode_simple(payload, decode_choices=False, scaling=False)
    assert isinstance(expected, dict)
    got = unpack(payload)
    assert got == [expected[n] for n in names]
    assert all(type(v) is int for v in got)


def _raw_values(message: Message) -> st.SearchStrategy[dict[str, int]]:
    return st.fixed_dictionaries({s.name: st.integers(*raw_range(s)) for s in message.signals})


@pytest.mark.parametrize("message", SHIPPED_MESSAGES)
@settings(max_examples=20, deadline=None)
@given(data=st.data())
def test_round_trip_cantools_encode_then_unpack(message: Message, data: st.DataObject) -> None:
    raw = data.draw(_raw_values(message))
    payload = message.encode(raw, scaling=False, strict=False)
    names = [s.name for s in message.signals]
    unpack = precompiled_unpacker(message, names)
    assert unpack is not None
    assert unpack(payload) == [raw[n] for n in names]


def _codecs(db: Database, spec: CodecSpec) -> tuple[Codec, Codec]:
    fast, slow = Codec(db, spec), Codec(db, spec, precompile=False)
    assert fast.precompiled and not slow.precompiled
    return fast, slow


@functools.cache
def _cached_codecs(path: Path, spec: CodecSpec) -> tuple[Codec, Codec]:
    return _codecs(load_database(path), spec)


def _outcome(codec: Codec, msg: can.Message) -> FramePart | tuple[str, int, str]:
    try:
        return codec.decode(msg)
    except FrameRejected as exc:
        return (exc.reason.name, exc.frame_id, str(exc))


SPECS = [
    pytest.param(DEFAULT_DBC, default_spec(6), id="default-6"),
    pytest.param(DEFAULT_DBC, default_spec(12, signs=(1, -1) * 6), id="default-12-signs"),
    pytest.param(CIA402_DBC, cia402_spec(), id="cia402"),
]


@pytest.mark.parametrize(("path", "spec"), SPECS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_codec_decodes_and_rejects_as_with_cantools(
    path: object, spec: CodecSpec, data: st.DataObject
) -> None:
    fast, slow = _cached_codecs(path, spec)  # type: ignore[arg-type]
    frame_id, is_ext = data.draw(st.sampled_from(fast.frames))
    length = fast.layout.slots[[s.frame_id for s in fast.layout.slots].index(frame_id)].length
    # Mostly the right length, sometimes not; any payload (out-of-range values included).
    n = data.draw(st.one_of(st.just(length), st.integers(0, 8)))
    payload = bytearray(data.draw(st.binary(min_size=n, max_size=n)))
    if n == length and data.draw(st.booleans()):  # mostly a valid E2E CRC (if protected)
        fast.seal(frame_id, payload, is_extended=is_ext)
    msg = can.Message(
        arbitration_id=frame_id,
        is_extended_id=is_ext,
        data=payload,
        timestamp=data.draw(st.floats(0, 1e6)),
    )
    assert _outcome(fast, msg) == _outcome(slow, msg)


def test_not_available_marker_rejected_the_same_way(db: Database) -> None:
    fast, slow = _codecs(db, default_spec(6))
    msg = fast.encode_cycle([0.0] * 6, [0.0] * 6, counter=3)[0]
    data = bytearray(msg.data)
    data[1], data[2] = 0x00, (data[2] & 0xC0) | 0x20  # I_J1 (bits 8..21) raw -8192 (0x2000)
    fast.seal(msg.arbitration_id, data)
    msg.data = data
    assert _outcome(fast, msg) == _outcome(slow, msg)
    out = _outcome(fast, msg)
    assert isinstance(out, tuple) and out[0] == "OUT_OF_RANGE" and "I_J1 raw -8192" in out[2]


# --- the fallback: signals the precompiled unpack does not do ---------------------------

FALLBACK_DBC = DBC_HEAD + """
BO_ 256 BigEndian: 8 RC
 SG_ I_A : 7|16@0- (0.01,0) [-300|300] "A" VCS
 SG_ I_B : 23|12@0+ (0.01,-20) [-20|20] "A" VCS
 SG_ Ctr : 56|4@1+ (1,0) [0|15] "" VCS

BO_ 272 Float: 8 RC
 SG_ F_A : 0|32@1- (1,0) [-100|100] "A" VCS
 SG_ Ctr : 56|4@1+ (1,0) [0|15] "" VCS

BO_ 288 Little: 8 RC
 SG_ L_A : 0|16@1- (0.01,0) [-300|300] "A" VCS
 SG_ L_B : 16|16@1- (0.01,0) [-300|300] "A" VCS
 SG_ Armed : 32|1@1+ (1,0) [0|1] "" VCS
 SG_ Ctr : 56|4@1+ (1,0) [0|15] "" VCS

SIG_VALTYPE_ 272 F_A : 1;
"""


def _fallback_spec() -> CodecSpec:
    return CodecSpec(
        measured=(SignalRef("BigEndian", "I_A"), SignalRef("Float", "F_A", 0.5)),
        feedforward=(SignalRef("Little", "L_A"), SignalRef("BigEndian", "I_B", -1.0)),
        cycle_counters=tuple(SignalRef(m, "Ctr") for m in ("BigEndian", "Float", "Little")),
        armed=SignalRef("Little", "Armed"),
    )


def test_fallback_for_big_endian_and_float_signals() -> None:
    db = dbc_from_text(FALLBACK_DBC)
    assert precompiled_unpacker(db.get_message_by_name("BigEndian"), ["I_A"]) is None
    assert precompiled_unpacker(db.get_message_by_name("Float"), ["F_A"]) is None
    # A message whose needed signals are all little-endian integers is precompiled even if
    # another message of the cycle is not.
    codec = Codec(db, _fallback_spec())
    assert codec.precompiled == ("Little",)
    msgs = codec.encode_cycle([12.34, -40.5], [-7.5, 3.21], counter=9, armed=True)
    parts = {p.slot: p for p in (codec.decode(m) for m in msgs)}
    assert parts[0].measured == pytest.approx((12.34,)) and parts[0].counter == 9
    assert parts[0].feedforward == pytest.approx((3.21,))
    assert parts[1].measured == pytest.approx((-40.5,))
    assert parts[2].feedforward == pytest.approx((-7.5,)) and parts[2].armed is True
    # The cantools path still range-checks, NaN of a float signal included.
    bad = can.Message(
        arbitration_id=272, is_extended_id=False, data=bytes.fromhex("0000c07f") + b"\0" * 4
    )
    assert math.isnan(db.get_message_by_name("Float").decode_simple(bad.data, False, False)["F_A"])
    with pytest.raises(FrameRejected) as info:
        codec.decode(bad)
    assert info.value.reason.name == "OUT_OF_RANGE"


@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_fallback_codec_equals_the_all_cantools_codec(data: st.DataObject) -> None:
    db = dbc_from_text(FALLBACK_DBC)
    fast, slow = Codec(db, _fallback_spec()), Codec(db, _fallback_spec(), precompile=False)
    frame_id = data.draw(st.sampled_from([256, 272, 288]))
    payload = data.draw(st.binary(min_size=8, max_size=8))
    msg = can.Message(arbitration_id=frame_id, is_extended_id=False, data=payload)
    a, b = _outcome(fast, msg), _outcome(slow, msg)
    if isinstance(a, FramePart) and isinstance(b, FramePart):  # NaN != NaN: compare by repr
        assert repr(a) == repr(b)
    else:
        assert a == b


# --- the E2E frames: precompiled encode (the stop frame is on the stop path) --------------


def _e2e_frames() -> list[object]:
    return [
        pytest.param(path, name, id=f"{path.stem}:{name}")
        for path in (DEFAULT_DBC, CIA402_DBC)
        for name in ("stop", "command", "status", "counters")
    ]


@functools.cache
def _e2e_pair(path: Path, name: str) -> tuple[E2EFrame, E2EFrame]:
    fast: E2EFrame = getattr(Protocol(load_database(path)), name)
    slow: E2EFrame = getattr(Protocol(load_database(path)), name)
    assert fast._fields is not None  # every E2E frame of the shipped DBCs is precompiled
    slow._fields = None  # the cantools path only
    return fast, slow


def _encoded(frame: E2EFrame, values: dict[str, Any]) -> tuple[str, bytes, int] | str:
    try:
        msg = frame.encode(values)
    except ValueError as exc:
        return f"ValueError: {exc}"
    return (type(msg.data).__name__, bytes(msg.data), msg.arbitration_id)


@pytest.mark.parametrize(("path", "name"), _e2e_frames())
@settings(max_examples=80, deadline=None)
@given(data=st.data())
def test_e2e_encode_equals_the_cantools_path(path: Path, name: str, data: st.DataObject) -> None:
    fast, slow = _e2e_pair(path, name)
    values: dict[str, Any] = {}
    for sig in fast.message.signals:
        if sig.name == "CRC":
            continue
        top = (1 << sig.length) - 1
        values[sig.name] = data.draw(
            st.one_of(
                st.integers(0, top),  # mostly valid, some outside the DBC range
                st.integers(-2, top + 2),
                st.booleans(),
                st.sampled_from([StopReason.COLLISION, 1.0]),
            ),
            label=sig.name,
        )
    if data.draw(st.booleans(), label="drop or add a signal"):
        if data.draw(st.booleans()):
            values.pop(data.draw(st.sampled_from(sorted(values))))
        else:
            values["NoSuchSignal"] = 1
    assert _encoded(fast, values) == _encoded(slow, values)


def test_e2e_encode_worked_example_of_protocol_md(db: Database) -> None:
    msg = Protocol(db).encode_stop(StopFrame(0b101, StopReason.COLLISION, 3, 0))
    assert bytes(msg.data) == bytes.fromhex("2d03050001")  # docs/protocol.md, "Worked example"
