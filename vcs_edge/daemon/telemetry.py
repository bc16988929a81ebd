"""What the daemon shows Prometheus: the loop's latencies, the margin, and the snapshot it
publishes at ``metrics.interval_s`` (the metric names: :mod:`vcs_edge.metrics.catalogue`).

Per received frame the loop appends one duration to a list (the histograms are bucketed at
publication, in one numpy call); the daemon calls :meth:`Margins.add` per decision. The
snapshot is built every ``interval_s`` (0.25 s by default), a few hundred µs. Durations are
measured on the loop's clock (monotonic in ``run``; the lock-step demo measures wall time
around the daemon's calls).

``vcs_edge_muted_seconds_total`` adds the publication interval whenever the daemon is MUTED at a
publication: exact to ``interval_s``.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING

from vcs_edge import __version__, _build
from vcs_edge.daemon.supervisor import RateLimitedLog
from vcs_edge.detector import MotionState, SensitivityState
from vcs_edge.frames import DaemonState, StopReason
from vcs_edge.learning import joint_learning
from vcs_edge.metrics import catalogue as mc
from vcs_edge.metrics.exporter import Exporter, LatencyHistogram, Snapshot

if TYPE_CHECKING:
    from vcs_edge.daemon.core import Daemon

log = logging.getLogger("vcs_edge.daemon")


_DAEMON_STATES = tuple(s.name for s in DaemonState)
_SENSITIVITY_STATES = tuple(s.name for s in SensitivityState)
_MOTION_STATES = tuple(s.name for s in MotionState)
_FAULTS = tuple(
    (r.name.lower().removeprefix("fault_"), "fault_" + r.name.lower())  # (label, Daemon.counts)
    for r in StopReason
    if r.name.startswith("FAULT_")
)
"""Fault kinds: ``kind="input_loss"`` counts ``Daemon.counts["fault_fault_input_loss"]``."""
_EVENTS = ("collision", "muted-collision", "would-stop", *(f"fault-{k}" for k, _ in _FAULTS))
"""The event kinds of ``Daemon._record`` (``Daemon.counts["event_<kind>"]``)."""


class Margins:
    """The largest |R|/S_coll per joint over the last :data:`~.catalogue.PEAK_WINDOW_S`, kept as
    one maximum per publication interval (a ring of at most window/interval entries)."""

    __slots__ = ("_current", "_ring", "window_s")

    def __init__(self, n_joints: int, window_s: float = mc.PEAK_WINDOW_S) -> None:
        self.window_s = window_s
        self._current = [0.0] * n_joints
        self._ring: deque[tuple[float, list[float]]] = deque()

    def add(self, ratios: Sequence[float]) -> None:
        current = self._current
        for j, r in enumerate(ratios):
            if r > current[j]:  # NaN (a rejected sample's ratio is 0.0) never wins
                current[j] = r

    def roll(self, now: float) -> list[float]:
        """Close the running interval at ``now``; the peak of the window ending there."""
        self._ring.append((now, self._current))
        self._current = [0.0] * len(self._current)
        while self._ring[0][0] <= now - self.window_s:
            self._ring.popleft()
        return [max(column) for column in zip(*(values for _, values in self._ring), strict=True)]


class Telemetry:
    """The loop's side of the metrics endpoint of one daemon."""

    def __init__(self, daemon: Daemon, exporter: Exporter, interval_s: float) -> None:
        self.daemon = daemon
        self.exporter = exporter
        self.interval_s = interval_s
        self.loop_latency = LatencyHistogram()
        self.stop_latency = LatencyHistogram()
        self.margins = Margins(daemon.n_joints)
        daemon.margins = self.margins
        self.next_publish = -math.inf
        self._muted_s = 0.0
        self._last_publish: float | None = None
        self.seen_stops = 0
        self._ratelog = RateLimitedLog(log, daemon.config.supervision.log_interval_s)
        self._info = {
            "version": __version__,
            "build": "compiled" if _build.IS_COMPILED else "pure",
            "config_hash": daemon.config_hash,
        }

    def start(self, now: float) -> None:
        self.exporter.start()
        self.publish(now)

    def close(self) -> None:
        self.exporter.close()

    def iteration(self, received: float | None, done: float, stop_sent_at: float) -> None:
        """One pass of the loop, ``received`` the clock time of its frame (None: a timeout):
        the frame's handling time, and the stop latency if the frame made a stop go out. (The
        loop inlines the frame's part, see :meth:`DaemonLoop._loop`; the demo calls this.)"""
        if received is not None:
            self.loop_latency.pending.append(done - received)
            if self.daemon.counts["stops_sent"] != self.seen_stops:
                self.stop_seen(received, stop_sent_at)
        if done >= self.next_publish:
            self.publish(done)

    def stop_seen(self, received: float, stop_sent_at: float) -> None:
        """The stop count moved while handling the frame received at ``received``."""
        self.seen_stops = self.daemon.counts["stops_sent"]
        if stop_sent_at >= received:  # a stop of this frame's, not a retry from a timer
            self.stop_latency.observe(stop_sent_at - received)

    def publish(self, now: float) -> None:
        """Never raises into the loop: a failing snapshot (a bug) is counted
        (``Daemon.counts["metrics_failures"]``), logged at most every ``log_interval_s``, and
        the endpoint keeps the last good values."""
        self.next_publish = now + self.interval_s
        if self._last_publish is not None and self.daemon.state is DaemonState.MUTED:
            self._muted_s += now - self._last_publish
        self._last_publish = now
        try:
            self.loop_latency.flush()  # bounded, whatever the snapshot does
            self.stop_latency.flush()
            self.exporter.publish(self.snapshot(now))
        except Exception as exc:
            self.daemon.counts["metrics_failures"] += 1
            self._ratelog.log(
                logging.ERROR, "metrics", now, "metrics snapshot failed (%d so far): %r",
                self.daemon.counts["metrics_failures"], exc,
            )  # fmt: skip

    # --- the snapshot ------------------------------------------------------------------------

    def snapshot(self, now: float) -> Snapshot:
        d = self.daemon
        det = d.detector
        status = d.status()
        counts = d.counts
        v: dict[str, list[tuple[tuple[str, ...], float]]] = {}

        def one(metric: mc.Metric, value: float) -> None:
            v[metric.name] = [((), float(value))]

        one(mc.COLLISIONS, counts["collisions"])
        one(mc.STOPS_SENT, counts["stops_sent"])
        one(mc.STOPS_FAILED, counts["stops_failed"])
        one(mc.SUSPECT_STOPS, counts["suspect_trips"])
        one(mc.DETECTOR_RESTARTS, counts["detector_restarts"])
        # Every label value from the start (at 0): a rate() sees a series' first increase.
        v[mc.FAULTS.name] = [((kind,), float(counts[key])) for kind, key in _FAULTS]
        v[mc.EVENTS.name] = [((kind,), float(counts["event_" + kind])) for kind in _EVENTS]
        v[mc.DAEMON_STATE.name] = [
            ((name,), float(name == status.state.name)) for name in _DAEMON_STATES
        ]
        v[mc.SENSITIVITY_STATE.name] = [
            ((name,), float(name == det.sensitivity.name)) for name in _SENSITIVITY_STATES
        ]
        one(mc.ARMED, status.armed)
        one(mc.MUTED, self._muted_s)
        one(mc.MUTE_LEFT, d.mute.budget.left(now))
        pipeline = d.pipeline
        one(mc.FRAMES, pipeline.frames)
        rejected = dict(pipeline.rejected)
        for reason, n in d.commands.validator.rejected.items():
            rejected[reason] = rejected.get(reason, 0) + n
        v[mc.REJECTED.name] = [
            ((r.value,), float(n))
            for r, n in sorted(rejected.items(), key=lambda item: item[0].value)
        ]
        one(mc.SAMPLES, d.samples)
        one(mc.PROFILE, status.profile)
        one(mc.BIAS_GENERATION, status.bias_generation)
        v[mc.JOURNAL.name] = [
            (("sent",), float(d.incidents.journal.sent)),
            (("failed",), float(d.incidents.journal.failed)),
        ]
        store = d.profiles.store
        one(mc.SAVES, store.saves if store is not None else 0)
        one(mc.SAVE_FAILURES, store.failures if store is not None else 0)
        self._joints(v, now)
        return Snapshot(
            values=v,
            histograms={
                mc.LOOP_LATENCY.name: self.loop_latency.frozen(),
                mc.STOP_LATENCY.name: self.stop_latency.frozen(),
            },
            info=self._info,
        )

    def _joints(self, v: dict[str, list[tuple[tuple[str, ...], float]]], now: float) -> None:
        d = self.daemon
        last = d.last_decision
        learned = joint_learning(
            d.detector.export_state(), d.config.detector, None if last is None else last.coll_bias
        )
        names = [str(j + 1) for j in range(d.n_joints)]
        v[mc.COLL_IDENT.name] = [((n,), j.coll_ident) for n, j in zip(names, learned, strict=True)]
        v[mc.APPLIED_BIAS.name] = [((n,), j.applied) for n, j in zip(names, learned, strict=True)]
        reference = d.profiles.commissioning.get(d.profile)
        if reference is not None:
            v[mc.COMMISSIONING.name] = [
                ((n,), c) for n, c in zip(names, reference.coll_ident, strict=True)
            ]
        v[mc.PEAK_RATIO.name] = [
            ((n,), p) for n, p in zip(names, self.margins.roll(now), strict=True)
        ]
        if last is None or last.rejected:
            return  # no live values before the first tested sample
        v[mc.MODEL_ERROR.name] = [((n,), x) for n, x in zip(names, last.m_err, strict=True)]
        v[mc.RESIDUE.name] = [((n,), abs(x)) for n, x in zip(names, last.residue, strict=True)]
        v[mc.THRESHOLD.name] = [((n,), x) for n, x in zip(names, last.s_coll, strict=True)]
        v[mc.RATIO.name] = [((n,), x) for n, x in zip(names, last.ratio, strict=True)]
        v[mc.MOTION.name] = [
            ((n, name), float(name == state.name))
            for n, state in zip(names, last.motion, strict=True)
            for name in _MOTION_STATES
        ]
