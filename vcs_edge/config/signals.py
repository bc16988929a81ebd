"""``signals``: the joint/signal mapping of a robot config (the default layout of
configs/vcs_edge.dbc, or an explicit one), and the checks of the whole config against its DBC
(names, frame IDs, E2E data IDs, field widths), with each error at its YAML key."""

from __future__ import annotations

import re

from cantools.database.can import Database

from vcs_edge.config.reader import Section
from vcs_edge.config.schema import (
    JointSignals,
    Layout,
    ProtocolConfig,
    SignalsDefault,
    SignalsExplicit,
    ref_specs,
)
from vcs_edge.errors import ConfigError
from vcs_edge.frames import Codec, CodecSpec, PairingConfig, Protocol, SignalRef, default_spec
from vcs_edge.frames.secoc import MAC_SIGNAL
from vcs_edge.frames.spec import DEFAULT_MAX_JOINTS
from vcs_edge.values import kind_of, spec_map, specs


def _ref(s: Section, *, scale: bool) -> SignalRef:
    keys = ref_specs(scale=scale)
    s.declare(keys)
    ref = SignalRef(**{spec.name: s.value(spec) for spec in keys})
    s.done()
    return ref


def read_signals(s: Section, n_joints: int) -> CodecSpec:
    """The ``signals`` mapping, read against its declarations (schema.py: the keys of each
    layout, of a joint and of a signal reference)."""
    default_keys, explicit_keys = spec_map(SignalsDefault), spec_map(SignalsExplicit)
    s.declare((*default_keys.values(), *explicit_keys.values()))
    implied = Layout.EXPLICIT if s.has("joints") else Layout.DEFAULT
    layout = s.string("layout", implied.value)
    if layout == Layout.DEFAULT.value:
        for key in explicit_keys:
            if s.has(key):
                raise s.error(
                    "not used with layout: default (use layout: explicit)", key, at_key=True
                )
        if n_joints > DEFAULT_MAX_JOINTS:
            raise s.error(
                f"the default layout carries at most {DEFAULT_MAX_JOINTS} joints", "layout"
            )
        signs = s.raw("signs", default_keys["signs"].default)
        if signs is not None and (
            not isinstance(signs, list)
            or len(signs) != n_joints
            or any(v not in (1, -1) or isinstance(v, bool) for v in signs)
        ):
            raise s.error(f"expected a list of {n_joints} values, each 1 or -1", "signs")
        s.done()
        return default_spec(n_joints, signs=tuple(signs) if signs else None)
    if layout != Layout.EXPLICIT.value:
        choices = " or ".join(m.value for m in Layout)
        raise s.error(f"expected {choices}, got {layout!r}", "layout")
    if s.has("signs"):
        raise s.error(
            "not used with layout: explicit (give each joint's scale)", "signs", at_key=True
        )
    joints = s.raw("joints")
    if not isinstance(joints, list):
        raise s.error(f"expected a list of {n_joints} joints, got {kind_of(joints)}", "joints")
    if len(joints) != n_joints:
        raise s.error(f"expected {n_joints} joints (robot.joints), got {len(joints)}", "joints")
    joint_keys = specs(JointSignals)
    currents: dict[str, list[SignalRef]] = {spec.name: [] for spec in joint_keys}
    for i, item in enumerate(joints):
        js = Section(item, s.sub_path(f"joints[{i}]"), s.file, s.marks).declare(joint_keys)
        for spec in joint_keys:
            currents[spec.name].append(
                _ref(js.section(spec.yaml, required=spec.required), scale=True)
            )
        js.done()
    counters_raw = s.raw("cycle_counters", None) or explicit_keys["cycle_counters"].default
    if not isinstance(counters_raw, (list, tuple)):
        raise s.error(f"expected a list, got {kind_of(counters_raw)}", "cycle_counters")
    counters = tuple(
        _ref(Section(c, s.sub_path(f"cycle_counters[{i}]"), s.file, s.marks), scale=False)
        for i, c in enumerate(counters_raw)
    )
    armed, cycle_start = (
        _ref(s.section(key), scale=False) if s.has(key) else explicit_keys[key].default
        for key in ("armed", "cycle_start")
    )
    s.done()
    return CodecSpec(
        tuple(currents["measured"]), tuple(currents["feedforward"]), counters, armed, cycle_start
    )


def check_against_dbc(
    db: Database,
    spec: CodecSpec,
    signals: Section,
    pairing: PairingConfig,
    protocol: ProtocolConfig,
    top: Section,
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


def _spec_error(exc: ConfigError, signals: Section, explicit: bool) -> ConfigError:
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


