"""``vcs-edge simulate``: run a simulator scenario and write the CSV that ``vcs-edge replay`` reads.

MuJoCo is imported only when a run starts, so this module loads without the 'sim' extra.
"""

from __future__ import annotations

import argparse
import json
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import Any, TextIO

from vcs_edge.cli.exits import ExitCode
from vcs_edge.cli.sim_args import add_run_flags, run_duration, run_overrides
from vcs_edge.errors import ConfigError
from vcs_edge.fileio import atomic_path

FORMATS = ("csv", "candump", "asc", "blf", "trc", "can-csv")
LOG_FORMATS = ("candump", "asc", "blf", "trc", "can-csv")  # to a file only


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "simulate",
        help="run the MuJoCo robot simulator and write a CSV of currents",
        description=(
            "Run a scenario of the simulated 6-axis arm (measured and feedforward currents, "
            "ground-truth contact) and write a CSV that 'vcs-edge replay' reads as is. "
            "The same seed and arguments give byte-identical output."
        ),
    )
    add_run_flags(parser, scenario="paper-left-right-eos")
    parser.add_argument("--list-scenarios", action="store_true", help="list the presets and exit")
    parser.add_argument(
        "--out",
        help="output file, written whole or not at all ('-': standard output; needed on a "
        "terminal)",
    )
    parser.add_argument(
        "--format",
        choices=FORMATS,
        default="csv",
        help="csv (default: the table 'vcs-edge replay' reads), or the CAN frames the bridge "
        "would send as a python-can log: candump (candump -L, for canplayer), asc, blf, trc, "
        "can-csv",
    )
    parser.add_argument(
        "--config",
        metavar="ROBOT.yaml",
        help="CAN log formats: the config whose DBC and signals encode the frames (default: the "
        "packaged ns12.yaml)",
    )
    parser.add_argument("--arm", help="ns12 (default) or puma560")
    parser.add_argument("--material", help="rigid, cardboard, polystyrene or foam")
    parser.add_argument("--position", help="NR (near the base) or EOS (edge of the workspace)")
    parser.add_argument(
        "--payload-error", type=float, metavar="PCT", help="declared payload mass error, %%"
    )
    parser.add_argument(
        "--force-ramp",
        type=float,
        metavar="N_PER_S",
        help="a force ramp of this slope on the TCP instead of a box",
    )
    parser.add_argument("--stop-category", type=int, choices=(0, 1), help="stop category (0)")
    parser.add_argument(
        "--stop-at", type=float, metavar="T", help="request a stop at this robot time, s"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any scenario override (see --list-overrides); repeatable",
    )
    parser.add_argument("--list-overrides", action="store_true", help="list the override keys")
    parser.add_argument("--realtime", action="store_true", help="pace the run to the wall clock")
    parser.add_argument(
        "--summary", action="store_true", help="print the ground truth as JSON on stderr"
    )
    parser.set_defaults(func=run)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    from vcs_edge.sim.scenarios import OVERRIDES

    values: dict[str, Any] = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            raise ConfigError(f"--set expects KEY=VALUE, got {item!r}")
        if key not in OVERRIDES:
            raise ConfigError(f"unknown override {key!r} (see --list-overrides)")
        values[key] = value.strip()
    flags = {
        "arm": args.arm,
        "material": args.material,
        "position": args.position,
        "payload_error_pct": args.payload_error,
        "stop_category": args.stop_category,
    }
    values.update({k: v for k, v in flags.items() if v is not None})
    values.update(run_overrides(args))
    if args.force_ramp is not None:
        values["force_ramp"] = True
        values["force_ramp_rate"] = args.force_ramp
    return values


def _list_scenarios(out: TextIO) -> None:
    from vcs_edge.sim.scenarios import Fixture, default_duration, list_scenarios, planned_contact

    out.write(f"{'scenario':30s} {'cycle':>6s} {'contact':>8s} {'default':>8s}  description\n")
    for sc in list_scenarios():
        contact = planned_contact(sc.name)
        hits = contact is not None and sc.fixture is not Fixture.NONE
        when = f"{contact:7.2f}s" if hits else "   none"
        cycle = default_duration(sc.name) / sc.cycles
        out.write(
            f"{sc.name:30s} {cycle:5.1f}s {when:>8s} {default_duration(sc.name):7.0f}s  "
            f"{sc.description}\n"
        )


class _LogBus:
    """What :class:`~vcs_edge.sim.bridge.SimBridge` sends to: a python-can log writer."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer

    def send(self, msg: Any, timeout: float | None = None) -> None:
        self.writer.on_message_received(msg)


def run(args: argparse.Namespace) -> int:
    if args.list_scenarios:
        _list_scenarios(sys.stdout)
        return 0
    if args.list_overrides:
        from vcs_edge.sim.scenarios import OVERRIDES

        for key, (text, _) in sorted(OVERRIDES.items()):
            print(f"{key:24s} {text}")
        return 0

    from vcs_edge.sim.params import Pacing
    from vcs_edge.sim.simulation import Simulation

    fmt = args.format
    out_name = args.out
    if out_name is None:
        if sys.stdout.isatty() or fmt in LOG_FORMATS:
            raise ConfigError(
                "give --out FILE (or --out - to write the "
                f"{'CSV' if fmt == 'csv' else fmt + ' log'} to standard output)"
            )
        out_name = "-"
    if out_name == "-" and fmt in LOG_FORMATS:
        raise ConfigError(f"--format {fmt} needs --out FILE")
    duration = run_duration(args)
    sim = Simulation.from_scenario(
        args.scenario,
        seed=args.seed,
        rate_hz=args.rate,
        pacing=Pacing.REALTIME if args.realtime else Pacing.FAST,
        **_overrides(args),
    )
    n_samples = round(duration * sim.rate_hz)
    stop_at = args.stop_at
    written = 0
    interrupted = False

    def stop_check() -> None:
        if stop_at is not None and sim.t >= stop_at - 1e-9:
            sim.request_stop("--stop-at")

    try:
        with ExitStack() as stack:
            target: Path | None = None
            if out_name != "-":  # Ctrl-C removes the temporary file: no partial file is left
                target = stack.enter_context(atomic_path(Path(out_name)))
            if fmt == "csv":
                written = _write_csv(sim, n_samples, stop_check, target)
            else:
                assert target is not None
                written = _write_can_log(args, sim, n_samples, stop_check, target, fmt)
    except KeyboardInterrupt:
        interrupted = True
    if interrupted:
        print(
            f"vcs-edge simulate: interrupted after {sim.result.samples} samples; "
            + ("the output is partial" if out_name == "-" else f"{out_name} not written"),
            file=sys.stderr,
        )
    if args.summary:
        result = sim.result
        print(
            json.dumps(
                {
                    "scenario": args.scenario,
                    "samples": result.samples,
                    "first_contact_t": result.first_contact_t,
                    "stop_t": result.stop_t,
                    "detection_time": result.detection_time,
                    "peak_force": round(result.peak_force, 2),
                    "force_at_stop": result.force_at_stop,
                    "format": fmt,
                    "rows_or_frames": written,
                    "interrupted": interrupted,
                }
            ),
            file=sys.stderr,
        )
    return ExitCode.INTERRUPTED if interrupted else ExitCode.OK


def _write_csv(sim: Any, n: int, stop_check: Any, target: Path | None) -> int:
    from vcs_edge.sim.csvout import write_csv

    def samples() -> Any:
        for _ in range(n):
            stop_check()
            yield sim.step()

    if target is None:
        return write_csv(samples(), sys.stdout, sim.n_joints)
    with open(target, "w", encoding="ascii", newline="\n") as out:
        return write_csv(samples(), out, sim.n_joints)


def _write_can_log(
    args: argparse.Namespace, sim: Any, n: int, stop_check: Any, target: Path, fmt: str
) -> int:
    """The frames the bridge sends for each cycle (:class:`~vcs_edge.sim.bridge.SimBridge`,
    the config's codec: cycle counter, Armed, CycleStart), timestamped with the sample time."""
    import can

    from vcs_edge.cli.demo import packaged_config
    from vcs_edge.config import load_config
    from vcs_edge.sim.bridge import SimBridge

    with ExitStack() as stack:
        config_path = Path(args.config) if args.config else stack.enter_context(packaged_config())
        config = load_config(config_path)
    writer_cls = {
        "candump": can.CanutilsLogWriter,
        "asc": can.ASCWriter,
        "blf": can.BLFWriter,
        "trc": can.TRCWriter,
        "can-csv": can.CSVWriter,
    }[fmt]
    writer = writer_cls(str(target))
    try:
        bus: Any = _LogBus(writer)
        bridge = SimBridge(sim, config.codec(), config.protocol_frames(), bus)
        for _ in range(n):
            stop_check()
            bridge.step()
    finally:
        writer.stop()
    return bridge.frames_sent
