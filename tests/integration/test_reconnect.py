"""DaemonLoop's reconnect path after a bus failure, in simulated time.

The loop runs for real (``DaemonLoop.run``) against a simulated world. A controller sends 1 kHz
cycles, and buses made by the injected ``bus_factory`` behave as docs/testing.md pins SocketCAN
down (tests/hil/test_socketcan.py):

* ``ip link set down``: the next ``recv`` raises ``CanOperationError`` ENETDOWN (error_code 100)
  once, then times out; every ``send`` raises ENETDOWN while the link is down; after
  ``ip link set up`` the same bus works again.
* ``ip link del``: the next ``recv`` raises ENODEV once and then returns ``None`` for ever, and
  every ``send`` raises ENXIO, even after the interface is re-created (the socket is unbound).
  Opening a bus on the missing interface fails (``open_bus`` turns the bare ``OSError(19)`` into
  a ``BusFault``).

Time is one injected clock: ``recv(timeout)`` lets simulated time pass up to the next frame, and
the loop's stop event is replaced by one whose ``wait`` lets simulated time pass. So the backoff
is measured on the clock the loop was given, and no test sleeps.
"""

from __future__ import annotations

import errno
import gc
import heapq
import itertools
import logging
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from vcs_edge.config import RobotConfig, load_config
from vcs_edge.daemon import DaemonLoop, IoWorker, Notifier
from vcs_edge.errors import BusFault
from vcs_edge.eventfile import read_meta
from vcs_edge.frames import (
    Command,
    CommandCode,
    CommandResult,
    DaemonState,
    Status,
    StopFrame,
    StopReason,
)

from .conftest import write_config

PERIOD = 0.001  # controller cycle
SPACING = 50e-6  # frames of one cycle
WATCHDOG_S = 0.3
SPIN_LIMIT = 1000  # recv calls in a row without time passing or a frame: the loop spins


def enetdown(op: str) -> can.CanOperationError:
    text = "Error receiving" if op == "recv" else "Failed to transmit"
    return can.CanOperationError(f"{text}: Network is down", error_code=errno.ENETDOWN)


def enodev() -> can.CanOperationError:
    return can.CanOperationError("Error receiving: No such device", error_code=errno.ENODEV)


def enobufs() -> can.CanOperationError:
    return can.CanOperationError(
        "Failed to transmit: No buffer space available", error_code=errno.ENOBUFS
    )


def enxio() -> can.CanOperationError:
    return can.CanOperationError(
        "Failed to transmit: No such device or address", error_code=errno.ENXIO
    )


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class SimStop:
    """Stands in for DaemonLoop's stop event: ``wait`` lets simulated time pass."""

    def __init__(self, world: World) -> None:
        self.world = world
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout: float | None = None) -> bool:
        assert timeout is not None and timeout >= 0, "the loop waits with a bound"
        self.world.waited += timeout
        self.world.run_until(self.world.clock() + timeout)
        return self._set


class RecordingNotifier(Notifier):
    """sd_notify, recorded with the simulated time instead of sent."""

    def __init__(self, clock: Clock) -> None:
        super().__init__(address="@vcs-edge-test-not-used")  # enabled: STATUS= lines are made
        self.clock = clock
        self.log: list[tuple[float, str]] = []

    def notify(self, text: str) -> bool:
        self.log.append((self.clock(), text))
        self.sent += 1
        return True

    def times(self, prefix: str) -> list[float]:
        return [t for t, text in self.log if text.startswith(prefix)]

    def statuses(self) -> list[tuple[float, str]]:
        return [(t, text) for t, text in self.log if text.startswith("STATUS=")]


class FakeBus:
    """One opened bus (one socket) in the world."""

    def __init__(self, world: World, index: int) -> None:
        self.world = world
        self.index = index
        self.opened_at = world.clock()
        self.pending: can.CanOperationError | None = None  # reported by the next recv
        self.unbound = False  # interface deleted under it: ENXIO on send for ever
        self.closed = False
        self.io: list[tuple[float, str]] = []  # (time, "recv" | "send")
        self.sent: list[tuple[float, can.Message]] = []

    def recv(self, timeout: float | None = None) -> can.Message | None:
        w = self.world
        assert not self.closed, f"recv on bus {self.index} after shutdown"
        self.io.append((w.clock(), "recv"))
        w.check_spin(self)
        if self.pending is not None:
            exc, self.pending = self.pending, None
            raise exc
        target = w.clock() + (0.0 if timeout is None else timeout)
        while True:
            t_event = w.next_event_time()
            t_frame = w.next_frame_time()
            if min(t_event, t_frame) > target:
                w.run_until(target)
                return None
            if t_event <= t_frame:
                w.run_until(t_event)
                if self.pending is not None:
                    exc, self.pending = self.pending, None
                    raise exc
                continue
            msg = w.pop_frame()
            w.advance(t_frame)
            if w.link == "up" and not self.unbound:
                w.progress = True
                return msg
            # Sent while the link was down or the socket unbound: nobody received it.

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        w = self.world
        assert not self.closed, f"send on bus {self.index} after shutdown"
        self.io.append((w.clock(), "send"))
        if self.unbound:
            raise enxio()
        if w.link != "up":
            raise enetdown("send")
        if w.tx_error is not None:
            raise w.tx_error()
        self.sent.append((w.clock(), msg))

    def shutdown(self) -> None:
        self.closed = True

    def last_io(self) -> float:
        return max((t for t, _ in self.io), default=-math.inf)


class World:
    """The controller, the interface and the buses the daemon opened, on one simulated clock."""

    def __init__(self, config: RobotConfig, end: float) -> None:
        self.config = config
        self.clock = Clock()
        self.end = end
        self.stop = SimStop(self)
        self.codec = config.codec()
        self.protocol = config.protocol_frames()
        self.link = "up"  # "up", "down" or "gone" (deleted)
        self.buses: list[FakeBus] = []
        self.opens: list[float] = []  # clock time of every bus_factory call
        self.failed_opens: list[float] = []
        self.waited = 0.0  # simulated time spent in the loop's stop-event waits
        self.progress = False
        self._spins = 0
        self.spun = False
        self._events: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()
        self._injected: list[tuple[float, int, can.Message]] = []
        self._cycles = self._controller()
        self._next: tuple[float, can.Message] | None = None
        self.cmd_counter = 0
        self.tx_error: Callable[[], can.CanOperationError] | None = None  # every send fails
        self._measured = [0.5] * config.n_joints  # the controller's measured currents

    def contact(self, joint: int, amps: float) -> None:
        """A contact on ``joint`` (1-based): its measured current steps to ``amps``."""
        self._measured[joint - 1] = amps

    def no_contact(self) -> None:
        self._measured = [0.5] * self.config.n_joints

    # --- the bus factory (DaemonLoop's bus_factory) ------------------------------------------

    def factory(self, config: RobotConfig, filters: list[Any]) -> FakeBus:
        assert filters, "the loop passes its receive filters"
        now = self.clock()
        self.opens.append(now)
        if self.link == "gone":
            self.failed_opens.append(now)
            raise BusFault(
                f"cannot open bus virtual:{config.bus.channel}: [Errno 19] No such device"
            )
        bus = FakeBus(self, len(self.buses))
        self.buses.append(bus)
        return bus

    # --- scripted events -----------------------------------------------------------------

    def at(self, t: float, action: Callable[[], None]) -> None:
        heapq.heappush(self._events, (t, next(self._seq), action))

    def link_down(self) -> None:
        self.link = "down"
        for bus in self.open_buses():
            bus.pending = enetdown("recv")

    def link_up(self) -> None:
        self.link = "up"

    def link_delete(self, *, silent: bool = False) -> None:
        """``ip link del``; ``silent``: the one-shot ENODEV never reaches recv (the case of a bus
        that breaks without an exception on receive)."""
        self.link = "gone"
        for bus in self.open_buses():
            bus.unbound = True
            if not silent:
                bus.pending = enodev()

    def link_create(self) -> None:
        self.link = "up"  # old sockets stay unbound

    def command(self, t: float, code: CommandCode) -> None:
        self.cmd_counter = (self.cmd_counter + 1) % 16
        msg = self.protocol.encode_command(Command(code, 0, self.cmd_counter))
        msg.timestamp = t
        heapq.heappush(self._injected, (t, next(self._seq), msg))

    def open_buses(self) -> list[FakeBus]:
        return [b for b in self.buses if not b.closed]

    # --- time ----------------------------------------------------------------------------

    def next_event_time(self) -> float:
        return self._events[0][0] if self._events else math.inf

    def run_until(self, t: float) -> None:
        while self._events and self._events[0][0] <= t:
            te, _, action = heapq.heappop(self._events)
            self.advance(te)
            action()
        self.advance(t)

    def advance(self, t: float) -> None:
        if t > self.clock.t:
            self.clock.t = t
            self.progress = True
        if self.clock.t >= self.end:
            self.stop.set()

    def check_spin(self, bus: FakeBus) -> None:
        if self.progress:
            self._spins = 0
            self.progress = False
            return
        self._spins += 1
        if self._spins > SPIN_LIMIT:
            self.spun = True
            self.stop.set()

    # --- frames on the wire ----------------------------------------------------------------

    def _controller(self) -> Iterator[tuple[float, can.Message]]:
        n = self.config.n_joints
        for k in itertools.count(1):
            t0 = k * PERIOD
            measured = list(self._measured)  # made when the cycle's first frame is due
            frames = self.codec.encode_cycle(measured, [0.5] * n, counter=k, armed=True)
            for i, msg in enumerate(frames):
                msg.timestamp = t0 + i * SPACING
                yield msg.timestamp, msg

    def _peek_controller(self) -> tuple[float, can.Message]:
        if self._next is None:
            self._next = next(self._cycles)
        return self._next

    def next_frame_time(self) -> float:
        self._drop_unheard()
        t = self._peek_controller()[0]
        if self._injected:
            t = min(t, self._injected[0][0])
        return t

    def pop_frame(self) -> can.Message:
        if self._injected and self._injected[0][0] <= self._peek_controller()[0]:
            return heapq.heappop(self._injected)[2]
        _, msg = self._peek_controller()
        self._next = None
        return msg

    def _drop_unheard(self) -> None:
        """Frames sent while no bus was listening (during a reconnect wait) are gone."""
        now = self.clock()
        while self._peek_controller()[0] < now:
            self._next = None
        while self._injected and self._injected[0][0] < now:
            heapq.heappop(self._injected)

    # --- what the daemon sent ------------------------------------------------------------

    def statuses(self, bus: int, since: float = 0.0, until: float = math.inf) -> list[Status]:
        sid = self.protocol.status.frame_id
        return [
            self.protocol.decode_status(m)
            for t, m in self.buses[bus].sent
            if m.arbitration_id == sid and since <= t < until
        ]

    def stops(self, *buses: int) -> list[tuple[float, StopFrame]]:
        """The stop frames sent on ``buses`` (by default on every bus), with their send times."""
        sid = self.protocol.stop.frame_id
        return [
            (t, self.protocol.decode_stop(m))
            for b in buses or range(len(self.buses))
            for t, m in self.buses[b].sent
            if m.arbitration_id == sid
        ]


Simulate = Callable[..., tuple[World, DaemonLoop]]


@pytest.fixture
def simulate(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Simulate]:
    monkeypatch.setenv("WATCHDOG_USEC", str(int(WATCHDOG_S * 1e6)))
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    made: list[DaemonLoop] = []

    def make(
        *, end: float, reconnect: tuple[float, float] = (0.1, 0.8)
    ) -> tuple[World, DaemonLoop]:
        extra = f"  reconnect_min_s: {reconnect[0]}\n  reconnect_max_s: {reconnect[1]}\n"
        config = load_config(write_config(tmp_path, extra=extra))
        world = World(config, end)
        loop = DaemonLoop(
            config,
            bus_factory=world.factory,  # type: ignore[arg-type]
            notifier=RecordingNotifier(world.clock),
            clock=world.clock,
            wall_clock=lambda: 1.7e9 + world.clock(),
            worker=IoWorker(threaded=False),
            persist=False,
            # The loop waits on its stop event during the backoff; the simulated one lets
            # simulated time pass instead of wall-clock time.
            stop_event=world.stop,
        )
        made.append(loop)
        return world, loop

    yield make
    for loop in made:
        loop.daemon.worker.close()
    gc.unfreeze()  # DaemonLoop.run froze the collector's view of start-up objects


def run(world: World, loop: DaemonLoop) -> None:
    assert loop.run() == 0
    assert not world.spun, "the receive loop spun without letting time pass"
    assert world.clock() >= world.end


def recorded(loop: DaemonLoop) -> RecordingNotifier:
    """The loop's notifier: the recording one that ``simulate`` gives it."""
    notifier = loop.notifier
    assert isinstance(notifier, RecordingNotifier)
    return notifier


def max_gap(times: list[float], start: float, end: float) -> float:
    points = [start, *[t for t in times if start <= t <= end], end]
    return max(b - a for a, b in itertools.pairwise(points))


# --- link down, then up (ENETDOWN) ----------------------------------------------------------


def test_link_down_is_a_bus_fault_then_reconnect_and_monitoring_resumes(simulate: Simulate) -> None:
    world, loop = simulate(end=1.5)
    world.at(0.3, world.link_down)
    lines: list[str] = []
    world.at(0.35, lambda: lines.append(loop.daemon.status_line()))  # during the backoff wait
    world.at(0.5, lambda: lines.append(loop.daemon.status_line()))  # new bus, link still down
    world.at(0.6, world.link_up)
    world.command(0.9, CommandCode.RESET)
    run(world, loop)
    daemon = loop.daemon
    notifier = recorded(loop)

    # Counted: one outage is one bus fault (FAULT_BUS), however many sends failed in it (its
    # stop frame, status frames, a new bus on a link still down), and one reconnect.
    assert loop.daemon.bus.reconnects == 1
    assert daemon.counts["fault_fault_bus"] == 1 and daemon.counts["bus_faults"] == 1
    assert daemon.counts["send_failures"] > 0  # status frames while the link was down
    assert daemon.counts["stops_failed"] == 1 and daemon.counts["stops_sent"] == 1  # late
    # Backoff: the new bus was opened reconnect_min_s after the failure, on the loop's clock.
    assert world.opens == pytest.approx([0.0, 0.3 + 0.1], abs=1e-9)
    assert world.waited == pytest.approx(0.1, abs=1e-9)
    old, new = world.buses
    assert old.closed and new.closed  # the failed one at once, the new one by run()
    assert old.last_io() == pytest.approx(0.3)  # the failed bus is never used again

    # Reported: FAULT with LastStopReason FAULT_BUS in the status frames of the new bus (once
    # the link is back), and in the daemon's status line (systemd STATUS=) meanwhile.
    assert all(s.state is DaemonState.MONITORING for s in world.statuses(0, 0.1, 0.3))
    down = world.statuses(1, 0.6, 0.9)
    assert down and all(s.state is DaemonState.FAULT for s in down)
    assert all(s.last_stop_reason is StopReason.FAULT_BUS for s in down)
    assert len(lines) == 2
    assert all(line.startswith("FAULT ") and "stop=FAULT_BUS" in line for line in lines)
    final = notifier.log[-1][1]
    assert final.startswith("STOPPING=1") and "STATUS=stopping: MONITORING" in final
    # The watchdog was fed all along, from the loop, also while it waited to reconnect.
    assert max_gap(notifier.times("WATCHDOG=1"), 0.0, 1.5) <= WATCHDOG_S / 2

    # Monitoring resumed on the new bus without a restart: RESET accepted, armed samples.
    after = world.statuses(1, 1.0)
    assert after[-1].state is DaemonState.MONITORING
    assert after[-1].last_command_result is CommandResult.ACCEPTED
    assert after[-1].last_stop_reason is None
    assert daemon.state is DaemonState.MONITORING
    # ~300 cycles before the failure and ~900 after the link came back; none in between.
    assert 1150 <= daemon.pipeline.pairer.stats().samples <= 1200


def test_backoff_starts_again_after_a_successful_reconnect(simulate: Simulate) -> None:
    world, loop = simulate(end=1.0)
    world.at(0.2, world.link_down)
    world.at(0.25, world.link_up)
    world.at(0.6, world.link_down)
    world.at(0.65, world.link_up)
    run(world, loop)
    assert loop.daemon.bus.reconnects == 2
    assert world.opens == pytest.approx([0.0, 0.3, 0.7], abs=1e-9)  # 0.1 each time


# --- interface deleted (ENODEV / ENXIO): a new bus, with exponential backoff ------------------


def test_deleted_interface_reconnects_with_exponential_backoff_to_a_new_bus(
    simulate: Simulate,
) -> None:
    world, loop = simulate(end=3.3, reconnect=(0.1, 0.4))
    world.at(0.3, world.link_delete)
    world.at(2.5, world.link_create)
    world.command(2.9, CommandCode.RESET)
    run(world, loop)
    daemon = loop.daemon
    notifier = recorded(loop)

    # Attempts at +0.1, +0.2, +0.4, then capped at reconnect_max_s = 0.4; the first after the
    # interface is back (2.5) succeeds at 2.6.
    assert world.opens == pytest.approx([0.0, 0.4, 0.6, 1.0, 1.4, 1.8, 2.2, 2.6], abs=1e-9)
    assert world.failed_opens == pytest.approx([0.4, 0.6, 1.0, 1.4, 1.8, 2.2], abs=1e-9)
    delays = [b - a for a, b in itertools.pairwise([0.3, *world.opens[1:]])]
    assert delays == pytest.approx([0.1, 0.2, 0.4, 0.4, 0.4, 0.4, 0.4], abs=1e-9)
    assert loop.daemon.bus.reconnects == 1  # the successful one

    # The old socket stays unbound for ever: it was closed and never touched again.
    old, new = world.buses
    assert old.closed and old.unbound
    assert old.last_io() == pytest.approx(0.3)
    assert new.opened_at == pytest.approx(2.6)

    # Reported: the systemd status line written during the backoff wait (every 2 s), then the
    # status frames of the new bus.
    assert daemon.counts["fault_fault_bus"] >= 1
    during = [text for t, text in notifier.statuses() if 0.3 <= t < 2.6]
    assert [t for t, _ in notifier.statuses() if 0.3 <= t < 2.6] == pytest.approx([2.0], abs=0.06)
    assert during[0].startswith("STATUS=FAULT ") and "stop=FAULT_BUS" in during[0]
    assert max_gap(notifier.times("WATCHDOG=1"), 0.0, 3.3) <= WATCHDOG_S / 2
    first = world.statuses(1, 2.6, 2.9)
    assert first and first[0].state is DaemonState.FAULT
    assert first[0].last_stop_reason is StopReason.FAULT_BUS
    assert world.statuses(1, 3.0)[-1].state is DaemonState.MONITORING
    assert daemon.state is DaemonState.MONITORING


def test_deleted_and_recreated_interface_gets_a_new_bus_at_the_first_attempt(
    simulate: Simulate,
) -> None:
    # The old socket stays broken (recv None for ever, send ENXIO) although the interface is
    # back: only a new bus works.
    world, loop = simulate(end=0.8)
    world.at(0.3, world.link_delete)
    world.at(0.35, world.link_create)
    world.command(0.5, CommandCode.RESET)
    run(world, loop)
    assert world.opens == pytest.approx([0.0, 0.4], abs=1e-9)
    assert loop.daemon.bus.reconnects == 1
    old = world.buses[0]
    assert len(world.buses) == 2
    assert old.unbound and old.last_io() == pytest.approx(0.3)
    assert [s.state for s in world.statuses(1, 0.4, 0.5)][:1] == [DaemonState.FAULT]
    assert loop.daemon.state is DaemonState.MONITORING
    assert world.statuses(1, 0.6)[-1].state is DaemonState.MONITORING


def test_bus_that_breaks_silently_is_replaced_by_a_new_one(simulate: Simulate) -> None:
    # recv returns None for ever and every send fails (ENXIO), without a receive exception. A
    # failed send while nothing was received for input_timeout_s (0.05 s) makes the bus broken:
    # a bus fault, and the bus is replaced after the backoff delay (0.1 s).
    world, loop = simulate(end=1.5)
    world.at(0.3, lambda: world.link_delete(silent=True))
    world.at(0.35, world.link_create)
    world.command(1.2, CommandCode.RESET)
    run(world, loop)
    daemon = loop.daemon
    notifier = recorded(loop)
    # The input timeout is FAULT_INPUT_LOSS; its stop frame cannot be sent (ENXIO), nor the
    # status frames.
    assert daemon.counts["fault_fault_input_loss"] == 1
    assert daemon.counts["send_failures"] > 10
    # One outage, one bus fault.
    assert daemon.counts["bus_faults"] == 1 and daemon.counts["fault_fault_bus"] == 1
    # Replaced: the broken bus closed at the reopen, never used again; one new bus.
    assert len(world.opens) == 2, world.opens
    old, _ = world.buses  # and one new bus, buses[1]
    assert old.closed and old.unbound
    assert 0.4 <= world.opens[1] <= 0.5
    assert old.last_io() <= world.opens[1]
    assert loop.daemon.bus.reconnects == 1 and loop.daemon.bus.replaced == 1
    assert world.waited == 0.0  # the broken bus stayed in service during the backoff delay
    # The pending FAULT_INPUT_LOSS stop went out on the new bus at once, with its K copies.
    stops = world.stops(1)
    assert [s.reason for _, s in stops] == [StopReason.FAULT_INPUT_LOSS] * 3
    assert [s.repeat for _, s in stops] == [0, 1, 2]
    assert stops[0][0] == pytest.approx(world.opens[1])
    # Frames again; RESET accepted; monitoring resumed.
    assert world.statuses(1, 1.0), "no status frame after the interface is back"
    assert world.statuses(1, 1.3)[-1].state is DaemonState.MONITORING
    # The watchdog was fed: the loop was replacing the bus (healthy), never holding it broken.
    assert max_gap(notifier.times("WATCHDOG=1"), 0.0, 1.5) <= WATCHDOG_S / 2


def test_a_stop_frame_that_never_left_is_not_reported_as_sent(
    simulate: Simulate, caplog: pytest.LogCaptureFixture
) -> None:
    # The link goes down and stays down: the FAULT_BUS stop of the receive failure (ENETDOWN)
    # and its retries on the new bus never reach a bus.
    world, loop = simulate(end=0.8)
    world.at(0.3, world.link_down)
    with caplog.at_level(logging.INFO, logger="vcs_edge.daemon"):
        run(world, loop)
    assert not world.stops()
    daemon = loop.daemon
    events = sorted(Path(daemon.config.events.dir).glob("*fault-bus.npz"))
    assert len(events) == 1 and read_meta(events[0])["reason"] == "FAULT_BUS"
    assert read_meta(events[0])["stop_sent"] is False
    assert read_meta(events[0])["stop_pending"] is True
    assert daemon.counts["stops_sent"] == 0 and daemon.counts["stops_failed"] == 1
    line = daemon.status_line()
    assert "stops_sent=0 stops_failed=1" in line and "stop_pending=FAULT_BUS" in line
    messages = [r.getMessage() for r in caplog.records]
    assert not [m for m in messages if m.startswith("STOP sent")]
    failed = [r for r in caplog.records if r.getMessage().startswith("STOP NOT SENT: FAULT_BUS")]
    assert len(failed) == 1 and failed[0].levelno == logging.ERROR  # rate-limited: once
    # Every retry failed and was counted, none logged as a new bus fault.
    assert daemon.counts["bus_faults"] == 1


def test_the_stop_of_a_bus_fault_reaches_the_bus_once_it_is_back(simulate: Simulate) -> None:
    world, loop = simulate(end=1.0)
    world.at(0.3, world.link_down)
    world.at(0.6, world.link_up)
    run(world, loop)
    assert loop.daemon.bus.reconnects == 1 and loop.daemon.state is DaemonState.FAULT
    assert world.statuses(1, 0.6)  # the new bus works: status frames go out
    stops = world.stops(1)
    # As soon as the bus works (retries every 10 ms while it does not), the whole schedule:
    # K = 3 copies, 2 ms apart, one alive counter, the fault's reason, mask 0.
    assert [s.reason for _, s in stops] == [StopReason.FAULT_BUS] * 3
    assert [s.repeat for _, s in stops] == [0, 1, 2]
    assert len({s.counter for _, s in stops}) == 1 and stops[0][1].joint_mask == 0
    assert 0.6 <= stops[0][0] <= 0.6 + 0.011
    assert [b[0] - a[0] for a, b in itertools.pairwise(stops)] == pytest.approx([0.002] * 2)
    # Nothing before the link came back (the ENETDOWN sends never left), nothing after the
    # schedule: the daemon stays latched in FAULT, without stopping again.
    assert all(t >= 0.6 for t, _ in stops)
    daemon = loop.daemon
    assert daemon.counts["stops_sent"] == 1 and daemon.counts["stops_failed"] == 1
    assert daemon.counts["stops_resent"] == 1
    assert daemon.stops.last_reason is StopReason.FAULT_BUS
    assert "stop_pending" not in daemon.status_line()


def test_a_collision_stop_that_failed_is_sent_once_the_bus_sends_again(
    simulate: Simulate,
) -> None:
    # The bus receives but cannot send (a full transmit queue: ENOBUFS) when a collision trips:
    # the COLLISION stop is pending, the daemon stays latched in COLLISION, and the stop goes
    # out with its joint mask as soon as a send succeeds again, on the same bus.
    world, loop = simulate(end=1.5)
    world.at(0.9, lambda: setattr(world, "tx_error", enobufs))
    world.at(0.9, lambda: world.contact(joint=2, amps=6.0))
    world.at(0.93, lambda: setattr(world, "tx_error", None))
    world.at(1.0, world.no_contact)
    world.command(1.2, CommandCode.RESET)
    run(world, loop)
    daemon = loop.daemon
    assert len(world.buses) == 1  # sends came back before the backoff delay ended: kept
    stops = world.stops(0)
    assert [s.reason for _, s in stops] == [StopReason.COLLISION] * 3
    assert [s.repeat for _, s in stops] == [0, 1, 2]
    assert all(s.joint_mask == 0b10 for _, s in stops)
    assert 0.93 <= stops[0][0] <= 0.93 + 0.011
    events = sorted(Path(daemon.config.events.dir).glob("*.npz"))
    kinds = [read_meta(p)["kind"] for p in events]
    assert kinds == ["collision", "fault-bus"]  # the failed stop is a bus fault, recorded
    meta = read_meta(events[0])
    assert meta["stop_sent"] is False and meta["stop_pending"] is True
    assert daemon.counts["stops_failed"] == 1 and daemon.counts["stops_sent"] == 1
    assert daemon.counts["bus_faults"] == 1 and daemon.counts["collisions"] == 1
    # Latched in COLLISION until the RESET, then monitoring again.
    assert all(s.state is DaemonState.COLLISION for s in world.statuses(0, 0.95, 1.2))
    assert world.statuses(0, 1.3)[-1].state is DaemonState.MONITORING


def test_a_reset_drops_a_stop_that_never_reached_a_bus(simulate: Simulate) -> None:
    # The bus receives (the RESET arrives) but does not send. The operator's RESET ends the
    # latch and drops the stale COLLISION stop; the bus being still broken is a new bus fault
    # at once, and its FAULT_BUS stop is the one that goes out when the bus sends again.
    world, loop = simulate(end=1.0)
    world.at(0.3, lambda: setattr(world, "tx_error", enobufs))
    world.at(0.3, lambda: world.contact(joint=2, amps=6.0))
    world.at(0.4, world.no_contact)
    world.command(0.5, CommandCode.RESET)
    world.at(0.7, lambda: setattr(world, "tx_error", None))
    run(world, loop)
    daemon = loop.daemon
    stops = world.stops()
    assert [s.reason for _, s in stops] == [StopReason.FAULT_BUS] * 3
    assert stops[0][0] >= 0.7
    assert daemon.counts["stops_failed"] == 2 and daemon.counts["stops_dropped"] == 1
    assert daemon.counts["bus_faults"] == 2  # before and after the RESET
    assert daemon.state is DaemonState.FAULT
    assert daemon.stops.last_reason is StopReason.FAULT_BUS
