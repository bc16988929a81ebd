"""Decode drive-current and feedforward frames into per-joint partial values, via cantools.

A :class:`Codec` is built from a cantools :class:`~cantools.database.can.Database` and a
:class:`~vcs_edge.frames.spec.CodecSpec`. At construction it checks the spec against the DBC and
precompiles, per CAN ID, what to pull out of a frame; :meth:`Codec.decode` then does one dict
lookup, one unpack and a few multiplications per frame.

The unpack is precompiled from the DBC's signal definitions when every signal the spec needs
from a message is a little-endian integer signal (the default protocol, the CiA 402 example):
the payload is read as one little-endian integer and each signal is a shift, a mask and a sign
extension, exactly what cantools does for such a signal (tested against cantools for every
message of the shipped DBCs). Any other message (a big-endian or float signal) is decoded by
``cantools.Message.decode``. No layout is written by hand.

Every message that carries a mapped value is a *slot* of the control cycle; a cycle is complete
when every slot has arrived (see :mod:`vcs_edge.frames.pairing`).

**E2E**: a message with a ``CRC`` signal (one whole byte) and a ``VcsE2EDataID`` attribute is
E2E protected as the stop frame is (:mod:`vcs_edge.frames.e2e`): :meth:`Codec.decode` refuses a
frame whose CRC does not hold (``BAD_CRC``) before anything else of it is read, and
:meth:`Codec.encode_cycle` fills it in. Its cycle counter is the alive counter. The default
protocol's current frames are protected; a DBC without the signal (the CiA 402 example) is not.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import can
import cantools
from can.typechecking import CanFilter
from cantools.database.can import Database, Message, Signal

from vcs_edge.errors import ConfigError
from vcs_edge.frames._dbc import near_matches, raw_bounds
from vcs_edge.frames.e2e import CRC_SIGNAL, DATA_ID_ATTRIBUTE, FrameCrc
from vcs_edge.frames.rejects import FrameRejected, RejectReason
from vcs_edge.frames.spec import MAX_JOINTS, CodecSpec, SignalRef

_EXTENDED = 0x8000_0000  # lookup-key bit for 29-bit IDs, as cantools uses internally
_STD_MASK = 0x7FF
_EXT_MASK = 0x1FFF_FFFF


def frame_key(frame_id: int, is_extended: bool) -> int:
    """Lookup key for a CAN ID: 11-bit and 29-bit IDs with the same number are different frames."""
    return frame_id | _EXTENDED if is_extended else frame_id


def can_filters_for(frames: Sequence[tuple[int, bool]]) -> list[CanFilter]:
    """python-can ``can_filters`` that pass exactly these ``(frame_id, is_extended)`` frames, in
    few entries: two filters with the same mask whose IDs differ in one masked bit become one
    with that bit free, which passes exactly the IDs of both (0x100, 0x101, 0x110 and 0x111 are
    one filter, mask 0x7EE). Fewer entries are a cheaper match per frame, in the kernel and in
    python-can's software filter of the virtual bus; the widest filter comes first."""
    out: list[CanFilter] = []
    for ext, full in ((False, _STD_MASK), (True, _EXT_MASK)):
        terms = {(fid, full) for fid, e in set(frames) if e is ext}
        while (pair := _mergeable(terms)) is not None:
            (id_a, mask), other = pair
            terms -= {(id_a, mask), other}
            bit = id_a ^ other[0]
            terms.add((id_a & ~bit, mask & ~bit))
        for fid, mask in sorted(terms, key=lambda term: (bin(term[1]).count("1"), term[0])):
            out.append({"can_id": fid, "can_mask": mask, "extended": ext})
    return out


def _mergeable(
    terms: set[tuple[int, int]],
) -> tuple[tuple[int, int], tuple[int, int]] | None:
    """Two ``(id, mask)`` filters with the same mask whose IDs differ in one masked bit."""
    ordered = sorted(terms)
    for i, (id_a, mask_a) in enumerate(ordered):
        for id_b, mask_b in ordered[i + 1 :]:
            bit = id_a ^ id_b
            if mask_a == mask_b and bit & mask_a and bit & (bit - 1) == 0:
                return (id_a, mask_a), (id_b, mask_b)
    return None


@dataclass(frozen=True, slots=True)
class Slot:
    """One message of the control cycle and what it carries (joint indices are 0-based)."""

    index: int
    message: str
    frame_id: int
    is_extended: bool
    length: int
    measured_joints: tuple[int, ...]
    feedforward_joints: tuple[int, ...]
    has_counter: bool
    has_armed: bool
    has_cycle_start: bool
    has_e2e: bool = False


@dataclass(frozen=True, slots=True)
class CycleLayout:
    """Shape of one control cycle: the slots, the joint count and the counter modulus
    (``None``: the protocol has no cycle counter and frames are paired by time window)."""

    n_joints: int
    slots: tuple[Slot, ...]
    counter_modulus: int | None

    @property
    def complete_mask(self) -> int:
        """Bit ``i`` set for every slot ``i``: the mask of a complete cycle."""
        return (1 << len(self.slots)) - 1


@dataclass(slots=True)
class FramePart:
    """What one frame contributes to its cycle.

    ``measured[k]`` is joint ``layout.slots[slot].measured_joints[k]`` in amperes (spec scale
    applied), likewise ``feedforward``. ``counter``, ``armed`` and ``cycle_start`` are ``None``
    when this frame does not carry them. ``t`` is the frame timestamp in seconds.

    Read-only by convention: not ``frozen``, because a frozen dataclass's ``__init__`` costs
    about five times as much and one is built per received frame.
    """

    slot: int
    t: float
    counter: int | None
    measured: tuple[float, ...]
    feedforward: tuple[float, ...]
    armed: bool | None
    cycle_start: bool | None


# (signal name, factor, offset): amperes = raw * factor + offset, factor/offset fold the DBC
# scaling and the spec scale into one multiply-add.
_Linear = tuple[str, float, float]


class _Unpacker:
    """``values(payload)``: the raw value of each of a plan's signals, in its order."""

    def values(self, data: bytearray) -> list[Any]:
        raise NotImplementedError

    def __call__(self, data: bytes | bytearray) -> list[Any]:
        return self.values(bytearray(data))


class _Field:
    """A little-endian integer signal: its raw value in payload integer ``v`` (see
    :func:`precompiled_unpacker`)."""

    __slots__ = ("mask", "shift", "sign")

    def __init__(self, shift: int, mask: int, sign: int) -> None:
        self.shift = shift
        self.mask = mask
        self.sign = sign


class _PrecompiledUnpacker(_Unpacker):
    __slots__ = ("fields",)

    def __init__(self, fields: list[_Field]) -> None:
        self.fields = fields

    def values(self, data: bytearray) -> list[int]:
        # Signed: a payload with its top bit set is a negative integer instead of one above
        # 2**63, whose bits are the same for >> and & (Python's >> sign-extends); it stays a
        # machine-sized integer in the compiled build.
        v = int.from_bytes(data, "little", signed=True)
        return [((v >> f.shift & f.mask) ^ f.sign) - f.sign for f in self.fields]


class _CantoolsUnpacker(_Unpacker):
    __slots__ = ("decode", "keys")

    def __init__(self, message: Message, names: Sequence[str]) -> None:
        self.decode: Callable[..., Any] = message.decode_simple  # takes a bytearray too
        self.keys = tuple(names)

    def values(self, data: bytearray) -> list[Any]:
        # scaling=False: raw values, range-checked exactly against precomputed raw bounds.
        raw = self.decode(data, False, False)
        return [raw[k] for k in self.keys]


def precompiled_unpacker(message: Message, names: Sequence[str]) -> _Unpacker | None:
    """An unpacker ``payload -> [raw value of each of names]``, derived from the DBC signal
    definitions, equal to ``message.decode_simple(payload, False, False)`` for those signals on
    a payload of ``message.length`` bytes; ``None`` when a signal is not a little-endian integer
    signal within the message (then use cantools).

    A little-endian (Intel) signal with start bit ``s`` (its LSB) and length ``n`` is bits
    ``s .. s+n-1`` of the payload read as one little-endian integer; a signed one is then
    sign-extended from bit ``n-1``: ``((v >> s & mask) ^ sign) - sign`` with ``sign = 2**(n-1)``
    (``sign = 0`` for unsigned signals leaves the value as it is)."""
    fields = []
    for name in names:
        sig = message.get_signal_by_name(name)
        if (
            sig.byte_order != "little_endian"
            or sig.is_float
            or sig.length < 1
            or sig.start < 0
            or sig.start + sig.length > 8 * message.length
        ):
            return None
        sign = 1 << (sig.length - 1) if sig.is_signed else 0
        fields.append(_Field(sig.start, (1 << sig.length) - 1, sign))
    return _PrecompiledUnpacker(fields)


class _Scaled:
    """A value of a plan: ``raw[index] * factor + offset`` (see ``_Linear``)."""

    __slots__ = ("factor", "index", "offset")

    def __init__(self, index: int, factor: float, offset: float) -> None:
        self.index = index
        self.factor = factor
        self.offset = offset


class _Check:
    """A range check of a plan: ``lo <= raw[index] <= hi``."""

    __slots__ = ("hi", "index", "lo")

    def __init__(self, index: int, lo: float, hi: float) -> None:
        self.index = index
        self.lo = lo
        self.hi = hi


class _Plan:
    """Precompiled decode plan for one CAN ID (plain classes with slots throughout: native
    objects in the compiled build, and attribute access is on the per-frame path)."""

    __slots__ = (
        "armed",
        "checks",
        "counter",
        "crc",
        "crc_byte",
        "crc_data_id",
        "cycle_start",
        "feedforward",
        "frame_id",
        "is_fd",
        "length",
        "measured",
        "message",
        "names",
        "precompiled",
        "slot",
        "unpack",
    )

    def __init__(
        self,
        *,
        slot: int,
        message: Message,
        measured: tuple[_Linear, ...],
        feedforward: tuple[_Linear, ...],
        counter: str | None,
        armed: _Linear | None,
        cycle_start: _Linear | None,
        checked: tuple[str, ...],
        precompile: bool,
        e2e: tuple[int, int] | None = None,
    ) -> None:
        self.slot = slot
        # (data ID, CRC byte) of an E2E-protected message: its CRC rule, precomputed
        self.crc_byte = -1 if e2e is None else e2e[1]
        self.crc_data_id = 0 if e2e is None else e2e[0]
        self.crc = None if e2e is None else FrameCrc(e2e[0], e2e[1], message.length)
        self.message = message
        self.frame_id = message.frame_id
        self.is_fd = bool(message.is_fd)
        self.length = message.length
        # Every signal the plan reads, once, in this order: the unpacked values are by position.
        names = [lin[0] for lin in (*measured, *feedforward)]
        names += [x[0] for x in (armed, cycle_start) if x is not None]
        if counter is not None:
            names.append(counter)
        self.names = tuple(names)
        pos = {name: i for i, name in enumerate(names)}

        def scaled(lin: _Linear) -> _Scaled:
            return _Scaled(pos[lin[0]], lin[1], lin[2])

        self.measured = [scaled(lin) for lin in measured]
        self.feedforward = [scaled(lin) for lin in feedforward]
        self.counter = -1 if counter is None else pos[counter]
        self.armed = None if armed is None else scaled(armed)
        self.cycle_start = None if cycle_start is None else scaled(cycle_start)
        fast = precompiled_unpacker(message, names) if precompile else None
        self.precompiled = fast is not None
        self.unpack: _Unpacker = fast if fast is not None else _CantoolsUnpacker(message, names)
        checks = []
        for name in checked:
            signal = message.get_signal_by_name(name)
            lo, hi = raw_bounds(signal)
            if self.precompiled and _bit_range_within(signal, lo, hi):
                continue  # no raw value of this width can be out of range
            checks.append(_Check(pos[name], lo, hi))
        self.checks = checks


def _bit_range_within(signal: Signal, lo: float, hi: float) -> bool:
    """Whether every raw value of this integer signal lies in ``lo..hi``."""
    n = signal.length
    low, high = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if signal.is_signed else (0, (1 << n) - 1)
    return lo <= low and high <= hi


class Codec:
    """Decoder (and, for simulators and tests, encoder) of the per-cycle current frames.

    Raises :class:`ConfigError` (``key`` names the spec field, e.g. ``measured[2].signal``) at
    construction when the spec names a message or signal the DBC does not have (with near
    matches), uses a signal twice, has a zero or non-finite scale, maps a multiplexed message, or
    breaks the counter rules of :class:`CodecSpec`.
    """

    def __init__(self, db: Database, spec: CodecSpec, *, precompile: bool = True) -> None:
        self.spec = spec
        self.layout, self._plans = _compile(db, spec, precompile)
        self._plan_by_slot = sorted(self._plans.values(), key=lambda p: p.slot)

    @property
    def precompiled(self) -> tuple[str, ...]:
        """Names of the messages decoded by the precompiled unpack (the others by cantools;
        ``precompile=False`` makes every message go through cantools)."""
        return tuple(p.message.name for p in self._plan_by_slot if p.precompiled)

    @property
    def data_ids(self) -> tuple[int, ...]:
        """The E2E data IDs of the protected current messages."""
        return tuple(p.crc_data_id for p in self._plan_by_slot if p.crc is not None)

    @property
    def frames(self) -> tuple[tuple[int, bool], ...]:
        """``(frame_id, is_extended)`` of every frame the codec decodes."""
        return tuple((s.frame_id, s.is_extended) for s in self.layout.slots)

    def seal(self, frame_id: int, data: bytearray, *, is_extended: bool = False) -> None:
        """Fill in the E2E CRC of a current frame whose payload was changed in place (a frame
        player patching the cycle counter); nothing for an unprotected message."""
        plan = self._plans.get(frame_key(frame_id, is_extended))
        if plan is None:
            raise KeyError(f"frame 0x{frame_id:X} is not a current frame of this codec")
        if plan.crc is not None:
            data[plan.crc_byte] = plan.crc.of(data)

    def decode(self, msg: can.Message) -> FramePart:
        """Decode one received frame. Raises :class:`FrameRejected` (a ``FrameError``) with a
        :class:`RejectReason` for an unknown ID, a non-data frame, a wrong DLC, an unpack
        failure or a value outside its DBC range."""
        fid = msg.arbitration_id
        plan = self._plans.get(fid | _EXTENDED if msg.is_extended_id else fid)
        if plan is None:
            raise FrameRejected(RejectReason.UNKNOWN_ID, fid, "no message with this ID in the spec")
        if msg.is_remote_frame or msg.is_error_frame or msg.is_fd != plan.is_fd:
            raise FrameRejected(RejectReason.NOT_DATA_FRAME, fid, _frame_kind(msg))
        return _decode(plan, fid, msg.data, msg.timestamp)

    def decode_frame(
        self, frame_id: int, is_extended: bool, data: bytes | bytearray, t: float
    ) -> FramePart:
        """:meth:`decode` of a classic data frame given by its fields (a log replay's, which
        builds no :class:`can.Message`): the same part, or the same rejection."""
        plan = self._plans.get(frame_id | _EXTENDED if is_extended else frame_id)
        if plan is None:
            raise FrameRejected(
                RejectReason.UNKNOWN_ID, frame_id, "no message with this ID in the spec"
            )
        if plan.is_fd:
            raise FrameRejected(RejectReason.NOT_DATA_FRAME, frame_id, _CLASSIC_FOR_FD)
        return _decode(plan, frame_id, data, t)

    def encode_cycle(
        self,
        measured: Sequence[float],
        feedforward: Sequence[float],
        *,
        counter: int = 0,
        armed: bool = True,
        cycle_start: bool = False,
        t: float = 0.0,
    ) -> list[can.Message]:
        """The frames of one cycle (one per slot, in slot order), for simulators, replays and
        tests. Values in amperes; signals of a message that the spec does not map are sent as 0
        (or the DBC minimum when 0 is out of range). Raises ``ValueError`` for a value the DBC
        cannot carry."""
        n = self.layout.n_joints
        if len(measured) != n or len(feedforward) != n:
            raise ValueError(f"expected {n} measured and {n} feedforward values")
        out = []
        for plan, slot in zip(self._plan_by_slot, self.layout.slots, strict=True):
            values: dict[str, float] = {s.name: _neutral(s) for s in plan.message.signals}
            names = plan.names
            for m, j in zip(plan.measured, slot.measured_joints, strict=True):
                name = names[m.index]
                values[name] = _to_physical(plan.message, name, measured[j], m.factor, m.offset)
            for m, j in zip(plan.feedforward, slot.feedforward_joints, strict=True):
                name = names[m.index]
                values[name] = _to_physical(plan.message, name, feedforward[j], m.factor, m.offset)
            if plan.counter >= 0:
                assert self.layout.counter_modulus is not None
                values[names[plan.counter]] = counter % self.layout.counter_modulus
            for ref, flag in ((plan.armed, armed), (plan.cycle_start, cycle_start)):
                if ref is not None:
                    name = names[ref.index]
                    values[name] = _flag_physical(plan.message.get_signal_by_name(name), flag)
            try:
                data = bytearray(plan.message.encode(values, scaling=True, strict=True))
            except (cantools.database.EncodeError, ValueError, KeyError) as exc:
                raise ValueError(f"cannot encode {plan.message.name}: {exc}") from exc
            if plan.crc is not None:
                data[plan.crc_byte] = plan.crc.of(data)
            out.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=slot.frame_id,
                    is_extended_id=slot.is_extended,
                    is_fd=plan.is_fd,
                    data=data,
                )
            )
        return out


def _decode(plan: _Plan, fid: int, data: bytes | bytearray, t: float) -> FramePart:
    """The part of a data frame of the plan's kind (classic or FD, checked by the caller)."""
    payload = data if isinstance(data, bytearray) else bytearray(data)  # python-can's is one
    if len(payload) != plan.length:
        raise FrameRejected(
            RejectReason.WRONG_DLC, fid, f"{len(payload)} bytes, {plan.length} expected"
        )
    crc = plan.crc
    if crc is not None and payload[plan.crc_byte] != crc.of(payload):
        raise FrameRejected(
            RejectReason.BAD_CRC,
            fid,
            f"{plan.message.name}: CRC 0x{payload[plan.crc_byte]:02X}, "
            f"expected 0x{crc.of(payload):02X}",
        )
    unpack = plan.unpack
    if isinstance(unpack, _PrecompiledUnpacker):
        return _part_of_integers(plan, fid, unpack.values(payload), t)
    try:
        raw = unpack.values(payload)
    except (cantools.database.DecodeError, ValueError) as exc:
        raise FrameRejected(RejectReason.DECODE_FAILED, fid, str(exc)) from exc
    return _part_of_values(plan, fid, raw, t)


# The two below are one rule: _part_of_values for cantools' raw values (int or float), and the
# same with the values typed int, which the compiled build runs as machine arithmetic (it saves
# a third of a frame's decoding time).


def _part_of_values(plan: _Plan, fid: int, raw: list[Any], t: float) -> FramePart:
    for check in plan.checks:
        value = raw[check.index]
        if not check.lo <= value <= check.hi:  # also refuses NaN of float signals
            raise _out_of_range(plan, fid, check, value)
    armed = plan.armed
    cycle_start = plan.cycle_start
    return FramePart(
        plan.slot,
        t,
        None if plan.counter < 0 else raw[plan.counter],
        tuple([raw[m.index] * m.factor + m.offset for m in plan.measured]),
        tuple([raw[m.index] * m.factor + m.offset for m in plan.feedforward]),
        None if armed is None else raw[armed.index] * armed.factor + armed.offset != 0,
        None
        if cycle_start is None
        else raw[cycle_start.index] * cycle_start.factor + cycle_start.offset != 0,
    )


def _part_of_integers(plan: _Plan, fid: int, raw: list[int], t: float) -> FramePart:
    for check in plan.checks:
        value = raw[check.index]
        if not check.lo <= value <= check.hi:
            raise _out_of_range(plan, fid, check, value)
    armed = plan.armed
    cycle_start = plan.cycle_start
    return FramePart(
        plan.slot,
        t,
        None if plan.counter < 0 else raw[plan.counter],
        tuple([raw[m.index] * m.factor + m.offset for m in plan.measured]),
        tuple([raw[m.index] * m.factor + m.offset for m in plan.feedforward]),
        None if armed is None else raw[armed.index] * armed.factor + armed.offset != 0,
        None
        if cycle_start is None
        else raw[cycle_start.index] * cycle_start.factor + cycle_start.offset != 0,
    )


def _out_of_range(plan: _Plan, fid: int, check: _Check, value: object) -> FrameRejected:
    name = plan.names[check.index]
    return FrameRejected(RejectReason.OUT_OF_RANGE, fid, f"{plan.message.name}.{name} raw {value}")


_CLASSIC_FOR_FD = "classic frame for CAN FD"


def _frame_kind(msg: can.Message) -> str:
    if msg.is_error_frame:
        return "error frame"
    if msg.is_remote_frame:
        return "remote frame"
    return "CAN FD frame for a classic CAN message" if msg.is_fd else _CLASSIC_FOR_FD


def _neutral(signal: Signal) -> float:
    lo = signal.minimum if signal.minimum is not None else -math.inf
    hi = signal.maximum if signal.maximum is not None else math.inf
    return 0.0 if lo <= 0 <= hi else float(lo if lo > 0 else hi)


def _to_physical(
    message: Message, name: str, amperes: float, factor: float, offset: float
) -> float:
    # Invert amperes = raw * factor + offset, then let cantools apply the DBC scaling.
    signal = message.get_signal_by_name(name)
    raw = (amperes - offset) / factor
    return float(raw * signal.scale + signal.offset)


def _flag_physical(signal: Signal, flag: bool) -> float:
    if not flag:
        return float(signal.offset)
    return float(signal.offset + signal.scale) if signal.offset + signal.scale != 0 else 1.0


# --- construction-time checks and compilation ---------------------------------------------


def _compile(
    db: Database, spec: CodecSpec, precompile: bool = True
) -> tuple[CycleLayout, dict[int, _Plan]]:
    n = len(spec.measured)
    if n == 0 or n > MAX_JOINTS:
        raise ConfigError(f"expected 1..{MAX_JOINTS} measured signals, got {n}", key="measured")
    if len(spec.feedforward) != n:
        raise ConfigError(
            f"expected one feedforward signal per joint ({n}), got {len(spec.feedforward)}",
            key="feedforward",
        )

    names = {m.name: m for m in db.messages}
    used: dict[tuple[str, str], str] = {}
    order: list[str] = []  # slot order: first appearance
    per_msg: dict[str, dict[str, Any]] = {}

    def take(ref: SignalRef, key: str, *, integer: bool = False) -> tuple[Message, Signal]:
        message, signal = _resolve(names, ref, key)
        other = used.get((ref.message, ref.signal))
        if other is not None:
            raise ConfigError(
                f"signal {ref.message}.{ref.signal} is already used by {other}", key=key
            )
        used[ref.message, ref.signal] = key
        if not math.isfinite(ref.scale) or ref.scale == 0:
            raise ConfigError(
                f"scale must be finite and non-zero, got {ref.scale}", key=f"{key}.scale"
            )
        if integer and signal.is_float:
            raise ConfigError(
                f"signal {ref.message}.{ref.signal} is a float signal; an integer one is needed",
                key=key,
            )
        if ref.message not in per_msg:
            order.append(ref.message)
            per_msg[ref.message] = {
                "measured": [],
                "feedforward": [],
                "counter": None,
                "armed": None,
                "cycle_start": None,
            }
        return message, signal

    for field in ("measured", "feedforward"):
        for j, ref in enumerate(getattr(spec, field)):
            _, signal = take(ref, f"{field}[{j}]")
            per_msg[ref.message][field].append((j, _linear(signal, ref.scale)))
    for field in ("armed", "cycle_start"):
        ref = getattr(spec, field)
        if ref is not None:
            _, signal = take(ref, field, integer=True)
            per_msg[ref.message][field] = _linear(signal, 1.0)

    modulus = _compile_counters(spec, names, per_msg, take)

    slots: list[Slot] = []
    plans: dict[int, _Plan] = {}
    data_ids: dict[int, str] = {}
    for index, msg_name in enumerate(order):
        message = names[msg_name]
        entry = per_msg[msg_name]
        measured = tuple(lin for _, lin in entry["measured"])
        feedforward = tuple(lin for _, lin in entry["feedforward"])
        checked = [lin[0] for lin in (*measured, *feedforward)]
        checked += [x[0] for x in (entry["armed"], entry["cycle_start"]) if x is not None]
        slot = Slot(
            index=index,
            message=msg_name,
            frame_id=message.frame_id,
            is_extended=bool(message.is_extended_frame),
            length=message.length,
            measured_joints=tuple(j for j, _ in entry["measured"]),
            feedforward_joints=tuple(j for j, _ in entry["feedforward"]),
            has_counter=entry["counter"] is not None,
            has_armed=entry["armed"] is not None,
            has_cycle_start=entry["cycle_start"] is not None,
            has_e2e=(e2e := _e2e_of(message)) is not None,
        )
        if e2e is not None:
            other = data_ids.setdefault(e2e[0], msg_name)
            if other != msg_name:  # a frame of one would pass the other's CRC
                raise ConfigError(
                    f"messages {other} and {msg_name} have the same {DATA_ID_ATTRIBUTE} "
                    f"{e2e[0]}; each E2E-protected message needs its own",
                    key="dbc",
                )
        slots.append(slot)
        plans[frame_key(slot.frame_id, slot.is_extended)] = _Plan(
            slot=index,
            message=message,
            measured=measured,
            feedforward=feedforward,
            counter=entry["counter"],
            armed=entry["armed"],
            cycle_start=entry["cycle_start"],
            checked=tuple(checked),
            precompile=precompile,
            e2e=e2e,
        )
    return CycleLayout(n_joints=n, slots=tuple(slots), counter_modulus=modulus), plans


def _e2e_of(message: Message) -> tuple[int, int] | None:
    """(data ID, CRC byte) if the message is E2E protected (a ``CRC`` signal and a data ID
    attribute), ``None`` if it has neither; a half-protected message is a config error."""
    names = {s.name for s in message.signals}
    attr = (message.dbc.attributes if message.dbc else {}).get(DATA_ID_ATTRIBUTE)
    data_id = int(attr.value) if attr is not None else 0
    if CRC_SIGNAL not in names:
        if data_id:
            raise ConfigError(
                f"message {message.name} has a {DATA_ID_ATTRIBUTE} but no {CRC_SIGNAL} signal",
                key="dbc",
            )
        return None
    crc = message.get_signal_by_name(CRC_SIGNAL)
    if crc.length != 8 or crc.is_signed or crc.start % 8 or crc.byte_order != "little_endian":
        raise ConfigError(f"{message.name}.{CRC_SIGNAL} must be one whole unsigned byte", key="dbc")
    if not 0 < data_id <= 0xFFFF:
        raise ConfigError(
            f"message {message.name} has a {CRC_SIGNAL} signal but no {DATA_ID_ATTRIBUTE} in "
            "1..65535 (the E2E data ID)",
            key="dbc",
        )
    return data_id, crc.start // 8


def _compile_counters(
    spec: CodecSpec,
    names: dict[str, Message],
    per_msg: dict[str, dict[str, Any]],
    take: Callable[..., tuple[Message, Signal]],
) -> int | None:
    if not spec.cycle_counters:
        return None
    widths: dict[int, str] = {}
    for i, ref in enumerate(spec.cycle_counters):
        key = f"cycle_counters[{i}]"
        _resolve(names, ref, key)
        if ref.message not in per_msg:
            raise ConfigError(
                f"message {ref.message} carries no joint, armed or cycle-start signal of the spec; "
                "a counter there pairs nothing",
                key=key,
            )
        if per_msg[ref.message]["counter"] is not None:
            raise ConfigError(f"message {ref.message} has two cycle counters", key=key)
        _, signal = take(ref, key, integer=True)
        if signal.is_signed or signal.scale != 1 or signal.offset != 0 or ref.scale != 1:
            raise ConfigError(
                f"cycle counter {ref.message}.{ref.signal} must be unsigned with scale 1 and "
                "offset 0 (it is compared modulo 2**length)",
                key=key,
            )
        if not 2 <= signal.length <= 16:
            raise ConfigError(
                f"cycle counter {ref.message}.{ref.signal} has {signal.length} bits; 2..16 needed",
                key=key,
            )
        widths.setdefault(signal.length, f"{ref.message}.{ref.signal}")
        per_msg[ref.message]["counter"] = ref.signal
    if len(widths) > 1:
        detail = ", ".join(f"{w} bits ({name})" for w, name in sorted(widths.items()))
        raise ConfigError(f"cycle counters differ in width: {detail}", key="cycle_counters")
    missing = [m for m, entry in per_msg.items() if entry["counter"] is None]
    if missing:
        raise ConfigError(
            "with cycle counters, every message of the cycle needs one; missing for "
            + ", ".join(missing),
            key="cycle_counters",
        )
    return 1 << next(iter(widths))


def _resolve(names: dict[str, Message], ref: SignalRef, key: str) -> tuple[Message, Signal]:
    message = names.get(ref.message)
    if message is None:
        raise ConfigError(
            f"message {ref.message!r} is not in the DBC{near_matches(ref.message, names)}",
            key=f"{key}.message",
        )
    if message.is_container or message.is_multiplexed():
        raise ConfigError(
            f"message {ref.message} is multiplexed or a container; not supported",
            key=f"{key}.message",
        )
    by_name = {s.name: s for s in message.signals}
    signal = by_name.get(ref.signal)
    if signal is None:
        hint = near_matches(ref.signal, by_name)
        elsewhere = [m.name for m in names.values() if any(s.name == ref.signal for s in m.signals)]
        if elsewhere:
            hint += f"; a signal of that name is in {', '.join(elsewhere[:5])}"
        raise ConfigError(
            f"message {ref.message} has no signal {ref.signal!r}{hint}", key=f"{key}.signal"
        )
    return message, signal


def _linear(signal: Signal, spec_scale: float) -> _Linear:
    return (signal.name, float(signal.scale) * spec_scale, float(signal.offset) * spec_scale)
