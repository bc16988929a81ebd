"""The flags ``vcs-edge simulate`` and ``vcs-edge sim-bridge`` share: which simulator run
(scenario, seed, rate, duration) and the two changes to it (no collision, ignore the stop)."""

from __future__ import annotations

import argparse
from typing import Any

from vcs_edge.errors import ConfigError


def add_run_flags(parser: argparse.ArgumentParser, *, scenario: str | None) -> None:
    """``--scenario`` defaults to ``scenario`` (required when None)."""
    if scenario is None:
        parser.add_argument("--scenario", required=True, help="simulator preset")
    else:
        parser.add_argument("--scenario", default=scenario, help=f"simulator preset ({scenario})")
    parser.add_argument("--duration", type=float, help="seconds of robot time (default: preset)")
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate, Hz (1000)")
    parser.add_argument("--seed", type=int, default=0, help="sensor-noise seed (0)")
    parser.add_argument(
        "--no-collision", action="store_true", help="no obstacle nor force ramp: collision-free"
    )
    parser.add_argument(
        "--ignore-stop",
        action="store_true",
        help="record the stop (request or stop frame) but keep moving",
    )


def run_duration(args: argparse.Namespace) -> float:
    """Seconds of robot time: ``--duration`` or the preset's."""
    from vcs_edge.sim.scenarios import default_duration

    duration = args.duration if args.duration is not None else default_duration(args.scenario)
    if not duration > 0:
        raise ConfigError(f"--duration must be positive, got {duration}")
    return float(duration)


def run_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The scenario overrides of ``--no-collision`` and ``--ignore-stop``."""
    values: dict[str, Any] = {}
    if args.no_collision:
        values["collision"] = False
    if args.ignore_stop:
        values["ignore_stop"] = True
    return values
