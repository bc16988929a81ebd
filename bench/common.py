"""What the benchmarks share: run metadata and command lines, the daemon's robot on a virtual
bus, the process-pool fan-out, JSON results and caches, figures, and trips → events through the
package's ``EventMerger`` (replay's rule)."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import shlex
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from vcs_edge.detector.merger import EventMerger
from vcs_edge.detector.motion import MotionState
from vcs_edge.detector.sensitivity import SensitivityState
from vcs_edge.detector.values import Decision

if TYPE_CHECKING:
    from vcs_edge.config import RobotConfig

ROOT = Path(__file__).resolve().parent.parent
CONFIG = Path("configs/ns12.yaml")
"""The daemon's robot, the simulation benches' detector parameters (relative: as given)."""
Out = TypeVar("Out")

# -- run metadata and command lines ----------------------------------------------------------


def command_line(module: str, argv: Sequence[str] | None) -> str:
    """The command that produced a result, as a user would type it."""
    return f"python -m {module} " + shlex.join(sys.argv[1:] if argv is None else argv)


def git_commit(dirty: bool = False) -> str:
    """The checkout's short commit ('' or '?' without git), '+dirty' with edits if asked."""
    try:
        rev = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, check=not dirty,
        ).stdout.strip()
        if dirty:
            status = subprocess.run(
                ["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                capture_output=True, text=True, check=True,
            ).stdout
            rev += "+dirty" if status.strip() else ""
    except (OSError, subprocess.CalledProcessError):
        return "?" if dirty else ""
    return rev


def machine() -> str:
    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def run_metadata(command: str, started: datetime, wall_s: float) -> dict[str, Any]:
    """The head of a simulation bench's result: what ran, when, where, how long."""
    return {
        "command": command,
        "date_utc": started.strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": {"cpus": os.cpu_count(), "load_avg_at_end": list(os.getloadavg())},
        "wall_s": round(wall_s, 1),
    }


def simulation_parser(module: str, doc: str | None, out: Path) -> argparse.ArgumentParser:
    """The command line the simulation benches share: --quick, --rate, --workers, --config,
    --out (``out``: the full run's result)."""
    parser = argparse.ArgumentParser(
        prog=f"python -m {module}", description=doc,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--quick", action="store_true", help="CI smoke test (< 20 s)")
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate, Hz")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--config", type=Path, default=CONFIG, help="robot YAML (detector)")
    parser.add_argument("--out", type=Path, default=None, help=f"JSON result (full: {out})")
    return parser


def named(path: Path, arm: str) -> Path:
    """A result or figure path: the ns12 files keep their names, another arm's carry its name."""
    return path if arm == "ns12" else path.with_name(f"{path.stem}-{arm}{path.suffix}")


def parse_set(items: Sequence[str]) -> dict[str, Any]:
    """``--set KEY=VALUE`` pairs; VALUE is read as YAML (numbers, lists, true/false, null)."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        out[key.strip()] = yaml.safe_load(value)
    return out


def utc_now() -> datetime:
    return datetime.now(UTC)


# -- the daemon's robot ----------------------------------------------------------------------


def virtual_config(tmp: Path, channel: str) -> RobotConfig:
    """The daemon's robot (configs/ns12.yaml) on python-can's virtual bus ``channel``, its
    state and event files under ``tmp``."""
    from vcs_edge.config import load_config

    config = load_config(ROOT / CONFIG)
    return replace(
        config,
        bus=replace(config.bus, interface="virtual", channel=channel, bitrate=None),
        state=replace(config.state, dir=tmp / "state"),
        events=replace(config.events, dir=tmp / "events"),
    )


def virtual_bus(channel: str, **kwargs: Any) -> Any:
    """A node on python-can's virtual bus ``channel`` (no ``~/can.conf`` read)."""
    import can

    return can.Bus(interface="virtual", channel=channel, ignore_config=True, **kwargs)


def samples_with_request(
    sim: Any, n_samples: int, request_cycle: int
) -> Iterator[tuple[Any, bool]]:
    """The simulator's next ``n_samples`` samples, each with whether it opens 0-based cycle
    ``request_cycle``: the sample at which a bench gives the adaptive detector its request."""
    cycles = -1
    for _ in range(n_samples):
        s = sim.step()
        if s.cycle_start:
            cycles += 1
        yield s, bool(s.cycle_start) and cycles == request_cycle


def percentile(values: Sequence[float], q: float) -> float:
    """Nearest rank (the benches' one percentile): the smallest value with at least ``q`` of
    the values ≤ it."""
    if not values:
        raise ValueError("percentile of no values")
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"q must be in [0, 1], got {q}")
    ordered = sorted(values)
    rank = max(1, math.ceil(q * len(ordered)))
    return ordered[rank - 1]


# -- fan-out and files -----------------------------------------------------------------------


def fan_out(fn: Callable[..., Out], jobs: Sequence[Sequence[Any]], workers: int) -> list[Out]:
    """``[fn(*j) for j in jobs]``, over up to ``workers`` processes (results in job order, so
    the same as serial: every job is seeded)."""
    if workers <= 1 or len(jobs) <= 1:
        return [fn(*j) for j in jobs]
    with ProcessPoolExecutor(min(workers, len(jobs))) as pool:
        return list(pool.map(fn, *zip(*jobs, strict=True)))


def free_ports(count: int) -> list[int]:
    """``count`` distinct free TCP ports on the loopback interface.

    The sockets stay bound until every port is chosen: bound and closed one at a time, the
    kernel may hand out one port twice (a CI run once gave Prometheus and the demo the same)."""
    with contextlib.ExitStack() as stack:
        socks = [stack.enter_context(socket.socket()) for _ in range(count)]
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [int(s.getsockname()[1]) for s in socks]


def free_port() -> int:
    """A free TCP port on the loopback interface."""
    return free_ports(1)[0]


def write_json(path: Path, data: Any, *, compact: bool = False) -> None:
    """A result file, replaced atomically (a reader never sees half of it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(data, separators=(",", ":")) if compact else json.dumps(data, indent=1)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text + "\n")
    tmp.replace(path)


def cached_json(path: Path, compute: Callable[[], Any], cache: bool = True) -> Any:
    """``compute()``, kept in ``path`` and read back from there next time."""
    if cache and path.is_file():
        return json.loads(path.read_text())
    out = compute()
    if cache:
        write_json(path, out, compact=True)
    return out


# -- figures ---------------------------------------------------------------------------------


def pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend: the benches draw files, never a window."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def new_figure(size: tuple[float, float], layout: Any = "constrained") -> Any:
    """A matplotlib Figure outside pyplot (nothing to close: it goes with its last reference)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Any, path: Path, dpi: int) -> None:
    """Lay ``fig`` out tight, write it to ``path`` and free it."""
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)


# -- trips → events --------------------------------------------------------------------------


def trip_decision(t: float, collision: Sequence[bool]) -> Decision:
    """A Decision carrying only a trip vector (a baseline's), for ``EventMerger``; the
    detector-only fields are placeholders."""
    n = len(collision)
    zeros = (0.0,) * n
    return Decision(
        t=t, collision=tuple(collision), residue=zeros, s_coll=zeros, s_ident=zeros,
        m_err=zeros, coll_bias=zeros, motion=(MotionState.STEADY,) * n,
        sensitivity=SensitivityState.IDLE, bias_generation=0, warming_up=False,
    )


def event_starts(
    t: np.ndarray[Any, Any], trips_any: np.ndarray[Any, Any], rearm_s: float = 0.5
) -> list[float]:
    """Start times of the events of a trip series (``EventMerger``: a new event needs
    ``rearm_s`` without any trip). Samples without a trip cannot open one, so only trips are fed."""
    merger = EventMerger(rearm_s)
    times = np.asarray(t, dtype=float)[np.flatnonzero(trips_any)].tolist()
    return [tk for tk in times if merger.feed(trip_decision(tk, (True,)))]
