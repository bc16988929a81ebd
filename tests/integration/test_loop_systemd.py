"""The real receive loop: `vcs-edge run` as a subprocess with a fake NOTIFY_SOCKET (READY,
WATCHDOG, STOPPING on SIGTERM), and DaemonLoop in a thread on the virtual bus (the stop path
through bus.recv, the command client)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import can
import pytest

from vcs_edge.config import load_config
from vcs_edge.daemon import DaemonLoop, Notifier
from vcs_edge.daemon.client import send_command
from vcs_edge.frames import CommandCode, CommandResult, DaemonState

from .conftest import write_config

CLI = [sys.executable, "-c", "import sys; from vcs_edge.cli import main; sys.exit(main())"]


def _recv_until(
    sock: socket.socket, want: str, deadline: float, proc: subprocess.Popen[str] | None = None
) -> list[str]:
    got: list[str] = []
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"daemon exited {proc.returncode}: {proc.stderr.read()}")
        sock.settimeout(min(1.0, max(0.01, deadline - time.monotonic())))
        try:
            data = sock.recv(4096).decode()
        except TimeoutError:
            continue
        got.append(data)
        if want in data:
            return got
    raise AssertionError(f"{want!r} not received; got {got!r}")


def test_run_notifies_systemd_and_stops_cleanly_on_sigterm(tmp_path: Path):
    cfg = write_config(tmp_path)
    name = f"vcs-edge-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)  # abstract socket: NOTIFY_SOCKET=@name
    env = {**os.environ, "NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "300000"}
    env.pop("WATCHDOG_PID", None)
    proc = subprocess.Popen(
        [*CLI, "--log-level", "INFO", "run", "--config", str(cfg)],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60  # generous: the machine is shared
        got = _recv_until(sock, "READY=1", deadline, proc)
        assert any("STATUS=IDLE" in g for g in got)
        _recv_until(sock, "WATCHDOG=1", deadline)  # an idle, unarmed robot is healthy
        _recv_until(sock, "WATCHDOG=1", deadline)
        proc.send_signal(signal.SIGTERM)
        _recv_until(sock, "STOPPING=1", deadline)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        sock.close()
    assert (tmp_path / "state" / "profile-0.json").exists()  # saved on the way out
    assert (tmp_path / "state" / "daemon.json").exists()


def test_run_exit_codes(tmp_path: Path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: {joints: 6}\n")
    r = subprocess.run(
        [*CLI, "run", "--config", str(bad)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 2 and "bad.yaml:1: bus: missing required key" in r.stderr
    cfg = write_config(tmp_path)
    r = subprocess.run(
        [*CLI, "run", "--config", str(cfg), "--interface", "no-such-interface"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    # a misspelt interface is the user's mistake, named like a config key
    assert r.returncode == 2 and "--interface: not a python-can interface" in r.stderr
    r = subprocess.run(
        [*CLI, "run", "--config", str(cfg), "--interface", "socketcan", "--channel", "nosuch0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    # no such CAN device (or no CAN support in this kernel): the environment, one line
    assert r.returncode == 3 and "cannot open bus socketcan:nosuch0" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_notifier_without_socket_is_a_no_op(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    n = Notifier()
    assert not n.enabled and not n.ready() and not n.watchdog()


class _Controller(threading.Thread):
    """Sends 1 kHz cycles in real time on the virtual bus until told to stop."""

    def __init__(self, bus: can.BusABC, codec, collide_at: float | None = None) -> None:
        super().__init__(daemon=True)
        self.bus, self.codec, self.collide_at = bus, codec, collide_at
        self.halt = threading.Event()
        self.collision_sent_at: float | None = None

    def run(self) -> None:
        k = 0
        t0 = time.monotonic()
        while not self.halt.is_set():
            k += 1
            now = time.monotonic() - t0
            meas = [0.5] * 6
            if self.collide_at is not None and now >= self.collide_at:
                meas[0] = 6.0
                self.collision_sent_at = self.collision_sent_at or now
            for m in self.codec.encode_cycle(meas, [0.5] * 6, counter=k, t=time.time()):
                self.bus.send(m)
            time.sleep(0.001)


@pytest.fixture
def loop_rig(tmp_path: Path):
    # Real-time threads on a shared machine: a generous input timeout, so that a scheduling
    # stall of the controller thread is not an input-loss fault here (tested elsewhere).
    config = load_config(write_config(tmp_path, timeout=2.0))
    loop = DaemonLoop(config)
    thread = threading.Thread(target=loop.run, daemon=True)
    plc = can.Bus(interface="virtual", channel=config.bus.channel, ignore_config=True)
    yield config, loop, thread, plc
    loop.request_stop()
    thread.join(30)
    plc.shutdown()


def test_loop_sends_stop_on_collision_and_stops_on_request(loop_rig):
    config, loop, thread, plc = loop_rig
    thread.start()
    ctl = _Controller(plc, config.codec(), collide_at=1.0)
    ctl.start()
    stop = None
    deadline = time.monotonic() + 30
    while stop is None and time.monotonic() < deadline:
        msg = plc.recv(0.1)
        if msg is not None and msg.arbitration_id == 0x080:
            stop = msg
    ctl.halt.set()
    ctl.join()
    assert stop is not None and stop.data[2] == 0x01 and stop.data[4] == 1  # joint 1, COLLISION
    # The stop frame leaves before the state is updated (stop first): wait for the loop thread.
    deadline = time.monotonic() + 10
    while loop.daemon.state is not DaemonState.COLLISION and time.monotonic() < deadline:
        time.sleep(0.01)
    assert loop.daemon.state is DaemonState.COLLISION
    loop.request_stop()
    thread.join(30)
    assert not thread.is_alive()


def test_command_client_reads_counter_from_status(loop_rig):
    config, _loop, thread, plc = loop_rig
    thread.start()
    protocol = config.protocol_frames()
    first = send_command(plc, protocol, CommandCode.MUTE, timeout=10)
    assert first.result is CommandResult.ACCEPTED
    again = send_command(plc, protocol, CommandCode.MUTE, timeout=10)
    assert again.result is CommandResult.REFUSED and again.counter == (first.counter + 1) % 16
    assert again.status is not None and again.status.state is DaemonState.MUTED
    done = send_command(plc, protocol, CommandCode.UNMUTE, timeout=10)
    assert done.result is CommandResult.ACCEPTED


def test_the_daemon_starts_without_numpy_unless_it_serves_metrics() -> None:
    """numpy is a third of the daemon's import time (the CPU a restart spends before the bus is
    open): only the metrics endpoint's histograms and the event writer need it, and they import
    it when they first run."""
    code = (
        "import sys, vcs_edge.cli.run, vcs_edge.daemon.loop, vcs_edge.daemon.lockstep\n"
        "print('numpy' in sys.modules)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"
