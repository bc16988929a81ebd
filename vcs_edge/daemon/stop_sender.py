"""The stop sender: one stop event is K copies under one alive counter (docs/protocol.md).

The first copy goes to the bus at once, inside the call that decided the stop; the K−1 repeats
follow from :meth:`StopSender.poll`, ``protocol.stop.interval_s`` apart. A first copy that the
bus did not take is not reported as sent: the stop stays *pending* and its first copy is tried
again every :data:`STOP_RETRY_S`, and at once when the bus works again, until a bus takes it;
then its K copies go out as scheduled. A failed repeat of the latest stop makes it pending
again, with all K copies (the receiver ignores copies of a counter it has acted on).

:meth:`StopSender.stop` is the state machine's SEND_STOP: it also decides whether a stop goes
out at all (``mode: observe`` and a fault's ``report`` reaction suppress it, counted).
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass

import can

from vcs_edge.config import ProtocolConfig, Reaction, SupervisionConfig
from vcs_edge.daemon.bus_health import BusHealth
from vcs_edge.daemon.supervisor import RateLimitedLog
from vcs_edge.detector import Decision
from vcs_edge.frames import Protocol, StopFrame, StopReason

log = logging.getLogger("vcs_edge.daemon")

STOP_RETRY_S = 0.01  # a pending stop frame's first copy is tried again this often


def joint_mask(decision: Decision) -> int:
    """The stop frame's ``JointMask``: bit j for 0-based joint j tripped."""
    mask = 0
    for j, tripped in enumerate(decision.collision):
        if tripped:
            mask |= 1 << j
    return mask


@dataclass(slots=True)
class StopBurst:
    """One stop event: one alive counter, K copies. ``delivered``: a copy reached a bus."""

    mask: int
    reason: StopReason
    counter: int
    since: float
    delivered: bool = False


class StopSender:
    def __init__(
        self,
        protocol: Protocol,
        config: ProtocolConfig,
        supervision: SupervisionConfig,
        bus: BusHealth,
        counts: Counter[str],
        ratelog: RateLimitedLog,
        wake: Callable[[float], None],
        *,
        observe: bool,
    ) -> None:
        self._encode = protocol.encode_stop
        self._observe = observe
        self._reactions = {
            StopReason.FAULT_INPUT_LOSS: supervision.input_loss_reaction,
            StopReason.FAULT_BUS: supervision.bus_fault_reaction,
            StopReason.FAULT_FOREIGN_TX: supervision.foreign_tx_reaction,
            StopReason.FAULT_INTERNAL: supervision.internal_fault_reaction,
        }
        self._repeats = config.stop_repeats
        self._interval_s = config.stop_interval_s
        self._bus = bus
        self._counts = counts
        self._ratelog = ratelog
        self._wake = wake
        self._counter = 0  # the next event's alive counter (the encoder wraps it)
        self._queue: deque[tuple[float, StopBurst, can.Message]] = deque()
        self._latest: StopBurst | None = None  # the latest stop sent or attempted
        self.pending: StopBurst | None = None  # not (completely) sent yet: retried
        self._retry_at = 0.0
        self.last_reason: StopReason | None = None  # the latest stop's, until a RESET clears it
        self.last_sent = False  # whether the latest SEND_STOP reached a bus

    def stop(self, mask: int, reason: StopReason, now: float) -> None:
        """SEND_STOP: a stop event, unless ``mode: observe`` or the fault's reaction is
        ``report`` (counted as suppressed)."""
        self.last_reason = reason
        suppressed = self._observe or self._reactions.get(reason, Reaction.STOP) is Reaction.REPORT
        if suppressed:
            self.last_sent = False
            self._counts["stops_suppressed"] += 1
            log.warning(
                "would stop (%s, joints mask 0x%X): not sent (%s)",
                reason.name,
                mask,
                "observe mode" if self._observe else "reaction: report",
            )
            return
        self.last_sent = self.send(mask, reason, now)

    def clear(self) -> None:
        """CLEAR_STOP (a RESET): no stop reason; a pending stop is dropped, and reported."""
        self.last_reason = None
        pending = self.pending
        self.pending = None
        if pending is not None:
            self._counts["stops_dropped"] += 1
            log.warning(
                "RESET: the pending stop (%s) is dropped; it never reached a bus",
                pending.reason.name,
            )

    def send(self, mask: int, reason: StopReason, now: float) -> bool:
        """A new stop event; whether its first copy reached the bus."""
        counter = self._counter
        self._counter = counter + 1
        # The first copy is encoded and sent alone, before anything else; the repeats after.
        sent = self._bus.transmit(self._encode(StopFrame(mask, reason, counter, 0)), now, stop=True)
        event = StopBurst(mask, reason, counter, now)
        self._latest = event
        self._wake(now)
        if sent:
            self.pending = None  # superseded: this stop reached the bus
            self._delivered(event, now)
            log.warning("STOP sent: %s, joints mask 0x%X", reason.name, mask)
            return True
        self._counts["stops_failed"] += 1
        self.pending = event
        self._retry_at = now + STOP_RETRY_S
        self._ratelog.log(
            logging.ERROR,
            "stop-failed",
            now,
            "STOP NOT SENT: %s, joints mask 0x%X; pending until a bus takes it",
            reason.name,
            mask,
        )
        return False

    def _delivered(self, event: StopBurst, now: float) -> None:
        """The first copy of ``event`` was sent: count it and schedule its K−1 repeats."""
        if not event.delivered:
            event.delivered = True
            self._counts["stops_sent"] += 1
        encode = self._encode
        for k in range(1, self._repeats):
            msg = encode(StopFrame(event.mask, event.reason, event.counter, k))
            self._queue.append((now + k * self._interval_s, event, msg))
        if self._interval_s == 0:
            self._send_repeats(now)

    def poll(self, now: float, *, bus_down: bool) -> None:
        """Send the repeats that are due, and retry a pending stop when its time has come."""
        if self._queue:
            self._send_repeats(now)
        if self.pending is not None and not bus_down and now >= self._retry_at:
            self._retry(now)

    def deadline(self, *, bus_down: bool) -> float:
        """When :meth:`poll` has work next (infinity: none)."""
        deadline = self._queue[0][0] if self._queue else float("inf")
        if self.pending is not None and not bus_down:
            deadline = min(deadline, self._retry_at)
        return deadline

    def retry_now(self, now: float) -> None:
        """The bus works again (or is new): a pending stop goes at the next poll."""
        self._retry_at = now
        if self.pending is not None:
            self._wake(now)

    def _retry(self, now: float) -> None:
        event = self.pending
        assert event is not None
        msg = self._encode(StopFrame(event.mask, event.reason, event.counter, 0))
        if not self._bus.transmit(msg, now, stop=True):
            self._retry_at = now + STOP_RETRY_S
            return
        self.pending = None
        self._counts["stops_resent"] += 1
        late = not event.delivered
        self._delivered(event, now)
        self._wake(now)
        log.warning(
            "STOP sent%s: %s, joints mask 0x%X (%.3f s after it was due)",
            " (late)" if late else " again (its repeats had failed)",
            event.reason.name,
            event.mask,
            now - event.since,
        )

    def _send_repeats(self, now: float) -> None:
        queue = self._queue
        while queue and queue[0][0] <= now:
            _, event, msg = queue.popleft()
            if self._bus.transmit(msg, now, stop=True) or event is not self._latest:
                continue  # sent, or a repeat of an older, superseded stop
            self._queue = queue = deque(e for e in queue if e[1] is not event)
            if self.pending is None:
                self.pending = event
                self._retry_at = now + STOP_RETRY_S
