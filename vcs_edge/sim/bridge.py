"""The simulator on a CAN bus: the robot controller's side of the vcs-edge protocol.

:class:`SimBridge` turns each :class:`~vcs_edge.sim.simulation.SimSample` into the DBC's drive
(measured) and feedforward frames of one control cycle (the config's
:class:`~vcs_edge.frames.Codec`: cycle counter, ``Armed``, ``CycleStart``) and sends them on any
python-can bus. It reads the daemon's stop frame back from the bus (decoded and CRC-checked by
the config's :class:`~vcs_edge.frames.Protocol`) and brakes the simulated robot on the first
valid one, recording the simulated time at which it arrived.

Two ways to drive it:

* lock-step (``vcs-edge demo``, tests): call :meth:`SimBridge.step` to run one cycle and send
  its frames, let the daemon handle them, then :meth:`SimBridge.receive` with ``timeout=0``;
  the outcome does not depend on thread scheduling;
* paced (``vcs-edge sim-bridge``, HIL on vcan): :meth:`SimBridge.run` steps the simulation in
  real time (or as fast as possible) and listens for the stop frame between cycles.

Times: a frame carries its sample's time ``SimSample.t`` as timestamp (the start of the cycle,
as in the simulator's CSV, so a replay of that CSV and the bus give the same detector time
line). Only the python-can ``virtual`` bus with ``preserve_timestamps=True`` delivers that
timestamp to the daemon; on SocketCAN the kernel stamps each frame with its receive time, so
the daemon's detector runs on the wall clock there, which the paced mode keeps close to the
simulated time. The bridge's clock is the simulation's: after :meth:`step` it reads
``sim.t``, the end of the cycle just sent, which is also when a stop requested now takes
effect. So ``stop_frame_t`` (the simulated time at which the stop frame was read from the
bus) equals the simulator's ``stop_t``, and ``detection_time_s = stop_frame_t − first_contact_t``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import can

from vcs_edge.errors import ConfigError
from vcs_edge.frames import Codec, FrameRejected, Protocol, StopFrame, can_filters_for

if TYPE_CHECKING:
    from vcs_edge.sim.simulation import SimSample, Simulation

log = logging.getLogger("vcs_edge.sim.bridge")

RESYNC_LAG_S = 0.1  # real-time pacing: this far behind the schedule, drop the lag (no burst)


def stop_filters(protocol: Protocol) -> list[Any]:
    """python-can receive filters for the bridge's bus: the stop frame only."""
    return can_filters_for([(protocol.stop.frame_id, protocol.stop.is_extended)])


@dataclass(frozen=True)
class BridgeResult:
    """The outcome of a bridged run (times in simulated seconds)."""

    first_contact_t: float | None
    stop_frame_t: float | None
    """Simulated time at which the first valid stop frame was read from the bus."""
    stop: StopFrame | None
    """That stop frame, decoded."""
    stop_data: bytes | None
    """Its payload as received (CRC in byte 0)."""
    cycles: int
    frames_sent: int
    armed: bool
    stops_rejected: int
    """Frames on the stop ID that failed the DLC, CRC or range check (ignored)."""
    send_errors: int
    overruns: int
    """Real-time pacing only: times the run fell more than 0.1 s behind the wall clock."""

    @property
    def detection_time_s(self) -> float | None:
        """``stop_frame_t − first_contact_t``; None without both, or for a stop before contact."""
        if self.first_contact_t is None or self.stop_frame_t is None:
            return None
        if self.stop_frame_t < self.first_contact_t:
            return None
        return self.stop_frame_t - self.first_contact_t

    @property
    def joints(self) -> list[int]:
        """1-based joints of the stop frame's joint mask."""
        if self.stop is None:
            return []
        return [j + 1 for j in range(16) if self.stop.joint_mask >> j & 1]

    def as_json(self) -> dict[str, Any]:
        """The ``{"event": "sim", ...}`` object of ``vcs-edge sim-bridge --json``."""
        return {
            "event": "sim",
            "first_contact_t": _round(self.first_contact_t),
            "stop_frame_t": _round(self.stop_frame_t),
            "detection_time_s": _round(self.detection_time_s),
            "cycles": self.cycles,
            "frames_sent": self.frames_sent,
            "armed": self.armed,
        }


def _round(value: float | None) -> float | None:
    return None if value is None else round(value, 6)


class SimBridge:
    """One simulated robot controller on a python-can bus.

    ``bus`` must deliver the daemon's stop frames to this bridge (open it with
    :func:`stop_filters` to skip everything else); on the python-can ``virtual`` bus open it with
    ``preserve_timestamps=True`` so that the frames keep the simulated time.
    """

    def __init__(
        self,
        sim: Simulation,
        codec: Codec,
        protocol: Protocol,
        bus: can.BusABC,
        *,
        armed: bool = True,
    ) -> None:
        if codec.layout.n_joints != sim.n_joints:
            raise ConfigError(
                f"the config maps {codec.layout.n_joints} joints, the simulated arm has "
                f"{sim.n_joints}"
            )
        self.sim = sim
        self.codec = codec
        self.protocol = protocol
        self.bus = bus
        self.armed = armed
        self.cycles = 0
        self.frames_sent = 0
        self.send_errors = 0
        self.stops_rejected = 0
        self.overruns = 0
        self.stop: StopFrame | None = None
        self.stop_data: bytes | None = None
        self.stop_frame_t: float | None = None
        self.last_sample: SimSample | None = None
        self._stop_key = (protocol.stop.frame_id, protocol.stop.is_extended)

    # --- one cycle -------------------------------------------------------------------------

    def step(self) -> SimSample:
        """Run one control cycle and send its frames (measured and feedforward)."""
        sample = self.sim.step()
        self.send_cycle(sample)
        return sample

    def send_cycle(self, sample: SimSample) -> None:
        msgs = self.codec.encode_cycle(
            sample.measured,
            sample.feedforward,
            counter=self.cycles,
            armed=self.armed,
            cycle_start=sample.cycle_start,
            t=sample.t,
        )
        send = self.bus.send
        for msg in msgs:
            try:
                send(msg)
            except can.CanError as exc:
                self.send_errors += 1
                if self.send_errors == 1 or self.send_errors % 1000 == 0:
                    log.warning("send failed (%d so far): %s", self.send_errors, exc)
                continue
            self.frames_sent += 1
        self.cycles += 1
        self.last_sample = sample

    # --- the stop frame --------------------------------------------------------------------

    def handle(self, msg: can.Message) -> StopFrame | None:
        """Check one received frame; the first valid stop frame brakes the robot and is
        returned. Frames on other IDs, repeats and later stops return None."""
        if msg.is_error_frame or (msg.arbitration_id, msg.is_extended_id) != self._stop_key:
            return None
        try:
            stop = self.protocol.decode_stop(msg)
        except FrameRejected as exc:
            self.stops_rejected += 1
            log.warning("stop frame ignored: %s", exc)
            return None
        if self.stop is not None:
            return None  # a repeat, or a later stop: the robot is braking already
        self.stop = stop
        self.stop_data = bytes(msg.data)
        self.stop_frame_t = self.sim.t
        self.sim.request_stop(f"stop frame ({stop.reason.name}, mask 0x{stop.joint_mask:X})")
        log.info(
            "stop frame at t=%.4f s: %s, joints mask 0x%X",
            self.stop_frame_t,
            stop.reason.name,
            stop.joint_mask,
        )
        return stop

    def receive(self, timeout: float = 0.0) -> StopFrame | None:
        """Read frames until the bus is empty (``timeout=0``) or ``timeout`` seconds have
        passed; returns the stop frame that braked the robot if it arrived in this call."""
        deadline = time.monotonic() + timeout
        found: StopFrame | None = None
        while True:
            remaining = max(0.0, deadline - time.monotonic()) if timeout > 0 else 0.0
            msg = self.bus.recv(remaining)
            if msg is None:
                if timeout <= 0 or time.monotonic() >= deadline:
                    return found
                continue
            stop = self.handle(msg)
            if stop is not None:
                found = stop

    # --- a whole run -----------------------------------------------------------------------

    def run(
        self,
        duration: float,
        *,
        realtime: bool = True,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> BridgeResult:
        """Step ``duration`` seconds of robot time, sending each cycle's frames and listening
        for the stop frame. ``realtime``: one cycle per period of the wall clock (the sim must
        be built with ``Pacing.FAST``; the bridge paces it and receives while it waits);
        otherwise as fast as possible. ``should_stop`` ends the run early (signals)."""
        n = max(0, math.ceil(duration * self.sim.rate_hz - 1e-9))
        period = self.sim.period
        start = time.monotonic()
        k0 = 0
        for k in range(n):
            if should_stop():
                break
            self.step()
            if not realtime:
                self.receive(0.0)
                continue
            deadline = start + (k + 1 - k0) * period
            lag = time.monotonic() - deadline
            if lag > RESYNC_LAG_S:
                self.overruns += 1
                log.log(
                    logging.WARNING if self.overruns == 1 else logging.DEBUG,
                    "%.3f s behind real time at t=%.3f s: resynchronised (overrun %d)",
                    lag,
                    self.sim.t,
                    self.overruns,
                )
                start, k0 = time.monotonic(), k + 1
                self.receive(0.0)
                continue
            # Listen for the stop frame until this cycle's period is over.
            self.receive(max(0.0, deadline - time.monotonic()))
        self.receive(0.0)
        return self.result()

    def result(self) -> BridgeResult:
        return BridgeResult(
            first_contact_t=self.sim.result.first_contact_t,
            stop_frame_t=self.stop_frame_t,
            stop=self.stop,
            stop_data=self.stop_data,
            cycles=self.cycles,
            frames_sent=self.frames_sent,
            armed=self.armed,
            stops_rejected=self.stops_rejected,
            send_errors=self.send_errors,
            overruns=self.overruns,
        )


__all__ = ["BridgeResult", "SimBridge", "stop_filters"]
