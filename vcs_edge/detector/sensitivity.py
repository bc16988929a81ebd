"""Sensitivity learning and adaptation (§4, eqs. 12–16, Figs. 9–10).

:class:`BiasEstimator` is the per-joint bias-estimation block: always active, a parallel collision
test on S_ident = m̂err + Coll_ident (eq. 12) that raises Coll_ident to |R| − m̂err whenever it trips
(eq. 13), and the adaptation law of Coll_bias (eqs. 14–16).

:func:`advance` is the sensitivity FSM of Fig. 10 (IDLE → INIT → LEARNING → ADAPT → IDLE) with its
three services, init, set and adapt. All its transitions are in that one function.

Our deviation (docs/detector.md, D5): a new Coll_ident is *pending* for ``confirm_s`` before it is
committed (eq. 16 fires at the commit). A trip of the main test in that window rolls the pending
value back, so the ramp of a real collision that crossed S_ident before it crossed S_coll is
never learned as normal. With ``confirm_s = 0`` this is the paper's immediate update.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum


class SensitivityState(Enum):
    IDLE = 0
    INIT = 1
    LEARNING = 2
    ADAPT = 3


class Service(Enum):
    INIT = "init"
    SET = "set"
    ADAPT = "adapt"


def advance(
    state: SensitivityState, adapt_request: bool, learning_done: bool
) -> tuple[SensitivityState, tuple[Service, ...]]:
    """One step of the FSM of Fig. 10: the next state and the services to run on this sample.

    A request while INIT or LEARNING is ignored (the learning already running serves it); a
    request in ADAPT starts a new learning, as from IDLE.
    """
    if state is SensitivityState.IDLE or state is SensitivityState.ADAPT:
        if adapt_request:
            return SensitivityState.INIT, (Service.INIT,)
        return SensitivityState.IDLE, ()
    if state is SensitivityState.INIT:
        return SensitivityState.LEARNING, ()
    # LEARNING: LearningEnd applies the set service while leaving, then ADAPT runs adapt.
    if learning_done:
        return SensitivityState.ADAPT, (Service.SET, Service.ADAPT)
    return SensitivityState.LEARNING, ()


@dataclass(frozen=True, slots=True)
class JointSensitivity:
    """The learned, persistent part of one joint's bias block (a plain value)."""

    coll_bias: float
    """Coll_bias of eq. 14 at the time of the snapshot (A)."""
    coll0: float
    """Coll0 of eqs. 14–16 (A)."""
    target: float
    """What eq. 14 tends to: ident_margin × Coll_ident^(k) (A, D17)."""
    coll_ident: float
    """The last committed Coll_ident (A)."""
    t_adapt: float
    """The time variable of eq. 14 (s)."""
    adapting: bool
    """t_adapt unlocked by the adapt service."""
    learned: bool
    """A set service has applied a learned bias (otherwise Coll_bias0 holds, Remark 3)."""


class BiasEstimator:
    __slots__ = (
        "adapting",
        "coll0",
        "coll_bias",
        "coll_bias0",
        "committed",
        "confirm_s",
        "learned",
        "margin",
        "pending",
        "t_adapt",
        "t_pending",
        "target",
        "tau_a",
    )

    def __init__(
        self, coll_bias0: float, tau_a_s: float, confirm_s: float, margin: float = 1.0
    ) -> None:
        self.coll_bias0 = coll_bias0
        self.margin = margin  # D17: Coll_bias tends to margin·Coll_ident^(k)
        self.tau_a = tau_a_s
        self.confirm_s = confirm_s
        self.coll_bias = coll_bias0
        self.coll0 = coll_bias0
        self.target = coll_bias0
        self.pending = 0.0  # Coll_ident(0) = 0 (§4)
        self.committed = 0.0
        self.t_pending = -math.inf
        self.t_adapt = 0.0
        self.adapting = False
        self.learned = False

    # --- the three services of Fig. 10 -----------------------------------------------------
    def service_init(self) -> None:
        """Init: Coll_ident restarts from 0, t_adapt is locked at 0 until adapt."""
        self.pending = 0.0
        self.committed = 0.0
        self.t_pending = -math.inf
        self.t_adapt = 0.0
        self.adapting = False

    def service_set(self) -> None:
        """Set: apply Coll_ident^(0) at once (eq. 15: Coll0 = Coll_ident^(0)).

        The committed value is applied; a rise still pending (the last ``confirm_s`` of the
        learning) commits later through eq. 16 like any other, or is rolled back by a trip.
        """
        c0 = self.margin * self.committed
        self.coll0 = c0  # eq. 15 (D17: with the margin)
        self.target = c0
        self.t_adapt = 0.0
        self.coll_bias = c0  # eq. 14 at t_adapt = 0
        self.learned = True

    def service_adapt(self) -> None:
        """Adapt: unlock t_adapt, so that Coll_bias becomes a slow function of time (eq. 14)."""
        self.adapting = True

    # --- the always-active block -------------------------------------------------------------
    def update(self, t: float, dt: float, abs_r: float, m_err: float, learn: bool) -> float:
        """One sample; returns S_ident (eq. 12) before this sample's update."""
        s_ident = m_err + self.pending  # eq. 12
        if learn and abs_r > s_ident:  # a virtual (false) collision of the bias block
            self.pending = abs_r - m_err  # eq. 13
            self.t_pending = t
        if self.pending > self.committed and t - self.t_pending >= self.confirm_s:
            self.committed = self.pending
            if self.adapting:
                self.coll0 = self.coll_bias  # eq. 16
                self.t_adapt = 0.0
                self.target = self.margin * self.committed  # Coll_ident^(k) of eq. 14 (D17)
        if self.adapting:
            self.t_adapt += dt
            # eq. 14
            self.coll_bias = self.target + math.exp(-self.t_adapt / self.tau_a) * (
                self.coll0 - self.target
            )
        return s_ident

    def rollback(self) -> None:
        """A main-test trip: forget the Coll_ident rise that is not yet committed."""
        self.pending = self.committed
        self.t_pending = -math.inf

    # --- persistence ------------------------------------------------------------------------
    def snapshot(self) -> JointSensitivity:
        return JointSensitivity(
            coll_bias=self.coll_bias,
            coll0=self.coll0,
            target=self.target,
            coll_ident=self.committed,
            t_adapt=self.t_adapt,
            adapting=self.adapting,
            learned=self.learned,
        )

    def restore(self, s: JointSensitivity) -> None:
        self.coll_bias = s.coll_bias
        self.coll0 = s.coll0
        self.target = s.target
        self.committed = s.coll_ident
        self.pending = s.coll_ident
        self.t_pending = -math.inf
        self.t_adapt = s.t_adapt
        self.adapting = s.adapting
        self.learned = s.learned
