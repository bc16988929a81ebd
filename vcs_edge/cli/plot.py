"""``vcs-edge plot EVENT --out event.png``: the paper-style figure of an event file.

|R|, S_ident and α·S (= S_coll) per joint, the motion states shaded, the sensitivity FSM's
phases, the set and trip instants (Indri et al. 2017, Figs. 11 and 14). matplotlib comes from
the 'plot' extra; without it the command says so (exit 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "plot",
        help="draw an event file: |R|, S_ident and S_coll per joint (extra 'plot')",
        description=(
            "Render an event file of the daemon (vcs-edge events lists them) as the paper's "
            "figure: per joint the residue |R|, the bias-estimation threshold S_ident and the "
            "applied threshold alpha*S = S_coll, with the motion states shaded and the trip "
            "marked; a right-hand column zooms on the trip."
        ),
    )
    parser.add_argument("event", metavar="EVENT", help="event file (.npz)")
    parser.add_argument(
        "--out", metavar="PATH", help="image file (default: EVENT with the suffix .png)"
    )
    parser.add_argument(
        "--joints", metavar="LIST", help="1-based joints to show, e.g. 1,2,3 (default: all)"
    )
    parser.add_argument("--dpi", type=int, default=110, help="resolution (110)")
    parser.set_defaults(func=_plot)


def _plot(args: argparse.Namespace) -> int:
    from vcs_edge.errors import InputError
    from vcs_edge.plot import plot_event

    event = Path(args.event)
    out = Path(args.out) if args.out else event.with_suffix(".png")
    joints = None
    if args.joints:
        try:
            joints = [int(j) for j in args.joints.split(",") if j.strip()]
        except ValueError:
            raise InputError(f"--joints expects numbers like 1,2,3, got {args.joints!r}") from None
    if not 10 <= args.dpi <= 1000:
        raise InputError(f"--dpi must be 10..1000, got {args.dpi}")
    print(plot_event(event, out, joints=joints, dpi=args.dpi))
    return 0
