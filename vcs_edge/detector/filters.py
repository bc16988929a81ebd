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
from collections.abc import Callable


def section_omega(cutoff_hz: float, order: int) -> float:
    """Angular corner of one section so that ``order`` sections together are −3 dB at cutoff."""
    return 2.0 * math.pi * cutoff_hz / math.sqrt(2.0 ** (1.0 / order) - 1.0)


def section_gain(omega: float, dt: float) -> float:
    """Exact discretisation of dy/dt = ω(x − y) for a step held over dt."""
    return 1.0 - math.exp(-omega * dt)


class CascadeLowPass:
    """One channel of the cascade. ``states[0]`` is the input, ``states[k]`` section k's output."""

    __slots__ = ("omega", "order", "prev", "states", "update")

    def __init__(self, cutoff_hz: float, order: int) -> None:
        self.order = order
        self.omega = section_omega(cutoff_hz, order)
        self.states: list[float] = [0.0] * (order + 1)
        self.prev: list[float] = [0.0] * (order + 1)  # the states before the last update
        # update(x, gain) -> output. Order 2, the default, is unrolled: it is the detector's
        # hottest line.
        self.update: Callable[[float, float], float] = (
            self._update2 if order == 2 else self._update_n
        )

    def reset(self, value: float) -> None:
        """Start at rest on ``value`` (no start-up transient from zero)."""
        for k in range(self.order + 1):
            self.states[k] = value
            self.prev[k] = value

    def _update_n(self, x: float, gain: float) -> float:
        s = self.states
        self.prev[:] = s
        s[0] = x
        for k in range(1, self.order + 1):
            s[k] += gain * (s[k - 1] - s[k])
        return s[self.order]

    def _update2(self, x: float, gain: float) -> float:
        s = self.states
        p = self.prev
        y1 = p[1] = s[1]
        y2 = p[2] = s[2]
        s[0] = x
        y1 += gain * (x - y1)
        y2 += gain * (y1 - y2)
        s[1] = y1
        s[2] = y2
        return y2

    @property
    def output(self) -> float:
        return self.states[self.order]

    def derivative(self, inv_dt: float) -> float:
        """Mean slope of the output over the last interval (``inv_dt`` = 1/dt; 0 at a start)."""
        n = self.order
        return (self.states[n] - self.prev[n]) * inv_dt

    def second_derivative(self, inv_dt: float) -> float:
        """Mean second derivative over the last interval; 0 for order 1 (it would need dx/dt)."""
        n = self.order
        if n < 2:
            return 0.0
        s = self.states
        p = self.prev
        return self.omega * ((s[n - 1] - p[n - 1]) - (s[n] - p[n])) * inv_dt
