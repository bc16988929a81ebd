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
from vcs_edge.frames.e2e import CRC_SIGNAL, DATA_ID_ATTRIBUTE, crc_function
from vcs_edge.frames.rejects import FrameRejected, RejectReason
from vcs_edge.frames.spec import MAX_JOINTS, CodecSpec, SignalRef

_EXTENDED = 0x8000_0000  # lookup-key bit for 29-bit IDs, as cantools uses internally
_STD_MASK = 0x7FF
_EXT_MASK = 0x1FFF_FFFF


def frame_key(frame_id: int, is_extended: bool) -> int:
    """Lookup key for a CAN ID: 11-bit and 29-bit IDs with the same number are different frames."""
    return frame_id | _EXTENDED if is_extended else frame_id


def can_filters_for(frames: Sequence[tuple[int, bool]]) -> list[CanFilter]:
    """python-can ``can_filters`` that pass exactly these ``(frame_id, is_extended)`` frames."""
    return [
        {"can_id": fid, "can_mask": _EXT_MASK if ext else _STD_MASK, "extended": ext}
        for fid, ext in sorted(set(frames))
    ]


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
# The same with the signal's position in the plan's unpacked values instead of its name.
_Indexed = tuple[int, float, float]
_Unpack = Callable[[bytes | bytearray], list[Any]]


def precompiled_unpacker(message: Message, names: Sequence[str]) -> _Unpack | None:
    """A function ``payload -> [raw value of each of names]``, derived from the DBC signal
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
        fields.append((sig.start, (1 << sig.length) - 1, sign))
    spec = tuple(fields)
    from_bytes = int.from_bytes

    def unpack(data: bytes | bytearray) -> list[Any]:
        v = from_bytes(data, "little")
        return [((v >> shift & mask) ^ sign) - sign for shift, mask, sign in spec]

    return unpack


def _cantools_unpacker(message: Message, names: Sequence[str]) -> _Unpack:
    decode: Callable[..., Any] = message.decode_simple  # takes a bytearray too
    keys = tuple(names)

    def unpack(data: bytes | bytearray) -> list[Any]:
        # scaling=False: raw values, range-checked exactly against precomputed raw bounds.
        raw = decode(data, False, False)
        return [raw[k] for k in keys]

    return unpack


class _Plan:
    """Precompiled decode plan for one CAN ID (plain class with slots: attribute access is on the
    per-frame path)."""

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
        self.crc = None if e2e is None else crc_function(e2e[0], e2e[1], message.length)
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

        def indexed(lin: _Linear) -> _Indexed:
            return (pos[lin[0]], lin[1], lin[2])

        self.measured = tuple(indexed(lin) for lin in measured)
        self.feedforward = tuple(indexed(lin) for lin in feedforward)
        self.counter = None if counter is None else pos[counter]
        self.armed = None if armed is None else indexed(armed)
        self.cycle_start = None if cycle_start is None else indexed(cycle_start)
        fast = precompiled_unpacker(message, names) if precompile else None
        self.precompiled = fast is not None
        self.unpack: _Unpack = fast if fast is not None else _cantools_unpacker(message, names)
        checks = []
        for name in checked:
            signal = message.get_signal_by_name(name)
            lo, hi = raw_bounds(signal)
            if self.precompiled and _bit_range_within(signal, lo, hi):
                continue  # no raw value of this width can be out of range
            checks.append((pos[name], lo, hi))
        self.checks = tuple(checks)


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

    @property
    def can_filters(self) -> list[CanFilter]:
        """python-can ``can_filters`` passing exactly the codec's frames (for kernel filters)."""
        return can_filters_for(self.frames)

    def seal(self, frame_id: int, data: bytearray, *, is_extended: bool = False) -> None:
        """Fill in the E2E CRC of a current frame whose payload was changed in place (a frame
        player patching the cycle counter); nothing for an unprotected message."""
        plan = self._plans.get(frame_key(frame_id, is_extended))
        if plan is None:
            raise KeyError(f"frame 0x{frame_id:X} is not a current frame of this codec")
        if plan.crc is not None:
            data[plan.crc_byte] = plan.crc(data)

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
        data = msg.data
        if len(data) != plan.length:
            raise FrameRejected(
                RejectReason.WRONG_DLC, fid, f"{len(data)} bytes, {plan.length} expected"
            )
        crc = plan.crc
        if crc is not None and data[plan.crc_byte] != crc(data):
            raise FrameRejected(
                RejectReason.BAD_CRC,
                fid,
                f"{plan.message.name}: CRC 0x{data[plan.crc_byte]:02X}, expected 0x{crc(data):02X}",
            )
        try:
            raw = plan.unpack(data)
        except (cantools.database.DecodeError, ValueError) as exc:
            raise FrameRejected(RejectReason.DECODE_FAILED, fid, str(exc)) from exc
        for i, lo, hi in plan.checks:
            if not lo <= raw[i] <= hi:  # also refuses NaN of float signals
                raise FrameRejected(
                    RejectReason.OUT_OF_RANGE,
                    fid,
                    f"{plan.message.name}.{plan.names[i]} raw {raw[i]}",
                )
        counter = plan.counter
        armed = plan.armed
        cycle_start = plan.cycle_start
        return FramePart(
            plan.slot,
            msg.timestamp,
            None if counter is None else raw[counter],
            tuple([raw[i] * f + o for i, f, o in plan.measured]),
            tuple([raw[i] * f + o for i, f, o in plan.feedforward]),
            None if armed is None else raw[armed[0]] * armed[1] + armed[2] != 0,
            None
            if cycle_start is None
            else raw[cycle_start[0]] * cycle_start[1] + cycle_start[2] != 0,
        )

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
            for (i, factor, offset), j in zip(plan.measured, slot.measured_joints, strict=True):
                values[names[i]] = _to_physical(plan.message, names[i], measured[j], factor, offset)
            for (i, factor, offset), j in zip(
                plan.feedforward, slot.feedforward_joints, strict=True
            ):
                values[names[i]] = _to_physical(
                    plan.message, names[i], feedforward[j], factor, offset
                )
            if plan.counter is not None:
                assert self.layout.counter_modulus is not None
                values[names[plan.counter]] = counter % self.layout.counter_modulus
            for ref, flag in ((plan.armed, armed), (plan.cycle_start, cycle_start)):
                if ref is not None:
                    name = names[ref[0]]
                    values[name] = _flag_physical(plan.message.get_signal_by_name(name), flag)
            try:
                data = bytearray(plan.message.encode(values, scaling=True, strict=True))
            except (cantools.database.EncodeError, ValueError, KeyError) as exc:
                raise ValueError(f"cannot encode {plan.message.name}: {exc}") from exc
            if plan.crc is not None:
                data[plan.crc_byte] = plan.crc(data)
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


def _frame_kind(msg: can.Message) -> str:
    if msg.is_error_frame:
        return "error frame"
    if msg.is_remote_frame:
        return "remote frame"
    return "CAN FD frame for a classic CAN message" if msg.is_fd else "classic frame for CAN FD"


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
