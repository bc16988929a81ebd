"""The mute budget: total muted time per sliding window (issue 15).

``supervision.mute_max_s`` bounds one mute, but UNMUTE + MUTE back to back would start a fresh
one, without end. The budget bounds the sum: in any window of ``mute_window_s`` the daemon is
muted for at most ``mute_budget_s``. A MUTE is granted the smaller of ``mute_max_s`` and what is
left of the budget in the window that ends now, and refused when nothing is left. Granting at
most what is left keeps every later window within the budget too: a window ending during the
new mute holds at most the old spans it already counted plus the new mute.

Pure: the times are the daemon's (monotonic) clock, passed in.
"""

from __future__ import annotations

import logging
from collections import deque

log = logging.getLogger("vcs_edge.daemon")


class MuteBudget:
    def __init__(self, budget_s: float, window_s: float) -> None:
        self.budget_s = budget_s
        self.window_s = window_s
        self._spans: deque[tuple[float, float]] = deque()  # muted [start, end), oldest first
        self._open: float | None = None  # start of the running mute

    def used(self, now: float) -> float:
        """Muted seconds in the window ``[now − mute_window_s, now]``."""
        lo = now - self.window_s
        while self._spans and self._spans[0][1] <= lo:
            self._spans.popleft()
        total = sum(min(end, now) - max(start, lo) for start, end in self._spans)
        if self._open is not None:
            total += now - max(self._open, lo)
        return max(0.0, total)

    def left(self, now: float) -> float:
        return max(0.0, self.budget_s - self.used(now))

    def grant(self, now: float, max_s: float) -> float:
        """Start a mute at ``now``: its length (0: refused, nothing left)."""
        length = min(max_s, self.left(now))
        if length > 0:
            self._open = now
        return length

    def end(self, now: float) -> None:
        """The running mute ended (UNMUTE, time limit, a fault, a stop)."""
        if self._open is not None:
            self._spans.append((self._open, now))
            self._open = None


class Mute:
    """The running mute (at most ``supervision.mute_max_s``) and its budget."""

    def __init__(self, budget: MuteBudget, max_s: float) -> None:
        self.budget = budget
        self._max_s = max_s
        self.until: float | None = None  # the running mute's time limit
        self.left = budget.budget_s  # of the budget, as of the last status frame (:meth:`report`)

    def report(self, now: float) -> None:
        """The status frame is built at ``now``: what is left of the budget then."""
        self.left = self.budget.left(now)

    def allowed(self, now: float) -> bool:
        """Whether a MUTE now would get any time: what is left of the budget."""
        return self.budget.left(now) > 0

    def start(self, now: float) -> None:
        length = self.budget.grant(now, self._max_s)
        self.until = now + length
        log.warning(
            "MUTED for at most %.1f s (%.1f s of the mute budget left after it)",
            length,
            self.budget.budget_s - self.budget.used(now) - length,
        )

    def end(self, now: float) -> None:
        self.until = None
        self.budget.end(now)

    def expired(self, now: float) -> bool:
        until = self.until
        return until is not None and now >= until
