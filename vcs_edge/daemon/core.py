"""The daemon without its loop: :class:`Daemon` turns received frames and clock ticks into stop,
status and counter frames, state files and event files.

The loop that owns the bus (:mod:`vcs_edge.daemon.loop`) calls :meth:`Daemon.handle_message`
for every received frame and :meth:`Daemon.poll` after each receive (timers). Time enters only
as the ``now`` argument (a monotonic clock in the daemon, simulated time in a lock-step demo or
a test); detector time comes from the frame timestamps. Frames leave through ``send``.

On a collision the first stop frame is handed to ``send`` inside :meth:`handle_message`, before
any logging, event recording or file I/O; the K−1 repeats follow from :meth:`poll`.

:class:`Daemon` dispatches frames and timers to its parts, each with one job and its own
module: the state machine at work (:class:`~.machine.Machine`: the actions, the faults), the
stop frames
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
from typing import TYPE_CHECKING

import can

from vcs_edge.config import Mode, RobotConfig
from vcs_edge.daemon import report
from vcs_edge.daemon.bus_health import BusHealth
from vcs_edge.daemon.commands import COMMAND_INPUT, Commands
from vcs_edge.daemon.events import IoWorker
from vcs_edge.daemon.heartbeat import Heartbeat
from vcs_edge.daemon.incidents import Incidents
from vcs_edge.daemon.input_watch import InputWatch
from vcs_edge.daemon.machine import Machine
from vcs_edge.daemon.mute import Mute, MuteBudget
from vcs_edge.daemon.profiles import Profiles
from vcs_edge.daemon.reset_guard import ResetGuard
from vcs_edge.daemon.states import LATCHED, SAMPLE_STATE, SUPERVISED, Action, Input, transition
from vcs_edge.daemon.stop_sender import StopSender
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
        self.protocol = protocol = config.protocol_frames()
        pc = config.protocol
        sup = config.supervision
        self.worker = worker = worker if worker is not None else IoWorker()
        self._cmd_key = (protocol.command.frame_id, protocol.command.is_extended)
        self.pipeline = Pipeline(config.codec(), config.detector, config.pairing)
        self.n_joints = config.n_joints
        self.config_hash = config.config_hash
        self.counts: Counter[str] = Counter()
        ratelog = RateLimitedLog(log, sup.log_interval_s)
        self._poll_due = 0.0  # poll() does nothing before this clock time (see _wake)
        self.bus = BusHealth(send, sup, self.counts, ratelog, self._wake)
        self.inputs = InputWatch(
            self.pipeline, self.counts, ratelog, sup.foreign_tx_fault, sup.input_timeout_s
        )
        self.stops = StopSender(
            protocol, pc, sup, self.bus, self.counts, ratelog, self._wake, observe=self.observe
        )
        self.bus.on_works = self.stops.retry_now
        self.heartbeat = Heartbeat(protocol, pc, self.bus, self._status_at, self.counters)
        fresh = Detector(self.n_joints, config.detector).export_state()
        self.profiles = Profiles(config, fresh, worker, wall_clock, persist=persist)
        self.incidents = Incidents(
            config, worker, self.counts, wall_clock, self.pipeline, self.stops, self.profiles
        )
        self.recorder = self.incidents.recorder  # the per-sample ring every sample enters
        self._merger = EventMerger(config.events.rearm_s)
        self.mute = Mute(MuteBudget(sup.mute_budget_s, sup.mute_window_s), sup.mute_max_s)
        self.commands = Commands(
            config, protocol, worker, self.counts, ratelog, self.mute, persist=persist
        )
        self.reset_guard = ResetGuard()
        self.machine = Machine(
            observe=self.observe, counts=self.counts, ratelog=ratelog, pipeline=self.pipeline,
            bus=self.bus, stops=self.stops, inputs=self.inputs, mute=self.mute,
            reset_guard=self.reset_guard, profiles=self.profiles, incidents=self.incidents,
            heartbeat=self.heartbeat, wake=self._wake,
        )  # fmt: skip
        self.on_sample: Callable[[Step], object] | None = None
        """Called with every completed cycle's step once the daemon has handled it (after its
        stop frame, if any): a tool's or a test's view of the decision stream."""
        self.samples = 0
        """Paired samples, armed or not (the detector counts only those it tests)."""
        self.metrics_error: str | None = None
        """Why the metrics endpoint could not be served (the daemon runs without it)."""
        self.margins: Margins | None = None
        """Fed every decision's |R|/S_coll when the metrics endpoint is on (telemetry.py)."""

    @property
    def state(self) -> DaemonState:
        return self.machine.state

    @property
    def armed(self) -> bool:
        return self.machine.armed

    @property
    def last_decision(self) -> Decision | None:
        return self.machine.last_decision

    @property
    def detector(self) -> Detector:
        return self.pipeline.detector

    @property
    def profile(self) -> int:
        """The active profile."""
        return self.profiles.active

    # --- lifecycle -------------------------------------------------------------------------

    def start(self, now: float) -> None:
        """Load the learned state and go from STARTING to IDLE (call once the bus is open)."""
        self.profiles.load(self.detector, self.counts, now)
        self.commands.start()
        self.bus.received(now)
        self.machine.apply(Input.READY, now)
        self.heartbeat.start(now)

    def shutdown(self, now: float) -> None:
        """Final state save and event flush (SIGTERM); synchronous."""
        self.recorder.flush()
        self.worker.drain()
        self.profiles.save_now(self.detector)
        self.worker.close()
        log.info("stopped: %s", self.status_line())

    def bus_opened(self, now: float) -> None:
        """A new bus is open: judge it afresh, and send a pending stop frame at once."""
        self.bus.opened(now)
        self.stops.retry_now(now)
        self._wake(now)

    # --- frames ----------------------------------------------------------------------------

    def handle_message(self, msg: can.Message, now: float) -> None:
        self.bus.received(now)
        machine = self.machine
        if msg.is_error_frame:
            detail = self.bus.error_frame(msg, now)
            if detail is not None:
                machine.bus_fault(now, detail)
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
        if foreign is not None and machine.state is not DaemonState.STARTING:
            # Any state, unarmed included: Armed itself may be what is spoofed (a stop sent to
            # a robot that is really off costs nothing).
            machine.fault(StopReason.FAULT_FOREIGN_TX, now, foreign)
        if step is None and pipeline.pairer.fault and self._supervised():
            incomplete = pipeline.pairer.consecutive_incomplete
            machine.fault(
                StopReason.FAULT_INPUT_LOSS, now, f"{incomplete} consecutive incomplete cycles"
            )

    def _on_step(self, step: Step, now: float) -> None:
        machine = self.machine
        d = step.decision
        self.samples += 1
        if d is None or not d.rejected:
            self.inputs.heard_at = now
        machine.last_step = step
        if step.armed is not machine.armed:
            machine.armed = step.armed
            self._poll_due = now  # the input timeout starts or stops applying
            if not step.armed:
                self.inputs.disarmed(now)
        retripped: tuple[int, ...] = ()
        if self.reset_guard.active and (d is not None or not step.armed):
            d, retripped = self.reset_guard.check(d)
        if d is not None and not d.rejected:
            machine.last_decision = d
            if not d.warming_up:
                self.reset_guard.tested(d)
            else:
                self.inputs.warming_up(now)
        if d is not None and d.any_collision:
            # Muted or observing: merge trips into events (no latch holds them back).
            opens = self._merger.feed(d)
            if opens or not (self.observe or machine.state is DaemonState.MUTED):
                machine.apply(Input.TRIP, now, reason=StopReason.COLLISION, decision=d)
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
        if SAMPLE_STATE[event] is not machine.state:
            machine.apply(event, now)
        if d is not None and self.margins is not None:  # after the stop: never delays it
            self.margins.add(d.ratio)
        self.recorder.add(step, machine.state)

    def _on_command(self, msg: can.Message, now: float) -> None:
        machine = self.machine
        mute = transition(machine.state, Input.MUTE, observe=self.observe)
        command = self.commands.accept(msg, now, mute_starts=Action.START_MUTE in mute.actions)
        if command is not None:
            tr = machine.apply(COMMAND_INPUT[command.code], now, argument=command.argument)
            self.commands.applied(command, tr, machine.state)
        machine.report_soon(now)  # the sender sees the result in the next status frame

    def _supervised(self) -> bool:
        """Whether the input timeout and input loss apply (armed and monitoring)."""
        return self.machine.armed and self.machine.state in SUPERVISED

    # --- timers ----------------------------------------------------------------------------

    def poll(self, now: float) -> None:
        """Run the timers. Cheap when nothing is due: called after every received frame."""
        if now < self._poll_due:
            return
        bus = self.bus
        machine = self.machine
        self.stops.poll(now, bus_down=bus.down)
        if machine.state not in LATCHED:
            bus.still_broken()
        self._raise_bus_fault(now)
        silence = self.inputs.silence(now) if self._supervised() else None
        if silence is not None:
            machine.fault(StopReason.FAULT_INPUT_LOSS, now, silence)
        if self.mute.expired(now):
            log.warning("mute time limit reached")
            machine.apply(Input.MUTE_EXPIRED, now)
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

    def _raise_bus_fault(self, now: float) -> None:
        detail = self.bus.take_fault()
        if detail is not None:
            self.machine.bus_fault(now, detail)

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
        if self._supervised():
            deadline = min(deadline, self.inputs.silence_deadline())
        return deadline

    # --- status (:mod:`.report`) -----------------------------------------------------------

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
