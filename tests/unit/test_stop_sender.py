"""The stop sender at its own interface (vcs_edge/daemon/stop_sender.py), on a real protocol
from configs/ns12.yaml and a real BusHealth whose ``send`` is a plain function that records
the frames a bus took, or raises ``can.CanOperationError`` when told to."""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter
from pathlib import Path

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vcs_edge.config import Reaction, RobotConfig, load_config
from vcs_edge.daemon.bus_health import BusHealth
from vcs_edge.daemon.stop_sender import STOP_RETRY_S, StopSender
from vcs_edge.daemon.supervisor import RateLimitedLog
from vcs_edge.frames import Protocol, StopFrame, StopReason

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
CONFIG = load_config(CONFIGS / "ns12.yaml")
PROTOCOL = CONFIG.protocol_frames()
K = CONFIG.protocol.stop_repeats
INTERVAL = CONFIG.protocol.stop_interval_s
T0 = 100.0  # the daemon's clock (monotonic): not 0


class Wire:
    """The ``send`` of a bus: records what it took; raises while ``failing`` (or for the next
    ``fail_next`` calls)."""

    def __init__(self, protocol: Protocol) -> None:
        self.protocol = protocol
        self.failing = False
        self.fail_next = 0
        self.taken: list[can.Message] = []
        self.tried = 0

    def __call__(self, msg: can.Message) -> None:
        self.tried += 1
        if self.failing or self.fail_next > 0:
            self.fail_next = max(0, self.fail_next - 1)
            raise can.CanOperationError("no buffer space")
        self.taken.append(msg)

    def stops(self) -> list[StopFrame]:
        stop_id = self.protocol.stop.frame_id
        return [self.protocol.decode_stop(m) for m in self.taken if m.arbitration_id == stop_id]


class Rig:
    def __init__(self, config: RobotConfig = CONFIG, *, observe: bool = False) -> None:
        self.protocol = config.protocol_frames()
        self.wire = Wire(self.protocol)
        self.counts: Counter[str] = Counter()
        self.woken: list[float] = []
        ratelog = RateLimitedLog(logging.getLogger("test.stop_sender"), 10.0)
        self.bus = BusHealth(self.wire, config.supervision, self.counts, ratelog, self.woken.append)
        self.stops = StopSender(
            self.protocol,
            config.protocol,
            config.supervision,
            self.bus,
            self.counts,
            ratelog,
            self.woken.append,
            observe=observe,
        )
        self.bus.on_works = self.stops.retry_now  # as the daemon wires them
        self.bus.opened(T0)

    def poll_until(self, t_end: float, step: float = 0.0005) -> None:
        n = round((t_end - T0) / step)
        for i in range(n + 1):
            self.stops.poll(T0 + i * step, bus_down=self.bus.down)


def sent_at(rig: Rig) -> list[tuple[int, int]]:
    return [(s.counter, s.repeat) for s in rig.wire.stops()]


def test_first_copy_at_once_then_repeats_at_the_interval() -> None:
    rig = Rig()
    assert rig.stops.send(0b101, StopReason.COLLISION, T0) is True
    first = rig.wire.stops()
    assert len(first) == 1  # inside the call that decided the stop, before any poll
    assert first[0] == StopFrame(0b101, StopReason.COLLISION, 0, 0)
    assert rig.counts["stops_sent"] == 1 and rig.stops.pending is None
    assert T0 in rig.woken
    for k in range(1, K):
        due = T0 + k * INTERVAL
        assert rig.stops.deadline(bus_down=False) == pytest.approx(due)
        rig.stops.poll(due - INTERVAL / 10, bus_down=False)  # not yet
        assert len(rig.wire.stops()) == k
        rig.stops.poll(due, bus_down=False)
        assert len(rig.wire.stops()) == k + 1
    assert rig.stops.deadline(bus_down=False) == float("inf")
    rig.stops.poll(T0 + 1.0, bus_down=False)
    copies = rig.wire.stops()
    assert [c.repeat for c in copies] == list(range(K))
    assert {(c.joint_mask, c.reason, c.counter) for c in copies} == {
        (0b101, StopReason.COLLISION, 0)
    }
    assert rig.counts["stops_sent"] == 1  # one event, not K


def test_the_next_event_has_the_next_counter() -> None:
    rig = Rig()
    rig.stops.send(1, StopReason.COLLISION, T0)
    rig.poll_until(T0 + 0.02)
    rig.stops.send(2, StopReason.FAULT_BUS, T0 + 0.03)
    rig.poll_until(T0 + 0.05)
    by_counter: dict[int, set[tuple[int, StopReason]]] = {}
    for s in rig.wire.stops():
        by_counter.setdefault(s.counter, set()).add((s.joint_mask, s.reason))
    assert by_counter == {0: {(1, StopReason.COLLISION)}, 1: {(2, StopReason.FAULT_BUS)}}
    assert sent_at(rig) == [(0, k) for k in range(K)] + [(1, k) for k in range(K)]
    assert rig.counts["stops_sent"] == 2


def test_a_failed_first_copy_is_pending_and_retried_after_stop_retry_s() -> None:
    rig = Rig()
    rig.wire.failing = True
    assert rig.stops.send(0b11, StopReason.COLLISION, T0) is False
    assert rig.stops.pending is not None and rig.stops.pending.counter == 0
    assert not rig.stops.pending.delivered
    assert rig.counts["stops_failed"] == 1 and rig.counts["stops_sent"] == 0
    assert rig.stops.deadline(bus_down=False) == pytest.approx(T0 + STOP_RETRY_S)
    rig.wire.failing = False
    tried = rig.wire.tried
    rig.stops.poll(T0 + STOP_RETRY_S * 0.9, bus_down=False)  # not before its time
    assert rig.wire.tried == tried and rig.stops.pending is not None
    rig.stops.poll(T0 + STOP_RETRY_S, bus_down=False)
    assert rig.stops.pending is None
    assert rig.counts["stops_resent"] == 1
    assert rig.counts["stops_sent"] == 1  # delivered late: it is sent now
    rig.poll_until(T0 + STOP_RETRY_S + K * INTERVAL + 0.01)
    assert sent_at(rig) == [(0, k) for k in range(K)]  # all K copies, one counter
    assert {(s.joint_mask, s.reason) for s in rig.wire.stops()} == {(0b11, StopReason.COLLISION)}


def test_a_retry_that_fails_is_tried_again_every_stop_retry_s() -> None:
    rig = Rig()
    rig.wire.failing = True
    rig.stops.send(1, StopReason.FAULT_BUS, T0)
    t = T0 + STOP_RETRY_S
    rig.stops.poll(t, bus_down=False)
    assert rig.stops.pending is not None and rig.counts["stops_resent"] == 0
    assert rig.stops.deadline(bus_down=False) == pytest.approx(t + STOP_RETRY_S)
    rig.wire.failing = False
    rig.stops.poll(t + STOP_RETRY_S, bus_down=False)
    assert rig.stops.pending is None and rig.counts["stops_resent"] == 1
    assert rig.counts["stops_failed"] == 1  # the event failed once; retries are not events


def test_a_pending_stop_goes_at_once_when_the_bus_works_again() -> None:
    rig = Rig()
    rig.wire.failing = True
    rig.stops.send(1, StopReason.COLLISION, T0)
    rig.wire.failing = False
    t = T0 + STOP_RETRY_S / 4
    # some other frame (a status frame) goes through: the bus works again
    assert rig.bus.transmit(can.Message(arbitration_id=0x123, data=b"\0"), t)
    assert rig.stops.deadline(bus_down=False) == t
    rig.stops.poll(t, bus_down=False)
    assert rig.stops.pending is None
    assert sent_at(rig) == [(0, 0)]


def test_no_retry_while_the_bus_is_down_then_at_once_on_a_new_bus() -> None:
    rig = Rig()
    rig.wire.failing = True
    rig.stops.send(1, StopReason.COLLISION, T0)
    rig.bus.lost()
    rig.wire.failing = False
    assert rig.stops.deadline(bus_down=True) == float("inf")
    rig.stops.poll(T0 + 1.0, bus_down=True)
    assert rig.wire.stops() == [] and rig.stops.pending is not None
    t = T0 + 1.5
    rig.bus.opened(t)
    rig.stops.retry_now(t)  # what the daemon's bus_opened does
    assert rig.stops.deadline(bus_down=False) == t
    rig.stops.poll(t, bus_down=False)
    assert sent_at(rig) == [(0, 0)] and rig.stops.pending is None


def test_a_failed_repeat_of_the_latest_stop_makes_it_pending_with_all_k_copies() -> None:
    rig = Rig()
    rig.stops.send(4, StopReason.COLLISION, T0)
    rig.wire.fail_next = 1  # the first repeat fails
    rig.stops.poll(T0 + INTERVAL, bus_down=False)
    pending = rig.stops.pending
    assert pending is not None and pending.delivered and pending.counter == 0
    assert rig.stops.deadline(bus_down=False) == pytest.approx(T0 + INTERVAL + STOP_RETRY_S)
    rig.poll_until(T0 + 0.05)
    assert rig.stops.pending is None
    assert rig.counts["stops_resent"] == 1 and rig.counts["stops_sent"] == 1
    assert sent_at(rig) == [(0, 0)] + [(0, k) for k in range(K)]


def test_a_failed_repeat_of_a_superseded_stop_is_not_retried() -> None:
    rig = Rig()
    rig.stops.send(1, StopReason.COLLISION, T0)
    rig.stops.send(2, StopReason.FAULT_BUS, T0)  # a newer stop before the first's repeats
    rig.wire.fail_next = 1  # the first event's first repeat
    rig.poll_until(T0 + 0.05)
    assert rig.stops.pending is None and rig.counts["stops_resent"] == 0
    assert (0, 1) not in sent_at(rig)
    assert [r for c, r in sent_at(rig) if c == 1] == list(range(K))


def test_a_new_stop_supersedes_a_pending_one() -> None:
    rig = Rig()
    rig.wire.failing = True
    rig.stops.send(1, StopReason.COLLISION, T0)
    rig.wire.failing = False
    assert rig.stops.send(2, StopReason.COLLISION, T0 + 0.001)
    assert rig.stops.pending is None
    rig.poll_until(T0 + 0.05)
    assert {s.counter for s in rig.wire.stops()} == {1}  # the old event never went out


def test_clear_drops_the_pending_stop_and_counts_it_once() -> None:
    rig = Rig()
    rig.stops.clear()
    assert rig.counts["stops_dropped"] == 0
    rig.wire.failing = True
    rig.stops.stop(7, StopReason.FAULT_INPUT_LOSS, T0)
    assert rig.stops.last_reason is StopReason.FAULT_INPUT_LOSS and not rig.stops.last_sent
    assert rig.stops.pending is not None
    rig.stops.clear()
    rig.stops.clear()
    assert rig.counts["stops_dropped"] == 1
    assert rig.stops.pending is None and rig.stops.last_reason is None
    assert rig.stops.deadline(bus_down=False) == float("inf")
    rig.wire.failing = False
    rig.poll_until(T0 + 0.05)
    assert rig.wire.stops() == []  # a RESET dropped it: it is not sent late


@pytest.mark.parametrize(
    ("key", "reason"),
    [
        ("input_loss_reaction", StopReason.FAULT_INPUT_LOSS),
        ("bus_fault_reaction", StopReason.FAULT_BUS),
        ("foreign_tx_reaction", StopReason.FAULT_FOREIGN_TX),
        ("internal_fault_reaction", StopReason.FAULT_INTERNAL),
    ],
)
def test_a_report_reaction_suppresses_that_fault_stop_only(key: str, reason: StopReason) -> None:
    sup = dataclasses.replace(CONFIG.supervision, **{key: Reaction.REPORT})
    rig = Rig(dataclasses.replace(CONFIG, supervision=sup))
    rig.stops.stop(1, reason, T0)
    assert rig.wire.stops() == [] and not rig.stops.last_sent
    assert rig.counts["stops_suppressed"] == 1 and rig.stops.last_reason is reason
    others = [r for r in StopReason if r is not reason]
    for i, other in enumerate(others):
        rig.stops.stop(1, other, T0 + 0.1 * (i + 1))
        assert rig.stops.last_sent and rig.stops.last_reason is other
    assert rig.counts["stops_suppressed"] == 1
    assert [s.reason for s in rig.wire.stops() if s.repeat == 0] == others


def test_observe_mode_suppresses_every_stop() -> None:
    rig = Rig(observe=True)
    for i, reason in enumerate(StopReason):
        rig.stops.stop(0b11, reason, T0 + i)
        assert not rig.stops.last_sent and rig.stops.last_reason is reason
    rig.poll_until(T0 + len(StopReason))
    assert rig.wire.stops() == [] and rig.counts["stops_suppressed"] == len(StopReason)


def test_interval_zero_sends_all_copies_in_the_call() -> None:
    config = dataclasses.replace(
        CONFIG, protocol=dataclasses.replace(CONFIG.protocol, stop_interval_s=0.0)
    )
    rig = Rig(config)
    rig.stops.send(1, StopReason.COLLISION, T0)
    assert sent_at(rig) == [(0, k) for k in range(K)]


# --- the invariant, whatever the bus does ----------------------------------------------------

OPS = st.lists(
    st.one_of(
        st.tuples(st.just("stop"), st.integers(1, 4)),  # a new stop event, after n ms
        st.tuples(st.just("wait"), st.integers(1, 15)),  # polls for n ms
        st.tuples(st.just("fail"), st.integers(0, 6)),  # the next n sends fail
        st.tuples(st.just("down"), st.booleans()),  # all sends fail from now (or not)
    ),
    max_size=40,
)


@settings(max_examples=150, deadline=None)
@given(OPS)
def test_every_delivered_event_is_one_counter_whatever_the_bus_does(ops) -> None:
    rig = Rig()
    t_ms = 0
    events = 0
    first_failed = 0

    def poll_ms(n: int) -> None:
        nonlocal t_ms
        for _ in range(n):
            t_ms += 1
            rig.stops.poll(T0 + t_ms / 1000, bus_down=False)

    for op, arg in ops:
        if op == "stop" and events < 15:  # 15 < the 4-bit counter's wrap
            poll_ms(arg)
            # the mask names the event: event i has mask i + 1
            if not rig.stops.send(events + 1, StopReason.COLLISION, T0 + t_ms / 1000):
                first_failed += 1
            events += 1
        elif op == "wait":
            poll_ms(arg)
        elif op == "fail":
            rig.wire.fail_next = arg
        elif op == "down":
            rig.wire.failing = arg
    rig.wire.failing = False
    rig.wire.fail_next = 0
    poll_ms(100)  # the bus works: everything due goes

    stops = rig.wire.stops()
    for s in stops:
        assert s.counter == s.joint_mask - 1  # each copy carries its own event's counter
        assert 0 <= s.repeat < K
    delivered = {s.counter for s in stops}
    assert len(delivered) == rig.counts["stops_sent"]
    assert rig.counts["stops_failed"] == first_failed
    assert rig.stops.pending is None
    if events:
        latest = events - 1  # the latest stop always gets through, with all K copies
        assert {s.repeat for s in stops if s.counter == latest} == set(range(K))
    # an event's copies go in order of the counter: no older event after a newer one's first
    seen_first = [s.counter for s in stops if s.repeat == 0]
    assert seen_first == sorted(seen_first)
