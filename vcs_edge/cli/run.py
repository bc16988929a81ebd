"""``vcs-edge run --config ROBOT.yaml``: the edge daemon (systemd ``Type=notify``).

Exit codes (the README's table): 0 clean stop (SIGTERM/SIGINT: a service's normal end), 2 invalid
config or option, 3 the bus cannot be opened (no CAN support, no such interface), 1 internal
error. ``vcs-edge check-config`` rejects every config that ``run`` would reject, and builds the
same objects (:func:`build_loop`).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vcs_edge.config import RobotConfig
    from vcs_edge.daemon import DaemonLoop


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "run",
        help="run the edge daemon on a CAN bus",
        description="Decode drive and feedforward frames, run the detector, send the stop frame "
        "on a collision. Runs until SIGTERM; notifies systemd when NOTIFY_SOCKET is set.",
    )
    parser.add_argument("--config", required=True, metavar="ROBOT.yaml", help="robot config")
    parser.add_argument("--interface", help="override bus.interface")
    parser.add_argument("--channel", help="override bus.channel")
    parser.add_argument(
        "--mode", choices=("protect", "observe"), help="override robot.mode (observe: no stop)"
    )
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from vcs_edge.config import Mode, load_config, override_bus

    config = override_bus(load_config(args.config), interface=args.interface, channel=args.channel)
    if args.mode:
        config = replace(config, robot=replace(config.robot, mode=Mode(args.mode)))
    return build_loop(config).run()  # a BusFault (the bus cannot be opened): exit 3, one line


def build_loop(config: RobotConfig, *, check_only: bool = False) -> DaemonLoop:
    """The daemon's objects for ``config``, as ``run`` builds them: the loop, the daemon, its
    pipeline (codec, pairer, detector), protocol, state store and event recorder.
    ``check_only`` (``check-config``): the same objects, but no I/O thread, no sd_notify and a
    bus that is never opened."""
    from vcs_edge.daemon import DaemonLoop, IoWorker, Notifier

    if not check_only:
        return DaemonLoop(config)
    return DaemonLoop(
        config, bus_factory=_no_bus, notifier=Notifier(""), worker=IoWorker(threaded=False)
    )


def _no_bus(config: RobotConfig, filters: list[Any]) -> Any:
    raise AssertionError("check-config does not open the bus")
