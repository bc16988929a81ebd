"""The metrics endpoint over real HTTP (prometheus-client's server): what a scrape shows after
learning and a collision, the loop's latencies, and a port that cannot be served."""

from __future__ import annotations

import itertools
import logging
import socket
import threading
import time
import urllib.error
import urllib.request
from dataclasses import replace
from typing import Any

import can
import pytest
from prometheus_client.parser import text_string_to_metric_families

from bench.common import free_port
from tests.integration.conftest import Rig, write_config
from vcs_edge.config import MetricsConfig, load_config
from vcs_edge.daemon import DaemonLoop, Notifier
from vcs_edge.daemon.telemetry import Telemetry
from vcs_edge.frames import CommandCode
from vcs_edge.metrics import catalogue as mc
from vcs_edge.metrics.exporter import Exporter, MetricsError


def scrape(port: int) -> dict[str, dict[tuple[tuple[str, str], ...], float]]:
    """{series name: {sorted labels without robot: value}} of one scrape."""
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5) as r:
        text = r.read().decode()
    out: dict[str, dict[tuple[tuple[str, str], ...], float]] = {}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            labels = dict(s.labels)
            assert labels.pop("robot") == "rig"
            out.setdefault(s.name, {})[tuple(sorted(labels.items()))] = s.value
    return out


def value(doc: dict[str, Any], metric: mc.Metric, **labels: str) -> float:
    return doc[metric.series][tuple(sorted(labels.items()))]


class MetricsRig(Rig):
    """The virtual-bus rig with the telemetry driven as the loop drives it."""

    def __init__(self, config: Any) -> None:
        super().__init__(config)
        self.telemetry = Telemetry(self.daemon, Exporter("rig", ("127.0.0.1", 0)), 0.01)
        self.telemetry.start(time.monotonic())
        self.lockstep.telemetry = self.telemetry

    def publish(self) -> None:
        self.telemetry.publish(time.monotonic())

    def close(self) -> None:
        self.telemetry.close()
        super().close()


@pytest.fixture
def mrig(tmp_path):
    rig = MetricsRig(load_config(write_config(tmp_path)))
    yield rig
    rig.close()


def test_a_scrape_shows_learning_collision_and_stop(mrig):
    port = mrig.telemetry.exporter.port
    first = scrape(port)
    assert value(first, mc.DAEMON_STATE, state="IDLE") == 1.0
    assert value(first, mc.COLLISIONS) == 0.0
    assert mc.RESIDUE.series not in first  # no live joint values before a tested sample

    mrig.send_command(CommandCode.ADAPT_REQ)
    mrig.run(0.3)
    mrig.publish()
    learning = scrape(port)
    assert value(learning, mc.DAEMON_STATE, state="LEARNING") == 1.0
    assert value(learning, mc.SENSITIVITY_STATE, state="LEARNING") == 1.0
    mrig.run(1.5)  # learning_time_s 1.0, then monitoring
    mrig.publish()
    learned = scrape(port)
    assert value(learned, mc.DAEMON_STATE, state="MONITORING") == 1.0
    assert value(learned, mc.BIAS_GENERATION) == 1.0
    assert value(learned, mc.ARMED) == 1.0
    for j in range(1, 7):
        ident = value(learned, mc.COLL_IDENT, joint=str(j))
        # the first learning is the profile's commissioning reference
        assert value(learned, mc.COMMISSIONING, joint=str(j)) == ident
        assert value(learned, mc.APPLIED_BIAS, joint=str(j)) >= ident
        assert value(learned, mc.MOTION, joint=str(j), state="STEADY") == 1.0
        assert value(learned, mc.RATIO, joint=str(j)) < 1.0
    stops_before = mrig.daemon.counts["stops_sent"]

    mrig.collide(joint=2, amps=6.0, seconds=0.05)
    mrig.publish()
    hit = scrape(port)
    assert value(hit, mc.COLLISIONS) == 1.0
    assert value(hit, mc.STOPS_SENT) == stops_before + 1 == 1
    assert value(hit, mc.EVENTS, kind="collision") == 1.0
    assert value(hit, mc.DAEMON_STATE, state="COLLISION") == 1.0
    # the margin of the last minute holds the trip on joint 2 only
    assert value(hit, mc.PEAK_RATIO, joint="2") > 1.0
    assert max(value(hit, mc.PEAK_RATIO, joint=str(j)) for j in (1, 3, 4, 5, 6)) < 1.0
    frames = mrig.daemon.pipeline.frames + mrig.daemon.commands.validator.accepted
    assert value(hit, mc.FRAMES) == mrig.daemon.pipeline.frames
    assert hit["vcs_edge_loop_latency_seconds_count"][()] == frames
    assert hit["vcs_edge_samples_total"][()] == mrig.daemon.samples > 0
    assert value(hit, mc.SAVES) >= 1.0  # the learning's state file
    (build,) = hit["vcs_edge_build_info"].items()
    assert dict(build[0])["config_hash"] == mrig.daemon.config_hash


def test_counters_never_go_back_and_histogram_buckets_are_cumulative(mrig):
    port = mrig.telemetry.exporter.port
    seen: list[dict[str, Any]] = []
    for _ in range(3):
        mrig.run(0.1)
        mrig.publish()
        seen.append(scrape(port))
    for a, b in itertools.pairwise(seen):
        for name, series in a.items():
            if name.endswith(("_total", "_count", "_bucket")):
                for labels, v in series.items():
                    assert b[name][labels] >= v, name
    buckets = sorted(
        (float(dict(k)["le"]), v)
        for k, v in seen[-1]["vcs_edge_loop_latency_seconds_bucket"].items()
    )
    counts = [v for _, v in buckets]
    assert counts == sorted(counts)
    assert buckets[-1] == (float("inf"), seen[-1]["vcs_edge_loop_latency_seconds_count"][()])


def test_samples_flow_while_unarmed(mrig):
    """What VcsEdgeNotArmedWhileWorking reads: samples go on counting with Armed off."""
    mrig.run(0.2)
    mrig.publish()
    before = scrape(mrig.telemetry.exporter.port)
    mrig.run(0.2, armed=False)
    mrig.publish()
    after = scrape(mrig.telemetry.exporter.port)
    assert value(before, mc.ARMED) == 1.0 and value(after, mc.ARMED) == 0.0
    assert value(after, mc.SAMPLES) - value(before, mc.SAMPLES) >= 150


def test_every_catalogue_metric_is_exported_after_a_run(mrig):
    mrig.run(0.3)
    mrig.collide()
    mrig.publish()
    names = set(scrape(mrig.telemetry.exporter.port))
    for m in mc.CATALOGUE:
        if m.kind is mc.Kind.HISTOGRAM:
            assert m.name + "_bucket" in names, m.name
        elif m is mc.COMMISSIONING:
            continue  # only once a learning is done (the first test)
        else:
            assert m.series in names, m.name
    assert names <= mc.series_names() | {"vcs_edge_build_info"}


def test_the_real_loop_serves_its_latencies_and_stops_serving_at_the_end(tmp_path):
    port = free_port()
    config = load_config(write_config(tmp_path, timeout=1.0))
    config = replace(config, metrics=MetricsConfig(listen=("127.0.0.1", port), interval_s=0.05))
    loop = DaemonLoop(config, notifier=Notifier(""))
    runner = threading.Thread(target=loop.run, daemon=True)
    runner.start()
    plc = can.Bus(interface="virtual", channel=config.bus.channel, ignore_config=True)
    codec = config.codec()
    try:
        deadline = time.monotonic() + 10
        while loop.telemetry is None or loop.telemetry.exporter._server is None:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        sent = 0
        for k in range(1, 400):
            meas = [0.5] * 6
            if k > 300:
                meas[1] = 6.0  # the contact: the level test is off before learning, the
                # change test trips
            for msg in codec.encode_cycle(meas, [0.5] * 6, counter=k, t=k * 0.001):
                plc.send(msg)
                sent += 1
            time.sleep(0.001)
        deadline = time.monotonic() + 10
        while loop.daemon.counts["stops_sent"] == 0:
            assert time.monotonic() < deadline, loop.daemon.status_line()
            time.sleep(0.01)
        time.sleep(0.2)  # two publications
        doc = scrape(port)
        assert value(doc, mc.STOPS_SENT) == 1.0
        assert doc["vcs_edge_stop_latency_seconds_count"][()] == 1.0
        assert 0.0 < doc["vcs_edge_stop_latency_seconds_sum"][()] < 0.5
        assert doc["vcs_edge_loop_latency_seconds_count"][()] >= sent
    finally:
        loop.request_stop()
        runner.join(10)
        plc.shutdown()
    assert not runner.is_alive()
    with pytest.raises(urllib.error.URLError):
        scrape(port)


def test_a_port_in_use_leaves_the_robot_protected_without_metrics(tmp_path, caplog):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        ex = Exporter("rig", ("127.0.0.1", port))
        with pytest.raises(MetricsError, match=f"cannot serve metrics on 127.0.0.1:{port}"):
            ex.start()
        config = load_config(write_config(tmp_path, timeout=1.0))
        config = replace(config, metrics=MetricsConfig(listen=("127.0.0.1", port)))
        loop = DaemonLoop(config, notifier=Notifier(""))
        runner = threading.Thread(target=loop.run, daemon=True)
        with caplog.at_level(logging.ERROR, logger="vcs_edge.daemon"):
            runner.start()
            plc = can.Bus(interface="virtual", channel=config.bus.channel, ignore_config=True)
            try:
                codec = config.codec()
                deadline = time.monotonic() + 10
                k = 0
                while loop.daemon.counts["stops_sent"] == 0:  # it still stops the robot
                    assert time.monotonic() < deadline, loop.daemon.status_line()
                    k += 1
                    meas = [0.5] * 6
                    if k > 300:
                        meas[1] = 6.0
                    for msg in codec.encode_cycle(meas, [0.5] * 6, counter=k, t=k * 0.001):
                        plc.send(msg)
                    time.sleep(0.001)
            finally:
                loop.request_stop()
                runner.join(10)
                plc.shutdown()
    assert loop.telemetry is None and loop.daemon.counts["metrics_unavailable"] == 1
    assert "metrics=unavailable" in loop.daemon.status_line()
    assert f"cannot serve metrics on 127.0.0.1:{port}" in caplog.text


def test_a_failing_snapshot_is_counted_and_the_endpoint_keeps_the_last_values(mrig, monkeypatch):
    mrig.run(0.1)
    mrig.publish()
    good = scrape(mrig.telemetry.exporter.port)

    def broken(now: float) -> Any:
        raise RuntimeError("a bug in the snapshot")

    monkeypatch.setattr(mrig.telemetry, "snapshot", broken)
    mrig.run(0.1)
    mrig.publish()  # does not raise into the loop
    assert mrig.daemon.counts["metrics_failures"] >= 1
    assert scrape(mrig.telemetry.exporter.port) == good
    assert not mrig.telemetry.loop_latency.pending  # flushed all the same
