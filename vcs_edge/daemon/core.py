"""The daemon without its loop: :class:`Daemon` turns received frames and clock ticks into stop,
status and counter frames, state files and event files.

The loop that owns the bus (:mod:`vcs_edge.daemon.loop`) calls :meth:`Daemon.handle_message`
for every received frame and :meth:`Daemon.poll` after each receive (timers). Time enters only
as the ``now`` argument (a monotonic clock in the daemon, simulated time in a lock-step demo or
a test); detector time comes from the frame timestamps. Frames leave through ``send``.

On a collision the first stop frame is handed to ``send`` inside :meth:`handle_message`, before
any logging, event recording or file I/O; the K−1 repeats follow from :meth:`poll`.

:class:`Daemon` dispatches frames and timers, and carries out the state machine's actions
(:func:`~.states.transition`); each job is a part with its own module: the stop frames
(:class:`~.stop_sender.StopSender`), the bus (:class:`~.bus_health.BusHealth`, which the loop
asks whether to replace it), the learned state per profile (:class:`~.profiles.Profiles`), the
status and counters frames (:class:`~.heartbeat.Heartbeat`, their content :mod:`~.report`),
the commands, the reset guard, the mute, the input watch and the incidents (event files).
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import can

from vcs_edge.config import Mode, RobotConfig
from vcs_edge.daemon import report
from vcs_edge.daemon.bus_health import BusHealth
from vcs_edge.daemon.commands import COMMAND_INPUT, Commands
from vcs_edge.daemon.events import IoWorker
from vcs_edge.daemon.heartbeat import Heartbeat
from vcs_edge.daemon.incidents import Incidents
from vcs_edge.daemon.input_watch import InputWatch
from vcs_edge.daemon.mute import Mute, MuteBudget
from vcs_edge.daemon.profiles import Profiles
from vcs_edge.daemon.reset_guard import ResetGuard
from vcs_edge.daemon.states import LATCHED, SAMPLE_STATE, SUPERVISED, Action, Input, transition
from vcs_edge.daemon.stop_sender import StopSender, joint_mask
from vcs_edge.daemon.supervisor import RateLimitedLog
from vcs_edge.detector import Decision, Detector, SensitivityState
from vcs_edge.frames import DaemonState, Status, StatusCounters, StopReason
from vcs_edge.pipeline import EventMerger, Pipeline, Step

if TYPE_CHECKING:
    from vcs_edge.daemon.telemetry import Margins

log = logging.getLogger("vcs_edge.daemon")

POLL_MAX_S = 0.05  # poll() runs at least this often (the loop's receive timeout)
_LEARNING = (SensitivityState.INIT, SensitivityState.LEARNING)


class Daemon:
    def __init__(
        self,
        config: RobotConfig,
        send: Callable[[can.Message], None],
        *,
        worker: IoWorker | None = None,
        wall_clock: Callable[[], float] = time.time,
        persist: bool = True,
    ) -> None:
        self.config = config
        self.observe = config.mode is Mode.OBSERVE
        self.protocol = config.protocol_frames()
        pc = config.protocol
        sup = config.supervision
        self.worker = worker if worker is not None else IoWorker()
        self._cmd_key = (self.protocol.command.frame_id, self.protocol.command.is_extended)
        self.pipeline = Pipeline(config.codec(), config.detector, config.pairing)
        self.n_joints = config.n_joints
        self.config_hash = config.config_hash
        self.counts: Counter[str] = Counter()
        self._ratelog = RateLimitedLog(log, sup.log_interval_s)
        self._poll_due = 0.0  # poll() does nothing before this clock time (see _wake)
        self.bus = BusHealth(send, sup, self.counts, self._ratelog, self._wake)
        self.inputs = InputWatch(
            self.pipeline, self.counts, self._ratelog, sup.foreign_tx_fault, sup.input_timeout_s
        )
        self.stops = StopSender(
            self.protocol, pc, sup, self.bus, self.counts, self._ratelog, self._wake,
            observe=self.observe,
        )  # fmt: skip
        self.bus.on_works = self.stops.retry_now
        self.heartbeat = Heartbeat(self.protocol, pc, self.bus, self._status_at, self.counters)
        self.profiles = Profiles(
            config,
            Detector(self.n_joints, config.detector).export_state(),
            self.worker,
            wall_clock,
            persist=persist,
        )
        self.incidents = Incidents(
            config, self.worker, self.counts, wall_clock, self.pipeline, self.stops, self.profiles
        )
        self.recorder = self.incidents.recorder  # the per-sample ring every sample enters
        self._merger = EventMerger(config.events.rearm_s)
        self.mute = Mute(MuteBudget(sup.mute_budget_s, sup.mute_window_s), sup.mute_max_s)
        self.commands = Commands(
            config, self.protocol, self.worker, self.counts, self._ratelog, self.mute,
            persist=persist,
        )  # fmt: skip
        self.reset_guard = ResetGuard()

        self.state = DaemonState.STARTING
        self.armed = False
        self.last_decision: Decision | None = None
        """The decision of the last armed sample the detector tested (not rejected)."""
        self.on_sample: Callable[[Step], object] | None = None
        """Called with every completed cycle's step once the daemon has handled it (after its
        stop frame, if any): a tool's or a test's view of the decision stream."""
        self.samples = 0
        """Paired samples, armed or not (the detector counts only those it tests)."""
        self.metrics_error: str | None = None
        """Why the metrics endpoint could not be served (the daemon runs without it)."""
        self.margins: Margins | None = None
        """Fed every decision's |R|/S_coll when the metrics endpoint is on (telemetry.py)."""
        self._last_step: Step | None = None  # the last sample's (what an incident reports)

    # --- lifecycle -------------------------------------------------------------------------

    @property
    def detector(self) -> Detector:
        return self.pipeline.detector

    @property
    def profile(self) -> int:
        """The active profile."""
        return self.profiles.active

    def start(self, now: float) -> None:
        """Load the learned state and go from STARTING to IDLE (call once the bus is open)."""
        self.profiles.load(self.detector, self.counts, now)
        self.commands.start()
        self.bus.received(now)
        self._apply(Input.READY, now)
        self.heartbeat.start(now)

    def shutdown(self, now: float) -> None:
        """Final state save and event flush (SIGTERM); synchronous."""
        self.recorder.flush()
        self.worker.drain()
        self.profiles.save_now(self.detector)
        self.worker.close()
        log.info("stopped: %s", self.status_line())

    # --- frames ----------------------------------------------------------------------------

    def handle_message(self, msg: can.Message, now: float) -> None:
        self.bus.received(now)
        if msg.is_error_frame:
            detail = self.bus.error_frame(msg, now)
            if detail is not None:
                self.bus_fault(now, detail)
            return
        if (msg.arbitration_id, msg.is_extended_id) == self._cmd_key:
            self._on_command(msg, now)
            return
        pipeline = self.pipeline
        step = pipeline.feed(msg, now)
        if step is not None:
            self._on_step(step, now)  # the stop path: before any log line
            if self.on_sample is not None:
                self.on_sample(step)
        foreign = self.inputs.check(now, sample=step is not None)
        if foreign is not None and self.state is not DaemonState.STARTING:
            # Any state, unarmed included: Armed itself may be what is spoofed (a stop sent to
            # a robot that is really off costs nothing).
            self.fault(StopReason.FAULT_FOREIGN_TX, now, foreign)
        if step is None and pipeline.pairer.fault and self.armed and self.state in SUPERVISED:
            self.fault(
                StopReason.FAULT_INPUT_LOSS,
                now,
                f"{pipeline.pairer.consecutive_incomplete} consecutive incomplete cycles",
            )

    def _on_step(self, step: Step, now: float) -> None:
        d = step.decision
        self.samples += 1
        if d is None or not d.rejected:
            self.inputs.heard_at = now
        self._last_step = step
        if step.armed is not self.armed:
            self.armed = step.armed
            self._poll_due = now  # the input timeout starts or stops applying
            if not step.armed:
                self.inputs.disarmed(now)
        retripped: tuple[int, ...] = ()
        if self.reset_guard.active and (d is not None or not step.armed):
            d, retripped = self.reset_guard.check(d)
        if d is not None and not d.rejected:
            self.last_decision = d
            if not d.warming_up:
                self.reset_guard.tested(d)
        if d is not None and d.any_collision:
            # Muted or observing: merge trips into events (no latch holds them back).
            opens = self._merger.feed(d)
            if opens or not (self.observe or self.state is DaemonState.MUTED):
                self._apply(Input.TRIP, now, reason=StopReason.COLLISION, decision=d)
        if retripped:  # logged after the stop went out
            self.counts["reset_retrips"] += 1
            log.warning(
                "RESET with the residue still above the stop's threshold on joint(s) %s",
                ", ".join(map(str, retripped)),
            )
        if d is None:
            if step.armed:  # an unarmed sample of an armed robot, disarm not confirmed yet
                return
            event = Input.SAMPLE_UNARMED
        elif d.sensitivity in _LEARNING:
            event = Input.SAMPLE_LEARNING
        else:
            event = Input.SAMPLE_ARMED
        # Hot path: a sample that confirms the running state changes nothing (as transition()
        # says for it); skip building the transition.
        if SAMPLE_STATE[event] is not self.state:
            self._apply(event, now)
        if d is not None and self.margins is not None:  # after the stop: never delays it
            self.margins.add(d.ratio)
        self.recorder.add(step, self.state)

    def _on_command(self, msg: can.Message, now: float) -> None:
        starts = (
            Action.START_MUTE in transition(self.state, Input.MUTE, observe=self.observe).actions
        )
        command = self.commands.accept(msg, now, mute_starts=starts)
        if command is not None:
            tr = self._apply(COMMAND_INPUT[command.code], now, argument=command.argument)
            self.commands.applied(command, tr, self.state)
        self._report_soon(now)  # the sender sees the result in the next status frame

    # --- faults (also called by the loop) --------------------------------------------------

    def bus_fault(self, now: float, detail: str) -> None:
        """A bus fault (FAULT_BUS). Further findings of the same outage (until a send succeeds
        again, or a RESET) are logged, not counted as faults again."""
        if not self.bus.finding(now) and (self.state in LATCHED or not self.armed):
            self._ratelog.log(logging.ERROR, "bus-outage", now, "bus still failing: %s", detail)
            return
        self.counts["bus_faults"] += 1
        if not self.armed:
            # The FAULT reaction applies only while armed (a robot with its drives off cannot
            # hit anything): counted, logged, recorded and reconnected, without a latch that a
            # person must reset. A bus still failing once the robot is armed is a FAULT then.
            self.counts["bus_faults_unarmed"] += 1
            self._ratelog.log(
                logging.ERROR, "bus-unarmed", now, "bus fault while not armed: %s", detail
            )
            self._record(Input.FAULT, self.state, StopReason.FAULT_BUS, None, detail, now)
            return
        self.fault(StopReason.FAULT_BUS, now, detail)

    def bus_opened(self, now: float) -> None:
        """A new bus is open: judge it afresh, and send a pending stop frame at once."""
        self.bus.opened(now)
        self.stops.retry_now(now)
        self._wake(now)

    def internal_error(self, now: float, exc: BaseException) -> None:
        self.counts["internal_errors"] += 1
        if self._ratelog.log(logging.ERROR, "internal", now, "internal error: %r", exc):
            log.debug("internal error", exc_info=exc)
        self.fault(StopReason.FAULT_INTERNAL, now, repr(exc))

    def fault(self, reason: StopReason, now: float, detail: str) -> None:
        self.counts[f"fault_{reason.name.lower()}"] += 1
        self._ratelog.log(logging.ERROR, f"fault{reason}", now, "FAULT %s: %s", reason.name, detail)
        if reason is StopReason.FAULT_INPUT_LOSS:
            self.pipeline.input_lost()
        self._apply(Input.FAULT, now, reason=reason, detail=detail)

    # --- the state machine's actions -------------------------------------------------------

    def _apply(
        self,
        event: Input,
        now: float,
        *,
        reason: StopReason | None = None,
        decision: Decision | None = None,
        argument: int = 0,
        detail: str = "",
    ) -> Any:
        before = self.state
        tr = transition(before, event, observe=self.observe)
        actions = tr.actions
        if not actions:
            if tr.state is not before:
                self._changed(before, tr.state, now)
            return tr
        if Action.SEND_STOP in actions:
            assert reason is not None
            self.stops.stop(0 if decision is None else joint_mask(decision), reason, now)
            if decision is not None and reason is StopReason.COLLISION:
                self.reset_guard.stopped(decision)
                self.inputs.collision_stop(now)
        else:
            self.stops.last_sent = False
        self.state = tr.state
        if Action.END_MUTE in actions:
            self.mute.end(now)
        if Action.START_MUTE in actions:
            self.mute.start(now)
            self._wake(now)
        if Action.CLEAR_STOP in actions:
            self.stops.clear()
            self.bus.end_outage()  # a bus still failing after a RESET is a new bus fault
        if Action.RESTART_DETECTOR in actions:
            self.pipeline.restart()
        if Action.GUARD_RESET in actions:
            self.reset_guard.reset(
                after_collision=before is DaemonState.COLLISION, armed=self.armed
            )
        if Action.APPLY_ADAPT in actions:
            self.pipeline.request_adapt()
        if Action.APPLY_PROFILE in actions:
            self.profiles.switch(argument, self.detector)
        if Action.RECORD in actions:
            self._record(event, before, reason, decision, detail, now)
        if tr.state is not before:
            self._changed(before, tr.state, now)
        return tr

    def _changed(self, before: DaemonState, after: DaemonState, now: float) -> None:
        self.state = after
        self._report_soon(now)  # report state changes at once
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
        self.incidents.record(
            event,
            before,
            self.state,
            reason,
            decision,
            detail,
            now,
            last=self.last_decision,
            step=self._last_step,
        )

    # --- timers ----------------------------------------------------------------------------

    def poll(self, now: float) -> None:
        """Run the timers. Cheap when nothing is due: called after every received frame."""
        if now < self._poll_due:
            return
        bus = self.bus
        self.stops.poll(now, bus_down=bus.down)
        if self.state not in LATCHED:
            bus.still_broken()
        self._raise_bus_fault(now)
        silence = self.inputs.silence(now) if self.armed and self.state in SUPERVISED else None
        if silence is not None:
            self.fault(StopReason.FAULT_INPUT_LOSS, now, silence)
        if self.mute.expired(now):
            log.warning("mute time limit reached")
            self._apply(Input.MUTE_EXPIRED, now)
        self.heartbeat.poll(now)
        self._raise_bus_fault(now)  # from a send of this poll
        self.recorder.poll(now)
        self.profiles.maybe_save(self.detector, now)
        self._poll_due = min(self.next_deadline(now), now + POLL_MAX_S)

    @property
    def poll_due(self) -> float:
        """The clock time by which :meth:`poll` must run again: at most :data:`POLL_MAX_S`
        after the last poll, earlier when a timer is due (the loop's receive timeout ends
        there)."""
        return self._poll_due

    def _wake(self, now: float) -> None:
        """A timer was set or moved earlier: the next poll() must run."""
        self._poll_due = now

    def _report_soon(self, now: float) -> None:
        self.heartbeat.soon(now)
        self._wake(now)

    def _raise_bus_fault(self, now: float) -> None:
        detail = self.bus.take_fault()
        if detail is not None:
            self.bus_fault(now, detail)

    def next_deadline(self, now: float) -> float:
        """The clock time by which :meth:`poll` must run again."""
        deadline = min(
            self.heartbeat.deadline(),
            self.profiles.deadline(),
            self.stops.deadline(bus_down=self.bus.down),
        )
        until = self.mute.until
        if until is not None:
            deadline = min(deadline, until)
        if self.armed and self.state in SUPERVISED:
            deadline = min(deadline, self.inputs.silence_deadline())
        return deadline

    # --- status (mod:`.report`) -----------------------------------------------------------

    def status(self) -> Status:
        return report.status(self)

    def _status_at(self, now: float) -> Status:
        """The status frame's content at ``now`` (the heartbeat's)."""
        self.mute.report(now)
        return report.status(self)

    def counters(self) -> StatusCounters:
        return report.counters(self)

    def status_line(self) -> str:
        """One human line (systemd STATUS=, logs)."""
        return report.status_line(self)
