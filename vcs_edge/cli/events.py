"""``vcs-edge events --dir DIR`` (or ``--config ROBOT.yaml``): list the event files."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "events",
        help="list the daemon's collision and fault event files",
        description="List event files, oldest first: time, kind, joints, reason, file; "
        "--learning adds per joint the learned Coll_ident, the applied bias and which decided.",
    )
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--dir", help="event directory")
    where.add_argument("--config", metavar="ROBOT.yaml", help="take events.dir from the config")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    parser.add_argument(
        "--learning",
        action="store_true",
        help="per event and joint: the learned Coll_ident, the applied bias, which decided",
    )
    parser.set_defaults(func=_events)


def _events(args: argparse.Namespace) -> int:
    from vcs_edge.eventfile import iter_events

    if args.dir:
        directory = Path(args.dir)
    else:
        from vcs_edge.config import load_config

        directory = load_config(args.config).events.dir
    if not directory.is_dir():
        from vcs_edge.errors import InputError

        raise InputError("no such event directory", path=str(directory))
    for path, meta in iter_events(directory):
        if args.json:
            print(json.dumps({**(meta or {"damaged": True}), "path": str(path)}, default=str))
            continue
        if meta is None:
            print(f"{'?':24} {'damaged':16} {'':12} {'':12} {path.name}")
            continue
        wall = float(meta.get("wall_time", 0.0))
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(wall))
        joints = ",".join(str(j) for j in meta.get("joints", [])) or "-"
        reason = str(meta.get("reason") or "-")
        print(f"{when:24} {meta.get('kind', '?'):16} joints={joints:6} {reason:12} {path.name}")
        if args.learning:
            for line in _learning(meta):
                print(line)
    return 0


def _learning(meta: dict[str, Any]) -> list[str]:
    from vcs_edge.learning import JointLearning, learning_table

    rows = meta.get("learning")
    if not rows:
        return ["  (no learning recorded in this event: written by an older vcs-edge)"]
    return learning_table([JointLearning.from_json(j) for j in rows])
