"""HIL: ``bench.fuzz``'s faulty node on real SocketCAN (issue 15, item 6).

While the robot works and hits the box, ``cangen`` sends random 8-byte payloads on two of the
robot's own current-frame IDs (the measured frame 0x100 and the feedforward frame 0x110 that
carries Armed). With the default protocol's E2E each such frame fails its CRC, except about
1 in 256 (whose content then conflicts with the genuine frame or is late): the box is detected
as without the fuzz, no other stop is sent, and FramesRejected rises by about what cangen sent.
Before E2E, random payloads on our IDs made false stops (``bench.fuzz``: 13 in 15 s at 10
frames per cycle) and could flip Armed.
"""

from __future__ import annotations

import contextlib
import time

import pytest

from . import daemon_rig as r
from .test_daemon_malformed import CLOCK, cangen

pytestmark = pytest.mark.hil

FUZZ_IDS = ("100", "110")  # not CLOCK (0x111): the observer's robot clock
FUZZ_N = 600  # per ID, 5 ms apart: 3 s around the contact


@pytest.mark.timeout_s(300)
def test_random_payloads_on_our_ids_neither_blind_nor_false_stop(rig: r.Rig) -> None:
    from vcs_edge.frames import StopReason

    cfg = rig.config()
    obs = rig.observer(clock_id=CLOCK)
    daemon, _ = rig.start_daemon(cfg, obs)
    log = rig.player_log(r.box_run(), unarmed_before=25)
    contact = log.contact_cycle
    assert contact is not None
    since = time.time()
    rig.play(log)
    # the fuzz from a second before the contact on (a 100 Hz robot: cycle = 10 ms)
    obs.wait_cycle(contact - r.ROBOT_HZ, 120)
    gens = [
        rig.process(
            f"fuzz-{ident}", cangen(rig.iface, ident, FUZZ_N, length="8", data="r", gap_ms=5)
        )
        for ident in FUZZ_IDS
    ]
    det = rig.detection(obs, cfg.parent / "events", since=since, timeout=180)
    for gen in gens:
        assert gen.wait(120) == 0, gen.tail()
    obs.wait_cycle(log.cycles - 1, 120)
    robot = 4 * log.cycles
    fuzz = FUZZ_N * len(FUZZ_IDS)
    with contextlib.suppress(AssertionError):  # let the daemon work through its queue
        r.wait_until(lambda: obs.counters()[-1][1].frames == (robot + fuzz) % 65536, 60, "FramesRx")
    final = obs.counters()[-1][1]
    stops = obs.stops(since=since)
    print(
        f"\nbox at cycle {contact}: tripped at {det.cycle} (joints {det.joints}) under {fuzz} "
        f"random frames on 0x{FUZZ_IDS[0]} and 0x{FUZZ_IDS[1]}; counters {final}; stops "
        f"{sorted({(s.reason.name, s.counter) for _, s in stops})}"
    )
    assert contact <= det.cycle <= contact + r.ROBOT_HZ // 10, (det.cycle, contact)
    assert {s.reason for _, s in stops} == {StopReason.COLLISION}
    assert len({s.counter for _, s in stops}) == 1  # one stop event (K copies)
    assert final.frames == (robot + fuzz) % 65536, final
    # BAD_CRC for all but ~1/256 (those are counted as conflicts, late or incomplete cycles)
    assert fuzz * 0.97 <= final.rejected <= fuzz, final
    assert daemon.stop() == 0, daemon.tail()
