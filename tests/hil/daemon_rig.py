"""The rig of the daemon HIL tests (tests/hil/test_daemon_*.py; the ``rig`` fixture).

Every test runs the real daemon, ``vcs-edge run``, as a separate process on the SocketCAN
interface under test, with a robot config of its own (``tests/hil/configs/hil-ns12.yaml`` plus
the test's changes). The robot is another process: ``canplayer`` playing a candump log that
:meth:`Rig.player_log` encodes from a simulated run (the *frame player*), or the simulator bridge
``vcs-edge sim-bridge`` where the robot must brake on the stop frame. The can-utils are the
independent observers (``candump``) and injectors (``cansend``, ``cangen``). The daemon's frames
are checked with :mod:`vcs_edge.frames` (the protocol's E2E decode: CRC and counter), the
contract that a controller or a PLC implements too.

**Time.** The guest of tests/hil/run emulates the CPU (TCG): Python runs 10-40x slower than on
the host, depending on the host's load, so no test judges a wall-clock duration. Timings are
taken in *robot time*, the robot's control cycles: :class:`Observer` unwraps the 6-bit cycle
counter of the frames it saw, and the daemon's event files give the timestamp of the sample that
tripped. Where a wall-clock figure is the point (latency), it is a ratio against a baseline
measured in the same guest. Waits poll a condition with generous limits, and each test has a
host-side limit (``@pytest.mark.timeout_s(N)``, default 180 s) after which it fails instead of
hanging.

**Rate.** The robot runs at 100 Hz, the real cobot's rate (docs/detector.md): the emulated
daemon used 3.4–10.5 ms of guest CPU per cycle on the hosts measured (docs/testing.md), which a
250 Hz robot (4 ms) outran on a slow host, so that the daemon fell seconds behind the robot.

**Receive buffers.** At 100 Hz the robot sends 400 frames/s. When the host is busy an emulated
daemon can still fall behind for seconds; with the kernel's default receive buffer (278 frames)
it would then lose frames, which is the emulator's limit, not
the daemon's. The rig raises ``net.core.rmem_default`` for the sockets opened during a daemon
test (the daemon's, and the observers'), and restores it after. A backlog delays the stop frame
on the wall clock; it does not change what the daemon detects, nor when in robot time, because
pairing and detection run on the frames' kernel timestamps.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import gzip
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import can
import yaml

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
CONFIGS = HERE / "configs"
BASE_CONFIG = CONFIGS / "hil-ns12.yaml"
DBC = REPO / "configs" / "vcs_edge.dbc"
#: the venv that runs pytest has the ``vcs-edge`` entry point next to its python
VCS_EDGE = str(Path(sys.executable).with_name("vcs-edge"))

#: robot control rate of the HIL runs: 100 Hz in CI (guest time; the committed robot runs are
#: simulated at 100 Hz); the long variants use 1 kHz
ROBOT_HZ = 100
LONG_ROBOT_HZ = 1000

# frame IDs of the default protocol (configs/vcs_edge.dbc; docs/protocol.md)
STOP_ID, COMMAND_ID, STATUS_ID, COUNTERS_ID = 0x080, 0x0A0, 0x1A0, 0x1A1
MEAS_IDS, FF_IDS = (0x100, 0x101), (0x110, 0x111)
CURRENT_IDS = (*MEAS_IDS, *FF_IDS)
PROTOCOL_IDS = (STOP_ID, COMMAND_ID, STATUS_ID, COUNTERS_ID)
CLOCK_ID = 0x110  # VCS_FfCurrent1: cycle counter, Armed, CycleStart: the robot's clock
SYNC_ID = 0x7D0  # observer readiness probes (in no filter of the daemon)
LOG_IFACE = "vcan0"  # the interface name in player logs (canplayer maps it to the one under test)

#: rmem_default for the sockets of a daemon test (see the module docstring)
RCVBUF_BYTES = 32 << 20


# ----------------------------------------------------------------------------- waiting


class HostTimeout(AssertionError):
    """The host-side limit of a test was hit (the daemon or a tool hung, or the guest is far
    slower than it should be)."""


def wait_until(pred: Callable[[], Any], timeout: float, what: str, *, poll: float = 0.05) -> Any:
    """Poll ``pred`` until it returns something truthy (returned) or ``timeout`` passes."""
    end = time.monotonic() + timeout
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(poll)


# ----------------------------------------------------------------------------- configs


def _merge(base: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def write_config(
    directory: Path,
    iface: str,
    changes: dict[str, Any] | None = None,
    *,
    name: str = "robot.yaml",
    robot_hz: float = ROBOT_HZ,
) -> Path:
    """The HIL robot config of one test: ``hil-ns12.yaml`` with the interface, the state and
    event directories under ``directory``, and ``changes`` merged in (nested dicts). The
    pairing limits that depend on the control period follow ``robot_hz``."""
    doc = yaml.safe_load(BASE_CONFIG.read_text())
    doc["dbc"] = str(DBC)
    doc["bus"]["channel"] = iface
    doc["state"]["dir"] = str(directory / "state")
    doc["events"]["dir"] = str(directory / "events")
    period = 1.0 / robot_hz
    # 3 periods to complete a cycle; forget the counter history long before it can alias
    doc["pairing"]["max_age_s"] = max(3 * period, 0.005)
    doc["pairing"]["resync_gap_s"] = min(0.1, 24 * period)
    doc = _merge(doc, changes or {})
    path = directory / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def load_config(path: Path) -> Any:
    from vcs_edge.config import load_config as load

    return load(path)


# ----------------------------------------------------------------------------- frames


@dataclass(frozen=True, slots=True)
class Frame:
    """One frame as a can-utils observer logged it (kernel receive timestamp, µs)."""

    ts: float
    ident: int
    data: bytes
    extended: bool = False
    remote: bool = False

    @classmethod
    def parse(cls, line: str) -> Frame:
        """``(1700000000.123456) vcan0 123#DEADBEEF`` (candump -L and -l)."""
        stamp, _iface, text = line.split()
        ident, _, payload = text.partition("#")
        extended = len(ident) == 8
        if payload.startswith("R"):
            return cls(float(stamp[1:-1]), int(ident, 16), b"", extended, True)
        return cls(float(stamp[1:-1]), int(ident, 16), bytes.fromhex(payload), extended)

    def message(self) -> can.Message:
        return can.Message(
            timestamp=self.ts,
            arbitration_id=self.ident,
            is_extended_id=self.extended,
            is_remote_frame=self.remote,
            data=None if self.remote else self.data,
            dlc=0 if self.remote else len(self.data),
        )

    @property
    def cycle_counter(self) -> int:
        """The 6-bit CycleCounter of a current frame (bits 56..61, docs/protocol.md)."""
        return self.data[7] & 0x3F


def cansend_text(msg: can.Message) -> str:
    """A python-can message in cansend's ``ID#HEX`` notation."""
    head = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    return f"{head}#{bytes(msg.data).hex().upper()}"


def read_log(path: Path) -> list[Frame]:
    """The frames of a candump ``-l`` log."""
    return [Frame.parse(line) for line in path.read_text().splitlines() if line.startswith("(")]


def unwrap_cycles(frames: Iterable[Frame], ident: int = CLOCK_ID) -> list[tuple[Frame, int]]:
    """The frames with ID ``ident`` and their cycle index (the unwrapped 6-bit counter; 0 =
    the first one)."""
    out: list[tuple[Frame, int]] = []
    last: int | None = None
    cycle = -1
    for f in frames:
        if f.ident != ident or f.extended or len(f.data) != 8:
            continue
        c = f.cycle_counter
        step = 1 if last is None else (c - last) % 64
        if step == 0:
            continue  # a repeated counter is not a new cycle
        cycle += step
        last = c
        out.append((f, cycle))
    return out


# ----------------------------------------------------------------------------- robot runs


@dataclass
class RobotRun:
    """A simulated run of the robot, one row per control cycle (``vcs-edge simulate`` CSV)."""

    name: str
    rate_hz: float
    measured: list[tuple[float, ...]]
    feedforward: list[tuple[float, ...]]
    cycle_start: list[bool]
    contact: list[bool]

    @property
    def cycles(self) -> int:
        return len(self.measured)

    @property
    def first_contact(self) -> int | None:
        """The row of the first ground-truth contact."""
        return next((k for k, c in enumerate(self.contact) if c), None)

    def rows(self, start: int = 0, stop: int | None = None) -> RobotRun:
        return RobotRun(
            f"{self.name}[{start}:{stop if stop is not None else ''}]",
            self.rate_hz,
            self.measured[start:stop],
            self.feedforward[start:stop],
            self.cycle_start[start:stop],
            self.contact[start:stop],
        )

    def at_rate(self, rate_hz: float) -> RobotRun:
        """The same rows as a robot of another control rate (frames only; the motion is the
        original's, stretched or compressed in time)."""
        return RobotRun(
            self.name, rate_hz, self.measured, self.feedforward, self.cycle_start, self.contact
        )


@functools.cache
def read_run(path: Path) -> RobotRun:
    opener: Any = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", newline="") as f:
        reader = csv.DictReader(f)
        cols = reader.fieldnames or []
        n = sum(1 for c in cols if c.startswith("i_"))
        mcols = [f"i_{j}" for j in range(1, n + 1)]
        fcols = [f"idm_{j}" for j in range(1, n + 1)]
        t: list[float] = []
        meas, ff, start, contact = [], [], [], []
        for row in reader:
            t.append(float(row["t"]))
            meas.append(tuple(float(row[c]) for c in mcols))
            ff.append(tuple(float(row[c]) for c in fcols))
            start.append(row.get("cycle_start", "0") == "1")
            contact.append(row.get("contact", "0") == "1")
    rate = round(1.0 / (t[1] - t[0]))
    return RobotRun(path.name.split(".")[0], rate, meas, ff, start, contact)


#: The robot runs of the suite, simulated once (``python -m tests.hil.daemon_rig`` regenerates
#: them): simulating in the guest would cost ~7 s of emulated CPU per second of robot time.
#: ``left-right``: the README's run (paper-left-right-eos) at 100 Hz: three collision-free 3 s
#: work cycles, then a 15 kg cardboard box at 9.9 s.
#: ``ramp``: force-ramp (200 N/s on the TCP) from cycle 1 (contact at 3.9 s), 100 Hz, 6 s.
RUNS: dict[str, tuple[Path, list[str]]] = {
    "left-right": (
        CONFIGS / "left-right-eos-100hz.csv.gz",
        ["--scenario", "paper-left-right-eos", "--rate", str(ROBOT_HZ), "--duration", "15"],
    ),
    "ramp": (
        CONFIGS / "force-ramp-c1-100hz.csv.gz",
        [
            "--scenario",
            "force-ramp",
            "--rate",
            str(ROBOT_HZ),
            "--set",
            "collision_cycle=1",
            "--duration",
            "6",
        ],
    ),
}


def robot_run(name: str) -> RobotRun:
    return read_run(RUNS[name][0])


def box_run() -> RobotRun:
    """The box collision, from the start of work cycle 2 (6 s) to 1 s after the contact:
    contact 3.9 s after arming, detected in the same cycle as from a cold start of the full
    run (checked offline)."""
    run = robot_run("left-right")
    rate = round(run.rate_hz)
    cycle, contact = 3 * rate, round(3.9 * rate)
    return run.rows(2 * cycle, 2 * cycle + contact + rate)


#: A loop of the robot's frames must be a multiple of the cycle counter's modulus (64) so that
#: ``canplayer -l N`` repeats it with a continuous counter.
COUNTER_MODULUS = 64


def _loopable(run: RobotRun) -> RobotRun:
    return run.rows(0, run.cycles // COUNTER_MODULUS * COUNTER_MODULUS)


def cyclic_run() -> RobotRun:
    """Three collision-free work cycles of the left-right run, cut to 896 cycles (8.96 s, the
    last 40 ms of the final dwell dropped): ``canplayer -l N`` loops it with a continuous
    cycle counter, the arm at rest at its start pose at each loop (no trip at the seam, with
    or without learned sensitivity: checked offline)."""
    run = robot_run("left-right")
    return _loopable(run.rows(0, 3 * 3 * round(run.rate_hz)))


def simulated_run(name: str, args: Sequence[str]) -> RobotRun:
    """A run simulated on demand (the long variants' 1 kHz runs), cached under
    ``tests/hil/.cache/robot/`` (git-ignored): expensive in the guest, once per cache."""
    cache = HERE / ".cache" / "robot"
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"{name}.csv"
    if not path.exists():
        tmp = path.with_suffix(".part")
        subprocess.run([VCS_EDGE, "simulate", *args, "--out", str(tmp)], check=True, timeout=7200)
        tmp.rename(path)
    return read_run(path)


def cyclic_run_1khz() -> RobotRun:
    """Three collision-free work cycles at 1 kHz (the long variants)."""
    return simulated_run(
        "left-right-nocollision-1khz-9s",
        [
            "--scenario",
            "paper-left-right-eos",
            "--no-collision",
            "--rate",
            "1000",
            "--duration",
            "9",
        ],
    )


def regenerate() -> None:
    """Re-simulate the committed robot runs (host; needs the ``sim`` extra)."""
    for name, (path, args) in RUNS.items():
        if not args:
            continue
        tmp = path.with_suffix("")
        subprocess.run([VCS_EDGE, "simulate", *args, "--out", str(tmp)], check=True)
        keep = 15  # t, i_1..6, idm_1..6, cycle_start, contact
        lines = tmp.read_text().splitlines()
        text = "".join(",".join(line.split(",")[:keep]) + "\n" for line in lines)
        with path.open("wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as out:
            out.write(text.encode())
        tmp.unlink()
        print(f"{name}: {path} ({len(lines) - 1} rows)")


# ----------------------------------------------------------------------------- frame player


@dataclass
class PlayerLog:
    """A candump log for canplayer: the robot's frames (4 per cycle, slot order), cycle
    counter 0, 1, ... (mod 64) over the whole log."""

    path: Path
    rate_hz: float
    armed_from: int  # first armed cycle
    armed_to: int  # first unarmed cycle after the last loop
    cycles: int
    run: RobotRun
    loops: int
    gap: int  # unarmed cycles between loops

    def log_cycle(self, row: int, loop: int = 0) -> int:
        """The log cycle of the run's ``row`` in loop ``loop``."""
        return self.armed_from + loop * (self.run.cycles + self.gap) + row

    def contact(self, loop: int = 0) -> int | None:
        """The log cycle of the run's first contact in loop ``loop``."""
        first = self.run.first_contact
        return None if first is None else self.log_cycle(first, loop)

    @property
    def contact_cycle(self) -> int | None:
        return self.contact(0)


_ENCODED: dict[tuple[str, int, bool], list[list[tuple[int, bytearray]]]] = {}


def _encode_rows(codec: Any, run: RobotRun, armed: bool) -> list[list[tuple[int, bytearray]]]:
    """The frames of every row (counter 0), encoded once per run by the config's codec."""
    key = (run.name, run.cycles, armed)  # one DBC (configs/vcs_edge.dbc) for every test
    if key not in _ENCODED:
        rows = []
        for meas, ff, start in zip(run.measured, run.feedforward, run.cycle_start, strict=True):
            msgs = codec.encode_cycle(meas, ff, counter=0, armed=armed, cycle_start=start)
            rows.append([(m.arbitration_id, bytearray(m.data)) for m in msgs])
        _ENCODED[key] = rows
    return _ENCODED[key]


def _check_counter_patch(codec: Any, run: RobotRun) -> None:
    """The player sets the cycle counter by patching bits 56..61 of each frame (byte 7, the
    default DBC's CycleCounter) and sealing it again (the E2E CRC, ``Codec.seal``); prove that
    on a few cycles against the codec itself."""
    base = _encode_rows(codec, run, True)
    for row, counter in ((0, 1), (min(1, run.cycles - 1), 63), (run.cycles - 1, 42)):
        want = codec.encode_cycle(
            run.measured[row],
            run.feedforward[row],
            counter=counter,
            armed=True,
            cycle_start=run.cycle_start[row],
        )
        got = [bytes(_patched(codec, ident, d, counter)) for ident, d in base[row]]
        assert got == [bytes(m.data) for m in want], "the player's counter patch is wrong"


def _patched(codec: Any, ident: int, data: bytearray, counter: int) -> bytearray:
    """``data`` with the cycle counter ``counter`` (bits 56..61) and its CRC sealed again."""
    out = bytearray(data)
    out[7] = (data[7] & 0xC0) | counter
    codec.seal(ident, out)
    return out


def write_player_log(
    path: Path,
    codec: Any,
    run: RobotRun,
    *,
    unarmed_before: int = 0,
    unarmed_after: int = 25,
    loops: int = 1,
    unarmed_between: int = 0,
    armed_cycles: int | None = None,
    extra: Callable[[int], Iterable[str]] | None = None,
) -> PlayerLog:
    """Encode ``run`` (``loops`` times in a row) as the robot's frames into a candump ``-l``
    log that ``canplayer -I`` plays with its gaps: one cycle per control period, the frames of
    a cycle 1 µs apart. ``unarmed_before``/``unarmed_after`` cycles repeat the first/last row
    with Armed = 0 (drives off): the robot is switched off at the end, so the daemon goes IDLE
    instead of reporting an input loss; ``unarmed_between`` such cycles separate the loops.
    ``armed_cycles`` cuts the armed part (all loops) to that many cycles.
    ``extra(cycle)`` may add frames (cansend notation) after a cycle's frames."""
    _check_counter_patch(codec, run)
    armed_rows = _encode_rows(codec, run, True)
    unarmed_rows = _encode_rows(codec, run, False)
    plan: list[list[tuple[int, bytearray]]] = [unarmed_rows[0]] * unarmed_before
    for loop in range(loops):
        if loop:
            plan += [unarmed_rows[-1]] * unarmed_between
        plan += armed_rows
    if armed_cycles is not None:
        assert unarmed_between == 0 and armed_cycles <= len(plan) - unarmed_before
        plan = plan[: unarmed_before + armed_cycles]
    plan += [unarmed_rows[-1]] * unarmed_after
    period = 1.0 / run.rate_hz
    t0 = 1_700_000_000.0
    out: list[str] = []
    for k, frames in enumerate(plan):
        t = t0 + k * period
        c = k & 0x3F
        for i, (ident, data) in enumerate(frames):
            payload = _patched(codec, ident, data, c).hex().upper()
            out.append(f"({t + i * 1e-6:.6f}) {LOG_IFACE} {ident:03X}#{payload}")
        if extra is not None:
            for j, text in enumerate(extra(k)):
                out.append(f"({t + (10 + j) * 1e-6:.6f}) {LOG_IFACE} {text}")
    path.write_text("\n".join(out) + "\n")
    armed_to = len(plan) - unarmed_after
    return PlayerLog(
        path, run.rate_hz, unarmed_before, armed_to, len(plan), run, loops, unarmed_between
    )


# ----------------------------------------------------------------------------- processes


class Proc:
    """A child process whose output goes to a log file; stopped at the rig's teardown."""

    def __init__(self, name: str, cmd: Sequence[str], log_path: Path, **kwargs: Any) -> None:
        self.name = name
        self.cmd = list(cmd)
        self.log_path = log_path
        self._log = log_path.open("ab")
        self._log.write(f"--- {time.strftime('%H:%M:%S')} {' '.join(self.cmd)}\n".encode())
        self._log.flush()
        self.proc = subprocess.Popen(self.cmd, stdout=self._log, stderr=subprocess.STDOUT, **kwargs)
        self.started = time.monotonic()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait(self, timeout: float) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{self.name} still running after {timeout:.0f} s") from None

    def send_signal(self, sig: int) -> None:
        if self.alive():
            self.proc.send_signal(sig)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 60) -> int:
        """Send ``sig`` and wait; SIGKILL after ``timeout``."""
        if self.alive():
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def output(self) -> str:
        with contextlib.suppress(OSError):
            return self.log_path.read_text(errors="replace")
        return ""

    def tail(self, lines: int = 30) -> str:
        return "\n".join(self.output().splitlines()[-lines:])


class Daemon(Proc):
    """``vcs-edge --log-level INFO run --config CFG``."""

    def __init__(self, config: Path, log_path: Path, *extra: str, name: str = "daemon") -> None:
        super().__init__(
            name,
            [VCS_EDGE, "--log-level", "INFO", "run", "--config", str(config), *extra],
            log_path,
        )
        self.config = config

    def kill9(self) -> int:
        """SIGKILL (no clean-up at all), wait for it."""
        return self.stop(signal.SIGKILL)

    def cpu_seconds(self) -> float:
        """utime + stime so far (/proc)."""
        fields = Path(f"/proc/{self.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _filters(ids: Iterable[int]) -> str:
    return ",".join(f"{i:03X}:7FF" for i in ids)


class Observer:
    """``candump -L`` on the given IDs (plus :data:`SYNC_ID`), parsed by a thread.

    The robot's clock: the 6-bit cycle counter of the ``clock_id`` frames, unwrapped (the first
    one seen is cycle 0, or ``first_cycle``). :meth:`robot_cycle` maps a kernel timestamp to the
    robot's cycle, which is robot time. The daemon's frames are E2E-decoded on request
    (:meth:`statuses`, :meth:`counters`, :meth:`stops`; a bad CRC raises)."""

    def __init__(
        self,
        iface: str,
        ids: Iterable[int],
        protocol: Any,
        *,
        clock_id: int | None = CLOCK_ID,
    ) -> None:
        self.iface = iface
        self.protocol = protocol
        self.clock_id = clock_id
        self.frames: list[Frame] = []
        self.clock: list[tuple[float, int]] = []  # (timestamp, unwrapped cycle)
        self._cond = threading.Condition()
        self._last_counter: int | None = None
        self._cycle = -1
        wanted = list(ids) + ([clock_id] if clock_id is not None else [])
        self.proc = subprocess.Popen(
            # -D: keep running when the interface goes down (the link tests)
            ["candump", "-D", "-L", f"{iface},{_filters([*dict.fromkeys(wanted), SYNC_ID])}"],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            bufsize=1,
        )
        self._thread = threading.Thread(target=self._read, name="observer", daemon=True)
        self._thread.start()
        # candump has no "ready" signal: send sync frames until it has logged one
        end = time.monotonic() + 60
        while self.wait(lambda f: f.ident == SYNC_ID, 0.3, raise_=False) is None:
            assert time.monotonic() < end, "candump never logged a sync frame"
            subprocess.run(["cansend", iface, f"{SYNC_ID:03X}#"], check=True, timeout=30)

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if not line.startswith("("):
                continue
            frame = Frame.parse(line)
            with self._cond:
                if frame.ident == self.clock_id and not frame.extended and len(frame.data) == 8:
                    c = frame.cycle_counter
                    step = 1 if self._last_counter is None else (c - self._last_counter) % 64
                    if step:
                        self._cycle += step
                        self._last_counter = c
                        self.clock.append((frame.ts, self._cycle))
                self.frames.append(frame)
                self._cond.notify_all()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._thread.join(timeout=10)

    # --- frames ---------------------------------------------------------------------------

    def snapshot(self, ident: int | None = None, since: float = 0.0) -> list[Frame]:
        with self._cond:
            return [f for f in self.frames if (ident is None or f.ident == ident) and f.ts >= since]

    def wait(
        self,
        pred: Callable[[Frame], bool],
        timeout: float,
        *,
        since: float = 0.0,
        what: str = "a frame",
        raise_: bool = True,
    ) -> Frame | None:
        """The first frame (timestamp ≥ ``since``) for which ``pred`` holds."""
        end = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                frames = self.frames
                for i in range(seen, len(frames)):
                    if frames[i].ts >= since and pred(frames[i]):
                        return frames[i]
                seen = len(frames)
                left = end - time.monotonic()
                if left <= 0:
                    if raise_:
                        raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
                    return None
                self._cond.wait(min(left, 0.5))

    # --- robot time -----------------------------------------------------------------------

    def robot_cycle(self, ts: float) -> int:
        """The robot's cycle (unwrapped counter of the clock frames) at kernel time ``ts``:
        that of the last clock frame at or before it; -1 before the first."""
        with self._cond:
            lo, hi = 0, len(self.clock)
            while lo < hi:  # the clock is in timestamp order
                mid = (lo + hi) // 2
                if self.clock[mid][0] <= ts:
                    lo = mid + 1
                else:
                    hi = mid
            return self.clock[lo - 1][1] if lo else -1

    def reset_clock(self) -> None:
        """Forget the robot's clock: the next clock frame is cycle 0 (call it while no robot
        sends, before a new robot run)."""
        with self._cond:
            self.clock = []
            self._last_counter = None
            self._cycle = -1

    def robot_cycles(self) -> int:
        """Cycles the robot has sent so far."""
        with self._cond:
            return self._cycle + 1

    def cycle_time(self, cycle: int) -> float:
        """Kernel timestamp of the robot's clock frame of ``cycle``."""
        with self._cond:
            for ts, k in self.clock:
                if k >= cycle:
                    return ts
        raise AssertionError(f"robot cycle {cycle} not seen (seen {self.robot_cycles()})")

    def wait_cycle(self, cycle: int, timeout: float) -> float:
        """Wait until the robot has sent ``cycle``; its timestamp."""
        self.wait(
            lambda f: f.ident == self.clock_id and self.robot_cycles() > cycle,
            timeout,
            what=f"robot cycle {cycle}",
        )
        return self.cycle_time(cycle)

    # --- the daemon's frames --------------------------------------------------------------

    def statuses(self, since: float = 0.0) -> list[tuple[float, Any]]:
        decode = self.protocol.decode_status
        return [(f.ts, decode(f.message())) for f in self.snapshot(STATUS_ID, since)]

    def counters(self, since: float = 0.0) -> list[tuple[float, Any]]:
        decode = self.protocol.decode_counters
        return [(f.ts, decode(f.message())) for f in self.snapshot(COUNTERS_ID, since)]

    def stops(self, since: float = 0.0) -> list[tuple[Frame, Any]]:
        decode = self.protocol.decode_stop
        return [(f, decode(f.message())) for f in self.snapshot(STOP_ID, since)]

    def wait_status(
        self,
        pred: Callable[[Any], bool],
        timeout: float,
        *,
        since: float = 0.0,
        what: str = "a status frame",
    ) -> tuple[float, Any]:
        decode = self.protocol.decode_status

        def ok(f: Frame) -> bool:
            return f.ident == STATUS_ID and bool(pred(decode(f.message())))

        frame = self.wait(ok, timeout, since=since, what=what)
        assert frame is not None
        return frame.ts, decode(frame.message())

    def wait_counters(
        self,
        pred: Callable[[Any], bool],
        timeout: float,
        *,
        since: float = 0.0,
        what: str = "a counters frame",
    ) -> tuple[float, Any]:
        decode = self.protocol.decode_counters

        def ok(f: Frame) -> bool:
            return f.ident == COUNTERS_ID and bool(pred(decode(f.message())))

        frame = self.wait(ok, timeout, since=since, what=what)
        assert frame is not None
        return frame.ts, decode(frame.message())

    def wait_stop(
        self, timeout: float, *, since: float = 0.0, after: Any = None
    ) -> tuple[Frame, Any]:
        """The first copy (``repeat`` 0) of a stop event seen since ``since``, other than the
        event of the stop frame ``after``: the daemon repeats each stop (``stop.repeats``)
        after the first copy, and a repeat of an earlier stop is no new stop."""

        def first_copy(f: Frame) -> bool:
            if f.ident != STOP_ID:
                return False
            stop = self.protocol.decode_stop(f.message())
            return bool(stop.repeat == 0 and (after is None or stop.counter != after.counter))

        frame = self.wait(first_copy, timeout, since=since, what="a stop frame", raise_=False)
        if frame is None:  # what the daemon last reported says why (no trip, lost frames, ...)
            status = self.statuses()[-1:]
            counters = self.counters()[-1:]
            raise AssertionError(
                f"timed out after {timeout:.0f} s waiting for a stop frame; the daemon's last "
                f"status {status[0][1] if status else None}, counters "
                f"{counters[0][1] if counters else None}"
            )
        return frame, self.protocol.decode_stop(frame.message())

    def last_status(self) -> Any:
        statuses = self.statuses()
        assert statuses, "no status frame observed"
        return statuses[-1][1]


class Recorder:
    """``candump -l`` (a log file, as a bench engineer records one), stopped with SIGINT; the
    file is complete only after :meth:`stop` (candump -l writes block-buffered)."""

    def __init__(self, iface: str, directory: Path, ids: Iterable[int] | None = None) -> None:
        directory.mkdir(parents=True, exist_ok=True)
        self.directory = directory
        spec = iface if ids is None else f"{iface},{_filters(ids)}"
        self.proc = subprocess.Popen(
            ["candump", "-D", "-l", spec],
            cwd=directory,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        wait_until(lambda: list(directory.glob("candump-*.log")), 60, "candump -l's log file")
        self.path: Path | None = None

    def stop(self) -> Path:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            self.proc.wait(timeout=30)
        if self.path is None:
            (self.path,) = self.directory.glob("candump-*.log")
        return self.path


# ----------------------------------------------------------------------------- results


def events(directory: Path, kind: str | None = None) -> list[dict[str, Any]]:
    """Metadata of the daemon's event files, oldest first (``vcs_edge.daemon.read_meta``)."""
    from vcs_edge.eventfile import read_meta

    if not directory.is_dir():
        return []
    metas = [read_meta(p) for p in sorted(directory.glob("*.npz"))]
    return [m for m in metas if kind is None or m["kind"] == kind]


def state_doc(state_dir: Path, profile: int = 0) -> dict[str, Any] | None:
    path = state_dir / f"profile-{profile}.json"
    return json.loads(path.read_text()) if path.exists() else None


@dataclass
class Detection:
    """Where a daemon tripped, in robot time."""

    cycle: int  # the robot's cycle that tripped (from the event file's sample time)
    joints: list[int]  # 1-based
    stop: Frame  # the first stop frame seen
    stop_cycle: int  # the robot's cycle when the stop frame was seen on the bus
    meta: dict[str, Any] = field(repr=False, default_factory=dict)


# ----------------------------------------------------------------------------- the rig


class Rig:
    """Everything one daemon test starts (see the module docstring); a context manager."""

    def __init__(self, iface: Any, tmp: Path, *, limit: float | None = 180.0) -> None:
        self.can_iface = iface
        self.iface: str = iface.name
        self.tmp = tmp
        self._old_alarm: Any = None
        self.limit = limit
        self.procs: list[Proc] = []
        self.observers: list[Observer] = []
        self.recorders: list[Recorder] = []
        self._sysctl: dict[str, str] = {}
        self.base = load_config(write_config(tmp, self.iface, name="base.yaml"))
        self.protocol = self.base.protocol_frames()
        self.codec = self.base.codec()

    @property
    def limit(self) -> float | None:
        """The host-side time limit in seconds (``None``: none). Set inside a test (the long
        variants), it re-arms the running timer, or cancels it."""
        return self._limit

    @limit.setter
    def limit(self, value: float | None) -> None:
        self._limit = value
        if self._old_alarm is not None:  # armed by __enter__
            signal.setitimer(signal.ITIMER_REAL, value or 0)

    # --- context --------------------------------------------------------------------------

    def __enter__(self) -> Rig:
        self._raise_rcvbuf()
        if self.limit is not None and threading.current_thread() is threading.main_thread():
            self._old_alarm = signal.signal(signal.SIGALRM, self._on_alarm)
            signal.setitimer(signal.ITIMER_REAL, self.limit)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._old_alarm is not None:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self._old_alarm)
        for proc in reversed(self.procs):
            proc.stop(signal.SIGTERM, timeout=30)
        for obs in self.observers:
            obs.close()
        for rec in self.recorders:
            with contextlib.suppress(Exception):
                rec.stop()
        self._restore_rcvbuf()

    def _on_alarm(self, signum: int, frame: FrameType | None) -> None:
        raise HostTimeout(f"host-side limit of {self.limit} s for this test reached")

    def _raise_rcvbuf(self) -> None:
        if not self.can_iface.admin:
            return  # native, not root: the kernel's default buffers
        for key in ("net.core.rmem_max", "net.core.rmem_default"):
            path = Path("/proc/sys") / key.replace(".", "/")
            self._sysctl[key] = path.read_text().strip()
            if int(self._sysctl[key]) < RCVBUF_BYTES:
                path.write_text(str(RCVBUF_BYTES))

    def _restore_rcvbuf(self) -> None:
        for key in ("net.core.rmem_default", "net.core.rmem_max"):
            if key in self._sysctl:
                (Path("/proc/sys") / key.replace(".", "/")).write_text(self._sysctl[key])

    def dump_logs(self) -> None:
        for proc in self.procs:
            print(f"\n----- {proc.name} ({' '.join(proc.cmd)}) -----\n{proc.tail(60)}")

    # --- building blocks ------------------------------------------------------------------

    def config(
        self,
        changes: dict[str, Any] | None = None,
        *,
        name: str = "robot",
        robot_hz: float = ROBOT_HZ,
    ) -> Path:
        """A robot config for this test, its state and events in ``tmp/NAME/``."""
        directory = self.tmp / name
        directory.mkdir(exist_ok=True)
        return write_config(directory, self.iface, changes, robot_hz=robot_hz)

    def daemon(self, config: Path, *extra: str, name: str = "daemon") -> Daemon:
        proc = Daemon(config, self.tmp / f"{name}.out", *extra, name=name)
        self.procs.append(proc)
        return proc

    def process(self, name: str, cmd: Sequence[str], **kwargs: Any) -> Proc:
        proc = Proc(name, cmd, self.tmp / f"{name}.out", **kwargs)
        self.procs.append(proc)
        return proc

    def observer(
        self, ids: Iterable[int] = PROTOCOL_IDS, *, clock_id: int | None = CLOCK_ID
    ) -> Observer:
        obs = Observer(self.iface, ids, self.protocol, clock_id=clock_id)
        self.observers.append(obs)
        return obs

    def recorder(self, name: str, ids: Iterable[int] | None = None) -> Recorder:
        rec = Recorder(self.iface, self.tmp / name, ids)
        self.recorders.append(rec)
        return rec

    def player_log(self, run: RobotRun, name: str = "robot.log", **kwargs: Any) -> PlayerLog:
        return write_player_log(self.tmp / name, self.codec, run, **kwargs)

    def play(self, log: PlayerLog | Path, name: str = "robot", *, loops: int | str = 1) -> Proc:
        """The robot: ``canplayer -I LOG -l LOOPS IFACE=vcan0`` (recorded gaps kept; ``"i"``
        loops for ever). Looped logs need a multiple of 64 cycles (:data:`COUNTER_MODULUS`)."""
        path = log.path if isinstance(log, PlayerLog) else log
        if loops != 1 and isinstance(log, PlayerLog):
            assert log.cycles % COUNTER_MODULUS == 0, "the cycle counter would jump at the seam"
        cmd = ["canplayer", "-I", str(path), "-l", str(loops), f"{self.iface}={LOG_IFACE}"]
        return self.process(name, cmd)

    def cansend(self, *frames: str) -> None:
        """One ``cansend`` process per frame, in order."""
        for text in frames:
            subprocess.run(
                ["cansend", self.iface, text], check=True, timeout=30, capture_output=True
            )

    def command(self, code: Any, counter: int, argument: int = 0) -> str:
        """A valid command frame in cansend notation: the E2E CRC from
        ``Protocol.encode_command``; the alive counter must be 1..max_counter_delta ahead of the
        daemon's last accepted one (any value for the first command; docs/protocol.md)."""
        from vcs_edge.frames import Command

        return cansend_text(self.protocol.encode_command(Command(code, argument, counter % 16)))

    # --- composite steps ------------------------------------------------------------------

    def start_daemon(
        self, config: Path, obs: Observer, *extra: str, name: str = "daemon", timeout: float = 120
    ) -> tuple[Daemon, Any]:
        """Start the daemon and wait for its first status frame (it is up: bus open, state
        loaded); returns it and that status."""
        since = time.time()
        daemon = self.daemon(config, *extra, name=name)
        return daemon, self.wait_up(daemon, obs, since, timeout=timeout)

    def wait_up(self, daemon: Daemon, obs: Observer, since: float, timeout: float = 120) -> Any:
        """The daemon's first status frame after ``since`` (when it was spawned: a test may do
        other work while the daemon imports for seconds)."""

        def up(status: Any) -> bool:
            assert daemon.alive(), f"the daemon exited ({daemon.proc.returncode}):\n{daemon.tail()}"
            return True

        _, status = obs.wait_status(
            up, timeout, since=since, what=f"{daemon.name}'s first status frame"
        )
        return status

    def detection(
        self,
        obs: Observer,
        events_dir: Path,
        *,
        since: float = 0.0,
        timeout: float = 120,
        nth: int = 0,
    ) -> Detection:
        """The first stop seen since ``since`` and the robot cycle that tripped: that of the
        ``nth`` collision event file's trigger sample (written after the post-window)."""
        stop, _ = obs.wait_stop(timeout, since=since)

        def nth_event() -> dict[str, Any] | None:
            found = events(events_dir, "collision")
            return found[nth] if len(found) > nth else None

        meta = wait_until(nth_event, timeout, f"collision event file {nth + 1}")
        return Detection(
            cycle=obs.robot_cycle(meta["t"]),
            joints=list(meta["joints"]),
            stop=stop,
            stop_cycle=obs.robot_cycle(stop.ts),
            meta=meta,
        )


if __name__ == "__main__":
    regenerate()
