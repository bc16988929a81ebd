"""The reset guard: a RESET must not restart a robot that is still pressing on someone.

If the robot stayed armed through a RESET, its samples after it are compared with the
threshold the stop was sent at (after a fault: the last tested one). A joint whose |R| is still
above it on ``CONFIRM`` samples in a row trips, whatever the detector says: after a fault the
chain restarts and warms up, and after a few seconds of contact the detector has let the
persistent residue into m̂err (D7). The first sample below it on every joint clears the guard; a
disarm drops it (arming again is a new start). Pure: the daemon feeds it decisions and tells
it about stops and resets.
"""

from __future__ import annotations

from vcs_edge.detector import Decision

CONFIRM = 3
"""Samples in a row above the threshold that make a trip: a contact stays above, while the
first sample after a chain restart (R unfiltered, filters just reset) may poke out once."""


class ResetGuard:
    def __init__(self) -> None:
        self._stop_threshold: tuple[float, ...] | None = None  # S at the last collision stop
        self._tested: tuple[float, ...] | None = None  # S of the last tested sample
        self._armed: tuple[float, ...] | None = None  # the guard's thresholds, while active
        self._runs: list[int] = []  # per joint: samples in a row above it

    @property
    def active(self) -> bool:
        return self._armed is not None

    def tested(self, d: Decision) -> None:
        """A sample the detector tested (not rejected, not warming up)."""
        self._tested = d.s_coll

    def stopped(self, d: Decision) -> None:
        """A collision stop was sent on ``d``."""
        self._stop_threshold = d.s_coll

    def reset(self, *, after_collision: bool, armed: bool) -> None:
        """A RESET left COLLISION (``after_collision``) or FAULT; ``armed``: the robot is."""
        threshold = self._stop_threshold if after_collision else None
        self._armed = (threshold or self._tested) if armed else None
        self._runs = [0] * len(self._armed or ())
        self._stop_threshold = None

    def check(self, d: Decision | None) -> tuple[Decision | None, tuple[int, ...]]:
        """The decision to act on, and the 1-based joints the guard tripped (``()``: none)."""
        guard = self._armed
        if d is None:  # unarmed
            self._armed = None
            return d, ()
        if d.rejected or guard is None:
            return d, ()
        runs = self._runs
        for j, (r, s) in enumerate(zip(d.residue, guard, strict=True)):
            runs[j] = runs[j] + 1 if abs(r) > s else 0
        if not any(runs):
            self._armed = None  # the contact is gone
            return d, ()
        trip = [n >= CONFIRM for n in runs]
        if not any(trip):
            return d, ()
        self._armed = None  # decided
        both = list(zip(trip, d.collision, strict=True))
        new = tuple(j + 1 for j, (a, c) in enumerate(both) if a and not c)
        if not new:
            return d, ()
        return d._replace(collision=tuple(a or c for a, c in both)), new


__all__ = ["ResetGuard"]
