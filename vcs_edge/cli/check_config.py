"""``vcs-edge check-config FILE``: validate a robot config, its DBC and every signal name.

Prints ``FILE: OK`` (and, with ``--show``, every effective key by its YAML path) or the error as
``FILE:LINE: KEY.PATH: message``; exit 0 when valid, 2 when not. It loads the config and builds
the daemon's objects as ``vcs-edge run`` does (:func:`vcs_edge.cli.run.build_loop`), short of
opening the bus: whatever ``run`` would reject from the config, this rejects first (the unit's
``ExecStartPre=``).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "check-config",
        help="validate a robot YAML config (keys, values, DBC, signal names)",
        description="Validate a robot config. Errors name the file, the line and the key path.",
    )
    parser.add_argument("files", nargs="+", metavar="FILE", help="robot YAML file(s)")
    parser.add_argument(
        "--show", action="store_true", help="print every effective key, as the YAML writes it"
    )
    parser.set_defaults(func=_check)


def _check(args: argparse.Namespace) -> int:
    from vcs_edge.cli.run import build_loop
    from vcs_edge.config import iter_keys, load_config
    from vcs_edge.errors import ConfigError

    status = 0
    for file in args.files:
        try:
            config = load_config(file)
            try:
                build_loop(config, check_only=True)
            except ValueError as exc:  # a rule of a daemon object the loader does not know
                raise ConfigError(str(exc), path=file) from None
        except ConfigError as exc:
            print(f"{exc}", file=sys.stderr)
            status = 2
            continue
        codec = config.codec()
        mode = "cycle counter" if codec.layout.counter_modulus else "time window"
        print(
            f"{file}: OK ({config.n_joints} joints, {len(codec.layout.slots)} frames per cycle, "
            f"pairing by {mode}, mode {config.mode.value}, config hash {config.config_hash})"
        )
        if args.show:
            for key, value in iter_keys(config):
                print(f"  {key} = {json.dumps(value, default=str)}")
    return status
