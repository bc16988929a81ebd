"""Per-robot YAML configuration -> frozen, validated :class:`RobotConfig`.

Every key is checked; an unknown key is an error. Errors are :class:`ConfigError` with the file,
the 1-based line of the offending key or value (from the YAML node marks) and the dotted key
path, e.g. ``configs/ns12.yaml:31: detector.alpha: expected a number ≥ 1, got 0.9``.

:func:`load_config` also loads the DBC and checks the signal mapping and the protocol frames
against it, so a loaded config is one the daemon can run (``vcs-edge check-config``). Relative
paths (DBC, state and event directories) are relative to the YAML file; ``$VAR`` and ``${VAR}``
are expanded from the environment in the directory keys (systemd sets ``$STATE_DIRECTORY``).

Every key is documented in docs/configuration.md.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import yaml
from cantools.database.can import Database

from vcs_edge.command_auth import load_key
from vcs_edge.detector import DEFAULT, PRESETS, DetectorParams
from vcs_edge.errors import ConfigError
from vcs_edge.frames import (
    Codec,
    CodecSpec,
    PairingConfig,
    Protocol,
    ProtocolNames,
    SignalRef,
    default_spec,
    load_database,
)
from vcs_edge.frames.secoc import MAC_SIGNAL
from vcs_edge.frames.spec import DEFAULT_MAX_JOINTS, MAX_JOINTS

CONFIG_FORMAT = 1


class Mode(Enum):
    """``robot.mode``: ``protect`` sends stop frames; ``observe`` only logs and records."""

    PROTECT = "protect"
    OBSERVE = "observe"


class Reaction(Enum):
    """What a fault does (``supervision.*_reaction``). The daemon enters FAULT either way."""

    STOP = "stop"  # send the stop frame with the fault's reason
    REPORT = "report"  # status, log and event only


@dataclass(frozen=True, slots=True)
class RobotSection:
    name: str
    n_joints: int
    mode: Mode = Mode.PROTECT


@dataclass(frozen=True, slots=True)
class BusConfig:
    """Arguments of ``can.Bus(...)``; ``options`` are passed through (interface-specific)."""

    interface: str
    channel: str
    bitrate: int | None = None
    fd: bool = False
    data_bitrate: int | None = None
    options: tuple[tuple[str, Any], ...] = ()
    receive_buffer_bytes: int | None = None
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


@dataclass(frozen=True, slots=True)
class ProtocolConfig:
    names: ProtocolNames = field(default_factory=ProtocolNames)
    stop_repeats: int = 3
    stop_interval_s: float = 0.002
    status_rate_hz: float = 20.0
    counters_rate_hz: float = 1.0
    command_max_delta: int = 3
    n_profiles: int = 8
    command_key_file: Path | None = None
    """``protocol.command.auth_key_file``: authenticate command frames (frames/secoc.py)."""


@dataclass(frozen=True, slots=True)
class SupervisionConfig:
    input_timeout_s: float = 0.05
    input_loss_reaction: Reaction = Reaction.STOP
    bus_fault_reaction: Reaction = Reaction.STOP
    internal_fault_reaction: Reaction = Reaction.STOP
    foreign_tx_fault: int = 3
    """Conflicting current frames (a second transmitter on our IDs) within one second that
    make FAULT_FOREIGN_TX (0: counted and logged only)."""
    foreign_tx_reaction: Reaction = Reaction.STOP
    mute_max_s: float = 60.0
    mute_budget_s: float = 60.0
    """Muted seconds allowed in any window of ``mute_window_s`` (UNMUTE + MUTE cannot renew
    a mute for ever); a MUTE past it is refused."""
    mute_window_s: float = 600.0
    reconnect_min_s: float = 0.1
    reconnect_max_s: float = 5.0
    error_frames_fault: int = 0
    """Error frames within one second that make a bus fault (0: only bus-off does)."""
    send_failures_fault: int = 3
    """Consecutive failed sends that make the bus broken: a bus fault, and the bus is replaced
    (reopened with the reconnect backoff). One failed send while nothing was received for
    ``input_timeout_s`` is enough."""
    log_interval_s: float = 10.0


@dataclass(frozen=True, slots=True)
class StateConfig:
    dir: Path
    save_interval_s: float = 60.0
    coll_bias_max_a: float = 10.0
    """A state file with a larger bias value (Coll_bias, Coll_bias0, target, Coll_ident) is
    rejected as corrupt: a learned bias blinds the monitor up to its value."""


class JournalMode(Enum):
    """``events.journal``: send one systemd-journal entry per event file (daemon/journal.py)."""

    AUTO = "auto"  # when the daemon's output goes to the journal ($JOURNAL_STREAM: a unit)
    ON = "on"
    OFF = "off"


@dataclass(frozen=True, slots=True)
class EventsConfig:
    dir: Path
    max_mb: float = 100.0
    pre_s: float = 2.0
    post_s: float = 0.5
    rearm_s: float = 0.5
    journal: JournalMode = JournalMode.AUTO


@dataclass(frozen=True, slots=True)
class MetricsConfig:
    """``metrics``: the Prometheus endpoint (vcs_edge/metrics; off unless ``listen`` is set)."""

    listen: tuple[str, int] | None = None
    """(host, port) of the HTTP endpoint; one port per robot on a multi-robot PC."""
    interval_s: float = 0.25
    """How often the loop publishes its values to the endpoint (the hot path never waits on a
    scrape: a scrape reads the last published values)."""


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


# --- YAML with marks -----------------------------------------------------------------------


class _Marks:
    """Line numbers (1-based) of every key and value, by dotted path (``a.b[2].c``)."""

    def __init__(self) -> None:
        self.key_line: dict[str, int] = {}
        self.value_line: dict[str, int] = {}

    def line(self, path: str, *, value: bool = True) -> int | None:
        # The path itself, else its longest known prefix.
        p = path
        while True:
            table = self.value_line if value else self.key_line
            if p in table:
                return table[p]
            if p in self.value_line:
                return self.value_line[p]
            cut = max(p.rfind("."), p.rfind("["))
            if cut <= 0:
                return self.value_line.get("")
            p = p[:cut]


#: Bounds on a config file, so that loading one ends in a clear error (exit 2) well inside the
#: unit's start timeout, whatever the file: a robot config is a few kB, a dozen levels deep,
#: a few hundred values. Aliases are allowed, but count as the copies they expand to.
MAX_CONFIG_BYTES = 64 * 1024  # PyYAML composes 64 KiB of dense flow lists in a few seconds
MAX_DEPTH = 32
MAX_VALUES = 100_000
MAX_INTEGER = 2**63  # no key takes more; beyond, float() overflows or int() refuses the digits


def _compose(text: str, file: str) -> tuple[Any, _Marks]:
    loader = yaml.SafeLoader(text)
    marks = _Marks()
    count = 0
    try:
        try:
            node = loader.get_single_node()
        except RecursionError:  # PyYAML's composer recurses per level
            raise ConfigError(
                f"nested too deep (expected at most {MAX_DEPTH} levels)", path=file
            ) from None
        if node is None:
            raise ConfigError("the file is empty; expected a mapping", path=file, line=1)

        def build(n: yaml.Node, path: str, depth: int = 0) -> Any:
            nonlocal count
            line = n.start_mark.line + 1
            count += 1
            if count > MAX_VALUES:
                raise ConfigError(
                    f"more than {MAX_VALUES} values (YAML aliases count as the copies they "
                    "expand to)",
                    path=file,
                    line=line,
                    key=path or None,
                )
            if depth > MAX_DEPTH:
                raise ConfigError(
                    f"nested deeper than {MAX_DEPTH} levels", path=file, line=line, key=path
                )
            marks.value_line[path] = line
            if isinstance(n, yaml.MappingNode):
                out: dict[str, Any] = {}
                for k, v in n.value:
                    key = scalar(k, path) if isinstance(k, yaml.ScalarNode) else None
                    if not isinstance(key, str):
                        raise ConfigError(
                            f"keys must be strings, got {k.value!r}"[:200]
                            if isinstance(k, yaml.ScalarNode)
                            else "keys must be strings, got a collection",
                            path=file,
                            line=k.start_mark.line + 1,
                            key=path or None,
                        )
                    sub = f"{path}.{key}" if path else key
                    if key in out:
                        raise ConfigError(
                            "duplicate key", path=file, line=k.start_mark.line + 1, key=sub
                        )
                    marks.key_line[sub] = k.start_mark.line + 1
                    out[key] = build(v, sub, depth + 1)
                return out
            if isinstance(n, yaml.SequenceNode):
                items = []
                for i, v in enumerate(n.value):
                    sub = f"{path}[{i}]"
                    marks.key_line[sub] = v.start_mark.line + 1
                    items.append(build(v, sub, depth + 1))
                return items
            return scalar(n, path)

        def scalar(n: yaml.Node, path: str) -> Any:
            line = n.start_mark.line + 1
            try:
                value = loader.construct_object(n)
            # PyYAML's scalar constructors fail with these on values such as an integer of
            # more than 4300 digits, `!!bool foo`, `!!int ""` or `!!timestamp x`
            except (ValueError, KeyError, IndexError, AttributeError, TypeError) as exc:
                why = str(exc).split(";")[0] or type(exc).__name__  # not Python's advice
                raise ConfigError(
                    f"not a usable value: {why}"[:200],
                    path=file,
                    line=line,
                    key=path or None,
                ) from None
            if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= MAX_INTEGER:
                raise ConfigError(
                    f"expected an integer below 2**63, got one of {value.bit_length()} bits",
                    path=file,
                    line=line,
                    key=path or None,
                )
            return value

        return build(node, ""), marks
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        raise ConfigError(f"not valid YAML: {exc.problem or exc}", path=file, line=line) from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"not valid YAML: {exc}", path=file) from None
    finally:
        loader.dispose()


_MISSING = object()


class _Section:
    """Reads one mapping; every key must be consumed (``done``) or it is an unknown key."""

    def __init__(self, data: Any, path: str, file: str, marks: _Marks) -> None:
        self.path = path
        self.file = file
        self.marks = marks
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise self.error(f"expected a mapping, got {_kind(data)}")
        self.data: dict[str, Any] = data
        self._used: set[str] = set()

    def sub_path(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, message: str, key: str | None = None, *, at_key: bool = False) -> ConfigError:
        path = self.sub_path(key) if key is not None else self.path
        return ConfigError(
            message,
            path=self.file,
            line=self.marks.line(path, value=not at_key),
            key=path or None,
        )

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self._used.add(key)
        if key not in self.data:
            if default is _MISSING:
                where = f" in {self.path}" if self.path else ""
                raise self.error(f"missing required key{where}", key)
            return default
        return self.data[key]

    def section(self, key: str, *, required: bool = False) -> _Section:
        value = self.raw(key, _MISSING if required else None)
        return _Section(value, self.sub_path(key), self.file, self.marks)

    def string(self, key: str, default: Any = _MISSING) -> Any:
        value = self.raw(key, default)
        if value is default and key not in self.data:
            return value
        if not isinstance(value, str) or not value:
            raise self.error(f"expected a non-empty string, got {_kind(value)}", key)
        return value

    def boolean(self, key: str, default: Any = _MISSING) -> Any:
        value = self.raw(key, default)
        if key in self.data and not isinstance(value, bool):
            raise self.error(f"expected true or false, got {value!r}", key)
        return value

    def integer(
        self, key: str, default: Any = _MISSING, *, lo: int | None = None, hi: int | None = None
    ) -> Any:
        value = self.raw(key, default)
        if key not in self.data:
            return value
        if value is None and default is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(f"expected an integer{_range(lo, hi)}, got {value!r}", key)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(f"expected an integer{_range(lo, hi)}, got {value}", key)
        return value

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        positive: bool = True,
        allow_zero: bool = False,
        allow_negative: bool = False,
    ) -> Any:
        value = self.raw(key, default)
        if key not in self.data:
            return value
        if value is None and default is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(f"expected a number, got {_kind(value)} {value!r}", key)
        value = float(value)
        if not math.isfinite(value):
            raise self.error(f"expected a finite number, got {value}", key)
        if not allow_negative:
            if allow_zero and value < 0:
                raise self.error(f"expected a number ≥ 0, got {value:g}", key)
            if not allow_zero and positive and value <= 0:
                raise self.error(f"expected a number > 0, got {value:g}", key)
        return value

    def choice(self, key: str, enum: type[Enum], default: Any = _MISSING) -> Any:
        value = self.raw(key, default)
        if key not in self.data:
            return value
        allowed = [e.value for e in enum]
        if value not in allowed:
            raise self.error(f"expected one of {', '.join(map(str, allowed))}, got {value!r}", key)
        return enum(value)

    def done(self) -> None:
        for key in self.data:
            if key not in self._used:
                hint = _near(key, self._known or [])
                raise self.error(f"unknown key{hint}", key, at_key=True)

    _known: list[str] | None = None

    def expect(self, *keys: str) -> _Section:
        """Declare the known keys (for the 'did you mean' hint of unknown keys)."""
        self._known = list(keys)
        return self


def _near(word: str, choices: list[str]) -> str:
    import difflib

    near = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    if near:
        return f"; did you mean {near[0]!r}?"
    if choices:
        return f"; expected one of {', '.join(choices)}"
    return ""


def _range(lo: int | None, hi: int | None) -> str:
    if lo is not None and hi is not None:
        return f" in {lo}..{hi}"
    if lo is not None:
        return f" ≥ {lo}"
    if hi is not None:
        return f" ≤ {hi}"
    return ""


def _kind(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    return {
        dict: "a mapping",
        list: "a list",
        str: "a string",
        bool: "a boolean",
        int: "an integer",
        float: "a number",
    }.get(type(value), type(value).__name__)


# --- sections ------------------------------------------------------------------------------

_TOP = (
    "format",
    "robot",
    "bus",
    "dbc",
    "signals",
    "pairing",
    "protocol",
    "detector",
    "supervision",
    "state",
    "events",
    "metrics",
)


def load_config(path: str | Path) -> RobotConfig:
    """Load and validate a robot YAML (and its DBC). Raises :class:`ConfigError`."""
    path = Path(path)
    file = str(path)
    try:
        with path.open("rb") as f:
            raw = f.read(MAX_CONFIG_BYTES + 1)
        if len(raw) > MAX_CONFIG_BYTES:
            raise ConfigError(
                f"larger than {MAX_CONFIG_BYTES // 1024} KiB: not a robot config", path=file
            )
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise ConfigError("config file not found", path=file) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read config file: {exc}", path=file) from None
    data, marks = _compose(text, file)
    top = _Section(data, "", file, marks).expect(*_TOP)
    base = path.resolve().parent

    fmt = top.integer("format", CONFIG_FORMAT)
    if fmt != CONFIG_FORMAT:
        raise top.error(f"expected format {CONFIG_FORMAT}, got {fmt}", "format")

    robot = _robot(top.section("robot", required=True))
    bus = _bus(top.section("bus", required=True))
    dbc_rel = top.string("dbc")
    dbc_path = (base / dbc_rel).resolve()
    try:
        db = load_database(dbc_path)
    except ConfigError as exc:
        detail = f"{exc.path}:{exc.line}: " if exc.line else ""
        raise top.error(f"{detail}{exc.message}", "dbc") from None

    signals = top.section("signals")
    spec = _signals(signals, robot.n_joints)
    pairing = _pairing(top.section("pairing"))
    protocol = _protocol(top.section("protocol"), base)
    detector = _detector(top.section("detector"), robot.n_joints)
    supervision = _supervision(top.section("supervision"))
    state = _state(top.section("state"), base, robot.name)
    events = _events(top.section("events"), base, state.dir)
    metrics = _metrics(top.section("metrics"))
    top.done()

    _check_against_dbc(db, spec, signals, pairing, protocol, top)
    bias0, floor = detector.per_joint(robot.n_joints)
    if max(bias0 + floor) > state.coll_bias_max_a:
        # the daemon would reject its own fresh state file at the next start
        raise top.error(
            f"expected at least detector.coll_bias0_a and coll_bias_floor_a (largest "
            f"{max(bias0 + floor):g} A), got {state.coll_bias_max_a:g}",
            "state.coll_bias_max_a",
        )
    return RobotConfig(
        path=path,
        robot=robot,
        bus=bus,
        dbc_path=dbc_path,
        spec=spec,
        pairing=pairing,
        protocol=protocol,
        detector=detector,
        supervision=supervision,
        state=state,
        events=events,
        metrics=metrics,
        database=db,
    )


def _robot(s: _Section) -> RobotSection:
    s.expect("name", "joints", "mode")
    name = s.string("name", "robot")
    if not re.fullmatch(r"[A-Za-z0-9_.@-]+", name):
        raise s.error(f"expected letters, digits and _.@- only, got {name!r}", "name")
    n = s.integer("joints", lo=1, hi=MAX_JOINTS)
    mode = s.choice("mode", Mode, Mode.PROTECT)
    s.done()
    from vcs_edge.detector import MAX_JOINTS as DETECTOR_MAX

    if n > DETECTOR_MAX:
        raise s.error(f"expected at most {DETECTOR_MAX} joints (detector limit), got {n}", "joints")
    return RobotSection(name=name, n_joints=n, mode=mode)


def _bus(s: _Section) -> BusConfig:
    s.expect(
        "interface", "channel", "bitrate", "fd", "data_bitrate", "options", "receive_buffer_bytes"
    )
    interface = s.string("interface")
    known = _can_interfaces()
    if known and interface not in known:
        hint = _near(interface, sorted(known))
        raise s.error(f"not a python-can interface{hint}", "interface")
    channel = s.raw("channel")
    if isinstance(channel, int) and not isinstance(channel, bool):
        channel = str(channel)
    if not isinstance(channel, str) or not channel:
        raise s.error(f"expected a channel name, got {_kind(channel)}", "channel")
    bitrate = s.integer("bitrate", None, lo=1000, hi=1_000_000)
    fd = s.boolean("fd", False)
    data_bitrate = s.integer("data_bitrate", None, lo=1000, hi=15_000_000)
    if data_bitrate is not None and not fd:
        raise s.error("data_bitrate needs fd: true", "data_bitrate")
    options = s.raw("options", None) or {}
    if not isinstance(options, dict):
        raise s.error(f"expected a mapping of can.Bus arguments, got {_kind(options)}", "options")
    for k in options:
        if k in ("interface", "channel", "bitrate", "fd", "data_bitrate", "can_filters"):
            raise s.error(f"set {k!r} as a bus key, not in options", f"options.{k}", at_key=True)
    rcvbuf = s.integer("receive_buffer_bytes", None, lo=RECEIVE_BUFFER_MIN, hi=RECEIVE_BUFFER_MAX)
    if rcvbuf is not None and interface != "socketcan":
        raise s.error(
            f"sets a SocketCAN socket's SO_RCVBUF; interface {interface!r} has none",
            "receive_buffer_bytes", at_key=True,
        )
    s.done()
    return BusConfig(
        interface, channel, bitrate, fd, data_bitrate, tuple(sorted(options.items())), rcvbuf
    )


RECEIVE_BUFFER_MIN = 4096
RECEIVE_BUFFER_MAX = 2**30


def _can_interfaces() -> frozenset[str]:
    """python-can's interface names (its own and those of installed plugins)."""
    try:
        from can.interfaces import VALID_INTERFACES
    except ImportError:  # pragma: no cover - a python-can without the table: no check
        return frozenset()
    return frozenset(VALID_INTERFACES)


def _ref(s: _Section, *, scale: bool) -> SignalRef:
    keys = ("message", "signal", "scale") if scale else ("message", "signal")
    s.expect(*keys)
    message = s.string("message")
    signal = s.string("signal")
    factor = s.number("scale", 1.0, allow_negative=True) if scale else 1.0
    if factor == 0:
        raise s.error("expected a non-zero factor (negative flips the sign)", "scale")
    s.done()
    return SignalRef(message, signal, factor)


def _signals(s: _Section, n_joints: int) -> CodecSpec:
    s.expect("layout", "signs", "joints", "cycle_counters", "armed", "cycle_start")
    layout = s.string("layout", "default" if not s.has("joints") else "explicit")
    if layout == "default":
        for key in ("joints", "cycle_counters", "armed", "cycle_start"):
            if s.has(key):
                raise s.error(
                    "not used with layout: default (use layout: explicit)", key, at_key=True
                )
        if n_joints > DEFAULT_MAX_JOINTS:
            raise s.error(
                f"the default layout carries at most {DEFAULT_MAX_JOINTS} joints", "layout"
            )
        signs = s.raw("signs", None)
        if signs is not None and (
            not isinstance(signs, list)
            or len(signs) != n_joints
            or any(v not in (1, -1) or isinstance(v, bool) for v in signs)
        ):
            raise s.error(f"expected a list of {n_joints} values, each 1 or -1", "signs")
        s.done()
        return default_spec(n_joints, signs=tuple(signs) if signs else None)
    if layout != "explicit":
        raise s.error(f"expected default or explicit, got {layout!r}", "layout")
    if s.has("signs"):
        raise s.error(
            "not used with layout: explicit (give each joint's scale)", "signs", at_key=True
        )
    joints = s.raw("joints")
    if not isinstance(joints, list):
        raise s.error(f"expected a list of {n_joints} joints, got {_kind(joints)}", "joints")
    if len(joints) != n_joints:
        raise s.error(f"expected {n_joints} joints (robot.joints), got {len(joints)}", "joints")
    measured, feedforward = [], []
    for i, item in enumerate(joints):
        js = _Section(item, s.sub_path(f"joints[{i}]"), s.file, s.marks).expect(
            "measured", "feedforward"
        )
        measured.append(_ref(js.section("measured", required=True), scale=True))
        feedforward.append(_ref(js.section("feedforward", required=True), scale=True))
        js.done()
    counters_raw = s.raw("cycle_counters", None) or []
    if not isinstance(counters_raw, list):
        raise s.error(f"expected a list, got {_kind(counters_raw)}", "cycle_counters")
    counters = tuple(
        _ref(_Section(c, s.sub_path(f"cycle_counters[{i}]"), s.file, s.marks), scale=False)
        for i, c in enumerate(counters_raw)
    )
    armed = _ref(s.section("armed"), scale=False) if s.has("armed") else None
    cycle_start = _ref(s.section("cycle_start"), scale=False) if s.has("cycle_start") else None
    s.done()
    return CodecSpec(tuple(measured), tuple(feedforward), counters, armed, cycle_start)


def _pairing(s: _Section) -> PairingConfig:
    s.expect(
        "window_s",
        "max_open",
        "max_age_s",
        "resync_gap_s",
        "fault_after",
        "max_jump",
        "disarm_after",
    )
    d = PairingConfig()
    cfg = PairingConfig(
        window_s=s.number("window_s", d.window_s),
        max_open=s.integer("max_open", d.max_open, lo=1, hi=16),
        max_age_s=s.number("max_age_s", d.max_age_s),
        resync_gap_s=s.number("resync_gap_s", d.resync_gap_s),
        fault_after=s.integer("fault_after", d.fault_after, lo=1),
        max_jump=s.integer("max_jump", d.max_jump, lo=1),
        disarm_after=s.integer("disarm_after", d.disarm_after, lo=1),
    )
    s.done()
    return cfg


def _protocol(s: _Section, base: Path) -> ProtocolConfig:
    s.expect("stop", "status", "counters", "command", "profiles")
    d = ProtocolConfig()
    stop = s.section("stop").expect("message", "repeats", "interval_s")
    status = s.section("status").expect("message", "rate_hz")
    counters = s.section("counters").expect("message", "rate_hz")
    command = s.section("command").expect("message", "max_counter_delta", "auth_key_file")
    names = ProtocolNames(
        stop=stop.string("message", d.names.stop),
        command=command.string("message", d.names.command),
        status=status.string("message", d.names.status),
        counters=counters.string("message", d.names.counters),
    )
    cfg = ProtocolConfig(
        names=names,
        stop_repeats=stop.integer("repeats", d.stop_repeats, lo=1, hi=16),
        stop_interval_s=stop.number("interval_s", d.stop_interval_s, allow_zero=True),
        status_rate_hz=status.number("rate_hz", d.status_rate_hz),
        counters_rate_hz=counters.number("rate_hz", d.counters_rate_hz),
        command_max_delta=command.integer("max_counter_delta", d.command_max_delta, lo=1, hi=7),
        n_profiles=s.integer("profiles", d.n_profiles, lo=1, hi=16),
        command_key_file=(
            _directory(command, "auth_key_file", base, Path)
            if command.has("auth_key_file")
            else None
        ),
    )
    if cfg.command_key_file is not None:
        try:
            load_key(cfg.command_key_file, key="protocol.command.auth_key_file")
        except ConfigError as exc:
            raise command.error(exc.message, "auth_key_file") from None
    for sec in (stop, status, counters, command):
        sec.done()
    if cfg.status_rate_hz > 1000:
        raise status.error("expected at most 1000 Hz", "rate_hz")
    s.done()
    return cfg


def _detector(s: _Section, n_joints: int) -> DetectorParams:
    params = _detector_params(s)
    try:
        params.per_joint(n_joints)  # what Detector(n_joints, params) checks (one value per joint)
    except ConfigError as exc:
        raise s.error(exc.message, exc.key) from None
    return params


def _detector_params(s: _Section) -> DetectorParams:
    data = dict(s.data)
    base = DEFAULT
    if "preset" in data:
        name = data.pop("preset")
        if not isinstance(name, str) or name not in PRESETS:
            raise s.error(f"expected one of {', '.join(sorted(PRESETS))}, got {name!r}", "preset")
        base = PRESETS[name]
    try:
        return base.updated(data)
    except ConfigError as exc:
        key = exc.key
        unknown = exc.message.startswith("unknown")
        if key is not None and key not in s.data:
            # A cross-field rule (e.g. impulse_k > noise_k with impulse_k defaulted).
            raise s.error(f"{key}: {exc.message}") from None
        message = exc.message
        if unknown and "did you mean" not in message:
            message += _near(str(key), [*list(DetectorParams.field_names()), "preset"])
        raise s.error(message, key, at_key=unknown) from None


def _supervision(s: _Section) -> SupervisionConfig:
    d = SupervisionConfig()
    s.expect(
        "input_timeout_s",
        "input_loss_reaction",
        "bus_fault_reaction",
        "internal_fault_reaction",
        "foreign_tx_fault",
        "foreign_tx_reaction",
        "mute_max_s",
        "mute_budget_s",
        "mute_window_s",
        "reconnect_min_s",
        "reconnect_max_s",
        "error_frames_fault",
        "send_failures_fault",
        "log_interval_s",
    )
    cfg = SupervisionConfig(
        input_timeout_s=s.number("input_timeout_s", d.input_timeout_s),
        input_loss_reaction=s.choice("input_loss_reaction", Reaction, d.input_loss_reaction),
        bus_fault_reaction=s.choice("bus_fault_reaction", Reaction, d.bus_fault_reaction),
        internal_fault_reaction=s.choice(
            "internal_fault_reaction", Reaction, d.internal_fault_reaction
        ),
        foreign_tx_fault=s.integer("foreign_tx_fault", d.foreign_tx_fault, lo=0),
        foreign_tx_reaction=s.choice("foreign_tx_reaction", Reaction, d.foreign_tx_reaction),
        mute_max_s=s.number("mute_max_s", d.mute_max_s),
        mute_budget_s=s.number("mute_budget_s", d.mute_budget_s),
        mute_window_s=s.number("mute_window_s", d.mute_window_s),
        reconnect_min_s=s.number("reconnect_min_s", d.reconnect_min_s),
        reconnect_max_s=s.number("reconnect_max_s", d.reconnect_max_s),
        error_frames_fault=s.integer("error_frames_fault", d.error_frames_fault, lo=0),
        send_failures_fault=s.integer("send_failures_fault", d.send_failures_fault, lo=1),
        log_interval_s=s.number("log_interval_s", d.log_interval_s, allow_zero=True),
    )
    if cfg.reconnect_max_s < cfg.reconnect_min_s:
        raise s.error("expected reconnect_max_s ≥ reconnect_min_s", "reconnect_max_s")
    if cfg.mute_budget_s > cfg.mute_window_s:
        raise s.error(
            f"expected at most mute_window_s ({cfg.mute_window_s:g} s), got "
            f"{cfg.mute_budget_s:g}: a budget larger than its window bounds nothing",
            "mute_budget_s",
        )
    s.done()
    return cfg


_VAR = re.compile(r"\$(\w+)|\$\{(\w+)\}")


def _directory(s: _Section, key: str, base: Path, default: Callable[[], Path]) -> Path:
    value = s.string(key, None)
    if value is None:
        return default()

    def sub(m: re.Match[str]) -> str:
        name = m.group(1) or m.group(2)
        if name not in os.environ:
            raise s.error(f"environment variable {name} is not set", key)
        # systemd may pass several directories separated by ':'; the first is ours.
        return os.environ[name].split(":")[0]

    return (base / _VAR.sub(sub, value)).resolve()


def _default_state_dir(name: str) -> Path:
    env = os.environ.get("STATE_DIRECTORY")
    if env:
        return Path(env.split(":")[0])
    return Path("/var/lib/vcs-edge") / name


def _state(s: _Section, base: Path, name: str) -> StateConfig:
    s.expect("dir", "save_interval_s", "coll_bias_max_a")
    d = StateConfig(dir=Path())
    cfg = StateConfig(
        dir=_directory(s, "dir", base, lambda: _default_state_dir(name)),
        save_interval_s=s.number("save_interval_s", d.save_interval_s),
        coll_bias_max_a=s.number("coll_bias_max_a", d.coll_bias_max_a),
    )
    s.done()
    return cfg


def _events(s: _Section, base: Path, state_dir: Path) -> EventsConfig:
    s.expect("dir", "max_mb", "pre_s", "post_s", "rearm_s", "journal")
    d = EventsConfig(dir=state_dir / "events")
    cfg = EventsConfig(
        dir=_directory(s, "dir", base, lambda: state_dir / "events"),
        max_mb=s.number("max_mb", d.max_mb),
        pre_s=s.number("pre_s", d.pre_s, allow_zero=True),
        post_s=s.number("post_s", d.post_s, allow_zero=True),
        rearm_s=s.number("rearm_s", d.rearm_s, allow_zero=True),
        journal=s.choice("journal", JournalMode, d.journal),
    )
    if cfg.pre_s > 60 or cfg.post_s > 60:
        key = "pre_s" if cfg.pre_s > 60 else "post_s"
        raise s.error("expected event windows of at most 60 s", key)
    s.done()
    return cfg


def _metrics(s: _Section) -> MetricsConfig:
    s.expect("listen", "interval_s")
    d = MetricsConfig()
    listen = s.string("listen", None)
    cfg = MetricsConfig(
        listen=None if listen is None else _host_port(s, "listen", listen),
        interval_s=s.number("interval_s", d.interval_s),
    )
    if not 0.05 <= cfg.interval_s <= 10.0:
        raise s.error(f"expected 0.05 to 10 s, got {cfg.interval_s:g}", "interval_s")
    s.done()
    return cfg


def _host_port(s: _Section, key: str, text: str) -> tuple[str, int]:
    try:
        host, port = parse_host_port(text)
    except ValueError as exc:
        raise s.error(str(exc), key) from None
    if port == 0:
        raise s.error(f"expected a port 1..65535, got {text!r}", key)
    return host, port


def parse_host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) of a listening socket; port 0 lets the OS pick
    (the demo and tests; not in a robot's YAML). Raises ValueError."""
    host, sep, port = text.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f'expected "HOST:PORT" with a port 0..65535, got {text!r}')
    return host, int(port)


def _check_against_dbc(
    db: Database,
    spec: CodecSpec,
    signals: _Section,
    pairing: PairingConfig,
    protocol: ProtocolConfig,
    top: _Section,
) -> None:
    """Build the codec and the protocol once: every name and rule is checked against the DBC.
    Their errors name a spec field (``measured[2].signal``); map it to the YAML key path."""
    explicit = signals.has("joints")
    try:
        codec = Codec(db, spec)
    except ConfigError as exc:
        raise _spec_error(exc, signals, explicit) from None
    try:
        frames = Protocol(db, protocol.names)
    except ConfigError as exc:
        which = (exc.key or "protocol").split(".")[-1]
        frames_ = ("stop", "status", "counters", "command")
        key = f"protocol.{which}.message" if which in frames_ else "protocol"
        raise ConfigError(exc.message, path=top.file, line=top.marks.line(key), key=key) from None
    shared = set(codec.data_ids) & {
        f.data_id for f in (frames.stop, frames.command, frames.status, frames.counters)
    }
    if shared:
        raise top.error(
            f"a current frame and a protocol frame share the E2E data ID {min(shared)}; each "
            "protected message needs its own",
            "dbc",
        )
    if protocol.command_key_file is not None and not frames.command_has_mac:
        raise top.error(
            f"message {protocol.names.command} has no {MAC_SIGNAL} signal (a whole number of "
            "bytes, 4..8, little endian): authenticated commands need one, e.g. "
            "VCS_CommandAuth of the default DBC",
            "protocol.command.message",
        )
    if protocol.n_profiles > frames.max_profiles:
        raise top.error(
            f"expected at most {frames.max_profiles} profiles (ActiveProfile width)",
            "protocol.profiles",
        )
    if protocol.stop_repeats > frames.max_repeats:
        raise top.error(
            f"expected at most {frames.max_repeats} repeats (RepeatIndex width)",
            "protocol.stop.repeats",
        )
    modulus = codec.layout.counter_modulus
    if modulus and pairing.max_jump > modulus // 2 - 1:
        raise top.error(
            f"expected at most {modulus // 2 - 1} (M/2 − 1 for cycle counters modulo {modulus}; "
            f"that already takes every counter up to M/2 ahead), got {pairing.max_jump}",
            "pairing.max_jump",
        )
    if len(spec.measured) > frames.max_joints:
        raise top.error(f"the stop frame's JointMask has {frames.max_joints} bits", "robot.joints")
    ours = {(m.frame_id, m.is_extended) for m in (frames.stop, frames.status, frames.counters)}
    ours.add((frames.command.frame_id, frames.command.is_extended))
    clash = ours & set(codec.frames)
    if clash:
        raise top.error(
            "a protocol frame is also mapped as a current frame: "
            + ", ".join(f"0x{fid:X}" for fid, _ in sorted(clash)),
            "signals",
        )


def _spec_error(exc: ConfigError, signals: _Section, explicit: bool) -> ConfigError:
    key = exc.key or ""
    if not explicit:
        path = signals.sub_path("layout")
    else:
        m = re.fullmatch(r"(measured|feedforward)\[(\d+)\](.*)", key)
        if m:
            path = signals.sub_path(f"joints[{m.group(2)}].{m.group(1)}{m.group(3)}")
        else:
            path = signals.sub_path(key) if key else signals.path
    line = signals.marks.line(path)
    return ConfigError(exc.message, path=signals.file, line=line, key=path)


def iter_keys(config: RobotConfig) -> Iterator[tuple[str, Any]]:
    """Flattened ``(key, value)`` view of the effective config (for ``check-config --show``)."""

    def walk(prefix: str, value: Any) -> Iterator[tuple[str, Any]]:
        if hasattr(value, "__dataclass_fields__") and not isinstance(value, type):
            for name in value.__dataclass_fields__:
                if name == "database":
                    continue
                yield from walk(f"{prefix}.{name}" if prefix else name, getattr(value, name))
        elif isinstance(value, Enum):
            yield prefix, value.value
        elif isinstance(value, tuple) and value and hasattr(value[0], "__dataclass_fields__"):
            for i, v in enumerate(value):
                yield from walk(f"{prefix}[{i}]", v)
        else:
            yield prefix, str(value) if isinstance(value, Path) else value

    yield from walk("", config)


def override_bus(
    config: RobotConfig, *, interface: str | None = None, channel: str | None = None
) -> RobotConfig:
    """The config with ``--interface``/``--channel`` of a command line applied (checked as the
    YAML keys are)."""
    if interface is None and channel is None:
        return config
    if interface is not None:
        known = _can_interfaces()
        if known and interface not in known:
            raise ConfigError(
                f"not a python-can interface{_near(interface, sorted(known))}", key="--interface"
            )
    bus = BusConfig(
        interface or config.bus.interface,
        channel or config.bus.channel,
        config.bus.bitrate,
        config.bus.fd,
        config.bus.data_bitrate,
        config.bus.options,
        # another interface than the file's has no SocketCAN socket to size
        config.bus.receive_buffer_bytes if (interface or config.bus.interface) == "socketcan"
        else None,
    )
    return dataclasses.replace(config, bus=bus)
