"""``vcs-edge run --config ROBOT.yaml``: the edge daemon (systemd ``Type=notify``).

Exit codes: 0 clean stop (SIGTERM/SIGINT), 2 invalid config, 3 the bus cannot be opened,
1 internal error.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import replace
from typing import Any

from vcs_edge.errors import BusFault

EXIT_BUS = 3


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
    from vcs_edge.config import Mode, load_config
    from vcs_edge.daemon import DaemonLoop

    config = load_config(args.config)
    if args.interface or args.channel:
        bus = replace(
            config.bus,
            interface=args.interface or config.bus.interface,
            channel=args.channel or config.bus.channel,
        )
        config = replace(config, bus=bus)
    if args.mode:
        config = replace(config, robot=replace(config.robot, mode=Mode(args.mode)))
    loop = DaemonLoop(config)
    try:
        return loop.run()
    except BusFault as exc:
        logging.getLogger("vcs_edge.daemon").error("%s", exc)
        print(f"vcs-edge run: error: {exc}", flush=True, file=__import__("sys").stderr)
        return EXIT_BUS
