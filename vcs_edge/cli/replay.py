"""``vcs-edge replay``: run a recorded log through the detector and report where it would stop.

A plain ``.csv`` is the tabular contract (columns ``t``, ``i_k``, ``idm_k``, ``cycle_start`` by
default). A python-can log (``.log``, ``.asc``, ``.blf``, ``.trc``, or python-can's CSV with
``--format can-csv``) goes through the daemon's decode → pair → detect pipeline and needs
``--config``. Both give the same decisions on the same samples.

The summary gives, per joint, the learned Coll_ident, the applied bias (after floor and guard),
which of them decided, and the peak |R|/S_coll over the tested samples. A result that would
mislead (no frame matched the config, most samples rejected, a learning that never finished,
--adapt-at past the end, Ctrl-C) gets a warning on stderr and in the JSON summary; --strict makes
it exit 2. Ctrl-C prints the partial summary, marked interrupted, and exits 130.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from vcs_edge.cli.exits import ExitCode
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
    p.add_argument(
        "--feedforward", "--model", metavar="COL[,COL...]", help="feedforward current columns"
    )
    p.add_argument("--measured-scale", metavar="S[,S...]", default="1",
                   help="per-joint factor to amperes, sign included (default 1)")
    p.add_argument("--feedforward-scale", "--model-scale", metavar="S[,S...]", default="1")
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
    p.add_argument("--strict", action="store_true",
                   help="exit 2 when a warning says the result may mislead (no frame matched, "
                        "most samples rejected, learning unfinished, --adapt-at past the end)")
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


# By hand, not rich or tqdm (issue 12 weighed both): replay is a core command and neither is a
# core dependency (rich is the `top` extra), so a library would need this as its fallback anyway;
# a streamed log has no known total, so a bar would show only this count; off a terminal: silent.
class _Progress:
    """A one-line sample count on stderr, only on a terminal."""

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
    events: list[Any] = []
    on_event = (lambda e: emit(e.as_json())) if emit else events.append
    if is_can_log:
        summary = _run_can_log(args, params, config, on_event)
    else:
        summary = _run_table(args, params, config, on_event)
    for w in summary.warnings:
        print(f"vcs-edge replay: warning: {w.message}", file=sys.stderr, flush=True)
    if emit:
        emit(summary.as_json())
    else:
        _print_human(args.file, summary, events)
    if summary.interrupted:
        return ExitCode.INTERRUPTED
    if args.strict and summary.warnings:
        return ExitCode.USAGE
    return ExitCode.OK


def _run_table(
    args: argparse.Namespace, params: DetectorParams, config: Any, on_event: Any
) -> Any:
    from vcs_edge.replay.tabular import Columns, iter_chunks, open_table, replay_table, resolve

    columns = Columns(
        time=args.time_column,
        measured=_names(args.measured),
        feedforward=_names(args.feedforward),
        measured_scale=_floats("--measured-scale", args.measured_scale),
        feedforward_scale=_floats("--feedforward-scale", args.feedforward_scale),
        cycle=args.cycle_column,
    )
    header, handle = open_table(args.file)
    try:
        layout = resolve(columns, header, args.file)
    except BaseException:
        handle.close()
        raise
    chunks = iter_chunks(args.file, layout, handle)
    if config is not None and config.n_joints != layout.n_joints:
        handle.close()
        raise InputError(
            f"the file has {layout.n_joints} joints, {args.config} configures {config.n_joints}",
            path=args.file,
        )
    detector = Detector(layout.n_joints, params)
    load_state_file(args.state, detector)
    progress = _Progress()
    try:
        summary = replay_table(
            args.file,
            detector,
            layout,
            chunks,
            adapt_at=args.adapt_at,
            rearm_s=args.rearm,
            on_event=on_event,
            on_progress=progress,
        )
    finally:
        progress.done()
    if args.state:
        save_state_file(args.state, detector.export_state())
    return summary


def _print_human(path: str, summary: Any, events: list[Any]) -> None:
    from vcs_edge.learning import learning_table

    head = f"{path}: "
    if hasattr(summary, "frames"):
        head += (
            f"{summary.frames} frames ({summary.rejected_frames} rejected, "
            f"{summary.incomplete_cycles} incomplete cycles), "
        )
        what = "armed samples"
    else:
        what = "samples"
    print(f"{head}{summary.samples} {what} over {summary.duration_s:.3f} s, "
          f"{summary.rejected_samples} rejected" + (" (interrupted)" if summary.interrupted
                                                    else ""))
    if not events:
        print("no collision detected" + (" in the part replayed" if summary.interrupted else ""))
    for e in events:
        joints = ", ".join(str(j) for j in e.joints)
        print(f"  collision at t = {e.t:.4f} s on joint(s) {joints}")
    learning = summary.learning
    when = ""
    if learning.started_t is not None:
        when = f"; learning started at t = {learning.started_t:.3f} s"
        done = learning.finished_t
        when += ", never finished" if done is None else f", finished at t = {done:.3f} s"
    print(f"{summary.collisions} collision event(s); sensitivity {learning.sensitivity.name}, "
          f"bias generation {learning.bias_generation}{when}")
    peaks: list[float] | None = [p.ratio for p in summary.peaks]
    if learning.change_joints:
        print("  change test (the change of R, D16); the peak is the larger of both tests':")
        for line in learning_table(learning.change_joints, peaks):
            print(line)
        print("  level test (R itself; runs once a learned bias is set):")
        peaks = None
    for line in learning_table(learning.joints, peaks):
        print(line)


def _run_can_log(
    args: argparse.Namespace, params: DetectorParams, config: Any, on_event: Any
) -> Any:
    if config is None:
        raise InputError("a CAN log needs --config ROBOT.yaml (DBC and signal mapping)",
                         path=args.file)
    from vcs_edge.replay.canlog import replay_can_log

    fmt = "csv" if args.format == "can-csv" else None
    return replay_can_log(args.file, config, params=params, fmt=fmt, rearm_s=args.rearm,
                          adapt_at=args.adapt_at, state_path=args.state, on_event=on_event)
