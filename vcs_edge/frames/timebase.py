"""Sample times that only move forward at the control rate (pure logic, no I/O, no clock).

SocketCAN stamps frames with CLOCK_REALTIME: an NTP step moves the stamps by seconds, a stuck
clock freezes them, a loaded host bunches them. The detector's filters and its gap rule run on
sample time and it rejects a time that does not increase, so each of these faults used to
blind it without a word. :class:`TimeBase` places every paired sample on a time axis that the
stamps cannot step, and counts each time it had to overrule them (:class:`TimeAnomaly`).

The rules, one per situation (P is the control period, learned from the stamps: the median of
the first ``bootstrap`` per-cycle intervals, then refined over spans of ``BASELINE_CYCLES``
counted cycles without an overruled stamp):

* **Within one counter stream** (no pairer resync since the last sample) the pairer knows how
  many control cycles passed, n = ``PairedSample.gap`` + 1. The stamp interval per cycle must lie
  within P · (1 ± ``tolerance``); otherwise (a clock step, a stall, a burst) the sample is
  placed at ``last + n·P``.
* **Across a resync** (a silence, a new counter phase, or a forward stamp step, which the
  pairer takes for a silence) n means nothing. The stamp interval must be positive and, where
  the daemon gives its CLOCK_MONOTONIC receive time, agree with the receive interval to within
  ``rx_tolerance_s`` + 25 %; otherwise the sample is placed at ``last + receive interval``. A
  replay (no receive time) trusts a forward interval there.
* **Without a cycle counter** (time-window pairing) every interval is checked as across a
  resync.
* A stamp that does not increase is always overruled (FROZEN, BACKWARD).

Overruling re-anchors the offset between stamps and the time axis, so a clock step costs one
anomaly and the samples after it flow on their stamps again. Until the first anomaly the offset
is exactly 0.0 and the placed time is the stamp bit for bit: a clean log replays as before.
"""

from __future__ import annotations

import math
from collections import Counter
from enum import Enum

TOLERANCE = 0.5
"""Accepted per-cycle stamp interval: within P · (1 ± TOLERANCE). Symmetric on purpose: a
band wider on one side (say P/4..4P) lets jitter through on that side only, and the placed
clock then runs fast (by 48 % under ±2 ms of jitter at 1 kHz)."""
BOOTSTRAP = 8
"""Per-cycle intervals whose median is the first estimate of P (robust to a start-up burst of
fewer than half of them)."""
BASELINE_CYCLES = 1024
"""P is refined over this many counted cycles without an overruled stamp: (stamp span) /
cycles. Jitter does not add up over a span, so this is unbiased, where an average of the
accepted intervals is not (the band cuts off one side of the jitter)."""
RX_TOLERANCE_S = 0.1
"""Across a resync the stamp interval may differ from the receive interval by this much (+25 %
of the receive interval): a Python receive loop reads late by milliseconds, a clock step is
seconds."""
FALLBACK_PERIOD_S = 0.001
"""The step used when nothing better is known (an overruled stamp before P was learned, in a
replay). 1 ms: the default protocol's cycle."""


class TimeAnomaly(Enum):
    """Why a sample's stamp was overruled."""

    FROZEN = "frozen"  # the same stamp as the previous sample
    BACKWARD = "backward"  # an earlier stamp (or not a number)
    STEP = "step"  # a forward jump across a resync that the receive clock did not see
    IRREGULAR = "irregular"  # the interval per counted cycle outside P · (1 ± tolerance)


class TimeBase:
    """Call :meth:`place` once per paired sample, in order; it returns the sample's time."""

    def __init__(
        self,
        *,
        tolerance: float = TOLERANCE,
        bootstrap: int = BOOTSTRAP,
        rx_tolerance_s: float = RX_TOLERANCE_S,
    ) -> None:
        if not 0.0 < tolerance < 1.0 or bootstrap < 1 or not rx_tolerance_s >= 0.0:
            raise ValueError(
                "TimeBase needs 0 < tolerance < 1, bootstrap >= 1, rx_tolerance_s >= 0"
            )
        self.tolerance = tolerance
        self.bootstrap = bootstrap
        self.rx_tolerance_s = rx_tolerance_s
        self.period: float | None = None  # P, once learned
        self.anomalies: Counter[TimeAnomaly] = Counter()
        self.total = 0
        self.last: tuple[TimeAnomaly, float] | None = None  # (kind, stamp interval) of the latest
        self._learning: list[float] = []
        self._base: tuple[float, int] | None = None  # (stamp, cycles since) for refining P
        self._offset = 0.0
        self._stamp: float | None = None
        self._t = -math.inf
        self._rx: float | None = None
        self._carry: int | None = 0  # cycles of overruled NaN stamps since the last stamp

    def place(self, stamp: float, cycles: int | None, rx: float | None = None) -> float:
        """The time of a sample stamped ``stamp``. ``cycles``: control cycles since the previous
        sample as the pairer counted them (``None`` across a resync or without a counter);
        ``rx``: the receive time on CLOCK_MONOTONIC (``None`` in a replay)."""
        prev, prev_rx = self._stamp, self._rx
        if not math.isfinite(stamp):  # never from a kernel; an overruled sample, no re-anchor
            self._count(TimeAnomaly.BACKWARD, math.nan)
            if prev is None:
                return stamp  # nothing to place it after: the detector rejects it
            self._t = self._after(self._elapsed(cycles, rx, prev_rx))
            # the next stamp is compared with the last finite one: over both samples' cycles
            self._carry = None if cycles is None or self._carry is None else self._carry + cycles
            return self._t
        own = cycles  # this sample's cycles (the time an overruled stamp adds)
        if cycles is not None and self._carry is not None:
            cycles += self._carry  # the stamp interval spans an overruled NaN sample too
        elif self._carry is None:
            cycles = None
        self._carry = 0
        self._rx = rx
        self._stamp = stamp
        if prev is None:  # the first sample
            self._t = stamp + self._offset
            return self._t
        raw = stamp - prev
        kind: TimeAnomaly | None = None
        if not raw > 0.0:
            kind = TimeAnomaly.FROZEN if raw == 0.0 else TimeAnomaly.BACKWARD
        elif cycles is not None and cycles > 0:
            per = raw / cycles
            p = self.period
            if p is None:
                self._learn(per)
            elif abs(per - p) <= self.tolerance * p:
                self._refine(stamp, cycles)
            else:
                kind = TimeAnomaly.IRREGULAR
        elif rx is not None and prev_rx is not None:
            self._base = None  # a resync: the span's cycles are unknown
            rx_dt = rx - prev_rx
            if abs(raw - rx_dt) > self.rx_tolerance_s + 0.25 * abs(rx_dt):
                kind = TimeAnomaly.STEP
        else:
            self._base = None
        t = stamp + self._offset
        if kind is None and not t > self._t:  # rounding after a huge offset: never seen
            kind = TimeAnomaly.IRREGULAR
        if kind is not None:
            t = self._after(self._elapsed(own, rx, prev_rx))
            self._offset = t - stamp  # re-anchor: the next stamps flow on from here
            self._base = None
            self._count(kind, raw)
        self._t = t
        return t

    def _count(self, kind: TimeAnomaly, raw: float) -> None:
        self.anomalies[kind] += 1
        self.total += 1
        self.last = (kind, raw)

    def _refine(self, stamp: float, cycles: int) -> None:
        base = self._base
        if base is None:
            self._base = (stamp, 0)
            return
        span = base[1] + cycles
        if span < BASELINE_CYCLES:
            self._base = (base[0], span)
            return
        per = (stamp - base[0]) / span
        p = self.period
        assert p is not None
        if abs(per - p) <= self.tolerance * p:
            self.period = per
        self._base = (stamp, 0)

    def _learn(self, per: float) -> None:
        self._learning.append(per)
        if len(self._learning) == self.bootstrap:
            ordered = sorted(self._learning)
            self.period = ordered[len(ordered) // 2]
            self._learning.clear()

    def _after(self, elapsed: float) -> float:
        """The last time plus ``elapsed``, and later than it even where a float cannot hold
        the sum (a stamp of 1e13 s has a ulp of 2 ms)."""
        t = self._t + elapsed
        return t if t > self._t else math.nextafter(self._t, math.inf)

    def _elapsed(self, cycles: int | None, rx: float | None, prev_rx: float | None) -> float:
        """The time to add for an overruled stamp: the counted cycles at P, else the receive
        interval, else one period."""
        p = self.period
        if cycles is not None and cycles > 0 and p is not None:
            return cycles * p
        if rx is not None and prev_rx is not None and rx - prev_rx > 0.0:
            return rx - prev_rx
        return p if p is not None else FALLBACK_PERIOD_S

    def summary(self) -> str:
        """``frozen=3 backward=1`` (the kinds seen), or ``none``."""
        if not self.total:
            return "none"
        return " ".join(f"{k.value}={n}" for k, n in sorted(self.anomalies.items(), key=str))


__all__ = ["TimeAnomaly", "TimeBase"]
