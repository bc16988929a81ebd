"""``vcs-edge sim-bridge``: the simulated robot controller on a real CAN bus (HIL on vcan).

Opens the config's bus (``--channel``/``--interface`` override it), steps the simulator paced to
the wall clock (``--fast``: as fast as possible), sends each cycle's drive and feedforward frames
with ``Armed = 1`` for the whole run, listens for the daemon's stop frame (CRC-checked) and
brakes the simulated robot on the first valid one. At the end ``--json`` prints one line:

    {"event": "sim", "first_contact_t": ..., "stop_frame_t": ..., "detection_time_s": ...,
     "cycles": N, "frames_sent": M, "armed": true}

(with ``"interrupted": true`` when SIGTERM/SIGINT ended it early). Exit codes (the README's
table): 0 the run ended (stop frame or not); 130 a signal ended it early (the summary is still
printed, marked interrupted); 2 bad arguments or config; 3 the bus cannot be opened.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
from typing import Any

from vcs_edge.cli.exits import ExitCode
from vcs_edge.cli.sim_args import add_run_flags, run_duration, run_overrides
from vcs_edge.errors import BusFault, ConfigError


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "sim-bridge",
        help="the simulated robot on a CAN bus: current frames out, stop frame in (extra 'sim')",
        description=(
            "Run a simulator scenario as the robot controller on the config's CAN bus: send the "
            "DBC's drive and feedforward frames every cycle (armed for the whole run) and brake "
            "the simulated robot on the first valid stop frame. For hardware-in-the-loop tests "
            "against 'vcs-edge run' on vcan."
        ),
    )
    parser.add_argument("--config", required=True, metavar="ROBOT.yaml", help="robot config")
    add_run_flags(parser, scenario=None)
    pacing = parser.add_mutually_exclusive_group()
    pacing.add_argument(
        "--realtime",
        dest="realtime",
        action="store_true",
        default=True,
        help="one control cycle per period of the wall clock (default)",
    )
    pacing.add_argument("--fast", dest="realtime", action="store_false", help="as fast as possible")
    parser.add_argument("--channel", help="override bus.channel")
    parser.add_argument("--interface", help="override bus.interface")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    parser.set_defaults(func=_sim_bridge)


def _sim_bridge(args: argparse.Namespace) -> int:
    # SIGTERM/SIGINT end the run early, the summary is still printed; from the start, so that a
    # signal during the simulator's build does not kill the process without one.
    stopping = threading.Event()
    restore: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            restore[sig] = signal.signal(sig, lambda *_: stopping.set())
    try:
        return _bridge(args, stopping)
    finally:
        for sig, handler in restore.items():
            signal.signal(sig, handler)


def _bridge(args: argparse.Namespace, stopping: threading.Event) -> int:
    import can

    from vcs_edge.config import load_config, override_bus
    from vcs_edge.daemon.loop import bus_open_error
    from vcs_edge.sim.bridge import SimBridge, stop_filters
    from vcs_edge.sim.simulation import Simulation

    if not args.rate > 0:
        raise ConfigError(f"--rate must be positive, got {args.rate}")
    config = override_bus(load_config(args.config), interface=args.interface, channel=args.channel)
    duration = run_duration(args)
    sim = Simulation.from_scenario(
        args.scenario, seed=args.seed, rate_hz=args.rate, **run_overrides(args)
    )
    protocol = config.protocol_frames()
    codec = config.codec()
    kwargs = config.bus.bus_kwargs()
    if kwargs.get("interface") == "virtual":
        kwargs["preserve_timestamps"] = True
    # Kernel filters on SocketCAN. Elsewhere python-can filters in software, and a recv(0)
    # then returns None at the first frame filtered out even with more queued: the bridge
    # checks the IDs itself instead.
    filters = stop_filters(protocol) if kwargs.get("interface") == "socketcan" else None
    try:
        bus = can.Bus(ignore_config=True, can_filters=filters, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        raise BusFault(bus_open_error(config.bus.interface, config.bus.channel, exc)) from exc

    try:
        bridge = SimBridge(sim, codec, protocol, bus)
        result = bridge.run(duration, realtime=args.realtime, should_stop=stopping.is_set)
    finally:
        bus.shutdown()

    interrupted = stopping.is_set() and result.cycles < math.ceil(duration * sim.rate_hz - 1e-9)
    if args.json:
        print(json.dumps({**result.as_json(), "interrupted": interrupted}), flush=True)
    else:
        det = result.detection_time_s
        print(
            f"{result.cycles} cycles, {result.frames_sent} frames sent; first contact "
            f"{_fmt(result.first_contact_t)}, stop frame {_fmt(result.stop_frame_t)}, "
            f"detection time {'-' if det is None else f'{det * 1000:.1f} ms'}"
            + (" (interrupted)" if interrupted else ""),
            flush=True,
        )
    if result.send_errors or result.stops_rejected or result.overruns:
        print(
            f"vcs-edge sim-bridge: {result.send_errors} send errors, {result.stops_rejected} "
            f"invalid stop frames, {result.overruns} real-time overruns",
            file=sys.stderr,
        )
    return ExitCode.INTERRUPTED if interrupted else ExitCode.OK


def _fmt(t: float | None) -> str:
    return "-" if t is None else f"t={t:.4f} s"
