"""Every key of a robot config, declared once: a dataclass field with its default, type, range
and doc (:func:`vcs_edge.values.checked_field`). The loader, the unknown-key hints,
``check-config --show`` and the tables of docs/configuration.md are derived from these."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from cantools.database.can import Database

from vcs_edge.detector import MAX_JOINTS as DETECTOR_MAX_JOINTS
from vcs_edge.detector import DetectorParams
from vcs_edge.frames import (
    Codec,
    CodecSpec,
    PairingConfig,
    Protocol,
    ProtocolNames,
    SignalRef,
)
from vcs_edge.frames.spec import MAX_JOINTS
from vcs_edge.values import Rule, Spec, checked_field, specs

CONFIG_FORMAT = 1

RECEIVE_BUFFER_MIN = 4096
RECEIVE_BUFFER_MAX = 2**30
EVENT_WINDOW_MAX_S = 60.0
"""The longest ``events.pre_s`` and ``post_s`` (the demo's window takes all of it)."""


class Mode(Enum):
    """``robot.mode``: ``protect`` sends stop frames; ``observe`` only logs and records."""

    PROTECT = "protect"
    OBSERVE = "observe"


class Reaction(Enum):
    """What a fault does (``supervision.*_reaction``). The daemon enters FAULT either way."""

    STOP = "stop"  # send the stop frame with the fault's reason
    REPORT = "report"  # status, log and event only


class JournalMode(Enum):
    """``events.journal``: send one systemd-journal entry per event file (daemon/journal.py)."""

    AUTO = "auto"  # when the daemon's output goes to the journal ($JOURNAL_STREAM: a unit)
    ON = "on"
    OFF = "off"


class Layout(Enum):
    """``signals.layout``: the default layout of configs/vcs_edge.dbc, or one given signal by
    signal."""

    DEFAULT = "default"
    EXPLICIT = "explicit"


@dataclass(frozen=True, slots=True)
class TopLevel:
    """The top-level keys of a robot YAML. Declarations only: the loader reads each section
    into its own class (:data:`SECTIONS`, :class:`SignalsDefault` and
    :class:`SignalsExplicit`, ``DetectorParams``) and the whole into a :class:`RobotConfig`."""

    format: int = checked_field(
        doc="config format version; only 1 exists", missing=CONFIG_FORMAT
    )
    robot: Mapping[str, Any] = checked_field(doc="the robot: name, joints, mode")
    bus: Mapping[str, Any] = checked_field(doc="the CAN bus, as python-can opens it")
    dbc: Path = checked_field(doc="the DBC with every frame layout (relative to the YAML)")
    signals: Mapping[str, Any] = checked_field(
        factory=dict, doc="the DBC signals read: each joint's two currents, counters, armed"
    )
    pairing: Mapping[str, Any] = checked_field(
        factory=dict, doc="how the frames of one control cycle make one sample"
    )
    protocol: Mapping[str, Any] = checked_field(
        factory=dict, doc="the stop, status, counter and command frames"
    )
    detector: Mapping[str, Any] = checked_field(factory=dict, doc="the detector's parameters")
    supervision: Mapping[str, Any] = checked_field(
        factory=dict, doc="faults and their reactions, mute, reconnect"
    )
    state: Mapping[str, Any] = checked_field(factory=dict, doc="where learned state is kept")
    events: Mapping[str, Any] = checked_field(factory=dict, doc="event files")
    metrics: Mapping[str, Any] = checked_field(factory=dict, doc="the Prometheus endpoint")


@dataclass(frozen=True, slots=True)
class RobotSection:
    name: str = checked_field(
        doc="used in logs, event metadata and the default state dir",
        missing="robot",
        doc_type="string `[A-Za-z0-9_.@-]+`",
    )
    n_joints: int = checked_field(
        doc=f"number of joints (detector limit {DETECTOR_MAX_JOINTS}; stop-frame mask "
        f"{MAX_JOINTS})",
        yaml="joints",
        ge=1,
        le=MAX_JOINTS,
        doc_type=f"int 1..{DETECTOR_MAX_JOINTS}",
    )
    mode: Mode = checked_field(
        Mode.PROTECT,
        "`observe` runs everything but sends no stop frame; it logs and records what it would "
        "have stopped",
    )


@dataclass(frozen=True, slots=True)
class BusConfig:
    """Arguments of ``can.Bus(...)``; ``options`` are passed through (interface-specific)."""

    interface: str = checked_field(
        doc="python-can interface: `socketcan`, `pcan`, `kvaser`, `vector`, `virtual`, ..."
    )
    channel: str = checked_field(doc="e.g. `can0`, `PCAN_USBBUS1`")
    bitrate: int | None = checked_field(
        None,
        "passed to python-can; on SocketCAN the bitrate is the interface's (systemd-networkd)",
        ge=1000,
        le=1_000_000,
    )
    fd: bool = checked_field(False, "CAN FD")
    data_bitrate: int | None = checked_field(
        None, "CAN FD data phase (needs `fd: true`)", ge=1000, le=15_000_000
    )
    options: tuple[tuple[str, Any], ...] = checked_field(
        (),
        "further `can.Bus(...)` keyword arguments (interface-specific). `interface`, "
        "`channel`, `bitrate`, `fd`, `data_bitrate`, `can_filters` are not allowed here",
        doc_type="mapping",
        doc_default="`{}`",
    )
    receive_buffer_bytes: int | None = checked_field(
        None,
        "`socketcan` only: the socket's `SO_RCVBUF`. 1048576 holds about 1,370 frames, 150 ms "
        "of a saturated 1 Mbit/s bus: a loaded PC that does not schedule the daemon for that "
        "long loses no frame. Above `net.core.rmem_max` it needs `CAP_NET_ADMIN` or a larger "
        "`rmem_max` (sysctl); the daemon logs what the kernel granted",
        ge=RECEIVE_BUFFER_MIN,
        le=RECEIVE_BUFFER_MAX,
        doc_type="int 4096..2^30",
        doc_default="none (the kernel's, 212,992 B: 278 frames)",
    )
    """SocketCAN only: the socket's SO_RCVBUF (None: the kernel's default, 278 frames)."""

    def bus_kwargs(self) -> dict[str, Any]:
        kwargs: dict[str, Any] = {"interface": self.interface, "channel": self.channel}
        if self.bitrate is not None:
            kwargs["bitrate"] = self.bitrate
        if self.fd:
            kwargs["fd"] = True
            if self.data_bitrate is not None:
                kwargs["data_bitrate"] = self.data_bitrate
        kwargs.update(dict(self.options))
        return kwargs


PAIRING_RULES: dict[str, Rule] = {
    "window_s": Rule(
        gt=0, unit="s", doc="time-window mode: a cycle's frames arrive within this of its first "
        "frame"
    ),
    "max_open": Rule(ge=1, le=16, doc="counter mode: cycles assembled at once"),
    "max_age_s": Rule(gt=0, unit="s", doc="an open cycle older than this is dropped as incomplete"),
    "resync_gap_s": Rule(
        gt=0, unit="s", doc="a silence longer than this forgets the counter history"
    ),
    "fault_after": Rule(
        ge=1,
        doc="this many consecutive incomplete cycles while armed is an input-loss FAULT",
    ),
    "max_jump": Rule(
        ge=1,
        doc_type="int 1..M/2−1",
        doc="counter mode: how far ahead of the newest open cycle a frame may open a cycle at "
        "once (J); a larger jump is held until the next frame confirms it, an unconfirmed one is "
        "dropped (a rejected frame, `COUNTER_JUMP`). M/2−1 (31 for the 6-bit counter) takes "
        "every counter up to M/2 ahead at once",
    ),
    "disarm_after": Rule(
        ge=1,
        doc="consecutive unarmed cycles before an armed robot counts as disarmed (IDLE, and a "
        "warm-up at the next arming); the unarmed cycles before are skipped, so a stray or "
        "spoofed Armed = 0 cycle costs a sample, not a warm-up. A disarm while the detector last "
        "saw a joint move is logged and counted (`disarms_moving`)",
    ),
}
"""The ``pairing`` keys: the fields of :class:`~vcs_edge.frames.PairingConfig` (its defaults
and types), with their ranges and docs (the frames layer does not know the config)."""

NAMES_RULES: dict[str, Rule] = {
    "stop": Rule(yaml="stop.message", doc="the stop frame", doc_type="DBC name"),
    "command": Rule(
        yaml="command.message", doc="accepted only with this message's ID", doc_type="DBC name"
    ),
    "status": Rule(yaml="status.message", doc="heartbeat", doc_type="DBC name"),
    "counters": Rule(yaml="counters.message", doc="counter frame", doc_type="DBC name"),
}
"""The ``protocol.*.message`` keys: the fields of :class:`~vcs_edge.frames.ProtocolNames`."""


@dataclass(frozen=True, slots=True)
class ProtocolConfig:
    names: ProtocolNames = field(default_factory=ProtocolNames)  # keys: NAMES_RULES
    stop_repeats: int = checked_field(
        3,
        "K copies per stop event (same alive counter, RepeatIndex 0..K−1)",
        yaml="stop.repeats",
        ge=1,
        le=16,
    )
    stop_interval_s: float = checked_field(
        0.002, "time between copies (0: all at once)", yaml="stop.interval_s", ge=0, unit="s"
    )
    status_rate_hz: float = checked_field(
        20.0,
        "heartbeat rate (also sent at once on every state change and command)",
        yaml="status.rate_hz",
        gt=0,
        le=1000,
        unit="Hz",
    )
    counters_rate_hz: float = checked_field(
        1.0, "counter frame rate", yaml="counters.rate_hz", gt=0, unit="Hz"
    )
    command_max_delta: int = checked_field(
        3,
        "a command's alive counter must be 1..this ahead of the last accepted one",
        yaml="command.max_counter_delta",
        ge=1,
        le=7,
    )
    n_profiles: int = checked_field(
        8, "learned-state profiles selectable with PROFILE n", yaml="profiles", ge=1, le=16
    )
    command_key_file: Path | None = checked_field(
        None,
        "authenticate command frames (SecOC-style HMAC, docs/protocol.md \"Authenticated "
        "commands\"): the key as hex text, ≥ 16 bytes, in a file only root or the daemon's user "
        "can read; the command `message` needs a 32-bit `Mac` signal (`VCS_CommandAuth`)",
        yaml="command.auth_key_file",
        doc_type="path (relative to this file)",
    )
    """``protocol.command.auth_key_file``: authenticate command frames (frames/secoc.py)."""


@dataclass(frozen=True, slots=True)
class SupervisionConfig:
    input_timeout_s: float = checked_field(
        0.05,
        "no complete sample this long while armed and monitoring = FAULT_INPUT_LOSS",
        gt=0,
        unit="s",
    )
    input_loss_reaction: Reaction = checked_field(
        Reaction.STOP,
        "`stop`: stop frame with the fault reason; `report`: FAULT state, status, log and "
        "event only",
    )
    bus_fault_reaction: Reaction = checked_field(
        Reaction.STOP,
        "bus-off, receive or stop-send failure, broken bus (`send_failures_fault`), error-frame "
        "rate",
    )
    internal_fault_reaction: Reaction = checked_field(
        Reaction.STOP, "an exception in the daemon's frame handling"
    )
    foreign_tx_fault: int = checked_field(
        3,
        "this many conflicting current frames within 1 s (two different frames for one ID and "
        "cycle: a second transmitter, a faulty node) is FAULT_FOREIGN_TX (0: counted and logged "
        "only)",
        ge=0,
    )
    """Conflicting current frames (a second transmitter on our IDs) within one second that
    make FAULT_FOREIGN_TX (0: counted and logged only)."""
    foreign_tx_reaction: Reaction = checked_field(
        Reaction.STOP, "the reaction to FAULT_FOREIGN_TX"
    )
    mute_max_s: float = checked_field(
        60.0, "a MUTE ends after this long at the latest", gt=0, unit="s"
    )
    mute_budget_s: float = checked_field(
        60.0,
        "muted seconds allowed in any window of `mute_window_s`: a MUTE gets at most what is "
        "left, and is refused (REFUSED) when nothing is, so UNMUTE + MUTE cannot renew a mute "
        "for ever (the budget is kept in memory: a restart of the daemon starts a fresh one)",
        gt=0,
        unit="s",
        doc_type="s > 0, ≤ `mute_window_s`",
    )
    """Muted seconds allowed in any window of ``mute_window_s`` (UNMUTE + MUTE cannot renew
    a mute for ever); a MUTE past it is refused."""
    mute_window_s: float = checked_field(
        600.0, "the sliding window of `mute_budget_s`", gt=0, unit="s"
    )
    reconnect_min_s: float = checked_field(
        0.1, "reconnect backoff (doubling) after a bus failure: the first wait", gt=0, unit="s"
    )
    reconnect_max_s: float = checked_field(
        5.0, "... and the longest, ≥ `reconnect_min_s`", gt=0, unit="s"
    )
    error_frames_fault: int = checked_field(
        0, "this many error frames within 1 s is a bus fault (0: only bus-off is)", ge=0
    )
    """Error frames within one second that make a bus fault (0: only bus-off does)."""
    send_failures_fault: int = checked_field(
        3,
        "this many failed sends in a row, or one failed send while nothing was received for "
        "`input_timeout_s`, make the bus *broken*: a bus fault, and the bus is replaced "
        "(reconnect backoff)",
        ge=1,
    )
    """Consecutive failed sends that make the bus broken: a bus fault, and the bus is replaced
    (reopened with the reconnect backoff). One failed send while nothing was received for
    ``input_timeout_s`` is enough."""
    log_interval_s: float = checked_field(
        10.0,
        "repeated failures of one kind are logged at most once per interval (all are counted)",
        ge=0,
        unit="s",
    )


@dataclass(frozen=True, slots=True)
class StateConfig:
    dir: Path = checked_field(
        doc="learned state (`profile-N.json`, `daemon.json`)",
        doc_type="path",
        doc_default="`$STATE_DIRECTORY`, else `/var/lib/vcs-edge/<robot.name>`",
    )
    save_interval_s: float = checked_field(
        60.0,
        "periodic save (also saved at once when the bias generation or the sensitivity state "
        "changes, and at stop)",
        gt=0,
        unit="s",
    )
    coll_bias_max_a: float = checked_field(
        10.0,
        "a profile file with a larger Coll_bias, Coll_bias0, target or Coll_ident is rejected "
        "as corrupt (the bias blinds the monitor up to its value); at least every "
        "`detector.coll_bias0_a` and floor; set it near the largest bias a healthy learning "
        "gives on this robot (the real cobot of docs/benchmarks.md learns up to 2.9 A)",
        gt=0,
        unit="A",
    )
    """A state file with a larger bias value (Coll_bias, Coll_bias0, target, Coll_ident) is
    rejected as corrupt: a learned bias blinds the monitor up to its value."""


@dataclass(frozen=True, slots=True)
class EventsConfig:
    dir: Path = checked_field(
        doc="event files", doc_type="path", doc_default="`<state.dir>/events`"
    )
    max_mb: float = checked_field(
        100.0, "retention: oldest files are deleted beyond this total", gt=0, unit="MiB"
    )
    pre_s: float = checked_field(
        2.0, "window before the trigger", ge=0, le=EVENT_WINDOW_MAX_S, unit="s"
    )
    post_s: float = checked_field(
        0.5, "window after the trigger", ge=0, le=EVENT_WINDOW_MAX_S, unit="s"
    )
    rearm_s: float = checked_field(
        0.5,
        "observe mode and muted trips: a new event needs this long without any trip",
        ge=0,
        unit="s",
    )
    journal: JournalMode = checked_field(
        JournalMode.AUTO,
        "one systemd-journal entry per event file, for the plant's log shipper (docs/daemon.md, "
        "\"Events off the PC\"); `auto`: when the daemon's output goes to the journal (a "
        "systemd unit)",
    )


@dataclass(frozen=True, slots=True)
class MetricsConfig:
    """``metrics``: the Prometheus endpoint (vcs_edge/metrics; off unless ``listen`` is set)."""

    listen: tuple[str, int] | None = checked_field(
        None,
        "serve Prometheus metrics there (docs/daemon.md, \"Metrics\"); the documented port is "
        "9731, one port per robot on a PC (9731, 9732, ...)",
        doc_type="`\"HOST:PORT\"` (`[::1]:PORT` for IPv6), port 1..65535",
        doc_default="off",
    )
    """(host, port) of the HTTP endpoint; one port per robot on a multi-robot PC."""
    interval_s: float = checked_field(
        0.25,
        "how often the loop publishes its values to the endpoint (a scrape reads the last ones)",
        ge=0.05,
        le=10.0,
        unit="s",
    )
    """How often the loop publishes its values to the endpoint (the hot path never waits on a
    scrape: a scrape reads the last published values)."""


# The `signals` keys are declared per layout (the reader refuses a key of the other layout).
# A signal reference {message, signal, scale} is declared once, as SignalRef's fields
# (REF_RULES), and each key that takes one says so in its type: spelling out every nested path
# (joints[i].measured.message, ..., armed.signal) would repeat those three keys five times and
# say nothing more. Declarations only: the reader (signals.py) builds a CodecSpec.


@dataclass(frozen=True, slots=True)
class SignalsDefault:
    """``signals`` with the default layout: the frames of configs/vcs_edge.dbc."""

    layout: Layout = checked_field(
        Layout.DEFAULT,
        "the default layout, or an explicit mapping (the keys below)",
        doc_default="`default` (`explicit` if `joints` is given)",
    )
    signs: tuple[int, ...] | None = checked_field(
        None,
        "flips a joint whose drive counts the other way round (default layout only)",
        doc_type="list of ±1, one per joint",
        doc_default="all +1",
    )


@dataclass(frozen=True, slots=True)
class JointSignals:
    """``signals.joints[i]``: the two currents of joint i."""

    measured: SignalRef = checked_field(
        doc="the measured current I", doc_type="`{message, signal, scale}`"
    )
    feedforward: SignalRef = checked_field(
        doc="the feedforward (model) current I_DM", doc_type="`{message, signal, scale}`"
    )


@dataclass(frozen=True, slots=True)
class SignalsExplicit:
    """``signals`` with ``layout: explicit``: every signal named."""

    joints: tuple[JointSignals, ...] = checked_field(
        doc="per joint: its `measured` and `feedforward` signal",
        doc_type="list, `robot.joints` entries",
    )
    cycle_counters: tuple[SignalRef, ...] = checked_field(
        (),
        "one counter signal per message of the cycle (all of one width); empty = pair by time "
        "window",
        doc_type="list of `{message, signal}`",
        doc_default="`[]`",
    )
    armed: SignalRef | None = checked_field(
        None,
        "the controller's drives-on signal; without it every sample is armed",
        doc_type="`{message, signal}`",
    )
    cycle_start: SignalRef | None = checked_field(
        None,
        "first control cycle of a work cycle (counts learning cycles)",
        doc_type="`{message, signal}`",
    )


REF_RULES: dict[str, Rule] = {
    "message": Rule(doc="a DBC message"),
    "signal": Rule(doc="a signal of that message"),
    "scale": Rule(
        nonzero=True,
        doc="a joint's currents only: DBC physical value × scale = amperes; negative flips the "
        "sign; ‰ values: `rated_current_A / 1000`",
    ),
}
"""The keys of a signal reference: the fields of :class:`~vcs_edge.frames.SignalRef`."""


def ref_specs(*, scale: bool) -> tuple[Spec, ...]:
    """The keys of a signal reference; ``scale`` only where the value is a current."""
    keys = specs(SignalRef, tuple(REF_RULES.items()))
    return keys if scale else tuple(s for s in keys if s.name != "scale")


_PROTOCOL_ORDER = ("stop", "status", "counters", "command", "profiles")


def section_specs(name: str) -> tuple[Spec, ...]:
    """The declared keys of YAML section ``name``, grouped as the YAML nests them."""
    if name == "pairing":
        return specs(PairingConfig, tuple(PAIRING_RULES.items()))
    if name == "protocol":
        keys = specs(ProtocolNames, tuple(NAMES_RULES.items())) + tuple(
            s for s in specs(ProtocolConfig) if s.name != "names"
        )
        return tuple(sorted(keys, key=lambda s: _PROTOCOL_ORDER.index(s.yaml.split(".")[0])))
    return specs(SECTIONS[name])


SECTIONS: dict[str, type] = {
    "robot": RobotSection,
    "bus": BusConfig,
    "pairing": PairingConfig,
    "protocol": ProtocolConfig,
    "supervision": SupervisionConfig,
    "state": StateConfig,
    "events": EventsConfig,
    "metrics": MetricsConfig,
}
"""The sections read into one class each, key by key (``signals``, declared above, is read
by signals.py into a CodecSpec; ``detector`` by :class:`~vcs_edge.detector.DetectorParams`)."""


@dataclass(frozen=True, slots=True)
class RobotConfig:
    path: Path
    robot: RobotSection
    bus: BusConfig
    dbc_path: Path
    spec: CodecSpec
    pairing: PairingConfig
    protocol: ProtocolConfig
    detector: DetectorParams
    supervision: SupervisionConfig
    state: StateConfig
    events: EventsConfig
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    database: Database = field(compare=False, repr=False, default=None)  # type: ignore[assignment]

    @property
    def n_joints(self) -> int:
        return self.robot.n_joints

    @property
    def mode(self) -> Mode:
        return self.robot.mode

    def codec(self) -> Codec:
        return Codec(self.database, self.spec)

    def protocol_frames(self) -> Protocol:
        return Protocol(self.database, self.protocol.names)

    @property
    def config_hash(self) -> str:
        """Hash of what learned state depends on: the detector parameters, the joint count and
        the joint/signal mapping (with the DBC scaling of each mapped signal)."""
        return config_hash(self.detector, self.spec, self.database)


def config_hash(params: DetectorParams, spec: CodecSpec, db: Database | None) -> str:
    def ref(r: SignalRef | None) -> Any:
        if r is None:
            return None
        out: dict[str, Any] = {"message": r.message, "signal": r.signal, "scale": r.scale}
        if db is not None:
            sig = db.get_message_by_name(r.message).get_signal_by_name(r.signal)
            out["dbc"] = [float(sig.scale), float(sig.offset), sig.start, sig.length]
        return out

    doc = {
        "detector": params.as_dict(),
        "n_joints": len(spec.measured),
        "measured": [ref(r) for r in spec.measured],
        "feedforward": [ref(r) for r in spec.feedforward],
    }
    text = json.dumps(doc, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
