"""Daemon stop-path latency on the python-can virtual bus, and its CPU share at 1 kHz.

    python -m bench.daemon_latency            # ~1.5 min
    python -m bench.daemon_latency --quick    # < 30 s

**Latency**: the real :class:`~vcs_edge.daemon.DaemonLoop` runs on a virtual bus. A thin proxy
around the bus times, for the frame that completes the tripping sample, the interval from
``bus.recv`` returning that frame to ``bus.send`` of the first stop frame returning. Frames are
queued on the bus just before each ``recv`` (no sender thread, so no GIL hand-over in the
measurement); sample time is simulated, so each trial (warm-up, contact, RESET) takes ~0.1 s.
The baseline is a bare python-can echo measured the same way in the same run: ``recv`` returns
a frame, ``send`` of a reply returns.

**CPU share**: the same loop in real time with a controller thread sending 6 joints at 1 kHz
(4 frames per cycle) on the virtual bus; the loop thread's own CPU time (its POSIX thread CPU
clock) over the wall time, the part of it inside ``bus.recv`` (two ``time.thread_time`` calls
per ``recv``, ~0.5 % of a core), the sender thread's CPU and this process's total. The
loop's share includes the virtual bus's ``recv`` (a locked queue), the daemon's cost on that
bus; SocketCAN's is measured by the HIL suite (docs/testing.md).
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import tempfile
import threading
import time
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import can

from bench.common import free_port, percentile, virtual_bus, virtual_config, write_json
from vcs_edge.config import MetricsConfig, RobotConfig
from vcs_edge.daemon import DaemonLoop
from vcs_edge.frames import Command, CommandCode


def latency_config(tmp: Path, channel: str, metrics_port: int | None = None) -> RobotConfig:
    config = virtual_config(tmp, channel)
    # A generous input timeout: on a shared machine a scheduling stall must not turn the
    # benchmark into a fault test.
    return replace(
        config,
        metrics=MetricsConfig(listen=None if metrics_port is None else ("127.0.0.1", metrics_port)),
        supervision=replace(config.supervision, input_timeout_s=1.0),
    )


class _Script:
    """Frames for trial after trial: warm-up, a contact on joint 2, a RESET once stopped."""

    def __init__(self, config: RobotConfig) -> None:
        self.codec = config.codec()
        self.protocol = config.protocol_frames()
        self.k = 0
        self.t = 0.0
        self.cmd = 0
        self.stopped = False

    def cycle(self, contact: bool) -> list[can.Message]:
        self.k += 1
        self.t += 0.001
        meas = [0.5] * 6
        if contact:
            meas[1] = 6.0
        msgs = self.codec.encode_cycle(meas, [0.5] * 6, counter=self.k, t=self.t)
        for m in msgs:
            m.timestamp = self.t
        return msgs

    def trial(self) -> list[can.Message]:
        out: list[can.Message] = []
        for i in range(700):
            out += self.cycle(contact=i >= 600)
        return out

    def reset(self) -> can.Message:
        self.cmd = (self.cmd + 1) % 16
        return self.protocol.encode_command(Command(CommandCode.RESET, 0, self.cmd))


class _TimingBus:
    """Proxy bus: queues scripted frames, times recv -> first stop frame sent."""

    def __init__(
        self,
        inner: can.BusABC,
        feeder: can.BusABC,
        script: _Script,
        trials: int,
        loop_ref: list[DaemonLoop],
    ) -> None:
        self.inner, self.feeder, self.script = inner, feeder, script
        self.trials = trials
        self.loop_ref = loop_ref
        self.pending: list[can.Message] = []
        self.t_recv: float | None = None
        self.latencies: list[float] = []
        self.cpu: list[float] = []  # thread CPU time on the same path (no preemption in it)
        self.cpu_recv = 0.0
        self.after_stop = -1

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if not self.pending:
            if len(self.latencies) >= self.trials:
                self.loop_ref[0].request_stop()
            else:
                self.pending = self.script.trial()
        if self.after_stop == 0:
            self.feeder.send(self.script.reset())
            self.pending = self.script.trial()
        if self.after_stop >= 0:
            self.after_stop -= 1
        if self.pending:
            self.feeder.send(self.pending.pop(0))
        msg = self.inner.recv(timeout)
        # Only a stop sent while handling a received frame is a stop-path measurement.
        self.t_recv = time.perf_counter() if msg is not None else None
        self.cpu_recv = time.thread_time()
        return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        # The first copy of a COLLISION stop (RepeatIndex 0, Reason 1).
        if msg.arbitration_id == 0x080 and msg.data[1] >> 4 == 0 and msg.data[4] == 1:
            if self.t_recv is not None:
                self.latencies.append(time.perf_counter() - self.t_recv)
                self.cpu.append(time.thread_time() - self.cpu_recv)
            self.pending = []
            self.after_stop = 5

    def shutdown(self) -> None:
        self.inner.shutdown()
        self.feeder.shutdown()


def daemon_latency(trials: int, metrics_port: int | None = None) -> tuple[list[float], list[float]]:
    with tempfile.TemporaryDirectory() as tmp:
        config = latency_config(Path(tmp), "bench-lat", metrics_port)
        script = _Script(config)
        ref: list[DaemonLoop] = []
        proxy: list[_TimingBus] = []

        def factory(cfg: RobotConfig, filters: list[Any]) -> Any:
            inner = virtual_bus("bench-lat", can_filters=filters)
            feeder = virtual_bus("bench-lat", preserve_timestamps=True)
            proxy.append(_TimingBus(inner, feeder, script, trials, ref))
            return proxy[-1]

        loop = DaemonLoop(config, bus_factory=factory)
        ref.append(loop)
        loop.run()
        return proxy[0].latencies, proxy[0].cpu


def echo_latency(n: int) -> list[float]:
    rx, tx = virtual_bus("bench-echo"), virtual_bus("bench-echo")
    reply = can.Message(arbitration_id=0x080, is_extended_id=False, data=bytes(5))
    frame = can.Message(arbitration_id=0x101, is_extended_id=False, data=bytes(8))
    out = []
    try:
        for _ in range(n):
            tx.send(frame)
            msg = rx.recv(1.0)
            t0 = time.perf_counter()
            assert msg is not None
            rx.send(reply)
            out.append(time.perf_counter() - t0)
            tx.recv(0)
    finally:
        rx.shutdown()
        tx.shutdown()
    return out


@dataclass(frozen=True)
class CpuShare:
    """Shares of one core over the wall time of a :func:`cpu_breakdown` run."""

    loop: float  # the daemon's loop thread: its thread CPU clock
    recv: float  # of which inside bus.recv
    sender: float  # the controller thread
    process: float  # this process, all threads (the sender's too)
    cycles: int
    seconds: float


class _RecvTimer:
    """Proxy bus: adds up the loop thread's CPU time inside ``recv``."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.cpu = 0.0

    def recv(self, timeout: float | None = None) -> can.Message | None:
        t0 = time.thread_time()
        msg = self.inner.recv(timeout)
        self.cpu += time.thread_time() - t0
        return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def shutdown(self) -> None:
        self.inner.shutdown()


def _cycles(config: RobotConfig, counters: range) -> list[list[can.Message]]:
    """A quiet 6-joint cycle per counter: I a little off I_DM, never a trip."""
    codec = config.codec()
    return [codec.encode_cycle([0.5 + 0.01 * (k % 5)] * 6, [0.5] * 6, counter=k) for k in counters]


def _paced(seconds: float, send_cycle: Callable[[int], None]) -> int:
    """Send cycle after cycle at 1 kHz for ``seconds``; the number of cycles sent."""
    t0 = time.perf_counter()
    k = 0
    while time.perf_counter() - t0 < seconds:
        send_cycle(k)
        k += 1
        delay = t0 + k * 0.001 - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    return k


def cpu_breakdown(seconds: float) -> CpuShare:
    """Run the real loop for ``seconds`` at 1 kHz x 6 joints on the virtual bus, a controller
    thread sending, and measure who spends what."""
    with tempfile.TemporaryDirectory() as tmp:
        config = latency_config(Path(tmp), "bench-cpu")
        timers: list[_RecvTimer] = []

        def factory(cfg: RobotConfig, filters: list[Any]) -> Any:
            timers.append(_RecvTimer(virtual_bus("bench-cpu", can_filters=filters)))
            return timers[-1]

        loop = DaemonLoop(config, bus_factory=factory)
        runner = threading.Thread(target=loop.run, name="daemon-loop")
        plc = virtual_bus("bench-cpu")
        frames = _cycles(config, range(64))
        runner.start()
        time.sleep(0.5)
        clock = time.pthread_getcpuclockid(runner.ident or 0)
        recv0 = sum(t.cpu for t in timers)
        cpu0, proc0, t0 = time.clock_gettime(clock), time.process_time(), time.perf_counter()
        sender0 = time.thread_time()

        def send_cycle(k: int) -> None:
            for m in frames[k % 64]:
                plc.send(m)

        cycles = _paced(seconds, send_cycle)
        sender = time.thread_time() - sender0
        cpu = time.clock_gettime(clock) - cpu0
        proc = time.process_time() - proc0
        wall = time.perf_counter() - t0
        recv = sum(t.cpu for t in timers) - recv0
        loop.request_stop()
        runner.join()
        plc.shutdown()
        return CpuShare(cpu / wall, recv / wall, sender / wall, proc / wall, cycles, wall)


_SCRAPER = """
import sys, time, urllib.request
url, period = sys.argv[1], float(sys.argv[2])
n = 0
while True:
    try:
        with urllib.request.urlopen(url, timeout=1.0) as r:
            r.read()
        n += 1
    except OSError:
        pass
    time.sleep(period)
"""


class _ReplayBus(can.BusABC):
    """Pre-encoded frames, handed out as fast as the loop takes them; then the loop stops."""

    def __init__(self, frames: list[can.Message], loop_ref: list[DaemonLoop]) -> None:
        self.frames = frames
        self.i = 0
        self.warmup = min(400, len(frames) // 4)
        self.cpu_start = 0.0
        self.cpu_end: float | None = None
        self.loop_ref = loop_ref
        self.channel_info = "replay"
        super().__init__(channel="replay")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.i >= len(self.frames):
            if self.cpu_end is None:
                self.cpu_end = time.thread_time()
            self.loop_ref[0].request_stop()
            return None, True
        if self.i == self.warmup:  # the loop's start-up (state load, gc.collect) is not counted
            self.cpu_start = time.thread_time()
        msg = self.frames[self.i]
        self.i += 1
        return msg, True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass


def _frame_cpu_us(cycles: int, with_metrics: bool) -> float:
    """The real loop's thread CPU per frame over ``cycles`` cycles of 4 frames (no waiting:
    the bus hands frames out at once). With metrics: the endpoint up, never published (its cost
    per publication is measured apart), so the figure is the per-frame and per-sample part."""
    with tempfile.TemporaryDirectory() as tmp:
        config = latency_config(Path(tmp), "bench-frames", 0 if with_metrics else None)
        config = replace(config, metrics=replace(config.metrics, interval_s=1e9))
        frames = []
        for k, cycle in enumerate(_cycles(config, range(1, cycles + 1)), 1):
            for m in cycle:
                m.timestamp = k * 0.001
            frames += cycle
        ref: list[DaemonLoop] = []
        bus = _ReplayBus(frames, ref)
        loop = DaemonLoop(config, bus_factory=lambda c, f: bus)
        ref.append(loop)
        loop.run()
        assert bus.cpu_end is not None
        return (bus.cpu_end - bus.cpu_start) / (len(frames) - bus.warmup) * 1e6


def _publish_and_scrape_cpu_us(n: int) -> tuple[float, float, int]:
    """(µs of loop CPU per publication, µs of the server thread's CPU per scrape over HTTP,
    series per scrape), on a daemon that has learned and tripped (every series present)."""
    from vcs_edge.daemon.lockstep import LockStep, private_channel
    from vcs_edge.daemon.telemetry import Telemetry
    from vcs_edge.metrics.exporter import Exporter

    with tempfile.TemporaryDirectory() as tmp:
        config = latency_config(Path(tmp), private_channel("bench-publish"))
        with LockStep(config) as rig:
            daemon = rig.start(0.0)
            for m in _Script(config).trial():
                rig.controller.send(m)
                rig.pump(m.timestamp)
        tele = Telemetry(daemon, Exporter("bench", ("127.0.0.1", 0)), 0.25)
        tele.start(0.0)
        try:
            publish = []
            for i in range(n):
                t0 = time.thread_time()
                tele.publish(float(i))
                publish.append(time.thread_time() - t0)
            thread = tele.exporter._thread
            assert thread is not None and thread.ident is not None
            clock = time.pthread_getcpuclockid(thread.ident)
            url = f"http://127.0.0.1:{tele.exporter.port}/metrics"
            body = urllib.request.urlopen(url, timeout=5).read().decode()
            series = sum(1 for line in body.splitlines() if line and not line.startswith("#"))
            c0 = time.clock_gettime(clock)
            for _ in range(n):
                urllib.request.urlopen(url, timeout=5).read()
            scrape = (time.clock_gettime(clock) - c0) / n
        finally:
            tele.close()
    return statistics.median(publish) * 1e6, scrape * 1e6, series


def metrics_cost(repeats: int, cycles: int, trials: int, scrape_hz: float) -> dict[str, Any]:
    """What the metrics endpoint costs the daemon (issue 13), part by part, each measured as
    CPU time (not wall time: the figure must not move with the machine's other load):

    * per frame: the real loop's thread CPU per frame, endpoint on against off, interleaved
      ``repeats`` times, times 4,000 frames/s (1 kHz x 4 frames). The fastest run of each: on
      this shared machine the spread between runs (±5 µs) is larger than the difference, and the
      least disturbed run is the one that measures the code;
    * per publication: the snapshot, ``1/interval_s`` = 4 times a second;
    * per scrape: the endpoint's server thread, at Prometheus's 15 s and at ``vcs-edge top``'s
      4 Hz.

    And the stop-path latency, endpoint on (scraped at ``scrape_hz`` by another process)
    against off, interleaved."""
    import subprocess
    import sys

    frame = {"off": [], "on": []}  # type: dict[str, list[float]]
    latency = {"off": [], "on": []}  # type: dict[str, list[float]]
    for _ in range(repeats):
        for mode in ("off", "on"):
            frame[mode].append(_frame_cpu_us(cycles, mode == "on"))
    for _ in range(3):
        for mode in ("off", "on"):
            port = free_port() if mode == "on" else None
            scraper = None
            if port is not None:
                url = f"http://127.0.0.1:{port}/metrics"
                scraper = subprocess.Popen(
                    [sys.executable, "-c", _SCRAPER, url, str(1.0 / scrape_hz)]
                )
            try:
                latency[mode].extend(daemon_latency(trials, port)[0])
            finally:
                if scraper is not None:
                    scraper.kill()
                    scraper.wait()
    publish_us, scrape_us, series = _publish_and_scrape_cpu_us(200)
    off, on = min(frame["off"]), min(frame["on"])
    per_frame_pp = (on - off) * 4000 / 1e4  # µs per frame x frames/s -> % of a core
    publish_pp = publish_us * 4 / 1e4
    out: dict[str, Any] = {
        "repeats": repeats,
        "cycles": cycles,
        "frame_cpu_us": {
            "off": off,
            "on": on,
            "off_median": statistics.median(frame["off"]),
            "on_median": statistics.median(frame["on"]),
            "off_runs": frame["off"],
            "on_runs": frame["on"],
        },
        "publish_cpu_us": publish_us,
        "scrape_cpu_us": scrape_us,
        "series_per_scrape": series,
        "cpu_pp": {
            "per_frame": per_frame_pp,
            "publish": publish_pp,
            "scrape_prometheus_15s": scrape_us / 15 / 1e4,
            "scrape_top_4hz": scrape_us * 4 / 1e4,
        },
        "latency_scrape_hz": scrape_hz,
    }
    out["cpu_pp"]["total_prometheus"] = (
        per_frame_pp + publish_pp + out["cpu_pp"]["scrape_prometheus_15s"]
    )
    out["cpu_pp"]["total_with_top"] = per_frame_pp + publish_pp + out["cpu_pp"]["scrape_top_4hz"]
    for mode, values in latency.items():
        out[f"stop_latency_{mode}"] = {
            "n": len(values),
            "p50_us": statistics.median(values) * 1e6,
            "p99_us": percentile(values, 0.99) * 1e6,
        }
    out["load_average"] = os.getloadavg()[0]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer trials, shorter CPU runs (< 30 s)")
    ap.add_argument(
        "--metrics-cost",
        action="store_true",
        help="only the cost of the metrics endpoint: on against off, interleaved",
    )
    ap.add_argument(
        "--scrape-hz",
        type=float,
        default=4.0,
        help="with --metrics-cost: the scraper's rate during the latency runs (4, top's)",
    )
    ap.add_argument("--json", metavar="PATH", help="with --metrics-cost: write the figures there")
    args = ap.parse_args(argv)
    logging.disable(logging.CRITICAL)  # the stop path logs a warning per trial
    if args.metrics_cost:
        return _print_metrics_cost(args)
    trials = 40 if args.quick else 200
    lat, lat_cpu = daemon_latency(trials)
    echo = echo_latency(2000 if args.quick else 10000)
    share = cpu_breakdown(4.0 if args.quick else 20.0)
    print(f"stop-path latency on the virtual bus ({len(lat)} collisions; recv -> stop sent):")
    for name, v in (
        ("daemon (wall time)", lat),
        ("daemon (thread CPU time)", lat_cpu),
        ("python-can echo baseline", echo),
    ):
        print(
            f"  {name:26} p50 {statistics.median(v) * 1e6:7.1f} us   "
            f"p99 {percentile(v, 0.99) * 1e6:7.1f} us   max {max(v) * 1e6:7.1f} us"
        )
    load = os.getloadavg()[0]
    print(f"(load average {load:.1f} on {os.cpu_count()} cores while measuring)")
    print(
        f"CPU share at 1 kHz x 6 joints (4 frames/cycle), % of one core: loop thread "
        f"{share.loop * 100:5.1f} %  (in recv {share.recv * 100:4.1f} %, the rest "
        f"{(share.loop - share.recv) * 100:4.1f} %)   sender thread {share.sender * 100:4.1f} %"
        f"   this process {share.process * 100:5.1f} %   ({share.cycles} cycles)"
    )
    return 0


def _print_metrics_cost(args: argparse.Namespace) -> int:
    repeats, cycles, trials = (3, 2000, 40) if args.quick else (15, 3000, 200)
    r = metrics_cost(repeats, cycles, trials, args.scrape_hz)
    f, pp = r["frame_cpu_us"], r["cpu_pp"]
    print(f"metrics endpoint cost, CPU time (load average {r['load_average']:.1f}):")
    print(
        f"  loop CPU per frame, fastest of {repeats} interleaved runs of {cycles} cycles: off "
        f"{f['off']:.2f} us, on {f['on']:.2f} us -> {pp['per_frame']:+.2f} points at 4000 "
        f"frames/s (medians {f['off_median']:.1f} / {f['on_median']:.1f} us)"
    )
    print(
        f"  snapshot {r['publish_cpu_us']:.0f} us x 4/s -> {pp['publish']:.2f} points;  "
        f"scrape ({r['series_per_scrape']} series) {r['scrape_cpu_us']:.0f} us of the server "
        f"thread: every 15 s {pp['scrape_prometheus_15s']:.3f} points, at 4 Hz (top) "
        f"{pp['scrape_top_4hz']:.2f} points"
    )
    print(
        f"  total: {pp['total_prometheus']:+.2f} points of a core with Prometheus, "
        f"{pp['total_with_top']:+.2f} with vcs-edge top running"
    )
    for mode in ("off", "on"):
        lat = r[f"stop_latency_{mode}"]
        print(
            f"  stop latency, metrics {mode:3} (scraped at {args.scrape_hz:g} Hz when on): "
            f"p50 {lat['p50_us']:6.1f} us  p99 {lat['p99_us']:6.1f} us  ({lat['n']} stops)"
        )
    if args.json:
        write_json(Path(args.json), r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
