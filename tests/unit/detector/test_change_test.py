"""The change test, the level test once learned (D16) and the learning margin (D17).

Each test builds a signal whose outcome follows from the rule by hand: the raw residue
(``residue_filtered=False``) and no estimator delay where the numbers must be exact.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.unit.detector.helpers import feed
from vcs_edge.detector import DEFAULT, Detector, LevelTest, MotionState
from vcs_edge.detector.sensitivity import BiasEstimator

FS = 500.0
RAW = DEFAULT.with_overrides(
    residue_filtered=False, change_cutoff_hz=None, warmup_s=0.0, max_gap_s=1.0
)


def steady_run(params, residue: np.ndarray, t: np.ndarray, request_at: float | None = None):
    """One steady joint (I_DM = 2 A, constant), I = I_DM + residue."""
    model = np.full((len(t), 1), 2.0)
    req = None if request_at is None else [abs(tk - request_at) < 0.5 / FS for tk in t]
    det = Detector(1, params)
    return det, feed(det, t, model + residue[:, None], model, req)


def test_change_is_r_minus_r_at_least_change_s_earlier() -> None:
    """d.change = R(t) − R(t_ref), t_ref the newest tested sample at or before t − change_s."""
    t = np.arange(0.0, 1.0, 1 / FS)
    r = 0.3 * np.sin(7.0 * t)
    _, dec = steady_run(RAW, r, t)
    lag = round(RAW.residue_change_s * FS)
    for k in range(lag + 1, len(t)):
        assert dec[k].change[0] == pytest.approx(r[k] - r[k - lag], abs=1e-12)
        assert dec[k].residue[0] == pytest.approx(r[k], abs=1e-12)


def test_a_residue_step_trips_the_change_test_before_any_learning() -> None:
    """Basic mode: a 2 A step beats the change test's α·(m̂err + Coll_bias0) = 1.05·(0 + 1) at
    once (and the level test's too); the ratio is the larger of both."""
    t = np.arange(0.0, 2.0, 1 / FS)
    r = np.where(t >= 1.0, 2.0, 0.0)
    _, dec = steady_run(RAW, r, t)
    trips = [d.t for d in dec if d.collision[0]]
    assert trips and trips[0] == pytest.approx(1.0, abs=1.5 / FS)
    first = next(d for d in dec if d.collision[0])
    assert abs(first.change[0]) > first.s_change[0] and abs(first.residue[0]) > first.s_coll[0]
    assert first.ratio[0] == pytest.approx(abs(first.change[0]) / first.s_change[0])


def test_a_slow_residue_ramp_is_stopped_by_the_level_test_once_learned() -> None:
    """A ramp of 0.4 A/s changes R by 0.03 A per change window: the change test never trips,
    and in basic mode m̂err follows the ramp (the paper's basic mode is blind to it). After a
    learning over a quiet 2 s, with Coll_ident ≈ 0, the level test stops the ramp once R passes
    α·(m̂err + floor) (m̂err lags 60 ms)."""
    t = np.arange(0.0, 12.0, 1 / FS)
    ramp = np.clip(t - 6.0, 0.0, None) * 0.4
    p = RAW.with_overrides(learning_time_s=2.0)
    _, basic = steady_run(p, ramp, t)
    assert not any(d.collision[0] for d in basic)
    assert all(abs(d.change[0]) < d.s_change[0] for d in basic)
    _, adaptive = steady_run(p, ramp, t, request_at=0.5)
    assert adaptive[-1].bias_generation == 1
    trips = [d for d in adaptive if d.collision[0]]
    assert trips and 6.0 < trips[0].t < 8.0
    assert abs(trips[0].residue[0]) > trips[0].s_coll[0]
    assert abs(trips[0].change[0]) < trips[0].s_change[0]


def test_level_test_learned_waits_for_a_learned_bias() -> None:
    """A rise of R by 2.5 A over 0.4 s changes it by 0.47 A per change window, under the change
    test's 1.05 A: the level test (always, the default) trips, as m̂err, averaged over the
    steady interval (eq. 7), lags the rise; with level_test: learned nothing trips before a
    learning."""
    t = np.arange(0.0, 4.0, 1 / FS)
    rise = np.clip((t - 2.0) / 0.4, 0.0, 1.0) * 2.5
    _, learned = steady_run(RAW.with_overrides(level_test=LevelTest.LEARNED), rise, t)
    assert not any(d.collision[0] for d in learned)
    _, always = steady_run(RAW, rise, t)
    trips = [d for d in always if d.collision[0]]
    assert trips and 2.0 < trips[0].t < 2.45
    assert abs(trips[0].change[0]) < trips[0].s_change[0]


def test_the_learning_run_does_not_stop_on_what_it_learns() -> None:
    """D6 during a learning: the same 2.5 A rise during a learning raises the pending
    Coll_ident with it (eq. 13), and the level test's bias stays at margin × pending: no stop.
    The change test keeps Coll_bias0 during the learning: a fast step still stops the robot."""
    t = np.arange(0.0, 4.0, 1 / FS)
    rise = np.clip((t - 2.0) / 0.4, 0.0, 1.0) * 2.5
    p = RAW.with_overrides(learning_time_s=3.0)
    _, dec = steady_run(p, rise, t, request_at=0.5)
    assert all(d.sensitivity.name == "LEARNING" for d in dec if 2.0 <= d.t < 3.4)
    assert not any(d.collision[0] for d in dec)
    step = np.where(t >= 2.0, 2.0, 0.0)
    _, dec = steady_run(p, step, t, request_at=0.5)
    trips = [d for d in dec if d.collision[0]]
    assert trips and trips[0].t == pytest.approx(2.0, abs=1.5 / FS)
    assert abs(trips[0].change[0]) > trips[0].s_change[0]


def test_the_change_reference_holds_while_moving() -> None:
    """While both currents ramp together (MOVING, untested), R grows by 0.2 A/s·... ; the change
    test's reference stays on the last tested sample, so when the test resumes in STEADY the
    whole change made while untested is seen, not only its last change_s."""
    t = np.arange(0.0, 2.5, 1 / FS)
    ramp = np.clip(t - 0.8, 0.0, 0.7) * 10.0  # I_DM ramps 10 A/s from 0.8 to 1.5 s
    model = 2.0 + ramp
    measured = 2.0 + 1.25 * ramp  # I follows with a 25 % excess: synchronous (D3), R grows
    p = RAW.with_overrides(coll_bias0_a=5.0)
    dec = feed(Detector(1, p), t, measured[:, None], model[:, None])
    moving = [d for d in dec if d.motion[0] is MotionState.MOVING]
    assert moving and all(not d.collision[0] for d in moving)
    resumed = next(d for d in dec if d.t > moving[-1].t)
    # the change test's statistic covers the whole untested growth of R (0.25·7 A = 1.75 A)
    assert resumed.change[0] == pytest.approx(1.75, abs=0.1)
    assert resumed.residue[0] == pytest.approx(1.75, abs=1e-9)


def test_learning_margin_scales_the_applied_bias() -> None:
    """D17: the set service applies margin·Coll_ident^(0) (eq. 15), and a later commit makes
    eq. 14 tend to margin·Coll_ident^(k) (eq. 16)."""
    b = BiasEstimator(1.0, tau_a_s=10.0, confirm_s=0.0, margin=1.25)
    b.service_init()
    b.update(0.0, 0.01, abs_r=0.4, m_err=0.0, learn=True)  # eq. 13: Coll_ident = 0.4
    b.update(0.01, 0.01, abs_r=0.0, m_err=0.0, learn=True)  # committed
    b.service_set()
    b.service_adapt()
    assert b.committed == pytest.approx(0.4) and b.coll_bias == pytest.approx(0.5)
    b.update(0.02, 0.01, abs_r=0.8, m_err=0.0, learn=True)  # a new Coll_ident^(1) = 0.8
    b.update(0.03, 0.01, abs_r=0.0, m_err=0.0, learn=True)
    assert b.target == pytest.approx(1.0)  # margin·0.8
    for k in range(10_000):
        b.update(0.04 + k * 0.01, 0.01, abs_r=0.0, m_err=0.0, learn=True)
    assert b.coll_bias == pytest.approx(1.0, abs=1e-3)


def test_learning_margin_one_is_the_paper() -> None:
    b = BiasEstimator(1.0, tau_a_s=10.0, confirm_s=0.0)
    b.service_init()
    b.update(0.0, 0.01, abs_r=0.4, m_err=0.0, learn=True)
    b.update(0.01, 0.01, abs_r=0.0, m_err=0.0, learn=True)
    b.service_set()
    assert b.coll_bias == pytest.approx(0.4)  # eq. 15 as written
