"""Compute figures of vcs-edge (issue 6, compute section), each against a same-run baseline.

    python -m bench.compute                        # full run, ~4 min (bench/results/compute.json)
    python -m bench.compute --quick                # CI smoke, < 20 s
    python -m bench.compute --json out.json --md out.md
    python -m bench.compute --hil                  # also boot the HIL guest (several minutes)
    python -m bench.compute --only sustained       # one section (detector, replay, latency,
                                                   # sustained, hil)
    python -m bench.compute --worker '{"mode": "daemon", "rate": 9009, "seconds": 10}'
                                                   # one sustained-input trial (for py-spy)

Every figure is the median of repeated measurements with a baseline measured in the same run
and the ratio measured / baseline, because the machine is shared and its speed varies from run
to run; the ratio is what compares across runs (each ``Figure`` names its baseline). Sections:

* **detector**: ``bench.detector_step`` at 6 and 12 joints against a bare constant-threshold
  loop on the same floats (and the 1 kHz budget);
* **replay**: ``vcs-edge replay FILE --json`` in process, CSV against ``numpy.loadtxt`` alone,
  candump (encoded by the project's codec from ``vcs_edge/synthetic.py``, 4 frames a cycle)
  against ``can.LogReader`` alone;
* **latency**: ``bench.daemon_latency`` (``recv`` of the tripping frame to ``send`` of the first
  stop frame) against a bare python-can echo;
* **sustained**: the highest frame rate with no sample lost, against the 1 Mbit/s classic-CAN
  limit (111 bits a frame nominal: 9,009 frames/s; 135 with worst-case stuffing: 7,407), and
  CPU share and RSS there and on a saturated bus, against a bare python-can ``recv`` loop;
* **hil**: ratios to the can-utils echo time per frame in the emulated guest
  (``tests/hil/test_daemon_load.py``); without ``--hil`` the latest kept run's, marked so.

**Sustained input.** Each trial is a fresh process (``--worker``: no RSS or GC state carried
over) running the real :class:`~vcs_edge.daemon.DaemonLoop` on a virtual bus whose receive
queue holds 278 frames with tail drop (the kernel's default ``SO_RCVBUF`` for CAN_RAW,
docs/testing.md). ``_Producer`` paces pre-encoded frames into that queue, each stamped with its
scheduled time as the kernel would stamp it; :func:`no_sample_lost` is the criterion. The search
starts at the saturated bus, steps by a factor and bisects; a failed rate is tried once more (a
stall by another job is not the daemon's limit). The full run repeats it with the 1 MiB buffer
root can set (2,731 frames), which tells a limit set by scheduling stalls from one set by
compute. The CPU share is the loop thread's (``pthread_getcpuclockid``) over wall time: it
includes python-can's ``recv`` and everything after it, not the kernel's socket path nor the
producer thread (reported apart); RSS is the worker's VmRSS peak, sampled every 50 ms.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import queue
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from bench.common import ROOT, git_commit, percentile, virtual_bus, write_json
from bench.detector_step import quiet_cli, step_rows, time_floor, time_step, write_csv
from vcs_edge import _build

CONFIG = ROOT / "configs" / "ns12.yaml"

BITRATE = 1_000_000
RCVBUF_FRAMES = 278  # classic frames in the default SO_RCVBUF (212,992 B; docs/testing.md)
RCVBUF_BIG_FRAMES = 2731  # with SO_RCVBUFFORCE 1 MiB (root; docs/testing.md)
FRAMES_PER_CYCLE = 4  # ns12: VCS_MeasCurrent1/2, VCS_FfCurrent1/2
TEMPLATE_CYCLES = 1024  # a multiple of the counter modulus (64): the loop point is seamless
ROBOT_RATE_HZ = 1000.0
BUDGET_US = 1e6 / ROBOT_RATE_HZ

TARGETS = {  # issue 14's (speed), and issue 6's where issue 14 keeps them
    "detector_step_6j_us": ("<=", 5.0),
    "detector_step_12j_us": ("<=", 10.0),
    "replay_csv_x_realtime": (">=", 100.0),
    "replay_csv_us_per_sample": ("<=", 1e6 / ROBOT_RATE_HZ / 100.0),  # the same, per sample
    "replay_candump_x_realtime": (">=", 50.0),
    "latency_virtual_p99_us": ("<=", 1000.0),
    "sustained_max_frames_per_s": (">=", 1e6 / 111),  # a saturated 1 Mbit/s bus
    "cpu_share_saturated_bus_pct": ("<=", 15.0),
    "rss_max_rate_mb": ("<=", 80.0),
    "rss_saturated_bus_mb": ("<=", 80.0),
}
REFERENCE_BASELINE = {
    # The baselines of the run in which issue 14 set its targets (bench/results/compute.json
    # of 2026-12-13, 5133612). The host's speed varies several-fold from day to day; a figure
    # times REFERENCE_BASELINE / this run's baseline (= ratio × reference) is the figure at that
    # day's speed, and is what the "at ref." column judges. Only where the baseline is the same
    # kind of work (Python loops for the Python path); numpy.loadtxt is C and tracks the
    # interpreter's speed poorly, so the CSV replay is judged in µs per sample against the bare
    # loop of the detector section instead (replay_csv_us_per_sample).
    "detector_step_6j_us": 1.1605,
    "detector_step_12j_us": 1.6964,
    "replay_csv_us_per_sample": 1.1605,  # the 6-joint bare loop
    "replay_candump_x_realtime": 55.17,
    "cpu_share_saturated_bus_pct": 3.5,
    "latency_virtual_p99_us": 11.39,
}


# ------------------------------------------------------------------ metric helpers (tested)


def spread(values: Sequence[float], scale: float = 1.0) -> dict[str, float]:
    """p50 (the median), p99 (nearest rank) and max, times ``scale``; and the count."""
    return {
        "p50": statistics.median(values) * scale,
        "p99": percentile(values, 0.99) * scale,
        "max": max(values) * scale,
        "n": float(len(values)),
    }


def ratio(measured: float, baseline: float) -> float:
    """measured / baseline; a baseline must be a positive, finite figure."""
    if not (baseline > 0.0 and math.isfinite(baseline)):
        raise ValueError(f"baseline must be positive and finite, got {baseline}")
    return measured / baseline


def realtime_multiple(data_s: float, wall_s: float) -> float:
    """How many seconds of recorded data are processed per second of wall time."""
    if wall_s <= 0.0:
        raise ValueError(f"wall time must be positive, got {wall_s}")
    return data_s / wall_s


def frame_limit(bitrate: float, dlc: int = 8, *, worst_case: bool = False) -> float:
    """Classic-CAN frames per second on a saturated bus (11-bit IDs, ``dlc`` data bytes)."""
    from vcs_edge.frames.busload import frame_bits

    return bitrate / frame_bits(dlc, extended=False, worst_case=worst_case)


def parse_vm_rss(status_text: str, key: str = "VmRSS") -> int:
    """Bytes of ``key`` (``VmRSS``, ``VmHWM``) in the text of ``/proc/PID/status``."""
    m = re.search(rf"^{key}:\s+(\d+)\s+kB\s*$", status_text, re.MULTILINE)
    if m is None:
        raise ValueError(f"no {key} line in the status text")
    return int(m.group(1)) * 1024


def read_rss(key: str = "VmRSS") -> int:
    with open("/proc/self/status", encoding="ascii") as f:
        return parse_vm_rss(f.read(), key)


def offer(q: queue.Queue[Any], item: Any) -> bool:
    """Put ``item`` if there is room, else drop it (a kernel socket buffer's tail drop)."""
    try:
        q.put_nowait(item)
    except queue.Full:
        return False
    return True


@dataclass
class InputTally:
    """What one sustained-input trial sent and what the receiver made of it."""

    cycles_sent: int
    frames_sent: int
    frames_dropped: int  # at the full receive queue
    frames_received: int
    samples: int | None  # complete samples (None: a bare receiver pairs nothing)
    incomplete: int = 0
    missed: int = 0
    faults: int = 0
    drained: bool = True  # the receiver worked through the queue in time

    @property
    def lost_samples(self) -> int:
        if self.samples is None:  # a bare receiver: count whole cycles not received
            return math.ceil((self.frames_sent - self.frames_received) / FRAMES_PER_CYCLE)
        return self.cycles_sent - self.samples


def no_sample_lost(t: InputTally) -> bool:
    """Every cycle sent became a complete sample: nothing dropped, incomplete, missed or
    faulted, and the receiver kept up (worked through its queue)."""
    return (
        t.frames_dropped == 0
        and t.frames_received == t.frames_sent
        and t.lost_samples == 0
        and t.incomplete == 0
        and t.missed == 0
        and t.faults == 0
        and t.drained
    )


def parse_hil(text: str) -> dict[str, float]:
    """The stop-latency ratios from the "HIL measurements" lines of tests/hil/run."""
    m = re.search(
        r"stop latency quiet ([\d.]+) ms, loaded ([\d.]+) ms = (\d+)x the can-utils echo time "
        r"per frame \(([\d.]+) µs\), ([\d.]+)x the quiet bus",
        text,
    )
    if m is None:
        raise ValueError("no 'loaded bus: ... stop latency' line")
    quiet_ms, loaded_ms, _, echo_us, loaded_over_quiet = (float(g) for g in m.groups())
    out = {
        # The printed echo time is rounded to 1 µs; the ratios are recomputed from it.
        "quiet_over_echo": quiet_ms * 1e3 / echo_us,
        "loaded_over_echo": loaded_ms * 1e3 / echo_us,
        "loaded_over_quiet": loaded_over_quiet,
    }
    rate = re.search(
        r"can-utils echo on \S+: .*candump got \d+ in [\d.]+ s \((\d+) frames/s\)", text
    )
    if rate is not None:
        out["echo_frames_per_s"] = float(rate.group(1))
    return out


# ------------------------------------------------------------------ result bookkeeping


@dataclass
class Figure:
    key: str
    label: str
    unit: str
    measured: float
    baseline: float | None
    baseline_label: str
    ratio: float | None = None
    target: str = ""
    met: bool | None = None
    note: str = ""
    at_reference: float | None = None
    """The figure at the speed of the run that set the targets (see REFERENCE_BASELINE)."""
    met_at_reference: bool | None = None

    def finish(self) -> Figure:
        if self.baseline is not None and self.ratio is None:
            self.ratio = ratio(self.measured, self.baseline)
        if self.key in TARGETS:
            op, limit = TARGETS[self.key]
            self.target = f"{op} {limit:,.4g}" if limit < 1e4 else f"{op} {limit:,.0f}"
            self.met = _meets(self.measured, op, limit)
            if self.key in REFERENCE_BASELINE and self.ratio is not None:
                self.at_reference = self.ratio * REFERENCE_BASELINE[self.key]
                self.met_at_reference = _meets(self.at_reference, op, limit)
        return self


def _meets(value: float, op: str, limit: float) -> bool:
    return value <= limit if op == "<=" else value >= limit


@dataclass
class Report:
    meta: dict[str, Any] = field(default_factory=dict)
    figures: list[Figure] = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)

    def add(self, *args: Any, **kwargs: Any) -> None:
        """A figure (``Figure``'s arguments), finished."""
        self.figures.append(Figure(*args, **kwargs).finish())

    def as_json(self) -> dict[str, Any]:
        return {
            "meta": self.meta,
            "figures": [asdict(f) for f in self.figures],
            "details": self.details,
        }


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _fmt(v: float | None) -> str:
    if v is None:
        return "–"
    if v == 0 or abs(v) >= 100:
        return f"{v:,.0f}"
    if abs(v) >= 10:
        return f"{v:.1f}"
    return f"{v:.3g}"


def table(report: Report) -> list[str]:
    rows = [
        "| figure | measured (median) | baseline | ratio | target | met? | at ref. speed |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for f in report.figures:
        met = "–" if f.met is None else ("met" if f.met else "**MISSED**")
        ref = "–"
        if f.at_reference is not None:
            ref = f"{_fmt(f.at_reference)}: " + ("met" if f.met_at_reference else "**MISSED**")
        base = "–" if f.baseline is None else f"{_fmt(f.baseline)} {f.unit} ({f.baseline_label})"
        if f.baseline is None and f.baseline_label:
            base = f.baseline_label
        note = f" — {f.note}" if f.note else ""
        rows.append(
            f"| {f.label} | {_fmt(f.measured)} {f.unit} | {base} | {_fmt(f.ratio)} | "
            f"{f.target or '–'} | {met}{note} | {ref} |"
        )
    return rows


# ------------------------------------------------------------------ detector step


def _pure_step_us(n_joints: int, duration_s: float, repeats: int) -> float:
    """The same step timing on the pure-Python build (a subprocess, VCS_EDGE_PURE_PYTHON=1)."""
    code = (
        "import statistics; from bench.detector_step import step_rows, time_step; "
        f"rows = step_rows({n_joints}, {duration_s}); "
        f"print(statistics.median(time_step(rows, {n_joints}) for _ in range({repeats})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, _build.PURE_ENV: "1"},
        cwd=Path(__file__).resolve().parent.parent,
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout.split()[-1])


def section_detector(report: Report, duration_s: float, repeats: int) -> None:
    for nj in (6, 12):
        rows = step_rows(nj, duration_s)
        step = statistics.median(time_step(rows, nj) for _ in range(repeats))
        floor = statistics.median(time_floor(rows, nj) for _ in range(repeats))
        if _build.IS_COMPILED:
            # Side by side in this run: the compiled build against its pure-Python source.
            pure = _pure_step_us(nj, duration_s, repeats)
            report.details[f"detector_{nj}j_pure_python"] = {"step_us": pure}
            report.add(
                f"detector_step_{nj}j_pure_us",
                f"detector step, {nj} joints, pure-Python build", "µs", pure, step,
                "the compiled build (mypyc), this run",
                note="the ratio is the compiled build's speed-up",
            )
        report.details[f"detector_{nj}j"] = {
            "step_us": step,
            "floor_us": floor,
            "samples": len(rows),
            "repeats": repeats,
            "share_of_1khz_budget": step / BUDGET_US,
        }
        report.add(
            f"detector_step_{nj}j_us", f"detector step, {nj} joints", "µs", step, floor,
            "bare loop, same floats", note=f"{step / BUDGET_US:.1%} of the 1 kHz budget",
        )


# ------------------------------------------------------------------ replay


def _synthetic(duration_s: float, seed: int) -> Any:
    from vcs_edge.synthetic import make_run

    return make_run(rate_hz=ROBOT_RATE_HZ, duration_s=duration_s, n_joints=6, seed=seed)


def write_candump(path: Path, duration_s: float) -> int:
    """A ``candump -L`` log of the same kind of run, encoded by the project's codec."""
    from vcs_edge.config import load_config

    codec = load_config(CONFIG).codec()
    run = _synthetic(duration_s, seed=5)
    columns = (run.t, run.measured, run.feedforward, run.cycle_start)
    with path.open("w") as f:
        for k, (t, i, m, c) in enumerate(zip(*(a.tolist() for a in columns), strict=True)):
            for s, msg in enumerate(codec.encode_cycle(i, m, counter=k, cycle_start=bool(c))):
                # Frames of a cycle 50 µs apart on the bus, as a candump would stamp them.
                f.write(
                    f"({t + s * 5e-5:.6f}) vcan0 {msg.arbitration_id:03X}#"
                    f"{msg.data.hex().upper()}\n"
                )
    return len(run.t)


def timed_side_by_side(fns: Sequence[Callable[[], object]], repeats: int) -> list[list[float]]:
    """Each function's wall times, ``repeats`` each, measured in alternation (A B, B A, A B,
    ...): a slow spell of the shared host, which can halve its speed for seconds, then falls on
    a figure and its baseline alike instead of on one of them."""
    out: list[list[float]] = [[] for _ in fns]
    order = list(range(len(fns)))
    for _ in range(repeats):
        for k in order:
            t0 = time.perf_counter()
            fns[k]()
            out[k].append(time.perf_counter() - t0)
        order.reverse()
    return out


def section_replay(report: Report, duration_s: float, repeats: int) -> None:
    import can
    import numpy as np

    def against(
        args: list[str], baseline: Callable[[], object], data_s: float
    ) -> tuple[list[float], list[float], float, float]:
        """``vcs-edge replay ARGS --json`` and ``baseline``, timed side by side: their wall
        times and their multiples of real time."""
        cli = quiet_cli(["replay", *args, "--json"])
        replay, base = timed_side_by_side([cli, baseline], repeats)
        x = realtime_multiple(data_s, statistics.median(replay))
        return replay, base, x, realtime_multiple(data_s, statistics.median(base))

    with tempfile.TemporaryDirectory(prefix="compute_") as tmp:
        csv_path = Path(tmp) / "run.csv"
        samples = write_csv(csv_path, duration_s)
        data_s = samples / ROBOT_RATE_HZ
        cols = tuple(range(14))

        def numpy_read() -> None:
            np.loadtxt(csv_path, delimiter=",", skiprows=1, usecols=cols, comments=None)

        replay, base, x, bx = against([str(csv_path)], numpy_read, data_s)
        report.details["replay_csv"] = {
            "samples": samples,
            "data_s": data_s,
            "replay_wall_s": replay,
            "numpy_wall_s": base,
        }
        report.add(
            "replay_csv_x_realtime", "CSV replay (1 kHz × 6 j)", "× real time", x, bx,
            "numpy.loadtxt alone",
        )
        rows = step_rows(6, duration_s)
        floor = statistics.median(time_floor(rows, 6) for _ in range(max(repeats, 3)))
        report.add(
            "replay_csv_us_per_sample", "CSV replay, per sample (parse + detect)", "µs",
            statistics.median(replay) / samples * 1e6, floor, "bare loop, same floats",
        )

        log_path = Path(tmp) / "run.log"
        t0 = time.perf_counter()
        cycles = write_candump(log_path, duration_s)
        encode_s = time.perf_counter() - t0
        data_s = cycles / ROBOT_RATE_HZ

        def reader_alone() -> None:
            for _ in can.LogReader(str(log_path)):
                pass

        log_args = [str(log_path), "--config", str(CONFIG)]
        replay, base, x, bx = against(log_args, reader_alone, data_s)
        report.details["replay_candump"] = {
            "cycles": cycles,
            "frames": cycles * FRAMES_PER_CYCLE,
            "data_s": data_s,
            "encode_s": encode_s,
            "replay_wall_s": replay,
            "log_reader_wall_s": base,
        }
        report.add(
            "replay_candump_x_realtime", "candump replay (1 kHz × 6 j, 4 frames)",
            "× real time", x, bx, "can.LogReader alone",
        )


# ------------------------------------------------------------------ latency


def section_latency(report: Report, trials: int, echo_n: int, cpu_s: float) -> None:
    import logging

    from bench.daemon_latency import cpu_breakdown, daemon_latency, echo_latency

    logging.disable(logging.CRITICAL)  # the stop path logs a warning per trial
    try:
        lat, lat_cpu = daemon_latency(trials)
        echo = echo_latency(echo_n)
        cpu = cpu_breakdown(cpu_s)
        share, cycles = cpu.loop, cpu.cycles
    finally:
        logging.disable(logging.NOTSET)
    d, e, c = spread(lat, 1e6), spread(echo, 1e6), spread(lat_cpu, 1e6)
    report.details["latency_virtual"] = {"daemon_us": d, "daemon_thread_cpu_us": c, "echo_us": e}
    for q in ("p50", "p99", "max"):
        report.add(
            f"latency_virtual_{q}_us", f"stop latency, virtual bus, {q}", "µs", d[q], e[q],
            f"python-can echo {q}",
            note=f"{len(lat)} collisions" if q == "p50" else "",
        )
    for q in ("p50", "p99"):
        report.add(
            f"latency_virtual_cpu_{q}_us", f"stop path, loop-thread CPU time, {q}", "µs", c[q],
            e[q], f"python-can echo {q}, wall",
            note="wall minus this = waiting (preemption, GIL)" if q == "p99" else "",
        )
    report.details["cpu_share_1khz"] = {"share": share, "cycles": cycles, "seconds": cpu_s}
    report.add(
        "cpu_share_1khz_pct", "CPU, 1 kHz × 6 j (daemon_latency.cpu_breakdown)", "% of a core",
        share * 100, None, "", note="loop thread, 4,000 frames/s",
    )


# ------------------------------------------------------------------ sustained input: worker


def _daemon_frames(n_cycles: int) -> list[Any]:
    """``n_cycles`` cycles of a smooth 6-joint motion; I ≈ I_DM (no trip at any rate)."""
    from vcs_edge.config import load_config

    codec = load_config(CONFIG).codec()
    out: list[Any] = []
    for k in range(n_cycles):
        phase = 2 * math.pi * k / n_cycles  # periodic over the template: a seamless loop
        model = [0.8 * math.sin(phase + j) + (1.5 if j in (1, 2) else 0.0) for j in range(6)]
        noise = [0.01 * math.sin(7919.0 * (k * 6 + j)) for j in range(6)]  # deterministic
        meas = [m + n for m, n in zip(model, noise, strict=True)]
        out += codec.encode_cycle(meas, model, counter=k, cycle_start=k == 0)
    return out


def _bare_frames(n_cycles: int) -> list[Any]:
    import can

    ids = (0x100, 0x101, 0x110, 0x111)
    return [
        can.Message(arbitration_id=ids[s], is_extended_id=False, data=bytes([k % 64] * 8))
        for k in range(n_cycles)
        for s in range(FRAMES_PER_CYCLE)
    ]


@dataclass
class _Producer:
    """Paces pre-encoded frames into the receive queue (tail drop when it is full)."""

    q: queue.Queue[Any]
    frames: list[Any]
    rate: float
    total: int
    sent: int = 0
    dropped: int = 0
    max_backlog: int = 0
    cpu_s: float = 0.0
    t_start: float = 0.0
    t_end: float = 0.0
    started: threading.Event = field(default_factory=threading.Event)

    def run(self) -> None:
        frames, q, rate, total = self.frames, self.q, self.rate, self.total
        n = len(frames)
        cpu0 = time.thread_time()
        self.t_start = t0 = time.perf_counter()
        self.started.set()
        sent = dropped = backlog = 0
        epoch = time.time()
        while sent < total:
            due = min(total, int((time.perf_counter() - t0) * rate) + 1)
            while sent < due:
                msg = frames[sent % n]  # no template is queued twice: n > the queue bound
                # The frame's time on the bus, as the kernel stamps it on arrival: a stall of
                # this thread delays the put, not the stamp (or the pairer would see cycles
                # torn apart by the harness).
                msg.timestamp = epoch + sent / rate
                if not offer(q, msg):
                    dropped += 1
                sent += 1
            size = q.qsize()
            if size > backlog:
                backlog = size
            time.sleep(0.001)
        self.t_end = time.perf_counter()
        self.sent, self.dropped, self.max_backlog = sent, dropped, backlog
        self.cpu_s = time.thread_time() - cpu0


def run_worker(spec: dict[str, Any]) -> dict[str, Any]:
    """One sustained-input trial in this (fresh) process; returns the tally and the costs."""
    import can

    mode = spec.get("mode", "daemon")
    rate = float(spec["rate"])
    seconds = float(spec.get("seconds", 5.0))
    bound = int(spec.get("rcvbuf", RCVBUF_FRAMES))
    rss_python_can = read_rss()
    cycles = max(1, round(rate * seconds / FRAMES_PER_CYCLE))
    total = cycles * FRAMES_PER_CYCLE
    channel = f"compute-{os.getpid()}"
    buses: list[can.BusABC] = []
    ready = threading.Event()
    received = [0]
    state: dict[str, Any] = {}

    with tempfile.TemporaryDirectory(prefix="compute_worker_") as tmp:
        if mode == "daemon":
            import logging

            from bench.daemon_latency import latency_config
            from vcs_edge.daemon import DaemonLoop

            logging.disable(logging.WARNING)  # a lost sample must not cost log I/O
            # the latency bench's robot: its 1 s input timeout makes a scheduling stall of the
            # producer no input-loss fault (a real loss shows as dropped frames)
            config = latency_config(Path(tmp), channel)
            frames = _daemon_frames(TEMPLATE_CYCLES)

            def factory(cfg: Any, filters: list[Any]) -> can.BusABC:
                bus = virtual_bus(channel, can_filters=filters, rx_queue_size=bound)
                buses.append(bus)
                ready.set()
                return bus

            loop = DaemonLoop(config, bus_factory=factory)
            target: Callable[[], object] = loop.run

            def received_now() -> int:
                return loop.daemon.pipeline.frames

            def stop() -> None:
                loop.request_stop()
        elif mode == "bare":
            frames = _bare_frames(TEMPLATE_CYCLES)
            halt = threading.Event()

            def bare() -> None:
                bus = virtual_bus(channel, rx_queue_size=bound)
                buses.append(bus)
                ready.set()
                while not halt.is_set():
                    if bus.recv(0.1) is not None:
                        received[0] += 1
                bus.shutdown()

            target = bare

            def received_now() -> int:
                return received[0]

            def stop() -> None:
                halt.set()
        else:
            raise ValueError(f"unknown worker mode {mode!r}")

        runner = threading.Thread(target=target, name=f"vcs-{mode}")
        runner.start()
        if not ready.wait(30):
            raise RuntimeError("the receiver did not open its bus")
        time.sleep(0.3)  # start-up done (state load, first status frame, gc.freeze)
        rss_idle = read_rss()
        assert runner.ident is not None
        clock = time.pthread_getcpuclockid(runner.ident)
        rx_queue = buses[0].queue  # type: ignore[attr-defined]
        producer = _Producer(rx_queue, frames, rate, total)
        feeder = threading.Thread(target=producer.run, name="producer")
        cpu0 = time.clock_gettime(clock)
        feeder.start()
        producer.started.wait()
        rss_peak = rss_idle
        while feeder.is_alive():
            rss_peak = max(rss_peak, read_rss())
            time.sleep(0.05)
        feeder.join()
        expected = producer.sent - producer.dropped
        deadline = time.perf_counter() + 5.0
        while received_now() < expected and time.perf_counter() < deadline:
            time.sleep(0.002)
        t_done = time.perf_counter()
        cpu = time.clock_gettime(clock) - cpu0
        rss_peak = max(rss_peak, read_rss())
        got = received_now()
        drained = got >= expected
        tally = InputTally(cycles, producer.sent, producer.dropped, got, None, drained=drained)
        if mode == "daemon":
            pipe = loop.daemon.pipeline
            stats = pipe.pairer.stats()
            counts = loop.daemon.counts
            state = {
                "daemon_state": loop.daemon.state.name,
                "collisions": counts["collisions"],
                "rejected_frames": pipe.rejected_total,
                "pairing": asdict(stats),
            }
            faults = sum(v for k, v in counts.items() if k.startswith("fault_"))
            tally = replace(
                tally, samples=stats.samples, incomplete=stats.incomplete, missed=stats.missed,
                faults=faults,
            )
        stop()
        runner.join(30)
    wall = t_done - producer.t_start
    return {
        "mode": mode,
        "rate": rate,
        "seconds": seconds,
        "rcvbuf_frames": bound,
        "tally": asdict(tally),
        "lost_samples": tally.lost_samples,
        "ok": no_sample_lost(tally),
        "achieved_frames_per_s": producer.sent / max(producer.t_end - producer.t_start, 1e-9),
        "max_backlog": producer.max_backlog,
        "wall_s": wall,
        "cpu_s": cpu,
        "cpu_share": cpu / wall,
        "producer_cpu_share": producer.cpu_s / wall,
        "rss_python_can": rss_python_can,
        "rss_idle": rss_idle,
        "rss_peak": rss_peak,
        "rss_hwm": read_rss("VmHWM"),
        **state,
    }


# ------------------------------------------------------------------ sustained input: search


def trial(mode: str, rate: float, seconds: float, rcvbuf: int = RCVBUF_FRAMES) -> dict[str, Any]:
    spec = json.dumps({"mode": mode, "rate": rate, "seconds": seconds, "rcvbuf": rcvbuf})
    proc = subprocess.run(
        [sys.executable, "-m", "bench.compute", "--worker", spec],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=seconds + 120,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"worker {spec} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    out: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    out["load"] = _load()
    return out


def search_max_rate(
    attempt: Callable[[float], dict[str, Any]],
    start: float,
    *,
    step: float,
    tolerance: float,
    max_trials: int,
    floor: float = 250.0,
    ceiling: float = 1e6,
) -> tuple[float | None, list[dict[str, Any]]]:
    """The highest passing rate: step from ``start`` by ``step`` until the outcome flips, then
    bisect geometrically until hi/lo ≤ ``tolerance``. A failing rate is attempted once more."""
    trials: list[dict[str, Any]] = []

    def passes(rate: float) -> bool:
        for _ in range(2):
            if len(trials) >= max_trials:
                return False
            r = attempt(rate)
            trials.append(r)
            if r["ok"]:
                return True
        return False

    lo: float | None = None
    hi: float | None = None
    rate = start
    if passes(rate):
        lo = rate
        while hi is None and rate * step <= ceiling and len(trials) < max_trials:
            rate *= step
            if passes(rate):
                lo = rate
            else:
                hi = rate
    else:
        hi = rate
        while lo is None and rate / step >= floor and len(trials) < max_trials:
            rate /= step
            if passes(rate):
                lo = rate
            else:
                hi = rate
    while lo is not None and hi is not None and hi / lo > tolerance and len(trials) < max_trials:
        mid = math.sqrt(lo * hi)
        if passes(mid):
            lo = mid
        else:
            hi = mid
    return lo, trials


def median_trial(trials: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The trial of median CPU share (the lower middle one of an even count): a real trial, so
    its other figures (RSS, tally) are of the same run."""
    ranked = sorted(trials, key=lambda t: float(t["cpu_share"]))
    return ranked[(len(ranked) - 1) // 2]


def _cpu_per_frame_us(t: dict[str, Any]) -> float:
    """The receiving thread's CPU time per frame received: a load-independent cost."""
    return float(t["cpu_s"]) / max(1, int(t["tally"]["frames_received"])) * 1e6


SEARCH_FIELDS = (
    "rate", "ok", "lost_samples", "cpu_share", "rss_peak", "max_backlog", "load", "tally",
)
"""What the report keeps of each trial of the max-rate search."""


def section_sustained(report: Report, seconds: float, quick: bool) -> None:
    saturated = frame_limit(BITRATE)
    worst = frame_limit(BITRATE, worst_case=True)
    # The point issue 14 judges: daemon and bare trials in alternation (A B, B A, A B), the
    # median trial of each, so that a slow spell of the shared host falls on both.
    runs: dict[str, list[dict[str, Any]]] = {"daemon": [], "bare": []}
    for k in range(1 if quick else 3):
        for mode in ("daemon", "bare") if k % 2 == 0 else ("bare", "daemon"):
            runs[mode].append(trial(mode, saturated, seconds))
    sat, sat_bare = median_trial(runs["daemon"]), median_trial(runs["bare"])
    sat_ok = all(t["ok"] for t in runs["daemon"])
    points: dict[str, Any] = {
        "saturated_daemon": sat,
        "saturated_bare": sat_bare,
        "saturated_cpu_shares": {m: [t["cpu_share"] for t in ts] for m, ts in runs.items()},
    }
    if not quick:  # the robot's own load: 1 kHz × 6 joints
        points["1khz_daemon"] = trial("daemon", ROBOT_RATE_HZ * FRAMES_PER_CYCLE, seconds)
        points["1khz_bare"] = trial("bare", ROBOT_RATE_HZ * FRAMES_PER_CYCLE, seconds)

    def attempt(rate: float) -> dict[str, Any]:
        if math.isclose(rate, saturated) and sat_ok:
            return sat  # already measured
        return trial("daemon", rate, seconds)

    best, trials = search_max_rate(
        attempt,
        saturated,
        step=2.0 if quick else 1.5,
        tolerance=2.0 if quick else 1.08,
        max_trials=2 if quick else 12,
    )
    big: dict[str, Any] = {}
    if not quick:
        # The same search with the 1 MiB buffer root can set (SO_RCVBUFFORCE: 2,731 frames): it
        # tells a limit set by scheduling stalls (the buffer) from one set by compute.
        big_best, big_trials = search_max_rate(
            lambda r: trial("daemon", r, seconds, RCVBUF_BIG_FRAMES),
            saturated * 1.5,
            step=1.5,
            tolerance=1.15,
            max_trials=6,
        )
        big = {"rcvbuf_frames": RCVBUF_BIG_FRAMES, "max_rate": big_best, "search": big_trials}
    report.details["sustained"] = {
        "big_rcvbuf": big,
        "trial_seconds": seconds,
        "rcvbuf_frames": RCVBUF_FRAMES,
        "limit_nominal_frames_per_s": saturated,
        "limit_worst_stuffing_frames_per_s": worst,
        "points": points,
        "search": [{k: t[k] for k in SEARCH_FIELDS} for t in trials],
        "max_rate": best,
    }
    mb = 1 / 2**20
    if best is None:
        report.add(
            "sustained_max_frames_per_s", "sustained input, no sample lost", "frames/s", 0.0,
            saturated, "1 Mbit/s limit, nominal", note="no tried rate passed",
        )
    else:
        at = max((t for t in trials if t["ok"] and t["rate"] == best), key=lambda t: t["rate"])
        bare = trial("bare", best, seconds)
        points["max_rate_daemon"], points["max_rate_bare"] = at, bare
        report.add(
            "sustained_max_frames_per_s",
            "sustained input, no sample lost",
            "frames/s",
            best,
            saturated,
            "1 Mbit/s limit, nominal",
            note=f"{best / worst:.2f} × the worst-case-stuffing limit "
            f"{worst:,.0f}/s; resolution {'2×' if quick else '8 %'}",
        )
        report.add(
            "cpu_share_max_rate_pct", "CPU at the max sustained rate", "% of a core",
            at["cpu_share"] * 100, bare["cpu_share"] * 100, "bare python-can recv loop",
        )
        report.add(
            "rss_max_rate_mb", "RSS at the max sustained rate", "MB", at["rss_peak"] * mb,
            bare["rss_peak"] * mb, "bare python-can recv process",
        )
    report.add(
        "cpu_share_saturated_bus_pct",
        "CPU on a saturated 1 Mbit/s bus",
        "% of a core",
        sat["cpu_share"] * 100,
        sat_bare["cpu_share"] * 100,
        "bare python-can recv loop",
        note=f"{saturated:,.0f} frames/s, {'no sample lost' if sat_ok else 'SAMPLES LOST'}; "
        f"median of {len(runs['daemon'])} trials each, alternated",
    )
    per_frame = _cpu_per_frame_us(sat)
    report.add(
        "cpu_per_frame_saturated_bus_us",
        "loop-thread CPU per frame, saturated bus",
        "µs",
        per_frame,
        _cpu_per_frame_us(sat_bare),
        "bare python-can recv loop",
        note=f"one core would take ~{1e6 / per_frame:,.0f} frames/s "
        f"({1e6 / per_frame / saturated:.2f} × the bus)",
    )
    report.add(
        "rss_saturated_bus_mb", "RSS on a saturated 1 Mbit/s bus", "MB", sat["rss_peak"] * mb,
        sat_bare["rss_peak"] * mb, "bare python-can recv process",
    )
    if "1khz_daemon" in points:
        d, b = points["1khz_daemon"], points["1khz_bare"]
        report.add(
            "cpu_share_1khz_harness_pct", "CPU, 1 kHz × 6 j (this harness)", "% of a core",
            d["cpu_share"] * 100, b["cpu_share"] * 100, "bare python-can recv loop",
            note="no sample lost" if d["ok"] else "SAMPLES LOST",
        )
    if big and big["max_rate"] is not None:
        at_big = next(t for t in big["search"] if t["ok"] and t["rate"] == big["max_rate"])
        report.add(
            "sustained_max_big_rcvbuf_frames_per_s",
            "sustained input, 1 MiB receive buffer",
            "frames/s",
            big["max_rate"],
            saturated,
            "1 Mbit/s limit, nominal",
            note=f"2,731-frame buffer (SO_RCVBUFFORCE); CPU {at_big['cpu_share']:.0%}, "
            "resolution 15 %, at most 6 trials",
        )


# ------------------------------------------------------------------ HIL guest


def _latest_hil_output() -> tuple[Path, str] | None:
    runs = sorted((ROOT / "tests" / "hil" / ".cache" / "runs").glob("*/out"), reverse=True)
    for out in runs:
        text = out.read_text(errors="replace")
        if "stop latency quiet" in text:
            return out, text
    return None


def section_hil(report: Report, run_guest: bool) -> None:
    attempt: dict[str, Any] = {}
    if run_guest:
        log = Path(tempfile.gettempdir()) / f"compute_hil_{time.strftime('%Y%m%d-%H%M%S')}.log"
        t0 = time.perf_counter()
        with log.open("w") as f:
            proc = subprocess.run(
                [str(ROOT / "tests" / "hil" / "run"), "-k", "daemon_load", "-s"],
                cwd=ROOT,
                stdout=f,
                stderr=subprocess.STDOUT,
                timeout=1200,
                check=False,
            )
        text = log.read_text(errors="replace")
        attempt = {
            "command": "tests/hil/run -k daemon_load -s",
            "exit": proc.returncode,
            "seconds": round(time.perf_counter() - t0),
            "log": str(log),
            "failures": re.findall(r"^E\s+(\w*Error: .*)$", text, re.MULTILINE)[:3],
        }
        try:
            hil = parse_hil(text)
            source = f"this run (tests/hil/run exit {proc.returncode}, log {log})"
        except ValueError:
            text = ""  # no figures: fall back to the latest kept run, and say so
    if not attempt or not text:
        found = _latest_hil_output()
        if found is None:
            report.details["hil"] = {"guest_run": attempt, "source": "no kept run with figures"}
            return
        path, text = found
        hil = parse_hil(text)
        source = f"latest kept run {path.parent.name} (not this run"
        source += ": its guest run printed no latency, see details)" if attempt else "; --hil)"
    report.details["hil"] = {"source": source, "guest_run": attempt, **hil}
    report.add(
        "hil_quiet_over_echo", "HIL stop latency, quiet vcan", "× echo", hil["quiet_over_echo"],
        None, "ratio to the can-utils echo time", ratio=hil["quiet_over_echo"], note=source,
    )
    report.add(
        "hil_loaded_over_echo", "HIL stop latency, loaded vcan", "× echo",
        hil["loaded_over_echo"], None, "ratio to the can-utils echo time",
        ratio=hil["loaded_over_echo"], note=f"{hil['loaded_over_quiet']:.1f} × the quiet bus",
    )


# ------------------------------------------------------------------ main


SECTIONS = ("detector", "replay", "latency", "sustained", "hil")


def run(quick: bool, sections: Iterable[str], hil: bool) -> Report:
    report = Report()
    report.meta = {
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "python": sys.version.split()[0],
        "cores": os.cpu_count(),
        "git": git_commit(dirty=True),
        "quick": quick,
        "command": "python -m bench.compute " + " ".join(sys.argv[1:]),
        "build": _build.describe(),
        "load_start": _load(),
        "section_load": {},
        "section_seconds": {},
    }
    run_section: dict[str, Callable[[], None]] = {
        "detector": lambda: section_detector(report, 2.0 if quick else 20.0, 3 if quick else 7),
        "replay": lambda: section_replay(report, 2.0 if quick else 20.0, 3 if quick else 5),
        "latency": lambda: section_latency(
            report, 10 if quick else 200, 2000 if quick else 10000, 0.6 if quick else 10.0
        ),
        "sustained": lambda: section_sustained(report, 0.6 if quick else 5.0, quick),
        "hil": lambda: section_hil(report, hil),
    }
    for name in sections:
        t0 = time.perf_counter()
        run_section[name]()
        report.meta["section_seconds"][name] = round(time.perf_counter() - t0, 1)
        report.meta["section_load"][name] = _load()
    report.meta["load_end"] = _load()
    bare = report.details.get("sustained", {}).get("points", {}).get("1khz_bare")
    for f in report.figures:
        if f.key == "cpu_share_1khz_pct" and bare is not None:
            # The same load in this run's harness: a bare python-can recv loop at 4,000 frames/s.
            f.baseline, f.baseline_label = bare["cpu_share"] * 100, "bare recv loop, this harness"
            f.ratio = ratio(f.measured, f.baseline)
    return report


def markdown(report: Report) -> str:
    m = report.meta
    lines = [
        f"Measured {m['date']} at {m['git']} (`{m['command']}`), Python {m['python']}, "
        f"{m['cores']} cores shared with other jobs; load average (1/5/15 min) "
        f"{m['load_start']} at the start, {m['load_end']} at the end; {m['build']}.",
        "",
        *table(report),
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="CI smoke: short runs (< 20 s)")
    ap.add_argument("--json", metavar="PATH", help="write the results as JSON")
    ap.add_argument("--md", metavar="PATH", help="write the table as markdown")
    ap.add_argument("--hil", action="store_true", help="boot the HIL guest for its figures")
    ap.add_argument("--only", action="append", choices=SECTIONS, help="run only this section")
    ap.add_argument("--worker", metavar="JSON", help="one sustained-input trial, JSON out")
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(run_worker(json.loads(args.worker))))
        return 0
    sections = args.only or [s for s in SECTIONS if s != "hil" or not args.quick]
    if args.quick and args.hil:
        ap.error("--quick never boots the guest")
    report = run(args.quick, sections, args.hil)
    print("\n".join(table(report)))
    print(
        f"{report.meta['build']}; load average {report.meta['load_start']} → "
        f"{report.meta['load_end']} "
        f"on {report.meta['cores']} cores; sections {report.meta['section_seconds']} s"
    )
    missed = [f.label for f in report.figures if f.met is False]
    print("targets missed: " + (", ".join(missed) if missed else "none"))
    if args.json:
        write_json(Path(args.json), report.as_json())
    if args.md:
        Path(args.md).write_text(markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
