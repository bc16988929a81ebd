"""Model-error estimate m̂err of one joint (§3.1, eqs. 7–11).

The estimator is fed ``(t, |R|, steady)`` samples. The detector feeds it the residue delayed by
``estimator_delay_s`` (docs/detector.md, D1): the paper holds the steady estimate for Ts so that it
lags the residue, but its unsteady estimate (eq. 9) contains the running maximum err_us, which
takes in a collision's own residue within one sample. With the whole block living a fixed delay
in the past, a fast rise of R stands out for that long in every state, while slow model-error
changes are still followed.

Steady state (eqs. 7–8): the average of the running maximum since the steady entry, seeded with
the last residue before it, sampled every Ts. A steady interval longer than ``window_s`` restarts
eq. 7, seeded with its own current value, so that a joint that never leaves STEADY forgets old
maxima instead of converging to "max |R| since start" (D4).

Unsteady states (eqs. 9–11): ``δ·est_err + (1 − δ)·err_us`` with est_err = ERR_us + 3·σ. The
paper computes est_err "on a predefined number of residue samples, saved in a buffer": here the
buffer holds the last ``buffer_s`` seconds of the unsteady interval (inf: the whole interval).
"""

from __future__ import annotations

import math

from vcs_edge.detector.ring import Ring3


class ModelErrorEstimator:
    __slots__ = (
        "buffer",
        "buffer_s",
        "delta",
        "err_ss_max",
        "err_us",
        "estimate",
        "last_abs_r",
        "n_ss",
        "n_us",
        "next_sample_t",
        "steady",
        "steady_value",
        "sum_ss",
        "sum_us",
        "sum_us_sq",
        "t_ss",
        "ts",
        "window_s",
    )

    def __init__(self, ts_s: float, delta: float, window_s: float, buffer_s: float) -> None:
        self.ts = ts_s
        self.delta = delta
        self.window_s = window_s
        self.buffer_s = buffer_s
        # (t, err_us, (ERR_us − err_us)²) of the unsteady samples inside the buffer (eqs. 10–11)
        self.buffer = Ring3()
        self.reset()

    def reset(self) -> None:
        self.estimate = 0.0
        self.last_abs_r = 0.0
        self.steady: bool | None = None
        # steady-state process (eqs. 7–8)
        self.t_ss = 0.0
        self.sum_ss = 0.0
        self.n_ss = 0
        self.err_ss_max = 0.0
        self.steady_value = 0.0
        self.next_sample_t = 0.0
        # unsteady process (eqs. 9–11)
        self.err_us = 0.0
        self.n_us = 0
        self.sum_us = 0.0
        self.sum_us_sq = 0.0

    def _enter_steady(self, t: float, seed: float) -> None:
        self.t_ss = t
        self.sum_ss = seed  # eq. 7: |R(t_ss)|, the last residue before the steady entry
        self.n_ss = 0
        self.err_ss_max = 0.0
        self.steady_value = seed  # eq. 8 holds ERR_ss(t_ss) until the first sampling instant
        self.next_sample_t = t + self.ts

    def _enter_unsteady(self) -> None:
        self.err_us = 0.0
        self.n_us = 0
        self.sum_us = 0.0
        self.sum_us_sq = 0.0
        self.buffer.clear()

    def ingest(self, t: float, abs_r: float, steady: bool) -> float:
        """Feed one sample; returns the current m̂err."""
        if steady != self.steady:
            if steady:
                self._enter_steady(t, self.last_abs_r)
            else:
                self._enter_unsteady()
            self.steady = steady
        elif steady and t - self.t_ss >= self.window_s:
            self._enter_steady(t, self.sum_ss / (self.n_ss + 1))
        self.last_abs_r = abs_r

        if steady:
            if abs_r > self.err_ss_max:
                self.err_ss_max = abs_r  # err_ss: running maximum of |R| in the steady interval
            self.sum_ss += self.err_ss_max
            self.n_ss += 1
            if t >= self.next_sample_t:
                self.steady_value = self.sum_ss / (self.n_ss + 1)  # eq. 7, sampled (eq. 8)
                while self.next_sample_t <= t:
                    self.next_sample_t += self.ts
            self.estimate = self.steady_value
        else:
            if abs_r > self.err_us:
                self.err_us = abs_r  # err_us: running maximum of |R| in the unsteady interval
            err = self.err_us
            buf = self.buffer
            horizon = t - self.buffer_s
            while buf.size:  # the oldest samples leave the buffer
                oldest = buf.at(0)
                if oldest.a > horizon:
                    break
                self.n_us -= 1
                self.sum_us -= oldest.b
                self.sum_us_sq -= oldest.c
                buf.pop()
            self.n_us += 1
            self.sum_us += err
            mean_err = self.sum_us / self.n_us  # eq. 11: ERR_us over the buffer
            dev = mean_err - err
            sq = dev * dev
            self.sum_us_sq += sq
            buf.push(t, err, sq)
            var = self.sum_us_sq / self.n_us
            est_err = mean_err + 3.0 * math.sqrt(var if var > 0.0 else 0.0)  # eq. 10
            self.estimate = self.delta * est_err + (1.0 - self.delta) * self.err_us  # eq. 9
        return self.estimate
