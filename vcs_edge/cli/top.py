"""``vcs-edge top --config ROBOT.yaml``: the live view for the engineer at the cell.

Per joint a bar of |R| against S_coll, the motion state, the learned and the applied bias; the
daemon state and the last events. It reads the daemon's metrics endpoint (the numbers Prometheus
sees; nothing new in the daemon) a few times a second and the event files of ``events.dir``. An
unreachable endpoint is shown, not fatal: the daemon may be restarting. Ctrl-C exits 0.
``rich`` comes from the ``top`` extra; without it the command says so (exit 3).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vcs_edge.cli.exits import ExitCode
from vcs_edge.errors import ConfigError, EnvironmentProblem, InputError

if TYPE_CHECKING:
    from vcs_edge.metrics.view import EventLine, View

MIN_INTERVAL_S = 0.05
ONCE_WIDTH = 132
"""The width of ``--once`` into a pipe (no terminal to ask; rich's default 80 is too narrow)."""


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "top",
        help="live terminal view of a running daemon: |R| against S_coll per joint (extra 'top')",
        description=(
            "Show a running daemon live, from its metrics endpoint (metrics.listen of the config, "
            "or --url): the daemon state, armed, the sensitivity state, the profile and bias "
            "generation; per joint a bar of |R| against S_coll (full at S_coll, red above 0.8), "
            "|R|, S_coll, the 60 s peak ratio, the motion state, the learned Coll_ident and the "
            "applied bias; and the last events of events.dir. An unreachable endpoint is shown "
            "and retried. Ctrl-C exits 0."
        ),
    )
    parser.add_argument(
        "--config", metavar="ROBOT.yaml", help="robot config: endpoint, robot name, events.dir"
    )
    parser.add_argument(
        "--url",
        metavar="URL",
        help="metrics endpoint, e.g. http://127.0.0.1:9731/metrics (overrides the config's)",
    )
    parser.add_argument(
        "--events-dir", metavar="DIR", help="event directory (default: events.dir of --config)"
    )
    parser.add_argument(
        "--interval", type=float, default=0.25, help="seconds between refreshes (0.25)"
    )
    parser.add_argument(
        "--timeout", type=float, default=1.0, help="seconds to wait for the endpoint (1)"
    )
    parser.add_argument(
        "--once",
        action="store_true",
        help="print one frame and exit (3 when the endpoint gave no snapshot)",
    )
    parser.set_defaults(func=_top)


class Reader:
    """One scrape of the endpoint and one look at the event directory per frame."""

    def __init__(
        self,
        url: str,
        *,
        robot: str | None,
        events_dir: Path | None,
        timeout: float,
    ) -> None:
        self.url = url
        self.robot = robot
        self.events_dir = events_dir
        self.timeout = timeout
        self.last_ok: float | None = None
        self._metas: dict[Path, EventLine] = {}

    def read(self) -> View:
        from vcs_edge.metrics.scrape import ScrapeError, scrape
        from vcs_edge.metrics.view import View

        events, events_error = self._events()
        common: dict[str, Any] = {
            "endpoint": self.url,
            "robot": self.robot,
            "events": events,
            "events_dir": None if self.events_dir is None else str(self.events_dir),
            "events_error": events_error,
            "attempted": time.time(),
        }
        try:
            snap = scrape(self.url, robot=self.robot, timeout=self.timeout)
        except ScrapeError as exc:
            return View(error=str(exc), reachable=exc.reachable, last_ok=self.last_ok, **common)
        self.last_ok = snap.taken_at
        return View(snapshot=snap, last_ok=snap.taken_at, **common)

    def _events(self) -> tuple[list[EventLine], str | None]:
        """The last few event files; each file's meta is read once (files are written whole)."""
        from vcs_edge.eventfile import event_files, read_meta
        from vcs_edge.metrics.view import N_EVENTS, EventLine

        if self.events_dir is None:
            return [], None
        if not self.events_dir.is_dir():
            return [], f"no such directory yet: {self.events_dir}"
        out = []
        for path in event_files(self.events_dir)[-N_EVENTS:]:
            line = self._metas.get(path)
            if line is None:
                try:
                    meta: dict[str, Any] | None = read_meta(path)
                except FileNotFoundError:
                    continue  # deleted by retention meanwhile
                except Exception:
                    meta = None
                line = self._metas[path] = EventLine.from_meta(path.name, meta)
            out.append(line)
        return out, None


def _target(args: argparse.Namespace) -> tuple[str, str | None, Path | None]:
    """(URL, robot name or None, events directory or None) from --config/--url/--events-dir."""
    from vcs_edge.metrics.scrape import normalize_url, url_for_listen

    if not args.config and not args.url:
        raise InputError("give --config ROBOT.yaml or --url URL")
    robot: str | None = None
    events_dir = Path(args.events_dir) if args.events_dir else None
    url: str | None = None
    if args.url:
        try:
            url = normalize_url(args.url)
        except ValueError as exc:
            raise InputError(f"--url: {exc}") from None
    if args.config:
        from vcs_edge.config import load_config

        cfg = load_config(args.config)
        robot = cfg.robot.name
        if events_dir is None:
            events_dir = cfg.events.dir
        listen = cfg.metrics.listen  # None (the endpoint is off) or (host, port)
        if url is None:
            if listen is None:
                raise ConfigError(
                    "metrics.listen is not set, so the daemon serves no metrics: add `metrics: "
                    '{listen: "127.0.0.1:9731"}` to the config, or give --url',
                    path=str(args.config),
                )
            url = url_for_listen(listen)
    assert url is not None
    return url, robot, events_dir


def _top(args: argparse.Namespace) -> int:
    try:  # the 'top' extra
        import prometheus_client.parser  # noqa: F401
        import rich.console  # noqa: F401
    except ImportError as exc:
        missing = (exc.name or "rich").split(".")[0].replace("_", "-")
        raise EnvironmentProblem(
            f"the live view needs the '{missing}' package: install vcs-edge[top]"
        ) from None
    if not args.interval >= MIN_INTERVAL_S:
        raise InputError(f"--interval must be at least {MIN_INTERVAL_S} s, got {args.interval}")
    if not args.timeout > 0:
        raise InputError(f"--timeout must be positive, got {args.timeout}")
    url, robot, events_dir = _target(args)
    reader = Reader(url, robot=robot, events_dir=events_dir, timeout=args.timeout)
    if args.once:
        return _once(reader)
    # Ctrl-C: the engineer is done looking, a clean exit and not an interruption.
    with contextlib.suppress(KeyboardInterrupt):
        _live(reader, args.interval)
    return ExitCode.OK


def _once(reader: Reader) -> int:
    from rich.console import Console

    from vcs_edge.metrics.view import render

    console = Console()
    if not console.is_terminal and "COLUMNS" not in os.environ:
        console = Console(width=ONCE_WIDTH)
    view = reader.read()
    console.print(render(view))
    if view.error is not None:
        what = "unusable" if view.reachable else "unreachable"
        print(f"vcs-edge top: error: endpoint {what}: {view.error}", file=sys.stderr)
        return ExitCode.ENVIRONMENT
    return ExitCode.OK


def _live(reader: Reader, interval: float) -> None:
    from rich.live import Live

    from vcs_edge.metrics.view import render

    with (
        _sigterm_as_interrupt(),
        Live(render(reader.read(), live=True), auto_refresh=False, screen=True) as live,
    ):
        next_at = time.monotonic()
        while True:
            next_at += interval
            pause = next_at - time.monotonic()
            if pause > 0:
                time.sleep(pause)
            else:
                next_at = time.monotonic()  # a slow scrape: do not try to catch up
            live.update(render(reader.read(), live=True), refresh=True)


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM ends the view like Ctrl-C, so that the terminal leaves the alternate screen."""

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
