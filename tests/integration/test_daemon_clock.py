"""Frame stamps that step, freeze or jitter cannot blind the daemon (issue 15, item 1).

SocketCAN stamps frames with CLOCK_REALTIME; the rig's ``stamp`` plays the controller PC's
clock while the daemon's own clock (``rig.now``) stays monotonic. Before the time base, each of
these cases left the daemon MONITORING while the detector rejected every sample: an 8 A
collision gave no stop."""

from __future__ import annotations

import logging
import math
import random

import pytest

from vcs_edge.eventfile import event_files, read_meta
from vcs_edge.frames import DaemonState, StopReason

from .test_daemon_bus import warm

COLLISION = [0.5, 8.5, 0.5, 0.5, 0.5, 0.5]  # 8 A on joint 2


def collide_until_stop(rig, cycles: int = 100) -> int:
    """Cycles of an 8 A contact until the first stop frame (fails if none)."""
    for k in range(1, cycles + 1):
        rig.cycle(measured=COLLISION)
        stops = rig.stops()
        if stops:
            reason = rig.protocol.decode_stop(stops[0]).reason
            assert reason is StopReason.COLLISION
            return k
    raise AssertionError(f"no stop within {cycles} cycles of an 8 A contact")


def counters(rig):
    rig.idle(1.01)  # a counters frame per second
    frames = [
        rig.protocol.decode_counters(m)
        for m in rig.received()
        if m.arbitration_id == rig.protocol.counters.frame_id
    ]
    assert frames
    return frames[-1]


@pytest.mark.parametrize("step_s", [-10.0, -1000.0, 10.0, 1000.0])
def test_an_ntp_step_while_monitoring_costs_one_sample_and_a_collision_still_stops(
    rig, caplog, step_s
):
    warm(rig)
    rig.stamp = lambda now: now + step_s
    with caplog.at_level(logging.WARNING, logger="vcs_edge"):
        rig.run(0.3)
    assert rig.daemon.state is DaemonState.MONITORING
    timebase = rig.daemon.pipeline.timebase
    assert timebase.total == 1, timebase.summary()
    assert rig.daemon.pipeline.detector.counters.rejected == 0
    assert "frame timestamps overruled" in caplog.text
    assert "time_anomalies=1" in rig.daemon.status_line()
    assert collide_until_stop(rig) <= 20
    tripped = rig.now
    rig.run(0.2)  # the post-window
    # the event reports the frame stamp (what a candump log shows), on the stepped clock
    meta = read_meta(event_files(rig.config.events.dir)[-1])
    assert meta["t"] == pytest.approx(tripped + step_s, abs=0.0015)


def test_frozen_stamps_keep_the_detector_running(rig):
    warm(rig)
    frozen = rig.now
    rig.stamp = lambda now: frozen
    rig.run(0.3)
    assert rig.daemon.state is DaemonState.MONITORING
    assert rig.daemon.pipeline.detector.counters.rejected == 0
    assert collide_until_stop(rig) <= 20
    assert rig.daemon.pipeline.timebase.total >= 300
    assert counters(rig).time_anomalies == rig.daemon.pipeline.timebase.total % 16


def test_two_ms_of_stamp_jitter_loses_no_sample_and_gives_no_false_stop(rig):
    rnd = random.Random(3)
    rig.stamp = lambda now: now + rnd.uniform(-0.002, 0.002)
    warm(rig, 1.5)
    rig.run(2.0)  # collision-free
    assert rig.daemon.state is DaemonState.MONITORING and rig.stops() == []
    assert rig.daemon.pipeline.detector.counters.rejected == 0
    assert rig.daemon.pipeline.timebase.total > 0
    assert collide_until_stop(rig) <= 20


def test_the_event_ring_stays_bounded_under_a_stepped_clock(rig):
    """The pre-window ring runs on placed time: after a -1000 s step it holds pre_s of
    samples, as before (it used to grow by one row per sample), and is capped in rows."""
    warm(rig)
    recorder = rig.daemon.recorder
    before = len(recorder._ring)
    rig.stamp = lambda now: now - 1000.0
    rig.run(1.0)
    assert len(recorder._ring) == pytest.approx(before, abs=2)
    assert recorder._ring.maxlen == recorder.max_rows == math.ceil(0.2 * 10_000) + 1


def test_a_run_of_rejected_samples_while_armed_is_an_input_fault_with_a_stop(rig):
    """A run of samples the detector refuses, whatever the cause, is what the daemon must see.
    Here the detector's last sample time is moved far ahead, so it refuses every later time as
    not increasing (the pipeline's own detector: in the compiled build the pipeline takes a
    Detector and nothing else, so it cannot be wrapped)."""
    warm(rig)
    detector = rig.daemon.pipeline.detector
    before = detector.counters.rejected
    detector._t_last = 1e12
    rig.run(0.04)  # input_timeout_s = 0.05
    assert rig.daemon.state is DaemonState.MONITORING
    rig.run(0.02)
    assert rig.daemon.state is DaemonState.FAULT
    stops = rig.stops()
    assert stops and rig.protocol.decode_stop(stops[0]).reason is StopReason.FAULT_INPUT_LOSS
    assert detector.counters.rejected - before >= 50
