"""The five-state motion FSM (§3.2, Fig. 6; §3.2.1, Fig. 8; D3, D10).

A fresh MotionMonitor has σ at its floor (0.5 A/s), so with noise_k = 4 and impulse_k = 12 the
band on e = dp_I − dp_IDM is ±2 A/s and the impulse bound ±6 A/s. STEADY needs |dp_IDM| ≤ 1 A/s
and |d²I_DM| ≤ 40 A/s². The inputs (dp_I, dp_IDM, d²I_DM) that drive each state:

* STEADY        (0, 0, 0)        I_DM still.
* MOVING        (5, 5, 0)        e = 0, inside the band (Fig. 8a).
* IMPULSE       (9, 1.5, 0)      e = 7.5 beyond the impulse bound, not same-sign (Fig. 8c).
* REVERSING     (−3, 0.5, 100)   e = −3.5 outside the band, within the impulse bound, signs
                                  differ; I's sign is now −1 and I_DM's sign (|0.5| ≤ 1) is
                                  unchanged, so I changed its trend last.
* REVERSING_DM  (0, −3, 100)     e = 3; I_DM's sign is now −1 and I's is unchanged (|0| ≤ 2),
                                  so I_DM changed its trend last.

From a fresh monitor, each of these inputs gives its state, and each gives its state again after
any one of the others (the sign memory only matters for the two reversing states, and each of
their inputs flips the relevant sign or finds the memory already pointing at it), so all 25
ordered pairs are reached with a one-update prefix and one update.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.unit.detector.helpers import feed
from vcs_edge.detector import LEVEL_ONLY, Detector, DetectorParams, MotionState
from vcs_edge.detector.motion import MotionMonitor, classify

S = MotionState
DRIVE = {
    S.STEADY: (0.0, 0.0, 0.0),
    S.MOVING: (5.0, 5.0, 0.0),
    S.IMPULSE: (9.0, 1.5, 0.0),
    S.REVERSING: (-3.0, 0.5, 100.0),
    S.REVERSING_DM: (0.0, -3.0, 100.0),
}
LIMITS = (1.0, 40.0, 0.5)  # steady_didm, steady_ddidm, sync_ratio (the defaults)


def monitor() -> MotionMonitor:
    return MotionMonitor(noise_k=4.0, impulse_k=12.0, clip_k=3.0, floor=0.5)


def test_fresh_monitor_bounds() -> None:
    assert monitor().bounds() == pytest.approx((-2.0, 2.0, -6.0, 6.0))


@pytest.mark.parametrize("source", list(S), ids=lambda s: s.name)
@pytest.mark.parametrize("target", list(S), ids=lambda s: s.name)
def test_motion_transition(source: MotionState, target: MotionState) -> None:
    m = monitor()
    assert m.update(*DRIVE[source], *LIMITS) is source
    assert m.state is source
    assert m.update(*DRIVE[target], *LIMITS) is target
    assert m.state is target


def drive_from(m: MotionMonitor, target: MotionState) -> tuple[float, float, float]:
    """Inputs that give ``target`` from the monitor's present trend memory (D10): a reversal
    flips the sign of the current that changes its trend."""
    if target is S.REVERSING:
        return (3.0 if m.sign_i < 0 else -3.0, 0.5, 100.0)  # e = ±2.5 or −3.5
    if target is S.REVERSING_DM:
        return (0.0, 3.0 if m.sign_idm < 0 else -3.0, 100.0)  # e = ∓3
    return DRIVE[target]


@pytest.mark.parametrize("target", list(S), ids=lambda s: s.name)
def test_every_state_after_a_long_history(target: MotionState) -> None:
    """Whatever the history, a trend change of I gives REVERSING and one of I_DM gives
    REVERSING_DM; the other states do not depend on the history at all."""
    rng = np.random.default_rng(target.value)
    m = monitor()
    for s in rng.choice(list(S), 40):
        assert m.update(*drive_from(m, s), *LIMITS) is s
    assert m.update(*drive_from(m, target), *LIMITS) is target


def test_reversing_memory_which_current_changed_last() -> None:
    m = monitor()
    assert m.update(-3.0, 0.5, 100.0, *LIMITS) is S.REVERSING  # I: 0 → −1
    assert m.update(0.0, -3.0, 100.0, *LIMITS) is S.REVERSING_DM  # I_DM: 0 → −1, last
    # I keeps its sign (−1), I_DM keeps its sign: I_DM is still the one that changed last
    assert m.update(-3.0, 0.5, 100.0, *LIMITS) is S.REVERSING_DM
    assert m.update(3.0, 0.5, 100.0, *LIMITS) is S.REVERSING  # I: −1 → +1


def test_only_moving_skips_the_test() -> None:
    assert [s.tested for s in S] == [s is not S.MOVING for s in S]


# --- classify: the rules and their priority ---------------------------------------------------

BOUNDS = (-2.0, 2.0, -6.0, 6.0)


def cls(d_i: float, d_idm: float, dd_idm: float = 0.0, ratio: float = 0.5, flip: bool = False):
    return classify(d_i, d_idm, dd_idm, *BOUNDS, 1.0, 40.0, ratio, flip)


def test_steady_is_recognised_on_idm_alone() -> None:
    assert cls(50.0, 0.9, 39.0) is S.STEADY  # I may do anything
    assert cls(0.0, 1.1, 0.0) is S.MOVING  # |dp_IDM| too large
    assert cls(0.0, 0.0, 41.0) is S.MOVING  # |d²I_DM| too large (e = 0 in the band)


def test_band_edges_are_inclusive() -> None:
    # dp_IDM = 0 (not STEADY through d²I_DM = 100), so the same-sign rule cannot apply
    assert cls(2.0, 0.0, 100.0) is S.MOVING  # e = +2 = Th_max
    assert cls(-2.0, 0.0, 100.0) is S.MOVING  # e = −2 = Th_min
    assert cls(2.01, 0.0, 100.0) is S.REVERSING_DM


def test_synchronous_same_sign_motion_outranks_the_impulse_bound() -> None:
    """D3: both beyond the band, same sign and |e| ≤ ratio·|dp_IDM| → MOVING, even with e
    beyond the impulse bound; not synchronous → IMPULSE."""
    assert cls(30.0, 22.0) is S.MOVING  # e = 8 > 6, 8 ≤ 11
    assert cls(-30.0, -22.0) is S.MOVING
    assert cls(30.0, 10.0) is S.IMPULSE  # e = 20 > 5
    assert cls(5.0, 2.5) is S.REVERSING_DM  # same sign, e = 2.5 > 1.25: not synchronous


def test_literal_fig8b_rule_ranks_below_impulse() -> None:
    assert cls(5.0, 2.5, ratio=math.inf) is S.MOVING  # same sign is enough
    assert cls(30.0, 22.0, ratio=math.inf) is S.IMPULSE  # impulse first, as in the paper


def test_reversing_kind_follows_which_current_changed_last() -> None:
    assert cls(-3.0, 0.5, 100.0, flip=True) is S.REVERSING
    assert cls(-3.0, 0.5, 100.0, flip=False) is S.REVERSING_DM
    assert cls(3.0, -3.0, flip=True) is S.REVERSING  # e = 6: on the impulse bound, not beyond
    assert cls(3.1, -3.0, flip=True) is S.IMPULSE  # e = 6.1


def test_noise_learning_widens_the_band_slowly_and_never_below_floor() -> None:
    m = monitor()
    for _ in range(100):
        m.learn(0.0, 0.1, clip=True)
    assert m.sigma == 0.5  # floor
    # a burst of e = 100 A/s, winsorised at 3σ per update: σ grows geometrically, not at once
    m.learn(100.0, 0.1, clip=True)
    assert m.sigma < 0.5 * 1.5
    m2 = monitor()
    m2.learn(100.0, 0.1, clip=False)
    assert m2.sigma > 5.0


# --- through the Detector ------------------------------------------------------------------------


def ramp_run(params: DetectorParams, fs: float, idm, i):
    t = np.arange(0.0, 2.0, 1.0 / fs)
    return t, feed(Detector(1, params), t, i(t)[:, None], idm(t)[:, None])


@pytest.mark.parametrize("which", [S.REVERSING, S.REVERSING_DM], ids=lambda s: s.name)
def test_detector_reports_steady_moving_and_reversing(which: MotionState) -> None:
    """Both currents ramp together from t = 0.5 (MOVING); at t = 1.2 one of them turns back
    with |e| = 5 A/s, inside the impulse bound (12σ ≥ 6 A/s) but outside the band."""
    fs = 1000.0
    if which is S.REVERSING:  # I turns back: I_DM +2 A/s, I −3 A/s
        idm = lambda t: np.where(t < 0.5, 0.0, 2.0 * (t - 0.5))  # noqa: E731
        i = lambda t: idm(t) - np.where(t < 1.2, 0.0, 5.0 * (t - 1.2))  # noqa: E731
    else:  # I_DM turns back: I +3 A/s, I_DM −2 A/s
        i = lambda t: np.where(t < 0.5, 0.0, 3.0 * (t - 0.5))  # noqa: E731
        idm = lambda t: i(t) - np.where(t < 1.2, 0.0, 5.0 * (t - 1.2))  # noqa: E731
    # 2–3 A/s ramps: count them as motion, not STEADY (the default STEADY slope is 4 A/s)
    t, dec = ramp_run(DetectorParams(steady_didm_aps=1.0), fs, idm, i)
    motion = [d.motion[0] for d in dec]
    assert all(m is S.STEADY for m, tk in zip(motion, t, strict=True) if tk < 0.5)
    assert all(m is S.MOVING for m, tk in zip(motion, t, strict=True) if 0.6 < tk < 1.2)
    # (the noise statistic learns e in every state but IMPULSE, D2, so a lasting disagreement
    # is absorbed into the band after about a second; check the first 0.3 s of it)
    late = {m for m, tk in zip(motion, t, strict=True) if 1.3 < tk < 1.6}
    assert late == {which}


def test_detector_reports_impulse_on_a_spike_of_i() -> None:
    fs = 1000.0
    idm = lambda t: 10.0 * t  # noqa: E731
    i = lambda t: idm(t) + np.where((t > 1.0) & (t < 1.003), 2.0, 0.0)  # noqa: E731
    t, dec = ramp_run(DetectorParams(), fs, idm, i)
    around = {d.motion[0] for d, tk in zip(dec, t, strict=True) if 1.0 < tk < 1.02}
    assert S.IMPULSE in around


def test_detector_skips_the_test_in_moving_only() -> None:
    """A 5 A residue during a synchronous ramp is not tested; once I_DM holds (STEADY) it is.
    (m̂err is kept at 0 by a long estimator delay, so S_coll = α·Coll_bias0 = 1.05 A.)"""
    p = LEVEL_ONLY.with_overrides(estimator_delay_s=5.0, residue_filtered=False)
    fs = 500.0
    idm = lambda t: np.where(t < 1.5, 10.0 * t, 15.0)  # noqa: E731
    i = lambda t: idm(t) + 5.0  # noqa: E731
    t, dec = ramp_run(p, fs, idm, i)
    for d, tk in zip(dec, t, strict=True):
        assert d.s_coll[0] == pytest.approx(1.05) and abs(d.residue[0]) == pytest.approx(5.0)
        if d.motion[0] is S.MOVING or tk < 0.5:  # MOVING, or warm-up
            assert not d.collision[0]
        else:
            assert d.collision[0]
    assert any(d.motion[0] is S.MOVING and tk > 0.5 for d, tk in zip(dec, t, strict=True))
    assert any(d.collision[0] for d in dec)


def test_idm_ramp_above_the_steady_slope_is_not_steady_at_100hz() -> None:
    """|dI_DM/dt| = 1.5 × steady_didm_aps: not STEADY, at 100 Hz as at 2 kHz; 0.67 × it: STEADY."""
    p = DetectorParams()
    for fs in (2000.0, 100.0):
        for factor, steady in ((1.5, False), (0.67, True)):
            slope = factor * p.steady_didm_aps
            t, dec = ramp_run(p, fs, lambda t, s=slope: s * t, lambda t, s=slope: s * t)
            late = {d.motion[0] for d, tk in zip(dec, t, strict=True) if tk > 1.0}
            assert (S.STEADY in late) is steady, (fs, factor)
