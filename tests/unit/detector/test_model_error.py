"""m̂err, eqs. 7–11 (§3.1): hand-computed sequences on the block and through the Detector.

Time steps of 1/8 s and Ts = 1/4 s keep every instant exact in binary floating point.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.unit.detector.helpers import HAND, feed, make_estimator, merr_reference
from vcs_edge.detector import Detector, MotionState
from vcs_edge.detector.model_error import ModelErrorEstimator

DT = 0.125
TS = 0.25


def ingest_all(est: ModelErrorEstimator, seq: list[tuple[float, bool]], t0: float = 0.0):
    return [est.ingest(t0 + k * DT, a, s) for k, (a, s) in enumerate(seq)]


# --- steady state, eqs. 7–8 -------------------------------------------------------------------


def test_eq7_eq8_steady_average_seeded_sampled_and_held() -> None:
    est = make_estimator(TS, 0.5)
    # Two unsteady samples, then the steady interval starts at t_ss = 0.25 with |R(t_ss)| = 0.6
    # (the last residue before the transition).
    seq = [(0.4, False), (0.6, False)]
    steady = [0.5, 0.9, 0.3, 0.2, 1.1, 0.1, 0.1]
    out = ingest_all(est, seq + [(a, True) for a in steady])
    # err_ss (running max):      0.5 0.9 0.9 0.9 1.1 1.1 1.1
    # Σ err_ss + seed:           1.1 2.0 2.9 3.8 4.9 6.0 7.1   (seed 0.6)
    # instants t_ss + k·Ts:   t = 0.5, 0.75, 1.0 → ERR_ss = 2.9/4, 4.9/6, 7.1/8; held between.
    expected = [0.6, 0.6, 2.9 / 4, 2.9 / 4, 4.9 / 6, 4.9 / 6, 7.1 / 8]
    assert out[2:] == pytest.approx(expected, rel=1e-12)


def test_eq8_value_changes_only_at_sampling_instants() -> None:
    est = make_estimator(TS, 0.5)
    rng = np.random.default_rng(3)
    dt = 1.0 / 128  # Ts = 32 samples, exact in binary
    r = rng.uniform(0, 2, 320)
    values = [est.ingest(k * dt, float(a), True) for k, a in enumerate(r)]
    changes = [k for k in range(1, 320) if values[k] != values[k - 1]]
    # t_ss = 0 at the first sample; the instants are Ts, 2·Ts, ... (k = 32, 64, ...).
    assert changes
    assert set(changes) <= set(range(32, 320, 32))
    # At each instant the value is eq. 7 of everything so far (seed 0), held until the next.
    running_max = np.maximum.accumulate(r)
    for k in range(32, 320, 32):
        assert values[k] == pytest.approx(running_max[: k + 1].sum() / (k + 2), rel=1e-12)
        assert values[k : k + 32] == [values[k]] * len(values[k : k + 32])


def test_first_steady_interval_is_seeded_with_zero_at_start() -> None:
    est = make_estimator(TS, 0.5)
    out = ingest_all(est, [(2.0, True), (1.0, True), (1.0, True)])
    # seed 0 (no residue before the start); sum 2, 4, 6 → held 0 until t = 0.25: 6/4.
    assert out == pytest.approx([0.0, 0.0, 1.5])


def test_steady_window_restart_seeds_with_its_own_value() -> None:
    """D4: after window_s in one steady interval, eq. 7 restarts from its current value."""
    est = make_estimator(TS, 0.5, window_s=0.5)
    seq = [(a, True) for a in (2.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.5)]
    out = ingest_all(est, seq)
    # t=0..0.375: sums 2,4,6,8 (seed 0), instant 0.25 → 6/4.
    # t=0.5: 0.5 − 0 ≥ window → restart, seed = 8/5 = 1.6, max restarts: sum 1.6+0.5 = 2.1.
    # t=0.75: sum 3.1, n=3 → 3.1/4. t=1.0: restart, seed 3.6/5, held.
    expected = [0.0, 0.0, 1.5, 1.5, 1.6, 1.6, 3.1 / 4, 3.1 / 4, 3.6 / 5]
    assert out == pytest.approx(expected, rel=1e-12)
    # Without the restart the old maximum 2.0 dominates for ever.
    lit = make_estimator(TS, 0.5)
    out_lit = ingest_all(lit, seq + [(0.5, True)] * 40)
    assert out_lit[-1] > 1.9


# --- unsteady states, eqs. 9–11 ----------------------------------------------------------------


def unsteady_hand(delta: float) -> list[float]:
    """|R| = 1, 3, 2, 4 by hand: err_us = 1, 3, 3, 4; ERR_us = 1, 2, 7/3, 11/4."""
    sq2 = 0.0 + 1.0  # (2 − 3)²
    sq3 = sq2 + (7 / 3 - 3) ** 2
    sq4 = sq3 + (11 / 4 - 4) ** 2
    est = [1.0, 2.0 + 3 * math.sqrt(sq2 / 2), 7 / 3 + 3 * math.sqrt(sq3 / 3),
           11 / 4 + 3 * math.sqrt(sq4 / 4)]
    err = [1.0, 3.0, 3.0, 4.0]
    return [delta * e + (1 - delta) * m for e, m in zip(est, err, strict=True)]


@pytest.mark.parametrize("delta", [0.0, 0.25, 0.5, 1.0])
def test_eq9_to_11_running_max_mean_3sigma_and_mix(delta: float) -> None:
    est = make_estimator(TS, delta)
    out = ingest_all(est, [(1.0, False), (3.0, False), (2.0, False), (4.0, False)])
    assert out == pytest.approx(unsteady_hand(delta), rel=1e-12)


def test_eq10_eq11_run_over_the_last_buffer_s_of_the_unsteady_interval() -> None:
    """The paper's "predefined number of residue samples, saved in a buffer": with a buffer of
    0.25 s at dt = 1/8 s the buffer holds the samples with τ in (t − 0.25, t]; err_us is still
    the running maximum of the whole interval."""
    delta = 0.5
    est = make_estimator(TS, delta, buffer_s=0.25)
    out = ingest_all(est, [(a, False) for a in (1.0, 3.0, 2.0, 4.0, 1.0)])
    # k | err_us | buffer (err_us, ERR_us at τ)    | ERR_us | Σ(ERR_us(τ) − err_us(τ))² / n
    # 0 |   1    | (1, 1)                          | 1      | 0
    # 1 |   3    | (1, 1) (3, 2)                   | 2      | (0 + 1) / 2
    # 2 |   3    | (3, 2) (3, 3)                   | 3      | (1 + 0) / 2
    # 3 |   4    | (3, 3) (4, 3.5)                 | 3.5    | (0 + 0.25) / 2
    # 4 |   4    | (4, 3.5) (4, 4)                 | 4      | (0.25 + 0) / 2
    est_err = [1.0, 2 + 3 * math.sqrt(0.5), 3 + 3 * math.sqrt(0.5), 3.5 + 3 * math.sqrt(0.125),
               4 + 3 * math.sqrt(0.125)]
    err = [1.0, 3.0, 3.0, 4.0, 4.0]
    expected = [delta * e + (1 - delta) * m for e, m in zip(est_err, err, strict=True)]
    assert out == pytest.approx(expected, rel=1e-12)


def test_each_unsteady_interval_restarts_its_statistics() -> None:
    est = make_estimator(TS, 0.5)
    ingest_all(est, [(5.0, False), (5.0, False), (0.1, True), (0.1, True)])
    out = est.ingest(4 * DT, 0.2, False)
    assert out == pytest.approx(0.2)  # not 5.0: err_us starts again at the unsteady entry


def test_steady_entry_after_unsteady_is_seeded_with_last_unsteady_residue() -> None:
    est = make_estimator(TS, 0.5)
    out = ingest_all(est, [(0.3, False), (0.7, False), (0.2, True)])
    assert out[2] == 0.7


# --- through the Detector ------------------------------------------------------------------------


def test_steady_sequence_through_detector() -> None:
    """I_DM constant → STEADY; with HAND params R = I − I_DM reaches m̂err undelayed."""
    det = Detector(2, HAND)
    r = [2.0, 1.0, 1.0, 1.0, 3.0, 0.5]
    t = [k * DT for k in range(len(r))]
    dec = feed(det, t, [[5.0 + a, -1.0 - a] for a in r], [[5.0, -1.0]] * len(r))
    assert all(m is MotionState.STEADY for d in dec for m in d.motion)
    # seed 0; Σ max = 2,4,6,8,11,14; instants 0.25 → 6/4, 0.5 → 11/6
    expected = [0.0, 0.0, 1.5, 1.5, 11 / 6, 11 / 6]
    for j in range(2):
        assert [d.m_err[j] for d in dec] == pytest.approx(expected, rel=1e-12)
        assert [abs(d.residue[j]) for d in dec] == pytest.approx(r, rel=1e-12)


def test_unsteady_sequence_through_detector() -> None:
    """I_DM a 10 A/s ramp → unsteady after the filter's derivative has risen; eqs. 9–11 then
    run on the raw residue from the first unsteady sample."""
    dt = 1.0 / 1024
    pattern = [1.0, 3.0, 2.0, 4.0, 0.5, 0.5, 6.0, 1.0]
    n = 64
    t = [k * dt for k in range(n)]
    r = [pattern[k % len(pattern)] for k in range(n)]
    model = [[10.0 * tk] for tk in t]
    dec = feed(Detector(1, HAND), t, [[m[0] + a] for m, a in zip(model, r, strict=True)], model)
    steady = [d.motion[0] is MotionState.STEADY for d in dec]
    k_u = steady.index(False)
    assert k_u <= 8 and not any(steady[k_u:])
    # the unsteady interval starts at k_u: hand formulas on r[k_u:]
    err, means, sq = 0.0, [], 0.0
    for k in range(k_u, n):
        i = k - k_u + 1
        err = max(err, r[k])
        total = (means[-1] * (i - 1) if means else 0.0) + err
        means.append(total / i)
        sq += (means[-1] - err) ** 2
        expected = 0.5 * (means[-1] + 3 * math.sqrt(sq / i)) + 0.5 * err
        assert dec[k].m_err[0] == pytest.approx(expected, rel=1e-9), k


def test_estimator_follows_steady_unsteady_phases_through_detector() -> None:
    """A ramp–hold–ramp I_DM: m̂err equals eqs. 7–11 applied to the Detector's own
    (t, |R|, STEADY) sequence."""
    dt = 1.0 / 256
    t = np.arange(0, 3.0, dt)
    idm = np.interp(t, [0, 0.5, 1.0, 2.0, 2.4, 3.0], [0, 0, 5.0, 5.0, 1.0, 1.0])
    rng = np.random.default_rng(7)
    r = 0.2 + 0.1 * np.sin(9 * t) + rng.uniform(-0.05, 0.05, len(t))
    p = HAND.with_overrides(ts_s=0.125, delta=0.3)
    dec = feed(Detector(1, p), t, (idm + r)[:, None], idm[:, None])
    kinds = {d.motion[0] is MotionState.STEADY for d in dec}
    assert kinds == {True, False}
    samples = [(d.t, abs(d.residue[0]), d.motion[0] is MotionState.STEADY) for d in dec]
    ref = merr_reference(samples, 0.125, 0.3, p.unsteady_buffer_s)
    assert [d.m_err[0] for d in dec] == pytest.approx(ref, rel=1e-9, abs=1e-12)


def test_estimator_sees_the_residue_delayed_by_estimator_delay() -> None:
    """D1: with delay d, m̂err(t) is the undelayed m̂err of the last sample at or before t − d."""
    dt = 1.0 / 1024
    lag = 5
    t = [k * dt for k in range(400)]
    rng = np.random.default_rng(1)
    r = rng.uniform(0.0, 0.5, len(t))
    meas = [[0.3 + a] for a in r]
    model = [[0.3]] * len(t)
    undelayed = feed(Detector(1, HAND), t, meas, model)
    delayed = feed(Detector(1, HAND.with_overrides(estimator_delay_s=lag * dt)), t, meas, model)
    assert all(d.m_err[0] == 0.0 for d in delayed[:lag])
    for k in range(lag, len(t)):
        assert delayed[k].m_err[0] == undelayed[k - lag].m_err[0]
