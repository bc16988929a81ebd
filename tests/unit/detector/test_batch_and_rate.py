"""Streaming vs batch (bitwise) and sample-rate independence on the synthetic generator."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from tests.unit.detector.helpers import trip_events
from vcs_edge.detector import BatchResult, Detector, DetectorParams, Sample
from vcs_edge.synthetic import make_run


def stream_input(seed: int):
    """A synthetic run with everything the kernel handles: a request, cycle markers, a
    collision (trip and freeze), a gap, and bad samples (NaN, wrong time)."""
    run = make_run(rate_hz=250.0, duration_s=3.0, n_joints=3, seed=seed)
    t = run.t.copy()
    meas = run.measured.copy()
    model = run.feedforward.copy()
    meas[400:420, 1] += 4.0  # a contact
    meas[300, 0] = np.nan
    model[301, 2] = np.inf
    t[500:] += 0.2  # a gap
    t[600] = t[599]  # a repeated time stamp
    req = np.zeros(len(t), bool)
    req[[50, 60, 450]] = True
    cyc = np.zeros(len(t), bool)
    cyc[::100] = True  # a work cycle every 0.4 s
    return t, meas, model, req, cyc


def assert_same(a: BatchResult, b: BatchResult) -> None:
    for f in dataclasses.fields(BatchResult):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert x.dtype == y.dtype and x.shape == y.shape, f.name
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), f.name


@pytest.mark.parametrize("rows", ["lists", "arrays"])
def test_streaming_and_batch_are_bitwise_identical(rows: str) -> None:
    t, meas, model, req, cyc = stream_input(4)
    params = DetectorParams(learning_cycles=1)  # learning ends at the second marker
    batch = Detector(3, params).run_batch(t, meas, model, req, cyc)
    det = Detector(3, params)
    decisions = []
    for k in range(len(t)):
        i = meas[k].tolist() if rows == "lists" else meas[k]
        m = model[k].tolist() if rows == "lists" else model[k]
        decisions.append(det.step(Sample(float(t[k]), i, m, bool(req[k]), bool(cyc[k]))))
    stream = BatchResult.from_decisions(decisions, 3)
    assert_same(batch, stream)
    # the run did go through the interesting paths
    assert batch.rejected.sum() == 3
    assert batch.collision.any()
    assert batch.bias_generation[-1] >= 1
    assert det.counters.gaps == 1
    # BatchResult keeps every decision field
    d = decisions[410]
    assert tuple(stream.s_coll[410]) == d.s_coll and tuple(stream.m_err[410]) == d.m_err
    assert stream.sensitivity[410] == d.sensitivity.value
    assert [m.value for m in d.motion] == stream.motion[410].tolist()


def test_batch_shape_errors() -> None:
    det = Detector(2)
    with pytest.raises(ValueError, match="shape"):
        det.run_batch(np.arange(3.0), np.zeros((3, 3)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="shape"):
        det.run_batch(np.arange(3.0), np.zeros((3, 2)), np.zeros((2, 2)))


# --- rate independence --------------------------------------------------------------------------

SCENARIOS = {
    # (phase, main joint, peak A) per contact; the k-th contact is placed in cycle 4 + 2k
    "steady-3A+reversing-3A": (("steady", 0, 3.0), ("reversing", 1, 3.0)),
    "steady-1A": (("steady", 0, 1.0),),
}
DURATION = {"steady-3A+reversing-3A": 25.5, "steady-1A": 17.5}
RATES = (100.0, 1000.0)
TOL_S = 2 / min(RATES) + 0.010  # 2 sample periods of the slow rate + 10 ms


@functools.cache
def rate_result(name: str, rate: float):
    run = make_run(rate_hz=rate, duration_s=DURATION[name], n_joints=3, seed=3,
                   collisions=SCENARIOS[name])
    res = Detector(3).run_batch(run.t, run.measured, run.feedforward, None, run.cycle_start)
    return run, res


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_same_trip_decisions_at_100hz_and_1khz(name: str) -> None:
    events = {}
    onsets = {}
    for rate in RATES:
        run, res = rate_result(name, rate)
        valid = run.t >= 0.5  # after the warm-up
        events[rate] = trip_events(run.t[valid], res.collision[valid].any(axis=1))
        onsets[rate] = [c.t0 for c in run.collisions]
    # the same physical contacts at both rates
    assert onsets[100.0] == pytest.approx(onsets[1000.0], abs=1e-3)
    slow, fast = events[RATES[0]], events[RATES[1]]
    assert len(slow) == len(fast), (slow, fast)
    for a, b in zip(slow, fast, strict=True):
        assert abs(a - b) <= TOL_S
    for (_, _, peak), t0 in zip(SCENARIOS[name], onsets[1000.0], strict=True):
        if peak >= 3.0:  # three times Coll_bias0: both rates must see it
            assert [e for e in fast if t0 <= e < t0 + 0.5]
