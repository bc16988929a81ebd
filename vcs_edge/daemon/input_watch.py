"""The input watch: what the frame path found, counted and logged at a limited rate.

Rejected frames, overruled timestamps, a disarm while a joint moved, and conflicting current
frames: two different frames for one current-frame ID and cycle, i.e. someone else transmits on
our IDs (or a node is faulty). ``supervision.foreign_tx_fault`` of those within 1 s is a
FAULT_FOREIGN_TX (the daemon raises it). A collision stop within :data:`SUSPECT_WINDOW_S` of a
frame that contradicted a sample already used (in either order: the filtered residue peaks a
few cycles after a polluted sample) may be a foreign transmitter's doing: the stop stands (it
is the safe side); it is counted once as ``suspect_trips``.

The input timeout: no counted sample for ``supervision.input_timeout_s`` while armed and
monitoring is a FAULT_INPUT_LOSS (the daemon asks :meth:`InputWatch.silence`). A shorter gap
that still exceeds ``detector.max_gap_s`` restarts the detector's chain: counted as
``detector_restarts`` and warned of, never silent.
"""

from __future__ import annotations

import logging
import math
from collections import Counter

from vcs_edge.daemon.supervisor import ErrorRate, RateLimitedLog
from vcs_edge.pipeline import Pipeline

log = logging.getLogger("vcs_edge.daemon")

SUSPECT_WINDOW_S = 0.1
"""How close a collision stop and a contradicted sample must be to mark the stop suspect."""


class InputWatch:
    def __init__(
        self,
        pipeline: Pipeline,
        counts: Counter[str],
        ratelog: RateLimitedLog,
        foreign_tx_fault: int,
        input_timeout_s: float,
    ) -> None:
        self._pipeline = pipeline
        self._counts = counts
        self._ratelog = ratelog
        self._foreign_tx_fault = foreign_tx_fault
        self._seen_rejects = 0
        self._seen_time_anomalies = 0
        self._seen_conflicts = 0
        self._seen_late = 0
        self._conflict_rate = ErrorRate()
        self._late_conflict_at = -math.inf  # the last frame that contradicted an emitted cycle
        self._collision_stop_at = -math.inf  # the last collision stop sent
        self._suspect_counted = True
        self._timeout_s = input_timeout_s
        self.heard_at = 0.0
        """When the last sample that counts as input came (a rejected one does not: a run of
        them while armed ends in FAULT_INPUT_LOSS, as a silence does)."""

    def silence(self, now: float) -> str | None:
        """The detail of a FAULT_INPUT_LOSS, if no counted sample came for the input timeout."""
        quiet = now - self.heard_at
        return f"no complete sample for {quiet:.3f} s" if quiet > self._timeout_s else None

    def silence_deadline(self) -> float:
        """When :meth:`silence` finds a fault, if no sample comes before."""
        return self.heard_at + self._timeout_s + 1e-4

    def check(self, now: float, *, sample: bool) -> str | None:
        """After a frame (``sample``: it completed a cycle): log what is new; the detail of a
        FAULT_FOREIGN_TX, if conflicting frames reached ``supervision.foreign_tx_fault``."""
        pipeline = self._pipeline
        if sample and pipeline.timebase.total != self._seen_time_anomalies:
            self._log_time_anomaly(now)
        if pipeline.rejected_total != self._seen_rejects:
            self._log_reject(now)
        if pipeline.pairer.conflicts != self._seen_conflicts:
            return self._on_conflict(now)
        return None

    def disarmed(self, now: float) -> None:
        """The robot was disarmed: warn if the detector last saw a joint move."""
        moving = self._pipeline.disarms_moving
        if moving != self._counts["disarms_moving"]:
            self._counts["disarms_moving"] = moving
            self._ratelog.log(
                logging.WARNING,
                "disarm",
                now,
                "disarmed while the detector last saw a joint move (%d so far): is the "
                "Armed signal genuine?",
                moving,
            )

    def warming_up(self, now: float) -> None:
        """A sample in the detector's warm-up: if the detector restarted its chain on a gap in
        the samples (not at an arming or a reset), count it and warn: it tests nothing for
        ``warmup_s``. With ``input_timeout_s`` below ``detector.max_gap_s`` the silence is a
        fault first."""
        detector = self._pipeline.detector
        gaps = detector.counters.gaps
        if gaps == self._counts["detector_restarts"]:
            return
        self._counts["detector_restarts"] = gaps
        params = detector.params
        self._ratelog.log(
            logging.WARNING,
            "gap",
            now,
            "the armed robot's samples stopped for more than %g s (detector.max_gap_s): the "
            "detector restarted its chain and tests nothing for %g s (warmup_s); %d so far",
            params.max_gap_s,
            params.warmup_s,
            gaps,
        )

    def collision_stop(self, now: float) -> None:
        self._collision_stop_at = now
        self._suspect_counted = False
        self._check_suspect(now)

    def _log_reject(self, now: float) -> None:
        pipeline = self._pipeline
        self._seen_rejects = pipeline.rejected_total
        reject = pipeline.last_reject
        kind = reject.reason.name if reject is not None else "?"
        self._ratelog.log(logging.WARNING, f"reject:{kind}", now, "frame rejected: %s", reject)

    def _on_conflict(self, now: float) -> str | None:
        pairer = self._pipeline.pairer
        new = pairer.conflicts - self._seen_conflicts
        self._seen_conflicts = pairer.conflicts
        self._counts["frame_conflicts"] = pairer.conflicts
        within = 0
        for _ in range(new):
            within = self._conflict_rate.add(now)
        fault = None
        limit = self._foreign_tx_fault
        if limit and within >= limit:
            fault = f"{within} conflicting current frames within 1 s ({pairer.last_conflict})"
        if pairer.late_conflicts != self._seen_late:
            self._seen_late = pairer.late_conflicts
            self._late_conflict_at = now
            self._check_suspect(now)
        self._ratelog.log(
            logging.WARNING,
            "conflict",
            now,
            "conflicting current frames (a second transmitter?): %s; %d so far, by ID %s",
            pairer.last_conflict,
            pairer.conflicts,
            {f"0x{k:03X}": n for k, n in sorted(pairer.conflicts_by_id.items())},
        )
        return fault

    def _check_suspect(self, now: float) -> None:
        if self._suspect_counted or abs(now - self._late_conflict_at) > SUSPECT_WINDOW_S:
            return
        if abs(self._collision_stop_at - self._late_conflict_at) > SUSPECT_WINDOW_S:
            return
        self._suspect_counted = True
        self._counts["suspect_trips"] += 1
        log.warning(
            "a collision stop came within %.0f ms of a frame contradicting a sample already "
            "used: a foreign transmitter on the current-frame IDs?",
            1000 * SUSPECT_WINDOW_S,
        )

    def _log_time_anomaly(self, now: float) -> None:
        timebase = self._pipeline.timebase
        self._seen_time_anomalies = timebase.total
        self._counts["time_anomalies"] = timebase.total
        kind, raw = timebase.last or (None, 0.0)
        self._ratelog.log(
            logging.WARNING,
            "time",
            now,
            "frame timestamps overruled (%s, interval %.6f s): the detector keeps the control "
            "period; %d so far (%s)",
            kind.value if kind else "?",
            raw,
            timebase.total,
            timebase.summary(),
        )
