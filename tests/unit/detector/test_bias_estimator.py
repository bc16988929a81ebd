"""The bias-estimation block and the adaptation law (§4, eqs. 12–16, D5, D6, Remark 3).

Block tests use BiasEstimator directly with hand sequences; the Detector tests use the HAND
parameters (raw residue, m̂err undelayed) so that m̂err, S_ident and Coll_ident are computable by
hand from eqs. 7–8 and 12–13.

On the discrete time variable of eq. 14: t_adapt is reset when a new Coll_ident^(k) is committed,
at some instant within the committing sample's interval. The expected values below are therefore
bracketed between eq. 14 at t_adapt = t − t_commit and at t_adapt = t − t_commit + dt; the points
checked are many dt apart, so the bracket still pins the exponential down.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.unit.detector.helpers import HAND, feed
from vcs_edge.detector import BiasGuard, Detector, SensitivityState
from vcs_edge.detector.sensitivity import BiasEstimator

DT = 0.125
TAU = 2.0
CONFIRM = 0.25


def eq14(c_k: float, coll0: float, t_adapt: float, tau: float = TAU) -> float:
    return c_k + math.exp(-t_adapt / tau) * (coll0 - c_k)


def assert_eq14(value: float, c_k: float, coll0: float, since_commit: float, dt: float) -> None:
    a = eq14(c_k, coll0, since_commit)
    b = eq14(c_k, coll0, since_commit + dt)
    lo, hi = min(a, b), max(a, b)
    assert lo - 1e-12 <= value <= hi + 1e-12, (value, lo, hi)


class Clock:
    """Feeds a BiasEstimator on a regular grid and remembers the time."""

    def __init__(self, bias: BiasEstimator) -> None:
        self.bias = bias
        self.k = 0

    @property
    def t(self) -> float:
        return self.k * DT

    def step(self, abs_r: float, m_err: float, learn: bool = True) -> float:
        s = self.bias.update(self.t, DT, abs_r, m_err, learn)
        self.k += 1
        return s


# --- block: eqs. 12–13 and the confirmation window (D5) ---------------------------------------


def test_eq12_eq13_virtual_collision_raises_coll_ident_to_residue_minus_merr() -> None:
    b = BiasEstimator(1.0, TAU, CONFIRM)
    c = Clock(b)
    assert c.step(0.7, 0.2) == pytest.approx(0.2)  # S_ident = m̂err + Coll_ident(0) = 0.2 + 0
    assert b.pending == pytest.approx(0.5)  # eq. 13: |R| − m̂err = 0.7 − 0.2
    assert c.step(0.6, 0.3) == pytest.approx(0.8)  # S_ident = 0.3 + 0.5; no trip (0.6 ≤ 0.8)
    assert b.pending == pytest.approx(0.5)
    assert c.step(1.0, 0.3) == pytest.approx(0.8)  # trip: 1.0 > 0.8
    assert b.pending == pytest.approx(0.7)
    # learn=False (warm-up, frozen joint): the same trip changes nothing
    assert c.step(5.0, 0.3, learn=False) == pytest.approx(1.0)
    assert b.pending == pytest.approx(0.7)
    # Remark 3: no request, so Coll_bias stays Coll_bias0 and t_adapt stays 0
    assert b.coll_bias == 1.0 and b.t_adapt == 0.0


def test_pending_coll_ident_is_committed_after_confirm_s() -> None:
    b = BiasEstimator(1.0, TAU, CONFIRM)
    c = Clock(b)
    c.step(0.7, 0.2)  # t = 0: pending 0.5
    c.step(0.0, 0.2)  # t = 0.125
    assert b.committed == 0.0
    c.step(0.0, 0.2)  # t = 0.25: 0.25 since the rise → committed
    assert b.committed == pytest.approx(0.5)


def test_each_new_rise_restarts_the_confirmation_window() -> None:
    b = BiasEstimator(1.0, TAU, CONFIRM)
    c = Clock(b)
    c.step(0.7, 0.2)  # t = 0: pending 0.5
    c.step(0.9, 0.2)  # t = 0.125: S_ident 0.7 < 0.9 → pending 0.7
    c.step(0.0, 0.2)  # t = 0.25: only 0.125 since the last rise
    assert b.committed == 0.0
    c.step(0.0, 0.2)  # t = 0.375
    assert b.committed == pytest.approx(0.7)


def test_rollback_discards_the_pending_coll_ident() -> None:
    b = BiasEstimator(1.0, TAU, CONFIRM)
    c = Clock(b)
    c.step(0.7, 0.2)
    c.step(0.0, 0.2)
    c.step(0.0, 0.2)  # committed 0.5
    c.step(1.5, 0.2)  # pending 1.3
    b.rollback()  # a main-test trip
    assert b.pending == pytest.approx(0.5)
    for _ in range(10):
        c.step(0.0, 0.2)
    assert b.committed == pytest.approx(0.5)
    # after a rollback S_ident is back to m̂err + committed
    assert c.step(0.0, 0.2) == pytest.approx(0.7)


def test_confirm_zero_is_the_papers_immediate_update() -> None:
    b = BiasEstimator(1.0, TAU, 0.0)
    c = Clock(b)
    c.step(0.7, 0.2)
    assert b.committed == pytest.approx(0.5)


# --- block: services and eqs. 14–16 ------------------------------------------------------------


def learned_block() -> tuple[BiasEstimator, Clock]:
    """init, a virtual collision giving Coll_ident^(0) = 0.7, then set and adapt."""
    b = BiasEstimator(1.0, TAU, CONFIRM)
    c = Clock(b)
    c.step(3.0, 0.2)  # a value before init, to be discarded
    b.service_init()
    assert (b.pending, b.committed, b.t_adapt, b.adapting) == (0.0, 0.0, 0.0, False)
    c.step(1.0, 0.3)  # S_ident = 0.3 → Coll_ident = 0.7
    for _ in range(3):
        c.step(0.0, 0.3)
    assert b.coll_bias == 1.0  # still Coll_bias0 during the learning
    b.service_set()
    b.service_adapt()
    return b, c


def test_set_applies_coll_ident0_and_adaptation_keeps_it_constant() -> None:
    b, c = learned_block()
    assert b.coll_bias == pytest.approx(0.7)  # eq. 15: Coll0 = Coll_ident^(0)
    assert b.coll0 == pytest.approx(0.7) and b.learned and b.adapting
    for _ in range(200):  # 25 s = 12.5 τa, no new Coll_ident
        c.step(0.5, 0.3)  # 0.5 < S_ident = 1.0
        assert b.coll_bias == pytest.approx(0.7, rel=1e-15)
    assert b.t_adapt == pytest.approx(200 * DT)  # t_adapt runs, eq. 14 just has Coll0 = C_0


def test_eq14_eq16_exponential_towards_each_new_coll_ident() -> None:
    b, c = learned_block()
    for _ in range(4):
        c.step(0.0, 0.3)
    c.step(2.0, 0.3)  # S_ident = 1.0 → pending Coll_ident^(1) = 1.7
    t_rise = c.t - DT
    while c.t < t_rise + CONFIRM:
        c.step(0.0, 0.3)
        assert b.coll_bias == pytest.approx(0.7)  # not committed yet
    # this sample commits (eq. 16: Coll0 = Coll_bias = 0.7, t_adapt = 0)
    t_commit = c.t
    c.step(0.0, 0.3)
    assert b.committed == pytest.approx(1.7) and b.coll0 == pytest.approx(0.7)
    values = {0: b.coll_bias}
    for m in range(1, 33):
        c.step(0.0, 0.3)
        values[m] = b.coll_bias
    for m in (0, 4, 8, 16, 32):  # t − t_commit = 0 … 4 s = 2 τa
        assert_eq14(values[m], 1.7, 0.7, m * DT, DT)
    assert values[32] == pytest.approx(1.7 - math.exp(-4.0 / TAU), abs=0.01)
    # a second Coll_ident^(2) half-way: Coll0 becomes the Coll_bias of that moment
    c.step(3.0, 0.3)  # S_ident = 0.3 + 1.7 = 2.0 → pending 2.7
    t_rise = c.t - DT
    while c.t < t_rise + CONFIRM:
        c.step(0.0, 0.3)
    mid = b.coll_bias  # the bias just before the commit (it kept rising meanwhile)
    t_commit = c.t
    c.step(0.0, 0.3)
    assert b.coll0 == pytest.approx(mid)
    assert b.target == pytest.approx(2.7)
    for _ in range(16):
        c.step(0.0, 0.3)
    assert_eq14(b.coll_bias, 2.7, mid, c.t - DT - t_commit, DT)


def test_set_applies_the_committed_value_and_the_pending_rise_commits_later() -> None:
    """service_set takes the committed Coll_ident; a rise still in its confirmation window is
    committed afterwards through eq. 16 (or rolled back by a trip), never applied unconfirmed."""
    b = BiasEstimator(1.0, TAU, CONFIRM)
    c = Clock(b)
    b.service_init()
    c.step(0.5, 0.2)  # pending 0.3
    c.step(0.0, 0.2)
    c.step(0.0, 0.2)  # committed 0.3
    c.step(1.2, 0.2)  # pending 1.0, not yet confirmed
    b.service_set()
    b.service_adapt()
    assert b.coll_bias == pytest.approx(0.3) and b.committed == pytest.approx(0.3)
    assert b.pending == pytest.approx(1.0)
    t_pending = c.t - DT
    while c.t - t_pending < CONFIRM:
        c.step(0.0, 0.2)
    c.step(0.0, 0.2)
    # eq. 16 fired at the commit: Coll0 = the bias then (0.3), target 1.0, t_adapt restarted
    assert b.committed == pytest.approx(1.0)
    assert b.coll0 == pytest.approx(0.3) and b.target == pytest.approx(1.0)
    assert 0.3 < b.coll_bias < 0.3 + (1.0 - 0.3) * (1 - math.exp(-2 * DT / TAU)) + 1e-9


def test_a_trip_rolls_back_a_rise_pending_at_the_end_of_learning() -> None:
    b = BiasEstimator(1.0, TAU, CONFIRM)
    c = Clock(b)
    b.service_init()
    c.step(0.5, 0.2)
    for _ in range(3):
        c.step(0.0, 0.2)  # committed 0.3
    c.step(1.2, 0.2)  # pending 1.0 (a collision's ramp)
    b.service_set()
    b.service_adapt()
    b.rollback()  # the main test tripped
    for _ in range(10):
        c.step(0.0, 0.2)
    assert b.committed == pytest.approx(0.3) and b.coll_bias == pytest.approx(0.3)


def test_init_discards_coll_ident_and_locks_t_adapt() -> None:
    b, c = learned_block()
    for _ in range(20):
        c.step(0.0, 0.3)
    before = b.coll_bias
    b.service_init()
    assert b.pending == 0.0 and b.committed == 0.0 and b.t_adapt == 0.0 and not b.adapting
    for _ in range(20):
        c.step(0.0, 0.3)
    assert b.t_adapt == 0.0 and b.coll_bias == before  # locked until adapt


def test_remark3_no_request_keeps_coll_bias0_forever() -> None:
    b = BiasEstimator(0.8, TAU, 0.0)
    c = Clock(b)
    rng = np.random.default_rng(5)
    for _ in range(500):
        c.step(float(rng.uniform(0, 3)), float(rng.uniform(0, 1)))
    assert b.committed > 0.0  # Coll_ident kept being updated...
    assert b.coll_bias == 0.8 and b.t_adapt == 0.0  # ...but Coll_bias0 is used, t_adapt = 0


# --- through the Detector ------------------------------------------------------------------------

FS = 64.0
P_ADAPT = HAND.with_overrides(
    coll_bias0_a=1.0,
    alpha=2.0,  # a wide S_ident < |R| ≤ S_coll window, to provoke virtual collisions only
    confirm_s=CONFIRM,
    learning_time_s=1.0,
    coll_bias_floor_a=0.0,
    bias_guard=BiasGuard.NONE,
    tau_a_s=TAU,
)


def adaptation_run(params, bumps: dict[float, float], t_end: float = 6.5):
    """I_DM = 0, R = 0.25 except at the bump instants; a request at t = 0."""
    n = int(t_end * FS)
    t = [k / FS for k in range(n)]
    r = [bumps.get(tk, 0.25) for tk in t]
    det = Detector(1, params)
    req = [k == 0 for k in range(n)]
    pending_before = []
    decisions = []
    for k in range(n):
        pending_before.append(det._joints[0].level.bias.pending)
        decisions += feed(det, [t[k]], [[r[k]]], [[0.0]], [req[k]])
    return det, t, r, decisions, pending_before


# Hand values (eqs. 7–8 with seed 0, Ts = 0.25, 1/64 s samples; eq. 13):
#   t = 0:    m̂err = 0 (seed)            → Coll_ident = 0.25 − 0 = 0.25
#   t = 0.5:  Σ max = 32·0.25 + 0.75 = 8.75 over 33 samples → m̂err = 8.75/34
#             |R| = 0.75 > S_ident = 8.75/34 + 0.25 → Coll_ident^(0) = 0.75 − 8.75/34
#   t = 1.0:  learning ends: set, Coll_bias = Coll_ident^(0)
#   t = 2.0:  Σ max = 8 + 96·0.75 + 2 = 82 over 129 samples → m̂err = 82/130
#             |R| = 2 > S_ident → Coll_ident^(1) = 2 − 82/130, committed at t = 2.25
C0 = 0.75 - 8.75 / 34
C1 = 2.0 - 82.0 / 130


def test_eq12_to_16_through_the_detector() -> None:
    det, t, _, dec, pending_before = adaptation_run(P_ADAPT, {0.5: 0.75, 2.0: 2.0})
    k = {tk: i for i, tk in enumerate(t)}
    assert not any(d.any_collision for d in dec)
    # eq. 12 on every sample; eq. 13 on every virtual collision
    for i, d in enumerate(dec):
        assert d.s_ident[0] == pytest.approx(d.m_err[0] + pending_before[i], rel=1e-12)
        if abs(d.residue[0]) > d.s_ident[0]:
            after = pending_before[i + 1] if i + 1 < len(dec) else det._joints[0].level.bias.pending
            assert after == pytest.approx(abs(d.residue[0]) - d.m_err[0], rel=1e-12)
    assert dec[k[0.5]].m_err[0] == pytest.approx(8.75 / 34)
    assert dec[k[2.0]].m_err[0] == pytest.approx(82 / 130)
    # learning: Coll_bias0 until t = 1.0, then the set service applies Coll_ident^(0)
    assert all(d.coll_bias[0] == 1.0 for d in dec[: k[1.0]])
    d_set = dec[k[1.0]]
    assert d_set.sensitivity is SensitivityState.ADAPT and d_set.bias_generation == 1
    assert d_set.coll_bias[0] == pytest.approx(C0, rel=1e-12)
    # constant until the next Coll_ident is committed at t = 2.25
    for d in dec[k[1.0] : k[2.25]]:
        assert d.coll_bias[0] == pytest.approx(C0, rel=1e-12)
        assert d.s_coll[0] == pytest.approx(2.0 * (d.m_err[0] + d.coll_bias[0]), rel=1e-12)
    # eq. 14 from Coll0 = C0 towards C1, t_adapt reset at the commit
    for t_check in (2.25, 2.5, 3.25, 4.25, 6.25):
        assert_eq14(dec[k[t_check]].coll_bias[0], C1, C0, t_check - 2.25, 1 / FS)
    assert det._joints[0].level.bias.committed == pytest.approx(C1)


def test_committed_ident_guard_applies_the_new_coll_ident_at_once() -> None:
    """D6: with the guard, the applied bias never lies below the committed Coll_ident; eq. 14
    still runs inside the block."""
    p = P_ADAPT.with_overrides(bias_guard=BiasGuard.COMMITTED_IDENT)
    det, t, _, dec, _ = adaptation_run(p, {0.5: 0.75, 2.0: 2.0})
    k = {tk: i for i, tk in enumerate(t)}
    assert dec[k[2.0]].coll_bias[0] == pytest.approx(C0)
    for t_check in (2.25, 3.25, 6.25):
        assert dec[k[t_check]].coll_bias[0] == pytest.approx(C1)
    assert_eq14(det._joints[0].level.bias.coll_bias, C1, C0, t[-1] - 2.25, 1 / FS)


def test_trip_within_confirm_window_rolls_back_through_the_detector() -> None:
    # t = 2.0: a virtual collision (pending C1), t = 2.125: a real trip → rolled back
    det, t, _, dec, _ = adaptation_run(P_ADAPT, {0.5: 0.75, 2.0: 2.0, 2.125: 10.0})
    k = {tk: i for i, tk in enumerate(t)}
    assert dec[k[2.125]].collision == (True,)
    assert sum(d.any_collision for d in dec) == 1
    assert det._joints[0].level.bias.committed == pytest.approx(C0)
    assert all(d.coll_bias[0] == pytest.approx(C0) for d in dec[k[1.0] :])


def test_remark3_through_the_detector() -> None:
    p = HAND.with_overrides(coll_bias0_a=(1.0, 0.1), coll_bias_floor_a=0.15, confirm_s=0.0)
    rng = np.random.default_rng(2)
    n = 400
    t = [k / FS for k in range(n)]
    meas = rng.uniform(-0.5, 0.5, (n, 2))
    dec = feed(Detector(2, p), t, meas, np.zeros((n, 2)))
    assert all(d.coll_bias == (1.0, 0.15) for d in dec)  # Coll_bias0, under its floor
    assert all(d.sensitivity is SensitivityState.IDLE and d.bias_generation == 0 for d in dec)
