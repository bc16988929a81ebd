"""A real Prometheus (Debian's package) scraping ``vcs-edge demo --metrics``: the collision
counter, the stop-latency histogram and a per-joint bias over Prometheus's HTTP API; the plant's
rule file loaded and evaluated without error; and every panel query of the dashboard returning
data, so that a renamed metric breaks this test."""

from __future__ import annotations

import math
import os
import shutil

import pytest

from bench.dashboard import ROBOT, PrometheusRig, RigError, panel_expr
from vcs_edge.metrics.dashboard import PANELS

pytest.importorskip("mujoco")  # the demo's simulator


@pytest.fixture(scope="module")
def prom(tmp_path_factory):
    if shutil.which("prometheus") is None:
        message = "prometheus not found: sudo apt-get install prometheus"
        if os.environ.get("CI") == "true":
            pytest.fail(message + "; CI must install it")
        pytest.skip(message)
    with PrometheusRig(tmp_path_factory.mktemp("prometheus"), hold_s=40.0) as rig:
        try:
            rig.wait_for("vcs_edge_stops_sent_total > 0")
            # a few more scrapes after the stop: rates over a window need two samples in it
            rig.wait_for("count_over_time(vcs_edge_stops_sent_total[1h]) > 5", 30)
        except RigError as exc:
            pytest.fail(str(exc))
        yield rig


def test_the_collision_counter_and_the_stop(prom):
    assert prom.value(f'vcs_edge_collisions_total{{robot="{ROBOT}"}}') == 1.0
    assert prom.value("vcs_edge_stops_sent_total") == 1.0
    assert prom.value('vcs_edge_daemon_state{state="COLLISION"}') == 1.0
    assert prom.value('up{job="vcs-edge"}') == 1.0


def test_the_stop_latency_histogram(prom):
    assert prom.value("vcs_edge_stop_latency_seconds_count") == 1.0
    p99 = prom.value(
        "histogram_quantile(0.99, sum by (le) (rate(vcs_edge_stop_latency_seconds_bucket[1h])))"
    )
    # the stop frame went out within a few ms of the frame that completed the tripping sample
    assert 0.0 < p99 < 0.1, p99
    assert prom.value("vcs_edge_loop_latency_seconds_count") > 10_000


def test_the_per_joint_bias(prom):
    applied = prom.query("vcs_edge_joint_applied_bias_amperes")
    assert sorted(int(s["metric"]["joint"]) for s in applied) == [1, 2, 3, 4, 5, 6]
    for s in applied:
        assert s["metric"]["robot"] == ROBOT and s["metric"]["cell"] == "test"
        assert float(s["value"][1]) >= 0.15  # the floor of the packaged config
    commissioning = prom.query("vcs_edge_joint_commissioning_coll_ident_amperes")
    assert len(commissioning) == 6


def test_the_rule_file_loads_and_evaluates(prom):
    groups = prom.api("rules")["groups"]
    rules = [r for g in groups for r in g["rules"]]
    assert {r["name"] for r in rules} >= {
        "VcsEdgeMonitorDown",
        "VcsEdgeFault",
        "VcsEdgeJointWear",
        "VcsEdgeFalseStopRate",
    }
    for r in rules:
        assert r["health"] == "ok", (r["name"], r.get("lastError"))
        # one collision in a demo run fires no alert
        assert r.get("state") in (None, "inactive"), r["name"]


@pytest.mark.parametrize(
    ("title", "expr"),
    [(p.title, q) for p in PANELS for q in p.queries],
)
def test_every_panel_query_returns_data(prom, title, expr):
    result = prom.query(panel_expr(expr))
    assert result, f"{title}: {expr} returned nothing"
    for s in result:
        value = float(s["value"][1])
        if "histogram_quantile" not in expr:
            assert not math.isnan(value), f"{title}: {expr}: NaN for {s['metric']}"
