"""Replay of recorded CAN traffic through the daemon's own decode -> pair -> detect path.

Reads python-can log formats (``.log`` candump, ``.asc``, ``.blf``, ``.trc``, and python-can's
CSV with ``fmt="csv"``; ``.log`` through :mod:`vcs_edge.replay.candump`, python-can's messages
with a fast path for classic data frames) and feeds every frame to a
:class:`~vcs_edge.pipeline.Pipeline`, as the daemon does. Valid ADAPT_REQ command frames in the
log are applied (E2E-checked like the daemon); the other commands (RESET, MUTE, ...) act on the
daemon's state machine and are ignored here. Unarmed samples are not given to the detector, and
each arming restarts its signal chain, exactly as in the daemon. Times are the frame timestamps
as recorded.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from vcs_edge.config import RobotConfig
from vcs_edge.detector import DetectorParams
from vcs_edge.detector.merger import EventMerger
from vcs_edge.errors import InputError
from vcs_edge.frames import CommandCode, CommandValidator, FrameRejected
from vcs_edge.pipeline import Pipeline, Step
from vcs_edge.replay import candump
from vcs_edge.replay.candump import CandumpLogReader, message_of
from vcs_edge.replay.candump_feed import CandumpFeeder
from vcs_edge.replay.candump_line import LoggedFrame
from vcs_edge.replay.report import Finding, ReplayWarning, Watch
from vcs_edge.replay.state_file import load_state_file, save_state_file
from vcs_edge.replay.tabular import CollisionEvent, ReplaySummary

FORMATS = ("log", "asc", "blf", "trc", "csv")


def _parse_errors() -> tuple[type[Exception], ...]:
    """python-can's own parse errors of its readers (a garbage .blf is one)."""
    try:
        from can.io.blf import BLFParseError
    except ImportError:  # pragma: no cover - another python-can layout
        return ()
    return (BLFParseError,)


_OPEN_ERRORS: tuple[type[Exception], ...] = (OSError, ValueError, *_parse_errors())
_READ_ERRORS: tuple[type[Exception], ...] = (
    ValueError,
    IndexError,
    KeyError,
    UnicodeDecodeError,
    *_parse_errors(),
)

#: Read ``.log`` (candump -L) with :class:`~vcs_edge.replay.candump.CandumpLogReader`, whose
#: messages equal python-can's; ``False`` uses :class:`can.CanutilsLogReader` itself.
FAST_CANDUMP = True


@dataclass(frozen=True)
class CanLogSummary(ReplaySummary):
    """The tabular replay's summary plus what only a CAN log has (frames, cycles, arming)."""

    frames: int = 0
    rejected_frames: int = 0
    incomplete_cycles: int = 0
    unarmed_samples: int = 0
    time_anomalies: int = 0  # samples whose frame stamp the time base overruled

    def as_json(self) -> dict[str, object]:
        return {
            **super().as_json(),
            "frames": self.frames,
            "rejected_frames": self.rejected_frames,
            "incomplete_cycles": self.incomplete_cycles,
            "unarmed_samples": self.unarmed_samples,
            "time_anomalies": self.time_anomalies,
        }


def _reader(path: Path, fmt: str | None) -> Any:
    if fmt is None:
        suffix = path.suffix.lower().lstrip(".")
        if suffix not in FORMATS:
            raise InputError(
                f"unknown CAN log suffix .{suffix}; expected one of .log, .asc, .blf, .trc "
                "(python-can CSV: --format can-csv)",
                path=str(path),
            )
        fmt = suffix
    if fmt not in FORMATS:
        raise InputError(f"unknown CAN log format {fmt!r}", path=str(path))
    readers = {
        "log": CandumpLogReader if FAST_CANDUMP else can.CanutilsLogReader,
        "asc": can.ASCReader,
        "blf": can.BLFReader,
        "trc": can.TRCReader,
        "csv": can.CSVReader,
    }
    try:
        return readers[fmt](str(path))
    except FileNotFoundError:
        raise InputError("file not found", path=str(path)) from None
    except _OPEN_ERRORS as exc:
        raise InputError(f"cannot read as {fmt}: {exc}", path=str(path)) from None


def iter_can_log(
    path: str | Path,
    config: RobotConfig,
    *,
    params: DetectorParams | None = None,
    fmt: str | None = None,
    pipeline: Pipeline | None = None,
) -> Iterator[Step]:
    """Every completed cycle of the log as a :class:`Step` (``decision`` is ``None`` while the
    robot is not armed). ``pipeline`` may be passed to inspect its counters afterwards."""
    path = Path(path)
    pipe = pipeline or Pipeline(config.codec(), params or config.detector, config.pairing)
    protocol = config.protocol_frames()
    validator = CommandValidator(
        protocol,
        max_delta=config.protocol.command_max_delta,
        n_profiles=config.protocol.n_profiles,
    )
    cmd_key = (protocol.command.frame_id, protocol.command.is_extended)
    own = {(f.frame_id, f.is_extended) for f in (protocol.stop, protocol.status, protocol.counters)}
    reader = _reader(path, fmt)
    # A candump log's current frames go from line to step in compiled code (CandumpFeeder);
    # what it yields besides steps, and every frame of another format, takes the message path.
    feeder = (
        CandumpFeeder(pipe, {cmd_key, *own})
        if isinstance(reader, candump.CandumpLogReader)
        else None
    )
    items: Iterator[Any] = reader if feeder is None else feeder.items(reader.file)
    count = 0  # frames read, the feeder's not included
    try:
        for item in items:
            if isinstance(item, Step):
                yield item
                continue
            if isinstance(item, str):
                msg = candump.parse_line_python_can(item)
            elif isinstance(item, LoggedFrame):
                msg = message_of(item)
            else:
                msg = item
            count += 1
            if msg.is_error_frame:
                continue
            key = (msg.arbitration_id, msg.is_extended_id)
            if key == cmd_key:
                try:
                    if validator.validate(msg).code is CommandCode.ADAPT_REQ:
                        pipe.request_adapt()
                except FrameRejected:
                    pass
                continue
            if key in own:
                continue  # the daemon's own frames in a bus log
            step = pipe.feed(msg)
            if step is not None:
                yield step
    except _READ_ERRORS as exc:
        if feeder is not None:
            count += feeder.fed
        raise InputError(f"malformed CAN log after {count} frames: {exc}", path=str(path)) from None
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()


def replay_can_log(
    path: str | Path,
    config: RobotConfig,
    *,
    params: DetectorParams | None = None,
    fmt: str | None = None,
    rearm_s: float = 0.5,
    adapt_at: float | None = None,
    state_path: str | None = None,
    on_event: Callable[[CollisionEvent], None] | None = None,
    on_decision: Callable[[Step], None] | None = None,
) -> CanLogSummary:
    """Replay a CAN log: ``on_event`` gets each collision event as it opens, ``on_decision``
    every armed step. ``adapt_at``: the adaptation request goes with the first armed sample at
    or after that time, as in a CSV replay. Ctrl-C ends the replay early: the summary is then
    marked ``interrupted``."""
    params = params or config.detector
    pipe = Pipeline(config.codec(), params, config.pairing)
    load_state_file(state_path, pipe.detector)
    if adapt_at is not None:
        pipe.request_adapt_at(adapt_at)
    merger = EventMerger(rearm_s)
    watch = Watch(pipe.n_joints)
    samples = unarmed = collisions = 0
    t_first: float | None = None
    t_last = -math.inf
    rejected_before = pipe.detector.counters.rejected
    interrupted = False
    try:
        for step in iter_can_log(path, config, params=params, fmt=fmt, pipeline=pipe):
            d = step.decision
            if d is None:
                unarmed += 1
                continue
            samples += 1
            watch.feed(d, step.sample.cycle_start)
            if on_decision is not None:
                on_decision(step)
            t_last = d.t
            if t_first is None:
                t_first = d.t
            if merger.feed(d):
                collisions += 1
                if on_event is not None:
                    # the frame stamp, as the daemon's event reports it
                    on_event(CollisionEvent(step.sample.t, d.joints, d.residue, d.s_coll))
    except KeyboardInterrupt:
        interrupted = True
    stats = pipe.pairer.stats()
    rejected = pipe.detector.counters.rejected - rejected_before
    ref = config.spec.cycle_start
    marker = None if ref is None else f"the signal {ref.message}.{ref.signal}"
    timebase = pipe.timebase
    time_warning: tuple[Finding, ...] = ()
    if timebase.total:
        time_warning = (
            Finding(
                ReplayWarning.TIME_OVERRULED,
                f"{timebase.total} samples had frame timestamps that step, freeze or bunch "
                f"({timebase.summary()}); the detector ran them at the control period",
            ),
        )
    summary = CanLogSummary(
        samples=samples,
        duration_s=(t_last - t_first) if t_first is not None else 0.0,
        collisions=collisions,
        rejected_samples=rejected,
        frames=pipe.frames,
        rejected_frames=pipe.rejected_total,
        incomplete_cycles=stats.incomplete + stats.missed,
        unarmed_samples=unarmed,
        time_anomalies=timebase.total,
        interrupted=interrupted,
        learning=watch.learning(pipe.detector),
        peaks=watch.peaks(),
        warnings=tuple(
            watch.findings(
                pipe.detector,
                samples=samples,
                rejected_samples=rejected,
                adapt_at=adapt_at,
                marker_source=marker,
                missing_marker="the config maps no cycle_start signal (signals.cycle_start)",
                interrupted=interrupted,
                frames=pipe.frames,
                rejected_frames=pipe.rejected_total,
                unarmed_samples=unarmed,
            )
        )
        + time_warning,
    )
    if state_path:
        save_state_file(state_path, pipe.detector.export_state())
    return summary
