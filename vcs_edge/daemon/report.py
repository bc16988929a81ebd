"""What the daemon shows of itself: the status frame's content, the counters frame's, and the
one human status line (systemd ``STATUS=``, the log at shutdown). Read-only views of the
daemon's parts, built at the heartbeat's rate, not per frame."""

from __future__ import annotations

from typing import TYPE_CHECKING

from vcs_edge.frames import Status, StatusCounters

if TYPE_CHECKING:
    from vcs_edge.daemon.core import Daemon


def status(d: Daemon) -> Status:
    det = d.detector
    validator = d.commands.validator
    return Status(
        state=d.state,
        sensitivity=det.sensitivity,
        armed=d.armed,
        profile=d.profiles.active,
        bias_generation=det.bias_generation,
        counter=d.heartbeat.status_counter,
        last_stop_reason=d.stops.last_reason,
        last_command_counter=validator.last_seen_counter,
        last_command_result=validator.last_result,
        incomplete_run=d.pipeline.pairer.consecutive_incomplete,
        state_rejected=d.profiles.rejected > 0,
        mute_budget_used=d.mute.left <= 0.0,
    )


def counters(d: Daemon) -> StatusCounters:
    p = d.pipeline
    stats = p.pairer.stats()
    validator = d.commands.validator
    commands_rejected = sum(validator.rejected.values())
    return StatusCounters(
        frames=p.frames + validator.accepted + commands_rejected,
        rejected=p.rejected_total + commands_rejected,
        incomplete=stats.incomplete + stats.missed,
        counter=d.heartbeat.counters_counter,
        time_anomalies=p.timebase.total,
    )


def status_line(d: Daemon) -> str:
    det = d.detector
    pipeline = d.pipeline
    stats = pipeline.pairer.stats()
    counts = d.counts
    stop = d.stops.last_reason
    pending = d.stops.pending
    faults = sum(v for k, v in counts.items() if k.startswith("fault_"))
    return (
        f"{d.state.name}{' (muted)' if d.mute.until is not None else ''} armed={int(d.armed)} "
        f"profile={d.profiles.active} "
        f"sensitivity={det.sensitivity.name} bias_gen={det.bias_generation} "
        f"stop={stop.name if stop else '-'} "
        f"frames={pipeline.frames} rejected={pipeline.rejected_total} "
        f"incomplete={stats.incomplete + stats.missed} "
        f"time_anomalies={pipeline.timebase.total} "
        f"conflicts={pipeline.pairer.conflicts} suspect_trips={counts['suspect_trips']} "
        f"detector_restarts={counts['detector_restarts']} "
        f"mute_left={d.mute.left:.0f}s "
        f"state_rejected={d.profiles.rejected} "
        f"errors={counts['error_frames']} faults={faults} "
        f"bus_faults={counts['bus_faults']} "
        f"stops_sent={counts['stops_sent']} stops_failed={counts['stops_failed']} "
        f"send_failures={counts['send_failures']}"
        + (f" stop_pending={pending.reason.name}" if pending is not None else "")
        + (" bus=broken" if d.bus.broken else "")
        + (" metrics=unavailable" if d.metrics_error is not None else "")
    )
