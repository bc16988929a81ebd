"""Bus health: the one owner of what the daemon knows about its bus.

It sends every frame the daemon sends (:meth:`BusHealth.transmit`), judges the bus from the
sends and from the error frames received, and keeps the replacement schedule of a broken bus
(:meth:`supervise`, with the reconnect backoff). The loop owns the bus object: it asks
:meth:`supervise` when to replace it and reports what it did (:meth:`lost`, :meth:`opened`);
the daemon turns a finding into a bus fault (:meth:`take_fault`). As in python-can, where
``BusABC`` keeps the policy and the interface does the I/O.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from enum import Enum, auto

import can

from vcs_edge.config import SupervisionConfig
from vcs_edge.daemon.supervisor import (
    Backoff,
    ErrorKind,
    ErrorRate,
    RateLimitedLog,
    classify_error_frame,
)

log = logging.getLogger("vcs_edge.daemon")

# A bus fault that was not a failed send (bus-off, error-frame rate) ends its outage once the
# bus sends and has been free of findings this long (the error-rate window), so that an error
# storm is one fault and one event, not one per status frame.
OUTAGE_QUIET_S = 1.0


class Care(Enum):
    """What :meth:`BusHealth.supervise` asks of the loop."""

    NONE = auto()
    PROVEN = auto()  # a new bus sent: the reconnect is complete
    REPLACE = auto()  # the broken bus's backoff delay is over: open a new one now


class BusHealth:
    """Sends frames and judges the bus.

    The rule: ``supervision.send_failures_fault`` consecutive failed sends, or one failed send
    while nothing was received for ``supervision.input_timeout_s`` (since the last frame or the
    bus opening), make the bus *broken*: it can neither send nor receive, and the loop replaces
    it. An outage lasts from its first finding to the next successful send (for a bus-off or an
    error storm: once the bus has also been quiet :data:`OUTAGE_QUIET_S`); it is one bus fault.
    """

    def __init__(
        self,
        send: Callable[[can.Message], None],
        supervision: SupervisionConfig,
        counts: Counter[str],
        ratelog: RateLimitedLog,
        wake: Callable[[float], None],
    ) -> None:
        self._send = send
        self._sup = supervision
        self._counts = counts
        self._ratelog = ratelog
        self._wake = wake
        self.on_works: Callable[[float], None] | None = None
        """Called when a send succeeds after failures or on a new bus (a pending stop goes)."""
        self.works = False  # the last send succeeded
        self.broken = False  # neither receiving nor sending: the loop replaces the bus
        self.broken_reason = ""
        self.down = False  # the loop has no bus (reconnecting): sends cannot work
        self._fail_run = 0
        self._last_rx = 0.0  # clock time of the last received frame, or of the bus opening
        self._outage = False
        self._outage_seen = -float("inf")  # the latest finding
        self._pending_fault: str | None = None  # taken by the daemon's next poll
        self._error_rate = ErrorRate()
        self._backoff = Backoff(supervision.reconnect_min_s, supervision.reconnect_max_s)
        self.reopen_at: float | None = None  # replace the broken bus then
        self._probation = False  # a new bus, not yet proven by a successful send
        self.reconnects = 0  # new buses proven by a send
        self.replaced = 0  # broken buses replaced without a receive failure

    # --- what the loop reports -------------------------------------------------------------

    def received(self, now: float) -> None:
        self._last_rx = now

    def lost(self) -> None:
        """The loop closed the bus and is reconnecting: sends fail (still counted) and say
        nothing more about the bus."""
        self.down = True
        self.works = False
        self.reopen_at = None
        self._probation = False

    def opened(self, now: float) -> None:
        """A new bus is open: judge it afresh; it is on probation until a send succeeds."""
        self.down = False
        self.works = False
        self.broken = False
        self.broken_reason = ""
        self._fail_run = 0
        self._last_rx = now
        self._probation = True

    def next_delay(self) -> float:
        """The next reconnect delay (exponential, ``supervision.reconnect_min_s`` to
        ``reconnect_max_s``; reset once a new bus is proven)."""
        return self._backoff.next_delay()

    def needs_care(self) -> bool:
        return self.broken or self.reopen_at is not None or self._probation

    def supervise(self, now: float) -> Care:
        """Prove a new bus, or keep a broken one in service for the backoff delay (it may
        recover: a link set up again) and then have it replaced."""
        if not self.broken:
            if self.reopen_at is not None:
                self.reopen_at = None
                log.warning("the broken bus works again; it is kept")
            if self.works:
                self._backoff.reset()
                if self._probation:
                    self._probation = False
                    self.reconnects += 1
                    return Care.PROVEN
            return Care.NONE
        reopen_at = self.reopen_at
        if reopen_at is None:
            delay = self._backoff.next_delay()
            self.reopen_at = now + delay
            log.error("%s; a new bus in %.2f s", self.broken_reason, delay)
            return Care.NONE
        if now >= reopen_at:
            self.replaced += 1
            return Care.REPLACE
        return Care.NONE

    # --- sends -----------------------------------------------------------------------------

    def transmit(self, msg: can.Message, now: float, *, stop: bool = False) -> bool:
        """Hand ``msg`` to the bus; False (counted, judged) if it did not take it."""
        try:
            self._send(msg)
        except (can.CanError, OSError) as exc:
            self._send_failed(now, exc, stop)
            return False
        if not self.works:
            self._send_ok(now)
        elif self._outage and now - self._outage_seen >= OUTAGE_QUIET_S:
            self._outage = False  # a bus-off or error-rate outage: the bus sends and is quiet
        return True

    def _send_failed(self, now: float, exc: BaseException, stop: bool) -> None:
        """A stop frame that cannot be sent is a bus fault in any case; other sends only once
        the bus is broken. The fault is raised by the daemon's next poll (never from inside a
        transition)."""
        self._counts["send_failures"] += 1
        self.works = False
        self._wake(0.0)
        self._ratelog.log(logging.ERROR, "send", now, "send failed: %s", exc)
        if self.down:
            return  # no bus: the loop is reconnecting; this says nothing new
        self._fail_run += 1
        detail = f"stop frame could not be sent: {exc}" if stop else None
        sup = self._sup
        silent = now - self._last_rx
        if not self.broken and (
            self._fail_run >= sup.send_failures_fault or silent >= sup.input_timeout_s
        ):
            self.broken = True
            self.broken_reason = (
                f"{self._fail_run} consecutive sends failed"
                if self._fail_run >= sup.send_failures_fault
                else f"a send failed and nothing was received for {silent:.3f} s"
            ) + f" (last: {exc})"
            detail = f"bus broken: {self.broken_reason}"
        if detail is not None and self._pending_fault is None:
            self._pending_fault = detail

    def _send_ok(self, now: float) -> None:
        """The first successful send after failures (or on a new bus): the bus works."""
        self.works = True
        self._fail_run = 0
        if self.broken:
            self.broken = False
            log.warning("the bus sends again")
        self._outage = False
        if self.on_works is not None:
            self.on_works(now)

    # --- findings --------------------------------------------------------------------------

    def error_frame(self, msg: can.Message, now: float) -> str | None:
        """Count and log a received error frame; the bus fault it makes, if any."""
        self._counts["error_frames"] += 1
        kind = classify_error_frame(msg)
        rate = self._error_rate.add(now)
        self._ratelog.log(
            logging.WARNING,
            "errframe",
            now,
            "CAN error frame (%s, class 0x%X, data %s)",
            kind.value,
            msg.arbitration_id,
            bytes(msg.data).hex(),
        )
        limit = self._sup.error_frames_fault
        if kind is ErrorKind.BUS_OFF:
            self._counts["bus_off"] += 1
            return "bus-off"
        if limit and rate >= limit:
            return f"{rate} error frames within 1 s"
        return None

    def still_broken(self) -> None:
        """A RESET while the bus is still broken: a new fault, not the same latched outage."""
        if self.broken and not self.down:
            self._pending_fault = f"bus still broken: {self.broken_reason}"

    def take_fault(self) -> str | None:
        """The bus fault found by a send since the last call, if any."""
        detail = self._pending_fault
        self._pending_fault = None
        return detail

    def finding(self, now: float) -> bool:
        """A bus-fault finding: True if it starts an outage, False if one is going on."""
        self._outage_seen = now
        if self._outage:
            return False
        self._outage = True
        return True

    def end_outage(self) -> None:
        """A RESET: a bus still failing after it is a new bus fault."""
        self._outage = False
