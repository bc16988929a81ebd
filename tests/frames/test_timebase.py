"""The time base: frame stamps that step, freeze or bunch never reach the detector (issue 15,
item 1). Each rule of :mod:`vcs_edge.frames.timebase` has a test; Hypothesis checks the two
invariants: placed times always increase, and clean stamps pass bit for bit."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vcs_edge.frames.timebase import BOOTSTRAP, TimeAnomaly, TimeBase

P = 0.001
T0 = 1.8e9  # a CLOCK_REALTIME stamp of 2027


def regular(tb: TimeBase, n: int, t0: float = T0, period: float = P) -> list[float]:
    return [tb.place(t0 + k * period, None if k == 0 else 1) for k in range(n)]


@given(
    period=st.floats(1e-4, 0.05),
    t0=st.floats(0.0, 2e9),
    n=st.integers(2, 200),
    skips=st.lists(st.integers(1, 3), min_size=200, max_size=200),
)
def test_clean_stamps_pass_bit_for_bit(period, t0, n, skips):
    """Regular stamps (with lost cycles the pairer counted) are the placed times, exactly."""
    tb = TimeBase()
    k = 0
    for i in range(n):
        cycles = None if i == 0 else skips[i]
        k += 0 if i == 0 else skips[i]
        stamp = t0 + k * period
        assert tb.place(stamp, cycles) == stamp
    assert tb.total == 0


@given(
    stamps=st.lists(
        st.one_of(
            st.floats(-1e12, 1e12),  # far beyond any clock (a stamp of 1e308 has no successor)
            st.floats(-10.0, 10.0),
            st.sampled_from([math.nan, math.inf, -math.inf]),
        ),
        min_size=2,
        max_size=100,
    ),
    cycles=st.lists(st.one_of(st.none(), st.integers(0, 40)), min_size=100, max_size=100),
    rx=st.booleans(),
)
def test_placed_times_always_increase(stamps, cycles, rx):
    """Whatever the stamps (NaN, inf, backwards, equal), the placed times strictly increase
    once one was finite, and every overruled stamp is counted."""
    tb = TimeBase()
    placed = []
    for i, s in enumerate(stamps):
        t = tb.place(s, cycles[i], 0.001 * i if rx else None)
        if placed or math.isfinite(t):
            placed.append(t)
    assert all(math.isfinite(t) for t in placed)
    assert all(b > a for a, b in itertools.pairwise(placed))
    assert tb.total == sum(tb.anomalies.values())


def test_period_is_the_median_of_the_first_intervals():
    tb = TimeBase()
    stamps = [T0, T0 + 1e-5, T0 + 2e-5]  # a start-up burst of two intervals
    stamps += [stamps[-1] + k * P for k in range(1, BOOTSTRAP)]
    for i, s in enumerate(stamps):
        tb.place(s, None if i == 0 else 1)
    assert tb.period == pytest.approx(P, abs=1e-6)
    assert tb.total == 0  # nothing is overruled while the period is learned


def test_backward_step_costs_one_anomaly_then_stamps_flow_again():
    """An NTP step of -10 s (or -1000 s): one sample is placed one period on, the next ones
    follow their stamps' intervals."""
    for step in (-10.0, -1000.0):
        tb = TimeBase()
        placed = regular(tb, 50)
        stamps = [T0 + 50 * P + step + k * P for k in range(50)]
        placed += [tb.place(s, 1) for s in stamps]
        assert tb.anomalies == {TimeAnomaly.BACKWARD: 1}
        assert placed[50] == pytest.approx(placed[49] + P)
        gaps = [b - a for a, b in itertools.pairwise(placed)]
        assert gaps == pytest.approx([P] * 99, abs=1e-6)


def test_forward_step_within_a_counter_stream_is_irregular():
    """+10 s with the counter saying one cycle: the counter wins."""
    tb = TimeBase()
    placed = regular(tb, 50)
    t = tb.place(T0 + 50 * P + 10.0, 1)
    assert tb.anomalies == {TimeAnomaly.IRREGULAR: 1}
    assert t == pytest.approx(placed[-1] + P)
    assert tb.place(T0 + 51 * P + 10.0, 1) == pytest.approx(t + P)


def test_frozen_stamps_advance_by_the_counted_cycles():
    tb = TimeBase()
    placed = regular(tb, 20)
    frozen = placed[-1]
    for k in range(1, 11):
        cycles = 2 if k == 5 else 1  # a lost cycle while frozen
        placed.append(tb.place(frozen, cycles))
    assert tb.anomalies == {TimeAnomaly.FROZEN: 10}
    assert placed[-1] == pytest.approx(frozen + 11 * P)


def test_jitter_keeps_every_sample_and_the_control_period():
    """±2 ms of stamp jitter at 1 kHz: no sample is lost (the detector would have rejected 3
    of 4), the placed intervals stay within P · (1 ± 0.5) and average P."""
    import random

    rnd = random.Random(7)
    tb = TimeBase()
    placed = regular(tb, 20)
    for k in range(20, 1020):
        placed.append(tb.place(T0 + k * P + rnd.uniform(-0.002, 0.002), 1))
    gaps = [b - a for a, b in itertools.pairwise(placed[20:])]
    assert all(P / 2 - 1e-6 <= g <= 1.5 * P + 1e-6 for g in gaps)  # ulp at 1.8e9 s: 0.24 µs
    assert sum(gaps) / len(gaps) == pytest.approx(P, rel=0.01)
    assert tb.total > 0 and set(tb.anomalies) <= {TimeAnomaly.BACKWARD, TimeAnomaly.IRREGULAR}


def test_a_forward_step_across_a_resync_is_checked_against_the_receive_clock():
    """The pairer resyncs on a forward stamp step (it looks like a silence): the receive
    interval tells a step (overruled, placed at the receive interval) from a real silence
    (kept: the detector must see the gap)."""
    tb = TimeBase()
    rx = [k * P for k in range(50)]
    for k in range(50):
        tb.place(T0 + k * P, None if k == 0 else 1, rx[k])
    # a step of +10 s: 1 ms passed on the receive clock
    t = tb.place(T0 + 50 * P + 10.0, None, rx[-1] + P)
    assert tb.anomalies == {TimeAnomaly.STEP: 1}
    assert t == pytest.approx(T0 + 50 * P)
    # a real silence of 0.3 s, seen by both clocks (the receive loop 5 ms late)
    t2 = tb.place(T0 + 50 * P + 10.0 + 0.3, None, rx[-1] + P + 0.305)
    assert tb.total == 1
    assert t2 - t == pytest.approx(0.3)


def test_a_replay_keeps_a_forward_interval_across_a_resync():
    """Without a receive clock (a replay) a forward stamp interval across a resync is kept."""
    tb = TimeBase()
    regular(tb, 20)
    assert tb.place(T0 + 20 * P + 5.0, None) == T0 + 20 * P + 5.0
    assert tb.total == 0


def test_a_stamp_that_is_not_a_number_is_counted_and_placed_on():
    tb = TimeBase()
    placed = regular(tb, 20)
    t = tb.place(math.nan, 1)
    assert t == pytest.approx(placed[-1] + P) and tb.anomalies == {TimeAnomaly.BACKWARD: 1}
    # the offset was not touched, and the next stamp is compared over both cycles
    assert tb.place(T0 + 21 * P, 1) == T0 + 21 * P
    assert tb.total == 1
    assert math.isnan(TimeBase().place(math.nan, None))  # nothing to place a first NaN after


def test_summary_names_the_kinds():
    tb = TimeBase()
    assert tb.summary() == "none"
    regular(tb, 10)
    tb.place(T0, 1)
    tb.place(T0, 1)
    assert tb.summary() == "backward=1 frozen=1"


@pytest.mark.parametrize(
    "kw",
    [{"tolerance": 1.0}, {"tolerance": 0.0}, {"bootstrap": 0}, {"rx_tolerance_s": -1.0}],
)
def test_bad_parameters_are_refused(kw):
    with pytest.raises(ValueError, match="TimeBase needs"):
        TimeBase(**kw)
