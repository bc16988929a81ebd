"""Inputs that must not disarm or blind the daemon quietly (issue 15, item 2): a second
transmitter on our current-frame IDs, spoofed Armed = 0 frames, a stray unarmed cycle, a
disarm while the robot moves. On python-can's virtual bus, simulated time."""

from __future__ import annotations

import logging

import can

from vcs_edge.frames import DaemonState, StopReason

from .test_daemon_bus import warm

N = 6


def send_cycle(rig, frames_before=(), *, measured=0.5, ff=0.5, armed=True) -> None:
    """One genuine cycle, with ``frames_before(counter, t)`` frames sent just before it."""
    rig.now += 0.001
    rig.k += 1
    meas = [measured] * N if isinstance(measured, float) else list(measured)
    ffs = [ff] * N if isinstance(ff, float) else list(ff)
    for msg in frames_before:
        spoof = msg(rig.k, rig.now)
        rig.plc.send(spoof)
    for msg in rig.codec.encode_cycle(meas, ffs, counter=rig.k, armed=armed, t=rig.now):
        rig.plc.send(msg)
    rig.pump()


def frame_of(rig, message: str, **kw):
    """A maker of one frame of ``message`` as ``encode_cycle`` builds it (kw: its inputs)."""
    index = [s.message for s in rig.codec.layout.slots].index(message)

    def make(counter: int, t: float) -> can.Message:
        meas = kw.get("measured", [0.5] * N)
        ffs = kw.get("ff", [0.5] * N)
        msgs = rig.codec.encode_cycle(
            meas, ffs, counter=counter, armed=kw.get("armed", True), t=t
        )
        return msgs[index]

    return make


def stop_reasons(rig) -> list[StopReason]:
    return [rig.protocol.decode_stop(m).reason for m in rig.stops() if m.data[1] >> 4 == 0]


def test_an_armed_zero_frame_before_each_genuine_one_is_a_foreign_tx_fault(rig, caplog):
    """The red-team spoof: one frame per cycle on the feedforward ID with Armed = 0, sent
    just before the genuine frame. It used to send the daemon IDLE (no stop); now the cycles
    are dropped and the third conflict within 1 s stops the robot."""
    warm(rig)
    spoof = frame_of(rig, "VCS_FfCurrent1", armed=False)
    with caplog.at_level(logging.WARNING, logger="vcs_edge"):
        for _ in range(3):
            assert rig.daemon.state is DaemonState.MONITORING
            send_cycle(rig, [spoof])
    assert rig.daemon.state is DaemonState.FAULT
    assert stop_reasons(rig) == [StopReason.FAULT_FOREIGN_TX]
    assert rig.daemon.counts["fault_fault_foreign_tx"] == 1
    assert "conflicting current frames" in caplog.text and "0x110" in caplog.text
    assert "conflicts=3" in rig.daemon.status_line()


def test_spoofed_measured_equal_feedforward_frames_are_a_foreign_tx_fault(rig):
    """Two spoofed frames per cycle (measured = feedforward: a residue of zero) used to keep
    the daemon MONITORING and blind."""
    warm(rig)
    quiet = {"measured": [1.0] * N, "ff": [1.0] * N}
    spoofs = [frame_of(rig, "VCS_MeasCurrent1", **quiet), frame_of(rig, "VCS_FfCurrent1", **quiet)]
    for _ in range(2):
        send_cycle(rig, spoofs, measured=[0.5, 8.5, 0.5, 0.5, 0.5, 0.5])
    assert rig.daemon.state is DaemonState.FAULT
    assert stop_reasons(rig) == [StopReason.FAULT_FOREIGN_TX]


def test_conflicts_below_the_threshold_are_counted_only(make_rig):
    rig = make_rig(extra="  foreign_tx_fault: 0")
    warm(rig)
    spoof = frame_of(rig, "VCS_MeasCurrent2", measured=[2.0] * N)
    send_cycle(rig, [spoof])
    rig.run(0.1)
    assert rig.daemon.state is DaemonState.MONITORING and stop_reasons(rig) == []
    assert rig.daemon.pipeline.pairer.conflicts == 1
    assert rig.daemon.counts["frame_conflicts"] == 1


def test_one_unarmed_cycle_neither_disarms_nor_restarts_the_detector(rig):
    warm(rig)
    send_cycle(rig, armed=False)
    assert rig.daemon.state is DaemonState.MONITORING
    rig.run(0.01)
    assert not rig.daemon.last_decision.warming_up  # no new warm-up
    for _ in range(3):  # pairing.disarm_after = 3: a real disarm
        send_cycle(rig, armed=False)
    assert rig.daemon.state is DaemonState.IDLE


def test_a_disarm_while_the_robot_moves_is_reported(rig, caplog):
    warm(rig)
    with caplog.at_level(logging.WARNING, logger="vcs_edge"):
        for k in range(40):  # the feedforward ramps: the detector sees the joints move
            a = 0.5 + 0.1 * k
            send_cycle(rig, measured=a, ff=a)
        assert any(m.name != "STEADY" for m in rig.daemon.last_decision.motion)
        for _ in range(3):
            send_cycle(rig, armed=False, measured=4.5, ff=4.5)
    assert rig.daemon.state is DaemonState.IDLE
    assert rig.daemon.counts["disarms_moving"] == 1
    assert "disarmed while the detector last saw a joint move" in caplog.text


def test_a_trip_on_a_cycle_a_later_frame_contradicts_is_reported_as_suspect(make_rig, caplog):
    """A spoofed last frame of the cycle (a valid CRC: a sender that knows the public rule)
    completes it with a current the robot does not draw: the detector trips on it and the
    stop goes out (the safe side). The genuine frame, late, contradicts it: the trip is
    counted as suspect and the log says why. (foreign_tx_fault raised so that the detector,
    not the conflict count, decides first.)"""
    rig = make_rig(extra="  foreign_tx_fault: 100")
    warm(rig)
    spoof = frame_of(rig, "VCS_FfCurrent2", ff=[0.5, 0.5, 0.5, 0.5, 9.5, 0.5])
    with caplog.at_level(logging.WARNING, logger="vcs_edge"):
        for _ in range(50):
            rig.now += 0.001
            rig.k += 1
            genuine = rig.codec.encode_cycle([0.5] * N, [0.5] * N, counter=rig.k, t=rig.now)
            for msg in [*genuine[:-1], spoof(rig.k, rig.now), genuine[-1]]:
                rig.plc.send(msg)
            rig.pump()
            if rig.daemon.state is DaemonState.COLLISION:
                break
    assert rig.daemon.state is DaemonState.COLLISION
    assert stop_reasons(rig)[0] is StopReason.COLLISION
    assert rig.daemon.counts["suspect_trips"] == 1
    assert "a foreign transmitter on the current-frame IDs?" in caplog.text


def test_a_gap_shorter_than_the_input_timeout_restarts_the_detector_visibly(make_rig, caplog):
    rig = make_rig(timeout=1.0)  # input timeout 1 s: longer than detector.max_gap_s (0.1 s)
    warm(rig)
    rig.idle(0.3)  # the frames stop for 0.3 s: no fault yet, but a gap for the detector
    with caplog.at_level(logging.WARNING, logger="vcs_edge"):
        rig.run(0.1)
    daemon = rig.daemon
    assert daemon.state is DaemonState.MONITORING
    assert daemon.detector.counters.gaps == 1
    assert daemon.counts["detector_restarts"] == 1
    assert "detector restarted its chain and tests nothing for 0.5 s" in caplog.text
    assert "detector_restarts=1" in daemon.status_line()
    rig.run(0.45)  # the rest of the warm-up: then a contact stops the robot again
    assert not rig.stops()
    rig.collide()
    assert rig.stops()


def test_arming_and_an_input_loss_are_no_detector_restart(rig):
    warm(rig)  # the arming edge starts the chain too, and is not counted
    rig.idle(0.3)  # past the input timeout (0.05 s): a fault, and the next samples re-arm
    rig.run(0.1)
    assert rig.daemon.counts["fault_fault_input_loss"] == 1
    assert rig.daemon.detector.counters.gaps == 0
    assert rig.daemon.counts["detector_restarts"] == 0
    assert "detector_restarts=0" in rig.daemon.status_line()
