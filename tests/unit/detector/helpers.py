"""Shared helpers of the detector unit tests: feeding samples and reference formulas.

The reference formulas here are written from the paper's equations (or from the filter's
continuous-time definition), not from the implementation, so they serve as independent oracles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from vcs_edge.detector import Decision, Detector, DetectorParams, Sample
from vcs_edge.detector.model_error import ModelErrorEstimator
from vcs_edge.detector.params import LevelTest

# Parameters under which the residue and m̂err are hand-computable through the Detector:
# R = I − I_DM unfiltered (eq. 1 as written), m̂err sees R without delay (paper, D1 off),
# no warm-up, eq. 7 never restarted, a sample interval of 1/8 s is not a gap, and Coll_bias0 is
# high enough that nothing trips (a trip would freeze the estimators, D7). The test runs on R
# itself from the start, with no change test and no learning margin (the paper's, D16–D17).
HAND = DetectorParams(
    coll_bias0_a=10.0,
    residue_filtered=False,
    residue_change_s=0.0,
    level_test=LevelTest.ALWAYS,
    ident_margin=1.0,
    estimator_delay_s=0.0,
    warmup_s=0.0,
    steady_window_s=math.inf,
    ts_s=0.25,
    max_gap_s=1.0,
)


def make_estimator(
    ts_s: float, delta: float, window_s: float = math.inf, buffer_s: float = math.inf
) -> ModelErrorEstimator:
    return ModelErrorEstimator(ts_s, delta, window_s, buffer_s)


def feed(
    det: Detector,
    t: Sequence[float],
    measured: Sequence[Sequence[float]],
    model: Sequence[Sequence[float]],
    adapt_request: Sequence[bool] | None = None,
    cycle_start: Sequence[bool] | None = None,
) -> list[Decision]:
    """Step the detector over the samples and return every decision."""
    out = []
    for k, tk in enumerate(t):
        req = bool(adapt_request[k]) if adapt_request is not None else False
        cyc = bool(cycle_start[k]) if cycle_start is not None else False
        out.append(
            det.step(Sample(float(tk), list(measured[k]), list(model[k]), req, cyc))
        )
    return out


def erlang_cdf(x: float, order: int) -> float:
    """Unit-step response of ``order`` identical first-order sections at x = ω·t (x ≥ 0)."""
    if x <= 0.0:
        return 0.0
    term = 1.0
    total = 1.0
    for m in range(1, order):
        term *= x / m
        total += term
    return 1.0 - math.exp(-x) * total


def erlang_inverse(y: float, order: int) -> float:
    """The x = ω·t at which the step response reaches y (0 < y < 1), by bisection."""
    lo, hi = 0.0, 1.0
    while erlang_cdf(hi, order) < y:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if erlang_cdf(mid, order) < y:
            lo = mid
        else:
            hi = mid
    return hi


def cascade_gain(f_hz: float, cutoff_hz: float, order: int) -> float:
    """|H(j2πf)| of the cascade whose −3 dB point is ``cutoff_hz`` (continuous time)."""
    corner = cutoff_hz / math.sqrt(2.0 ** (1.0 / order) - 1.0)
    return (1.0 + (f_hz / corner) ** 2) ** (-order / 2.0)


def merr_reference(
    samples: Sequence[tuple[float, float, bool]],
    ts_s: float,
    delta: float,
    buffer_s: float = math.inf,
) -> list[float]:
    """m̂err after each sample, from eqs. 7–11 written out naively (no running sums).

    ``samples`` are (t, |R|, steady); eq. 7 is never restarted (steady_window_s = inf).
    Conventions (the paper leaves them open, the docstrings of model_error.py fix them): a steady
    interval is seeded with the |R| of the sample before it (0 at the very start), eq. 8's
    sampling instants are t_ss + k·Ts, and before the first one m̂err holds the seed. An unsteady
    interval restarts err_us; eqs. 10–11 average over the samples of the last ``buffer_s``
    seconds of the interval, ERR_us(τ) being the value computed at τ.
    """
    out: list[float] = []
    prev_abs = 0.0
    prev_steady: bool | None = None
    seed = 0.0
    t_ss = 0.0
    maxima: list[float] = []  # err_ss(τ) or err_us(τ), one per sample of the interval
    means: list[float] = []  # ERR_us(τ)
    times: list[float] = []
    held = 0.0
    next_instant = 0.0
    for t, a, steady in samples:
        if steady != prev_steady:
            maxima, means, times = [], [], []
            if steady:
                seed, t_ss, held = prev_abs, t, prev_abs
                next_instant = t_ss + ts_s
        prev_steady = steady
        prev_abs = a
        running = max([a, *maxima[-1:]])
        maxima.append(running)
        if steady:
            if t >= next_instant:
                held = (seed + sum(maxima)) / (len(maxima) + 1)  # eq. 7, sampled (eq. 8)
                while next_instant <= t:
                    next_instant += ts_s
            out.append(held)
        else:
            times.append(t)
            inside = [k for k, tk in enumerate(times) if tk > t - buffer_s]
            means.append(sum(maxima[k] for k in inside) / len(inside))  # eq. 11
            var = sum((means[k] - maxima[k]) ** 2 for k in inside) / len(inside)
            est = means[-1] + 3.0 * math.sqrt(var)  # eq. 10
            out.append(delta * est + (1.0 - delta) * running)  # eq. 9
    return out


def trip_events(t: np.ndarray, trips: np.ndarray, rearm_s: float = 0.5) -> list[float]:
    """Start times of trip events; a new event needs ``rearm_s`` without any trip."""
    out: list[float] = []
    last = -math.inf
    for k in np.flatnonzero(trips):
        if t[k] - last >= rearm_s:
            out.append(float(t[k]))
        last = float(t[k])
    return out
