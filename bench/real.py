"""Real cobot logs: the commissioning protocol of issue 10, scored the way the issue counts.

    python -m bench.real [--data DIR] [--quick] [--set KEY=VALUE ...] [--json OUT]
                         [--learning-time S] [--adapt-at S] [--fig-dir DIR]
                         [--collision FILE --labels FILE --free FILE]

Three methods on the same samples of a collision-free log (the commissioning run) and a log with
labelled collisions (default: ``free7.csv`` and ``collision4-dev.csv`` of the development set in
``../shared/data/doosan-dev``, see its README):

* ``basic``: the detector with ``DetectorParams`` defaults (and ``--set``), no adaptation request;
* ``adaptive``: the protocol, ``vcs-edge replay FREE --adapt-at 0.5 --learning-time 35 --state
  st.json`` then ``vcs-edge replay COLLISION --state st.json``;
* ``constant``: a per-joint constant threshold on the detector's filtered |R|
  (``bench/baselines/constant.py``), set to the largest |R| of the free run after the warm-up;
  like the detector it does not test during the warm-up.

The detector runs through replay's own code (``vcs_edge.replay.tabular.replay_table`` with the
state written and read back by ``vcs_edge.replay.state_file``), and trips become events through
replay's ``EventMerger`` (``--rearm``, 0.5 s), for all three methods.

Scoring is ``score.py``'s rule: a collision event at time t catches the first labelled window with
onset <= t <= end + 0.1 s; any other event is a false stop, during the learning run too; windows
with onset < 1.0 s are not scorable. The delay of a caught window is its first event minus its
onset. The collision log is also scored per time fold (A: t < 20.5 s, B: t >= 20.5 s; a window
belongs to the fold of its onset, an event to the fold of its time), so that a choice made on one
fold can be checked on the other.

The logs have no licence: nothing here writes samples, or values derived sample by sample, into
the repository. The JSON holds scores, event times and learned/tuned thresholds; the per-event
figures go to ``bench/results/real/`` (ignored by git); only the summary timeline (event times
and label windows) is meant for ``docs/img/``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from bench import metrics
from bench.baselines.constant import filtered_residue
from bench.common import ROOT, command_line, new_figure, parse_set, trip_decision, write_json
from vcs_edge.detector import (
    DEFAULT,
    BatchResult,
    Decision,
    Detector,
    DetectorParams,
    MotionState,
)
from vcs_edge.detector.merger import EventMerger
from vcs_edge.errors import VcsEdgeError
from vcs_edge.replay.state_file import load_state_file, save_state_file
from vcs_edge.replay.tabular import (
    CollisionEvent,
    Columns,
    iter_chunks,
    open_table,
    replay_table,
    resolve,
)

DEFAULT_DATA = ROOT.parent / "shared" / "data" / "doosan-dev"
FIG_DIR = ROOT / "bench" / "results" / "real"
FREE = "free7.csv"
COLLISION = "collision4-dev.csv"
ADAPT_AT_S = 0.5
LEARNING_TIME_S = 35.0
REARM_S = 0.5
"""replay's --rearm default: a new event needs this long without any trip."""
LATE_S = 0.1
"""score.py: an event up to this long after a window's end still belongs to it."""
IGNORE_BEFORE_S = 1.0
"""score.py: windows with an onset before this are not scorable."""
FOLD_SPLIT_S = 20.5
METHODS = ("basic", "adaptive", "constant")
QUICK_METHODS = ("adaptive", "constant")


# --- scoring (score.py's rule) ---------------------------------------------------------------


@dataclass(frozen=True)
class Labels:
    onsets: tuple[float, ...] = ()
    ends: tuple[float, ...] = ()

    @classmethod
    def load(cls, path: Path | None) -> Labels:
        """A ``*.labels.json`` file; None (no file): a collision-free log, no window."""
        if path is None:
            return cls()
        doc = json.loads(path.read_text(encoding="utf-8"))
        onsets = tuple(float(v) for v in doc["onsets"])
        ends = tuple(float(v) for v in doc["ends"])
        if len(onsets) != len(ends):
            raise ValueError(f"{path}: {len(onsets)} onsets but {len(ends)} ends")
        return cls(onsets, ends)


def match(times: Sequence[float], labels: Labels) -> list[int | None]:
    """Per event time, the first window with onset <= t <= end + 0.1 s (None: a false stop)."""
    return [
        next(
            (k for k, (on, end) in enumerate(zip(labels.onsets, labels.ends, strict=True))
             if on <= t <= end + LATE_S),
            None,
        )
        for t in times
    ]


def score(
    times: Sequence[float],
    labels: Labels,
    *,
    ignore_before: float = IGNORE_BEFORE_S,
    t_from: float = -math.inf,
    t_to: float = math.inf,
) -> dict[str, Any]:
    """score.py's figures for the events ``times``; with ``t_from``/``t_to``, those of one fold
    (windows whose onset, and false stops whose time, lie in [t_from, t_to)). The matching is
    always done on all events, as score.py does."""
    hits = match(times, labels)
    first: dict[int, float] = {}
    false_stop_times: list[float] = []
    for t, hit in zip(times, hits, strict=True):
        if hit is None:
            if t_from <= t < t_to:
                false_stop_times.append(float(t))
        else:
            first.setdefault(hit, t - labels.onsets[hit])
    scorable = [k for k, on in enumerate(labels.onsets)
                if on >= ignore_before and t_from <= on < t_to]
    delays = [first[k] for k in scorable if k in first]
    return {
        "caught": len(delays),
        "scorable": len(scorable),
        "false_stops": len(false_stop_times),
        "median_delay_s": round(statistics.median(delays), 4) if delays else None,
        "delays": [round(d, 4) for d in delays],
        "missed_windows": [k for k in scorable if k not in first],
        "false_stop_times": [round(t, 4) for t in false_stop_times],
    }


def score_folds(times: Sequence[float], labels: Labels, split: float = FOLD_SPLIT_S,
                ignore_before: float = IGNORE_BEFORE_S) -> dict[str, dict[str, Any]]:
    return {
        "A": score(times, labels, ignore_before=ignore_before, t_to=split),
        "B": score(times, labels, ignore_before=ignore_before, t_from=split),
    }


# --- the runs ----------------------------------------------------------------------------------


@dataclass
class Run:
    """What one method did on one log: its events, and per-sample arrays for the figures only
    (never written out)."""

    events: list[CollisionEvent]
    t: np.ndarray[Any, Any]
    abs_residue: np.ndarray[Any, Any]
    threshold: np.ndarray[Any, Any]
    collision: np.ndarray[Any, Any]
    motion: np.ndarray[Any, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    abs_change: np.ndarray[Any, Any] | None = None
    """|ΔR| of the detector's change test (D16), and its threshold; None for the baseline."""
    change_threshold: np.ndarray[Any, Any] | None = None

    @property
    def times(self) -> list[float]:
        return [e.t for e in self.events]


def replay(path: Path, params: DetectorParams, *, adapt_at: float | None = None,
           state: Path | None = None, rearm_s: float = REARM_S,
           keep_trace: bool = True) -> Run:
    """``vcs-edge replay PATH [--adapt-at S] [--state FILE]`` of a tabular log, as
    ``vcs_edge.cli.replay.run`` does it: default columns, state loaded if the file exists and
    written back at the end, events from ``replay_table``'s ``EventMerger``."""
    name = str(path)
    layout, handle = _open(name)
    detector = Detector(layout.n_joints, params)
    load_state_file(str(state) if state else None, detector)
    events: list[CollisionEvent] = []
    decisions: list[Decision] = []
    replay_table(
        name, detector, layout, iter_chunks(name, layout, handle), adapt_at=adapt_at,
        rearm_s=rearm_s, on_event=events.append,
        on_decision=decisions.append if keep_trace else None,
    )
    exported = detector.export_state()
    if state:
        save_state_file(str(state), exported)
    extra = {
        "coll_bias_a": [round(j.coll_bias, 4) for j in exported.joints],
        "learning_interrupted": exported.learning_interrupted,
        "sensitivity_at_end": detector.sensitivity.name,
        "rejected_samples": detector.counters.rejected,
    }
    if not keep_trace:
        empty = np.zeros((0, layout.n_joints))
        return Run(events, np.zeros(0), empty, empty, empty.astype(bool), None, extra)
    res = BatchResult.from_decisions(decisions, layout.n_joints)
    has_change = res.change.shape[1] > 0
    return Run(events, res.t, np.abs(res.residue), res.s_coll, res.collision, res.motion, extra,
               np.abs(res.change) if has_change else None,
               res.s_change if has_change else None)


def _open(name: str) -> tuple[Any, Any]:
    """Replay's own table reader: the default column layout and the open file."""
    header, handle = open_table(name)
    try:
        return resolve(Columns(), header, name), handle
    except BaseException:
        handle.close()
        raise


def read_arrays(path: Path) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any],
                                     np.ndarray[Any, Any]]:
    """t (N,), I and I_DM (N, n) of a tabular log, parsed by replay's own reader."""
    name = str(path)
    layout, handle = _open(name)
    chunks = list(iter_chunks(name, layout, handle))
    t = np.array([v for c in chunks for v in c.t], dtype=float)
    n = layout.n_joints
    measured = np.array([v for c in chunks for v in c.measured], dtype=float).reshape(-1, n)
    model = np.array([v for c in chunks for v in c.feedforward], dtype=float).reshape(-1, n)
    return t, measured, model


def constant_threshold(t: np.ndarray[Any, Any], measured: np.ndarray[Any, Any],
                       model: np.ndarray[Any, Any],
                       params: DetectorParams = DEFAULT) -> np.ndarray[Any, Any]:
    """Per joint, the largest filtered |R| of the free run after the warm-up (trip: |R| > it,
    so the free run itself never trips)."""
    abs_r = np.abs(filtered_residue(t, measured, model, params))
    peak = metrics.peak_after(t, abs_r, params.warmup_s)
    return metrics.zero_fa_threshold([peak], margin=0.0)


def constant_run(t: np.ndarray[Any, Any], measured: np.ndarray[Any, Any],
                 model: np.ndarray[Any, Any], threshold: np.ndarray[Any, Any],
                 params: DetectorParams = DEFAULT, rearm_s: float = REARM_S) -> Run:
    """The constant threshold on a log; its trips become events through replay's EventMerger."""
    residue = filtered_residue(t, measured, model, params)
    abs_r = np.abs(residue)
    trips = metrics.threshold_trips(abs_r, threshold, t, params.warmup_s)
    thr = tuple(float(v) for v in threshold)
    merger = EventMerger(rearm_s)
    events: list[CollisionEvent] = []
    for k in np.flatnonzero(trips.any(axis=1)):  # a sample without a trip opens no event
        decision = trip_decision(float(t[k]), [bool(v) for v in trips[k]])
        if merger.feed(decision):
            res = tuple(float(v) for v in residue[k])
            events.append(CollisionEvent(t=decision.t, joints=decision.joints, residue=res,
                                         threshold=thr))
    return Run(events, np.asarray(t), abs_r, np.broadcast_to(threshold, abs_r.shape), trips)


@dataclass(frozen=True)
class Inputs:
    free: Path
    collision: Path
    labels: Labels
    free_labels: Labels
    labels_path: Path | None
    free_labels_path: Path | None


def evaluate(inputs: Inputs, params: DetectorParams, *, adapt_at: float = ADAPT_AT_S,
             learning_time: float = LEARNING_TIME_S, methods: Sequence[str] = METHODS,
             ignore_before: float = IGNORE_BEFORE_S, split: float = FOLD_SPLIT_S,
             keep_trace: bool = True) -> tuple[dict[str, Any], dict[str, dict[str, Run]]]:
    """Scores per method (JSON-ready) and the runs behind them (for the figures)."""
    runs: dict[str, dict[str, Run]] = {}
    extra: dict[str, dict[str, Any]] = {}
    if "basic" in methods:
        runs["basic"] = {
            "free": replay(inputs.free, params, keep_trace=keep_trace),
            "collision": replay(inputs.collision, params, keep_trace=keep_trace),
        }
    if "adaptive" in methods:
        # As the CLI: --learning-time sets learning_time_s for the learning run only; the
        # collision run is a plain replay with --state.
        learn = params.updated({"learning_time_s": learning_time})
        with tempfile.TemporaryDirectory(prefix="bench-real-") as tmp:
            state = Path(tmp) / "st.json"
            free = replay(inputs.free, learn, adapt_at=adapt_at, state=state,
                          keep_trace=keep_trace)
            coll = replay(inputs.collision, params, state=state, keep_trace=keep_trace)
        runs["adaptive"] = {"free": free, "collision": coll}
        extra["adaptive"] = {"learned": free.extra}
    if "constant" in methods:
        t, i, m = read_arrays(inputs.free)
        thr = constant_threshold(t, i, m, params)
        runs["constant"] = {
            "free": constant_run(t, i, m, thr, params),
            "collision": constant_run(*read_arrays(inputs.collision), thr, params),
        }
        extra["constant"] = {"threshold_a": [round(float(v), 4) for v in thr]}
    out: dict[str, Any] = {}
    for name, pair in runs.items():
        out[name] = {
            "free": score(pair["free"].times, inputs.free_labels, ignore_before=ignore_before),
            "collision": score(pair["collision"].times, inputs.labels,
                               ignore_before=ignore_before),
            "folds": score_folds(pair["collision"].times, inputs.labels, split, ignore_before),
            "events": {
                run: [{"t": round(e.t, 4), "joints": list(e.joints)} for e in r.events]
                for run, r in pair.items()
            },
            **extra.get(name, {}),
        }
    return out, runs


# --- report ------------------------------------------------------------------------------------


def _fmt(v: float | None) -> str:
    return "–" if v is None else f"{v:.2f}"


def table(results: dict[str, Any], split: float = FOLD_SPLIT_S) -> str:
    lines = [
        "| method | free run: false stops | caught | false stops | median delay (s) | delays (s) "
        f"| fold A (t < {split:g} s): caught, false stops | fold B: caught, false stops |",
        "| --- | ---: | ---: | ---: | ---: | --- | ---: | ---: |",
    ]
    for name, r in results.items():
        c, f, a, b = r["collision"], r["free"], r["folds"]["A"], r["folds"]["B"]
        delays = ", ".join(f"{d:.2f}" for d in c["delays"]) or "–"
        lines.append(
            f"| {name} | {f['false_stops']} | {c['caught']}/{c['scorable']} | {c['false_stops']} "
            f"| {_fmt(c['median_delay_s'])} | {delays} "
            f"| {a['caught']}/{a['scorable']}, {a['false_stops']} "
            f"| {b['caught']}/{b['scorable']}, {b['false_stops']} |"
        )
    return "\n".join(lines)


# --- figures -----------------------------------------------------------------------------------

_MOTION_SHADE = {
    MotionState.MOVING.value: ("0.85", "MOVING (not tested)"),
    MotionState.REVERSING.value: ("#ffe0b3", "REVERSING"),
    MotionState.REVERSING_DM.value: ("#e0ccff", "REVERSING_DM"),
    MotionState.IMPULSE.value: ("#ffb3b3", "IMPULSE"),
}


def event_figure(run: Run, event: CollisionEvent, labels: Labels, title: str, path: Path,
                 before_s: float = 1.0, after_s: float = 1.0) -> Path:
    """Per joint |R|, the threshold, motion-state shading, trips, label windows around one
    event."""
    lo = int(np.searchsorted(run.t, event.t - before_s))
    hi = int(np.searchsorted(run.t, event.t + after_s))
    t = run.t[lo:hi]
    fig, axes = _joint_rows(run.abs_residue.shape[1], 8.0, 1.25, 0.09, 0.98)
    for j, ax in enumerate(axes):
        if run.motion is not None:
            for value, (color, _) in _MOTION_SHADE.items():
                mask = run.motion[lo:hi, j] == value
                if mask.any():  # one artist per state: a sample shades up to the next one
                    ax.fill_between(t, 0, 1, where=mask, step="post", color=color, lw=0,
                                    zorder=0, transform=ax.get_xaxis_transform())
            if (run.motion[lo:hi, j] == MotionState.STEADY.value).all():
                ax.text(0.995, 0.95, "motion: STEADY throughout", transform=ax.transAxes,
                        ha="right", va="top", fontsize=6, color="0.4")
        for on, end in zip(labels.onsets, labels.ends, strict=True):
            if end + LATE_S >= t[0] and on <= t[-1]:
                ax.axvspan(on, end, color="#b3e6b3", alpha=0.6, lw=0, zorder=0.5)
                ax.axvspan(end, end + LATE_S, color="#b3e6b3", alpha=0.25, lw=0, zorder=0.5)
        ax.plot(t, run.abs_residue[lo:hi, j], color="C0", lw=0.9, label="|R|")
        ax.plot(t, run.threshold[lo:hi, j], color="C3", lw=0.9, ls="--", label="S_coll")
        if run.abs_change is not None and run.change_threshold is not None:
            ax.plot(t, run.abs_change[lo:hi, j], color="C2", lw=0.9, label="|ΔR| (change test)")
            ax.plot(t, run.change_threshold[lo:hi, j], color="C2", lw=0.9, ls=":",
                    label="S_change")
        trips = run.collision[lo:hi, j]
        if trips.any():
            ax.plot(t[trips], run.abs_residue[lo:hi, j][trips], "o", color="C3", ms=2.5,
                    label="trip")
        ax.axvline(event.t, color="k", lw=0.8)
        ax.set_xlim(float(t[0]), float(t[-1]))
        ax.set_ylabel(f"J{j + 1} [A]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, lw=0.3, alpha=0.5)
    axes[0].legend(fontsize=6, ncol=3, loc="upper left")
    axes[-1].set_xlabel("t [s]   (green: label window, light: +0.1 s; grey: MOVING, "
                        "orange/violet: reversing, red: impulse)", fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=70)
    return path


def _joint_rows(n: int, width: float, row_h: float, left: float, right: float) -> tuple[Any, Any]:
    """A figure of one row of axes per joint, its margins fixed (a constrained layout takes a
    second a figure)."""
    fig = new_figure((width, row_h * n + 0.8), layout=None)
    h = fig.get_figheight()
    fig.subplots_adjust(left=left, right=right, top=1 - 0.35 / h, bottom=0.45 / h, hspace=0.15)
    return fig, np.atleast_1d(fig.subplots(n, 1, sharex=True))


def overview_figure(run: Run, labels: Labels, title: str, path: Path) -> Path:
    """The whole log for one method: per joint |R| and the threshold, windows and events."""
    fig, axes = _joint_rows(run.abs_residue.shape[1], 11.0, 1.1, 0.07, 0.99)
    hits = match(run.times, labels)
    for j, ax in enumerate(axes):
        for on, end in zip(labels.onsets, labels.ends, strict=True):
            ax.axvspan(on, end, color="#b3e6b3", alpha=0.6, lw=0)
        ax.plot(run.t, run.abs_residue[:, j], color="C0", lw=0.5)
        ax.plot(run.t, run.threshold[:, j], color="C3", lw=0.6, ls="--")
        for e, hit in zip(run.events, hits, strict=True):
            ax.axvline(e.t, color="k" if hit is not None else "r", lw=0.7)
        ax.set_ylabel(f"J{j + 1} [A]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[-1].set_xlabel("t [s]  (blue |R|, dashed S_coll; black: caught, red: false stop)",
                        fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=70)
    return path


def summary_figure(results: dict[str, Any], labels: Labels, path: Path, *,
                   split: float = FOLD_SPLIT_S, ignore_before: float = IGNORE_BEFORE_S,
                   title: str = "") -> Path:
    """A timeline per method and log: label windows, caught events, false stops. Event times
    and windows only, no samples."""
    fig = new_figure((10.0, 0.55 * 2 * len(results) + 1.2))
    ax = fig.add_subplot()
    lanes: list[str] = []
    for name, r in results.items():
        for run in ("free", "collision"):
            y = len(lanes)
            lanes.append(f"{name}: {'free run' if run == 'free' else 'collision log'}")
            if run == "collision":
                for on, end in zip(labels.onsets, labels.ends, strict=True):
                    color = "#b3e6b3" if on >= ignore_before else "0.85"
                    ax.add_patch(_rect(on, y - 0.35, end + LATE_S - on, 0.7, color))
                ev = [e["t"] for e in r["events"]["collision"]]
                hits = match(ev, labels)
                ok = [t for t, h in zip(ev, hits, strict=True) if h is not None]
                bad = [t for t, h in zip(ev, hits, strict=True) if h is None]
            else:
                ok, bad = [], [e["t"] for e in r["events"]["free"]]
            ax.plot(ok, [y] * len(ok), "v", color="k", ms=6)
            ax.plot(bad, [y] * len(bad), "x", color="r", ms=7, mew=1.8)
    ax.axvline(split, color="0.4", lw=0.8, ls=":")
    ax.set_yticks(range(len(lanes)), lanes, fontsize=8)
    ax.set_ylim(len(lanes) - 0.5, -0.5)
    ax.set_xlabel(f"t [s]   (green: label window + {LATE_S:g} s, grey: not scorable; "
                  f"▼ caught, × false stop; dotted: fold split at {split:g} s)", fontsize=8)
    ax.grid(True, axis="x", lw=0.3, alpha=0.5)
    ax.set_title(title, fontsize=9)
    fig.savefig(path, dpi=80)
    return path


def _rect(x: float, y: float, w: float, h: float, color: str) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), w, h, color=color, lw=0)


def write_figures(runs: dict[str, dict[str, Run]], inputs: Inputs, fig_dir: Path) -> list[Path]:
    """One figure per collision-log event (caught or false stop) and per free-run event, and an
    overview of the collision log per method."""
    fig_dir.mkdir(parents=True, exist_ok=True)
    for old in fig_dir.glob("*.png"):
        if old.name.split("-", 1)[0] in (*METHODS, "overview"):
            old.unlink()
    out: list[Path] = []
    for name, pair in runs.items():
        for run_name, run in pair.items():
            labels = inputs.labels if run_name == "collision" else inputs.free_labels
            for k, (event, hit) in enumerate(zip(run.events, match(run.times, labels),
                                                 strict=True)):
                kind = "false-stop" if hit is None else f"window{hit}"
                what = "false stop" if hit is None else (
                    f"window {hit} (onset {labels.onsets[hit]:.2f} s), "
                    f"delay {event.t - labels.onsets[hit]:.2f} s")
                joints = ",".join(str(j) for j in event.joints)
                title = f"{name}, {run_name} run, event at t = {event.t:.2f} s on J{joints}: {what}"
                path = fig_dir / f"{name}-{run_name}-{k:02d}-{kind}.png"
                out.append(event_figure(run, event, labels, title, path))
        out.append(overview_figure(pair["collision"], inputs.labels,
                                   f"{name}: {inputs.collision.name}",
                                   fig_dir / f"overview-{name}.png"))
    return out


# --- command line ------------------------------------------------------------------------------


def _labels_for(csv: Path) -> Path | None:
    path = csv.with_name(csv.name.removesuffix(".csv") + ".labels.json")
    return path if path.exists() else None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m bench.real", description=__doc__.split("\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA,
                    help="directory with the logs (default: ../shared/data/doosan-dev)")
    ap.add_argument("--free", type=Path,
                    help=f"the collision-free (learning) log (default DATA/{FREE})")
    ap.add_argument("--free-labels", type=Path,
                    help="labels of the free log (default: its .labels.json if any, else none)")
    ap.add_argument("--collision", type=Path, help=f"the labelled log (default DATA/{COLLISION})")
    ap.add_argument("--labels", type=Path, help="its labels (default: its .labels.json)")
    ap.add_argument("--adapt-at", type=float, default=ADAPT_AT_S, metavar="S")
    ap.add_argument("--learning-time", type=float, default=LEARNING_TIME_S, metavar="S")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a DetectorParams default (all methods); repeatable")
    ap.add_argument("--ignore-before", type=float, default=IGNORE_BEFORE_S, metavar="S")
    ap.add_argument("--fold-split", type=float, default=FOLD_SPLIT_S, metavar="S")
    ap.add_argument("--json", type=Path, metavar="OUT", help="write the results here")
    ap.add_argument("--fig-dir", type=Path, default=FIG_DIR,
                    help="per-event figures and overviews (default bench/results/real/)")
    ap.add_argument("--summary-png", type=Path, metavar="PNG",
                    help="the summary timeline (default FIG_DIR/summary.png)")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--quick", action="store_true",
                    help="CI: adaptive and constant only, no figures")
    return ap


def _inputs(args: argparse.Namespace) -> Inputs | None:
    free = args.free or args.data / FREE
    collision = args.collision or args.data / COLLISION
    if (args.free is None or args.collision is None) and not args.data.is_dir():
        return None
    for p in (free, collision):
        if not p.is_file():
            raise FileNotFoundError(f"no such log: {p}")
    labels_path = args.labels or _labels_for(collision)
    if labels_path is None:
        raise FileNotFoundError(f"no labels for {collision}: give --labels")
    free_labels_path = args.free_labels or _labels_for(free)
    return Inputs(free, collision, Labels.load(labels_path), Labels.load(free_labels_path),
                  labels_path, free_labels_path)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        params = DEFAULT.updated(parse_set(args.set))
        inputs = _inputs(args)
    except (VcsEdgeError, ValueError, FileNotFoundError) as exc:
        print(f"bench.real: {exc}", file=sys.stderr)
        return 2
    if inputs is None:
        print(f"bench.real: no data at {args.data} (the real logs are not in this checkout); "
              "nothing measured")
        return 0
    methods = QUICK_METHODS if args.quick else METHODS
    figures = not (args.quick or args.no_figures)
    try:
        results, runs = evaluate(inputs, params, adapt_at=args.adapt_at,
                                 learning_time=args.learning_time, methods=methods,
                                 ignore_before=args.ignore_before, split=args.fold_split,
                                 keep_trace=figures)
    except (VcsEdgeError, ValueError) as exc:
        print(f"bench.real: {exc}", file=sys.stderr)
        return 2
    print(f"{inputs.free.name} → {inputs.collision.name}: adapt at {args.adapt_at:g} s, "
          f"learning {args.learning_time:g} s"
          + (f"; --set {' '.join(args.set)}" if args.set else ""))
    print(table(results, args.fold_split))
    if "constant" in results:
        print(f"constant threshold (A): {results['constant']['threshold_a']}")
    if "adaptive" in results:
        print(f"learned Coll_bias (A): {results['adaptive']['learned']['coll_bias_a']}")
    written: list[Path] = []
    if figures:
        written = write_figures(runs, inputs, args.fig_dir)
        summary = args.summary_png or args.fig_dir / "summary.png"
        summary.parent.mkdir(parents=True, exist_ok=True)
        written.append(summary_figure(
            results, inputs.labels, summary, split=args.fold_split,
            ignore_before=args.ignore_before,
            title=f"{inputs.free.name} (learning) → {inputs.collision.name}"))
        print(f"{len(written)} figures in {args.fig_dir}"
              + (f" and {summary}" if args.summary_png else ""))
    if args.json:
        doc = {
            "command": command_line("bench.real", argv),
            "date": datetime.now(UTC).strftime("%Y-%m-%d"),
            "free": inputs.free.name,
            "collision": inputs.collision.name,
            "protocol": {"adapt_at_s": args.adapt_at, "learning_time_s": args.learning_time,
                         "rearm_s": REARM_S},
            "scoring": {"late_s": LATE_S, "ignore_before_s": args.ignore_before,
                        "fold_split_s": args.fold_split},
            "params": params.as_dict(),
            "methods": results,
        }
        write_json(args.json, doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
