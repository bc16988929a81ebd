"""Bus health at its own interface (vcs_edge/daemon/bus_health.py): the verdict on the bus from
sends (a plain ``send`` function that raises ``can.CanOperationError`` when told to) and from
error frames, with the supervision settings of configs/ns12.yaml."""

from __future__ import annotations

import dataclasses
import itertools
import logging
from collections import Counter
from pathlib import Path

import can
import pytest

from vcs_edge.config import SupervisionConfig, load_config
from vcs_edge.daemon.bus_health import OUTAGE_QUIET_S, BusHealth, Care
from vcs_edge.daemon.supervisor import (
    CAN_ERR_BUSOFF,
    CAN_ERR_PROT,
    RateLimitedLog,
)

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SUP = load_config(CONFIGS / "ns12.yaml").supervision
N = SUP.send_failures_fault
TIMEOUT = SUP.input_timeout_s
T0 = 100.0
MSG = can.Message(arbitration_id=0x321, data=b"\x01\x02")


class Wire:
    def __init__(self) -> None:
        self.failing = False
        self.taken: list[can.Message] = []

    def __call__(self, msg: can.Message) -> None:
        if self.failing:
            raise can.CanOperationError("Transmit buffer full")
        self.taken.append(msg)


class Rig:
    def __init__(self, sup: SupervisionConfig = SUP) -> None:
        self.wire = Wire()
        self.counts: Counter[str] = Counter()
        self.woken: list[float] = []
        self.works_at: list[float] = []
        self.bus = BusHealth(
            self.wire,
            sup,
            self.counts,
            RateLimitedLog(logging.getLogger("test.bus_health"), 10.0),
            self.woken.append,
        )
        self.bus.on_works = self.works_at.append
        self.bus.opened(T0)

    def fail(self, now: float, *, stop: bool = False) -> bool:
        self.wire.failing = True
        return self.bus.transmit(MSG, now, stop=stop)

    def ok(self, now: float, *, stop: bool = False) -> bool:
        self.wire.failing = False
        return self.bus.transmit(MSG, now, stop=stop)


def error_frame(cls: int, data: bytes = b"\0" * 8) -> can.Message:
    return can.Message(arbitration_id=cls, data=data, is_error_frame=True)


def test_config_values_are_the_ones_tested() -> None:
    assert N >= 2 and TIMEOUT > 0  # the tests below need at least two failures to matter


@pytest.mark.parametrize("n", [N, N + 2])
def test_broken_after_n_consecutive_failed_sends(n: int) -> None:
    rig = Rig(dataclasses.replace(SUP, send_failures_fault=n))
    step = TIMEOUT / (4 * n)  # frames keep coming: only the count can break the bus
    t = T0
    for i in range(1, n):
        t += step
        rig.bus.received(t)
        assert rig.fail(t) is False
        assert not rig.bus.broken, f"broken after {i} of {n} failures"
        assert rig.bus.take_fault() is None  # a failed status frame alone is no fault
    t += step
    rig.bus.received(t)
    rig.fail(t)
    assert rig.bus.broken
    assert f"{n} consecutive sends failed" in rig.bus.broken_reason
    assert rig.counts["send_failures"] == n
    fault = rig.bus.take_fault()
    assert fault is not None and fault.startswith("bus broken:")
    assert rig.bus.take_fault() is None  # once


def test_a_success_in_between_restarts_the_count() -> None:
    rig = Rig()
    t = T0
    for _ in range(3):
        for _ in range(N - 1):
            t += 0.001
            rig.bus.received(t)
            rig.fail(t)
        rig.ok(t)
    assert not rig.bus.broken and rig.bus.works
    assert rig.counts["send_failures"] == 3 * (N - 1)


def test_broken_at_the_first_failure_after_input_timeout_of_silence() -> None:
    rig = Rig()
    rig.bus.received(T0)
    rig.fail(T0 + TIMEOUT * 1.01)
    assert rig.bus.broken and rig.counts["send_failures"] == 1
    assert "nothing was received" in rig.bus.broken_reason
    assert rig.bus.take_fault() == f"bus broken: {rig.bus.broken_reason}"


def test_one_failure_within_input_timeout_of_a_frame_is_not_broken() -> None:
    rig = Rig()
    rig.bus.received(T0)
    rig.fail(T0 + TIMEOUT * 0.99)
    assert not rig.bus.broken
    assert rig.bus.take_fault() is None


def test_silence_is_counted_from_the_bus_opening() -> None:
    rig = Rig()  # opened at T0, nothing received
    rig.fail(T0 + TIMEOUT * 0.9)
    assert not rig.bus.broken
    rig.fail(T0 + TIMEOUT * 1.01)
    assert rig.bus.broken


def test_a_received_frame_resets_the_silence() -> None:
    rig = Rig()
    rig.bus.received(T0 + TIMEOUT * 0.8)
    rig.fail(T0 + TIMEOUT * 1.5)  # 0.7 timeouts after the last frame
    assert not rig.bus.broken
    assert rig.bus.take_fault() is None


def test_a_stop_frame_that_fails_is_a_fault_even_when_the_bus_is_not_broken() -> None:
    rig = Rig()
    rig.bus.received(T0)
    rig.fail(T0 + 0.001, stop=True)
    assert not rig.bus.broken
    fault = rig.bus.take_fault()
    assert fault is not None and fault.startswith("stop frame could not be sent")
    assert rig.bus.take_fault() is None


def test_the_first_fault_is_kept_until_taken() -> None:
    rig = Rig()
    rig.bus.received(T0)
    rig.fail(T0 + 0.001, stop=True)
    for i in range(N):
        rig.fail(T0 + 0.002 + i * 0.001)
    assert rig.bus.broken
    fault = rig.bus.take_fault()
    assert fault is not None and fault.startswith("stop frame could not be sent")
    assert rig.bus.take_fault() is None


def test_on_works_on_the_first_success_and_after_failures_only() -> None:
    rig = Rig()
    rig.ok(T0 + 0.001)  # a new bus: its first success
    assert rig.works_at == [T0 + 0.001] and rig.bus.works
    rig.ok(T0 + 0.002)
    rig.ok(T0 + 0.003)
    assert rig.works_at == [T0 + 0.001]
    rig.fail(T0 + 0.004)
    assert not rig.bus.works
    rig.ok(T0 + 0.005)
    assert rig.works_at == [T0 + 0.001, T0 + 0.005]


def test_a_broken_bus_that_sends_again_is_not_broken() -> None:
    rig = Rig()
    rig.fail(T0 + 2 * TIMEOUT)
    assert rig.bus.broken
    rig.ok(T0 + 2 * TIMEOUT + 0.001)
    assert not rig.bus.broken and rig.bus.works
    assert rig.works_at == [T0 + 2 * TIMEOUT + 0.001]


def test_a_failed_send_wakes_the_poll() -> None:
    rig = Rig()
    rig.fail(T0 + 0.001)
    assert rig.woken  # the daemon's next poll raises the fault


def test_lost_sends_are_counted_but_say_nothing_then_opened_judges_afresh() -> None:
    rig = Rig()
    rig.fail(T0 + 2 * TIMEOUT)
    assert rig.bus.broken
    rig.bus.take_fault()
    rig.bus.lost()
    assert rig.bus.down and not rig.bus.works
    for i in range(3 * N):
        rig.fail(T0 + 1.0 + i, stop=i % 2 == 0)
    assert rig.counts["send_failures"] == 1 + 3 * N
    assert rig.bus.take_fault() is None  # no bus: nothing new about it
    rig.bus.still_broken()
    assert rig.bus.take_fault() is None  # reconnecting: not "still broken"
    t = T0 + 100.0
    rig.bus.opened(t)
    assert not rig.bus.down and not rig.bus.broken and rig.bus.broken_reason == ""
    for i in range(N - 1):  # the count starts again
        rig.fail(t + 0.001 * (i + 1))
    assert not rig.bus.broken


def test_still_broken_is_a_new_fault_while_broken() -> None:
    rig = Rig()
    rig.bus.still_broken()
    assert rig.bus.take_fault() is None
    rig.fail(T0 + 2 * TIMEOUT)
    assert rig.bus.take_fault() is not None
    rig.bus.still_broken()
    assert rig.bus.take_fault() == f"bus still broken: {rig.bus.broken_reason}"


# --- error frames ------------------------------------------------------------------------------


def test_bus_off_is_a_fault_at_once() -> None:
    rig = Rig()
    assert rig.bus.error_frame(error_frame(CAN_ERR_BUSOFF), T0) == "bus-off"
    assert rig.counts["bus_off"] == 1 and rig.counts["error_frames"] == 1


def test_other_error_frames_are_counted_only_without_a_limit() -> None:
    assert SUP.error_frames_fault == 0  # ns12.yaml: only bus-off is a fault
    rig = Rig()
    for i in range(50):
        assert rig.bus.error_frame(error_frame(CAN_ERR_PROT), T0 + i * 0.001) is None
    assert rig.counts["error_frames"] == 50 and rig.counts["bus_off"] == 0


def test_an_error_frame_rate_at_the_limit_is_a_fault() -> None:
    limit = 5
    rig = Rig(dataclasses.replace(SUP, error_frames_fault=limit))
    for i in range(limit - 1):
        assert rig.bus.error_frame(error_frame(CAN_ERR_PROT), T0 + i * 0.1) is None
    detail = rig.bus.error_frame(error_frame(CAN_ERR_PROT), T0 + 0.45)
    assert detail == f"{limit} error frames within 1 s"


def test_error_frames_further_apart_than_a_second_do_not_add_up() -> None:
    limit = 3
    rig = Rig(dataclasses.replace(SUP, error_frames_fault=limit))
    for i in range(10):
        assert rig.bus.error_frame(error_frame(CAN_ERR_PROT), T0 + i * 0.6) is None


# --- outages -----------------------------------------------------------------------------------


def test_finding_starts_an_outage_once() -> None:
    rig = Rig()
    assert rig.bus.finding(T0) is True
    assert rig.bus.finding(T0 + 0.1) is False
    assert rig.bus.finding(T0 + 5.0) is False  # no send in between: the same outage


def test_a_successful_send_after_failures_ends_the_outage() -> None:
    rig = Rig()
    rig.ok(T0)
    rig.fail(T0 + 0.001)
    assert rig.bus.finding(T0 + 0.001) is True
    rig.ok(T0 + 0.002)
    assert rig.bus.finding(T0 + 0.003) is True  # a new outage


def test_a_bus_off_outage_ends_once_the_bus_sends_and_is_quiet() -> None:
    rig = Rig()
    rig.ok(T0)  # the bus works; then bus-off findings while it still sends
    assert rig.bus.finding(T0) is True
    rig.ok(T0 + OUTAGE_QUIET_S / 2)
    assert rig.bus.finding(T0 + OUTAGE_QUIET_S / 2) is False  # still the same storm
    last = T0 + OUTAGE_QUIET_S / 2
    rig.ok(last + OUTAGE_QUIET_S * 0.9)  # sends, but not quiet long enough
    assert rig.bus.finding(last + OUTAGE_QUIET_S * 0.95) is False
    last += OUTAGE_QUIET_S * 0.95
    rig.ok(last + OUTAGE_QUIET_S)  # sends and was quiet long enough
    assert rig.bus.finding(last + OUTAGE_QUIET_S + 0.001) is True


def test_end_outage_makes_the_next_finding_new() -> None:
    rig = Rig()
    assert rig.bus.finding(T0) is True
    rig.bus.end_outage()
    assert rig.bus.finding(T0 + 0.001) is True


# --- the replacement schedule the loop follows (supervise) ----------------------------------


def _break(rig: Rig, t: float) -> float:
    for _ in range(N):
        rig.fail(t)
        t += TIMEOUT / (4 * N)
    assert rig.bus.broken
    return t


def test_a_broken_bus_is_kept_for_the_backoff_delay_then_replaced() -> None:
    rig = Rig()
    rig.ok(T0)
    assert rig.bus.supervise(T0) is Care.PROVEN and rig.bus.reconnects == 1  # the first bus
    t = _break(rig, T0 + 0.01)
    assert rig.bus.needs_care()
    assert rig.bus.supervise(t) is Care.NONE  # the delay starts
    reopen_at = rig.bus.reopen_at
    assert reopen_at == pytest.approx(t + SUP.reconnect_min_s)
    assert rig.bus.supervise(reopen_at - 1e-6) is Care.NONE
    assert rig.bus.supervise(reopen_at) is Care.REPLACE and rig.bus.replaced == 1
    rig.bus.lost()
    assert rig.bus.reopen_at is None and rig.bus.down
    rig.bus.opened(reopen_at + 0.001)
    assert rig.bus.needs_care() and rig.bus.supervise(reopen_at + 0.002) is Care.NONE  # unproven
    rig.ok(reopen_at + 0.003)
    assert rig.bus.supervise(reopen_at + 0.003) is Care.PROVEN and rig.bus.reconnects == 2
    assert not rig.bus.needs_care()


def test_a_broken_bus_that_sends_again_is_kept_and_the_backoff_starts_again() -> None:
    rig = Rig()
    rig.ok(T0)
    rig.bus.supervise(T0)
    t = _break(rig, T0 + 0.01)
    rig.bus.supervise(t)
    assert rig.bus.reopen_at is not None
    rig.ok(t + 0.001)  # the link came back up
    assert rig.bus.supervise(t + 0.001) is Care.NONE and rig.bus.reopen_at is None
    assert rig.bus.replaced == 0
    t = _break(rig, t + 0.01)
    rig.bus.supervise(t)
    assert rig.bus.reopen_at == pytest.approx(t + SUP.reconnect_min_s)  # reset by the send


def test_reconnect_delays_grow_exponentially_up_to_the_maximum() -> None:
    rig = Rig()
    delays = [rig.bus.next_delay() for _ in range(12)]
    assert delays[0] == SUP.reconnect_min_s
    assert all(b == min(2 * a, SUP.reconnect_max_s) for a, b in itertools.pairwise(delays))
    assert delays[-1] == SUP.reconnect_max_s
