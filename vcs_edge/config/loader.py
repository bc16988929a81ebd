"""Load a robot YAML: its keys read against their declarations (schema.py), the rules that
involve more than one key; the mapping and the DBC checks (signals.py) make a loaded config one
the daemon can run."""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Callable, Iterator
from enum import Enum
from pathlib import Path
from typing import Any

from vcs_edge.command_auth import load_key
from vcs_edge.config.reader import Section, near
from vcs_edge.config.schema import (
    CONFIG_FORMAT,
    SECTIONS,
    BusConfig,
    EventsConfig,
    JointSignals,
    MetricsConfig,
    ProtocolConfig,
    RobotConfig,
    RobotSection,
    StateConfig,
    SupervisionConfig,
    TopLevel,
    ref_specs,
    section_specs,
)
from vcs_edge.config.signals import check_against_dbc, read_signals
from vcs_edge.config.yaml_marks import MAX_CONFIG_BYTES, compose
from vcs_edge.detector import DEFAULT, PRESETS, DetectorParams
from vcs_edge.detector import MAX_JOINTS as DETECTOR_MAX_JOINTS
from vcs_edge.errors import ConfigError
from vcs_edge.frames import (
    CodecSpec,
    PairingConfig,
    ProtocolNames,
    SignalRef,
    load_database,
)
from vcs_edge.values import kind_of, spec_map, specs

TOP_LEVEL = spec_map(TopLevel)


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
    data, marks = compose(text, file)
    top = Section(data, "", file, marks).declare(tuple(TOP_LEVEL.values()))
    base = path.resolve().parent

    fmt = top.raw("format", TOP_LEVEL["format"].default)
    if fmt != CONFIG_FORMAT or isinstance(fmt, bool):
        raise top.error(f"expected format {CONFIG_FORMAT}, got {fmt!r}", "format")

    robot = _robot(_section(top, "robot"))
    bus = _bus(_section(top, "bus"))
    dbc_rel = top.string("dbc")
    dbc_path = (base / dbc_rel).resolve()
    try:
        db = load_database(dbc_path)
    except ConfigError as exc:
        detail = f"{exc.path}:{exc.line}: " if exc.line else ""
        raise top.error(f"{detail}{exc.message}", "dbc") from None

    signals = _section(top, "signals")
    spec = read_signals(signals, robot.n_joints)
    pairing = PairingConfig(**_read(_section(top, "pairing"), "pairing"))
    protocol = _protocol(_section(top, "protocol"), base)
    detector = _detector(_section(top, "detector"), robot.n_joints)
    supervision = _supervision(_section(top, "supervision"))
    state = _state(_section(top, "state"), base, robot.name)
    events = _events(_section(top, "events"), base, state.dir)
    metrics = _metrics(_section(top, "metrics"))
    top.done()

    check_against_dbc(db, spec, signals, pairing, protocol, top)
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


def _section(top: Section, key: str) -> Section:
    """The mapping of top-level key ``key``; a missing one is an error if it is required."""
    return top.section(key, required=TOP_LEVEL[key].required)


def _read(s: Section, name: str, **given: Any) -> dict[str, Any]:
    """Every declared key of section ``name``, checked; ``given``: the fields read by hand."""
    specs = section_specs(name)
    s.declare(specs)
    return {p.name: given[p.name] if p.name in given else s.value(p) for p in specs}


def _robot(s: Section) -> RobotSection:
    values = _read(s, "robot")
    if not re.fullmatch(r"[A-Za-z0-9_.@-]+", values["name"]):
        raise s.error(f"expected letters, digits and _.@- only, got {values['name']!r}", "name")
    n = values["n_joints"]
    if n > DETECTOR_MAX_JOINTS:
        raise s.error(
            f"expected at most {DETECTOR_MAX_JOINTS} joints (detector limit), got {n}", "joints"
        )
    return RobotSection(**values)


_NOT_OPTIONS = ("interface", "channel", "bitrate", "fd", "data_bitrate", "can_filters")


def _bus(s: Section) -> BusConfig:
    channel = s.raw("channel")
    if isinstance(channel, int) and not isinstance(channel, bool):
        channel = str(channel)
    if not isinstance(channel, str) or not channel:
        raise s.error(f"expected a channel name, got {kind_of(channel)}", "channel")
    options = s.raw("options", None) or {}
    if not isinstance(options, dict):
        raise s.error(f"expected a mapping of can.Bus arguments, got {kind_of(options)}", "options")
    for k in options:
        if k in _NOT_OPTIONS:
            raise s.error(f"set {k!r} as a bus key, not in options", f"options.{k}", at_key=True)
    values = _read(s, "bus", channel=channel, options=tuple(sorted(options.items())))
    interface = values["interface"]
    known = _can_interfaces()
    if known and interface not in known:
        raise s.error(f"not a python-can interface{near(interface, sorted(known))}", "interface")
    if values["data_bitrate"] is not None and not values["fd"]:
        raise s.error("data_bitrate needs fd: true", "data_bitrate")
    if values["receive_buffer_bytes"] is not None and interface != "socketcan":
        raise s.error(
            f"sets a SocketCAN socket's SO_RCVBUF; interface {interface!r} has none",
            "receive_buffer_bytes",
            at_key=True,
        )
    return BusConfig(**values)


def _can_interfaces() -> frozenset[str]:
    """python-can's interface names (its own and those of installed plugins)."""
    try:
        from can.interfaces import VALID_INTERFACES
    except ImportError:  # pragma: no cover - a python-can without the table: no check
        return frozenset()
    return frozenset(VALID_INTERFACES)



def _protocol(s: Section, base: Path) -> ProtocolConfig:
    command = s.section("command")
    key_file = (
        _directory(command, "auth_key_file", base, Path) if command.has("auth_key_file") else None
    )
    values = _read(s, "protocol", command_key_file=key_file)
    names = ProtocolNames(**{f: values.pop(f) for f in ("stop", "command", "status", "counters")})
    cfg = ProtocolConfig(names=names, **values)
    if cfg.command_key_file is not None:
        try:
            load_key(cfg.command_key_file, key="protocol.command.auth_key_file")
        except ConfigError as exc:
            raise command.error(exc.message, "auth_key_file") from None
    return cfg


def _detector(s: Section, n_joints: int) -> DetectorParams:
    params = _detector_params(s)
    try:
        params.per_joint(n_joints)  # what Detector(n_joints, params) checks (one value per joint)
    except ConfigError as exc:
        raise s.error(exc.message, exc.key) from None
    s.consume()
    return params


def _detector_params(s: Section) -> DetectorParams:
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
            message += near(str(key), [*list(DetectorParams.field_names()), "preset"])
        raise s.error(message, key, at_key=unknown) from None


def _supervision(s: Section) -> SupervisionConfig:
    cfg = SupervisionConfig(**_read(s, "supervision"))
    if cfg.reconnect_max_s < cfg.reconnect_min_s:
        raise s.error("expected reconnect_max_s ≥ reconnect_min_s", "reconnect_max_s")
    if cfg.mute_budget_s > cfg.mute_window_s:
        raise s.error(
            f"expected at most mute_window_s ({cfg.mute_window_s:g} s), got "
            f"{cfg.mute_budget_s:g}: a budget larger than its window bounds nothing",
            "mute_budget_s",
        )
    return cfg


_VAR = re.compile(r"\$(\w+)|\$\{(\w+)\}")


def _directory(s: Section, key: str, base: Path, default: Callable[[], Path]) -> Path:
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


def _state(s: Section, base: Path, name: str) -> StateConfig:
    state_dir = _directory(s, "dir", base, lambda: _default_state_dir(name))
    return StateConfig(**_read(s, "state", dir=state_dir))


def _events(s: Section, base: Path, state_dir: Path) -> EventsConfig:
    events_dir = _directory(s, "dir", base, lambda: state_dir / "events")
    return EventsConfig(**_read(s, "events", dir=events_dir))


def _metrics(s: Section) -> MetricsConfig:
    listen = s.string("listen", None)
    address = None if listen is None else _host_port(s, "listen", listen)
    return MetricsConfig(**_read(s, "metrics", listen=address))


def _host_port(s: Section, key: str, text: str) -> tuple[str, int]:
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


def iter_keys(config: RobotConfig) -> Iterator[tuple[str, Any]]:
    """The effective config as ``(YAML key path, value)``, defaults filled in, in the keys one
    writes (``check-config --show``): the declared keys, the signal mapping, the detector's."""
    yield "format", CONFIG_FORMAT
    for name in SECTIONS:
        section = getattr(config, name)
        for spec in section_specs(name):
            owner = section if hasattr(section, spec.name) else section.names
            yield f"{name}.{spec.yaml}", _shown(spec.name, getattr(owner, spec.name))
        if name == "bus":
            yield "dbc", str(config.dbc_path)
            yield from _signal_keys(config.spec)
    for key, value in config.detector.as_dict().items():
        yield f"detector.{key}", value


def _signal_keys(spec: CodecSpec) -> Iterator[tuple[str, Any]]:
    def ref(path: str, r: SignalRef, scale: bool = False) -> Iterator[tuple[str, Any]]:
        for key in ref_specs(scale=scale):
            yield f"{path}.{key.yaml}", getattr(r, key.name)

    joint_keys = specs(JointSignals)
    for i, currents in enumerate(zip(spec.measured, spec.feedforward, strict=True)):
        for key, r in zip(joint_keys, currents, strict=True):
            yield from ref(f"signals.joints[{i}].{key.yaml}", r, scale=True)
    for i, c in enumerate(spec.cycle_counters):
        yield from ref(f"signals.cycle_counters[{i}]", c)
    for name in ("armed", "cycle_start"):
        r = getattr(spec, name)
        if r is not None:
            yield from ref(f"signals.{name}", r)


def _shown(name: str, value: Any) -> Any:
    """A value as the YAML writes it."""
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, Path):
        return str(value)
    if name == "listen" and value is not None:
        host, port = value
        return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    if name == "options":
        return dict(value)
    return value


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
                f"not a python-can interface{near(interface, sorted(known))}", key="--interface"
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
