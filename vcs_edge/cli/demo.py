"""``vcs-edge demo``: the simulated arm and the edge daemon on python-can's virtual bus, in one
process, in lock-step.

Per control cycle: the simulator steps; the bridge sends the cycle's drive and feedforward frames
onto the virtual bus; the daemon handles each frame in order (``now`` = simulated time) and polls
its timers; the bridge reads any stop frame (CRC-checked) and brakes the simulated robot; a PLC
on the same bus reads the daemon's status frames. Nothing depends on thread scheduling, so the
outcome is the same on every run and machine.

The run is the paper's left→right experiment (``paper-left-right-eos``): the PLC sends ADAPT_REQ
as a command frame before the first cycle, the daemon learns its sensitivity over three
collision-free work cycles, applies it (the set service), and in the fourth cycle the tool hits a
15 kg cardboard box. See docs/demo.md.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vcs_edge.cli.exits import ExitCode
from vcs_edge.errors import ConfigError

if TYPE_CHECKING:
    from vcs_edge.pipeline import Step

DEFAULT_SCENARIO = "paper-left-right-eos"
DEFAULT_OUT_DIR = "vcs-edge-demo"
PLOT_NAME = "demo-event.png"


Emit = Callable[[dict[str, Any]], None]


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="simulated arm + edge daemon on a virtual CAN bus: learn, collide, stop",
        description=(
            "Run the simulated NS 12-class arm and the vcs-edge daemon in one process on "
            "python-can's virtual bus, in lock-step: the daemon learns its sensitivity over three "
            "collision-free cycles (ADAPT_REQ sent as a command frame), then the arm hits a "
            "cardboard box and the daemon's stop frame brakes it. Prints the timeline and writes "
            "the event file and its plot. Exit 0 when the run completed, whatever was detected (a "
            "warning says when the outcome is not the scenario's: --strict makes it exit 2); 130 "
            "on Ctrl-C, with the partial summary."
        ),
    )
    parser.add_argument(
        "--config",
        metavar="ROBOT.yaml",
        help="robot config (default: the packaged ns12.yaml); its bus, state and event "
        "directories are replaced by the demo's",
    )
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO, help=f"preset ({DEFAULT_SCENARIO})")
    parser.add_argument("--seed", type=int, default=0, help="sensor-noise seed (0)")
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate, Hz (1000)")
    parser.add_argument(
        "--out-dir",
        default=DEFAULT_OUT_DIR,
        help=f"where the event file and the plot go (default ./{DEFAULT_OUT_DIR}/)",
    )
    parser.add_argument(
        "--plot-out", metavar="PATH", help=f"the event plot (default OUT_DIR/{PLOT_NAME})"
    )
    parser.add_argument("--no-plot", action="store_true", help="do not draw the event plot")
    parser.add_argument(
        "--json", action="store_true", help="one JSON line per timeline event, then a summary"
    )
    parser.add_argument(
        "--strict",
        action="store_true",
        help="exit 2 when a warning says the run went wrong (a collision not detected, a stop "
        "before the contact, a learning that never finished)",
    )
    parser.add_argument(
        "--metrics",
        metavar="HOST:PORT",
        help="serve the daemon's Prometheus metrics there during the run (docs/daemon.md)",
    )
    parser.add_argument(
        "--pace",
        type=float,
        metavar="X",
        help="run the lock-step at X times real time (default: as fast as it goes)",
    )
    parser.add_argument(
        "--hold",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="with --metrics: keep serving this long after the run (Ctrl-C ends it early)",
    )
    parser.set_defaults(func=_demo)


# --- the packaged config ---------------------------------------------------------------------


@contextmanager
def packaged_config() -> Iterator[Path]:
    """The ns12.yaml (and its DBC) shipped in ``vcs_edge/data/``, as a file path."""
    data = resources.files("vcs_edge") / "data"
    with resources.as_file(data) as directory:
        path = Path(directory) / "ns12.yaml"
        if not path.is_file():
            raise ConfigError("the packaged config is missing (reinstall vcs-edge)", path=str(path))
        yield path


# --- the run ---------------------------------------------------------------------------------


@dataclass
class DemoOutcome:
    first_contact_t: float | None = None
    stop_frame_t: float | None = None
    detection_time_s: float | None = None
    joints: list[int] = field(default_factory=list)
    stop_data: bytes | None = None
    event_file: Path | None = None
    peak_force: float = 0.0
    force_at_stop: float | None = None
    cycles: int = 0
    frames_sent: int = 0
    interrupted: bool = False
    learning_finished: bool = False
    learning: list[dict[str, Any]] = field(default_factory=list)
    """Per joint at the end: the learned Coll_ident, the applied bias, which decided."""


def run_demo(
    config_path: Path,
    *,
    scenario: str = DEFAULT_SCENARIO,
    seed: int = 0,
    rate_hz: float = 1000.0,
    out_dir: Path,
    emit: Emit,
    metrics: tuple[str, int] | None = None,
    pace: float | None = None,
    hold_s: float = 0.0,
    on_sample: Callable[[Step], object] | None = None,
) -> DemoOutcome:
    """The lock-step run; ``emit`` gets each timeline event as it happens. ``metrics``: serve
    the daemon's endpoint there (an ``endpoint`` event gives its URL), for ``hold_s`` more after
    the run; ``pace``: X times real time; ``on_sample``: the daemon's
    :attr:`~vcs_edge.daemon.Daemon.on_sample`."""
    from vcs_edge.config import EVENT_WINDOW_MAX_S, load_config
    from vcs_edge.daemon.lockstep import LockStep, private_channel
    from vcs_edge.detector import SensitivityState
    from vcs_edge.eventfile import iter_events
    from vcs_edge.frames import (
        Command,
        CommandCode,
        CommandResult,
        FrameRejected,
    )
    from vcs_edge.sim.bridge import SimBridge
    from vcs_edge.sim.scenarios import default_duration
    from vcs_edge.sim.simulation import Simulation

    base = load_config(config_path)
    duration = default_duration(scenario)
    sim = Simulation.from_scenario(scenario, seed=seed, rate_hz=rate_hz)
    events_dir = out_dir / "events"
    events_dir.mkdir(parents=True, exist_ok=True)
    before = {p for p, _ in iter_events(events_dir)}
    channel = private_channel("vcs-edge-demo")
    outcome = DemoOutcome()

    with ExitStack() as stack:
        state_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="vcs-edge-demo-")))
        config = replace(
            base,
            bus=replace(base.bus, interface="virtual", channel=channel, bitrate=None),
            state=replace(base.state, dir=state_dir),
            # The event window covers the whole run: learning, set and the collision in one plot.
            events=replace(base.events, dir=events_dir, pre_s=min(duration, EVENT_WINDOW_MAX_S)),
        )
        protocol = config.protocol_frames()

        rig = stack.enter_context(LockStep(config))
        plc_bus = rig.node(preserve_timestamps=True)
        status_key = (protocol.status.frame_id, protocol.status.is_extended)
        daemon = rig.daemon
        daemon.on_sample = on_sample
        bridge = SimBridge(sim, config.codec(), protocol, rig.controller)
        telemetry = None
        if metrics is not None:
            from vcs_edge.daemon.telemetry import Telemetry
            from vcs_edge.metrics.exporter import Exporter

            telemetry = Telemetry(daemon, Exporter(config.robot.name, metrics), 0.1)
            stack.callback(telemetry.close)
            rig.telemetry = telemetry
        pump = rig.pump  # the daemon's time is simulated; telemetry times its calls

        learning = set_done = False
        bias_generation: int | None = None

        def plc(now: float) -> None:
            nonlocal learning, set_done, bias_generation
            while (msg := plc_bus.recv(0)) is not None:
                if (msg.arbitration_id, msg.is_extended_id) != status_key:
                    continue
                try:
                    status = protocol.decode_status(msg)
                except FrameRejected:
                    continue
                if bias_generation is None:
                    bias_generation = status.bias_generation
                if status.last_command_result is CommandResult.REFUSED:
                    raise RuntimeError("the daemon refused ADAPT_REQ")
                learns = status.sensitivity in (SensitivityState.INIT, SensitivityState.LEARNING)
                if learns and not learning:
                    learning = True
                    det = config.detector
                    ev: dict[str, Any] = {"event": "learning", "t": round(now, 6)}
                    if det.learning_time_s is None:
                        ev["cycles"] = det.learning_cycles
                    else:
                        ev["seconds"] = det.learning_time_s
                    emit(ev)
                if learning and not set_done and status.bias_generation != bias_generation:
                    set_done = True
                    emit(
                        {
                            "event": "set",
                            "t": round(now, 6),
                            "bias_generation": status.bias_generation,
                            "joints": _learning(daemon, config),
                        }
                    )

        rig.start(0.0)
        if telemetry is not None:
            telemetry.start(time.perf_counter())
            host, _ = telemetry.exporter.listen
            emit(
                {
                    "event": "endpoint",
                    "t": 0.0,
                    "url": f"http://{host}:{telemetry.exporter.port}/metrics",
                }
            )
        # The PLC asks for the learning through the bus, as a real one would.
        plc_bus.send(protocol.encode_command(Command(CommandCode.ADAPT_REQ, 0, counter=1)))
        pump(0.0)
        plc(0.0)

        n = round(duration * sim.rate_hz)
        end_after_stop = config.events.post_s + 2.0 * sim.period
        try:
            _lock_step(n, bridge, sim, pump, plc, emit, protocol, end_after_stop, pace)
        except KeyboardInterrupt:
            outcome.interrupted = True
        daemon.shutdown(sim.t)
        if telemetry is not None and not outcome.interrupted and hold_s > 0.0:
            emit({"event": "hold", "t": round(sim.t, 6), "seconds": hold_s})
            end = time.perf_counter() + hold_s
            try:
                while (wall := time.perf_counter()) < end:
                    telemetry.iteration(None, wall, rig.stop_sent_at)
                    time.sleep(min(0.1, max(0.0, end - wall)))
            except KeyboardInterrupt:
                pass  # the run is complete: Ctrl-C only ends the hold
        outcome.learning = _learning(daemon, config)
        outcome.learning_finished = set_done

    result = bridge.result()
    outcome.first_contact_t = result.first_contact_t
    outcome.stop_frame_t = result.stop_frame_t
    outcome.detection_time_s = result.detection_time_s
    outcome.joints = result.joints
    outcome.stop_data = result.stop_data
    outcome.cycles = result.cycles
    outcome.frames_sent = result.frames_sent
    outcome.peak_force = sim.result.peak_force
    outcome.force_at_stop = sim.result.force_at_stop
    new = [p for p, meta in iter_events(events_dir) if p not in before and meta is not None]
    collisions = [p for p in new if p.name.endswith("-collision.npz")]
    if collisions or new:
        outcome.event_file = (collisions or new)[0]
    return outcome


def _lock_step(
    n: int,
    bridge: Any,
    sim: Any,
    pump: Callable[[float], None],
    plc: Callable[[float], None],
    emit: Emit,
    protocol: Any,
    end_after_stop: float,
    pace: float | None = None,
) -> None:
    """The cycles of the run: simulator, frames, daemon, stop frame, PLC, in that order;
    with ``pace``, each cycle waits for its time at ``pace`` times real time."""
    contact = False
    wall0 = time.perf_counter()
    for _ in range(n):
        bridge.step()
        now = sim.t
        if pace is not None:
            ahead = wall0 + now / pace - time.perf_counter()
            if ahead > 0.0:
                time.sleep(ahead)
        pump(now)
        stop = bridge.receive(0.0)
        plc(now)
        first = sim.result.first_contact_t
        if first is not None and not contact:
            contact = True
            emit({"event": "contact", "t": round(first, 6)})
        if stop is not None:
            assert bridge.stop_data is not None
            emit(
                {
                    "event": "stop",
                    "t": round(now, 6),
                    "reason": stop.reason.name,
                    "joints": bridge.result().joints,
                    "counter": stop.counter,
                    "frame_id": protocol.stop.frame_id,
                    "data": bridge.stop_data.hex(),
                }
            )
        if bridge.stop_frame_t is not None and now >= bridge.stop_frame_t + end_after_stop:
            break


def _learning(daemon: Any, config: Any) -> list[dict[str, Any]]:
    """Per joint: the learned Coll_ident, the applied bias and which value decided it."""
    from vcs_edge.learning import joint_learning

    last = daemon.last_decision
    joints = joint_learning(
        daemon.detector.export_state(), config.detector, None if last is None else last.coll_bias
    )
    return [j.as_json() for j in joints]


# --- the command -----------------------------------------------------------------------------


class _Timeline:
    """Readable lines for a person, or JSON lines for a script."""

    def __init__(self, as_json: bool) -> None:
        self.as_json = as_json

    def __call__(self, ev: dict[str, Any]) -> None:
        if self.as_json:
            print(json.dumps(ev), flush=True)
            return
        kind, t = ev["event"], ev["t"]
        if kind == "learning":
            span = (
                f"{ev['cycles']} collision-free cycles"
                if "cycles" in ev
                else (f"{ev['seconds']:g} s")
            )
            text = f"learning: ADAPT_REQ accepted; Coll_bias is learned over {span}"
        elif kind == "set":
            text = (
                f"set: the learned sensitivity is applied (bias generation "
                f"{ev['bias_generation']}), per joint [A]:\n" + "\n".join(_table(ev["joints"]))
            )
        elif kind == "contact":
            text = "first contact: the arm touches the obstacle (simulator ground truth)"
        elif kind == "endpoint":
            text = f"metrics: {ev['url']}"
        elif kind == "hold":
            text = f"the run is over; metrics stay up for {ev['seconds']:g} s (Ctrl-C ends it)"
        elif kind == "stop":
            data = bytes.fromhex(ev["data"])
            hexed = " ".join(f"{b:02X}" for b in data)
            joints = ",".join(str(j) for j in ev["joints"]) or "-"
            text = (
                f"stop frame read back from the bus: 0x{ev['frame_id']:03X} [{len(data)}] "
                f"{hexed} ({ev['reason']}, joints {joints}, CRC ok); the robot brakes"
            )
        else:
            text = kind
        print(f"  t = {t:7.3f} s  {text}", flush=True)


def _demo(args: argparse.Namespace) -> int:
    from vcs_edge.sim.scenarios import scenario as lookup

    if not args.rate > 0:
        raise ConfigError(f"--rate must be positive, got {args.rate}")
    if args.pace is not None and not args.pace > 0:
        raise ConfigError(f"--pace must be positive, got {args.pace}")
    if not args.hold >= 0:
        raise ConfigError(f"--hold must be at least 0, got {args.hold}")
    if args.hold and not args.metrics:
        raise ConfigError("--hold keeps the metrics endpoint up: it needs --metrics")
    metrics = None
    if args.metrics:
        from vcs_edge.config import parse_host_port

        try:
            metrics = parse_host_port(args.metrics)
        except ValueError as exc:
            raise ConfigError(f"--metrics: {exc}") from None
    sc = lookup(args.scenario)
    out_dir = Path(args.out_dir)
    plot_out = Path(args.plot_out) if args.plot_out else out_dir / PLOT_NAME
    timeline = _Timeline(args.json)
    wall0 = time.perf_counter()
    if not args.json:
        print(
            f"vcs-edge demo: simulated 6-axis arm + edge daemon on a virtual CAN bus, lock-step at "
            f"{args.rate:g} Hz\n  scenario {sc.name}: {sc.description}",
            flush=True,
        )
    with ExitStack() as stack:
        if str(args.log_level).upper() == "WARNING":
            # The daemon's own warnings (STOP sent, state changes) repeat the timeline's lines.
            daemon_log = logging.getLogger("vcs_edge.daemon")
            stack.callback(daemon_log.setLevel, daemon_log.level)
            daemon_log.setLevel(logging.ERROR)
        config_path = Path(args.config) if args.config else stack.enter_context(packaged_config())
        outcome = run_demo(
            config_path,
            scenario=args.scenario,
            seed=args.seed,
            rate_hz=args.rate,
            out_dir=out_dir,
            emit=timeline,
            metrics=metrics,
            pace=args.pace,
            hold_s=args.hold,
        )
    plot_path: Path | None = None
    plot_note = ""
    if outcome.event_file is not None and not args.no_plot:
        from vcs_edge.plot import PlotDependencyError, plot_event

        try:
            marks = {}
            if outcome.first_contact_t is not None:
                marks["first contact (sim)"] = outcome.first_contact_t
            plot_path = plot_event(outcome.event_file, plot_out, marks=marks)
        except PlotDependencyError as exc:
            plot_note = f"plot skipped: {exc}"
    wall = time.perf_counter() - wall0
    warnings = _warnings(outcome, planned_collision=_has_collision(sc))
    summary = {
        "event": "demo",
        "first_contact_t": _r(outcome.first_contact_t),
        "stop_frame_t": _r(outcome.stop_frame_t),
        "detection_time_s": _r(outcome.detection_time_s),
        "joints": outcome.joints,
        "rate_hz": args.rate,
        "cycles": outcome.cycles,
        "event_file": str(outcome.event_file) if outcome.event_file else None,
        "plot": str(plot_path) if plot_path else None,
        "learning": outcome.learning,
        "interrupted": outcome.interrupted,
        "warnings": warnings,
    }
    if plot_note:
        print(f"vcs-edge demo: {plot_note}", file=sys.stderr)
    for w in warnings:
        print(f"vcs-edge demo: warning: {w['message']}", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        _print_summary(outcome, plot_path, wall, planned_collision=_has_collision(sc))
    if outcome.interrupted:
        return ExitCode.INTERRUPTED
    return ExitCode.USAGE if args.strict and warnings else ExitCode.OK


def _has_collision(sc: Any) -> bool:
    """Whether the scenario plans a contact (a box in the path, or a force ramp)."""
    from vcs_edge.sim.scenarios import Fixture, planned_contact

    return planned_contact(sc.name) is not None and sc.fixture is not Fixture.NONE


def _warnings(outcome: DemoOutcome, *, planned_collision: bool) -> list[dict[str, str]]:
    out = []
    if outcome.interrupted:
        out.append(("interrupted", "interrupted: the summary covers only the part run"))
    elif planned_collision and outcome.stop_frame_t is None:
        out.append(("not_detected", "the scenario's collision was not detected (no stop frame)"))
    if outcome.stop_frame_t is not None and outcome.detection_time_s is None:
        out.append(("false_stop", "the stop frame came before any contact (a false alarm)"))
    if not outcome.learning_finished and not outcome.interrupted:
        out.append(("learning_unfinished", "the learning requested never finished"))
    return [{"kind": k, "message": m} for k, m in out]


def _table(joints: list[dict[str, Any]]) -> list[str]:
    from vcs_edge.learning import JointLearning, learning_table

    rows = [JointLearning.from_json(j) for j in joints]
    return [" " * 14 + line for line in learning_table(rows)]


def _r(value: float | None) -> float | None:
    return None if value is None else round(value, 6)


def _print_summary(
    outcome: DemoOutcome, plot_path: Path | None, wall: float, *, planned_collision: bool
) -> None:
    if outcome.interrupted:
        print("  interrupted: the run did not complete")
    if outcome.stop_frame_t is None and not planned_collision:
        print("  no stop frame: the scenario has no collision (as it should be)")
    elif outcome.stop_frame_t is None:
        print("  no stop frame came back: the collision was not detected")
    elif outcome.detection_time_s is None:
        print("  the stop came before any contact (a false alarm)")
    else:
        force = outcome.force_at_stop or 0.0
        print(
            f"  detection time {outcome.detection_time_s * 1000:.0f} ms (first contact to stop "
            f"frame); contact force at the stop {force:.0f} N, peak {outcome.peak_force:.0f} N"
        )
    if outcome.event_file is not None:
        where = outcome.event_file.parent
        print(f"  event file: {outcome.event_file}  (vcs-edge events --dir {where})")
    if plot_path is not None:
        print(f"  plot: {plot_path}")
    print(f"  {outcome.cycles} control cycles, {outcome.frames_sent} frames, {wall:.1f} s wall")
