"""Daemon stop-path latency and CPU share on the python-can virtual bus.

    python -m bench.daemon_latency            # ~1 min
    python -m bench.daemon_latency --quick    # < 20 s

**Latency**: the real :class:`~vcs_edge.daemon.DaemonLoop` runs on a virtual bus. A thin proxy
around the bus times, for the frame that completes the tripping sample, the interval from
``bus.recv`` returning that frame to ``bus.send`` of the first stop frame returning. Frames are
queued on the bus just before each ``recv`` (no sender thread, so no GIL hand-over in the
measurement); sample time is simulated, so each trial (warm-up, contact, RESET) takes ~0.1 s.
The baseline is a bare python-can echo measured the same way in the same run: ``recv`` returns
a frame, ``send`` of a reply returns.

**CPU share**: the same loop in real time with a controller thread sending 6 joints at 1 kHz
(4 frames per cycle); the loop thread's CPU time over the wall time.
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import can

from vcs_edge.config import RobotConfig, load_config
from vcs_edge.daemon import DaemonLoop
from vcs_edge.frames import Command, CommandCode

ROOT = Path(__file__).resolve().parents[1]


def _config(tmp: Path, channel: str) -> RobotConfig:
    config = load_config(ROOT / "configs" / "ns12.yaml")
    # A generous input timeout: on a shared machine a scheduling stall must not turn the
    # benchmark into a fault test.
    return replace(
        config,
        supervision=replace(config.supervision, input_timeout_s=1.0),
        bus=replace(config.bus, interface="virtual", channel=channel, bitrate=None),
        state=replace(config.state, dir=tmp / "state"),
        events=replace(config.events, dir=tmp / "events"),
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


def daemon_latency(trials: int) -> tuple[list[float], list[float]]:
    with tempfile.TemporaryDirectory() as tmp:
        config = _config(Path(tmp), "bench-lat")
        script = _Script(config)
        ref: list[DaemonLoop] = []
        proxy: list[_TimingBus] = []

        def factory(cfg: RobotConfig, filters: list[Any]) -> Any:
            inner = can.Bus(
                interface="virtual", channel="bench-lat", ignore_config=True, can_filters=filters
            )
            feeder = can.Bus(
                interface="virtual",
                channel="bench-lat",
                ignore_config=True,
                preserve_timestamps=True,
            )
            proxy.append(_TimingBus(inner, feeder, script, trials, ref))
            return proxy[-1]

        loop = DaemonLoop(config, bus_factory=factory)
        ref.append(loop)
        loop.run()
        return proxy[0].latencies, proxy[0].cpu


def echo_latency(n: int) -> list[float]:
    rx = can.Bus(interface="virtual", channel="bench-echo", ignore_config=True)
    tx = can.Bus(interface="virtual", channel="bench-echo", ignore_config=True)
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


def cpu_share(seconds: float) -> tuple[float, int]:
    """Loop-thread CPU time / wall time at 1 kHz x 6 joints, and the cycles sent."""
    with tempfile.TemporaryDirectory() as tmp:
        config = _config(Path(tmp), "bench-cpu")
        loop = DaemonLoop(config)
        plc = can.Bus(interface="virtual", channel="bench-cpu", ignore_config=True)
        codec = config.codec()
        frames = [
            codec.encode_cycle([0.5 + 0.01 * (k % 5)] * 6, [0.5] * 6, counter=k) for k in range(64)
        ]
        result: dict[str, float] = {}
        runner = threading.Thread(target=loop.run)
        runner.start()
        time.sleep(0.5)
        clock = time.pthread_getcpuclockid(runner.ident or 0)
        cpu0 = time.clock_gettime(clock)
        t0 = time.perf_counter()
        k = 0
        while time.perf_counter() - t0 < seconds:
            for m in frames[k % 64]:
                plc.send(m)
            k += 1
            delay = t0 + k * 0.001 - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        result["cpu"] = time.clock_gettime(clock) - cpu0
        result["wall"] = time.perf_counter() - t0
        loop.request_stop()
        runner.join()
        plc.shutdown()
        return result["cpu"] / result["wall"], k


def _pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer trials (< 20 s)")
    args = ap.parse_args(argv)
    logging.disable(logging.CRITICAL)  # the stop path logs a warning per trial
    trials = 40 if args.quick else 200
    lat, lat_cpu = daemon_latency(trials)
    echo = echo_latency(2000 if args.quick else 10000)
    share, cycles = cpu_share(4.0 if args.quick else 20.0)
    print(f"stop-path latency on the virtual bus ({len(lat)} collisions; recv -> stop sent):")
    for name, v in (
        ("daemon (wall time)", lat),
        ("daemon (thread CPU time)", lat_cpu),
        ("python-can echo baseline", echo),
    ):
        print(
            f"  {name:26} p50 {statistics.median(v) * 1e6:7.1f} us   "
            f"p99 {_pct(v, 0.99) * 1e6:7.1f} us   max {max(v) * 1e6:7.1f} us"
        )
    load = os.getloadavg()[0]
    print(f"(load average {load:.1f} on {os.cpu_count()} cores while measuring)")
    print(
        f"CPU share at 1 kHz x 6 joints (4 frames/cycle, {cycles} cycles): "
        f"{share * 100:.1f} % of one core (loop thread)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
