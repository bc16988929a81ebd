"""The daemon state machine: every transition in one pure function, :func:`transition`.

States are the status frame's :class:`~vcs_edge.frames.DaemonState`. The daemon turns inputs
(samples, trips, faults, commands, the mute timer) into an :class:`Input`; its
:class:`~.machine.Machine` calls :func:`transition` and carries out the returned
:class:`Action` set. Whether a ``SEND_STOP`` really reaches the bus (``mode: observe``, fault
reaction ``report``) is decided by the stop sender;
the state machine is the same in both modes, except that in ``observe`` a trip does not latch
(so that every would-be stop is recorded).

Rules (docs/daemon.md has the table):

* COLLISION latches until RESET. FAULT latches too: a stopped robot is restarted by a person.
* A trip while FAULT (reaction ``report``: the robot may still move) is a COLLISION.
* A fault while COLLISION stays COLLISION (the robot is already stopped); it is still logged.
* MUTE is refused in COLLISION/FAULT (reset first) and while muted (a mute cannot be extended
  without an UNMUTE first: its time limit must hold); a fault ends a mute.
* ADAPT_REQ is refused while learning, muted (the planned contact must not be learned), and in
  COLLISION/FAULT. PROFILE is refused while learning.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, auto

from vcs_edge.frames import DaemonState


class Input(Enum):
    READY = auto()  # config valid, bus open, state loaded
    SAMPLE_UNARMED = auto()
    SAMPLE_ARMED = auto()  # armed, detector not learning
    SAMPLE_LEARNING = auto()  # armed, detector in INIT or LEARNING
    TRIP = auto()  # the detector reports a collision
    FAULT = auto()  # input loss, bus fault or internal error
    RESET = auto()
    MUTE = auto()
    UNMUTE = auto()
    MUTE_EXPIRED = auto()
    ADAPT_REQ = auto()
    PROFILE = auto()


class Action(Enum):
    SEND_STOP = auto()  # the stop frame (reason from the input), first copy now
    RECORD = auto()  # write an event file (collision, would-stop, muted trip, fault)
    REFUSE = auto()  # a command not allowed in this state (status: REFUSED)
    CLEAR_STOP = auto()  # forget LastStopReason and a stop not yet delivered (pending)
    RESTART_DETECTOR = auto()  # a new warm-up after leaving FAULT
    GUARD_RESET = auto()  # the next armed sample trips if |R| is still above the stop's S
    START_MUTE = auto()
    END_MUTE = auto()
    APPLY_ADAPT = auto()
    APPLY_PROFILE = auto()


@dataclass(frozen=True, slots=True)
class Transition:
    state: DaemonState
    actions: frozenset[Action] = frozenset()


S = DaemonState
A = Action
_RUNNING = (S.IDLE, S.MONITORING, S.LEARNING)
LATCHED = (S.COLLISION, S.FAULT)
"""Held until RESET: the robot was stopped (or, reaction ``report``, told of the fault)."""
SUPERVISED = (S.MONITORING, S.LEARNING, S.MUTED)
"""Where an armed robot's input must keep coming: a silence is FAULT_INPUT_LOSS."""
SAMPLE_STATE = {
    Input.SAMPLE_UNARMED: S.IDLE,
    Input.SAMPLE_ARMED: S.MONITORING,
    Input.SAMPLE_LEARNING: S.LEARNING,
}


def _t(state: DaemonState, *actions: Action) -> Transition:
    return Transition(state, frozenset(actions))


def transition(state: DaemonState, event: Input, *, observe: bool = False) -> Transition:
    """The next state and the actions for ``event`` in ``state`` (a lookup: :func:`rule`,
    tabled once, because the daemon asks on every sample)."""
    return _TABLE[state, event, observe]


def rule(state: DaemonState, event: Input, *, observe: bool = False) -> Transition:
    """The rules of the module docstring, one ``if`` each."""
    if state is S.STARTING:
        if event is Input.READY:
            return _t(S.IDLE)
        if event is Input.FAULT:
            return _t(S.FAULT, A.SEND_STOP, A.RECORD)
        if event in (Input.RESET, Input.MUTE, Input.UNMUTE, Input.ADAPT_REQ, Input.PROFILE):
            return _t(state, A.REFUSE)
        return _t(state)

    if event is Input.FAULT:
        if state is S.COLLISION:
            return _t(state, A.RECORD)
        if state is S.FAULT:
            return _t(state)
        ends_mute = (A.END_MUTE,) if state is S.MUTED else ()
        return _t(S.FAULT, A.SEND_STOP, A.RECORD, *ends_mute)

    if event is Input.TRIP:
        if state is S.COLLISION:
            return _t(state)
        if state is S.MUTED:
            return _t(state, A.RECORD)  # a planned contact: no stop, but on record
        if observe:
            return _t(state, A.SEND_STOP, A.RECORD)  # SEND_STOP is suppressed by the daemon
        return _t(S.COLLISION, A.SEND_STOP, A.RECORD)

    if event in SAMPLE_STATE:
        if state in _RUNNING:
            return _t(SAMPLE_STATE[event])
        return _t(state)  # latched or muted: samples do not change the state

    if event is Input.RESET:
        # After a collision the chain ran on through the latch: no restart, no warm-up blind
        # to a contact still there (the reset guard trips on it at once). After a fault the
        # input or the loop may have failed: the chain restarts, the guard covers its warm-up.
        if state is S.COLLISION:
            return _t(S.IDLE, A.CLEAR_STOP, A.GUARD_RESET)
        if state is S.FAULT:
            return _t(S.IDLE, A.CLEAR_STOP, A.RESTART_DETECTOR, A.GUARD_RESET)
        return _t(state, A.CLEAR_STOP)

    if event is Input.MUTE:
        if state in _RUNNING:
            return _t(S.MUTED, A.START_MUTE)
        return _t(state, A.REFUSE)

    if event in (Input.UNMUTE, Input.MUTE_EXPIRED):
        if state is S.MUTED:
            return _t(S.IDLE, A.END_MUTE)
        if event is Input.UNMUTE and state in LATCHED:
            return _t(state, A.REFUSE)
        return _t(state)

    if event is Input.ADAPT_REQ:
        if state in (S.IDLE, S.MONITORING):
            return _t(state, A.APPLY_ADAPT)
        return _t(state, A.REFUSE)

    if event is Input.PROFILE:
        if state is S.LEARNING:
            return _t(state, A.REFUSE)
        return _t(state, A.APPLY_PROFILE)

    if event is Input.READY:
        return _t(state)
    raise AssertionError(f"unhandled input {event}")  # pragma: no cover


_TABLE: dict[tuple[DaemonState, Input, bool], Transition] = {
    (state, event, observe): rule(state, event, observe=observe)
    for state in DaemonState
    for event in Input
    for observe in (False, True)
}
