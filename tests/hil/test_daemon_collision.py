"""HIL: collisions through the real daemon (issue 5, tests 1, 3 and 8).

* the simulator bridge (the robot in the loop) brakes on the daemon's stop frame, whose bytes a
  ``candump`` observer checks against the protocol (CRC, alive counter, repeats);
* an adaptation request sent with ``cansend``: LEARNING, a new bias generation, the state file,
  and a later collision detected sooner, in robot time, than in basic mode;
* a collision run recorded with ``candump -l`` and played back with ``canplayer``: the daemon
  trips on the cycle, and with the joints, that ``vcs-edge replay`` finds in the log.

Robot time is the robot's control cycle (the observers unwrap the frames' cycle counter).
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from . import daemon_rig as r

pytestmark = pytest.mark.hil

STOP_REPEATS = 3  # protocol.stop.repeats of hil-ns12.yaml


def check_stop_burst(obs: r.Observer, first: r.Frame, reason: Any) -> Any:
    """The K copies of one stop event: E2E-valid, same alive counter, RepeatIndex 0..K-1."""
    from vcs_edge.frames import StopReason

    r.wait_until(
        lambda: len(obs.stops(since=first.ts)) >= STOP_REPEATS, 60, "the stop frame's repeats"
    )
    burst = obs.stops(since=first.ts)[:STOP_REPEATS]
    stops = [s for _, s in burst]  # decode_stop checked DLC, CRC and ranges
    assert [s.repeat for s in stops] == list(range(STOP_REPEATS)), stops
    assert len({s.counter for s in stops}) == 1, stops
    assert {s.reason for s in stops} == {StopReason(reason)}, stops
    assert len({s.joint_mask for s in stops}) == 1, stops
    return stops[0]


def mask_joints(mask: int) -> list[int]:
    return [j + 1 for j in range(16) if mask >> j & 1]


# ------------------------------------------------------------------ 1. the robot in the loop

CONTACT_T = 9.9  # paper-left-right-eos: the box in work cycle 3
BRAKE_CYCLES = r.ROBOT_HZ // 2  # robot cycles the bridge goes on after the stop (braking)


@pytest.mark.timeout_s(420)
def test_simulator_brakes_on_the_daemons_stop_frame(rig: r.Rig) -> None:
    """``vcs-edge sim-bridge`` (the simulated arm on vcan0, 100 Hz) against ``vcs-edge run``:
    the stop frame appears on the bus after the simulator's first contact, its bytes are a
    valid stop event (CRC, alive counter, K repeats), and the bridge brakes on it. The loop
    is closed: the bridge runs until it has seen the stop (plus half a second of robot time),
    however far an emulated daemon lags behind the robot."""
    from vcs_edge.frames import DaemonState, StopReason

    bridge_help = subprocess.run([r.VCS_EDGE, "sim-bridge", "--help"], capture_output=True)
    if bridge_help.returncode != 0:
        pytest.skip("vcs-edge sim-bridge is not in this build")
    rate = r.ROBOT_HZ
    cfg = rig.config()
    obs = rig.observer()
    since = time.time()
    daemon = rig.daemon(cfg)
    # Start both at once (each imports for seconds). The daemon is up long before the contact
    # even if it misses the bridge's first cycles: it joins the stream like after a restart.
    bridge = rig.process(
        "sim-bridge",
        [
            r.VCS_EDGE,
            "sim-bridge",
            "--config",
            str(cfg),
            "--scenario",
            "paper-left-right-eos",
            "--rate",
            str(rate),
            "--duration",
            str(CONTACT_T + 120),  # long enough for a daemon at a third of real time
            "--json",
        ],
    )
    t_up, _ = obs.wait_status(lambda s: True, 120, since=since, what="the daemon's first status")
    contact_cycle = round(CONTACT_T * rate)
    assert obs.robot_cycle(t_up) < contact_cycle - 4 * rate, "the daemon came up too late"
    first, stop = obs.wait_stop(300, since=since)
    # the bridge goes on for a while (braking), then ends the run: SIGINT prints the summary
    obs.wait_cycle(obs.robot_cycle(first.ts) + BRAKE_CYCLES, 120)
    bridge.send_signal(signal.SIGINT)
    assert bridge.wait(120) == 130, bridge.tail()  # interrupted (the summary is printed)
    result = next(
        json.loads(line)
        for line in reversed(bridge.output().splitlines())
        if line.startswith('{"event": "sim"')
    )
    stop_cycle = obs.robot_cycle(first.ts)
    print(
        f"\nsim-bridge: {result}; the observer saw {obs.robot_cycles()} robot cycles, the first "
        f"stop frame {first.data.hex()} at robot cycle {stop_cycle}"
    )
    assert result["armed"] is True and result["frames_sent"] == 4 * result["cycles"]
    contact_t = result["first_contact_t"]
    assert contact_t is not None and abs(contact_t - CONTACT_T) < 0.05
    # the bridge braked on the stop frame: it read it right after the daemon sent it
    assert result["stop_frame_t"] is not None, "the simulator never saw a stop frame"
    assert result["stop_frame_t"] > contact_t and result["detection_time_s"] > 0
    assert 0 <= result["stop_frame_t"] * rate - stop_cycle <= 5 + 0.02 * rate, (
        result["stop_frame_t"],
        stop_cycle,
    )
    # the independent observer: the stop frame after the contact, a valid stop event
    assert stop_cycle >= round(contact_t * rate), (stop_cycle, contact_t)
    check_stop_burst(obs, first, StopReason.COLLISION)
    assert stop.joint_mask != 0 and stop.counter == 0  # the daemon's first stop event
    _, status = obs.wait_status(lambda s: s.state is DaemonState.COLLISION, 30)
    assert status.last_stop_reason is StopReason.COLLISION
    # the daemon tripped on the cycles just after the contact (robot time)
    event = r.wait_until(
        lambda: r.events(cfg.parent / "events", "collision"), 120, "the collision event"
    )[0]
    trip = obs.robot_cycle(event["t"])
    assert mask_joints(stop.joint_mask) == event["joints"]
    assert round(contact_t * rate) <= trip <= round(contact_t * rate) + rate // 10, trip
    print(
        f"contact at cycle {round(contact_t * rate)}; the daemon tripped at cycle {trip} "
        f"({1000 * (trip / rate - contact_t):.0f} ms of robot time), joints {event['joints']}; "
        f"the bridge braked at t = {result['stop_frame_t']} s"
    )
    assert daemon.stop() == 0, daemon.tail()


# ------------------------------------------------------------------ 3. adaptation request


@dataclass
class RampRun:
    cfg: Path
    log: r.PlayerLog
    detection: r.Detection
    recording: Path | None  # candump -l of the robot's frames (and commands)
    learning_cycle: int | None = None
    learned_cycle: int | None = None
    state: dict[str, Any] | None = None

    @property
    def contact(self) -> int:
        assert self.log.contact_cycle is not None
        return self.log.contact_cycle


def ramp_run(rig: r.Rig, cfg: Path, *, adapt: bool, record: bool = False) -> RampRun:
    """The force ramp (contact 3.9 s after arming) through a fresh daemon; with ``adapt`` an
    ADAPT_REQ is sent with cansend before the robot arms (it takes effect with the first
    armed sample, at the start of work cycle 0)."""
    from vcs_edge.detector import SensitivityState
    from vcs_edge.frames import CommandCode, CommandResult, DaemonState

    name = "adapt" if adapt else "basic"
    obs = rig.observer()
    since = time.time()
    daemon = rig.daemon(cfg, name=f"daemon-{name}")
    log = rig.player_log(r.robot_run("ramp"), f"robot-{name}.log", unarmed_before=25)
    rec = rig.recorder(f"recording-{name}", (*r.CURRENT_IDS, r.COMMAND_ID)) if record else None
    _, status = obs.wait_status(lambda s: True, 120, since=since, what="the daemon's status")
    assert status.state is DaemonState.IDLE and status.bias_generation == 0
    out = {}
    if adapt:
        since = time.time()
        rig.cansend(rig.command(CommandCode.ADAPT_REQ, counter=1))
        _, status = obs.wait_status(lambda s: s.last_command_counter == 1, 60, since=since)
        assert status.last_command_result is CommandResult.ACCEPTED, status
    since = time.time()
    rig.play(log, name=f"robot-{name}")
    if adapt:
        ts, status = obs.wait_status(
            lambda s: s.state is DaemonState.LEARNING, 120, since=since, what="LEARNING"
        )
        assert status.sensitivity in (SensitivityState.INIT, SensitivityState.LEARNING)
        out["learning_cycle"] = obs.robot_cycle(ts)
        ts, status = obs.wait_status(
            lambda s: s.bias_generation >= 1, 120, since=since, what="bias generation 1"
        )
        assert status.bias_generation == 1 and status.state is DaemonState.MONITORING, status
        out["learned_cycle"] = obs.robot_cycle(ts)
        out["state"] = r.wait_until(
            lambda: (
                (d := r.state_doc(cfg.parent / "state")) and d["state"]["bias_generation"] and d
            ),
            60,
            "the state file with bias generation 1",
        )
    det = rig.detection(obs, cfg.parent / "events", since=since)
    obs.wait_cycle(log.cycles - 1, 120)
    assert daemon.stop() == 0, daemon.tail()
    return RampRun(cfg, log, det, rec.stop() if rec else None, **out)


@pytest.fixture(scope="module")
def basic_ramp(can_iface: Any, tmp_path_factory: pytest.TempPathFactory) -> RampRun:
    """The force ramp through a daemon in basic mode (no learning), recorded with candump -l:
    the baseline of test 3 and the recording of test 8."""
    with r.Rig(can_iface, tmp_path_factory.mktemp("basic-ramp"), limit=None) as rig:
        return ramp_run(rig, rig.config(name="basic"), adapt=False, record=True)


@pytest.mark.timeout_s(300)
def test_adaptation_request_learns_and_detects_sooner(rig: r.Rig, basic_ramp: RampRun) -> None:
    """ADAPT_REQ with cansend (a valid command frame: counter and CRC from the protocol):
    status LEARNING, then bias generation 1, the state file written; the force ramp that
    follows is detected sooner, in robot time, than by a daemon in basic mode (no learning)
    on the same robot run. Learning takes one work cycle here (``learning_cycles: 1``; the
    product default is 3) so that the run stays short."""
    from vcs_edge.frames import DaemonState

    rate = r.ROBOT_HZ
    cfg = rig.config({"detector": {"learning_cycles": 1}}, name="adapt")
    adapted = ramp_run(rig, cfg, adapt=True)
    contact = adapted.contact
    assert basic_ramp.contact == contact
    cycle_len = round(3.0 * r.robot_run("ramp").rate_hz)  # a work cycle of the run: 3 s
    # LEARNING from the first armed cycle on, learned at the end of work cycle 0 (the status
    # frames report what the daemon has processed: never earlier, maybe later on a busy guest)
    assert adapted.learning_cycle is not None and adapted.learning_cycle >= 25
    assert adapted.learned_cycle is not None and adapted.learned_cycle >= 25 + cycle_len
    doc = adapted.state
    assert doc is not None
    assert doc["format"] == 1 and doc["profile"] == 0 and doc["n_joints"] == 6
    assert doc["config_hash"] == r.load_config(cfg).config_hash
    assert doc["state"]["bias_generation"] == 1 and not doc["state"]["learning_interrupted"]

    a, b = adapted.detection, basic_ramp.detection
    for det in (a, b):
        assert det.cycle >= contact, (det, contact)  # no stop before the contact
        assert det.stop_cycle >= det.cycle
        assert det.meta["state_before"] == DaemonState.MONITORING.name
    da, db = (a.cycle - contact) / rate, (b.cycle - contact) / rate
    print(
        f"\nforce ramp at robot cycle {contact}: adapted daemon tripped after {1000 * da:.0f} ms"
        f" (joints {a.joints}, bias generation {a.meta['bias_generation']}), basic daemon after "
        f"{1000 * db:.0f} ms (joints {b.joints}) of robot time"
    )
    assert a.meta["bias_generation"] == 1 and b.meta["bias_generation"] == 0
    assert da < db / 2, "the learned sensitivity must detect the ramp much sooner"


# ------------------------------------------------------------------ 8. record and play back


def replay(rig: r.Rig, log: Path, cfg: Path, name: str) -> r.Proc:
    """``vcs-edge replay LOG --config CFG --json`` (started; :func:`first_collision` reads it)."""
    return rig.process(name, [r.VCS_EDGE, "replay", str(log), "--config", str(cfg), "--json"])


def first_collision(proc: r.Proc) -> dict[str, Any]:
    assert proc.wait(300) == 0, proc.tail()
    lines = [json.loads(x) for x in proc.output().splitlines() if x.startswith("{")]
    assert lines and lines[-1]["event"] == "summary", proc.tail()
    found = next((x for x in lines if x["event"] == "collision"), None)
    assert found is not None, f"vcs-edge replay found no collision: {lines[-1]}"
    return found


def cycle_of(frames: list[r.Frame], t: float) -> tuple[int, int]:
    """The cycle (index in the log, 6-bit counter) whose completing frame has timestamp ``t``
    (to the µs, allowing for the float rounding of a kernel timestamp near 1.8e9 s)."""
    near = min((f for f in frames if f.ident in r.CURRENT_IDS), key=lambda f: abs(f.ts - t))
    assert abs(near.ts - t) < 2e-6, (near, t)
    frame, k = [(f, k) for f, k in r.unwrap_cycles(frames) if f.ts <= near.ts][-1]
    assert near.cycle_counter == frame.cycle_counter  # the same cycle
    return k, frame.cycle_counter


@pytest.mark.timeout_s(300)
def test_candump_recording_played_back_trips_where_replay_does(
    rig: r.Rig, basic_ramp: RampRun
) -> None:
    """The basic force-ramp run, recorded with ``candump -l`` while the daemon ran, is played
    back with ``canplayer`` into a fresh daemon. The first tripping cycle (protocol cycle
    counter) and its joints equal those of ``vcs-edge replay``:

    * of the recorded file, for the daemon that received it live (the same frames with the
      same kernel timestamps);
    * of the log of what the playback daemon received (candump -l during the playback), for
      the playback daemon;
    * of the recorded file, for the playback daemon, only as the same contact: the detector's
      filters run on the frames' timestamps, and canplayer reproduces the recorded gaps only
      to a millisecond or so under emulation, which moves a slow ramp's crossing."""
    from vcs_edge.frames import StopReason

    recording = basic_ramp.recording
    assert recording is not None
    cfg = rig.config(name="playback")
    replay_recorded = replay(rig, recording, cfg, "replay-recorded")  # meanwhile
    obs = rig.observer()
    rec = rig.recorder("received", (*r.CURRENT_IDS, r.COMMAND_ID))
    since = time.time()
    daemon = rig.daemon(cfg, name="daemon-playback")
    obs.wait_status(lambda s: True, 120, since=since, what="the daemon's status")
    since = time.time()
    player = rig.process(
        "canplayer", ["canplayer", "-I", str(recording), f"{rig.iface}={rig.iface}"]
    )
    det = rig.detection(obs, cfg.parent / "events", since=since)
    check_stop_burst(obs, det.stop, StopReason.COLLISION)
    assert player.wait(120) == 0
    assert daemon.stop() == 0
    received = rec.stop()
    replay_received = replay(rig, received, cfg, "replay-received")

    rec_frames, got_frames = r.read_log(recording), r.read_log(received)
    assert [(f.ident, f.data) for f in got_frames] == [(f.ident, f.data) for f in rec_frames], (
        "the daemon's input differs from the recording (frames lost or reordered)"
    )
    live = basic_ramp.detection
    k_live, c_live = cycle_of(rec_frames, live.meta["t"])
    k_daemon, c_daemon = cycle_of(got_frames, det.meta["t"])
    want_received = first_collision(replay_received)
    k_received, c_received = cycle_of(got_frames, want_received["t"])
    want_recorded = first_collision(replay_recorded)
    k_recorded, c_recorded = cycle_of(rec_frames, want_recorded["t"])
    contact = basic_ramp.contact
    print(
        f"\nforce ramp at cycle {contact}: live daemon cycle {k_live} (counter {c_live}) joints "
        f"{live.joints}, replay of the recording cycle {k_recorded} (counter {c_recorded}) "
        f"joints {want_recorded['joints']}; playback daemon cycle {k_daemon} (counter "
        f"{c_daemon}) joints {det.joints}, replay of its input cycle {k_received} (counter "
        f"{c_received}) joints {want_received['joints']}"
    )
    assert (k_live, c_live, live.joints) == (k_recorded, c_recorded, want_recorded["joints"])
    assert (k_daemon, c_daemon, det.joints) == (
        k_received,
        c_received,
        want_received["joints"],
    )
    # The playback against the recorded file: the same collision, scored as bench scores a
    # trip (inside [onset, end + 0.1 s] of the contact). No tighter bound: on a slow force
    # ramp the crossing moves with canplayer's timing (240 ms once in CI, for the same frames).
    end = basic_ramp.log.log_cycle(max(k for k, c in enumerate(basic_ramp.log.run.contact) if c))
    assert contact <= k_daemon <= end + r.ROBOT_HZ // 10, (contact, k_daemon, end)
    assert contact <= k_recorded <= end + r.ROBOT_HZ // 10, (contact, k_recorded, end)
    assert set(det.joints) & set(want_recorded["joints"])
