"""Fixtures of the hardware-in-the-loop (HIL) suite: a real SocketCAN interface.

The HIL tests need a SocketCAN interface: ``vcan0`` (created here when missing and
permitted), or the one named by ``VCS_EDGE_HIL_IFACE`` (e.g. a real ``can0`` with a
second node on the bus). Where the kernel has no SocketCAN (the CI machines), run the
suite with ``tests/hil/run``, which boots a QEMU guest that has it; plain ``pytest``
then skips these tests with a reason that says so.

Inside the harness (``VCS_EDGE_HIL_REQUIRE=1``, set by tests/hil/run) a missing
interface is an error, not a skip, so a broken guest can never pass as "all skipped".
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

HARNESS = "tests/hil/run"
CAN_UTILS = ("cansend", "candump", "cangen", "canplayer")


def _require() -> bool:
    return os.environ.get("VCS_EDGE_HIL_REQUIRE") == "1"


def _unavailable(reason: str) -> None:
    """Skip (plain pytest) or fail (inside tests/hil/run) with ``reason``."""
    if _require():
        pytest.fail(f"HIL environment broken: {reason}", pytrace=False)
    pytest.skip(f"{reason} — run the HIL suite with {HARNESS}")


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)


def _link(iface: str) -> dict[str, Any] | None:
    """``ip -details -json link show dev IFACE`` as a dict, or None if absent."""
    r = _ip("-details", "-json", "link", "show", "dev", iface)
    if r.returncode != 0:
        return None
    data = json.loads(r.stdout)
    return data[0] if data else None


def link_is_up(iface: str) -> bool:
    info = _link(iface)
    return bool(info) and "UP" in info.get("flags", [])


@dataclass
class CanIface:
    """The SocketCAN interface under test."""

    name: str
    kind: str  # "vcan" or the driver kind of real hardware ("can")
    created: bool = False  # created by this session (deleted again at the end)
    admin: bool = False  # this process may change the link (CAP_NET_ADMIN)

    @property
    def is_virtual(self) -> bool:
        return self.kind == "vcan"

    def set_link(self, state: str) -> None:
        """``ip link set dev IFACE up|down``; raises with ip's message on failure."""
        r = _ip("link", "set", "dev", self.name, state)
        if r.returncode != 0:
            raise RuntimeError(f"ip link set dev {self.name} {state}: {r.stderr.strip()}")


def _probe_iface() -> CanIface:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError) as exc:
        _unavailable(f"no SocketCAN in this kernel (socket(AF_CAN): {exc})")
    if shutil.which("ip") is None:
        _unavailable("the 'ip' command (iproute2) is missing")
    missing = [t for t in CAN_UTILS if shutil.which(t) is None]
    if missing:
        _unavailable(f"can-utils missing ({', '.join(missing)}): apt-get install can-utils")

    name = os.environ.get("VCS_EDGE_HIL_IFACE", "vcan0")
    admin = os.geteuid() == 0
    created = False
    info = _link(name)
    if info is None:
        if not name.startswith("vcan"):
            _unavailable(f"interface {name} (VCS_EDGE_HIL_IFACE) does not exist")
        r = _ip("link", "add", "dev", name, "type", "vcan")
        if r.returncode != 0:
            _unavailable(
                f"no interface {name}, and 'ip link add dev {name} type vcan' failed "
                f"({r.stderr.strip()}); create it with 'sudo ip link add dev {name} type vcan "
                f"&& sudo ip link set up {name}'"
            )
        created = True
        info = _link(name)
        assert info is not None
    if info.get("link_type") != "can":
        _unavailable(f"interface {name} is not a CAN interface (link_type {info.get('link_type')})")
    if "UP" not in info.get("flags", []):
        r = _ip("link", "set", "dev", name, "up")
        if r.returncode != 0:
            _unavailable(
                f"interface {name} is down and 'ip link set up' failed: {r.stderr.strip()}"
            )
    kind = info.get("linkinfo", {}).get("info_kind", "can")
    return CanIface(name=name, kind=kind, created=created, admin=admin)


@pytest.fixture(scope="session")
def can_iface() -> Iterator[CanIface]:
    """The SocketCAN interface of the HIL suite, up (skips/fails when unavailable)."""
    iface = _probe_iface()
    yield iface
    if iface.created:
        _ip("link", "del", "dev", iface.name)
    elif not link_is_up(iface.name):
        _ip("link", "set", "dev", iface.name, "up")


@pytest.fixture(autouse=True)
def _hil_interface(can_iface: CanIface) -> CanIface:
    """Every test under tests/hil needs the interface, so each skips without it."""
    return can_iface


@pytest.fixture
def link_admin(can_iface: CanIface) -> Iterator[CanIface]:
    """The interface, for tests that take it down/up; restores it to up afterwards."""
    if not can_iface.admin:
        if os.environ.get("VCS_EDGE_HIL_GUEST") == "1":
            pytest.fail("link control needs root, which the guest has")
        pytest.skip(f"changing {can_iface.name}'s link state needs root (CAP_NET_ADMIN)")
    yield can_iface
    if not link_is_up(can_iface.name):
        can_iface.set_link("up")


@pytest.fixture
def open_bus(can_iface: CanIface) -> Iterator[Callable[..., Any]]:
    """Factory: ``open_bus(**kwargs)`` → a python-can socketcan bus on the interface,
    shut down at teardown."""
    import can

    buses: list[can.BusABC] = []

    def factory(**kwargs: Any) -> can.BusABC:
        bus = can.Bus(interface="socketcan", channel=can_iface.name, **kwargs)
        buses.append(bus)
        return bus

    yield factory
    for bus in buses:
        bus.shutdown()


# ---------------------------------------------------------------- measurements


@dataclass
class HilReport:
    """Numbers measured by the HIL tests, printed at the end of the run."""

    lines: list[str] = field(default_factory=list)
    values: dict[str, float] = field(default_factory=dict)

    def add(self, key: str, value: float, text: str) -> None:
        self.values[key] = value
        self.lines.append(text)


_REPORT = HilReport()


@pytest.fixture(scope="session")
def hil_report() -> HilReport:
    return _REPORT


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if _REPORT.lines:
        terminalreporter.section("HIL measurements")
        for line in _REPORT.lines:
            terminalreporter.write_line(line)


@dataclass(frozen=True)
class EchoRate:
    """can-utils throughput through the interface: cangen -g 0 → candump."""

    sent: int
    received: int
    seconds: float  # cangen's run time, process start-up included
    span: float  # kernel timestamps: first to last frame candump received

    @property
    def tx_rate(self) -> float:
        return self.sent / self.seconds

    @property
    def echo_rate(self) -> float:
        """Frames per second a can-utils reader got back during the flood."""
        return self.received / self.span


FLOOD_ID = 0x5F0


def measure_echo_rate(iface: str, frames: int, workdir: Path) -> EchoRate:
    """Flood ``frames`` frames with ``cangen -g 0`` and count what ``candump`` got."""
    log = workdir / "echo-candump.log"
    sync = f"{FLOOD_ID:03X}#"  # empty frames: readiness probes, not counted
    with log.open("w") as out:
        dump = subprocess.Popen(["candump", "-L", f"{iface},{FLOOD_ID:03X}:7FF"], stdout=out)
        try:
            deadline = time.monotonic() + 30
            while log.stat().st_size == 0:  # candump -L flushes every line
                assert time.monotonic() < deadline, "candump never logged a sync frame"
                subprocess.run(["cansend", iface, sync], check=True, timeout=30)
                time.sleep(0.05)
            t0 = time.monotonic()
            cmd = ["cangen", iface, "-g", "0", "-n", str(frames), "-I", f"{FLOOD_ID:03X}"]
            cmd += ["-L", "8", "-D", "i", "-p", "100"]
            subprocess.run(cmd, check=True, timeout=300)
            seconds = time.monotonic() - t0
            size = -1
            while size != log.stat().st_size:  # until candump has written the backlog
                size = log.stat().st_size
                time.sleep(0.5)
        finally:
            dump.send_signal(signal.SIGINT)
            try:
                dump.wait(timeout=10)
            except subprocess.TimeoutExpired:
                dump.kill()
                dump.wait()
    stamps = [
        float(line.split()[0].strip("()"))
        for line in log.read_text().splitlines()
        if line.strip() and not line.endswith(sync)
    ]
    span = max(stamps[-1] - stamps[0], 1e-6) if stamps else seconds
    return EchoRate(sent=frames, received=len(stamps), seconds=seconds, span=span)


@pytest.fixture(scope="session")
def can_echo_rate(
    can_iface: CanIface, tmp_path_factory: pytest.TempPathFactory, hil_report: HilReport
) -> EchoRate:
    """The can-utils echo rate of the interface, measured once per session, so that
    tests can load the bus at a fraction of it (``0.01 * rate.echo_rate``)."""
    frames = int(os.environ.get("VCS_EDGE_HIL_FLOOD_N", "20000"))
    rate = measure_echo_rate(can_iface.name, frames, tmp_path_factory.mktemp("echo"))
    hil_report.add(
        "echo_rate",
        rate.echo_rate,
        f"can-utils echo on {can_iface.name}: cangen -g 0 sent {rate.sent} frames in "
        f"{rate.seconds:.2f} s ({rate.tx_rate:.0f} frames/s); candump got "
        f"{rate.received} in {rate.span:.2f} s ({rate.echo_rate:.0f} frames/s)",
    )
    return rate


# ---------------------------------------------------------------- the daemon tests


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "timeout_s(seconds): host-side time limit of a daemon HIL test (rig fixture)"
    )


def _long_selected(config: pytest.Config) -> bool:
    return os.environ.get("VCS_EDGE_HIL_LONG") == "1" or "long" in (config.option.markexpr or "")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """``@pytest.mark.long`` variants are not run by ``tests/hil/run`` (CI) unless asked for:
    ``VCS_EDGE_HIL_LONG=1 tests/hil/run`` or ``tests/hil/run -m long``. They are deselected,
    not skipped, so that the CI summary shows every HIL test it selected as passed."""
    if _long_selected(config):
        return
    here = Path(__file__).parent
    keep: list[pytest.Item] = []
    dropped: list[pytest.Item] = []
    for item in items:
        is_long = item.get_closest_marker("long") is not None and item.path.is_relative_to(here)
        (dropped if is_long else keep).append(item)
    if dropped:
        config.hook.pytest_deselected(items=dropped)
        items[:] = keep


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: Any) -> Any:
    report = yield
    if report.when == "call":
        item.stash[_FAILED] = report.failed
    return report


_FAILED = pytest.StashKey[bool]()


@pytest.fixture
def rig(can_iface: CanIface, tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Any]:
    """The daemon HIL rig of one test (tests/hil/daemon_rig.py): robot configs, the daemon
    process, the robot (frame player or simulator bridge), can-utils observers, larger socket
    receive buffers in the guest, and a host-side time limit. Everything it started is stopped
    at teardown; on failure the daemon logs are printed."""
    from .daemon_rig import Rig

    marker = request.node.get_closest_marker("timeout_s")
    limit = float(marker.args[0]) if marker else 180.0
    with Rig(can_iface, tmp_path, limit=limit) as the_rig:
        yield the_rig
        if request.node.stash.get(_FAILED, False):
            the_rig.dump_logs()
