"""The metrics of ``bench.detection`` on tiny inputs with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from bench import metrics

RATE = 1000.0
T = 1.0 / RATE


def _t(n: int) -> np.ndarray:
    return np.arange(n) * T


def _detect(trips: np.ndarray, t_fc: float, k0: int, **kw: float) -> metrics.Detection:
    args = {"window_s": 0.5, "axes_window_s": 0.1, "warmup_s": 0.5, **kw}
    return metrics.detect(_t(len(trips)), trips, t_fc, k0, period=T, **args)


def test_known_delay_is_measured_as_stop_minus_first_contact() -> None:
    # contact at 1.0031 s falls in the cycle of sample 1003; a trip on sample 1010 stops the
    # cell at the start of the next cycle, 1.011 s: 7.9 ms after the contact
    trips = np.zeros((3000, 6), dtype=bool)
    trips[1010:, 1] = True
    d = _detect(trips, 1.0031, 1003)
    assert d.trip_sample == 1010
    assert d.detection_time == pytest.approx(0.0079, abs=1e-12)
    assert d.false_alarm_t is None
    assert d.axes == (False, True, False, False, False, False)


def test_trip_on_the_contact_sample_counts_and_one_before_is_a_false_alarm() -> None:
    trips = np.zeros((3000, 2), dtype=bool)
    trips[1003, 0] = True
    d = _detect(trips, 1.0031, 1003)
    assert d.detection_time == pytest.approx(1.004 - 1.0031, abs=1e-12)
    trips[1002, 1] = True
    d = _detect(trips, 1.0031, 1003)
    assert d.false_alarm_t == pytest.approx(1.002)
    assert d.trip_sample == 1003  # the detection is still scored after the false alarm


def test_trips_during_warmup_are_not_false_alarms() -> None:
    trips = np.zeros((3000, 2), dtype=bool)
    trips[100:400, 0] = True  # t < 0.5 s
    assert _detect(trips, 1.0, 1000).false_alarm_t is None
    trips[600, 0] = True
    assert _detect(trips, 1.0, 1000).false_alarm_t == pytest.approx(0.6)


def test_a_trip_after_the_window_is_a_miss() -> None:
    trips = np.zeros((3000, 1), dtype=bool)
    trips[1000 + 520 :, 0] = True  # stop 521 ms after the contact at 1.000 s
    d = _detect(trips, 1.0, 1000)
    assert d.trip_sample is None and d.detection_time is None and not d.detected
    d = _detect(trips, 1.0, 1000, window_s=0.6)
    assert d.detection_time == pytest.approx(0.521)


def test_axes_are_counted_within_the_window_only() -> None:
    trips = np.zeros((3000, 6), dtype=bool)
    k0 = 1000  # contact at exactly 1.000 s
    trips[k0 + 49, 0] = True  # stop at +50 ms
    trips[k0 + 99, 2] = True  # stop at +100 ms: on the boundary, counts
    trips[k0 + 100, 3] = True  # stop at +101 ms: too late for Table 2
    trips[k0 - 5, 4] = True  # before the contact: a false alarm, not an axis
    trips[k0 + 300 :, 5] = True  # late, but within the detection window
    d = _detect(trips, 1.0, k0)
    assert d.axes == (True, False, True, False, False, False)
    assert d.trip_sample == k0 + 49
    assert d.false_alarm_t == pytest.approx(0.995)


def test_detect_rejects_a_misshapen_trip_matrix() -> None:
    with pytest.raises(ValueError):
        metrics.detect(
            _t(10),
            np.zeros(10, bool),
            0.0,
            0,
            period=T,
            window_s=0.5,
            axes_window_s=0.1,
            warmup_s=0.0,
        )


def test_zero_fa_threshold_is_the_smallest_without_false_alarms() -> None:
    rng = np.random.default_rng(3)
    runs = [np.abs(rng.normal(0.0, [0.1, 0.3, 0.05], size=(2000, 3))) for _ in range(4)]
    t = _t(2000)
    peaks = [metrics.peak_after(t, r, 0.5) for r in runs]
    thr = metrics.zero_fa_threshold(peaks)
    # no trip on any tuning run...
    assert not any(metrics.threshold_trips(r, thr, t, 0.5).any() for r in runs)
    # ... and it is tight: per joint, 0.1 % lower trips on some run after the warm-up
    for j in range(3):
        lower = thr.copy()
        lower[j] *= 0.999
        assert any(metrics.threshold_trips(r, lower, t, 0.5)[:, j].any() for r in runs)
    # the warm-up is excluded from tuning: a huge start-up value does not raise the threshold
    runs[0][10, 1] = 50.0
    assert metrics.zero_fa_threshold(metrics.peak_after(t, r, 0.5) for r in runs)[1] == thr[1]


def test_peak_after_respects_start_and_stop() -> None:
    t = _t(10)
    x = np.arange(10, dtype=float)[:, None]
    assert metrics.peak_after(t, x, 0.003, stop=6)[0] == 5.0
    assert metrics.peak_after(t, x, 1.0)[0] == 0.0  # nothing in range


def test_false_alarm_events_rearm() -> None:
    t = _t(5000)
    trips = np.zeros(5000, dtype=bool)
    trips[1000:1100] = True  # one event (a persistent trip is one stop)
    trips[1400] = True  # within 0.5 s of the last trip: same event
    trips[2500] = True  # 1.1 s later: a second event
    trips[200] = True  # before t_from
    assert metrics.false_alarm_events(t, trips, 0.5) == pytest.approx([1.0, 2.5])


def test_summary_and_reduction() -> None:
    s = metrics.summary([0.010, None, 0.030, 0.020], scale=1000.0)
    assert (s["n"], s["detected"], s["missed"]) == (4, 3, 1)
    assert (s["median"], s["min"], s["max"]) == (20.0, 10.0, 30.0)
    none = metrics.summary([None, None])
    assert none["median"] is None and none["missed"] == 2
    assert metrics.reduction_pct(0.100, 0.025) == pytest.approx(75.0)
    assert metrics.reduction_pct(0.020, 0.030) == pytest.approx(-50.0)  # adaptive slower
    assert metrics.reduction_pct(None, 0.01) is None


def test_stop_delay_matches_the_simulator() -> None:
    """The benchmark's open-loop detection time equals SimResult.detection_time of the run
    stopped at that sample (same definition, checked on the real simulator)."""
    pytest.importorskip("mujoco")
    from vcs_edge.sim import Simulation

    # the box in the first cycle, so the contact comes at ~0.9 s; 100 Hz keeps this cheap
    sim = Simulation.from_scenario("paper-left-right-eos", rate_hz=100.0, collision_cycle=0)
    ts = []
    stop_at = None
    for k in range(130):
        ts.append(sim.step().t)
        if stop_at is None and sim.result.first_contact_sample is not None:
            stop_at = k + 2
        if k == stop_at:
            sim.request_stop("test")
    res = sim.result
    assert stop_at is not None and res.first_contact_t is not None
    expected = metrics.stop_delay(np.array(ts), stop_at, 0.01, res.first_contact_t)
    assert res.detection_time == pytest.approx(expected, abs=1e-12)
    trips = np.zeros((len(ts), 6), dtype=bool)
    trips[stop_at, 0] = True
    d = metrics.detect(
        np.array(ts),
        trips,
        res.first_contact_t,
        res.first_contact_sample or 0,
        period=0.01,
        window_s=0.5,
        axes_window_s=0.1,
        warmup_s=0.5,
    )
    assert d.detection_time == pytest.approx(res.detection_time, abs=1e-12)
