"""Replay of a tabular CSV log (time, measured and feedforward currents) through the detector.

The column layout is the one ``vcs-edge simulate`` writes (``t``, ``i_1..i_n``, ``idm_1..idm_n``,
``cycle_start``) unless the caller names other columns. Rows are numbered as lines of the file
(the header is row 1), so an error message points at the line a user opens in an editor.

A cell that is empty, ``nan`` or ``inf`` is not an error: the detector rejects that sample and it
is counted. A cell that is not a number, a missing column or a time that does not increase is an
:class:`~vcs_edge.errors.InputError`.
"""

from __future__ import annotations

import csv
import itertools
import math
import re
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import KW_ONLY, dataclass
from typing import NamedTuple, TextIO

from vcs_edge.detector import Decision, Detector
from vcs_edge.detector.merger import EventMerger
from vcs_edge.errors import InputError
from vcs_edge.replay.report import Finding, LearningReport, Peak, Watch

_MISSING = ("", "nan", "+nan", "-nan", "inf", "+inf", "-inf", "infinity", "-infinity")


@dataclass(frozen=True)
class Columns:
    """Which columns to read, and the per-joint factor that turns each into amperes."""

    time: str = "t"
    measured: tuple[str, ...] | None = None
    feedforward: tuple[str, ...] | None = None
    measured_scale: tuple[float, ...] = (1.0,)
    feedforward_scale: tuple[float, ...] = (1.0,)
    cycle: str | None = None
    """None: use ``cycle_start`` if the file has it."""


@dataclass(frozen=True)
class Layout:
    """Columns resolved against a header."""

    time: int
    measured: tuple[int, ...]
    feedforward: tuple[int, ...]
    measured_scale: tuple[float, ...]
    feedforward_scale: tuple[float, ...]
    cycle: int | None
    names: tuple[str, ...]

    @property
    def n_joints(self) -> int:
        return len(self.measured)


@dataclass(frozen=True)
class CollisionEvent:
    t: float
    joints: tuple[int, ...]
    residue: tuple[float, ...]
    threshold: tuple[float, ...]

    def as_json(self) -> dict[str, object]:
        return {
            "event": "collision",
            "t": self.t,
            "joints": list(self.joints),
            "residue": list(self.residue),
            "threshold": list(self.threshold),
        }


@dataclass(frozen=True)
class ReplaySummary:
    samples: int
    duration_s: float
    collisions: int
    rejected_samples: int
    _: KW_ONLY
    learning: LearningReport
    """Sensitivity, bias generation, when the learning started and finished, per joint the
    learned Coll_ident, the applied bias and which value decided it."""
    peaks: tuple[Peak, ...]
    """Per joint the peak |R|/S_coll over the tested samples, and when."""
    interrupted: bool = False
    warnings: tuple[Finding, ...] = ()

    def as_json(self) -> dict[str, object]:
        return {
            "event": "summary",
            "samples": self.samples,
            "duration_s": self.duration_s,
            "collisions": self.collisions,
            "rejected_samples": self.rejected_samples,
            "interrupted": self.interrupted,
            "learning": self.learning.as_json(),
            "peak_ratio": [p.as_json() for p in self.peaks],
            "warnings": [w.as_json() for w in self.warnings],
        }


def _numbered(prefix: str, header: Sequence[str]) -> tuple[str, ...] | None:
    """``prefix1..prefixN`` as in the header, if they form the run 1..N."""
    pattern = re.compile(re.escape(prefix) + r"(\d+)$")
    found = {int(m.group(1)): name for name in header if (m := pattern.match(name))}
    if not found:
        return None
    n = max(found)
    if sorted(found) != list(range(1, n + 1)):
        return None
    return tuple(found[k] for k in range(1, n + 1))


def _scales(name: str, scales: tuple[float, ...], n: int, path: str) -> tuple[float, ...]:
    if len(scales) == 1:
        return scales * n
    if len(scales) != n:
        raise InputError(
            f"--{name} has {len(scales)} values for {n} joints (give 1 or {n})", path=path
        )
    return scales


def resolve(columns: Columns, header: Sequence[str], path: str) -> Layout:
    index = {name: k for k, name in enumerate(header)}

    def find(name: str, what: str) -> int:
        if name not in index:
            shown = ", ".join(header[:12]) + (", …" if len(header) > 12 else "")
            raise InputError(f"{what} column {name!r} not found (columns: {shown})", path=path)
        return index[name]

    measured = columns.measured or _numbered("i_", header)
    feedforward = columns.feedforward or _numbered("idm_", header)
    if measured is None:
        raise InputError("no measured-current columns: name them with --measured", path=path)
    if feedforward is None:
        raise InputError("no feedforward-current columns: name them with --feedforward", path=path)
    if len(measured) != len(feedforward):
        raise InputError(
            f"{len(measured)} measured columns but {len(feedforward)} feedforward columns",
            path=path,
        )
    n = len(measured)
    if not 1 <= n <= 12:
        raise InputError(f"{n} joints; vcs-edge handles 1 to 12", path=path)
    if columns.cycle is not None:
        cycle: int | None = find(columns.cycle, "cycle")
    else:
        cycle = index.get("cycle_start")
    return Layout(
        time=find(columns.time, "time"),
        measured=tuple(find(c, "measured") for c in measured),
        feedforward=tuple(find(c, "feedforward") for c in feedforward),
        measured_scale=_scales("measured-scale", columns.measured_scale, n, path),
        feedforward_scale=_scales("feedforward-scale", columns.feedforward_scale, n, path),
        cycle=cycle,
        names=tuple(header),
    )


class Row(NamedTuple):
    """One data row in amperes, as the row-by-row parser reads it."""

    line: int
    t: float
    measured: list[float]
    feedforward: list[float]
    cycle_start: bool


class Chunk(NamedTuple):
    """Consecutive data rows in amperes, column by column: what the replay loop iterates
    (no object per row)."""

    lines: Sequence[int]
    """The file line of each row (a ``range`` when numpy read the chunk)."""
    t: list[float]
    measured: list[list[float]]
    feedforward: list[list[float]]
    cycle_start: list[bool]

    @classmethod
    def of_rows(cls, rows: Sequence[Row]) -> Chunk:
        return cls(
            [r.line for r in rows],
            [r.t for r in rows],
            [r.measured for r in rows],
            [r.feedforward for r in rows],
            [r.cycle_start for r in rows],
        )


CHUNK_ROWS = 20_000


def open_table(path: str) -> tuple[list[str], TextIO]:
    """The header cells and the open file, positioned on the first data line."""
    try:
        handle = open(path, newline="", encoding="utf-8")  # noqa: SIM115 - the caller closes it
    except OSError as exc:
        raise InputError(f"cannot open: {exc.strerror}", path=path) from None
    try:
        first = handle.readline()
    except UnicodeDecodeError as exc:
        handle.close()
        raise InputError(f"not a text file: {exc.reason}", path=path, row=1) from None
    if not first.strip():
        handle.close()
        raise InputError("the file is empty or has no header", path=path, row=1)
    header = [h.strip() for h in next(csv.reader([first]))]
    return header, handle


def iter_chunks(path: str, layout: Layout, handle: TextIO) -> Iterator[Chunk]:
    """The data rows as samples in amperes, parsed and yielded a chunk at a time.

    A chunk is parsed by numpy's C reader; a chunk it refuses (an empty or non-numeric cell, a
    short row) is parsed again row by row, which rejects the sample or raises the precise error
    (after yielding the rows before it, so that they are replayed first).
    """
    import numpy as np

    cols = (layout.time, *layout.measured, *layout.feedforward)
    if layout.cycle is not None:
        cols = (*cols, layout.cycle)
    n = layout.n_joints
    m_scale = np.array(layout.measured_scale)
    f_scale = np.array(layout.feedforward_scale)
    line = 1
    with handle:
        while True:
            try:
                lines = list(itertools.islice(handle, CHUNK_ROWS))
            except UnicodeDecodeError as exc:
                raise InputError(f"not a text file: {exc.reason}", path=path) from None
            if not lines:
                return
            first_line = line + 1
            line += len(lines)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # numpy warns on blank lines
                    arr = np.loadtxt(
                        lines, delimiter=",", usecols=cols, ndmin=2, dtype=float, comments=None
                    )
                if arr.shape[0] != sum(1 for ln in lines if ln.strip()):
                    raise ValueError("blank lines")
            except ValueError:
                yield from _rows_slowly(path, layout, lines, first_line)
                continue
            time_col = arr[:, 0]
            bad = np.flatnonzero(~np.isfinite(time_col))
            good = int(bad[0]) if len(bad) else len(time_col)
            measured = (arr[:good, 1 : 1 + n] * m_scale).tolist()
            feedforward = (arr[:good, 1 + n : 1 + 2 * n] * f_scale).tolist()
            if layout.cycle is not None:
                marks = arr[:good, -1]
                cycles = ((marks != 0.0) & ~np.isnan(marks)).tolist()
            else:
                cycles = [False] * good
            if good:
                rows = range(first_line, first_line + good)
                yield Chunk(rows, time_col[:good].tolist(), measured, feedforward, cycles)
            if len(bad):
                raise InputError(
                    "the time is missing",
                    path=path,
                    row=first_line + good,
                    column=layout.names[layout.time],
                )


def _rows_slowly(path: str, layout: Layout, lines: list[str], first_line: int) -> Iterator[Chunk]:
    rows: list[Row] = []
    try:
        for k, cells in enumerate(csv.reader(lines)):
            if cells:
                rows.append(parse(path, layout, cells, first_line + k))
    except InputError:
        if rows:
            yield Chunk.of_rows(rows)
        raise
    if rows:
        yield Chunk.of_rows(rows)


def _cell(cells: list[str], k: int, line: int, layout: Layout, path: str) -> float:
    """A cell as float; NaN for an empty/nan/inf cell (the sample is then rejected)."""
    try:
        text = cells[k]
    except IndexError:
        raise InputError(
            f"the row has {len(cells)} cells, the header {len(layout.names)}",
            path=path,
            row=line,
        ) from None
    try:
        value = float(text)
    except ValueError:
        if text.strip().lower() in _MISSING:
            return math.nan
        raise InputError(
            f"{text!r} is not a number", path=path, row=line, column=layout.names[k]
        ) from None
    return value if math.isfinite(value) else math.nan


def parse(path: str, layout: Layout, cells: list[str], line: int) -> Row:
    t = _cell(cells, layout.time, line, layout, path)
    if math.isnan(t):
        raise InputError(
            "the time is missing", path=path, row=line, column=layout.names[layout.time]
        )
    measured = [
        _cell(cells, k, line, layout, path) * s
        for k, s in zip(layout.measured, layout.measured_scale, strict=True)
    ]
    feedforward = [
        _cell(cells, k, line, layout, path) * s
        for k, s in zip(layout.feedforward, layout.feedforward_scale, strict=True)
    ]
    cycle = False
    if layout.cycle is not None:
        c = _cell(cells, layout.cycle, line, layout, path)
        cycle = c == c and c != 0.0  # NaN counts as no marker
    return Row(line, t, measured, feedforward, cycle)


def replay_table(
    path: str,
    detector: Detector,
    layout: Layout,
    chunks: Iterable[Chunk],
    *,
    adapt_at: float | None = None,
    rearm_s: float = 0.5,
    on_event: Callable[[CollisionEvent], None] | None = None,
    on_progress: Callable[[int], None] | None = None,
    on_decision: Callable[[Decision], None] | None = None,
) -> ReplaySummary:
    """Stream the rows through the detector; calls ``on_event`` as each event opens. Ctrl-C
    ends the replay early: the summary is then marked ``interrupted``."""
    merger = EventMerger(rearm_s)
    watch = Watch(detector.n_joints)
    samples = 0
    rejected_before = detector.counters.rejected
    collisions = 0
    t_first: float | None = None
    t_last = -math.inf
    request_pending = adapt_at is not None
    step = detector.step_values
    feed = watch.feed
    opens = merger.feed
    interrupted = False
    try:
        for chunk in chunks:
            if t_first is None and chunk.t:
                t_first = chunk.t[0]
            for k, (t, measured, feedforward, cycle_start) in enumerate(
                zip(chunk.t, chunk.measured, chunk.feedforward, chunk.cycle_start, strict=True)
            ):
                if t <= t_last:
                    raise InputError(
                        f"time {t!r} does not increase (previous {t_last!r})",
                        path=path,
                        row=chunk.lines[k],
                        column=layout.names[layout.time],
                    )
                t_last = t
                request = False
                if request_pending and adapt_at is not None and t >= adapt_at:
                    request = True
                    request_pending = False
                decision = step(t, measured, feedforward, request, cycle_start)
                feed(decision, cycle_start)
                samples += 1
                if on_decision is not None:
                    on_decision(decision)
                if opens(decision):
                    collisions += 1
                    if on_event is not None:
                        on_event(
                            CollisionEvent(
                                t=t,
                                joints=decision.joints,
                                residue=decision.residue,
                                threshold=decision.s_coll,
                            )
                        )
            if on_progress is not None:
                on_progress(samples)
    except KeyboardInterrupt:
        interrupted = True
    rejected = detector.counters.rejected - rejected_before
    cycle = None if layout.cycle is None else f"column {layout.names[layout.cycle]!r}"
    return ReplaySummary(
        samples=samples,
        duration_s=(t_last - t_first) if t_first is not None else 0.0,
        collisions=collisions,
        rejected_samples=rejected,
        interrupted=interrupted,
        learning=watch.learning(detector),
        peaks=watch.peaks(),
        warnings=tuple(
            watch.findings(
                detector,
                samples=samples,
                rejected_samples=rejected,
                adapt_at=adapt_at,
                marker_source=cycle,
                missing_marker="the file has no cycle_start column (name it with --cycle-column)",
                interrupted=interrupted,
            )
        ),
    )
