"""The simulator bridge on python-can's virtual bus against a real Daemon (lock-step), and the
``vcs-edge sim-bridge`` process interface (in-process, on a virtual bus).

250 Hz keeps these fast; the daemon and detector work in physical units, so the rate is free.
"""

from __future__ import annotations

import io
import itertools
import json
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager, redirect_stdout
from dataclasses import replace
from pathlib import Path

import can
import pytest

pytest.importorskip("mujoco")

from tests.crc8 import stop_crc_ok
from vcs_edge.cli import main
from vcs_edge.config import RobotConfig, load_config
from vcs_edge.daemon.lockstep import LockStep
from vcs_edge.frames import Command, CommandCode, DaemonState, StopFrame, StopReason
from vcs_edge.sim import ArmState, Simulation
from vcs_edge.sim.bridge import SimBridge

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SCENARIO = "paper-left-right-eos"
_channels = itertools.count()


def _config(tmp_path: Path) -> RobotConfig:
    base = load_config(CONFIGS / "ns12.yaml")
    return replace(
        base,
        bus=replace(base.bus, interface="virtual", channel=f"bridge-test-{next(_channels)}"),
        state=replace(base.state, dir=tmp_path / "state"),
        events=replace(base.events, dir=tmp_path / "events"),
    )


@contextmanager
def _bridge_on_a_bus(tmp_path: Path) -> Iterator[tuple[SimBridge, can.BusABC]]:
    """A bridge on a virtual bus (its frames keep the simulated time) and a peer node on it."""
    config = _config(tmp_path)
    sim = Simulation.from_scenario(SCENARIO, seed=0, rate_hz=250)
    ch = config.bus.channel
    with (
        can.Bus(
            interface="virtual", channel=ch, ignore_config=True, preserve_timestamps=True
        ) as node,
        can.Bus(interface="virtual", channel=ch, ignore_config=True) as peer,
    ):
        yield SimBridge(sim, config.codec(), config.protocol_frames(), node), peer


class SimCell:
    """The simulator's bridge on the lock-step rig's controller node, stepped with the daemon."""

    def __init__(self, config: RobotConfig, sim: Simulation) -> None:
        self.lockstep = LockStep(config)
        self.daemon = self.lockstep.start(0.0)
        self.sim = sim
        self.bridge = SimBridge(
            sim, config.codec(), self.lockstep.protocol, self.lockstep.controller
        )

    def adapt(self) -> None:
        command = Command(CommandCode.ADAPT_REQ, 0, 1)
        self.lockstep.controller.send(self.lockstep.protocol.encode_command(command))
        self.lockstep.pump(0.0)

    def cycle(self) -> StopFrame | None:
        self.bridge.step()
        self.lockstep.pump(self.sim.t)
        return self.bridge.receive(0.0)

    def close(self) -> None:
        self.daemon.shutdown(self.sim.t)
        self.lockstep.close()


def test_bridge_against_the_daemon_stops_the_arm_after_contact(tmp_path: Path) -> None:
    config = _config(tmp_path)
    sim = Simulation.from_scenario(SCENARIO, seed=0, rate_hz=250)
    rig = SimCell(config, sim)
    try:
        rig.adapt()
        stop = None
        for _ in range(round(10.5 * 250)):
            stop = rig.cycle() or stop
            if rig.bridge.stop_frame_t is not None and sim.t > rig.bridge.stop_frame_t + 0.1:
                break
        result = rig.bridge.result()
        assert stop is not None and stop.reason is StopReason.COLLISION and stop.joint_mask
        assert rig.daemon.state is DaemonState.COLLISION
        assert rig.daemon.detector.bias_generation == 1  # learned over the free cycles
        assert result.first_contact_t is not None and result.stop_frame_t is not None
        assert result.stop_frame_t > result.first_contact_t
        assert result.detection_time_s is not None and 0 < result.detection_time_s < 0.1
        # The bridge braked the robot at the time it read the stop frame.
        assert sim.result.stop_t == pytest.approx(result.stop_frame_t)
        assert sim.result.detection_time == pytest.approx(result.detection_time_s)
        assert sim.state in (ArmState.DRIVES_OFF, ArmState.BRAKED)
        assert result.stop_data is not None and stop_crc_ok(result.stop_data)
        assert result.frames_sent == 4 * result.cycles and result.armed
        assert result.stops_rejected == 0 and result.send_errors == 0
        assert result.as_json()["detection_time_s"] == pytest.approx(result.detection_time_s)
    finally:
        rig.close()


def test_bridge_frames_carry_the_samples_counter_and_flags(tmp_path: Path) -> None:
    with _bridge_on_a_bus(tmp_path) as (bridge, rx):
        codec = bridge.codec
        samples = [bridge.step() for _ in range(70)]  # past the 6-bit counter's wrap
        frames = []
        while (msg := rx.recv(0)) is not None:
            frames.append(msg)
    assert len(frames) == 4 * len(samples) == bridge.frames_sent
    for k, sample in enumerate(samples):
        parts = [codec.decode(m) for m in frames[4 * k : 4 * k + 4]]
        assert {p.counter for p in parts} == {k % 64}
        assert all(m.timestamp == sample.t for m in frames[4 * k : 4 * k + 4])
        flags = [p for p in parts if p.armed is not None]
        assert flags and all(p.armed for p in flags)
        assert all(p.cycle_start is sample.cycle_start for p in flags)
        for p in parts:
            slot = codec.layout.slots[p.slot]
            for j, value in zip(slot.measured_joints, p.measured, strict=True):
                assert value == pytest.approx(sample.measured[j], abs=0.0026)
            for j, value in zip(slot.feedforward_joints, p.feedforward, strict=True):
                assert value == pytest.approx(sample.feedforward[j], abs=0.0026)
    assert samples[0].cycle_start


def test_bridge_ignores_bad_crc_and_repeats_and_brakes_on_the_first_valid_stop(
    tmp_path: Path,
) -> None:
    with _bridge_on_a_bus(tmp_path) as (bridge, vcs):
        protocol, sim = bridge.protocol, bridge.sim
        for _ in range(10):
            bridge.step()
        good = protocol.encode_stop(StopFrame(0b101, StopReason.COLLISION, 3, 0))
        bad = can.Message(
            arbitration_id=good.arbitration_id,
            is_extended_id=False,
            data=bytes([good.data[0] ^ 0xFF]) + bytes(good.data[1:]),
        )
        status = can.Message(arbitration_id=0x1A0, is_extended_id=False, data=bytes(8))
        vcs.send(status)
        vcs.send(bad)
        assert bridge.receive(0.0) is None
        assert bridge.stops_rejected == 1 and bridge.stop_frame_t is None
        bridge.step()
        vcs.send(good)
        vcs.send(protocol.encode_stop(StopFrame(0b101, StopReason.COLLISION, 3, 1)))
        stop = bridge.receive(0.0)
        assert stop is not None and stop.joint_mask == 0b101 and stop.counter == 3
        assert bridge.stop_frame_t == pytest.approx(11 / 250)
        assert bridge.result().joints == [1, 3]
        assert bytes(good.data) == bridge.stop_data
        vcs.send(protocol.encode_stop(StopFrame(0b1, StopReason.FAULT_BUS, 4, 0)))
        assert bridge.receive(0.0) is None  # the first valid stop counts
        bridge.step()
    assert sim.result.stop_t == pytest.approx(11 / 250)
    assert sim.state is ArmState.DRIVES_OFF


def _sim_bridge(channel: str, *flags: str) -> tuple[int, list[dict]]:
    """``vcs-edge sim-bridge`` of the ns12 config on a virtual ``channel`` at 250 Hz: its exit
    code and the JSON lines it printed."""
    argv = [
        "sim-bridge",
        "--config", str(CONFIGS / "ns12.yaml"),
        "--scenario", SCENARIO,
        "--interface", "virtual",
        "--channel", channel,
        "--rate", "250",
        *flags,
    ]  # fmt: skip
    buffer = io.StringIO()
    with redirect_stdout(buffer):
        code = main(argv)
    lines = [json.loads(line) for line in buffer.getvalue().splitlines() if line.strip()]
    return code, lines


def test_sim_bridge_cli_fast_sends_armed_frames_and_prints_one_json_line() -> None:
    channel = f"bridge-cli-{next(_channels)}"
    with can.Bus(interface="virtual", channel=channel, ignore_config=True) as rx:
        code, lines = _sim_bridge(channel, "--duration", "0.5", "--fast", "--json")
        frames = []
        while (msg := rx.recv(0)) is not None:
            frames.append(msg)
    assert code == 0
    assert lines == [
        {
            "event": "sim",
            "first_contact_t": None,
            "stop_frame_t": None,
            "detection_time_s": None,
            "cycles": 125,
            "frames_sent": 500,
            "armed": True,
            "interrupted": False,
        }
    ]
    assert len(frames) == 500
    ff1 = [m for m in frames if m.arbitration_id == 0x110]
    assert len(ff1) == 125 and all(m.data[7] & 0x40 for m in ff1)  # Armed = bit 62


def test_sim_bridge_cli_realtime_brakes_on_a_stop_frame_from_the_bus() -> None:
    """Real-time pacing: a 'daemon' thread answers with a bad-CRC then a valid stop frame once
    it has seen 0.4 s of cycles; the bridge reports the simulated time it read the stop."""
    channel = f"bridge-cli-{next(_channels)}"
    config = load_config(CONFIGS / "ns12.yaml")
    protocol = config.protocol_frames()
    seen = threading.Event()

    def responder() -> None:
        with can.Bus(interface="virtual", channel=channel, ignore_config=True) as bus:
            frames = 0
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                msg = bus.recv(0.1)
                if msg is None or msg.arbitration_id != 0x100:
                    continue
                frames += 1
                if frames == 100:  # 0.4 s of cycles at 250 Hz
                    good = protocol.encode_stop(StopFrame(0b10, StopReason.COLLISION, 0, 0))
                    bus.send(
                        can.Message(
                            arbitration_id=0x080,
                            is_extended_id=False,
                            data=bytes([good.data[0] ^ 1]) + bytes(good.data[1:]),
                        )
                    )
                    bus.send(good)
                    seen.set()
                    return

    thread = threading.Thread(target=responder, daemon=True)
    thread.start()
    time.sleep(0.05)  # the responder's bus must exist before the first frame
    t0 = time.monotonic()
    code, lines = _sim_bridge(channel, "--duration", "0.8", "--json")
    elapsed = time.monotonic() - t0
    thread.join(5)
    assert code == 0 and seen.is_set()
    (out,) = lines
    assert out["cycles"] == 200 and out["frames_sent"] == 800 and out["armed"] is True
    assert out["stop_frame_t"] is not None and 0.4 <= out["stop_frame_t"] <= 0.5
    assert out["first_contact_t"] is None and out["detection_time_s"] is None
    assert elapsed >= 0.75  # paced: 0.8 s of robot time took about as long
