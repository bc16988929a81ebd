"""The heartbeat: the status frame at ``protocol.status.rate_hz`` and the counters frame at
``protocol.counters.rate_hz``, each with its own alive counter (the encoder wraps it). A state
change or a command result is reported at once (:meth:`Heartbeat.soon`)."""

from __future__ import annotations

from collections.abc import Callable

from vcs_edge.config import ProtocolConfig
from vcs_edge.daemon.bus_health import BusHealth
from vcs_edge.frames import Protocol, Status, StatusCounters


class Heartbeat:
    def __init__(
        self,
        protocol: Protocol,
        config: ProtocolConfig,
        bus: BusHealth,
        status: Callable[[float], Status],
        counters: Callable[[], StatusCounters],
    ) -> None:
        self._protocol = protocol
        self._bus = bus
        self._status = status  # the status as of ``now``, with :attr:`status_counter`
        self._counters = counters  # the counters, with :attr:`counters_counter`
        self._status_period = 1.0 / config.status_rate_hz
        self._counters_period = 1.0 / config.counters_rate_hz
        self._next_status = 0.0
        self._next_counters = 0.0
        self.status_counter = 0
        self.counters_counter = 0

    def start(self, now: float) -> None:
        self._next_status = now
        self._next_counters = now

    def soon(self, now: float) -> None:
        """Send the status frame at the next poll (a change its reader must see at once)."""
        self._next_status = now

    def deadline(self) -> float:
        return min(self._next_status, self._next_counters)

    def poll(self, now: float) -> None:
        if now >= self._next_status:
            self._next_status = now + self._status_period
            msg = self._protocol.encode_status(self._status(now))
            self.status_counter += 1
            self._bus.transmit(msg, now)
        if now >= self._next_counters:
            self._next_counters = now + self._counters_period
            msg = self._protocol.encode_counters(self._counters())
            self.counters_counter += 1
            self._bus.transmit(msg, now)
