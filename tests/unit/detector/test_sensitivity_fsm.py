"""The sensitivity FSM of Fig. 10 (sensitivity.advance) and the learning end (D12)."""

from __future__ import annotations

import pytest

from tests.unit.detector.helpers import HAND, feed
from vcs_edge.detector import Detector, SensitivityState
from vcs_edge.detector.sensitivity import Service, advance

IDLE = SensitivityState.IDLE
INIT = SensitivityState.INIT
LEARNING = SensitivityState.LEARNING
ADAPT = SensitivityState.ADAPT

# (state, request, learning_done) → (next state, services), from Fig. 10 and §4's list
TABLE = {
    (IDLE, False, False): (IDLE, ()),
    (IDLE, False, True): (IDLE, ()),
    (IDLE, True, False): (INIT, (Service.INIT,)),
    (IDLE, True, True): (INIT, (Service.INIT,)),
    (INIT, False, False): (LEARNING, ()),
    (INIT, False, True): (LEARNING, ()),
    (INIT, True, False): (LEARNING, ()),  # a request during INIT is ignored
    (INIT, True, True): (LEARNING, ()),
    (LEARNING, False, False): (LEARNING, ()),
    (LEARNING, True, False): (LEARNING, ()),  # ignored during LEARNING
    (LEARNING, False, True): (ADAPT, (Service.SET, Service.ADAPT)),  # LearningEnd: set, adapt
    (LEARNING, True, True): (ADAPT, (Service.SET, Service.ADAPT)),
    (ADAPT, False, False): (IDLE, ()),  # adapt launched, back to IDLE
    (ADAPT, False, True): (IDLE, ()),
    (ADAPT, True, False): (INIT, (Service.INIT,)),  # a new request starts a new learning
    (ADAPT, True, True): (INIT, (Service.INIT,)),
}


@pytest.mark.parametrize(("state", "req", "done"), sorted(TABLE, key=str))
def test_advance_transition(state: SensitivityState, req: bool, done: bool) -> None:
    assert advance(state, req, done) == TABLE[(state, req, done)]


def test_table_covers_every_input() -> None:
    assert len(TABLE) == len(SensitivityState) * 2 * 2


# --- through the Detector ---------------------------------------------------------------------

DT = 1 / 64


def run(params, n: int, requests=(), markers=()):
    det = Detector(1, params)
    t = [k * DT for k in range(n)]
    dec = feed(det, t, [[0.1]] * n, [[0.0]] * n,
               [k in requests for k in range(n)], [k in markers for k in range(n)])
    return det, dec


def states(dec) -> list[SensitivityState]:
    return [d.sensitivity for d in dec]


def test_no_request_keeps_idle() -> None:
    det, dec = run(HAND, 200, markers=range(0, 200, 10))
    assert set(states(dec)) == {IDLE}
    assert det.counters.ignored_requests == 0


def test_full_cycle_by_learning_time() -> None:
    p = HAND.with_overrides(learning_time_s=0.5)
    det, dec = run(p, 100, requests={10})
    s = states(dec)
    # the request sample runs init; LEARNING from the next; learning ends at the first
    # sample with t − t_request ≥ 0.5 s (k = 10 + 32); ADAPT for that sample, then IDLE
    assert s[:10] == [IDLE] * 10
    assert s[10] == INIT
    assert s[11:42] == [LEARNING] * 31
    assert s[42] == ADAPT
    assert s[43:] == [IDLE] * (100 - 43)
    assert [d.bias_generation for d in dec[41:44]] == [0, 1, 1]
    assert det._joints[0].level.bias.adapting and det._joints[0].level.bias.learned


def test_learning_end_by_cycle_length() -> None:
    p = HAND.with_overrides(learning_cycles=2, cycle_length_s=0.25)
    _, dec = run(p, 100, requests={5}, markers={6, 7, 8})  # markers are ignored
    assert states(dec).index(ADAPT) == 5 + 32  # 2 × 0.25 s after the request


@pytest.mark.parametrize(
    ("req", "markers", "end"),
    [
        (10, {20, 40, 60, 80}, 60),  # first marker after the request begins cycle 1
        (10, {10, 30, 50, 70}, 50),  # a marker with the request counts as the first
        (10, {5, 20, 40, 60}, 60),  # a marker before the request does not count
    ],
)
def test_learning_end_by_cycles(req: int, markers: set[int], end: int) -> None:
    p = HAND.with_overrides(learning_cycles=2)
    _, dec = run(p, 100, requests={req}, markers=markers)
    s = states(dec)
    assert s.index(ADAPT) == end  # at the (learning_cycles + 1)-th marker
    assert s[req + 1 : end] == [LEARNING] * (end - req - 1)


def test_marker_on_the_sample_after_the_request_begins_the_first_cycle() -> None:
    p = HAND.with_overrides(learning_cycles=2)
    _, dec = run(p, 100, requests={10}, markers={11, 31, 51, 71})
    assert states(dec).index(ADAPT) == 51


def test_requests_during_init_and_learning_are_ignored_and_counted() -> None:
    p = HAND.with_overrides(learning_time_s=0.5)
    det, dec = run(p, 100, requests={10, 11, 20, 30})
    s = states(dec)
    assert s[10] == INIT and s.index(ADAPT) == 42  # the learning was not restarted
    assert det.counters.ignored_requests == 3


def test_request_in_adapt_starts_a_new_learning_and_each_set_raises_the_generation() -> None:
    p = HAND.with_overrides(learning_time_s=0.25)
    # first learning ends at k = 26; the request at k = 27 finds the FSM in ADAPT
    det, dec = run(p, 100, requests={10, 27})
    s = states(dec)
    assert s[26] == ADAPT and s[27] == INIT and s[28] == LEARNING
    assert s.index(ADAPT, 28) == 27 + 16
    assert dec[-1].bias_generation == 2
    assert det.counters.ignored_requests == 0


def test_learning_uses_coll_bias0_and_set_applies_the_learned_value() -> None:
    p = HAND.with_overrides(learning_time_s=0.5, coll_bias_floor_a=0.0, coll_bias0_a=3.0)
    _, dec = run(p, 100, requests={0})
    end = states(dec).index(ADAPT)
    assert all(d.coll_bias == (3.0,) for d in dec[:end])
    # R ≡ 0.1; the first sample's virtual collision learns 0.1 − 0 (m̂err holds the seed 0)
    assert dec[end].coll_bias[0] == pytest.approx(0.1)
