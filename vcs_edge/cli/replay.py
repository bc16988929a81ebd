"""``vcs-edge replay``: run a recorded log through the detector and report where it would stop.

A plain ``.csv`` is the tabular contract (columns ``t``, ``i_k``, ``idm_k``, ``cycle_start`` by
default). A python-can log (``.log``, ``.asc``, ``.blf``, ``.trc``, or python-can's CSV with
``--format can-csv``) goes through the daemon's decode → pair → detect pipeline and needs
``--config``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from vcs_edge.detector import DEFAULT, Detector, DetectorParams
from vcs_edge.errors import InputError
from vcs_edge.replay.state_file import load_state_file, save_state_file

CAN_LOG_SUFFIXES = (".log", ".asc", ".blf", ".trc")


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "replay",
        help="replay a recorded current log through the detector",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", metavar="FILE", help="a .csv table, or a python-can log")
    p.add_argument("--config", metavar="ROBOT.yaml", help="robot config (detector: section)")
    p.add_argument("--format", choices=("table", "can-csv"), default=None,
                   help="read a .csv as python-can's CSV log (can-csv) instead of a table")
    p.add_argument("--time-column", default="t", metavar="NAME", help="time in s (default t)")
    p.add_argument("--measured", metavar="COL[,COL...]", help="measured current, one per joint")
    p.add_argument("--model", metavar="COL[,COL...]", help="model/feedforward current columns")
    p.add_argument("--measured-scale", metavar="S[,S...]", default="1",
                   help="per-joint factor to amperes, sign included (default 1)")
    p.add_argument("--model-scale", metavar="S[,S...]", default="1")
    p.add_argument("--cycle-column", metavar="NAME",
                   help="1 where a work cycle starts (default cycle_start if present)")
    p.add_argument("--adapt-at", type=float, metavar="SECONDS",
                   help="send the adaptation request at this time of the file")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--learning-time", type=_positive_float, metavar="SECONDS")
    group.add_argument("--learning-cycles", type=_positive_int, metavar="N")
    p.add_argument("--state", metavar="FILE",
                   help="load learned sensitivity if FILE exists; write it back at the end")
    p.add_argument("--rearm", type=_non_negative_float, default=0.5, metavar="SECONDS",
                   help="a new event needs this long without any trip (default 0.5)")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.set_defaults(func=run)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def _non_negative_float(text: str) -> float:
    if text.strip() in ("0", "0.0"):
        return 0.0
    return _positive_float(text)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number ≥ 1, got {text!r}")
    return value


def _floats(option: str, text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"{option} expects numbers separated by commas, got {text!r}") from None


def _names(text: str | None) -> tuple[str, ...] | None:
    return tuple(c.strip() for c in text.split(",")) if text else None


def _params(args: argparse.Namespace) -> tuple[DetectorParams, Any]:
    config = None
    params = DEFAULT
    if args.config:
        from vcs_edge.config import load_config

        config = load_config(args.config)
        params = config.detector
    changes: dict[str, Any] = {}
    if args.learning_time is not None:
        changes["learning_time_s"] = args.learning_time
    if args.learning_cycles is not None:
        changes["learning_cycles"] = args.learning_cycles
        changes["learning_time_s"] = None
    if changes:
        params = params.updated(changes)
    return params, config


class _Progress:
    """A one-line progress bar on stderr, only on a terminal."""

    def __init__(self) -> None:
        self.enabled = sys.stderr.isatty()

    def __call__(self, rows: int) -> None:
        if not self.enabled:
            return
        sys.stderr.write(f"\r  replay: {rows:,} samples")
        sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            sys.stderr.write("\r" + " " * 40 + "\r")


def run(args: argparse.Namespace) -> int:
    params, config = _params(args)
    is_can_log = args.format == "can-csv" or args.file.lower().endswith(CAN_LOG_SUFFIXES)
    emit = (lambda obj: print(json.dumps(obj), flush=True)) if args.json else None
    if is_can_log:
        return _run_can_log(args, params, config, emit)

    from vcs_edge.replay.tabular import Columns, iter_rows, open_table, replay_table, resolve

    columns = Columns(
        time=args.time_column,
        measured=_names(args.measured),
        model=_names(args.model),
        measured_scale=_floats("--measured-scale", args.measured_scale),
        model_scale=_floats("--model-scale", args.model_scale),
        cycle=args.cycle_column,
    )
    header, handle = open_table(args.file)
    try:
        layout = resolve(columns, header, args.file)
    except BaseException:
        handle.close()
        raise
    rows = iter_rows(args.file, layout, handle)
    if config is not None and config.n_joints != layout.n_joints:
        raise InputError(
            f"the file has {layout.n_joints} joints, {args.config} configures {config.n_joints}",
            path=args.file,
        )
    detector = Detector(layout.n_joints, params)
    load_state_file(args.state, detector)
    events: list[Any] = []
    progress = _Progress()
    summary = replay_table(
        args.file,
        detector,
        layout,
        rows,
        adapt_at=args.adapt_at,
        rearm_s=args.rearm,
        on_event=(lambda e: emit(e.as_json())) if emit else events.append,
        on_progress=progress,
    )
    progress.done()
    if args.state:
        save_state_file(args.state, detector.export_state())
    if emit:
        emit(summary.as_json())
    else:
        _print_human(args.file, summary, events, detector)
    return 0


def _print_human(path: str, summary: Any, events: list[Any], detector: Detector) -> None:
    print(f"{path}: {summary.samples} samples over {summary.duration_s:.3f} s, "
          f"{summary.rejected_samples} rejected")
    if not events:
        print("no collision detected")
    for e in events:
        joints = ", ".join(str(j) for j in e.joints)
        print(f"  collision at t = {e.t:.4f} s on joint(s) {joints}")
    print(f"{summary.collisions} collision event(s); sensitivity {detector.sensitivity.name}, "
          f"bias generation {detector.bias_generation}")


def _run_can_log(args: argparse.Namespace, params: DetectorParams, config: Any,
                 emit: Any) -> int:
    if config is None:
        raise InputError("a CAN log needs --config ROBOT.yaml (DBC and signal mapping)",
                         path=args.file)
    try:
        from vcs_edge.replay.canlog import replay_can_log
    except ImportError:
        raise InputError("CAN-log replay is not available in this build", path=args.file) from None
    fmt = "csv" if args.format == "can-csv" else None
    return int(replay_can_log(args.file, config, params=params, fmt=fmt, rearm_s=args.rearm,
                              adapt_at=args.adapt_at, state_path=args.state, emit=emit))
