"""Send one command frame to a running daemon and read the answer from its status frame.

The command's alive counter is taken from the daemon's status frame (``LastCmdCounter`` + 1),
not from a file: the PLC and the CLI may both command the daemon, and only the daemon knows the
last counter it saw. The status frame then reports ``LastCmdCounter``/``LastCmdResult`` of the
command, which is how the sender learns whether it was accepted (docs/daemon.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import can

from vcs_edge.frames import Command, CommandCode, CommandResult, FrameRejected, Protocol, Status
from vcs_edge.frames.secoc import CommandAuth


@dataclass(frozen=True, slots=True)
class CommandOutcome:
    counter: int
    result: CommandResult | None  # None: no status frame answered in time
    status: Status | None


def _status(
    bus: can.BusABC, protocol: Protocol, until: float, clock: Callable[[], float]
) -> Status | None:
    while True:
        left = until - clock()
        if left <= 0:
            return None
        msg = bus.recv(left)
        if msg is None:
            return None
        if msg.arbitration_id != protocol.status.frame_id or msg.is_error_frame:
            continue
        try:
            return protocol.decode_status(msg)
        except FrameRejected:
            continue


def send_command(
    bus: can.BusABC,
    protocol: Protocol,
    code: CommandCode,
    argument: int = 0,
    *,
    counter: int | None = None,
    timeout: float = 1.0,
    wait: bool = True,
    clock: Callable[[], float] = time.monotonic,
    auth: CommandAuth | None = None,
    freshness: int = 0,
) -> CommandOutcome:
    """Send ``code`` and wait (``wait``) for the status frame that reports it.

    Without ``counter`` the counter is read from a status frame first (``None`` result if no
    status frame arrives within ``timeout``). With ``auth`` the frame is signed with
    ``freshness`` and the counter is its low 4 bits."""
    if auth is not None:
        counter = freshness % 16
    if counter is None:
        status = _status(bus, protocol, clock() + timeout, clock)
        if status is None:
            return CommandOutcome(0, None, None)
        counter = (status.last_command_counter + 1) % 16
    bus.send(protocol.encode_command(Command(code, argument, counter), auth, freshness))
    if not wait:
        return CommandOutcome(counter, None, None)
    until = clock() + timeout
    while True:
        status = _status(bus, protocol, until, clock)
        if status is None:
            return CommandOutcome(counter, None, None)
        if status.last_command_counter == counter and status.last_command_result not in (
            CommandResult.NONE,
        ):
            return CommandOutcome(counter, status.last_command_result, status)
