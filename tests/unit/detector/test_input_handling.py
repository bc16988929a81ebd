"""Bad samples, gaps and restarts (D11)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.unit.detector.helpers import feed
from vcs_edge.detector import Detector, DetectorParams, Sample, SensitivityState

N = 3
FS = 500.0


def signal(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    model = np.column_stack([np.sin(2 * np.pi * 0.7 * t + j) * (j + 1) for j in range(N)])
    meas = model + 0.3 + rng.normal(0, 0.05, (n, N))
    meas[int(0.8 * FS):int(0.85 * FS), 1] += 3.0  # something that trips, to exercise the freeze
    return t, meas, model


# kind → (t_last_good, t, measured, model) → the bad sample's (t, measured, model)
BAD = {
    "nan measured": lambda tl, t, i, m: (t, [*i[:-1], math.nan], m),
    "inf measured": lambda tl, t, i, m: (t, [math.inf, *i[1:]], m),
    "-inf model": lambda tl, t, i, m: (t, i, [-math.inf, *m[1:]]),
    "nan model": lambda tl, t, i, m: (t, i, [*m[:-1], math.nan]),
    "short measured": lambda tl, t, i, m: (t, i[:-1], m),
    "long measured": lambda tl, t, i, m: (t, [*i, 0.0], m),
    "short model": lambda tl, t, i, m: (t, i, m[:-1]),
    "nan time": lambda tl, t, i, m: (math.nan, i, m),
    "inf time": lambda tl, t, i, m: (math.inf, i, m),
    "repeated time": lambda tl, t, i, m: (tl, i, m),
    "time going back": lambda tl, t, i, m: (tl - 0.5, i, m),
}
CASES = [(kind, at) for kind in BAD for at in (0, 395, 420)
         if not (at == 0 and "time" in kind and kind not in ("nan time", "inf time"))]


@pytest.mark.parametrize(("kind", "at"), CASES)  # at: first sample, before a trip, while frozen
def test_bad_sample_is_rejected_and_leaves_no_trace(kind: str, at: int) -> None:
    t, meas, model = signal(700)
    twin = Detector(N, DetectorParams(learning_time_s=0.3))
    det = Detector(N, DetectorParams(learning_time_s=0.3))
    req = [k == 100 for k in range(len(t))]
    for k in range(len(t)):
        good = Sample(float(t[k]), meas[k].tolist(), model[k].tolist(), req[k], k % 50 == 0)
        if k == at:
            t_last = float(t[k - 1]) if k else math.nan
            bt, bi, bm = BAD[kind](t_last, good.t, list(good.measured), list(good.feedforward))
            before = det.counters
            frozen_then = det._joints[1].frozen
            # the bad sample may also carry a request: it is dropped with the sample
            bad = det.step(Sample(bt, bi, bm, adapt_request=True, cycle_start=True))
            assert bad.rejected
            assert bad.collision == (False,) * N
            assert all(math.isnan(r) for r in bad.residue)
            after = det.counters
            assert after.rejected == before.rejected + 1
            assert after.samples == before.samples
            assert after.ignored_requests == before.ignored_requests
        a = det.step(good)
        b = twin.step(good)
        assert a == b, k
        assert not a.rejected
    assert det.counters.rejected == 1 and twin.counters.rejected == 0
    assert det.counters.samples == twin.counters.samples == len(t)
    assert det.export_state() == twin.export_state()
    assert frozen_then == (at == 420)  # the last case does hit a joint frozen after a trip


def test_rejected_decision_repeats_the_last_thresholds() -> None:
    t, meas, model = signal(50)
    det = Detector(N)
    dec = feed(det, t, meas, model)
    bad = det.step(Sample(float(t[-1]), meas[-1].tolist(), model[-1].tolist()))
    assert bad.rejected
    last = dec[-1]
    assert (bad.s_coll, bad.m_err, bad.coll_bias, bad.motion) == (
        last.s_coll, last.m_err, last.coll_bias, last.motion
    )
    first = Detector(N).step(Sample(0.0, [math.nan] * N, [0.0] * N))
    assert first.rejected and first.warming_up and all(math.isnan(s) for s in first.s_coll)


# --- gaps (D11) ---------------------------------------------------------------------------------


def learned_detector() -> tuple[Detector, float]:
    """A detector that has learned a sensitivity (set service applied) by t ≈ 1.5 s."""
    p = DetectorParams(learning_time_s=0.5)
    det = Detector(N, p)
    t, meas, model = signal(750)
    feed(det, t, meas, model, [k == 10 for k in range(len(t))])
    # then 0.7 s with I = I_DM: whatever Coll_ident is still pending gets committed (confirm_s)
    quiet = t[-1] + np.arange(1, 351) / FS
    feed(det, quiet, np.ones((350, N)), np.ones((350, N)))
    assert det.bias_generation == 1
    return det, float(quiet[-1])


def test_gap_restarts_the_chain_and_keeps_what_is_learned() -> None:
    det, t_last = learned_detector()
    learned = det.export_state()
    assert all(j.level.bias.pending == j.level.bias.committed for j in det._joints)
    t_gap = t_last + 0.25  # > max_gap_s = 0.1
    n = 400
    t = t_gap + np.arange(n) / FS
    model = np.full((n, N), 2.0)
    meas = model + np.where(np.arange(n)[:, None] < 100, 8.0, 0.1)  # a huge residue at first
    dec = feed(det, t[:1], meas[:1], model[:1])
    assert det.export_state() == learned  # the gap sample leaves the learned state untouched
    dec += feed(det, t[1:], meas[1:], model[1:])
    assert det.counters.gaps == 1
    # new warm-up: no test during warmup_s after the gap, whatever the residue
    warm = [d for d, tk in zip(dec, t, strict=True) if tk < t_gap + det.params.warmup_s]
    assert all(d.warming_up and not d.any_collision for d in warm)
    assert not dec[-1].warming_up
    # the filters restart on the new values: R = 8 A at once, no transient from the old ones
    assert dec[0].residue == pytest.approx((8.0,) * N)
    # the chain restarts: m̂err is rebuilt from scratch (0 until the delayed residue arrives)
    assert dec[0].m_err == (0.0,) * N
    # the learned sensitivity survives
    assert dec[0].bias_generation == 1
    assert dec[0].sensitivity is SensitivityState.IDLE
    assert det.export_state().bias_generation == learned.bias_generation
    assert all(j.learned and j.adapting for j in det.export_state().joints)


def test_warm_up_runs_no_test_and_the_bias_block_does_not_learn() -> None:
    """D11 / Remark 2: during warm-up no trip and no Coll_ident update; m̂err does learn."""
    p = DetectorParams(learning_time_s=5.0)
    det = Detector(1, p)
    t = np.arange(0.0, 0.7, 1 / FS)
    big = np.where(t < 0.4, 4.0, 0.0)  # a 4 A residue during most of the warm-up
    dec = feed(det, t[t < 0.5], big[t < 0.5, None], np.zeros((int((t < 0.5).sum()), 1)),
               [k == 0 for k in range(len(t))])
    assert all(d.warming_up and not d.any_collision for d in dec)
    assert det._joints[0].level.bias.pending == 0.0  # init at t = 0, nothing learned since
    assert dec[-1].m_err[0] > 1.0  # the estimator settles during the warm-up
    dec = feed(det, t[t >= 0.5], big[t >= 0.5, None], np.zeros((int((t >= 0.5).sum()), 1)))
    assert not dec[0].warming_up


def test_interval_of_exactly_max_gap_is_not_a_gap() -> None:
    p = DetectorParams(max_gap_s=0.125, warmup_s=0.25)
    det = Detector(1, p)
    t = [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75 + 1e-9]
    dec = feed(det, t, [[0.0]] * len(t), [[0.0]] * len(t))
    assert det.counters.gaps == 1  # only the last interval is longer than 0.125
    assert [d.warming_up for d in dec] == [True, True, False, False, False, False, True]


def test_gap_during_learning_keeps_the_learning_running() -> None:
    p = DetectorParams(learning_time_s=1.0)
    det = Detector(1, p)
    t = np.concatenate([np.arange(0, 0.5, 1 / FS), 0.8 + np.arange(0, 1.0, 1 / FS)])
    dec = feed(det, t, np.full((len(t), 1), 0.2), np.zeros((len(t), 1)),
               [k == 0 for k in range(len(t))])
    assert det.counters.gaps == 1
    end = next(k for k, d in enumerate(dec) if d.sensitivity is SensitivityState.ADAPT)
    assert t[end] == pytest.approx(1.0, abs=1 / FS)  # 1 s after the request, gap included


def test_restart_starts_a_new_warm_up_without_counting_a_gap() -> None:
    det = Detector(1)
    feed(det, np.arange(0, 1, 1 / FS), np.zeros((500, 1)), np.zeros((500, 1)))
    det.restart()
    # after a restart even a time step back is accepted (a new chain)
    d = det.step(Sample(0.5, [9.0], [0.0]))
    assert not d.rejected and d.warming_up and not d.any_collision
    assert det.counters.gaps == 0


def test_huge_finite_inputs_do_not_blind_the_detector() -> None:
    det = Detector(1)
    for k in range(4):
        det.step(Sample(k * 0.002, [1e308 if k % 2 else -1e308], [0.0]))
    t = 0.008 + np.arange(1000) / FS
    dec = feed(det, t, np.where(t[:, None] > 1.5, 5.0, 0.0), np.zeros((1000, 1)))
    assert all(math.isfinite(d.residue[0]) for d in dec)
    assert any(d.any_collision for d in dec)  # a 5 A residue step, S_coll = 1.05 A
