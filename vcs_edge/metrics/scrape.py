"""Read the daemon's metrics endpoint into a typed :class:`Reading` (the data of ``vcs-edge top``).

Why a scrape and not a private socket: the endpoint is what Prometheus already reads, so ``top``
shows exactly the numbers the dashboard and the alerts see, and needs nothing new in the daemon.
Every name comes from :mod:`.catalogue`. Every failure (refused, timed out, not an exposition, no
vcs_edge series, another robot's endpoint) is a :class:`ScrapeError` with a one-line message: the
live view shows it and keeps retrying, since the daemon may be restarting.

No ``rich`` here: this module is usable (and tested) without the ``top`` extra.
"""

from __future__ import annotations

import http.client
import math
import socket
import time
import urllib.error
import urllib.parse
import urllib.request
from collections import defaultdict
from dataclasses import dataclass

from vcs_edge.errors import EnvironmentProblem
from vcs_edge.metrics import catalogue as cat

DEFAULT_TIMEOUT_S = 1.0
MAX_BYTES = 8 * 1024 * 1024
"""An exposition of one robot is a few kB; more is not our endpoint."""
PATH = "/metrics"


class ScrapeError(EnvironmentProblem):
    """The endpoint gave no usable snapshot; ``str()`` is one line, without a traceback.

    ``reachable`` tells "nothing answers" (the daemon may be restarting) from "something answers,
    but not with this robot's metrics" (a wrong URL or port)."""

    def __init__(self, message: str, *, reachable: bool = True) -> None:
        super().__init__(message)
        self.reachable = reachable


@dataclass(frozen=True, slots=True)
class JointReading:
    """One joint's gauges; ``None`` where the exposition has no such series."""

    joint: int
    residue: float | None = None
    """|R| at the last sample, A."""
    threshold: float | None = None
    """S_coll at the last sample, A."""
    ratio: float | None = None
    """|R|/S_coll (1 trips), the larger of both tests."""
    peak_ratio: float | None = None
    """The largest ratio over the last 60 s: the margin."""
    motion: str | None = None
    coll_ident: float | None = None
    """The learned Coll_ident, A."""
    applied_bias: float | None = None
    """The bias S_coll is built on (after guard and floor), A."""
    model_error: float | None = None
    """m̂err at the last sample, A."""

    @property
    def fill(self) -> float | None:
        """How full the |R|-against-S_coll bar is: the exported ratio, else |R|/S_coll."""
        if self.ratio is not None and math.isfinite(self.ratio):
            return self.ratio
        if self.residue is None or not self.threshold or not math.isfinite(self.threshold):
            return None
        return abs(self.residue) / self.threshold


@dataclass(frozen=True, slots=True)
class Reading:
    """One robot's state as its endpoint exported it at ``taken_at`` (wall time, s)."""

    robot: str
    taken_at: float
    daemon_state: str | None = None
    armed: bool | None = None
    sensitivity: str | None = None
    profile: int | None = None
    bias_generation: int | None = None
    collisions: float | None = None
    stops_sent: float | None = None
    version: str | None = None
    joints: tuple[JointReading, ...] = ()


# --- the endpoint ------------------------------------------------------------------------------


def url_for_listen(listen: tuple[str, int]) -> str:
    """The URL of a ``metrics.listen`` address; a wildcard bind is read over loopback."""
    host, port = listen
    if host in ("", "0.0.0.0"):
        host = "127.0.0.1"
    elif host == "::":
        host = "::1"
    if ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{port}{PATH}"


def normalize_url(url: str) -> str:
    """Accept ``HOST:PORT`` and ``http://HOST:PORT`` as well as the full metrics URL
    (:class:`ValueError` for anything else)."""
    if "://" not in url:
        url = "http://" + url
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise ValueError(f"not an http URL: {url}")
    if parts.path in ("", "/"):
        parts = parts._replace(path=PATH)
    return urllib.parse.urlunsplit(parts)


def fetch(url: str, timeout: float = DEFAULT_TIMEOUT_S) -> str:
    """The exposition text at ``url``, or :class:`ScrapeError` saying why not."""
    # No Accept header for OpenMetrics: the classic text format is what the parser reads.
    request = urllib.request.Request(url, headers={"User-Agent": "vcs-edge-top"})
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response:
            body: bytes = response.read(MAX_BYTES + 1)
    except urllib.error.HTTPError as exc:
        raise ScrapeError(f"HTTP {exc.code} {exc.reason}") from None
    except urllib.error.URLError as exc:
        raise ScrapeError(_reason(exc.reason, timeout), reachable=False) from None
    except (OSError, http.client.HTTPException) as exc:
        raise ScrapeError(_reason(exc, timeout), reachable=False) from None
    if len(body) > MAX_BYTES:
        raise ScrapeError(f"not a vcs-edge metrics endpoint: more than {MAX_BYTES} bytes")
    try:
        return body.decode("utf-8")
    except UnicodeDecodeError:
        raise ScrapeError("not a Prometheus text exposition (not UTF-8)") from None


def _reason(exc: object, timeout: float) -> str:
    if isinstance(exc, TimeoutError | socket.timeout):
        return f"timed out after {timeout:g} s"
    if isinstance(exc, ConnectionRefusedError):
        return "connection refused"
    if isinstance(exc, socket.gaierror):
        return f"unknown host ({exc.strerror or exc})"
    if isinstance(exc, http.client.RemoteDisconnected):
        return "the endpoint closed the connection without answering"
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror.lower()
    return str(exc) or type(exc).__name__


# --- the exposition ----------------------------------------------------------------------------

_Samples = dict[str, list[tuple[dict[str, str], float]]]


def parse(text: str, *, robot: str | None = None, taken_at: float | None = None) -> Reading:
    """The snapshot of ``robot`` (or of the only robot) in an exposition ``text``."""
    from prometheus_client.parser import text_string_to_metric_families

    samples: _Samples = defaultdict(list)
    try:
        for family in text_string_to_metric_families(text):
            for s in family.samples:
                if s.name.startswith(cat.PREFIX):
                    samples[s.name].append((dict(s.labels), float(s.value)))
    except (ValueError, IndexError, KeyError, TypeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ScrapeError(f"not a Prometheus text exposition ({first[:80]})") from None
    if not samples:
        raise ScrapeError("the endpoint answers but exports no vcs_edge metrics")
    robots = sorted({labels.get("robot", "") for rows in samples.values() for labels, _ in rows})
    if robot is None:
        if len(robots) != 1:
            raise ScrapeError(f"the endpoint exports several robots ({', '.join(robots)})")
        robot = robots[0]
    elif robot not in robots:
        # Another robot's port: showing its numbers as this robot's would mislead at the cell.
        raise ScrapeError(f"the endpoint exports robot {', '.join(robots)}, not {robot}")
    mine: _Samples = {
        name: [(labels, v) for labels, v in rows if labels.get("robot", "") == robot]
        for name, rows in samples.items()
    }
    return _snapshot(mine, robot, time.time() if taken_at is None else taken_at)


def scrape(url: str, *, robot: str | None = None, timeout: float = DEFAULT_TIMEOUT_S) -> Reading:
    """Fetch and parse in one call; :class:`ScrapeError` on any failure."""
    return parse(fetch(url, timeout), robot=robot)


def _value(samples: _Samples, series: str) -> float | None:
    rows = samples.get(series)
    return rows[0][1] if rows else None


def _one_hot(samples: _Samples, series: str, **match: str) -> str | None:
    """The ``state`` label whose value is 1 (a state-set gauge)."""
    for labels, v in samples.get(series, ()):
        if v == 1 and all(labels.get(k) == want for k, want in match.items()):
            return labels.get("state")
    return None


def _integer(v: float | None) -> int | None:
    return None if v is None or not math.isfinite(v) else int(v)


def _per_joint(samples: _Samples, series: str) -> dict[int, float]:
    out: dict[int, float] = {}
    for labels, v in samples.get(series, ()):
        joint = labels.get("joint", "")
        if joint.isdigit():
            out[int(joint)] = v
    return out


def _snapshot(samples: _Samples, robot: str, taken_at: float) -> Reading:
    gauges = {
        field: _per_joint(samples, metric.series)
        for field, metric in (
            ("residue", cat.RESIDUE),
            ("threshold", cat.THRESHOLD),
            ("ratio", cat.RATIO),
            ("peak_ratio", cat.PEAK_RATIO),
            ("coll_ident", cat.COLL_IDENT),
            ("applied_bias", cat.APPLIED_BIAS),
            ("model_error", cat.MODEL_ERROR),
        )
    }
    numbers = set().union(*gauges.values())
    numbers.update(
        int(labels["joint"])
        for labels, _ in samples.get(cat.MOTION.series, ())
        if labels.get("joint", "").isdigit()
    )
    joints = tuple(
        JointReading(
            joint=j,
            motion=_one_hot(samples, cat.MOTION.series, joint=str(j)),
            **{field: values.get(j) for field, values in gauges.items()},
        )
        for j in sorted(numbers)
    )
    armed = _value(samples, cat.ARMED.series)
    build = samples.get(cat.BUILD.series)
    return Reading(
        robot=robot,
        taken_at=taken_at,
        daemon_state=_one_hot(samples, cat.DAEMON_STATE.series),
        armed=None if armed is None else armed == 1,
        sensitivity=_one_hot(samples, cat.SENSITIVITY_STATE.series),
        profile=_integer(_value(samples, cat.PROFILE.series)),
        bias_generation=_integer(_value(samples, cat.BIAS_GENERATION.series)),
        collisions=_value(samples, cat.COLLISIONS.series),
        stops_sent=_value(samples, cat.STOPS_SENT.series),
        version=build[0][0].get("version") if build else None,
        joints=joints,
    )
