"""A virtual-bus rig: the daemon core on one python-can virtual bus, a 'controller' on another
bus of the same channel. Time is simulated (``rig.now``), frames carry it as timestamps."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import pytest

from vcs_edge.config import RobotConfig, load_config
from vcs_edge.daemon import Daemon
from vcs_edge.daemon.lockstep import LockStep

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
_channels = itertools.count()

BASE_YAML = """\
robot: {{name: rig, joints: 6, mode: {mode}}}
bus: {{interface: virtual, channel: {channel}}}
dbc: {dbc}
signals: {{layout: default}}
protocol:
  stop: {{repeats: 3, interval_s: 0.002}}
  status: {{rate_hz: 20}}
detector:
  learning_time_s: 1.0
supervision:
  input_timeout_s: {timeout}
  mute_max_s: 2.0
{extra}
state: {{dir: {state}, save_interval_s: 60}}
events: {{dir: {events}, pre_s: 0.2, post_s: 0.1, max_mb: 10}}
"""


def write_config(
    tmp_path: Path,
    *,
    mode: str = "protect",
    extra: str = "",
    channel: str | None = None,
    timeout: float = 0.05,
) -> Path:
    path = tmp_path / "rig.yaml"
    path.write_text(
        BASE_YAML.format(
            mode=mode,
            timeout=timeout,
            channel=channel or f"vcs-test-{next(_channels)}",
            dbc=CONFIGS / "vcs_edge.dbc",
            extra=extra,
            state=tmp_path / "state",
            events=tmp_path / "events",
        )
    )
    return path


class Rig:
    """The lock-step rig with a scripted controller: ``cycle`` sends one control cycle's
    frames at rig time ``now`` and pumps the daemon."""

    def __init__(self, config: RobotConfig) -> None:
        self.config = config
        self.lockstep = LockStep(config)
        self.plc = self.lockstep.controller
        self.codec = config.codec()
        self.protocol = self.lockstep.protocol
        self.now = 0.0
        # The controller PC's stamp of a frame sent at rig time ``now`` (a clock fault: change
        # it; the daemon's own clock stays ``now``).
        self.stamp: Any = lambda now: now
        self.k = 0
        self.cmd_counter = 0
        self.lockstep.start(self.now)

    @property
    def daemon(self) -> Daemon:
        return self.lockstep.daemon

    def restart_daemon(self, between: Callable[[], object] | None = None) -> Daemon:
        """Shut the daemon down and start a new one on the same state dir; ``between`` runs
        in the pause (a test tampers with the files there)."""
        return self.lockstep.restart_daemon(self.now, between)

    def pump(self) -> None:
        self.lockstep.pump(self.now)

    def cycle(
        self,
        measured: Any = 0.5,
        ff: Any = 0.5,
        *,
        armed: bool = True,
        cycle_start: bool = False,
        dt: float = 0.001,
    ) -> None:
        n = self.config.n_joints
        meas = [measured] * n if isinstance(measured, float) else list(measured)
        ffs = [ff] * n if isinstance(ff, float) else list(ff)
        self.now += dt
        self.k += 1
        for msg in self.codec.encode_cycle(
            meas, ffs, counter=self.k, armed=armed, cycle_start=cycle_start, t=self.stamp(self.now)
        ):
            self.plc.send(msg)
        self.pump()

    def run(self, seconds: float, **kw: Any) -> None:
        for _ in range(round(seconds / 0.001)):
            self.cycle(**kw)

    def idle(self, seconds: float) -> None:
        """Time passes without frames."""
        end = self.now + seconds
        while self.now < end - 1e-12:
            self.now = min(end, self.now + 0.001)
            self.pump()

    def collide(self, joint: int = 2, amps: float = 6.0, seconds: float = 0.1) -> None:
        meas = [0.5] * self.config.n_joints
        meas[joint - 1] = amps
        self.run(seconds, measured=meas)

    def command(self, msg: can.Message) -> None:
        self.plc.send(msg)
        self.pump()

    def send_command(self, code: Any, argument: int = 0, counter: int | None = None) -> None:
        from vcs_edge.frames import Command

        if counter is None:
            self.cmd_counter = (self.cmd_counter + 1) % 16
            counter = self.cmd_counter
        self.command(self.protocol.encode_command(Command(code, argument, counter)))

    def received(self) -> list[can.Message]:
        out = []
        while (msg := self.plc.recv(0)) is not None:
            out.append(msg)
        return out

    def stops(self, msgs: list[can.Message] | None = None) -> list[can.Message]:
        msgs = self.received() if msgs is None else msgs
        return [m for m in msgs if m.arbitration_id == self.protocol.stop.frame_id]

    def statuses(self, msgs: list[can.Message]) -> list[Any]:
        return [
            self.protocol.decode_status(m)
            for m in msgs
            if m.arbitration_id == self.protocol.status.frame_id
        ]

    def close(self) -> None:
        self.daemon.worker.close()
        self.lockstep.close()


@pytest.fixture
def make_rig(tmp_path: Path):
    rigs: list[Rig] = []

    def make(**kw: Any) -> Rig:
        rig = Rig(load_config(write_config(tmp_path, **kw)))
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()


@pytest.fixture
def rig(make_rig):
    return make_rig()
