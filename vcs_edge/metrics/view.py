"""The screen of ``vcs-edge top``, drawn with ``rich`` (the ``top`` extra): one pure function of
what was last read, so that a test renders it to a recording console and reads the text.

Why rich: a well-kept library that knows the terminal (size, colours, the alternate screen), so
there is not one hand-written escape code here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from vcs_edge.metrics.scrape import JointReading, Reading

RED_ABOVE = 0.8
"""A bar (and a peak) turns red above this fraction of S_coll: little margin left."""
BAR_WIDTH = 30
N_EVENTS = 5

_STATE_STYLE = {
    "STARTING": "yellow",
    "IDLE": "dim",
    "MONITORING": "bold green",
    "LEARNING": "bold cyan",
    "MUTED": "bold yellow",
    "COLLISION": "bold white on red",
    "FAULT": "bold white on red",
}


@dataclass(frozen=True, slots=True)
class EventLine:
    """One event file, as the events panel lists it."""

    wall_time: float | None
    kind: str
    joints: tuple[int, ...] = ()
    reason: str | None = None
    name: str = ""

    @classmethod
    def from_meta(cls, name: str, meta: dict[str, Any] | None) -> EventLine:
        if meta is None:
            return cls(None, "damaged", name=name)
        wall = meta.get("wall_time")
        joints = tuple(int(j) for j in meta.get("joints") or () if str(j).isdigit())
        return cls(
            float(wall) if isinstance(wall, int | float) else None,
            str(meta.get("kind", "?")),
            joints,
            None if meta.get("reason") is None else str(meta["reason"]),
            name,
        )


@dataclass(frozen=True, slots=True)
class View:
    """Everything one frame shows."""

    endpoint: str
    snapshot: Reading | None = None
    error: str | None = None
    """Why the last scrape failed (then ``snapshot`` is not shown: stale numbers mislead)."""
    reachable: bool = False
    """With ``error``: something answered, but not with this robot's metrics."""
    last_ok: float | None = None
    """Wall time of the last good scrape."""
    attempted: float | None = None
    """Wall time of the last scrape, good or not."""
    robot: str | None = None
    """The config's robot name (the header's name while the endpoint is unreachable)."""
    events: Sequence[EventLine] = field(default_factory=tuple)
    events_dir: str | None = None
    events_error: str | None = None


def state_style(state: str | None) -> str:
    return _STATE_STYLE.get((state or "").upper(), "")


def bar_style(fill: float | None) -> str:
    """Green with margin, red above :data:`RED_ABOVE` of S_coll."""
    return "red" if fill is not None and fill > RED_ABOVE else "green"


def _clock(t: float | None) -> str:
    return "-" if t is None else time.strftime("%H:%M:%S", time.localtime(t)) + f"{t % 1:.1f}"[1:]


def _amps(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.3f}"


def _ratio(v: float | None) -> Text:
    if v is None or not math.isfinite(v):
        return Text("-")
    return Text(f"{v:.2f}", style=bar_style(v))


def _state(state: str | None) -> Text:
    return Text((state or "?").upper(), style=state_style(state))


def _header(view: View) -> RenderableType:
    snap = view.snapshot
    robot = snap.robot if snap else (view.robot or "?")
    grid = Table.grid(padding=(0, 3))
    for _ in range(4):
        grid.add_column()
    if snap is None:
        grid.add_row(
            Text.assemble(("robot ", "dim"), (robot, "bold")),
            Text.assemble(("daemon ", "dim"), ("UNKNOWN", "bold yellow")),
            "",
            Text.assemble(("tried ", "dim"), _clock(view.attempted)),
        )
    else:
        armed = "-" if snap.armed is None else ("yes" if snap.armed else "no")
        grid.add_row(
            Text.assemble(("robot ", "dim"), (robot, "bold")),
            Text.assemble(("daemon ", "dim"), _state(snap.daemon_state)),
            Text.assemble(("armed ", "dim"), (armed, "bold" if snap.armed else "")),
            Text.assemble(("sensitivity ", "dim"), (snap.sensitivity or "?").upper()),
        )
        grid.add_row(
            Text.assemble(("profile ", "dim"), _count(snap.profile)),
            Text.assemble(("bias generation ", "dim"), _count(snap.bias_generation)),
            Text.assemble(
                ("collisions ", "dim"),
                _count(snap.collisions),
                ("  stops sent ", "dim"),
                _count(snap.stops_sent),
            ),
            Text.assemble(("scraped ", "dim"), _clock(snap.taken_at)),
        )
    return Group(grid, Text.assemble(("endpoint ", "dim"), view.endpoint))


def _count(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:g}"


def _bar(j: JointReading) -> RenderableType:
    fill = j.fill
    style = bar_style(fill)
    done = 0.0 if fill is None or not math.isfinite(fill) else max(0.0, min(fill, 1.0))
    return ProgressBar(
        total=1.0,
        completed=done,
        width=BAR_WIDTH,
        complete_style=style,
        finished_style=f"bold {style}",
        pulse=False,
        animation_time=0.0,
    )


def _joints(snap: Reading) -> Table:
    table = Table(title=None, expand=False, header_style="bold", box=None, padding=(0, 1))
    table.add_column("joint", justify="right")
    table.add_column(f"|R| / S_coll (red > {RED_ABOVE:g})", no_wrap=True)
    table.add_column("ratio", justify="right")
    table.add_column("|R| A", justify="right")
    table.add_column("S_coll A", justify="right")
    table.add_column("peak 60 s", justify="right")
    table.add_column("motion")
    table.add_column("learned A", justify="right")
    table.add_column("applied A", justify="right")
    table.add_column("m̂err A", justify="right")
    for j in snap.joints:
        table.add_row(
            str(j.joint),
            _bar(j),
            _ratio(j.fill),
            _amps(None if j.residue is None else abs(j.residue)),
            _amps(j.threshold),
            _ratio(j.peak_ratio),
            (j.motion or "-").upper(),
            _amps(j.coll_ident),
            _amps(j.applied_bias),
            _amps(j.model_error),
        )
    return table


def _events(view: View) -> RenderableType:
    if view.events_dir is None:
        return Text("no events directory (give --config or --events-dir)", style="dim")
    if view.events_error:
        return Text(f"events: {view.events_error}", style="yellow")
    if not view.events:
        return Text(f"no events in {view.events_dir}", style="dim")
    table = Table(box=None, header_style="bold", padding=(0, 1))
    table.add_column("time")
    table.add_column("kind")
    table.add_column("joints")
    table.add_column("reason")
    table.add_column("file", style="dim")
    for ev in view.events[-N_EVENTS:]:
        when = (
            "?"
            if ev.wall_time is None
            else time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(ev.wall_time))
        )
        style = "bold red" if ev.kind == "collision" else ("yellow" if ev.kind != "?" else "")
        table.add_row(
            when,
            Text(ev.kind, style=style),
            ",".join(map(str, ev.joints)) or "-",
            ev.reason or "-",
            ev.name,
        )
    return table


def render(view: View, *, live: bool = False) -> RenderableType:
    """The whole frame: header, per-joint table (or why there is none), last events. ``live``:
    the frame of a refreshing view (it retries, Ctrl-C quits), not of ``--once``."""
    if view.snapshot is not None:
        body: RenderableType = _joints(view.snapshot)
    else:
        since = "" if view.last_ok is None else f" (last good scrape {_clock(view.last_ok)})"
        what = "endpoint unusable: " if view.reachable else "endpoint unreachable: "
        body = Text.assemble((what, "bold red"), (view.error or "?", "red"), since, "; retrying")
    parts: list[RenderableType] = [
        Panel(_header(view), title="vcs-edge top", title_align="left"),
        Panel(body, title="joints", title_align="left"),
        Panel(_events(view), title=f"last {N_EVENTS} events", title_align="left"),
    ]
    if live:
        parts.append(Text("Ctrl-C quits", style="dim"))
    return Group(*parts)
