"""The daemon's own frames: stop, status, status counters and command, all E2E protected.

Layouts come from the DBC (message names in :class:`ProtocolNames`); this module adds meaning
(enums), the E2E CRC and alive counter (:mod:`vcs_edge.frames.e2e`) and the command validator.
The ``SensitivityState`` signal carries the detector's own
:class:`vcs_edge.detector.SensitivityState` (its values are the wire values).

Decisions (see docs/protocol.md):

* A stop event is sent as K copies with the **same** ``AliveCounter`` and ``RepeatIndex``
  0..K-1. The counter identifies the event, so a receiver that sees two copies acts once and one
  that misses the first still acts on the second; the next stop event uses counter + 1.
* Status counters wrap modulo 2**16 (the reader takes differences); ``IncompleteRun`` saturates
  at 255 (it is a level, not a count to difference).
* A command is accepted when its CRC is right and its counter is 1..``max_delta`` ahead of the
  last accepted one, modulo 16 (any counter is taken when there is none yet). The counter
  advances on every frame that passes CRC and counter checks, even if the command code or
  argument is then refused, because the sender did send that counter.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum, IntEnum
from types import MappingProxyType
from typing import TypeVar

import can
import cantools
from cantools.database.can import Database, Message

from vcs_edge.detector import SensitivityState
from vcs_edge.errors import ConfigError
from vcs_edge.frames._dbc import near_matches, raw_bounds
from vcs_edge.frames.e2e import (
    COUNTER_MODULUS,
    CRC_SIGNAL,
    DATA_ID_ATTRIBUTE,
    counter_delta,
    e2e_crc,
)
from vcs_edge.frames.rejects import FrameRejected, RejectReason
from vcs_edge.frames.secoc import MAC_SIGNAL, CommandAuth, next_freshness

COUNTER_SIGNAL = "AliveCounter"

_E = TypeVar("_E", bound=Enum)


class DaemonState(IntEnum):
    """Daemon state in the status frame (``DaemonState`` signal)."""

    STARTING = 0
    IDLE = 1  # not armed
    MONITORING = 2
    LEARNING = 3
    COLLISION = 4
    FAULT = 5
    MUTED = 6


class StopReason(IntEnum):
    """Why a stop frame was sent (``Reason`` signal; 0 means none in ``LastStopReason``)."""

    COLLISION = 1
    FAULT_INPUT_LOSS = 2  # current frames missing or too many incomplete cycles
    FAULT_BUS = 3  # bus-off, error passive, send failure
    FAULT_INTERNAL = 4  # detector or daemon error
    # 5 is free: it was FAULT_OVERRUN, never sent; a new reason takes 7, not 5
    FAULT_FOREIGN_TX = 6  # conflicting current frames: a second transmitter on our IDs


class CommandCode(IntEnum):
    """Commands of the command frame (``Command`` signal)."""

    ADAPT_REQ = 1
    RESET = 2
    MUTE = 3
    UNMUTE = 4
    PROFILE = 5  # Argument = profile number


class CommandResult(IntEnum):
    """Outcome of the last command frame, reported in the status frame (``LastCmdResult``)."""

    NONE = 0  # no command received yet
    ACCEPTED = 1
    BAD_CRC = 2
    REPLAYED = 3
    COUNTER_JUMP = 4
    WRONG_DLC = 5
    UNKNOWN_COMMAND = 6
    BAD_ARGUMENT = 7
    REFUSED = 8  # valid frame, but the daemon's state does not allow it (set by the daemon)
    WRONG_ID = 9
    NOT_DATA_FRAME = 10
    BAD_MAC = 11  # authenticated commands: forged, or replayed after a counter wrap or restart

    @classmethod
    def from_reject(cls, reason: RejectReason) -> CommandResult:
        return _RESULT_OF_REJECT[reason]


_RESULT_OF_REJECT = {
    RejectReason.UNKNOWN_ID: CommandResult.WRONG_ID,
    RejectReason.WRONG_ID: CommandResult.WRONG_ID,
    RejectReason.NOT_DATA_FRAME: CommandResult.NOT_DATA_FRAME,
    RejectReason.WRONG_DLC: CommandResult.WRONG_DLC,
    RejectReason.DECODE_FAILED: CommandResult.WRONG_DLC,
    RejectReason.OUT_OF_RANGE: CommandResult.BAD_ARGUMENT,
    RejectReason.BAD_CRC: CommandResult.BAD_CRC,
    RejectReason.REPLAYED: CommandResult.REPLAYED,
    RejectReason.COUNTER_JUMP: CommandResult.COUNTER_JUMP,
    RejectReason.UNKNOWN_COMMAND: CommandResult.UNKNOWN_COMMAND,
    RejectReason.BAD_ARGUMENT: CommandResult.BAD_ARGUMENT,
    RejectReason.BAD_MAC: CommandResult.BAD_MAC,
}


@dataclass(frozen=True, slots=True)
class StopFrame:
    """A stop request: ``joint_mask`` bit j = joint j+1 (0-based joint j) involved."""

    joint_mask: int
    reason: StopReason
    counter: int
    repeat: int = 0


@dataclass(frozen=True, slots=True)
class Status:
    """Heartbeat content. The encoder wraps ``bias_generation`` modulo 2**16 and saturates
    ``incomplete_run`` at 255, so the daemon can pass its plain counts."""

    state: DaemonState
    sensitivity: SensitivityState
    armed: bool
    profile: int
    bias_generation: int
    counter: int
    last_stop_reason: StopReason | None = None
    last_command_counter: int = 0
    last_command_result: CommandResult = CommandResult.NONE
    incomplete_run: int = 0
    state_rejected: bool = False  # optional signal StateRejected
    mute_budget_used: bool = False  # optional signal MuteBudgetUsed


@dataclass(frozen=True, slots=True)
class StatusCounters:
    """Counter frame content; the encoder reduces each count modulo 2**16 (wrapping)."""

    frames: int
    rejected: int
    incomplete: int
    counter: int
    time_anomalies: int = 0  # samples whose stamp was overruled (optional signal, 4 bits)


@dataclass(frozen=True, slots=True)
class Command:
    """A command; ``argument`` is the profile number for PROFILE and 0 otherwise."""

    code: CommandCode
    argument: int = 0
    counter: int = 0


@dataclass(frozen=True, slots=True)
class ProtocolNames:
    """DBC message names of the protocol frames (both shipped DBCs use these)."""

    stop: str = "VCS_Stop"
    command: str = "VCS_Command"
    status: str = "VCS_Status"
    counters: str = "VCS_StatusCounters"


TIME_ANOMALIES_SIGNAL = "TimeAnomalies"  # optional in the counters message
# optional one-bit signals of the status message and the Status field each carries
STATUS_FLAGS = (("StateRejected", "state_rejected"), ("MuteBudgetUsed", "mute_budget_used"))
_REQUIRED = {
    "stop": ("JointMask", "Reason", "RepeatIndex"),
    "command": ("Command", "Argument"),
    "status": (
        "DaemonState",
        "SensitivityState",
        "Armed",
        "ActiveProfile",
        "BiasGeneration",
        "LastStopReason",
        "LastCmdCounter",
        "LastCmdResult",
        "IncompleteRun",
    ),
    "counters": ("FramesRx", "FramesRejected", "CyclesIncomplete"),
}


class E2EFrame:
    """One E2E-protected DBC message: encode with CRC, decode with CRC and range checks."""

    def __init__(self, db: Database, name: str, required: tuple[str, ...], key: str) -> None:
        try:
            message = db.get_message_by_name(name)
        except KeyError:
            near = near_matches(name, [m.name for m in db.messages])
            raise ConfigError(f"message {name!r} is not in the DBC{near}", key=key) from None
        have = {s.name for s in message.signals}
        for sig in (CRC_SIGNAL, COUNTER_SIGNAL, *required):
            if sig not in have:
                raise ConfigError(
                    f"message {name} has no signal {sig!r}{near_matches(sig, have)}", key=key
                )
        crc = message.get_signal_by_name(CRC_SIGNAL)
        if (
            crc.length != 8
            or crc.is_signed
            or crc.scale != 1
            or crc.offset != 0
            or (crc.byte_order == "little_endian" and crc.start % 8 != 0)
            or (crc.byte_order == "big_endian" and crc.start % 8 != 7)
        ):
            raise ConfigError(f"{name}.{CRC_SIGNAL} must be one whole unsigned byte", key=key)
        ctr = message.get_signal_by_name(COUNTER_SIGNAL)
        if ctr.length != 4 or ctr.is_signed or ctr.scale != 1 or ctr.offset != 0:
            raise ConfigError(f"{name}.{COUNTER_SIGNAL} must be 4-bit unsigned", key=key)
        attr = (message.dbc.attributes if message.dbc else {}).get(DATA_ID_ATTRIBUTE)
        if attr is None or not 0 < int(attr.value) <= 0xFFFF:
            raise ConfigError(
                f"message {name} needs a DBC attribute {DATA_ID_ATTRIBUTE} in 1..65535 "
                "(the E2E data ID)",
                key=key,
            )
        self.message: Message = message
        self.name = name
        self.data_id = int(attr.value)
        self.crc_byte = crc.start // 8
        self.frame_id = message.frame_id
        self.is_extended = bool(message.is_extended_frame)
        self._bounds = {s.name: raw_bounds(s) for s in message.signals}
        self._fields = _pack_fields(message)

    def encode(self, values: Mapping[str, int]) -> can.Message:
        """Encode raw signal values (every signal but CRC) and fill in the CRC."""
        fields = self._fields
        if fields is not None and len(values) == len(fields):
            # Precompiled from the DBC (the stop frame is on the stop path): for plain, valid
            # values only; anything else (a missing or unknown signal, a value out of range or
            # not an int) takes the cantools path below, which encodes it or says why not.
            v = 0
            for name, start, lo, hi in fields:
                x = values.get(name)
                if type(x) is not int or not lo <= x <= hi:
                    break
                v |= x << start
            else:
                packed = bytearray(v.to_bytes(self.message.length, "little"))
                packed[self.crc_byte] = e2e_crc(self.data_id, packed, self.crc_byte)
                return can.Message(
                    arbitration_id=self.frame_id, is_extended_id=self.is_extended, data=packed
                )
        raw = dict(values)
        raw[CRC_SIGNAL] = 0
        try:
            payload = self.message.encode(raw, scaling=False, strict=True)
            raw[CRC_SIGNAL] = e2e_crc(self.data_id, payload, self.crc_byte)
            payload = self.message.encode(raw, scaling=False, strict=True)
        except (cantools.database.EncodeError, KeyError, ValueError) as exc:
            raise ValueError(f"cannot encode {self.name}: {exc}") from exc
        return can.Message(
            arbitration_id=self.frame_id, is_extended_id=self.is_extended, data=payload
        )

    def decode(self, msg: can.Message, *, check_ranges: bool = True) -> dict[str, int]:
        """Raw signal values of a received frame whose ID, DLC, CRC and (unless
        ``check_ranges`` is false) DBC value ranges are right."""
        fid = msg.arbitration_id
        if fid != self.frame_id or msg.is_extended_id != self.is_extended:
            raise FrameRejected(RejectReason.WRONG_ID, fid, f"not {self.name}")
        if msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
            raise FrameRejected(RejectReason.NOT_DATA_FRAME, fid, f"{self.name}: not a data frame")
        data = bytes(msg.data)
        if len(data) != self.message.length:
            raise FrameRejected(
                RejectReason.WRONG_DLC,
                fid,
                f"{self.name}: {len(data)} bytes, {self.message.length} expected",
            )
        try:
            raw = self.message.decode_simple(data, decode_choices=False, scaling=False)
        except (cantools.database.DecodeError, ValueError) as exc:
            raise FrameRejected(RejectReason.DECODE_FAILED, fid, str(exc)) from exc
        # scaling=False and no float signals in these frames: every value is an int.
        out = {name: int(value) for name, value in raw.items() if isinstance(value, int)}
        if len(out) != len(raw):
            raise FrameRejected(RejectReason.DECODE_FAILED, fid, f"{self.name}: non-integer signal")
        expected = e2e_crc(self.data_id, data, self.crc_byte)
        if out[CRC_SIGNAL] != expected:
            raise FrameRejected(
                RejectReason.BAD_CRC,
                fid,
                f"{self.name}: CRC 0x{out[CRC_SIGNAL]:02X}, expected 0x{expected:02X}",
            )
        if not check_ranges:
            return out
        for name, value in out.items():
            lo, hi = self._bounds[name]
            if not lo <= value <= hi:
                raise FrameRejected(
                    RejectReason.OUT_OF_RANGE, fid, f"{self.name}.{name} raw {value}"
                )
        return out


def _pack_fields(message: Message) -> tuple[tuple[str, int, int, int], ...] | None:
    """``(name, start bit, lo, hi)`` of every signal but the CRC, for the precompiled encode:
    little-endian unsigned integer signals with scale 1 and offset 0 (raw = physical, so the
    DBC range is the raw range exactly) within the message; ``lo..hi`` is the DBC range within
    the signal's bits (cantools accepts a value of a value table outside the range too: such a
    value takes the cantools path). ``None`` (use cantools) for any other message."""
    fields = []
    for sig in message.signals:
        if (
            sig.byte_order != "little_endian"
            or sig.is_float
            or sig.is_signed
            or sig.scale != 1
            or sig.offset != 0
            or sig.start + sig.length > 8 * message.length
        ):
            return None
        if sig.name == CRC_SIGNAL:
            continue
        lo = 0 if sig.minimum is None else max(0, math.ceil(sig.minimum))
        top = (1 << sig.length) - 1
        hi = top if sig.maximum is None else min(top, math.floor(sig.maximum))
        fields.append((sig.name, sig.start, lo, hi))
    return tuple(fields)


class Protocol:
    """Encoders and decoders of the protocol frames of one DBC.

    Raises :class:`ConfigError` when a message, a signal or an E2E data ID is missing.
    """

    def __init__(self, db: Database, names: ProtocolNames = ProtocolNames()) -> None:
        self.names = names
        self.stop = E2EFrame(db, names.stop, _REQUIRED["stop"], "protocol.stop")
        self.command = E2EFrame(db, names.command, _REQUIRED["command"], "protocol.command")
        self.status = E2EFrame(db, names.status, _REQUIRED["status"], "protocol.status")
        self.counters = E2EFrame(db, names.counters, _REQUIRED["counters"], "protocol.counters")
        self.command_mac = _mac_field(self.command)
        self._status_flags = {s.name for s in self.status.message.signals} & {
            name for name, _ in STATUS_FLAGS
        }
        # Every stop reason must be sendable: an integrator's DBC written for fewer reasons
        # would otherwise fail the stop frame of the newest fault at the worst moment.
        for frame, signal in ((self.stop, "Reason"), (self.status, "LastStopReason")):
            lo, hi = frame._bounds[signal]
            top = max(StopReason)
            if not (lo <= min(StopReason) and hi >= top):
                raise ConfigError(
                    f"{frame.name}.{signal} allows {lo}..{hi}; it must hold every stop reason "
                    f"up to {top} ({top.name}): extend its range in the DBC",
                    key=f"protocol.{'stop' if frame is self.stop else 'status'}",
                )
        # Optional: a DBC written before it (an integrator's) still works, without the count.
        time_sig = next(
            (s for s in self.counters.message.signals if s.name == TIME_ANOMALIES_SIGNAL), None
        )
        self._time_modulus = None if time_sig is None else 1 << time_sig.length
        ids = [f.data_id for f in (self.stop, self.command, self.status, self.counters)]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"E2E data IDs must differ, got {ids}", key="protocol")
        self.max_joints = self.stop.message.get_signal_by_name("JointMask").length
        self.max_profiles = 1 << self.status.message.get_signal_by_name("ActiveProfile").length
        self.max_repeats = 1 << self.stop.message.get_signal_by_name("RepeatIndex").length

    # --- stop ----------------------------------------------------------------------------

    def encode_stop(self, stop: StopFrame) -> can.Message:
        if not 0 <= stop.joint_mask < 1 << self.max_joints:
            raise ValueError(f"joint_mask 0x{stop.joint_mask:X} exceeds {self.max_joints} joints")
        return self.stop.encode(
            {
                COUNTER_SIGNAL: stop.counter % COUNTER_MODULUS,
                "RepeatIndex": stop.repeat,
                "JointMask": stop.joint_mask,
                "Reason": int(StopReason(stop.reason)),
            }
        )

    def decode_stop(self, msg: can.Message) -> StopFrame:
        raw = self.stop.decode(msg)
        return StopFrame(
            joint_mask=raw["JointMask"],
            reason=_enum(StopReason, raw["Reason"], msg, "Reason"),
            counter=raw[COUNTER_SIGNAL],
            repeat=raw["RepeatIndex"],
        )

    # --- status --------------------------------------------------------------------------

    def encode_status(self, status: Status) -> can.Message:
        if not 0 <= status.profile < self.max_profiles:
            raise ValueError(f"profile must be 0..{self.max_profiles - 1}, got {status.profile}")
        return self.status.encode(
            {
                COUNTER_SIGNAL: status.counter % COUNTER_MODULUS,
                "DaemonState": int(DaemonState(status.state)),
                "SensitivityState": SensitivityState(status.sensitivity).value,
                "Armed": int(bool(status.armed)),
                "ActiveProfile": status.profile,
                "BiasGeneration": status.bias_generation % 0x1_0000,
                "LastStopReason": 0
                if status.last_stop_reason is None
                else int(StopReason(status.last_stop_reason)),
                "LastCmdCounter": status.last_command_counter % COUNTER_MODULUS,
                "LastCmdResult": int(CommandResult(status.last_command_result)),
                "IncompleteRun": min(max(status.incomplete_run, 0), 255),
                **{
                    name: int(bool(getattr(status, attr)))
                    for name, attr in STATUS_FLAGS
                    if name in self._status_flags
                },
            }
        )

    def decode_status(self, msg: can.Message) -> Status:
        raw = self.status.decode(msg)
        return Status(
            state=_enum(DaemonState, raw["DaemonState"], msg, "DaemonState"),
            sensitivity=_enum(SensitivityState, raw["SensitivityState"], msg, "SensitivityState"),
            armed=bool(raw["Armed"]),
            profile=raw["ActiveProfile"],
            bias_generation=raw["BiasGeneration"],
            counter=raw[COUNTER_SIGNAL],
            last_stop_reason=None
            if raw["LastStopReason"] == 0
            else _enum(StopReason, raw["LastStopReason"], msg, "LastStopReason"),
            last_command_counter=raw["LastCmdCounter"],
            last_command_result=_enum(CommandResult, raw["LastCmdResult"], msg, "LastCmdResult"),
            incomplete_run=raw["IncompleteRun"],
            **{attr: bool(raw[name]) for name, attr in STATUS_FLAGS if name in raw},
        )

    def encode_counters(self, counters: StatusCounters) -> can.Message:
        return self.counters.encode(
            {
                COUNTER_SIGNAL: counters.counter % COUNTER_MODULUS,
                "FramesRx": counters.frames % 0x1_0000,
                "FramesRejected": counters.rejected % 0x1_0000,
                "CyclesIncomplete": counters.incomplete % 0x1_0000,
                **(
                    {}
                    if self._time_modulus is None
                    else {TIME_ANOMALIES_SIGNAL: counters.time_anomalies % self._time_modulus}
                ),
            }
        )

    def decode_counters(self, msg: can.Message) -> StatusCounters:
        raw = self.counters.decode(msg)
        return StatusCounters(
            frames=raw["FramesRx"],
            rejected=raw["FramesRejected"],
            incomplete=raw["CyclesIncomplete"],
            counter=raw[COUNTER_SIGNAL],
            time_anomalies=raw.get(TIME_ANOMALIES_SIGNAL, 0),
        )

    # --- command -------------------------------------------------------------------------

    @property
    def command_has_mac(self) -> bool:
        """The command message has a ``Mac`` signal authenticated commands can use."""
        return self.command_mac is not None

    def command_auth(self, key: bytes) -> CommandAuth:
        """The MAC rule of this command message with ``key`` (it must have a ``Mac``)."""
        assert self.command_mac is not None, "the command message has no Mac signal"
        byte, length = self.command_mac
        frame = self.command
        return CommandAuth(
            key, frame.data_id, crc_byte=frame.crc_byte, mac_byte=byte, mac_bytes=length
        )

    def encode_command(
        self, command: Command, auth: CommandAuth | None = None, freshness: int = 0
    ) -> can.Message:
        """The command frame; with ``auth``, signed with ``freshness`` (whose low 4 bits must
        be the command's counter)."""
        values = {
            COUNTER_SIGNAL: command.counter % COUNTER_MODULUS,
            "Command": int(CommandCode(command.code)),
            "Argument": command.argument,
        }
        if self.command_mac is not None:
            values[MAC_SIGNAL] = 0
        msg = self.command.encode(values)
        if auth is None:
            return msg
        assert freshness % COUNTER_MODULUS == command.counter % COUNTER_MODULUS
        values[MAC_SIGNAL] = auth.mac_value(msg.data, freshness)
        return self.command.encode(values)


def _mac_field(frame: E2EFrame) -> tuple[int, int] | None:
    """(first byte, bytes) of the message's ``Mac`` signal: little endian, unsigned, whole
    bytes, 4..8 of them; ``None`` if there is no such signal."""
    try:
        sig = frame.message.get_signal_by_name(MAC_SIGNAL)
    except KeyError:
        return None
    if (
        sig.byte_order != "little_endian"
        or sig.is_signed
        or sig.start % 8
        or sig.length % 8
        or not 4 <= sig.length // 8 <= 8
    ):
        return None
    return sig.start // 8, sig.length // 8


def _enum(
    enum: type[_E],
    value: int,
    msg: can.Message,
    signal: str,
    reason: RejectReason = RejectReason.OUT_OF_RANGE,
) -> _E:
    try:
        return enum(value)
    except ValueError:
        raise FrameRejected(
            reason, msg.arbitration_id, f"{signal} {value} is not a {enum.__name__}"
        ) from None


class CommandValidator:
    """Accepts command frames by the E2E rule and counts refusals by reason.

    Checks, in order: ID, data frame, DLC, CRC, counter (1..``max_delta`` ahead of the last
    accepted counter modulo 16; equal = REPLAYED, else COUNTER_JUMP), with ``auth`` the MAC
    with the freshness value that counter stands for (BAD_MAC; frames/secoc.py), command code,
    argument (PROFILE: 0..``n_profiles``-1; others: 0). ``freshness``: the last accepted
    freshness value (from the daemon's file); ``on_freshness`` is called with each new one.
    """

    def __init__(
        self,
        protocol: Protocol,
        *,
        max_delta: int = 3,
        n_profiles: int = 8,
        auth: CommandAuth | None = None,
        freshness: int = 0,
        on_freshness: Callable[[int], None] | None = None,
    ) -> None:
        if not 1 <= max_delta <= COUNTER_MODULUS // 2 - 1:
            raise ConfigError(
                f"max_delta must be 1..{COUNTER_MODULUS // 2 - 1}, got {max_delta}",
                key="max_delta",
            )
        if not 1 <= n_profiles <= protocol.max_profiles:
            raise ConfigError(
                f"n_profiles must be 1..{protocol.max_profiles}, got {n_profiles}",
                key="n_profiles",
            )
        self._protocol = protocol
        self.max_delta = max_delta
        self.n_profiles = n_profiles
        self.last_counter: int | None = None  # of the last frame with a valid CRC, counter, code
        self.last_seen_counter = 0  # counter field of the last command frame that decoded
        self.last_result = CommandResult.NONE
        self.accepted = 0
        self._rejected = dict.fromkeys(RejectReason, 0)
        self.auth = auth
        self.freshness = freshness
        self._on_freshness = on_freshness
        if auth is not None:  # the counter history is the freshness value's, kept on disk
            self.last_counter = freshness % COUNTER_MODULUS

    @property
    def rejected(self) -> Mapping[RejectReason, int]:
        """Refusals so far, by reason (read-only view)."""
        return MappingProxyType(self._rejected)

    def reset(self) -> None:
        """Forget the counter history: the next command is taken with any counter (e.g. after
        the commanding PLC restarted). Not with ``auth``: its history is the freshness."""
        if self.auth is None:
            self.last_counter = None

    def validate(self, msg: can.Message) -> Command:
        """The command of ``msg``, or :class:`FrameRejected` (counted in :attr:`rejected`)."""
        try:
            command = self._check(msg)
        except FrameRejected as exc:
            self._rejected[exc.reason] += 1
            self.last_result = CommandResult.from_reject(exc.reason)
            raise
        self.accepted += 1
        self.last_result = CommandResult.ACCEPTED
        return command

    def _check(self, msg: can.Message) -> Command:
        frame = self._protocol.command
        # ID, frame type, DLC, CRC; code and argument are checked below, after the counter.
        raw = frame.decode(msg, check_ranges=False)
        counter = raw[COUNTER_SIGNAL]
        self.last_seen_counter = counter
        fid = msg.arbitration_id
        if self.last_counter is not None:
            delta = counter_delta(counter, self.last_counter)
            if delta == 0:
                raise FrameRejected(RejectReason.REPLAYED, fid, f"counter {counter} repeated")
            if delta > self.max_delta:
                raise FrameRejected(
                    RejectReason.COUNTER_JUMP,
                    fid,
                    f"counter {counter} after {self.last_counter} (allowed +1..+{self.max_delta})",
                )
        if self.auth is not None:
            fv = next_freshness(self.freshness, counter, self.max_delta)
            assert fv is not None  # the counter rule above holds
            if not self.auth.verify(msg.data, fv):
                raise FrameRejected(
                    RejectReason.BAD_MAC, fid, f"MAC does not hold for freshness {fv}"
                )
            # The PLC's own frame (it has the key): its freshness is used up, whatever follows.
            self.freshness = fv
            self.last_counter = counter
            if self._on_freshness is not None:
                self._on_freshness(fv)
        try:
            code = CommandCode(raw["Command"])
        except ValueError:
            # Not a code a PLC of this protocol sends: most likely a stray frame (a faulty node,
            # fuzz) whose CRC happens to hold. It must not use up the PLC's next counter, which
            # would then be refused as REPLAYED (issue 15).
            raise FrameRejected(
                RejectReason.UNKNOWN_COMMAND, fid, f"command code {raw['Command']}"
            ) from None
        # A known code uses up its counter even if its argument is then refused: that is the
        # PLC's own frame, and not advancing would lock it out (COUNTER_JUMP) after max_delta
        # refusals in a row.
        self.last_counter = counter
        argument = raw["Argument"]
        if code is CommandCode.PROFILE:
            if argument >= self.n_profiles:
                raise FrameRejected(
                    RejectReason.BAD_ARGUMENT,
                    fid,
                    f"profile {argument}, 0..{self.n_profiles - 1} allowed",
                )
        elif argument != 0:
            raise FrameRejected(
                RejectReason.BAD_ARGUMENT, fid, f"{code.name} takes no argument, got {argument}"
            )
        return Command(code=code, argument=argument, counter=counter)
