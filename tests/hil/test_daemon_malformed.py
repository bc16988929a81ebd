"""HIL: malformed traffic and floods from the can-utils (issue 5, test 5).

1. Frames the kernel filter must drop (unknown IDs, 29-bit IDs with a mapped number, remote
   frames on unknown IDs), a few with ``cansend`` and two ``cangen -g 0`` floods: the daemon's
   counters and status do not change at all.
2. Frames that pass the filter, one by one with ``cansend``: wrong DLC, a remote frame and an
   out-of-range value on current IDs; command frames with a wrong DLC, a bad CRC, a replayed
   and a jumped counter, an unknown code. Each is counted (``VCS_StatusCounters``), and each
   command's result shows in the status (``LastCmdResult``).
3. The robot works (the frame player) while ``cangen`` floods wrong-DLC current frames and
   bad-CRC command frames, and the robot's own stream carries strays: out-of-range values,
   wrong DLCs and frames with a far-off cycle counter. The daemon keeps MONITORING (no fault,
   no stop), the counters rise by exactly what was sent, and the collision at the end of the
   run is detected.
"""

from __future__ import annotations

import contextlib
import os
import time
from typing import Any

import pytest

from . import daemon_rig as r

pytestmark = pytest.mark.hil

FLOOD_N = int(os.environ.get("VCS_EDGE_HIL_FLOOD_N", "20000"))
CLOCK = 0x111  # the observers' robot clock: strays go to the other current IDs
BAD_CMD = "0123ABCD"  # a command payload whose CRC byte (0x01) is wrong (E2E CRC is 0x9D)
# Current-frame payloads without their CRC byte (byte 0) and counter byte (byte 7), sealed by
# ``current()``: OOR puts raw -8192 (the DBC's "not available", below its minimum) in the first
# joint of the frame (bits 8..21).
OOR = "002000000000"
QUIET = "000000000000"


def current(rig: r.Rig, ident: int, body: str, counter_byte: int) -> str:
    """A current frame in cansend notation with a valid E2E CRC: it passes the CRC check and
    meets the rule the test is about (range, cycle counter)."""
    data = bytearray(bytes(1) + bytes.fromhex(body) + bytes([counter_byte]))
    rig.codec.seal(ident, data)
    return f"{ident:03X}#{data.hex().upper()}"


def cangen(
    iface: str, ident: str, n: int, *, length: str, data: str, gap_ms: float, extended: bool = False
) -> list[str]:
    cmd = [
        "cangen",
        iface,
        "-I",
        ident,
        "-L",
        length,
        "-D",
        data,
        "-g",
        f"{gap_ms:g}",
        "-n",
        str(n),
        "-p",
        "100",
    ]
    return cmd + (["-e"] if extended else [])


def counters_after(obs: r.Observer, since: float) -> Any:
    """A counters frame sent after ``since`` (the daemon's counts at that moment)."""
    _, frames = obs.wait_counters(lambda c: True, 60, since=since)
    return frames


@pytest.mark.timeout_s(300)
def test_malformed_traffic_and_floods(rig: r.Rig) -> None:
    from vcs_edge.frames import CommandCode, CommandResult, DaemonState, StopReason, e2e_crc

    assert e2e_crc(0x5C02, bytes.fromhex(BAD_CMD), 0) != int(BAD_CMD[:2], 16)
    cfg = rig.config()
    obs = rig.observer(clock_id=CLOCK)
    daemon, status = rig.start_daemon(cfg, obs)
    iface = rig.iface

    def current_frame(ident: int, body: str, counter_byte: int) -> str:
        return current(rig, ident, body, counter_byte)


    # -- 1. dropped by the kernel filter: nothing changes
    rig.cansend(
        "5F1#0102",
        "00000100#0102030405060708",
        "000000A0#00010100",
        "7FF#",
        "5F1#R",
        "18DAF110#01",
        "00000111#R",
    )
    cpu0, t0 = daemon.cpu_seconds(), time.monotonic()
    for cmd in (
        cangen(iface, "5F3", FLOOD_N, length="8", data="r", gap_ms=0),
        cangen(iface, "110", FLOOD_N, length="8", data="r", gap_ms=0, extended=True),
    ):
        rig.process("cangen-dropped", cmd).wait(300)
    cpu1, t1 = daemon.cpu_seconds(), time.monotonic()
    c = counters_after(obs, time.time())
    assert (c.frames, c.rejected, c.incomplete) == (0, 0, 0), c
    status = obs.last_status()
    assert status.state is DaemonState.IDLE and status.last_command_result is CommandResult.NONE
    print(
        f"\n{2 * FLOOD_N} flood frames on unknown and 29-bit IDs: daemon CPU "
        f"{cpu1 - cpu0:.2f} s in {t1 - t0:.1f} s (kernel filter: the daemon is not woken)"
    )

    # -- 2. through the filter, one by one
    def cmd(code: Any, counter: int, argument: int = 0) -> str:
        return rig.command(code, counter, argument)

    def bad_crc(text: str) -> str:
        ident, data = text.split("#")
        raw = bytearray.fromhex(data)
        raw[0] ^= 0x5A
        return f"{ident}#{raw.hex().upper()}"

    def unknown_code(counter: int) -> str:
        payload = bytearray([0, counter, 7, 0])  # code 7: not a command
        payload[0] = e2e_crc(0x5C02, payload, 0)
        return f"0A0#{payload.hex().upper()}"

    bad_current = [
        "100#0102",
        "111#",
        "101#R",
        current_frame(0x100, OOR, 0x05),
        current_frame(0x101, OOR, 0x06),
    ]
    rig.cansend(*bad_current)
    commands = [  # (frame, LastCmdResult it must produce)
        ("0A0#0101", CommandResult.WRONG_DLC),
        (bad_crc(cmd(CommandCode.RESET, 1)), CommandResult.BAD_CRC),
        (cmd(CommandCode.RESET, 1), CommandResult.ACCEPTED),  # the first valid one
        (cmd(CommandCode.RESET, 1), CommandResult.REPLAYED),
        (cmd(CommandCode.RESET, 9), CommandResult.COUNTER_JUMP),
        (unknown_code(2), CommandResult.UNKNOWN_COMMAND),
        (cmd(CommandCode.PROFILE, 3, argument=9), CommandResult.BAD_ARGUMENT),
        (cmd(CommandCode.PROFILE, 4, argument=0), CommandResult.ACCEPTED),
    ]
    for frame, result in commands:
        since = time.time()
        rig.cansend(frame)
        _, status = obs.wait_status(
            lambda s, want=result: s.last_command_result is want,
            60,
            since=since,
            what=f"LastCmdResult {result.name} for {frame}",
        )
    accepted = sum(res is CommandResult.ACCEPTED for _, res in commands)
    n_rx = len(bad_current) + len(commands)
    n_rejected = len(bad_current) + len(commands) - accepted
    c = r.wait_until(
        lambda: (x := obs.counters()[-1][1]).frames == n_rx and x,
        60,
        f"FramesRx {n_rx}",
    )
    assert c.rejected == n_rejected, c
    assert status.state is DaemonState.IDLE

    # -- 3. the robot works through floods and strays; the collision is still detected
    strays: dict[int, str] = {}  # log cycle -> a stray frame after that cycle's frames
    hz = r.ROBOT_HZ  # 30 strays from 0.6 s to 3.6 s of the log, before the contact (4.15 s)
    for i, k in enumerate(range(hz * 3 // 5, hz * 18 // 5, hz // 10)):
        kind = i % 4
        if kind == 0:  # a far-off cycle counter (20 ahead), plausible currents
            strays[k] = current_frame(0x110, QUIET, (k + 20) % 64 | 0x40)  # Armed set
        elif kind == 1:  # a far-off cycle counter (30 behind) on a measured frame
            strays[k] = current_frame(0x100, QUIET, (k - 30) % 64)
        elif kind == 2:  # out of range, the next cycle's counter
            strays[k] = current_frame(0x101, OOR, (k + 1) % 64)
        else:  # wrong DLC
            strays[k] = "110#00000000"
    far_off = sum(1 for i in range(len(strays)) if i % 4 in (0, 1))
    log = rig.player_log(
        r.box_run(), unarmed_before=25, extra=lambda k: [strays[k]] if k in strays else []
    )
    contact = log.contact_cycle
    assert contact is not None and max(strays) < contact
    since = time.time()
    rig.play(log)
    floods = [  # (cangen, frames through the filter, rejected)
        (cangen(iface, "101", 1000, length="5", data="r", gap_ms=4), 1000, 1000),
        (cangen(iface, "0A0", 500, length="4", data=BAD_CMD, gap_ms=8), 500, 500),
        (cangen(iface, "5F3", FLOOD_N, length="8", data="r", gap_ms=0), 0, 0),
    ]
    gens = [rig.process(f"cangen-{i}", g) for i, (g, _, _) in enumerate(floods)]
    det = rig.detection(obs, cfg.parent / "events", since=since, timeout=180)
    for gen in gens:
        assert gen.wait(300) == 0, gen.tail()
    t_end = obs.wait_cycle(log.cycles - 1, 120)

    stops = obs.stops(since=since)
    first_stop, first = stops[0]
    assert first.reason is StopReason.COLLISION, f"stopped for {first.reason.name}, not a collision"
    assert obs.robot_cycle(first_stop.ts) >= contact
    assert contact <= det.cycle <= contact + r.ROBOT_HZ // 10, (det.cycle, contact)
    armed = [s for t, s in obs.statuses(since=obs.cycle_time(log.armed_from)) if t < first_stop.ts]
    # An emulated daemon lags the robot (more so under the floods): judge its states from its
    # first MONITORING status on, which it sends once it has worked through to the arming.
    first_monitoring = next(
        (k for k, s in enumerate(armed) if s.state is DaemonState.MONITORING), len(armed)
    )
    during = armed[first_monitoring:]
    assert during and {s.state for s in during} == {DaemonState.MONITORING}, {
        s.state for s in during
    }
    assert all(s.last_command_result is CommandResult.BAD_CRC for s in during[-5:])

    # the counters rose during the flood, and by exactly what passed the filter
    rising = [x.rejected for t, x in obs.counters(since=since) if t <= t_end]
    assert rising == sorted(rising) and rising[-1] > rising[0], rising
    robot = 4 * log.cycles + len(strays)
    want_rx = n_rx + robot + sum(n for _, n, _ in floods)
    want_rejected = n_rejected + sum(n for _, _, n in floods) + (len(strays) - far_off)
    with contextlib.suppress(AssertionError):  # let the daemon work through its queue
        r.wait_until(lambda: obs.counters()[-1][1].frames == want_rx % 65536, 60, "FramesRx")
    final = obs.counters()[-1][1]
    print(
        f"box at cycle {contact}: tripped at {det.cycle} (joints {det.joints}); counters "
        f"{final}; expected FramesRx {want_rx}, FramesRejected {want_rejected} "
        f"(+ up to {far_off} far-off counters)"
    )
    assert final.frames == want_rx % 65536, (final, want_rx)
    assert want_rejected <= final.rejected <= want_rejected + far_off, final
    assert final.incomplete <= far_off, final  # a stray costs at most one cycle
    assert daemon.stop() == 0, daemon.tail()
