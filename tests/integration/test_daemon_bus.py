"""The daemon core on the python-can virtual bus: stop frames, latch, reset, mute, faults,
commands, state persistence, events. Simulated time (no wall-clock limits)."""

from __future__ import annotations

import json
import logging

import can

from vcs_edge.eventfile import event_files, read_event, read_meta
from vcs_edge.frames import (
    CommandCode,
    CommandResult,
    DaemonState,
    RejectReason,
    StopReason,
    crc8_sae_j1850,
)

STOP_DATA_ID = 0x5C01


def expected_stop(mask: int, reason: int, counter: int, repeat: int) -> bytes:
    """The stop frame built by hand from docs/protocol.md (not from the encoder)."""
    body = bytes([counter | repeat << 4, mask & 0xFF, mask >> 8, reason])
    crc = crc8_sae_j1850(bytes([STOP_DATA_ID & 0xFF, STOP_DATA_ID >> 8]) + body)
    return bytes([crc]) + body


def warm(rig, seconds: float = 0.8) -> None:
    rig.run(seconds)
    assert rig.daemon.state is DaemonState.MONITORING
    rig.received()


def test_idle_unarmed_robot_is_idle_and_sends_status(rig):
    rig.run(0.3, armed=False)
    msgs = rig.received()
    assert rig.daemon.state is DaemonState.IDLE
    statuses = rig.statuses(msgs)
    assert 5 <= len(statuses) <= 8  # 20 Hz over 0.3 s
    assert statuses[-1].state is DaemonState.IDLE and not statuses[-1].armed
    assert rig.stops(msgs) == []


def test_stop_frame_on_collision_bytes_and_repeats(rig):
    warm(rig)
    sent_before_io = None
    for _ in range(100):
        rig.cycle(measured=[0.5, 6.0, 0.5, 0.5, 0.5, 0.5])
        msgs = rig.received()
        stops = rig.stops(msgs)
        if stops:
            sent_before_io = event_files(rig.config.events.dir) == []
            break
    assert stops, "no stop frame within 100 ms of a 5.5 A step"
    assert rig.daemon.state is DaemonState.COLLISION
    assert sent_before_io  # the event file comes after the stop
    assert bytes(stops[0].data) == expected_stop(0x0002, 1, 0, 0)
    assert stops[0].dlc == 5 and stops[0].arbitration_id == 0x080
    rig.idle(0.005)
    later = rig.stops()
    assert [bytes(m.data) for m in later] == [
        expected_stop(0x0002, 1, 0, 1),
        expected_stop(0x0002, 1, 0, 2),
    ]


def test_collision_latches_until_reset(rig):
    warm(rig)
    rig.collide()
    assert rig.daemon.state is DaemonState.COLLISION
    rig.run(1.0)  # the contact is gone; still latched
    assert rig.daemon.state is DaemonState.COLLISION
    assert len(rig.stops()) == 3  # one event, K = 3 copies, no new stop while latched
    rig.send_command(CommandCode.RESET)
    assert rig.daemon.state is DaemonState.IDLE
    assert rig.daemon.stops.last_reason is None
    rig.run(0.1)
    status = rig.statuses(rig.received())[-1]
    assert status.state is DaemonState.MONITORING
    assert status.last_command_result is CommandResult.ACCEPTED
    assert status.last_stop_reason is None
    # After the reset a new collision stops again, with the next stop counter.
    rig.run(0.6)
    rig.collide()
    stops = rig.stops()
    assert stops and stops[0].data[1] & 0x0F == 1


def test_mute_suppresses_stop_and_ends_at_time_limit(rig):
    warm(rig)
    rig.send_command(CommandCode.MUTE)
    assert rig.daemon.state is DaemonState.MUTED
    rig.collide()
    msgs = rig.received()
    assert rig.stops(msgs) == []
    assert rig.statuses(msgs)[-1].state is DaemonState.MUTED  # always visible
    rig.run(1.0)
    assert rig.daemon.state is DaemonState.MUTED
    rig.run(1.0)  # mute_max_s = 2.0 since the command
    assert rig.daemon.state is DaemonState.MONITORING
    rig.daemon.recorder.flush()
    kinds = [read_meta(p)["kind"] for p in event_files(rig.config.events.dir)]
    assert kinds == ["muted-collision"]


def test_mute_cannot_be_extended_and_unmute_resumes(rig):
    warm(rig)
    rig.send_command(CommandCode.MUTE)
    rig.send_command(CommandCode.MUTE)
    assert rig.daemon.commands.validator.last_result is CommandResult.REFUSED
    rig.send_command(CommandCode.UNMUTE)
    assert rig.daemon.state is DaemonState.IDLE
    rig.run(0.01)
    assert rig.daemon.state is DaemonState.MONITORING


def test_mute_budget_bounds_unmute_mute_renewals(make_rig):
    """Issue 15: UNMUTE + MUTE back to back cannot renew a mute for ever. With a budget of
    3 s in any 10 s window and mute_max_s 2 s, the second mute gets the 1 s left, the third
    MUTE is refused (REFUSED in the status, the daemon stays MONITORING and stops on a
    collision), and the budget is back once the window has slid past the first mutes."""
    rig = make_rig(extra="  mute_budget_s: 3.0\n  mute_window_s: 10.0\n")
    warm(rig)
    rig.send_command(CommandCode.MUTE)
    rig.run(2.05)  # the first mute runs out (mute_max_s)
    assert rig.daemon.state is DaemonState.MONITORING
    rig.send_command(CommandCode.MUTE)
    assert rig.daemon.state is DaemonState.MUTED
    rig.run(0.9)
    assert rig.daemon.state is DaemonState.MUTED
    rig.run(0.2)  # 1 s was left of the budget
    assert rig.daemon.state is DaemonState.MONITORING
    rig.send_command(CommandCode.UNMUTE)  # a no-op here; then MUTE again: refused
    rig.send_command(CommandCode.MUTE)
    assert rig.daemon.commands.validator.last_result is CommandResult.REFUSED
    assert rig.daemon.state is DaemonState.MONITORING
    assert rig.daemon.counts["mutes_over_budget"] == 1
    statuses = rig.statuses(rig.received())
    assert statuses[-1].last_command_result is CommandResult.REFUSED
    rig.collide()
    assert rig.daemon.state is DaemonState.COLLISION and rig.stops()
    rig.run(0.2)  # the contact released (a RESET while |R| is still above S trips again)
    rig.send_command(CommandCode.RESET)
    rig.run(7.8)  # t ≈ 12 s: most of the first mute has left the 10 s window
    rig.send_command(CommandCode.MUTE)
    assert rig.daemon.state is DaemonState.MUTED


def test_input_loss_while_armed_is_a_fault_with_stop(rig):
    warm(rig)
    rig.idle(0.04)
    assert rig.daemon.state is DaemonState.MONITORING
    rig.idle(0.02)  # > input_timeout_s = 0.05 since the last sample
    assert rig.daemon.state is DaemonState.FAULT
    stops = rig.stops()
    assert stops and bytes(stops[0].data) == expected_stop(0, 2, 0, 0)
    rig.run(0.2)  # input is back: still latched
    assert rig.daemon.state is DaemonState.FAULT
    rig.send_command(CommandCode.RESET)
    rig.run(0.01)
    assert rig.daemon.state is DaemonState.MONITORING


def test_no_input_while_unarmed_is_not_a_fault(rig):
    rig.run(0.1, armed=False)
    rig.idle(1.0)
    assert rig.daemon.state is DaemonState.IDLE
    assert rig.stops() == []


def test_incomplete_cycles_are_an_input_loss_fault(rig):
    warm(rig)
    for _ in range(10):  # only the measured frames: every cycle incomplete (fault_after 5)
        rig.now += 0.001
        rig.k += 1
        msgs = rig.codec.encode_cycle([0.5] * 6, [0.5] * 6, counter=rig.k, t=rig.now)
        for m in msgs[:2]:
            rig.plc.send(m)
        rig.pump()
    assert rig.daemon.state is DaemonState.FAULT
    assert rig.daemon.counts["fault_fault_input_loss"] == 1


def test_bad_commands_are_rejected_and_counted(rig):
    warm(rig)
    good = rig.protocol.encode_command
    from vcs_edge.frames import Command

    rig.send_command(CommandCode.MUTE, counter=5)
    assert rig.daemon.state is DaemonState.MUTED
    # Bad CRC.
    msg = good(Command(CommandCode.UNMUTE, 0, 6))
    data = bytearray(msg.data)
    data[0] ^= 0xFF
    rig.command(can.Message(arbitration_id=0x0A0, is_extended_id=False, data=data))
    assert rig.daemon.commands.validator.last_result is CommandResult.BAD_CRC
    # Replayed counter.
    rig.command(good(Command(CommandCode.UNMUTE, 0, 5)))
    assert rig.daemon.commands.validator.last_result is CommandResult.REPLAYED
    # A jump of the counter.
    rig.command(good(Command(CommandCode.UNMUTE, 0, 12)))
    assert rig.daemon.commands.validator.last_result is CommandResult.COUNTER_JUMP
    assert rig.daemon.state is DaemonState.MUTED  # none of them acted
    assert rig.daemon.counts["commands_rejected"] == 3
    rig.run(0.06)
    status = rig.statuses(rig.received())[-1]
    assert status.last_command_result is CommandResult.COUNTER_JUMP
    assert status.last_command_counter == 12
    rig.command(good(Command(CommandCode.UNMUTE, 0, 6)))
    assert rig.daemon.state is DaemonState.IDLE


def test_bad_frames_never_stop_the_daemon(rig):
    warm(rig)
    # Empty, short, and raw -8192 ("not available", below the DBC minimum) in I_J1.
    for data in (b"", b"\x00" * 3, b"\x00\x20\x00\x00\x00\x00\x00\x05"):
        rig.plc.send(
            can.Message(arbitration_id=0x100, is_extended_id=False, data=data, timestamp=rig.now)
        )
    rig.plc.send(
        can.Message(
            arbitration_id=0x100,
            is_extended_id=False,
            is_remote_frame=True,
            dlc=8,
            timestamp=rig.now,
        )
    )
    rig.pump()
    rig.run(0.1)
    assert rig.daemon.state is DaemonState.MONITORING
    assert rig.daemon.pipeline.rejected_total >= 3
    rig.run(1.0)
    counters = [
        rig.protocol.decode_counters(m)
        for m in rig.received()
        if m.arbitration_id == rig.protocol.counters.frame_id
    ]
    assert counters[-1].rejected == rig.daemon.pipeline.rejected_total


def test_bus_off_error_frame_is_a_bus_fault(rig):
    warm(rig)
    # SocketCAN delivers error frames past the ID filters (CAN_RAW_ERR_FILTER); the virtual
    # bus filters them in software, so the frame is handed to the daemon as the loop would.
    rig.daemon.handle_message(
        can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8), timestamp=rig.now),
        rig.now,
    )
    assert rig.daemon.state is DaemonState.FAULT
    stops = rig.stops()
    assert stops and stops[0].data[4] == StopReason.FAULT_BUS
    assert rig.daemon.counts["bus_off"] == 1


def bus_off(rig) -> None:
    rig.daemon.handle_message(
        can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8), timestamp=rig.now),
        rig.now,
    )


def test_bus_fault_while_unarmed_is_recorded_without_latching(rig):
    rig.run(0.3, armed=False)
    rig.received()
    bus_off(rig)
    # The FAULT reaction applies only while armed: no latch, no stop; counted and recorded.
    assert rig.daemon.state is DaemonState.IDLE
    assert rig.stops() == []
    assert rig.daemon.counts["bus_faults"] == 1 and rig.daemon.counts["bus_faults_unarmed"] == 1
    assert "bus_faults=1" in rig.daemon.status_line()
    bus_off(rig)  # the same outage (no send has succeeded since): not a second fault
    assert rig.daemon.counts["bus_faults"] == 1
    for _ in range(5):  # an error storm: bus-offs 0.1 s apart while status frames go out
        rig.run(0.1, armed=False)
        bus_off(rig)
    assert rig.daemon.counts["bus_faults"] == 1  # one outage, one fault, one event
    rig.run(1.2, armed=False)  # status frames go out and the bus is quiet: the outage is over
    bus_off(rig)  # a new one: counted and recorded again
    assert rig.daemon.counts["bus_faults"] == 2 and rig.daemon.state is DaemonState.IDLE
    rig.daemon.recorder.flush()
    metas = [read_meta(p) for p in event_files(rig.config.events.dir)]
    assert [(m["kind"], m["state_after"]) for m in metas] == [("fault-bus", "IDLE")] * 2
    # Armed, a failing bus is a FAULT with its stop.
    warm(rig)
    bus_off(rig)
    assert rig.daemon.state is DaemonState.FAULT
    assert [m.data[4] for m in rig.stops()][:1] == [StopReason.FAULT_BUS]


def test_observe_mode_records_but_sends_no_stop(make_rig):
    rig = make_rig(mode="observe")
    warm(rig)
    rig.collide()
    assert rig.stops() == []
    assert rig.daemon.state is DaemonState.MONITORING
    rig.run(1.0)
    rig.collide()  # a second event after rearm_s
    rig.run(0.2)
    kinds = [read_meta(p)["kind"] for p in event_files(rig.config.events.dir)]
    assert kinds == ["would-stop", "would-stop"]


def test_event_file_holds_pre_and_post_window(rig):
    warm(rig)
    rig.collide(seconds=0.2)
    files = event_files(rig.config.events.dir)
    assert len(files) == 1
    meta, arrays = read_event(files[0])
    assert meta["kind"] == "collision" and meta["joints"] == [2]
    assert meta["config_hash"] == rig.config.config_hash and meta["version"]
    t = arrays["t"]
    assert t[0] <= meta["t"] - 0.19 and t[-1] >= meta["t"] + 0.099  # pre 0.2 s, post 0.1 s
    assert arrays["residue"].shape == (len(t), 6)
    for name in ("measured", "feedforward", "s_coll", "s_ident", "motion", "daemon_state"):
        assert len(arrays[name]) == len(t)
    assert arrays["collision"][:, 1].any() and not arrays["collision"][:, 0].any()


def test_event_retention_deletes_oldest(rig, tmp_path):
    from vcs_edge.daemon.events import enforce_retention

    d = tmp_path / "ret"
    d.mkdir()
    for i in range(5):
        (d / f"2026010{i}T000000.000Z-000{i}-collision.npz").write_bytes(b"x" * 1000)
    assert enforce_retention(d, 2500) == 3
    assert [p.name[:9] for p in event_files(d)] == ["20260103T", "20260104T"]


def test_learned_state_persists_across_restart(rig):
    warm(rig)
    rig.send_command(CommandCode.ADAPT_REQ)
    rig.run(1.3)  # learning_time_s = 1.0, then SET
    det = rig.daemon.detector
    assert det.bias_generation == 1
    before = det.export_state()
    path = rig.config.state.dir / "profile-0.json"
    assert json.loads(path.read_text())["state"]["bias_generation"] == 1
    daemon = rig.restart_daemon()
    assert daemon.detector.export_state() == before
    assert daemon.profiles.learning_interrupted == []


def test_learning_cut_off_is_not_resumed(rig):
    warm(rig)
    applied = rig.daemon.detector.export_state()
    rig.send_command(CommandCode.ADAPT_REQ)
    rig.run(0.3)
    assert rig.daemon.state is DaemonState.LEARNING
    daemon = rig.restart_daemon()  # shutdown mid-learning (the same file as after a crash)
    assert daemon.profiles.learning_interrupted == [0]
    assert daemon.detector.sensitivity.name == "IDLE"
    state = daemon.detector.export_state()
    assert state.joints == applied.joints


def test_corrupt_state_file_is_moved_aside(make_rig, tmp_path):
    state_dir = tmp_path / "state"
    state_dir.mkdir()
    (state_dir / "profile-0.json").write_text('{"format": 1, "state": [')
    rig = make_rig()
    assert (state_dir / "profile-0.json.corrupt").exists()
    assert rig.daemon.counts["state_corrupt"] == 1
    assert rig.daemon.detector.export_state() == rig.daemon.profiles.fresh
    warm(rig)  # and it runs
    rig.run(0.06)
    statuses = rig.statuses(rig.received())
    assert statuses and all(s.state_rejected for s in statuses)  # the PLC sees it
    assert "state_rejected=1" in rig.daemon.status_line()


def test_a_clean_start_shows_no_rejected_state_and_the_mute_budget_flag_follows_it(make_rig):
    rig = make_rig(extra="  mute_budget_s: 1.0\n  mute_window_s: 10.0\n")
    warm(rig)
    rig.run(0.06)
    assert not any(s.state_rejected or s.mute_budget_used for s in rig.statuses(rig.received()))
    rig.send_command(CommandCode.MUTE)
    rig.run(1.2)  # the whole budget is used
    rig.received()
    rig.run(0.1)
    statuses = rig.statuses(rig.received())
    assert statuses and statuses[-1].mute_budget_used
    assert "mute_left=0s" in rig.daemon.status_line()


def test_a_state_file_with_a_blinding_bias_is_not_loaded(make_rig, tmp_path):
    """Issue 15: a profile file whose Coll_bias is 1000 A (as saved by this config, hash and
    all) would hide a 30 A collision; the daemon moves it aside and stops on the collision."""
    rig = make_rig()
    path = tmp_path / "state" / "profile-0.json"

    def tamper() -> None:  # the shutdown wrote profile-0.json for this config
        doc = json.loads(path.read_text())
        for joint in doc["state"]["joints"]:
            joint["coll_bias"] = 1000.0
        path.write_text(json.dumps(doc))

    daemon = rig.restart_daemon(between=tamper)
    assert (tmp_path / "state" / "profile-0.json.corrupt").exists()
    assert daemon.counts["state_corrupt"] == 1
    assert daemon.detector.export_state() == daemon.profiles.fresh  # Coll_bias0
    warm(rig)
    rig.collide(amps=30.0)
    assert rig.daemon.state is DaemonState.COLLISION
    assert rig.stops()


def test_state_of_another_config_is_not_loaded(make_rig, tmp_path):
    state_dir = tmp_path / "state"
    state_dir.mkdir()
    doc = {"format": 1, "config_hash": "0" * 16, "profile": 0, "n_joints": 6, "state": {}}
    (state_dir / "profile-0.json").write_text(json.dumps(doc))
    rig = make_rig()
    assert rig.daemon.counts["state_stale"] == 1
    assert list(state_dir.glob("profile-0.json.*.stale"))


def test_profile_switch_keeps_each_profiles_state(rig):
    warm(rig)
    rig.send_command(CommandCode.ADAPT_REQ)
    rig.run(1.3)
    learned = rig.daemon.detector.export_state()
    rig.send_command(CommandCode.PROFILE, 3)
    assert rig.daemon.profile == 3
    assert rig.daemon.detector.bias_generation == 0  # profile 3 starts from Coll_bias0
    rig.run(0.06)
    assert rig.statuses(rig.received())[-1].profile == 3
    rig.send_command(CommandCode.PROFILE, 0)
    assert rig.daemon.detector.export_state() == learned
    rig.send_command(CommandCode.PROFILE, 8)  # n_profiles = 8
    assert rig.daemon.commands.validator.last_result is CommandResult.BAD_ARGUMENT
    daemon = rig.restart_daemon()
    assert daemon.profile == 0


def test_disarm_is_idle_and_rearm_warms_up_again(rig):
    warm(rig)
    rig.run(0.1, armed=False)
    assert rig.daemon.state is DaemonState.IDLE
    rig.run(0.1)
    assert rig.daemon.state is DaemonState.MONITORING
    # A step within the warm-up after re-arming is not a collision.
    rig.collide(seconds=0.1)
    assert rig.daemon.state is DaemonState.MONITORING


def test_unconfirmed_counter_jump_is_a_rejected_frame_and_logged(rig, caplog):
    warm(rig)
    # A stray current frame whose counter jumps 20 cycles ahead: the pairer holds it, the next
    # genuine frame does not confirm it, and it is dropped (counter_jumps).
    stray = rig.codec.encode_cycle([0.5] * 6, [0.5] * 6, counter=rig.k + 20, armed=True, t=rig.now)
    before = rig.daemon.pipeline.rejected_total
    with caplog.at_level(logging.WARNING, logger="vcs_edge.daemon"):
        rig.plc.send(stray[0])
        rig.pump()
        rig.run(0.01)
    pipeline = rig.daemon.pipeline
    assert pipeline.pairer.stats().counter_jumps == 1
    assert pipeline.rejected[RejectReason.COUNTER_JUMP] == 1
    assert pipeline.rejected_total == before + 1
    assert rig.daemon.state is DaemonState.MONITORING  # one stray frame costs one cycle at most
    logged = [r.getMessage() for r in caplog.records if "frame rejected" in r.getMessage()]
    assert len(logged) == 1 and "jumped" in logged[0]
    rig.run(1.0)
    counters = [
        rig.protocol.decode_counters(m)
        for m in rig.received()
        if m.arbitration_id == rig.protocol.counters.frame_id
    ]
    assert counters[-1].rejected == pipeline.rejected_total


def test_a_stop_frame_that_cannot_be_sent_is_pending_until_a_send_succeeds(rig):
    warm(rig)
    daemon = rig.daemon
    sends: list[can.Message] = []
    failing = True

    def send(msg: can.Message) -> None:
        if failing:
            raise can.CanOperationError("Failed to transmit: No buffer space available")
        sends.append(msg)

    daemon.bus._send = send  # the send callable given to Daemon(config, send)
    rig.collide(seconds=0.03)
    assert daemon.state is DaemonState.COLLISION
    assert daemon.counts["stops_failed"] == 1 and daemon.counts["stops_sent"] == 0
    assert daemon.bus.broken  # send_failures_fault (3) in a row: the loop would replace it
    failing = False
    rig.run(0.02)
    stops = [daemon.protocol.decode_stop(m) for m in sends if m.arbitration_id == 0x080]
    assert [(s.reason, s.repeat, s.joint_mask) for s in stops] == [
        (StopReason.COLLISION, k, 0b10) for k in range(3)
    ]
    assert daemon.counts["stops_sent"] == 1 and daemon.counts["bus_faults"] == 1
    assert not daemon.bus.broken and daemon.state is DaemonState.COLLISION
    rig.daemon.recorder.flush()
    metas = [read_meta(p) for p in event_files(rig.config.events.dir)]
    assert [(m["kind"], m["stop_sent"]) for m in metas] == [
        ("collision", False),
        ("fault-bus", False),
    ]


def _stop_reasons(rig) -> list[StopReason]:
    return [rig.protocol.decode_stop(m).reason for m in rig.stops() if m.data[1] >> 4 == 0]


def test_reset_with_the_contact_still_there_trips_again_at_once(rig):
    """A 6 A contact held until the detector has let the persistent residue into m̂err (D7
    lets it in after freeze_max_s; here about 3.5 s), then a RESET: the next sample stops the
    robot again, though the detector no longer trips on it."""
    warm(rig)
    contact = [0.5, 6.5, 0.5, 0.5, 0.5, 0.5]
    rig.run(0.05, measured=contact)
    assert rig.daemon.state is DaemonState.COLLISION and _stop_reasons(rig)
    rig.run(4.5, measured=contact)
    assert not rig.daemon.last_decision.any_collision  # the detector alone would not stop
    rig.send_command(CommandCode.RESET)
    for _ in range(3):  # reset_guard.CONFIRM samples in a row
        rig.cycle(measured=contact)
    assert rig.daemon.state is DaemonState.COLLISION
    assert _stop_reasons(rig) == [StopReason.COLLISION]
    assert rig.daemon.counts["reset_retrips"] == 1


def test_reset_after_the_contact_is_gone_monitors_without_a_warm_up(rig):
    """The chain runs on through the latch: after RESET a new contact trips at once (no
    0.5 s warm-up), and a RESET without contact does not stop."""
    warm(rig)
    rig.collide(seconds=0.05)
    assert rig.daemon.state is DaemonState.COLLISION
    rig.run(0.3)  # contact released
    rig.received()
    rig.send_command(CommandCode.RESET)
    rig.run(0.1)
    assert rig.daemon.state is DaemonState.MONITORING and rig.stops() == []
    assert rig.daemon.counts["reset_retrips"] == 0
    assert not rig.daemon.last_decision.warming_up
    rig.collide(seconds=0.02)
    assert rig.daemon.state is DaemonState.COLLISION


def test_reset_after_a_fault_with_a_contact_present_trips_during_the_warm_up(rig):
    """After an input loss the chain restarts (warm-up); the guard compares with the last
    tested threshold, so a contact present at the RESET still stops."""
    warm(rig)
    rig.idle(0.06)
    assert rig.daemon.state is DaemonState.FAULT
    contact = [0.5, 6.5, 0.5, 0.5, 0.5, 0.5]
    rig.run(0.2, measured=contact)  # input back, with the contact
    rig.received()
    rig.send_command(CommandCode.RESET)
    for _ in range(3):
        rig.cycle(measured=contact)
    assert rig.daemon.last_decision.warming_up
    assert rig.daemon.state is DaemonState.COLLISION
    assert _stop_reasons(rig) == [StopReason.COLLISION]


def test_a_disarm_drops_the_reset_guard(rig):
    warm(rig)
    contact = [0.5, 6.5, 0.5, 0.5, 0.5, 0.5]
    rig.run(0.05, measured=contact)
    rig.run(0.1, measured=contact, armed=False)
    rig.send_command(CommandCode.RESET)
    rig.run(0.05, measured=contact)  # armed again: a new start, warming up
    assert rig.daemon.state is DaemonState.MONITORING
    assert rig.daemon.counts["reset_retrips"] == 0
