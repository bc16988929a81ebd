"""Pre-processing (§3.2, §5): the identical low-pass on I and I_DM, and their time derivatives.

The filter is a cascade of ``order`` identical first-order sections, each discretised exactly for
the actual sample interval (``a = 1 − exp(−ω·dt)``). So it has the same response at 100 Hz and at
2 kHz, and under timing jitter. Each section's corner is raised so that the cascade's −3 dB point
is the requested bandwidth. The cascade never overshoots a step, so a step of I_DM that I follows
does not ring into a false residue.

The derivatives are the mean slopes over the last sample interval, taken from the section states:
``dp = Δy_N/dt`` and, since ``d²y_N/dt² = ω·(dy_{N−1}/dt − dy_N/dt)`` for a section,
``d²p = ω·(Δy_{N−1} − Δy_N)/dt``. A mean slope reads a ramp's slope at any rate (the slope at the
end of the interval, ω·(y_{N−1} − y_N), reads only 0.44× of it at 100 Hz), and with order ≥ 2
``Δy_N = a·(y_{N−1} − y_N⁻)`` carries no raw-input noise, so its noise does not grow with the
sample rate.
"""

from __future__ import annotations

import math


def section_omega(cutoff_hz: float, order: int) -> float:
    """Angular corner of one section so that ``order`` sections together are −3 dB at cutoff."""
    return 2.0 * math.pi * cutoff_hz / math.sqrt(2.0 ** (1.0 / order) - 1.0)


def section_gain(omega: float, dt: float) -> float:
    """Exact discretisation of dy/dt = ω(x − y) for a step held over dt."""
    return 1.0 - math.exp(-omega * dt)


class CascadeLowPass:
    """One channel of the cascade: ``output`` and the last update's changes of the last two
    sections, from which the derivatives are taken."""

    __slots__ = ("d_last", "d_next_to_last", "omega", "order", "output", "states", "y1")

    def __init__(self, cutoff_hz: float, order: int) -> None:
        self.order = order
        self.omega = section_omega(cutoff_hz, order)
        # Order 2, the default, keeps its first section in ``y1`` and its second in ``output``,
        # native floats in the compiled build (it is the detector's hottest code). Other orders
        # keep ``states``: [0] the input, [k] section k's output (empty for order 2).
        self.states: list[float] = [] if order == 2 else [0.0] * (order + 1)
        self.y1 = 0.0
        self.output = 0.0
        self.d_last = 0.0  # Δy_N of the last update
        self.d_next_to_last = 0.0  # Δy_{N−1} (of the input for order 1, unused)

    def reset(self, value: float) -> None:
        """Start at rest on ``value`` (no start-up transient from zero)."""
        for k in range(len(self.states)):
            self.states[k] = value
        self.y1 = value
        self.output = value
        self.d_last = value - value
        self.d_next_to_last = value - value

    def update(self, x: float, gain: float) -> float:
        """One sample of input ``x``; returns the output."""
        if self.order == 2:
            y1 = self.y1
            y2 = self.output
            n1 = y1 + gain * (x - y1)
            n2 = y2 + gain * (n1 - y2)
            self.y1 = n1
            self.output = n2
            self.d_next_to_last = n1 - y1
            self.d_last = n2 - y2
            return n2
        s = self.states
        n = self.order
        before_next_to_last = s[n - 1]
        before_last = s[n]
        s[0] = x
        for k in range(1, n + 1):
            s[k] += gain * (s[k - 1] - s[k])
        self.output = s[n]
        self.d_next_to_last = s[n - 1] - before_next_to_last
        self.d_last = s[n] - before_last
        return s[n]

    def derivative(self, inv_dt: float) -> float:
        """Mean slope of the output over the last interval (``inv_dt`` = 1/dt; 0 at a start)."""
        return self.d_last * inv_dt

    def second_derivative(self, inv_dt: float) -> float:
        """Mean second derivative over the last interval; 0 for order 1 (it would need dx/dt)."""
        if self.order < 2:
            return 0.0
        return self.omega * (self.d_next_to_last - self.d_last) * inv_dt
