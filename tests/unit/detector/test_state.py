"""Export and restore of the learned sensitivity (DetectorState)."""

from __future__ import annotations

import json
import math

import pytest

from tests.unit.detector.helpers import HAND, feed
from vcs_edge.detector import (
    BiasGuard,
    Detector,
    DetectorState,
    JointSensitivity,
    LevelTest,
    SensitivityState,
)

FS = 64.0
TAU = 4.0
P = HAND.with_overrides(
    coll_bias0_a=(1.0, 2.0),
    alpha=2.0,
    confirm_s=0.25,
    learning_time_s=1.0,
    coll_bias_floor_a=0.0,
    bias_guard=BiasGuard.NONE,
    tau_a_s=TAU,
)


def drive(det: Detector, t0: float, t1: float, bumps=None, request_at=None):
    """R = 0.25 on joint 1 and 0.5 on joint 2, plus bumps {t: (r1, r2)}."""
    bumps = bumps or {}
    t = [k / FS for k in range(round(t0 * FS), round(t1 * FS))]
    r = [bumps.get(tk, (0.25, 0.5)) for tk in t]
    return feed(det, t, r, [[0.0, 0.0]] * len(t), [tk == request_at for tk in t])


def adapting_detector() -> Detector:
    """Learned at t = 1 s, then a larger Coll_ident committed at 2.25 s: eq. 14 mid-way."""
    det = Detector(2, P)
    drive(det, 0.0, 3.5, {0.5: (0.75, 1.2), 2.0: (2.0, 2.6)}, request_at=0.0)
    assert det.bias_generation == 1
    s = det.export_state().joints[0]
    assert s.adapting and s.learned and s.t_adapt > 1.0
    assert s.coll0 < s.coll_bias < s.target == s.coll_ident  # on its way to Coll_ident^(1)
    return det


def test_round_trip_through_json() -> None:
    det = adapting_detector()
    state = det.export_state()
    assert not state.learning_interrupted
    text = json.dumps(state.as_dict())
    back = DetectorState.from_dict(json.loads(text))
    assert back == state
    fresh = Detector(2, P)
    fresh.restore_state(back)
    assert fresh.export_state() == state
    assert fresh.bias_generation == 1 and fresh.sensitivity is SensitivityState.IDLE


def test_restored_detector_continues_the_adaptation() -> None:
    det = adapting_detector()
    s = det.export_state()
    fresh = Detector(2, P)
    fresh.restore_state(s)
    dec = drive(fresh, 10.0, 14.0)
    j = s.joints[0]
    assert dec[0].coll_bias[0] == pytest.approx(j.coll_bias, rel=1e-12)  # dt = 0 at the start
    for d in dec[1::64]:
        t_adapt = j.t_adapt + (d.t - 10.0)
        expected = j.target + math.exp(-t_adapt / TAU) * (j.coll0 - j.target)  # eq. 14
        assert d.coll_bias[0] == pytest.approx(expected, rel=1e-9)


def test_export_during_learning_returns_the_sensitivity_before_it() -> None:
    det = Detector(2, P)
    before = det.export_state()
    assert before.joints[1] == JointSensitivity(2.0, 2.0, 2.0, 0.0, 0.0, False, False)
    dec = drive(det, 0.0, 0.5, {0.25: (3.0, 3.0)}, request_at=0.0)
    assert dec[0].sensitivity is SensitivityState.INIT
    assert det.sensitivity is SensitivityState.LEARNING
    during = det.export_state()
    assert during.learning_interrupted
    assert during.joints == before.joints and during.bias_generation == 0
    # restoring it resumes the pre-learning sensitivity (Coll_bias0 here)
    fresh = Detector(2, P)
    fresh.restore_state(DetectorState.from_dict(json.loads(json.dumps(during.as_dict()))))
    assert drive(fresh, 5.0, 5.1)[0].coll_bias == (1.0, 2.0)


def test_export_during_a_second_learning_returns_the_first_learned_state() -> None:
    det = adapting_detector()
    learned = det.export_state()
    drive(det, 3.5, 3.7, request_at=3.5)
    assert det.sensitivity is SensitivityState.LEARNING
    during = det.export_state()
    assert during.learning_interrupted and during.bias_generation == 1
    assert during.joints == learned.joints
    drive(det, 3.7, 5.0)
    after = det.export_state()
    assert not after.learning_interrupted and after.bias_generation == 2


@pytest.mark.parametrize("field", ["coll_bias", "coll0", "target", "coll_ident", "t_adapt"])
@pytest.mark.parametrize("value", [-0.1, math.nan, math.inf, -math.inf])
def test_from_dict_rejects_negative_and_non_finite_values(field: str, value: float) -> None:
    data = adapting_detector().export_state().as_dict()
    data["joints"][1][field] = value
    with pytest.raises(ValueError, match=field):
        DetectorState.from_dict(data)


def test_from_dict_rejects_missing_and_malformed_entries() -> None:
    good = Detector(1, HAND).export_state().as_dict()
    for key in ("joints", "bias_generation"):
        data = dict(good)
        del data[key]
        with pytest.raises(KeyError):
            DetectorState.from_dict(data)
    data = json.loads(json.dumps(good))
    del data["joints"][0]["target"]
    with pytest.raises(KeyError):
        DetectorState.from_dict(data)
    data = json.loads(json.dumps(good))
    data["joints"][0]["coll_bias"] = "a lot"
    with pytest.raises(ValueError):
        DetectorState.from_dict(data)
    data = json.loads(json.dumps(good))
    data["bias_generation"] = math.nan
    with pytest.raises(ValueError):
        DetectorState.from_dict(data)
    # learning_interrupted is optional (older files)
    data = json.loads(json.dumps(good))
    del data["learning_interrupted"]
    assert not DetectorState.from_dict(data).learning_interrupted


def test_from_dict_rejects_a_negative_bias_generation() -> None:
    data = Detector(1, HAND).export_state().as_dict()
    data["bias_generation"] = -3
    with pytest.raises(ValueError):
        DetectorState.from_dict(data)


def test_restore_rejects_a_state_for_another_number_of_joints() -> None:
    state = Detector(2, P).export_state()
    with pytest.raises(ValueError, match="joints"):
        Detector(3, HAND).restore_state(state)


def test_the_change_test_s_learning_round_trips_and_an_older_file_leaves_it_at_bias0() -> None:
    """With the change test (D16) the state holds a second bias block per joint, ``change``;
    a state file without it (written before D16) restores the level test only."""
    p = P.with_overrides(residue_change_s=0.1, level_test=LevelTest.LEARNED)
    det = Detector(2, p)
    drive(det, 0.0, 3.5, {0.5: (0.75, 1.2), 2.0: (2.0, 2.6)}, request_at=0.0)
    state = det.export_state()
    assert len(state.change) == 2 and all(j.learned for j in state.change)
    doc = json.loads(json.dumps(state.as_dict()))
    assert DetectorState.from_dict(doc) == state
    fresh = Detector(2, p)
    fresh.restore_state(DetectorState.from_dict(doc))
    assert fresh.export_state() == state
    del doc["change"]
    old = Detector(2, p)
    old.restore_state(DetectorState.from_dict(doc))
    assert old.export_state().joints == state.joints
    assert [j.learned for j in old.export_state().change] == [False, False]
    assert [j.coll_bias for j in old.export_state().change] == [1.0, 2.0]  # Coll_bias0
