"""The Prometheus endpoint: prometheus-client's own HTTP server over the last published values.

The receive loop never waits on a scrape. It keeps its latency histograms in plain lists
(:class:`LatencyHistogram`, no lock) and, every ``metrics.interval_s``, publishes one immutable
:class:`Snapshot` by swapping a reference (atomic in CPython). A scrape, in the server's own
thread, turns the last snapshot into metric families (:class:`SnapshotCollector`). A scrape
therefore shows values at most ``interval_s`` old, and a slow or stuck scraper costs the loop
nothing.

Why prometheus-client is a core dependency and not an extra: it is pure Python with no
dependencies of its own (about 100 kB), and a robot YAML that enables ``metrics`` must not fail
at start on a controller PC where an extra was forgotten.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    InfoMetricFamily,
)
from prometheus_client.registry import CollectorRegistry

from vcs_edge.errors import EnvironmentProblem
from vcs_edge.metrics.catalogue import CATALOGUE, LATENCY_BUCKETS_S, Kind

if TYPE_CHECKING:
    from wsgiref.simple_server import WSGIServer

    from prometheus_client.metrics_core import Metric as Family

Labels = tuple[str, ...]


class MetricsError(EnvironmentProblem):
    """The endpoint cannot be served (address in use, not an address of this host). The daemon
    runs on without it (DaemonLoop); the demo exits 3."""


class LatencyHistogram:
    """Bucket counts of one latency. The loop appends raw durations to :attr:`pending` (one
    list append per frame, no lock); :meth:`flush`, at each publication, sorts them into the
    buckets in one numpy call."""

    __slots__ = ("bounds", "count", "counts", "pending", "sum")

    MAX_PENDING = 100_000
    """A publication that never comes (it does, every ``interval_s``) cannot grow the list."""

    def __init__(self, bounds: Sequence[float] = LATENCY_BUCKETS_S) -> None:
        self.bounds = tuple(bounds)
        self.counts = [0] * (len(self.bounds) + 1)  # the last one: above every bound (+Inf)
        self.sum = 0.0
        self.count = 0
        self.pending: list[float] = []

    def observe(self, seconds: float) -> None:
        self.pending.append(seconds)
        if len(self.pending) >= self.MAX_PENDING:
            self.flush()

    def flush(self) -> None:
        import numpy as np  # here: a daemon without the endpoint starts without numpy

        pending, self.pending = self.pending, []
        if not pending:
            return
        values = np.asarray(pending)
        # Prometheus buckets are "≤ bound": the first bound not below the value.
        index = np.searchsorted(np.asarray(self.bounds), values, side="left")
        for i, n in enumerate(np.bincount(index, minlength=len(self.counts)).tolist()):
            self.counts[i] += n
        self.sum += float(values.sum())
        self.count += len(pending)

    def frozen(self) -> HistogramValue:
        self.flush()
        cumulative = []
        total = 0
        for c in self.counts:
            total += c
            cumulative.append(total)
        return HistogramValue(self.bounds, tuple(cumulative), self.sum)


@dataclass(frozen=True, slots=True)
class HistogramValue:
    bounds: tuple[float, ...]
    cumulative: tuple[int, ...]
    """Observations ≤ each bound, then the total (the +Inf bucket)."""
    sum: float


@dataclass(frozen=True, slots=True)
class Snapshot:
    """One publication: per metric, its series as (label values, value). Label values are in
    the order of :attr:`~.catalogue.Metric.labels`; ``robot`` is added by the collector."""

    values: Mapping[str, Sequence[tuple[Labels, float]]] = field(default_factory=dict)
    """By :attr:`~.catalogue.Metric.name`."""
    histograms: Mapping[str, HistogramValue] = field(default_factory=dict)
    info: Mapping[str, str] = field(default_factory=dict)


class SnapshotCollector:
    """A prometheus-client custom collector over the last published :class:`Snapshot`."""

    def __init__(self, robot: str) -> None:
        self.robot = robot
        self._snapshot = Snapshot()

    def publish(self, snapshot: Snapshot) -> None:
        self._snapshot = snapshot

    @property
    def snapshot(self) -> Snapshot:
        return self._snapshot

    def collect(self) -> Iterator[Family]:
        snap = self._snapshot
        robot = self.robot
        for metric in CATALOGUE:
            labels = ["robot", *metric.labels]
            if metric.kind is Kind.INFO:
                if snap.info:
                    info = InfoMetricFamily(metric.name, metric.help, labels=["robot"])
                    info.add_metric([robot], dict(snap.info))
                    yield info
                continue
            if metric.kind is Kind.HISTOGRAM:
                h = snap.histograms.get(metric.name)
                if h is not None:
                    hist = HistogramMetricFamily(metric.name, metric.help, labels=["robot"])
                    bounds = [_bound(b) for b in h.bounds] + ["+Inf"]
                    hist.add_metric(
                        [robot], list(zip(bounds, map(float, h.cumulative), strict=True)), h.sum
                    )
                    yield hist
                continue
            family: CounterMetricFamily | GaugeMetricFamily
            if metric.kind is Kind.COUNTER:
                family = CounterMetricFamily(metric.name, metric.help, labels=labels)
            else:
                family = GaugeMetricFamily(metric.name, metric.help, labels=labels)
            for label_values, value in snap.values.get(metric.name, ()):
                family.add_metric([robot, *label_values], value)
            yield family


def _bound(b: float) -> str:
    return repr(float(b))


class Exporter:
    """The HTTP endpoint of one robot's daemon (prometheus-client's server, its own thread)."""

    def __init__(self, robot: str, listen: tuple[str, int]) -> None:
        self.listen = listen
        self.collector = SnapshotCollector(robot)
        self.registry = CollectorRegistry(auto_describe=False)
        self.registry.register(self.collector)
        self._server: WSGIServer | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        from prometheus_client.exposition import start_http_server

        host, port = self.listen
        try:
            self._server, self._thread = start_http_server(port, host, self.registry)
        except OSError as exc:
            raise MetricsError(f"cannot serve metrics on {host}:{port}: {exc}") from exc

    @property
    def port(self) -> int:
        """The bound port (the configured one, or the one the OS chose for port 0)."""
        if self._server is None:
            return self.listen[1]
        return int(self._server.server_address[1])

    def publish(self, snapshot: Snapshot) -> None:
        self.collector.publish(snapshot)

    def close(self) -> None:
        server, self._server = self._server, None
        if server is not None:
            server.shutdown()
            server.server_close()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
