"""The daemon's state machine at work: :func:`~.states.transition` says what an input does,
:class:`Machine` does it on the daemon's parts (send or suppress the stop, start or end the
mute, restart the detector, switch the profile, record the incident, ...). Faults enter here
too, from the dispatcher and from the loop; the bus-fault rule (once per outage, and no latch
while the robot is not armed) is decided here."""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable

from vcs_edge.daemon.bus_health import BusHealth
from vcs_edge.daemon.heartbeat import Heartbeat
from vcs_edge.daemon.incidents import Incidents
from vcs_edge.daemon.input_watch import InputWatch
from vcs_edge.daemon.mute import Mute
from vcs_edge.daemon.profiles import Profiles
from vcs_edge.daemon.reset_guard import ResetGuard
from vcs_edge.daemon.states import LATCHED, Action, Input, Transition, transition
from vcs_edge.daemon.stop_sender import StopSender, joint_mask
from vcs_edge.daemon.supervisor import RateLimitedLog
from vcs_edge.detector import Decision
from vcs_edge.frames import DaemonState, StopReason
from vcs_edge.pipeline import Pipeline, Step

log = logging.getLogger("vcs_edge.daemon")


class Machine:
    def __init__(
        self,
        *,
        observe: bool,
        counts: Counter[str],
        ratelog: RateLimitedLog,
        pipeline: Pipeline,
        bus: BusHealth,
        stops: StopSender,
        inputs: InputWatch,
        mute: Mute,
        reset_guard: ResetGuard,
        profiles: Profiles,
        incidents: Incidents,
        heartbeat: Heartbeat,
        wake: Callable[[float], None],
    ) -> None:
        self.observe = observe
        self._counts = counts
        self._ratelog = ratelog
        self._pipeline = pipeline
        self._bus = bus
        self._stops = stops
        self._inputs = inputs
        self._mute = mute
        self._reset_guard = reset_guard
        self._profiles = profiles
        self._incidents = incidents
        self._heartbeat = heartbeat
        self._wake = wake
        self.state = DaemonState.STARTING
        self.armed = False
        """The robot counts as armed (the dispatcher sets it from each sample)."""
        self.last_decision: Decision | None = None
        """The decision of the last armed sample the detector tested (not rejected)."""
        self.last_step: Step | None = None
        """The last sample's step (what an incident reports)."""

    def apply(
        self,
        event: Input,
        now: float,
        *,
        reason: StopReason | None = None,
        decision: Decision | None = None,
        argument: int = 0,
        detail: str = "",
    ) -> Transition:
        before = self.state
        tr = transition(before, event, observe=self.observe)
        actions = tr.actions
        if not actions:
            if tr.state is not before:
                self._changed(before, tr.state, now)
            return tr
        stops = self._stops
        if Action.SEND_STOP in actions:  # first: the stop path
            assert reason is not None
            stops.stop(0 if decision is None else joint_mask(decision), reason, now)
            if decision is not None and reason is StopReason.COLLISION:
                self._reset_guard.stopped(decision)
                self._inputs.collision_stop(now)
        else:
            stops.last_sent = False
        self.state = tr.state
        if Action.END_MUTE in actions:
            self._mute.end(now)
        if Action.START_MUTE in actions:
            self._mute.start(now)
            self._wake(now)
        if Action.CLEAR_STOP in actions:
            stops.clear()
            self._bus.end_outage()  # a bus still failing after a RESET is a new bus fault
        if Action.RESTART_DETECTOR in actions:
            self._pipeline.restart()
        if Action.GUARD_RESET in actions:
            self._reset_guard.reset(
                after_collision=before is DaemonState.COLLISION, armed=self.armed
            )
        if Action.APPLY_ADAPT in actions:
            self._pipeline.request_adapt()
        if Action.APPLY_PROFILE in actions:
            self._profiles.switch(argument, self._pipeline.detector)
        if Action.RECORD in actions:
            self._record(event, before, reason, decision, detail, now)
        if tr.state is not before:
            self._changed(before, tr.state, now)
        return tr

    def report_soon(self, now: float) -> None:
        """The status frame goes at the next poll (a change its reader must see at once)."""
        self._heartbeat.soon(now)
        self._wake(now)

    def _changed(self, before: DaemonState, after: DaemonState, now: float) -> None:
        self.state = after
        self.report_soon(now)
        level = logging.WARNING if after in LATCHED else logging.INFO
        log.log(level, "state %s -> %s", before.name, after.name)

    def _record(
        self,
        event: Input,
        before: DaemonState,
        reason: StopReason | None,
        decision: Decision | None,
        detail: str,
        now: float,
    ) -> None:
        self._incidents.record(
            event, before, self.state, reason, decision, detail, now,
            last=self.last_decision, step=self.last_step,
        )  # fmt: skip

    # --- faults -------------------------------------------------------------------------------

    def fault(self, reason: StopReason, now: float, detail: str) -> None:
        self._counts[f"fault_{reason.name.lower()}"] += 1
        self._ratelog.log(logging.ERROR, f"fault{reason}", now, "FAULT %s: %s", reason.name, detail)
        if reason is StopReason.FAULT_INPUT_LOSS:
            self._pipeline.input_lost()
        self.apply(Input.FAULT, now, reason=reason, detail=detail)

    def bus_fault(self, now: float, detail: str) -> None:
        """A bus fault (FAULT_BUS). Further findings of the same outage (until a send succeeds
        again, or a RESET) are logged, not counted as faults again."""
        if not self._bus.finding(now) and (self.state in LATCHED or not self.armed):
            self._ratelog.log(logging.ERROR, "bus-outage", now, "bus still failing: %s", detail)
            return
        self._counts["bus_faults"] += 1
        if not self.armed:
            # The FAULT reaction applies only while armed (a robot with its drives off cannot
            # hit anything): counted, logged, recorded and reconnected, without a latch that a
            # person must reset. A bus still failing once the robot is armed is a FAULT then.
            self._counts["bus_faults_unarmed"] += 1
            self._ratelog.log(
                logging.ERROR, "bus-unarmed", now, "bus fault while not armed: %s", detail
            )
            self._record(Input.FAULT, self.state, StopReason.FAULT_BUS, None, detail, now)
            return
        self.fault(StopReason.FAULT_BUS, now, detail)

    def internal_error(self, now: float, exc: BaseException) -> None:
        self._counts["internal_errors"] += 1
        if self._ratelog.log(logging.ERROR, "internal", now, "internal error: %r", exc):
            log.debug("internal error", exc_info=exc)
        self.fault(StopReason.FAULT_INTERNAL, now, repr(exc))
