"""The daemon state machine: one case per transition of vcs_edge.daemon.states.transition."""

from __future__ import annotations

import pytest

from vcs_edge.daemon.states import Action as A
from vcs_edge.daemon.states import Input as I
from vcs_edge.daemon.states import transition
from vcs_edge.frames import DaemonState as S

CASES = [
    # state, input, next state, actions
    (S.STARTING, I.READY, S.IDLE, set()),
    (S.STARTING, I.FAULT, S.FAULT, {A.SEND_STOP, A.RECORD}),
    (S.STARTING, I.MUTE, S.STARTING, {A.REFUSE}),
    (S.STARTING, I.SAMPLE_ARMED, S.STARTING, set()),
    (S.IDLE, I.SAMPLE_ARMED, S.MONITORING, set()),
    (S.IDLE, I.SAMPLE_LEARNING, S.LEARNING, set()),
    (S.MONITORING, I.SAMPLE_UNARMED, S.IDLE, set()),
    (S.MONITORING, I.SAMPLE_LEARNING, S.LEARNING, set()),
    (S.LEARNING, I.SAMPLE_ARMED, S.MONITORING, set()),
    (S.LEARNING, I.SAMPLE_UNARMED, S.IDLE, set()),
    (S.MONITORING, I.TRIP, S.COLLISION, {A.SEND_STOP, A.RECORD}),
    (S.LEARNING, I.TRIP, S.COLLISION, {A.SEND_STOP, A.RECORD}),
    (S.MONITORING, I.FAULT, S.FAULT, {A.SEND_STOP, A.RECORD}),
    (S.IDLE, I.FAULT, S.FAULT, {A.SEND_STOP, A.RECORD}),
    (S.COLLISION, I.SAMPLE_ARMED, S.COLLISION, set()),
    (S.COLLISION, I.TRIP, S.COLLISION, set()),
    (S.COLLISION, I.FAULT, S.COLLISION, {A.RECORD}),
    (S.COLLISION, I.RESET, S.IDLE, {A.CLEAR_STOP, A.GUARD_RESET}),
    (S.COLLISION, I.MUTE, S.COLLISION, {A.REFUSE}),
    (S.COLLISION, I.UNMUTE, S.COLLISION, {A.REFUSE}),
    (S.COLLISION, I.ADAPT_REQ, S.COLLISION, {A.REFUSE}),
    (S.COLLISION, I.PROFILE, S.COLLISION, {A.APPLY_PROFILE}),
    (S.FAULT, I.SAMPLE_ARMED, S.FAULT, set()),
    (S.FAULT, I.FAULT, S.FAULT, set()),
    (S.FAULT, I.TRIP, S.COLLISION, {A.SEND_STOP, A.RECORD}),
    (S.FAULT, I.RESET, S.IDLE, {A.CLEAR_STOP, A.RESTART_DETECTOR, A.GUARD_RESET}),
    (S.FAULT, I.MUTE, S.FAULT, {A.REFUSE}),
    (S.MONITORING, I.RESET, S.MONITORING, {A.CLEAR_STOP}),
    (S.MONITORING, I.MUTE, S.MUTED, {A.START_MUTE}),
    (S.IDLE, I.MUTE, S.MUTED, {A.START_MUTE}),
    (S.LEARNING, I.MUTE, S.MUTED, {A.START_MUTE}),
    (S.MUTED, I.MUTE, S.MUTED, {A.REFUSE}),
    (S.MUTED, I.UNMUTE, S.IDLE, {A.END_MUTE}),
    (S.MUTED, I.MUTE_EXPIRED, S.IDLE, {A.END_MUTE}),
    (S.MUTED, I.TRIP, S.MUTED, {A.RECORD}),
    (S.MUTED, I.FAULT, S.FAULT, {A.SEND_STOP, A.RECORD, A.END_MUTE}),
    (S.MUTED, I.SAMPLE_ARMED, S.MUTED, set()),
    (S.MUTED, I.RESET, S.MUTED, {A.CLEAR_STOP}),
    (S.MUTED, I.ADAPT_REQ, S.MUTED, {A.REFUSE}),
    (S.MUTED, I.PROFILE, S.MUTED, {A.APPLY_PROFILE}),
    (S.MONITORING, I.UNMUTE, S.MONITORING, set()),
    (S.MONITORING, I.MUTE_EXPIRED, S.MONITORING, set()),
    (S.MONITORING, I.ADAPT_REQ, S.MONITORING, {A.APPLY_ADAPT}),
    (S.IDLE, I.ADAPT_REQ, S.IDLE, {A.APPLY_ADAPT}),
    (S.LEARNING, I.ADAPT_REQ, S.LEARNING, {A.REFUSE}),
    (S.MONITORING, I.PROFILE, S.MONITORING, {A.APPLY_PROFILE}),
    (S.LEARNING, I.PROFILE, S.LEARNING, {A.REFUSE}),
    (S.MONITORING, I.READY, S.MONITORING, set()),
]


@pytest.mark.parametrize(
    ("state", "event", "after", "actions"),
    CASES,
    ids=[f"{s.name}-{e.name}" for s, e, _, _ in CASES],
)
def test_transition(state, event, after, actions):
    tr = transition(state, event)
    assert tr.state is after
    assert set(tr.actions) == actions


@pytest.mark.parametrize("state", [S.MONITORING, S.LEARNING, S.IDLE])
def test_observe_mode_trip_does_not_latch(state):
    tr = transition(state, I.TRIP, observe=True)
    assert tr.state is state and set(tr.actions) == {A.SEND_STOP, A.RECORD}


def test_every_state_and_input_is_handled():
    for state in S:
        for event in I:
            assert transition(state, event).state in S
