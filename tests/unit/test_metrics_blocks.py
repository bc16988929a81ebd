"""The metrics blocks: the catalogue's names, the loop-side histogram, the margin window, the
``metrics`` config section, and a snapshot through prometheus-client's own exposition."""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st
from prometheus_client.exposition import generate_latest
from prometheus_client.parser import text_string_to_metric_families

from tests.markdown import assert_well_formed, cells
from tests.unit.test_config import error, write
from vcs_edge.cli import main
from vcs_edge.config import load_config, parse_host_port
from vcs_edge.daemon.telemetry import Margins
from vcs_edge.metrics import catalogue as mc
from vcs_edge.metrics.exporter import Exporter, LatencyHistogram, Snapshot


def test_names_follow_the_prometheus_conventions():
    names = [m.name for m in mc.CATALOGUE]
    assert len(names) == len(set(names))
    for m in mc.CATALOGUE:
        assert re.fullmatch(r"vcs_edge_[a-z][a-z0-9_]*", m.name), m.name
        assert not m.name.endswith("_total"), "the exposition adds _total to counters"
        assert "robot" not in m.labels
        if m.name.startswith("vcs_edge_joint_"):
            assert m.labels[0] == "joint"
        if m.kind is mc.Kind.HISTOGRAM:
            assert m.name.endswith("_seconds")
    assert mc.DEFAULT_PORT == 9731


latencies = st.lists(st.floats(0.0, 2.0, allow_nan=False), max_size=200)


@given(latencies, st.integers(0, 5))
def test_histogram_buckets_count_values_up_to_each_bound(values, flushes):
    h = LatencyHistogram()
    for i, v in enumerate(values):
        h.observe(v)
        if flushes and i % (flushes + 1) == 0:
            h.flush()  # flushing in between changes nothing
    frozen = h.frozen()
    expected = [sum(v <= b for v in values) for b in mc.LATENCY_BUCKETS_S] + [len(values)]
    assert list(frozen.cumulative) == expected
    assert frozen.sum == pytest.approx(sum(values))


def test_margins_keep_the_peak_of_the_window():
    m = Margins(2, window_s=1.0)
    m.add([0.5, 0.1])
    m.add([0.2, 0.9])
    assert m.roll(0.25) == [0.5, 0.9]
    m.add([0.3, math.nan])  # NaN never wins
    assert m.roll(0.5) == [0.5, 0.9]
    m.add([0.1, 0.1])
    assert m.roll(1.0) == [0.5, 0.9]
    assert m.roll(1.25) == [0.3, 0.1]  # the first interval (closed at 0.25) left the window
    assert m.roll(10.0) == [0.0, 0.0]


def test_a_snapshot_round_trips_through_the_exposition():
    ex = Exporter("r1", ("127.0.0.1", 0))
    h = LatencyHistogram()
    for v in (1e-4, 3e-3, 0.5):
        h.observe(v)
    ex.publish(
        Snapshot(
            values={
                mc.COLLISIONS.name: [((), 2.0)],
                mc.RESIDUE.name: [(("1",), 0.25), (("2",), 0.5)],
                mc.MOTION.name: [(("1", "STEADY"), 1.0)],
            },
            histograms={mc.STOP_LATENCY.name: h.frozen()},
            info={"version": "9", "build": "pure", "config_hash": "ab"},
        )
    )
    samples = {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for f in text_string_to_metric_families(generate_latest(ex.registry).decode())
        for s in f.samples
    }
    r = ("robot", "r1")
    assert samples[("vcs_edge_collisions_total", (r,))] == 2.0
    assert samples[("vcs_edge_joint_residue_amperes", (("joint", "2"), r))] == 0.5
    motion = ("joint", "1"), r, ("state", "STEADY")
    assert samples[("vcs_edge_joint_motion_state", motion)] == 1.0
    assert samples[("vcs_edge_stop_latency_seconds_bucket", (("le", "0.005"), r))] == 2.0
    assert samples[("vcs_edge_stop_latency_seconds_count", (r,))] == 3.0
    info = ("build", "pure"), ("config_hash", "ab"), r, ("version", "9")
    assert samples[("vcs_edge_build_info", info)] == 1.0
    assert {name for name, _ in samples} <= mc.series_names()


@pytest.mark.parametrize(
    ("text", "expected"),
    [("127.0.0.1:9731", ("127.0.0.1", 9731)), ("[::1]:9732", ("::1", 9732)), ("h:0", ("h", 0))],
)
def test_host_port(text, expected):
    assert parse_host_port(text) == expected


@pytest.mark.parametrize("text", ["9731", ":9731", "h:", "h:x", "h:65536", "h:-1"])
def test_host_port_errors(text):
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_host_port(text)


def test_the_metrics_section(tmp_path):
    cfg = load_config(write(tmp_path, "metrics:\n  listen: 127.0.0.1:9731\n"))
    assert cfg.metrics.listen == ("127.0.0.1", 9731)
    assert cfg.metrics.interval_s == 0.25
    assert load_config(write(tmp_path, "")).metrics.listen is None  # off by default


@pytest.mark.parametrize(
    ("body", "key", "words"),
    [
        ("metrics:\n  listen: 9731\n", "metrics.listen", "non-empty string"),
        ("metrics:\n  listen: localhost\n", "metrics.listen", "HOST:PORT"),
        ("metrics:\n  listen: localhost:0\n", "metrics.listen", "1..65535"),
        ("metrics:\n  interval_s: 0.001\n", "metrics.interval_s", "0.05 to 10 s"),
        ("metrics:\n  port: 9731\n", "metrics.port", "unknown key"),
    ],
)
def test_metrics_errors_name_line_and_key(tmp_path, body, key, words):
    err = error(tmp_path, body)
    assert (err.line, err.key) == (8, key), str(err)
    assert words in str(err)


def test_check_config_rejects_a_bad_listen_address(tmp_path, capsys):
    path = write(tmp_path, "metrics:\n  listen: nowhere\n")
    assert main(["check-config", str(path)]) == 2
    assert "metrics.listen" in capsys.readouterr().err


def test_the_metric_table_of_docs_daemon_md_is_the_catalogue():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "daemon.md").read_text()
    assert mc.markdown_table() in doc, (
        "docs/daemon.md's metric table differs from vcs_edge/metrics/catalogue.py: paste "
        "python -c 'from vcs_edge.metrics.catalogue import markdown_table as t; print(t())'"
    )
    assert_well_formed(mc.markdown_table())


def test_a_pipe_in_a_metric_help_stays_in_its_cell(monkeypatch):
    assert any("|" in m.help for m in mc.CATALOGUE)  # |R|: what the escaping is for
    odd = mc.Metric("vcs_edge_odd", mc.Kind.GAUGE, "a | b, `c|d`")
    monkeypatch.setattr(mc, "CATALOGUE", (odd,))
    table = mc.markdown_table()
    assert_well_formed(table)
    assert cells(table.splitlines()[-1])[3] == "a \\| b, `c\\|d`"
