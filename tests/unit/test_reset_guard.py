"""The reset guard, block by block (vcs_edge/daemon/reset_guard.py)."""

from __future__ import annotations

from vcs_edge.daemon.reset_guard import CONFIRM, ResetGuard
from vcs_edge.detector import Decision, MotionState, SensitivityState


def decision(residue, s_coll=(1.0, 1.0), collision=(False, False), **kw) -> Decision:
    n = len(residue)
    return Decision(
        t=kw.get("t", 0.0),
        collision=tuple(collision),
        residue=tuple(residue),
        s_coll=tuple(s_coll),
        s_ident=(0.0,) * n,
        m_err=(0.0,) * n,
        coll_bias=(0.0,) * n,
        motion=(MotionState.STEADY,) * n,
        sensitivity=SensitivityState.IDLE,
        bias_generation=0,
        warming_up=kw.get("warming_up", False),
        rejected=kw.get("rejected", False),
    )


def test_a_residue_above_the_stop_threshold_trips_after_confirm_samples():
    guard = ResetGuard()
    guard.stopped(decision((3.0, 0.1), s_coll=(1.0, 1.0), collision=(True, False)))
    guard.tested(decision((0.1, 0.1), s_coll=(9.0, 9.0)))  # later thresholds do not count
    guard.reset(after_collision=True, armed=True)
    # the detector's threshold has grown past the residue (it learned the contact)
    later = decision((3.0, 0.2), s_coll=(5.0, 5.0))
    for _ in range(CONFIRM - 1):
        assert guard.check(later) == (later, ())
    d, joints = guard.check(later)
    assert joints == (1,) and d.collision == (True, False) and d.any_collision
    assert not guard.active  # decided


def test_the_first_sample_below_on_every_joint_clears_the_guard():
    guard = ResetGuard()
    guard.stopped(decision((3.0, 0.1), collision=(True, False)))
    guard.reset(after_collision=True, armed=True)
    guard.check(decision((3.0, 0.1)))  # one above
    quiet = decision((0.5, 0.1))
    assert guard.check(quiet) == (quiet, ()) and not guard.active


def test_after_a_fault_the_last_tested_threshold_is_used():
    guard = ResetGuard()
    guard.tested(decision((0.1, 0.1), s_coll=(0.5, 2.0)))
    guard.reset(after_collision=False, armed=True)
    warm = decision((1.0, 1.0), s_coll=(0.15, 0.15), warming_up=True)
    for _ in range(CONFIRM):
        _, joints = guard.check(warm)
    assert joints == (1,)  # joint 2 is below its 2.0 A


def test_no_guard_when_unarmed_at_the_reset_or_disarmed_after_it():
    guard = ResetGuard()
    guard.stopped(decision((3.0, 0.1), collision=(True, False)))
    guard.reset(after_collision=True, armed=False)
    assert not guard.active
    guard.stopped(decision((3.0, 0.1), collision=(True, False)))
    guard.reset(after_collision=True, armed=True)
    assert guard.check(None) == (None, ()) and not guard.active


def test_rejected_samples_and_joints_the_detector_trips_itself_are_left_alone():
    guard = ResetGuard()
    guard.stopped(decision((3.0, 0.1), collision=(True, False)))
    guard.reset(after_collision=True, armed=True)
    bad = decision((float("nan"), 0.0), rejected=True)
    assert guard.check(bad) == (bad, ()) and guard.active
    both = decision((3.0, 0.1), collision=(True, False))
    for _ in range(CONFIRM):
        d, joints = guard.check(both)
    assert joints == () and d is both  # the detector tripped joint 1 already
