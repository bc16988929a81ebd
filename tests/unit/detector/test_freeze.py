"""The freeze after a trip (D7): the collision is not learned, the freeze is bounded.

A single steady joint (I_DM constant, so the FSM stays STEADY and the test is active) with a
baseline residue of 0.2 A; a "collision" adds a 20 ms ramp to 3 A held for 0.3 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.unit.detector.helpers import erlang_inverse
from vcs_edge.detector import LEVEL_ONLY, Detector, DetectorParams
from vcs_edge.detector.filters import section_omega

# The freeze of the level test (the paper's statistic R); the change test shares the freeze.
DEFAULT = LEVEL_ONLY
FS = 500.0
BASE = 0.2


def contact(t: np.ndarray, t0: float, peak: float = 3.0, ramp: float = 0.02, hold: float = 0.3):
    x = t - t0
    return peak * (np.clip(x / ramp, 0, 1) - np.clip((x - hold) / ramp, 0, 1))


def run(params: DetectorParams, extra: np.ndarray, t: np.ndarray):
    det = Detector(1, params)
    res = det.run_batch(t, (1.0 + BASE + extra)[:, None], np.full((len(t), 1), 1.0))
    return det, res


def test_collision_is_not_learned_by_merr_nor_coll_ident() -> None:
    t = np.arange(0.0, 3.6, 1 / FS)
    det_c, with_c = run(DEFAULT, contact(t, 2.0), t)
    det_t, twin = run(DEFAULT, np.zeros_like(t), t)
    trips = np.flatnonzero(with_c.collision[:, 0])
    assert len(trips) and 2.0 <= t[trips[0]] < 2.05 and t[trips[-1]] < 2.4
    assert not twin.collision.any()
    after = t >= 2.0
    # m̂err never sees the collision: it stays with the twin's (a few samples fewer averaged)
    assert np.max(np.abs(with_c.m_err[after, 0] - twin.m_err[after, 0])) < 0.01
    assert with_c.m_err[after, 0].max() < BASE + 0.01
    # Coll_ident (the bias block) does not learn it either
    b_c, b_t = det_c._joints[0].level.bias, det_t._joints[0].level.bias
    assert b_c.pending == pytest.approx(b_t.pending, abs=0.01)
    assert b_c.committed == pytest.approx(b_t.committed, abs=0.01)
    # noise statistic: not inflated by the episode
    assert det_c._joints[0].monitor.sigma == pytest.approx(det_t._joints[0].monitor.sigma, 0.1)


def test_without_the_freeze_the_collision_is_learned() -> None:
    """The contrast that shows the test above can fail: with D7 off, m̂err and Coll_ident take
    the collision in."""
    t = np.arange(0.0, 3.6, 1 / FS)
    p = DEFAULT.with_overrides(freeze_hold_s=0.0, freeze_max_s=0.0)
    det, res = run(p, contact(t, 2.0), t)
    assert res.m_err[t >= 2.5, 0].max() > 0.5
    assert det._joints[0].level.bias.committed > 0.5


def test_second_collision_is_still_detected() -> None:
    t = np.arange(0.0, 5.0, 1 / FS)
    _, res = run(DEFAULT, contact(t, 2.0) + contact(t, 4.0), t)
    trip_t = t[res.collision[:, 0]]
    assert np.any((trip_t >= 2.0) & (trip_t < 2.05))
    assert np.any((trip_t >= 4.0) & (trip_t < 4.05))


@pytest.mark.parametrize("fs", [200.0, 1000.0])
def test_persistent_residue_step_stops_tripping_within_the_bound(fs: float) -> None:
    """No lock-up. Bound, after the first trip t1:

    * the freeze ends at the first trip at or after t1 + freeze_max_s (the joint then learns
      again until its trips stop);
    * the m̂err block gets the residue estimator_delay_s later;
    * the joint is STEADY, so eq. 7 averages the running maximum, now the step level K; within
      steady_window_s the interval restarts (D4), and from then on ERR_ss ≥ K·N/(N + 1) after N
      samples, which exceeds K/α − Coll_bias as soon as N ≥ 1/(α − 1) = 20 samples ≤ Ts·fs;
    * the next sampling instant of eq. 8 is at most Ts after the restart.

    So the trips stop by t1 + freeze_max_s + estimator_delay_s + steady_window_s + ts_s + 2/fs.
    """
    p = DEFAULT
    t = np.arange(0.0, 9.0, 1 / fs)
    k_level = 3.15
    _, res = run(p, np.where(t >= 2.0, k_level - BASE, 0.0), t)
    trips = t[res.collision[:, 0]]
    t1 = trips[0]
    bound = t1 + p.freeze_max_s + p.estimator_delay_s + p.steady_window_s + p.ts_s + 2 / fs
    assert trips[-1] <= bound
    assert not res.collision[t > bound, 0].any()
    # the freeze did last freeze_max_s: m̂err learned nothing before t1 + freeze_max_s + delay
    quiet = t < t1 + p.freeze_max_s + p.estimator_delay_s
    assert res.m_err[quiet, 0].max() <= BASE + 1e-9
    # and it absorbed the step afterwards
    assert res.m_err[-1, 0] == pytest.approx(k_level, rel=0.01)


def test_step_on_a_steady_joint_trips_within_the_filter_bound() -> None:
    """The residue reaches 1/k of a step of k·S_coll at the Erlang time (see test_filters);
    S_coll does not move before that as long as it is shorter than estimator_delay_s."""
    p = DEFAULT
    t = np.arange(0.0, 3.0, 1 / FS)
    s_coll = p.alpha * (BASE + 1.0)  # m̂err ≤ BASE (it averages maxima of |R| = BASE)
    k = 2.0
    step = np.where(t >= 2.0, k * s_coll - BASE, 0.0)
    _, res = run(p, step, t)
    assert res.s_coll[t < 2.0, 0].max() <= s_coll + 1e-12
    w = section_omega(p.filter_cutoff_hz, p.filter_order)
    bound = erlang_inverse(1 / k, p.filter_order) / w + 1 / FS
    assert bound < p.estimator_delay_s
    trips = t[res.collision[:, 0]]
    assert trips[0] >= 2.0
    assert trips[0] - 2.0 <= bound + 1e-9
