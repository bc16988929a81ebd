"""``vcs-edge state show FILE``: what a state file says the robot learned, per joint.

Reads a replay ``--state`` file (``DetectorState.as_dict()``) or a daemon profile file
(``profile-N.json``, the state under ``state``); prints per joint the committed Coll_ident, the
raw Coll_bias of eq. 14, the bias the detector applies from it (after the bias guard and the
floor) and which of them decided. The floor and the guard are the config's (``--config``) or the
default detector parameters'.
"""

from __future__ import annotations

import argparse
import json
from typing import Any


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "state",
        help="show a learned-state file per joint (Coll_ident, applied bias, which decided)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    show = actions.add_parser("show", help="print a state file per joint")
    show.add_argument("file", metavar="FILE", help="a state file (replay --state, profile-N.json)")
    show.add_argument("--config", metavar="ROBOT.yaml", help="take floor and guard from here")
    show.add_argument("--json", action="store_true", help="one JSON object")
    show.set_defaults(func=_show)


def _show(args: argparse.Namespace) -> int:
    from vcs_edge.detector import DEFAULT, DetectorState
    from vcs_edge.errors import InputError
    from vcs_edge.learning import joint_learning, learning_table

    try:
        with open(args.file, encoding="utf-8") as f:
            doc = json.load(f)
    except FileNotFoundError:
        raise InputError("no such state file", path=args.file) from None
    except RecursionError:
        raise InputError("not a JSON state file: nested too deep", path=args.file) from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"not a JSON state file: {exc}", path=args.file) from None
    meta: dict[str, Any] = {}
    if isinstance(doc, dict) and "state" in doc and "joints" not in doc:
        meta = {k: v for k, v in doc.items() if k != "state"}
        doc = doc["state"]
    try:
        state = DetectorState.from_dict(doc)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"not a valid state file: {exc!r}", path=args.file) from None
    params = DEFAULT
    if args.config:
        from vcs_edge.config import load_config

        config = load_config(args.config)
        params = config.detector
        if config.n_joints != len(state.joints):
            raise InputError(
                f"the state has {len(state.joints)} joints, {args.config} configures "
                f"{config.n_joints}",
                path=args.file,
            )
    joints = joint_learning(state, params)
    change = joint_learning(state, params, change=True)
    if args.json:
        print(json.dumps({
            "file": args.file,
            "bias_generation": state.bias_generation,
            "learning_interrupted": state.learning_interrupted,
            **({"profile": meta["profile"]} if "profile" in meta else {}),
            "joints": [j.as_json() for j in joints],
            "change_joints": [j.as_json() for j in change],
        }))
        return 0
    where = f", profile {meta['profile']}" if "profile" in meta else ""
    note = "; a learning was interrupted (this is the state before it)" if (
        state.learning_interrupted) else ""
    print(f"{args.file}: bias generation {state.bias_generation}{where}{note}")
    if change:
        print("  change test (the change of R, D16):")
        for line in learning_table(change):
            print(line)
        print("  level test (R itself):")
    for line in learning_table(joints):
        print(line)
    return 0
