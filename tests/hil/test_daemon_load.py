"""HIL: a loaded bus (issue 5, test 9).

The robot (the frame player, 100 Hz: 400 frames/s) collides with the box twice, with a RESET
in between: first on a quiet bus, then while ``cangen`` adds other nodes' traffic at a set
fraction of the can-utils echo rate measured in the same guest (conftest's ``can_echo_rate``).
No detection may be missed. The stop-frame latency (kernel time from the frame that completed
the tripping cycle to the first stop frame, both as candump saw them) is reported against the
can-utils echo baseline, the time one frame takes through cangen → kernel → candump in the
same guest (1 / echo rate), and against the quiet-bus latency.
"""

from __future__ import annotations

import os
import time
from typing import Any

import pytest

from . import daemon_rig as r

pytestmark = pytest.mark.hil

LOAD_ID = "5F4"  # another node's frames (not in the daemon's filters)
LOAD_FRACTION = float(os.environ.get("VCS_EDGE_HIL_LOAD_FRACTION", "0.05"))


@pytest.mark.parametrize(
    "collisions",
    [
        pytest.param(2, id="2-collisions"),
        pytest.param(11, id="11-collisions", marks=pytest.mark.long),
    ],
)
@pytest.mark.timeout_s(300)
def test_loaded_bus_misses_no_detection(
    rig: r.Rig, can_echo_rate: Any, hil_report: Any, collisions: int
) -> None:
    from vcs_edge.frames import CommandCode, CommandResult, DaemonState, StopReason

    if collisions > 2:
        rig.limit = None
    echo = can_echo_rate
    load_hz = max(LOAD_FRACTION * echo.echo_rate, 100.0)
    cfg = rig.config()
    events_dir = cfg.parent / "events"
    obs = rig.observer()
    daemon, _ = rig.start_daemon(cfg, obs)
    # 15 s unarmed between the collisions (RESET): an emulated daemon on a busy host runs at a
    # third of real time, and its first stop frame (after which the RESET goes) comes late
    gap = 15 * r.ROBOT_HZ
    load_rec = rig.recorder("load", [int(LOAD_ID, 16)])  # what the load really was
    log = rig.player_log(r.box_run(), unarmed_before=25, loops=collisions, unarmed_between=gap)
    since = time.time()
    rig.play(log)
    stops: list[tuple[r.Frame, bool]] = []  # the first stop frame of each collision, loaded?
    load = None
    frame = None
    for i in range(collisions):
        stop, frame = obs.wait_stop(180, since=since, after=frame)
        assert frame.reason is StopReason.COLLISION, frame
        stops.append((stop, load is not None))
        if i == collisions - 1:
            break
        # The robot is off (between the runs): RESET (not waiting for the event file, which the
        # daemon writes in the background), then load the bus for the next collision(s).
        next_arming = log.log_cycle(0, i + 1)
        obs.wait_cycle(next_arming - gap + r.ROBOT_HZ // 5, 120)
        since = time.time()
        rig.cansend(rig.command(CommandCode.RESET, counter=i + 1))
        # Sent in the unarmed gap on an idle host. A loaded host delays the stop frame (the
        # emulated daemon lags the robot), so the RESET may follow the next arming; it must
        # still come a second of robot time before the next contact, to leave the warm-up
        # (0.5 s) behind before the contact.
        next_contact = log.contact(i + 1)
        assert next_contact is not None
        assert obs.robot_cycles() < next_contact - r.ROBOT_HZ, "RESET too late for the contact"
        _, status = obs.wait_status(lambda s, c=i + 1: s.last_command_counter == c, 60, since=since)
        assert status.last_command_result is CommandResult.ACCEPTED, status
        assert status.state in (DaemonState.IDLE, DaemonState.MONITORING), status
        if load is None:  # from now to the end of the test
            gap_ms = f"{1000 / load_hz:.3f}"
            load = rig.process(
                "cangen-load",
                ["cangen", rig.iface, "-I", LOAD_ID, "-L", "8", "-D", "r", "-g", gap_ms],
            )
    assert load is not None
    obs.wait_cycle(log.cycles - 1, 120)
    load.stop()
    lines = load_rec.stop().read_bytes().splitlines()
    span = float(lines[-1].split()[0][1:-1]) - float(lines[0].split()[0][1:-1])
    achieved = len(lines) / span
    metas = r.wait_until(
        lambda: (e := r.events(events_dir, "collision")) and len(e) >= collisions and e,
        120,
        f"{collisions} collision event files",
    )
    assert len(metas) == collisions, metas
    results = []  # (collision, trip cycle - contact, latency, loaded)
    for i, (meta, (stop, loaded)) in enumerate(zip(metas, stops, strict=True)):
        contact = log.contact(i)
        assert contact is not None
        trip = obs.robot_cycle(meta["t"])
        assert contact <= trip <= contact + r.ROBOT_HZ // 10, (i, trip, contact)
        assert obs.robot_cycle(stop.ts) >= contact
        results.append((i, trip - contact, stop.ts - meta["t"], loaded))
    assert daemon.stop() == 0, daemon.tail()

    quiet = [lat for _, _, lat, loaded in results if not loaded]
    busy = [lat for _, _, lat, loaded in results if loaded]
    per_frame = 1.0 / echo.echo_rate
    busy_med = sorted(busy)[len(busy) // 2]
    line = (
        f"loaded bus: robot {4 * r.ROBOT_HZ} frames/s + cangen at {LOAD_FRACTION:.0%} of the "
        "echo rate "
        f"({echo.echo_rate:.0f} frames/s: target {load_hz:.0f}/s, achieved ~{achieved:.0f}/s); "
        f"{collisions} of {collisions} collisions detected "
        f"({', '.join(f'+{d} cycles' for _, d, _, _ in results)}); stop latency quiet "
        f"{1000 * quiet[0]:.1f} ms, loaded {1000 * busy_med:.1f} ms = "
        f"{busy_med / per_frame:.0f}x the can-utils echo time per frame "
        f"({1e6 * per_frame:.0f} µs), {busy_med / quiet[0]:.1f}x the quiet bus"
    )
    print("\n" + line)
    hil_report.add("stop_latency_echo_ratio", busy_med / per_frame, line)
    assert all(lat > 0 for _, _, lat, _ in results)
