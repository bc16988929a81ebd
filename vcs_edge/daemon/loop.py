"""The receive loop: owns the bus, drives :class:`~vcs_edge.daemon.core.Daemon`, talks to systemd.

One thread, one loop: ``bus.recv(timeout)`` with the timeout bounded by the daemon's next timer,
then ``handle_message`` and ``poll``. Not ``can.Notifier``: its thread dies silently when a
listener raises, and the stop path must not depend on it. The bus is opened with
``ignore_config=True`` (no ``~/can.conf`` surprises) and kernel filters built from the DBC IDs
of the current frames and the command frame (error frames pass on SocketCAN regardless).

SIGTERM/SIGINT set a flag (and a wake-up event); the loop sends STOPPING=1, saves the state,
flushes the events and returns 0. A receive failure (interface down, bus-off reported by the
driver as an error) is a bus fault: FAULT with its reaction; the bus is closed and reopened with
exponential backoff while the watchdog keeps being fed by this loop.

A bus can also break without a receive failure (SocketCAN after ``ip link del`` once its one
ENODEV is gone: ``recv`` returns ``None`` for ever, every ``send`` fails). The daemon judges the
bus from its sends (:attr:`BusHealth.broken`: ``supervision.send_failures_fault`` failed sends
in a row, or a failed send while nothing was received for ``input_timeout_s``); the loop then
keeps the broken bus in service for the backoff delay (it may recover: a link set up again) and
replaces it with a new one if it is still broken (:meth:`BusHealth.supervise` keeps that
schedule). A reconnect counts (:attr:`BusHealth.reconnects`) and resets the backoff once a send
on the new bus succeeded.

WATCHDOG=1 is sent only while the loop is healthy: fewer than :data:`UNHEALTHY_AFTER` internal
errors in a row, and not holding a broken bus that it is not replacing. Waiting to reconnect is
healthy (the loop is doing what a restart would do); so is an idle robot on a working bus.
"""

from __future__ import annotations

import errno
import gc
import logging
import math
import signal
import socket
import threading
import time
from collections.abc import Callable
from types import FrameType
from typing import Any, Protocol

import can

from vcs_edge.config import RobotConfig
from vcs_edge.daemon.bus_health import Care
from vcs_edge.daemon.core import Daemon
from vcs_edge.daemon.events import IoWorker
from vcs_edge.daemon.socket_buffer import size_receive_buffer
from vcs_edge.daemon.systemd import Notifier, watchdog_interval
from vcs_edge.daemon.telemetry import Telemetry
from vcs_edge.errors import BusFault
from vcs_edge.frames import can_filters_for
from vcs_edge.metrics.exporter import Exporter, MetricsError

log = logging.getLogger("vcs_edge.daemon")

BusFactory = Callable[[RobotConfig, list[Any]], can.BusABC]


class StopEvent(Protocol):
    """What the loop needs of its stop flag: a :class:`threading.Event`, or a test's stand-in
    that lets simulated time pass in ``wait``."""

    def set(self) -> None: ...

    def is_set(self) -> bool: ...

    def wait(self, timeout: float | None = None) -> bool: ...


MAX_RECV_TIMEOUT_S = 0.1  # bounds the reaction time to a stop request
SEND_TIMEOUT_S = 0.005
STATUS_LINE_PERIOD_S = 2.0
UNHEALTHY_AFTER = 50  # consecutive internal errors: stop feeding the watchdog


def receive_filters(config: RobotConfig) -> list[Any]:
    """The current frames and the command frame, as few exact filters."""
    command = config.protocol_frames().command
    return can_filters_for([*config.codec().frames, (command.frame_id, command.is_extended)])


def open_bus(config: RobotConfig, filters: list[Any]) -> can.BusABC:
    try:
        bus = can.Bus(ignore_config=True, can_filters=filters, **config.bus.bus_kwargs())
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        raise BusFault(bus_open_error(config.bus.interface, config.bus.channel, exc)) from exc
    requested = config.bus.receive_buffer_bytes
    sock = getattr(bus, "socket", None)
    if requested is not None and isinstance(sock, socket.socket):
        try:
            granted, met = size_receive_buffer(sock, requested)
        except OSError as exc:
            bus.shutdown()
            raise BusFault(f"cannot set the receive buffer of {config.bus.channel}: {exc}") from exc
        if met:
            log.info("receive buffer of %s: %d B (asked %d B)", config.bus.channel, granted,
                     requested)
        else:
            log.warning(
                "receive buffer of %s: %d B, less than the %d B asked: net.core.rmem_max caps it "
                "(raise it with sysctl, or give the service CAP_NET_ADMIN)",
                config.bus.channel, granted, requested,
            )
    return bus


def bus_open_error(interface: str, channel: str, exc: BaseException) -> str:
    """The one-line message for a bus that cannot be opened, with what to do about it."""
    text = f"cannot open bus {interface}:{channel}: {exc}"
    errno_ = getattr(exc, "errno", None) or getattr(exc.__cause__, "errno", None)
    if errno_ == errno.EAFNOSUPPORT or "Errno 97" in str(exc):
        return (
            f"cannot open bus {interface}:{channel}: this kernel has no SocketCAN support "
            "(load it: modprobe can_raw, and vcan for a virtual bus; or use --interface "
            "virtual for a test)"
        )
    if errno_ == errno.ENODEV or "No such device" in str(exc):
        text += f" (is the interface {channel} up? ip link show {channel})"
    return text


class DaemonLoop:
    def __init__(
        self,
        config: RobotConfig,
        *,
        bus_factory: BusFactory = open_bus,
        notifier: Notifier | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        worker: IoWorker | None = None,
        persist: bool = True,
        stop_event: StopEvent | None = None,
    ) -> None:
        self.config = config
        self._factory = bus_factory
        self._filters = receive_filters(config)
        self.notifier = notifier or Notifier()
        self._clock = clock
        self._stop: StopEvent = threading.Event() if stop_event is None else stop_event
        self._bus: can.BusABC | None = None
        self.daemon = Daemon(
            config, self._send, worker=worker, wall_clock=wall_clock, persist=persist
        )
        self._wd_interval = watchdog_interval()
        self._next_wd = 0.0
        self._next_status_line = 0.0
        self._consecutive_errors = 0
        self.iterations = 0
        self._stop_id = self.daemon.protocol.stop.frame_id
        self._stop_sent_at = -math.inf  # clock time the last stop frame was handed to the bus
        self.telemetry: Telemetry | None = None
        listen = config.metrics.listen
        if listen is not None:
            self.telemetry = Telemetry(
                self.daemon, Exporter(config.robot.name, listen), config.metrics.interval_s
            )

    # --- control ---------------------------------------------------------------------------

    def request_stop(self) -> None:
        """Ask the loop to stop (thread- and signal-safe)."""
        self._stop.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def _send(self, msg: can.Message) -> None:
        bus = self._bus
        if bus is None:
            raise can.CanError("bus not open")
        bus.send(msg, timeout=SEND_TIMEOUT_S)
        if msg.arbitration_id == self._stop_id:
            self._stop_sent_at = self._clock()

    # --- run -------------------------------------------------------------------------------

    def run(self) -> int:
        """Open the bus (raises :class:`BusFault` if it cannot), then loop until stopped."""
        restore = self._install_signals()
        try:
            self._bus = self._factory(self.config, self._filters)
            now = self._clock()
            self.daemon.start(now)
            self.daemon.poll(now)
            if self.telemetry is not None:
                self._start_telemetry(now)
            # Long-lived start-up objects leave the collector's view: fewer, shorter GC pauses
            # on the stop path.
            gc.collect()
            gc.freeze()
            self.notifier.ready(self.daemon.status_line())
            log.info(
                "running on %s:%s, %d joints, mode %s, state dir %s",
                self.config.bus.interface,
                self.config.bus.channel,
                self.config.n_joints,
                self.config.mode.value,
                self.config.state.dir,
            )
            self._loop()
            self.notifier.stopping("stopping: " + self.daemon.status_line())
            self.daemon.shutdown(self._clock())
            if self.telemetry is not None:
                self.telemetry.publish(self._clock())
            return 0
        finally:
            if self.telemetry is not None:
                self.telemetry.close()
            if self._bus is not None:
                self._bus.shutdown()
                self._bus = None
            restore()

    def _start_telemetry(self, now: float) -> None:
        """A monitoring add-on must not keep the robot unprotected: an endpoint that cannot be
        served (a port in use) is an error in the log and the status line, and the daemon runs
        without it (Prometheus sees the target down: VcsEdgeMonitorDown)."""
        assert self.telemetry is not None
        try:
            self.telemetry.start(now)
        except MetricsError as exc:
            self.telemetry = None
            self.daemon.metrics_error = str(exc)
            self.daemon.counts["metrics_unavailable"] += 1
            log.error("%s; running without the metrics endpoint", exc)
            return
        log.info("metrics on http://%s:%d/metrics", *self.telemetry.exporter.listen)

    def _loop(self) -> None:
        daemon = self.daemon
        clock = self._clock
        stop = self._stop
        tele = self.telemetry
        while not stop.is_set():
            now = clock()
            deadline = daemon.poll_due
            reopen_at = daemon.bus.reopen_at
            if reopen_at is not None and reopen_at < deadline:
                deadline = reopen_at
            timeout = deadline - now
            timeout = MAX_RECV_TIMEOUT_S if timeout > MAX_RECV_TIMEOUT_S else max(timeout, 0.0)
            bus = self._bus
            assert bus is not None
            try:
                msg = bus.recv(timeout)
            except (can.CanError, OSError) as exc:
                daemon.machine.bus_fault(clock(), f"receive failed: {exc}")
                self._reconnect()
                continue
            now = clock()
            try:
                if msg is not None:
                    daemon.handle_message(msg, now)
                daemon.poll(now)
                self._consecutive_errors = 0
            except Exception as exc:  # a bug must not end the monitor: FAULT, count, go on
                self._consecutive_errors += 1
                try:
                    daemon.machine.internal_error(now, exc)
                except Exception:
                    log.exception("error while handling an internal error")
            self.iterations += 1
            if tele is not None:  # Telemetry.iteration, inlined: one append per frame
                done = clock()
                if msg is not None:
                    tele.loop_latency.pending.append(done - now)
                    if daemon.counts["stops_sent"] != tele.seen_stops:
                        tele.stop_seen(now, self._stop_sent_at)
                if done >= tele.next_publish:
                    tele.publish(done)
            if daemon.bus.needs_care():
                care = daemon.bus.supervise(now)
                if care is Care.PROVEN:
                    log.warning("bus reconnected (state stays %s until RESET)", daemon.state.name)
                elif care is Care.REPLACE:
                    self._reconnect(wait_first=False)
            self._housekeeping(now)

    def healthy(self) -> bool:
        """Whether the loop feeds the systemd watchdog (see the module docstring)."""
        if self._consecutive_errors >= UNHEALTHY_AFTER:
            return False
        bus = self.daemon.bus
        return not (self._bus is not None and bus.broken and bus.reopen_at is None)

    def _housekeeping(self, now: float) -> None:
        """Watchdog and STATUS=, only from this loop, only while it is healthy."""
        if self._wd_interval is not None and now >= self._next_wd and self.healthy():
            self.notifier.watchdog()
            self._next_wd = now + self._wd_interval / 3
        if self.notifier.enabled and now >= self._next_status_line:
            self._next_status_line = now + STATUS_LINE_PERIOD_S
            self.notifier.status(self.daemon.status_line())

    def _reconnect(self, *, wait_first: bool = True) -> None:
        """Close the bus and open a new one: after the backoff delay (``wait_first``; a broken
        bus already had its delay in service), then with growing delays while opening fails."""
        bus = self._bus
        self._bus = None
        self.daemon.bus.lost()
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:
                log.exception("closing the failed bus")
        wait = wait_first
        while not self._stop.is_set():
            if wait:
                delay = self.daemon.bus.next_delay()
                log.warning("bus down; reconnecting in %.2f s", delay)
                end = self._clock() + delay
                while not self._stop.is_set():
                    now = self._clock()
                    if now >= end:
                        break
                    self.daemon.poll(now)  # timers go on (mute limit; status attempts counted)
                    if self.telemetry is not None:
                        self.telemetry.iteration(None, now, self._stop_sent_at)
                    self._housekeeping(now)
                    self._stop.wait(min(0.05, end - now))
                if self._stop.is_set():
                    return
            wait = True
            try:
                self._bus = self._factory(self.config, self._filters)
            except BusFault as exc:
                log.warning("%s", exc)
                continue
            self.daemon.bus_opened(self._clock())
            log.warning("new bus open (state stays %s until RESET)", self.daemon.state.name)
            return

    def _install_signals(self) -> Callable[[], None]:
        if threading.current_thread() is not threading.main_thread():
            return lambda: None

        def handler(signum: int, frame: FrameType | None) -> None:
            self.request_stop()

        old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}

        def restore() -> None:
            for s, h in old.items():
                signal.signal(s, h)

        return restore
