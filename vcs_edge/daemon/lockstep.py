"""The lock-step rig: the daemon and the other nodes of a cell on one python-can virtual channel,
stepped together in simulated time.

No thread and no clock: a node sends its frames, :meth:`LockStep.pump` hands the daemon every
frame that reached its bus and runs its timers, at the time the caller says (``now``; frames
carry their own stamps). ``vcs-edge demo``, the integration tests and the benchmarks drive the
daemon this way; the daemon's own receive loop (:class:`~vcs_edge.daemon.loop.DaemonLoop`) is
the same two calls on a real bus.
"""

from __future__ import annotations

import itertools
import math
import os
import time
from collections.abc import Callable
from types import TracebackType
from typing import TYPE_CHECKING, Any

import can

from vcs_edge.config import RobotConfig
from vcs_edge.daemon.core import Daemon
from vcs_edge.daemon.events import IoWorker
from vcs_edge.daemon.loop import receive_filters

if TYPE_CHECKING:
    from vcs_edge.daemon.telemetry import Telemetry

_channels = itertools.count()


def private_channel(prefix: str = "vcs-edge") -> str:
    """A virtual channel no other rig of this process or another one uses."""
    return f"{prefix}-{os.getpid()}-{next(_channels)}"


class LockStep:
    """The daemon on ``config.bus.channel`` (a virtual one) and a controller node beside it.

    The daemon writes its files synchronously (no I/O thread: a step is complete when it
    returns). With :attr:`telemetry`, :meth:`pump` times the daemon's calls in wall time, as
    the receive loop does. ``on_send`` sees every frame the daemon sends, as it sends it;
    ``filtered=False`` hands the daemon every frame on the channel, not only those its receive
    filters pass (a fuzz test of the codec's own checks).
    """

    def __init__(
        self,
        config: RobotConfig,
        *,
        persist: bool = True,
        on_send: Callable[[can.Message], object] | None = None,
        filtered: bool = True,
    ) -> None:
        self.config = config
        self.protocol = config.protocol_frames()
        self._persist = persist
        self._on_send = on_send
        self._buses: list[can.BusABC] = []
        self.daemon_bus = self.node(can_filters=receive_filters(config) if filtered else None)
        self.controller = self.node(preserve_timestamps=True)
        """The robot controller's node: its frames keep the stamps the caller gives them."""
        self.telemetry: Telemetry | None = None
        self.stop_sent_at = -math.inf  # wall time (perf_counter) the last stop frame was sent
        self._stop_id = self.protocol.stop.frame_id
        self.daemon = self._new_daemon()

    def node(self, **kwargs: Any) -> can.BusABC:
        """Another node on the channel, closed with the rig. No receive filters for a node that
        must see every frame at once: python-can filters a virtual bus in software, and
        ``recv(0)`` returns None at the first frame filtered out even with more queued."""
        bus = can.Bus(
            interface="virtual", channel=self.config.bus.channel, ignore_config=True, **kwargs
        )
        self._buses.append(bus)
        return bus

    def _new_daemon(self) -> Daemon:
        return Daemon(
            self.config, self._send, worker=IoWorker(threaded=False), persist=self._persist
        )

    def _send(self, msg: can.Message) -> None:
        self.daemon_bus.send(msg)
        if msg.arbitration_id == self._stop_id:
            self.stop_sent_at = time.perf_counter()
        if self._on_send is not None:
            self._on_send(msg)

    def start(self, now: float = 0.0) -> Daemon:
        self.daemon.start(now)
        return self.daemon

    def pump(self, now: float) -> None:
        """The daemon takes every frame that reached it, then runs its timers, at ``now``."""
        daemon = self.daemon
        telemetry = self.telemetry
        while (msg := self.daemon_bus.recv(0)) is not None:
            received = time.perf_counter()
            daemon.handle_message(msg, now)
            if telemetry is not None:
                telemetry.iteration(received, time.perf_counter(), self.stop_sent_at)
        daemon.poll(now)
        if telemetry is not None:
            telemetry.iteration(None, time.perf_counter(), self.stop_sent_at)

    def restart_daemon(self, now: float, between: Callable[[], object] | None = None) -> Daemon:
        """Shut the daemon down and start a new one on the same state directory; ``between``
        runs in the pause (a test tampers with the files there)."""
        self.daemon.shutdown(now)
        if between is not None:
            between()
        self.daemon = self._new_daemon()
        return self.start(now)

    def close(self) -> None:
        for bus in self._buses:
            bus.shutdown()
        self._buses.clear()

    def __enter__(self) -> LockStep:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
