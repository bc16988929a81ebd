"""HIL: a long collision-free cyclic run, then the robot falls silent (issue 5, tests 2 and 6).

One daemon, one robot run: at least a minute of robot time of collision-free work cycles
(the frame player, 100 Hz in CI; the long variant 1 kHz for ten minutes), during which no stop
frame may appear and the status frames must come at the configured rate; then the robot stops
sending while armed, and the daemon must enter FAULT and send the configured stop
(FAULT_INPUT_LOSS) within ``supervision.input_timeout_s``.
"""

from __future__ import annotations

import itertools
import math
import statistics
import time
from dataclasses import dataclass
from typing import Any

import pytest

from . import daemon_rig as r

pytestmark = pytest.mark.hil

STATUS_HZ = 20.0  # protocol.status.rate_hz of hil-ns12.yaml
TIMEOUT_S = 2.0  # supervision.input_timeout_s of hil-ns12.yaml


@dataclass
class CyclicRun:
    rate_hz: float
    armed_cycles: int
    first_armed: int  # robot cycle
    t_first_armed: float
    t_last: float  # kernel time of the robot's last frame
    t_caught_up: float  # the daemon's status answering a probe sent after the robot's last frame
    statuses: list[tuple[float, Any]]
    counters: list[tuple[float, Any]]
    stops: list[tuple[r.Frame, Any]]
    cycles_seen: int
    daemon_rc: int
    fault_events: list[dict[str, Any]]
    collision_events: list[dict[str, Any]]
    cpu_s: float
    wall_s: float


VARIANTS = [
    pytest.param((r.ROBOT_HZ, 60.0), id=f"{r.ROBOT_HZ}Hz-1min"),
    pytest.param((r.LONG_ROBOT_HZ, 600.0), id=f"{r.LONG_ROBOT_HZ}Hz-10min", marks=pytest.mark.long),
]


@pytest.fixture(scope="module", params=VARIANTS)
def cyclic(request: pytest.FixtureRequest, can_iface: Any, tmp_path_factory: Any) -> CyclicRun:
    from vcs_edge.frames import CommandResult, DaemonState

    rate, seconds = request.param
    run = r.cyclic_run_1khz() if rate == r.LONG_ROBOT_HZ else r.cyclic_run().at_rate(rate)
    loops = math.ceil(seconds * rate / run.cycles)  # canplayer -l: the daemon starts first
    with r.Rig(can_iface, tmp_path_factory.mktemp(f"cyclic{rate}"), limit=None) as rig:
        cfg = rig.config(robot_hz=rate)
        obs = rig.observer()
        since = time.time()
        daemon = rig.daemon(cfg)
        # armed to the end: the robot falls silent while the drives are on
        log = rig.player_log(run, unarmed_after=0)  # (encoded while the daemon starts)
        status = rig.wait_up(daemon, obs, since)
        assert status.state is DaemonState.IDLE
        cpu0, wall0 = daemon.cpu_seconds(), time.monotonic()
        rig.play(log, loops=loops).wait(seconds * 10 + 300)
        t_last = obs.wait_cycle(loops * log.cycles - 1, 60)
        # A probe: a command frame with a bad CRC (rejected, counted, answered by a status at
        # once). Its status shows when the daemon has worked through its receive queue.
        probe = bytearray.fromhex(rig.command(_code("RESET"), counter=1).split("#")[1])
        probe[0] ^= 0xFF
        rig.cansend(f"{r.COMMAND_ID:03X}#{probe.hex().upper()}")
        t_caught, _ = obs.wait_status(
            lambda s: s.last_command_result is CommandResult.BAD_CRC,
            120,
            since=t_last,
            what="the status answering the probe",
        )
        _stop, _ = obs.wait_stop(120, since=t_last)
        obs.wait_status(lambda s: s.state is DaemonState.FAULT, 60, since=t_last)
        cpu1, wall1 = daemon.cpu_seconds(), time.monotonic()
        # the counters after everything was processed
        obs.wait_counters(lambda c: True, 30, since=time.time())
        events = cfg.parent / "events"
        r.wait_until(lambda: r.events(events, "fault-input_loss"), 60, "the fault event file")
        rc = daemon.stop()
        first_armed = 0
        return CyclicRun(
            rate_hz=rate,
            armed_cycles=loops * log.cycles,
            first_armed=first_armed,
            t_first_armed=obs.cycle_time(first_armed),
            t_last=t_last,
            t_caught_up=t_caught,
            statuses=obs.statuses(),
            counters=obs.counters(),
            stops=obs.stops(),
            cycles_seen=obs.robot_cycles(),
            daemon_rc=rc,
            fault_events=r.events(events, "fault-input_loss"),
            collision_events=r.events(events, "collision"),
            cpu_s=cpu1 - cpu0,
            wall_s=wall1 - wall0,
        )


def _code(name: str) -> Any:
    from vcs_edge.frames import CommandCode

    return CommandCode[name]


def test_collision_free_cyclic_run_no_stop_and_status_at_rate(
    cyclic: CyclicRun, hil_report: Any
) -> None:
    """At least a minute of robot time of collision-free work cycles: no stop frame, no
    collision event; every status frame E2E-valid, none lost (alive counter), MONITORING
    throughout, at the configured rate in robot time; every robot frame counted."""
    from vcs_edge.frames import DaemonState

    c = cyclic
    rate = c.rate_hz
    assert c.armed_cycles / rate >= 60.0
    assert c.cycles_seen == c.first_armed + c.armed_cycles, "the observer missed robot frames"
    before = [s for s in c.stops if s[0].ts <= c.t_last]
    assert not before, f"stop frame during the collision-free run: {before[:3]}"
    assert not c.collision_events, c.collision_events

    # every status frame: E2E-valid (decoded), none lost or repeated (alive counter + 1)
    counters = [s.counter for _, s in c.statuses]
    gaps = [(b - a) % 16 for a, b in itertools.pairwise(counters)]
    assert set(gaps) == {1}, f"status alive counter steps {sorted(set(gaps))}"
    # from one second after arming to the robot's last frame: MONITORING, armed
    t0 = c.t_first_armed + 1.0
    window = [(t, s) for t, s in c.statuses if t0 <= t <= c.t_last]
    assert {s.state for _, s in window} == {DaemonState.MONITORING}
    assert all(s.armed and s.last_stop_reason is None for _, s in window)
    # the rate in robot time: status frames per second of robot cycles
    robot_s = (c.armed_cycles - rate) / rate
    status_rate = len(window) / robot_s
    intervals = sorted(b - a for (a, _), (b, _) in itertools.pairwise(window))
    p = {q: intervals[int(q / 100 * (len(intervals) - 1))] * 1000 for q in (1, 50, 99)}
    line = (
        f"cyclic run {rate:.0f} Hz, {c.armed_cycles / rate:.0f} s of robot time: {len(window)} "
        f"status frames = {status_rate:.2f} per robot second (configured {STATUS_HZ:g}); "
        f"intervals p1 {p[1]:.0f} ms, median {p[50]:.0f} ms, p99 {p[99]:.0f} ms, max "
        f"{intervals[-1] * 1000:.0f} ms; daemon CPU {c.cpu_s:.1f} s in {c.wall_s:.1f} s "
        f"({1000 * c.cpu_s / (c.first_armed + c.armed_cycles):.2f} ms per robot cycle)"
    )
    print("\n" + line)
    hil_report.add(f"cyclic_status_rate_{rate:.0f}", status_rate, line)
    assert 0.85 * STATUS_HZ <= status_rate <= 1.15 * STATUS_HZ
    assert 0.8 / STATUS_HZ <= statistics.median(intervals) <= 1.2 / STATUS_HZ

    # every robot frame reached the daemon: FramesRx = 4 per cycle + the probe (mod 65536)
    last = c.counters[-1][1]
    sent = 4 * (c.first_armed + c.armed_cycles) + 1
    assert last.frames == sent % 65536, (last, sent)
    assert last.rejected == 1  # the probe's bad CRC
    # Cycles the daemon could not pair: the emulated canplayer is sometimes descheduled in the
    # middle of a cycle for longer than pairing.max_age_s. Rare; none on a quiet host.
    assert last.incomplete <= max(3, c.armed_cycles // 50), last


def test_input_loss_faults_and_stops_within_the_timeout(cyclic: CyclicRun) -> None:
    """The robot falls silent while armed: FAULT, and the stop frame (FAULT_INPUT_LOSS, joint
    mask 0, K valid repeats) after input_timeout_s, neither before nor much later (ratios
    against the configured timeout, from kernel timestamps)."""
    from vcs_edge.frames import DaemonState, StopReason

    c = cyclic
    after = [(f, s) for f, s in c.stops if f.ts > c.t_last]
    assert len(after) == 3, after  # K = 3 copies of one stop event
    assert [s.repeat for _, s in after] == [0, 1, 2]
    assert {(s.reason, s.joint_mask, s.counter) for _, s in after} == {
        (StopReason.FAULT_INPUT_LOSS, 0, 0)
    }
    t_stop = after[0][0].ts
    # Not before the timeout after the last frame; and at most 1.5 timeouts after the daemon
    # had worked through its receive queue (on a slow guest it may lag the robot).
    early = (t_stop - c.t_last) / TIMEOUT_S
    late = (t_stop - max(c.t_last, c.t_caught_up)) / TIMEOUT_S
    print(
        f"\ninput loss: stop {1000 * (t_stop - c.t_last):.0f} ms after the robot's last frame "
        f"({early:.2f} timeouts), {1000 * (t_stop - c.t_caught_up):+.0f} ms after the daemon "
        f"caught up; input_timeout_s {TIMEOUT_S}"
    )
    assert early >= 0.9
    assert late <= 1.5
    final = [s for t, s in c.statuses if t >= t_stop]
    assert final and final[-1].state is DaemonState.FAULT
    assert final[-1].last_stop_reason is StopReason.FAULT_INPUT_LOSS
    (event,) = c.fault_events
    assert event["reason"] == "FAULT_INPUT_LOSS" and event["stop_sent"] is True
    assert event["state_before"] == "MONITORING" and event["state_after"] == "FAULT"
    assert c.daemon_rc == 0
