"""Collision events from the per-sample Collision vector.

A trip is per sample; an *event* is what a user counts. A new event opens at a tripping sample
that follows at least ``rearm_s`` of samples without any trip (replay's ``--rearm``; the daemon
latches instead and needs a reset).
"""

from __future__ import annotations

import math

from vcs_edge.detector.values import Decision


class EventMerger:
    __slots__ = ("_last_trip_t", "rearm_s")

    def __init__(self, rearm_s: float = 0.5) -> None:
        if not (rearm_s >= 0.0 and math.isfinite(rearm_s)):
            raise ValueError(f"rearm_s must be a finite number ≥ 0, got {rearm_s!r}")
        self.rearm_s = rearm_s
        self._last_trip_t = -math.inf

    def feed(self, decision: Decision) -> bool:
        """True if this decision opens a new collision event."""
        if not any(decision.collision):
            return False
        opens = decision.t - self._last_trip_t >= self.rearm_s
        self._last_trip_t = decision.t
        return opens
