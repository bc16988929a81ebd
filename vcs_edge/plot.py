"""The paper-style figure of an event file (Indri et al. 2017, Figs. 11 and 14).

Per joint: the residue |R|, the bias-estimation threshold S_ident (eq. 12) and the threshold of
the collision test α·S = S_coll (eq. 17), with the motion states of the FSM shaded (the test is
skipped in MOVING), the sensitivity FSM's phases (init, learning, adapt) in a strip on top, the
set instant, and the trip instant marked. A right-hand column zooms on the trip.

matplotlib comes from the ``plot`` extra; it is imported on first use and only its Agg canvas is
used (no pyplot, no GUI backend, no global state), so this works headless and inside other
programs. Used by ``vcs-edge plot`` and ``vcs-edge demo``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vcs_edge.errors import EnvironmentProblem, InputError

ZOOM_BEFORE_S = 0.12
ZOOM_AFTER_S = 0.06

# Motion FSM states (vcs_edge.detector.MotionState values) shaded, with their colours.
_MOTION = (
    (1, "moving (test skipped)", "#d9d9d9"),
    (2, "reversing", "#fde9a9"),
    (3, "reversing_DM", "#cde6c7"),
    (4, "impulse", "#e6ccf0"),
)
# Sensitivity FSM (SensitivityState values) for the top strip.
_SENSITIVITY = (
    (0, "idle", "#f2f2f2"),
    (1, "init", "#fdd49e"),
    (2, "learning", "#fdae6b"),
    (3, "adapt", "#9ecae1"),
)
_R_COLOR = "#1f4e99"
_IDENT_COLOR = "#2ca02c"
_COLL_COLOR = "#d62728"


class PlotDependencyError(EnvironmentProblem):
    """matplotlib (the 'plot' extra) is not installed."""


def _matplotlib() -> tuple[Any, Any]:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise PlotDependencyError(
            "plotting needs matplotlib: install the 'plot' extra (pip install 'vcs-edge[plot]')"
        ) from exc
    return Figure, FigureCanvasAgg


def load_event(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(meta, arrays)`` of an event file, or :class:`InputError` naming the file."""
    from vcs_edge.eventfile import read_event

    if not path.is_file():
        raise InputError("no such event file", path=str(path))
    try:
        meta, arrays = read_event(path)
    except Exception as exc:  # a damaged or foreign file: zip, npz, JSON or pickle errors
        # numpy's own text for an .npz of Python objects advises allow_pickle: not ours to give
        detail = f"{type(exc).__name__}: {exc}"
        if "pickle" in detail:
            detail = "it holds Python objects"
        raise InputError(f"not a vcs-edge event file ({detail})", path=str(path)) from None
    required = ("t", "residue", "s_coll", "s_ident", "motion", "sensitivity")
    missing = [k for k in required if k not in arrays]
    if missing:
        raise InputError(f"event file lacks {', '.join(missing)}", path=str(path))
    if len(arrays["t"]) < 2:
        raise InputError("event file holds fewer than two samples", path=str(path))
    return meta, arrays


def image_formats() -> tuple[str, ...]:
    """The image suffixes matplotlib can write (without the dot)."""
    figure_cls, canvas = _matplotlib()
    return tuple(sorted(canvas(figure_cls()).get_supported_filetypes()))


def _check_format(out: Path) -> None:
    suffix = out.suffix.lower().lstrip(".")
    known = image_formats()
    if suffix not in known:
        raise InputError(
            f"cannot draw {f'a .{suffix}' if suffix else 'an image without a suffix'}; use one of "
            + ", ".join(f".{k}" for k in known),
            path=str(out),
        )


def plot_event(
    event: Path | str,
    out: Path | str,
    *,
    joints: Sequence[int] | None = None,
    marks: Mapping[str, float] | None = None,
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """Render the event file ``event`` to ``out`` (PNG, or any format matplotlib knows by the
    suffix). ``joints``: 1-based joints to show (default all); ``marks``: extra labelled
    instants (e.g. the simulator's first contact). Returns ``out``."""
    event, out = Path(event), Path(out)
    _check_format(out)
    meta, arrays = load_event(event)
    fig = figure(meta, arrays, joints=joints, marks=marks, title=title or event.name)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return out


def figure(
    meta: Mapping[str, Any],
    arrays: Mapping[str, Any],
    *,
    joints: Sequence[int] | None = None,
    marks: Mapping[str, float] | None = None,
    title: str = "",
) -> Any:
    """The matplotlib ``Figure`` (Agg canvas attached) of one event."""
    import numpy as np

    figure_cls, canvas_cls = _matplotlib()
    from matplotlib.patches import Patch

    t = np.asarray(arrays["t"], dtype=float)
    r = np.abs(np.asarray(arrays["residue"], dtype=float))
    s_coll = np.asarray(arrays["s_coll"], dtype=float)
    s_ident = np.asarray(arrays["s_ident"], dtype=float)
    motion = np.asarray(arrays["motion"])
    sens = np.asarray(arrays["sensitivity"])
    collision = np.asarray(arrays.get("collision", np.zeros_like(r, dtype=bool)), dtype=bool)
    n = r.shape[1]
    picked = list(joints) if joints else list(range(1, n + 1))
    for j in picked:
        if not 1 <= j <= n:
            raise InputError(f"joint {j} is not in 1..{n}")
    t_trip = float(meta["t"]) if meta.get("t") is not None else None
    tripped = {int(j) for j in meta.get("joints", [])}
    set_times = [float(t[k]) for k in np.flatnonzero((sens[1:] == 3) & (sens[:-1] == 2)) + 1]
    zoom = t_trip is not None and t[0] <= t_trip <= t[-1]

    rows = len(picked)
    fig = figure_cls(figsize=(13.0 if zoom else 10.0, 1.25 + 1.55 * rows), layout="constrained")
    canvas_cls(fig)
    grid = fig.add_gridspec(
        rows + 1,
        2 if zoom else 1,
        height_ratios=[0.22] + [1.0] * rows,
        width_ratios=[3.2, 1.0] if zoom else [1.0],
    )
    strip = fig.add_subplot(grid[0, 0])
    _shade(strip, t, sens, _SENSITIVITY, alpha=1.0)
    _label_runs(strip, t, sens, _SENSITIVITY, set_times)
    strip.set_yticks([])
    strip.set_xlim(t[0], t[-1])
    strip.tick_params(labelbottom=False)
    strip.set_ylabel("FSM", rotation=0, ha="right", va="center", fontsize=8)

    axes = []
    for row, j in enumerate(picked, start=1):
        ax = fig.add_subplot(grid[row, 0], sharex=strip)
        axes.append(ax)
        cols = [(ax, t[0], t[-1])]
        if zoom:
            assert t_trip is not None
            zax = fig.add_subplot(grid[row, 1])
            cols.append((zax, t_trip - ZOOM_BEFORE_S, t_trip + ZOOM_AFTER_S))
        for a, lo, hi in cols:
            k = j - 1
            _shade(a, t, motion[:, k], _MOTION, alpha=0.8)
            a.plot(t, r[:, k], color=_R_COLOR, lw=0.7, label="|R|")
            a.plot(t, s_ident[:, k], color=_IDENT_COLOR, lw=1.0, ls="--", label="S_ident")
            a.plot(t, s_coll[:, k], color=_COLL_COLOR, lw=1.2, label="α·S = S_coll")
            hits = np.flatnonzero(collision[:, k])
            if hits.size:
                a.plot(t[hits], r[hits, k], "x", color=_COLL_COLOR, ms=5, mew=1.2)
            for ts in set_times:
                a.axvline(ts, color="#08519c", lw=1.0, ls=":")
            for label, tm in (marks or {}).items():
                a.axvline(tm, color="#555555", lw=0.9, ls="-.", label=label)
            if t_trip is not None:
                a.axvline(t_trip, color=_COLL_COLOR, lw=1.0, alpha=0.7)
            in_view = (t >= lo) & (t <= hi)
            a.set_xlim(lo, hi)
            top = _top(r[in_view, k], s_coll[in_view, k], s_ident[in_view, k], t_trip, t[in_view])
            a.set_ylim(0.0, top)
            if in_view.any() and float(np.nanmax(r[in_view, k])) > top:
                peak = int(np.nanargmax(np.where(in_view, r[:, k], -np.inf)))
                a.annotate(
                    f"|R| peak {r[peak, k]:.2f} A",
                    (t[peak], 1.0),
                    xycoords=("data", "axes fraction"),
                    xytext=(4, -10),
                    textcoords="offset points",
                    fontsize=7,
                    color=_R_COLOR,
                )
            a.tick_params(labelsize=8)
            a.grid(True, lw=0.3, alpha=0.5)
        name = f"joint {j}" + ("  (tripped)" if j in tripped else "")
        ax.set_ylabel(f"{name}\nA", fontsize=8)
        if j in tripped:
            ax.yaxis.label.set_color(_COLL_COLOR)
        if row < rows:
            ax.tick_params(labelbottom=False)
            if zoom:
                cols[1][0].tick_params(labelbottom=False)
    axes[-1].set_xlabel("t [s] (sample time)")
    if zoom:
        fig.axes[-1].set_xlabel("t [s], around the trip")

    for ts in set_times:
        _mark(strip, ts, "set", "#08519c", ls=":")
    if t_trip is not None:
        _mark(strip, t_trip, "trip", _COLL_COLOR)

    handles, labels = axes[0].get_legend_handles_labels()
    keep = dict(zip(labels, handles, strict=True))
    extra = [Patch(color=c, label=name) for _, name, c in _MOTION]
    fig.legend(
        [*keep.values(), *extra],
        [*keep.keys(), *(p.get_label() for p in extra)],
        loc="outside lower center",
        ncol=len(keep) + len(extra),
        fontsize=8,
        frameon=False,
    )
    fig.suptitle(_title(meta, title), fontsize=10)
    return fig


def _mark(strip: Any, t: float, label: str, color: str, *, ls: str = "-") -> None:
    """A vertical line across the top strip, labelled at its top."""
    strip.axvline(t, color=color, lw=1.0, ls=ls)
    strip.annotate(
        label,
        (t, 1.0),
        xycoords=("data", "axes fraction"),
        xytext=(2, 2),
        textcoords="offset points",
        fontsize=8,
        color=color,
    )


def _title(meta: Mapping[str, Any], name: str) -> str:
    parts = [str(meta.get("kind", "event"))]
    if meta.get("t") is not None:
        parts.append(f"trip at t = {float(meta['t']):.3f} s")
    joints = meta.get("joints") or []
    if joints:
        parts.append("joints " + ",".join(str(j) for j in joints))
    if meta.get("reason"):
        parts.append(str(meta["reason"]))
    robot = meta.get("robot")
    head = f"{robot}: " if robot else ""
    tail = f"   [{name}]" if name else ""
    return head + ", ".join(parts) + tail


def _runs(values: Any) -> list[tuple[int, int, int]]:
    """(value, start, stop) of each run of equal values."""
    import numpy as np

    if len(values) == 0:
        return []
    edges = np.flatnonzero(values[1:] != values[:-1]) + 1
    starts = np.concatenate(([0], edges))
    stops = np.concatenate((edges, [len(values)]))
    return [(int(values[a]), int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def _shade(ax: Any, t: Any, states: Any, table: Any, *, alpha: float) -> None:
    for value, _, color in table:
        mask = states == value
        if mask.any():
            ax.fill_between(
                t,
                0,
                1,
                where=mask,
                step="post",
                color=color,
                alpha=alpha,
                lw=0,
                transform=ax.get_xaxis_transform(),
            )


def _label_runs(ax: Any, t: Any, states: Any, table: Any, set_times: Sequence[float]) -> None:
    names = {v: name for v, name, _ in table}
    span = float(t[-1] - t[0]) or 1.0
    for value, a, b in _runs(states):
        t0, t1 = float(t[a]), float(t[min(b, len(t) - 1)])
        if (t1 - t0) / span < 0.06:
            continue
        name = names.get(value, str(value))
        if value == 0 and any(ts <= t0 for ts in set_times):
            # Fig. 10: after the set the FSM is back in IDLE, the adaptation law (eq. 14) runs.
            name = "adapting"
        ax.text(
            (t0 + t1) / 2,
            0.5,
            name,
            ha="center",
            va="center",
            fontsize=8,
            transform=ax.get_xaxis_transform(),
        )


def _top(r: Any, s_coll: Any, s_ident: Any, t_trip: float | None, t: Any) -> float:
    """Y limit: the thresholds and the residue before the trip stay readable; a collision's
    residue may leave the panel only when it is far above them."""
    import numpy as np

    if len(r) == 0:
        return 1.0
    base = max(float(np.nanmax(s_coll)), float(np.nanmax(s_ident)))
    before = r if t_trip is None else r[t <= t_trip]
    if len(before):
        base = max(base, float(np.nanmax(before)))
    peak = float(np.nanmax(r))
    top = max(base, min(peak, 2.5 * base))
    return max(top * 1.08, 1e-3)
