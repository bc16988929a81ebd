"""HIL: the interface goes down and comes back (issue 5, test 7).

``ip link set vcan0 down`` while the robot works, then ``up``: the daemon reports it (FAULT,
LastStopReason FAULT_BUS in the status once frames can flow again, a fault-bus event), the
same process reconnects by itself (no restart), and after a RESET with cansend it monitors
again: a collision of the robot, restarted after the bounce, is detected. The substrate
behaviour behind it (ENETDOWN on send, one pending error per socket) is pinned down by
test_socketcan.py's link tests.
"""

from __future__ import annotations

import time
from typing import Any

import pytest

from . import daemon_rig as r

pytestmark = pytest.mark.hil


@pytest.mark.timeout_s(300)
def test_link_down_up_reported_recovered_and_monitoring_resumes(
    rig: r.Rig, link_admin: Any
) -> None:
    from vcs_edge.frames import CommandCode, CommandResult, DaemonState, StopReason

    cfg = rig.config()
    obs = rig.observer()
    since = time.time()
    daemon = rig.daemon(cfg)
    pid = daemon.pid
    working = rig.player_log(r.cyclic_run(), "working.log", unarmed_before=25)
    log = rig.player_log(r.box_run(), "box.log", unarmed_before=25)
    rig.wait_up(daemon, obs, since)
    since = time.time()
    robot = rig.play(working, name="robot-before")
    obs.wait_status(lambda s: s.state is DaemonState.MONITORING, 120, since=since)
    obs.wait_cycle(25 + r.ROBOT_HZ, 60)  # a second of monitoring

    t_down = time.time()
    link_admin.set_link("down")
    time.sleep(1.0)  # long enough for the daemon's receive to fail and its backoff to run
    link_admin.set_link("up")
    t_up = time.time()
    robot.stop(timeout=10)  # canplayer may have given up on ENETDOWN; if not, stop it now

    # reported: once frames flow again the status says FAULT, FAULT_BUS
    _, status = obs.wait_status(
        lambda s: s.state is DaemonState.FAULT, 120, since=t_up, what="FAULT after the bounce"
    )
    assert status.last_stop_reason is StopReason.FAULT_BUS, status
    r.wait_until(lambda: r.events(cfg.parent / "events", "fault-bus"), 60, "a fault-bus event")
    # recovered without a restart: the same process, reconnected
    assert daemon.alive() and daemon.pid == pid
    out = daemon.output()
    assert "reconnected" in out, daemon.tail()
    # the configured reaction (bus_fault_reaction: stop): the stop event reaches the bus once
    # it is back (E2E-valid, K copies)
    stops = r.wait_until(
        lambda: obs.stops(since=t_down)[:3] if len(obs.stops(since=t_down)) >= 3 else None,
        60,
        "the FAULT_BUS stop frames",
    )
    print(
        f"\nlink bounce: stop frames after it {[(s.reason.name, s.repeat) for _, s in stops]}, "
        f"{1000 * (stops[0][0].ts - t_up):+.0f} ms after the link came up; status {status}"
    )
    assert [(s.reason, s.repeat) for _, s in stops] == [(StopReason.FAULT_BUS, k) for k in range(3)]
    assert all(f.ts >= t_up for f, _ in stops)

    # RESET, and the robot again: a collision is detected
    since = time.time()
    rig.cansend(rig.command(CommandCode.RESET, counter=1))
    _, status = obs.wait_status(lambda s: s.last_command_counter == 1, 60, since=since)
    assert status.last_command_result is CommandResult.ACCEPTED, status
    assert status.state is DaemonState.IDLE and status.last_stop_reason is None, status
    obs.reset_clock()
    since = time.time()
    rig.play(log, name="robot-after")
    obs.wait_status(lambda s: s.state is DaemonState.MONITORING, 120, since=since)
    det = rig.detection(obs, cfg.parent / "events", since=since)
    assert det.stop.ident == r.STOP_ID
    first = obs.stops(since=since)[0][1]
    assert first.reason is StopReason.COLLISION
    assert log.contact_cycle <= det.cycle <= log.contact_cycle + r.ROBOT_HZ // 10
    assert daemon.pid == pid
    assert daemon.stop() == 0, daemon.tail()
