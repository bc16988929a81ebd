"""Frames -> pairing -> detector: the one path shared by the daemon and CAN-log replay.

Pure logic, no I/O and no clock (times come from the frame timestamps). The daemon adds the
state machine, the stop frame and the timers around it (:mod:`vcs_edge.daemon`); the CAN-log
replay (:mod:`vcs_edge.replay.canlog`) feeds recorded frames through the same object.

Time: the detector runs on :class:`~vcs_edge.frames.timebase.TimeBase`'s placed time (equal to
the frame stamps until a stamp steps, freezes or bunches), never on a wall-clock stamp that can
step; :attr:`Step.t` holds it. What is reported to a user (events, logs) stays the frame stamp.

Arming: the controller's ``armed`` signal says whether the drives are on. Unarmed samples are
not given to the detector (drives off is not a work cycle: it must not be learned), and each
arming restarts the detector's signal chain so that the warm-up of Remark 2 follows it. An
armed robot counts as disarmed after ``pairing.disarm_after`` unarmed cycles in a row; until
then its unarmed samples are skipped but it stays armed (:attr:`Step.armed`), so a stray
Armed = 0 cycle costs a sample, not a warm-up. A disarm accepted while the detector saw a
joint move (its last motion state not STEADY) is counted in :attr:`Pipeline.disarms_moving`.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import can

from vcs_edge.detector import Decision, Detector, DetectorParams, MotionState
from vcs_edge.detector.merger import EventMerger
from vcs_edge.frames import (
    Codec,
    FramePart,
    FrameRejected,
    PairedSample,
    Pairer,
    PairingConfig,
    RejectReason,
)
from vcs_edge.frames.timebase import TimeBase


@dataclass(slots=True)
class Step:
    """One completed control cycle: the paired ``sample`` and the detector's ``decision``
    (``None`` while the robot is not armed, or for an unarmed sample of an armed robot whose
    disarm is not confirmed yet). ``t``: the sample's placed time (the detector's time;
    ``sample.t`` is the frame stamp). ``armed``: the robot counts as armed. ``armed_edge``:
    this sample is the first armed one after start, a disarm or an input loss (the detector
    was restarted). Read-only by convention (not ``frozen``: one per control cycle)."""

    sample: PairedSample
    decision: Decision | None
    t: float
    armed: bool
    armed_edge: bool = False


class Pipeline:
    """Feed every received frame to :meth:`feed`; it returns a :class:`Step` per complete cycle.

    Rejected frames (unknown ID, wrong DLC, out of range, ...) are counted by reason in
    :attr:`rejected` and never raise; :attr:`last_reject` holds the latest, for rate-limited
    logging. Frames the pairer drops as unconfirmed counter jumps
    (``Pairer.stats().counter_jumps``, :attr:`RejectReason.COUNTER_JUMP`) are rejected frames
    too: they are counted here, in :attr:`rejected_total`, and become :attr:`last_reject`.
    """

    def __init__(
        self,
        codec: Codec,
        params: DetectorParams,
        pairing: PairingConfig | None = None,
        *,
        detector: Detector | None = None,
    ) -> None:
        self.codec = codec
        self.pairer = Pairer(codec.layout, pairing)
        self.detector = detector or Detector(codec.layout.n_joints, params)
        self.n_joints = codec.layout.n_joints
        self.frames = 0
        self.rejected: Counter[RejectReason] = Counter()
        self.rejected_total = 0
        self.last_reject: FrameRejected | None = None
        self._pairer_reject: FrameRejected | None = None  # the pairer's last one, counted
        self._jumps_counted = 0
        self.armed = False
        self._adapt_pending = False
        self._adapt_at: float | None = None
        self.timebase = TimeBase()
        self._disarm_after = self.pairer.config.disarm_after
        self._unarmed_run = 0
        self._last_motion: tuple[MotionState, ...] = ()
        self.disarms_moving = 0
        """Disarms accepted while the detector last saw a joint move (reported, not a fault)."""
        self._counted = codec.layout.counter_modulus is not None
        self._resyncs = 0  # the pairer's resync count at the last sample

    @classmethod
    def from_config(cls, config: object) -> Pipeline:
        """Build from a :class:`~vcs_edge.config.RobotConfig`."""
        from vcs_edge.config import RobotConfig

        assert isinstance(config, RobotConfig)
        return cls(config.codec(), config.detector, config.pairing)

    def request_adapt(self) -> None:
        """The paper's AdaptReq: passed to the detector with the next armed sample."""
        self._adapt_pending = True

    def request_adapt_at(self, t: float) -> None:
        """AdaptReq with the first armed sample at or after time ``t`` (a replay's
        ``--adapt-at``: the same sample a CSV replay gives it to, so that a cycle-start marker
        on that sample begins the learning's first cycle in both)."""
        self._adapt_at = t

    def restart(self) -> None:
        """Treat the next armed sample as an arming (restart the chain, warm up again)."""
        self.armed = False

    def input_lost(self) -> None:
        """Forget open cycles and arming after an input loss."""
        self.pairer.flush()
        self._resyncs = -1  # the pairer forgot its counter history: cycles unknown
        if self.pairer.last_reject is not self._pairer_reject:
            self._count_pairer_rejects()
        self.armed = False

    def feed(self, msg: can.Message, rx: float | None = None) -> Step | None:
        """``rx``: the receive time on CLOCK_MONOTONIC (the daemon's; ``None`` in a replay),
        which the time base checks a stamp interval across a pairer resync against."""
        self.frames += 1
        try:
            part = self.codec.decode(msg)
        except FrameRejected as exc:
            self._reject(exc)
            return None
        return self._pair(part, rx)

    def feed_frame(
        self, frame_id: int, is_extended: bool, data: bytes | bytearray, t: float
    ) -> Step | None:
        """:meth:`feed` of a classic data frame given by its fields, stamped ``t`` (a log
        replay's, which builds no :class:`can.Message`; ``rx`` is ``None``)."""
        self.frames += 1
        try:
            part = self.codec.decode_frame(frame_id, is_extended, data, t)
        except FrameRejected as exc:
            self._reject(exc)
            return None
        return self._pair(part, None)

    def _reject(self, exc: FrameRejected) -> None:
        self.rejected[exc.reason] += 1
        self.rejected_total += 1
        self.last_reject = exc

    def _pair(self, part: FramePart, rx: float | None) -> Step | None:
        pairer = self.pairer
        sample = pairer.push(part)
        if pairer.last_reject is not self._pairer_reject:  # a held frame was dropped
            self._count_pairer_rejects()
        if sample is None:
            return None
        return self.step(sample, rx)

    def _count_pairer_rejects(self) -> None:
        pairer = self.pairer
        self._pairer_reject = pairer.last_reject
        jumps = pairer.stats().counter_jumps
        n = jumps - self._jumps_counted
        if n > 0:
            self._jumps_counted = jumps
            self.rejected[RejectReason.COUNTER_JUMP] += n
            self.rejected_total += n
            self.last_reject = pairer.last_reject

    def step(self, sample: PairedSample, rx: float | None = None) -> Step:
        """Run one paired sample (also used by replays that pair elsewhere)."""
        cycles: int | None = None
        resyncs = self.pairer.resyncs
        if self._counted and resyncs == self._resyncs:
            cycles = sample.gap + 1  # the pairer counted them: no resync since the last sample
        self._resyncs = resyncs
        t = self.timebase.place(sample.t, cycles, rx)
        if not sample.armed:
            if self.armed:
                self._unarmed_run += 1
                if self._unarmed_run < self._disarm_after:
                    return Step(sample, None, t, True)  # not confirmed: still armed
                if any(m is not MotionState.STEADY for m in self._last_motion):
                    self.disarms_moving += 1
            self.armed = False
            return Step(sample, None, t, False)
        self._unarmed_run = 0
        edge = not self.armed
        if edge:
            self.detector.restart()
            self.armed = True
        adapt = self._adapt_pending
        self._adapt_pending = False
        if self._adapt_at is not None and sample.t >= self._adapt_at:
            adapt = True
            self._adapt_at = None
        decision = self.detector.step_values(
            t, sample.measured, sample.feedforward, adapt, sample.cycle_start
        )
        self._last_motion = decision.motion
        return Step(sample, decision, t, True, edge)


__all__ = ["EventMerger", "Pipeline", "Step"]  # EventMerger: the one merge rule (detector.merger)
