"""Detection-quality metrics shared by ``bench.detection`` and its tests.

Sample convention of the simulator (docs/simulator.md): sample k carries the controller's inputs
at t_k and the drive's outputs over the cycle [t_k, t_k + T]; a monitor that flags sample k makes
the cell stop at the start of the next cycle, t_k + T. So a trip on sample k gives

    detection time = stop − first contact = t_k + T − first_contact_t,

which is what ``SimResult.detection_time`` reports for a closed-loop run stopped by that trip.
The sample whose cycle saw the first contact (``first_contact_sample``) is the first that may
count as a detection; a trip after the warm-up and before it is a false alarm.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench.common import event_starts

BoolArray = np.ndarray[Any, np.dtype[np.bool_]]
FloatArray = np.ndarray[Any, np.dtype[np.floating[Any]]]


@dataclass(frozen=True)
class Detection:
    """How one monitor did on one collision run."""

    trip_sample: int | None
    """First sample at or after the first-contact sample with a trip inside ``window_s``."""
    detection_time: float | None
    """s, stop − first contact for that trip; None: missed within the window."""
    axes: tuple[bool, ...]
    """Per joint: tripped at a sample whose stop would fall within ``axes_window_s``."""
    false_alarm_t: float | None
    """Time of the first trip after the warm-up and before the first contact, if any."""

    @property
    def detected(self) -> bool:
        return self.detection_time is not None

    def as_dict(self) -> dict[str, Any]:
        return {
            "trip_sample": self.trip_sample,
            "detection_time_s": self.detection_time,
            "axes": [bool(a) for a in self.axes],
            "false_alarm_t": self.false_alarm_t,
        }


def stop_delay(t: FloatArray, k: int, period: float, first_contact_t: float) -> float:
    """stop − first contact for a trip on sample k (the stop acts one period later)."""
    return float(t[k]) + period - first_contact_t


def detect(
    t: FloatArray,
    trips: BoolArray,
    first_contact_t: float,
    first_contact_sample: int,
    *,
    period: float,
    window_s: float,
    axes_window_s: float,
    warmup_s: float,
) -> Detection:
    """Score the per-joint trip matrix ``trips`` (N, n) of one collision run.

    The run is open-loop (the robot ignores the stop), so every joint can trip after the first
    one: ``axes`` is the Table 2 count, ``detection_time`` the Table 1 figure.
    """
    trips = np.asarray(trips, dtype=bool)
    if trips.ndim != 2 or trips.shape[0] != len(t):
        raise ValueError(f"expected trips of shape ({len(t)}, n), got {trips.shape}")
    n_joints = trips.shape[1]
    k0 = first_contact_sample
    delay = np.asarray(t, dtype=float) + period - first_contact_t
    after = np.arange(len(t)) >= k0
    any_trip = trips.any(axis=1)

    hit = np.flatnonzero(any_trip & after & (delay <= window_s + 1e-12))
    trip_sample: int | None = None
    detection_time: float | None = None
    if len(hit):
        trip_sample = int(hit[0])
        detection_time = stop_delay(t, trip_sample, period, first_contact_t)

    in_axes_window = after & (delay <= axes_window_s + 1e-12)
    axes = tuple(bool(trips[in_axes_window, j].any()) for j in range(n_joints))

    early = np.flatnonzero(any_trip & ~after & (np.asarray(t) >= warmup_s))
    false_alarm_t = float(t[early[0]]) if len(early) else None
    return Detection(trip_sample, detection_time, axes, false_alarm_t)


def false_alarm_events(
    t: FloatArray, trips_any: BoolArray, t_from: float, rearm_s: float = 0.5
) -> list[float]:
    """Start times of trip events from ``t_from`` on (``EventMerger``: a persistent trip is one
    false alarm, as one stop of the cell)."""
    t = np.asarray(t, dtype=float)
    return event_starts(t, np.asarray(trips_any, dtype=bool) & (t >= t_from), rearm_s)


def peak_after(
    t: FloatArray, abs_signal: FloatArray, t_from: float, stop: int | None = None
) -> FloatArray:
    """Per-joint max of |signal| over samples with t ≥ t_from (and index < stop)."""
    abs_signal = np.asarray(abs_signal, dtype=float)
    mask = np.asarray(t) >= t_from
    if stop is not None:
        mask &= np.arange(len(t)) < stop
    if not mask.any():
        return np.zeros(abs_signal.shape[1])
    peak: FloatArray = abs_signal[mask].max(axis=0)
    return peak


def zero_fa_threshold(peaks: Iterable[FloatArray], margin: float = 1e-4) -> FloatArray:
    """The smallest per-joint constant threshold with no trip on any collision-free run.

    ``peaks`` are the per-joint maxima of |signal| (after the warm-up) of each collision-free
    run; a trip is |signal| > threshold, so the threshold sits a relative ``margin`` above the
    largest of them (strictly above: equality would not trip, but rounding in another
    evaluation of the same data must not either).
    """
    stacked = np.vstack([np.asarray(p, dtype=float) for p in peaks])
    thr: FloatArray = stacked.max(axis=0) * (1.0 + margin)
    return thr


def threshold_trips(
    abs_signal: FloatArray, threshold: FloatArray, t: FloatArray, warmup_s: float
) -> BoolArray:
    """(N, n) trips of a constant per-joint threshold, no test during the warm-up."""
    trips: BoolArray = np.asarray(abs_signal) > np.asarray(threshold)[None, :]
    trips[np.asarray(t) < warmup_s] = False
    return trips


def summary(values: Sequence[float | None], scale: float = 1.0, digits: int = 1) -> dict[str, Any]:
    """Median and spread (min, max, quartiles) of the detected values; None counts as a miss."""
    hits = sorted(scale * v for v in values if v is not None)
    out: dict[str, Any] = {
        "n": len(values),
        "detected": len(hits),
        "missed": len(values) - len(hits),
    }
    if hits:
        q = np.quantile(hits, [0.25, 0.75])
        out.update(
            median=round(statistics.median(hits), digits),
            min=round(hits[0], digits),
            max=round(hits[-1], digits),
            q1=round(float(q[0]), digits),
            q3=round(float(q[1]), digits),
        )
    else:
        out.update(median=None, min=None, max=None, q1=None, q3=None)
    return out


def reduction_pct(basic: float | None, adaptive: float | None) -> float | None:
    """Table 1's "reduction": (DT_basic − DT_adaptive) / DT_basic in %, None if either missed."""
    if basic is None or adaptive is None or basic <= 0:
        return None
    return 100.0 * (basic - adaptive) / basic
