"""Supervision helpers: rate-limited logging, error-frame classification, reconnect backoff.

All pure or clock-injected; the daemon core decides what a finding means (FAULT, counters).
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass
from enum import Enum

import can

# SocketCAN error classes (linux/can/error.h), in the ID of an error frame. python-can reports
# them as ``arbitration_id`` of a message with ``is_error_frame``; ``bus.state`` is not
# maintained by the socketcan interface, so the daemon reads these instead.
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CRTL_RX_PASSIVE = 0x10  # data[1] of a CRTL error
CAN_ERR_CRTL_TX_PASSIVE = 0x20


class ErrorKind(Enum):
    BUS_OFF = "bus-off"
    PASSIVE = "error-passive"
    RESTARTED = "restarted"
    OTHER = "error"


def classify_error_frame(msg: can.Message) -> ErrorKind:
    cls = msg.arbitration_id
    if cls & CAN_ERR_BUSOFF:
        return ErrorKind.BUS_OFF
    if cls & CAN_ERR_RESTARTED:
        return ErrorKind.RESTARTED
    passive = CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE
    if cls & CAN_ERR_CRTL and len(msg.data) > 1 and msg.data[1] & passive:
        return ErrorKind.PASSIVE
    return ErrorKind.OTHER


class RateLimitedLog:
    """Logs a message per key at most once per ``interval_s`` (clock time), with the number of
    occurrences suppressed in between. Every occurrence is still counted by the caller."""

    def __init__(self, logger: logging.Logger, interval_s: float) -> None:
        self.logger = logger
        self.interval_s = interval_s
        self._next: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def log(self, level: int, key: str, now: float, msg: str, *args: object) -> bool:
        if now < self._next.get(key, -1.0):
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return False
        self._next[key] = now + self.interval_s
        n = self._suppressed.pop(key, 0)
        if n:
            msg += f" (+{n} more since last report)"
        self.logger.log(level, msg, *args)
        return True


class ErrorRate:
    """Events (error frames, conflicting frames) within the last second, for the `*_fault`
    thresholds of `supervision`."""

    def __init__(self) -> None:
        self._times: deque[float] = deque()

    def add(self, now: float) -> int:
        times = self._times
        times.append(now)
        while times and times[0] < now - 1.0:
            times.popleft()
        return len(times)


@dataclass
class Backoff:
    """Exponential reconnect delays from ``min_s`` to ``max_s``."""

    min_s: float
    max_s: float
    _next: float = 0.0

    def next_delay(self) -> float:
        delay = self._next or self.min_s
        self._next = min(delay * 2, self.max_s)
        return delay

    def reset(self) -> None:
        self._next = 0.0
