"""The dashboard and the rules agree with the catalogue and with each other: the export is what
dashboard.py builds, every queried name is exported, every panel filters by robot, every alert
is tested. (Running the queries against a live Prometheus is the lead's live test.)"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml

from vcs_edge.metrics import dashboard
from vcs_edge.metrics.catalogue import series_names
from vcs_edge.metrics.dashboard import PANELS, ROBOT

MONITORING = Path(__file__).resolve().parents[2] / "configs" / "monitoring"
EXPORT = MONITORING / "grafana" / "vcs-edge-fleet.json"
REGENERATE = "python -m vcs_edge.metrics.dashboard > configs/monitoring/grafana/vcs-edge-fleet.json"
NAME = re.compile(r"\bvcs_edge_[a-z_]+")
SELECTOR = re.compile(r"\b(vcs_edge_[a-z_]+|up)\b(\{[^}]*\})?")


def _rules() -> list[dict]:
    groups = yaml.safe_load((MONITORING / "vcs-edge-rules.yml").read_text())["groups"]
    return [rule for group in groups for rule in group["rules"]]


def _alerts() -> dict[str, dict]:
    return {rule["alert"]: rule for rule in _rules() if "alert" in rule}


def _rule_tests() -> list[dict]:
    return yaml.safe_load((MONITORING / "vcs-edge-rules.test.yml").read_text())["tests"]


def _panel_queries() -> list[tuple[str, str]]:
    return [(spec.title, q) for spec in PANELS for q in spec.queries]


def test_export_is_what_dashboard_py_builds():
    pytest.importorskip("grafana_foundation_sdk", reason="the test extra has it")
    assert EXPORT.read_text() == dashboard.to_json(), f"stale export; regenerate: {REGENERATE}"


def test_export_is_deterministic():
    pytest.importorskip("grafana_foundation_sdk", reason="the test extra has it")
    assert dashboard.to_json() == dashboard.to_json()


def test_every_queried_name_is_exported():
    """Panels, the robot variable, rules and the rule tests' input series query only names the
    exporter has (the catalogue), besides Prometheus's own ``up``."""
    known = series_names()
    exprs = [(f"panel {t!r}", q) for t, q in _panel_queries()]
    exprs.append(("variable robot", "label_values(vcs_edge_build_info, robot)"))
    exprs += [(f"rule {r.get('alert') or r['record']}", r["expr"]) for r in _rules()]
    exprs += [
        ("rule test input", s["series"]) for test in _rule_tests() for s in test["input_series"]
    ]
    for where, expr in exprs:
        names = set(NAME.findall(expr))
        assert names or re.search(r"\bup\{", expr), f"{where}: no metric in {expr!r}"
        assert names <= known, f"{where}: not in the catalogue: {sorted(names - known)}"


def test_every_panel_selector_filters_by_robot():
    for title, query in _panel_queries():
        selectors = SELECTOR.findall(query)
        assert selectors, f"{title}: no selector in {query!r}"
        for name, labels in selectors:
            assert ROBOT in labels, f"{title}: {name} without {ROBOT}: {query!r}"


def test_required_panels():
    """The panels issue 13 asks for, by what they query."""
    queries = [q.replace(" ", "") for _, q in _panel_queries()]
    r = ROBOT

    def has(*parts: str) -> bool:
        return any(all(p.replace(" ", "") in q for p in parts) for q in queries)

    required = {
        "stops per shift": has(f"increase(vcs_edge_stops_sent_total{{{r}}}[8h])"),
        "stop rate per hour": has(f"increase(vcs_edge_stops_sent_total{{{r}}}[1h])"),
        "suspect stops": has("vcs_edge_suspect_stops_total"),
        "monitor up": has('up{job="vcs-edge"'),
        "armed": has(f"vcs_edge_armed{{{r}}}"),
        "daemon state": has(f"vcs_edge_daemon_state{{{r}}}"),
        "per-joint margin": has(f"vcs_edge_joint_peak_ratio{{{r}}}"),
        "bias trend": f"vcs_edge_joint_coll_ident_amperes{{{r}}}".replace(" ", "") in queries,
        "bias vs commissioning": has(
            f"vcs_edge_joint_coll_ident_amperes{{{r}}}"
            f"/vcs_edge_joint_commissioning_coll_ident_amperes{{{r}}}"
        ),
        "stop latency p99": has("histogram_quantile(0.99,", "vcs_edge_stop_latency_seconds_bucket"),
        "loop latency p99": has("histogram_quantile(0.99,", "vcs_edge_loop_latency_seconds_bucket"),
        "faults by kind": has("vcs_edge_faults_total"),
        "frames rejected": has("vcs_edge_frames_rejected_total"),
    }
    assert [k for k, ok in required.items() if not ok] == []


def test_export_loads_and_every_panel_queries_prometheus():
    model = json.loads(EXPORT.read_text())
    panels = [p for p in model["panels"] if p["type"] != "row"]
    assert [p["title"] for p in panels] == [spec.title for spec in PANELS]
    ids = [p["id"] for p in model["panels"]]
    assert len(set(ids)) == len(ids), "panel ids must be unique"
    for panel in panels:
        assert panel["datasource"] == {"type": "prometheus", "uid": "${datasource}"}, panel["title"]
        assert panel["targets"], panel["title"]
        for target in panel["targets"]:
            assert target["expr"].strip(), panel["title"]
            assert target["datasource"] == panel["datasource"], panel["title"]
        assert panel["gridPos"]["x"] + panel["gridPos"]["w"] <= 24, panel["title"]


def test_variables_robot_and_datasource():
    variables = {v["name"]: v for v in json.loads(EXPORT.read_text())["templating"]["list"]}
    robot = variables["robot"]
    assert robot["query"] == "label_values(vcs_edge_build_info, robot)"
    assert robot["multi"] is True and robot["includeAll"] is True and robot["allValue"] == ".*"
    ds = variables["datasource"]
    assert ds["type"] == "datasource" and ds["query"] == "prometheus"
    provisioning = yaml.safe_load((MONITORING / "grafana" / "provisioning.yml").read_text())
    (source,) = provisioning["datasources"]
    assert source["type"] == "prometheus"
    assert ds["current"]["value"] == source["uid"] == dashboard.DATASOURCE_UID
    (provider,) = provisioning["providers"]
    assert provider["type"] == "file" and provider["options"]["path"]


def test_every_alert_is_labelled_and_annotated():
    alerts = _alerts()
    assert len(alerts) >= 6
    for name, rule in alerts.items():
        assert rule["labels"]["severity"] in {"critical", "warning"}, name
        for key in ("summary", "description", "runbook"):
            assert rule["annotations"].get(key, "").strip(), f"{name}: no {key}"
    assert "30 %" in alerts["VcsEdgeJointWear"]["annotations"]["description"]


def test_every_alert_has_a_firing_and_a_silent_case():
    """A renamed or new alert without a test in vcs-edge-rules.test.yml fails here: each alert
    needs an evaluation where it fires and one where it must not."""
    cases: dict[str, set[bool]] = {}
    for test in _rule_tests():
        for case in test.get("alert_rule_test", []):
            cases.setdefault(case["alertname"], set()).add(bool(case.get("exp_alerts")))
    missing = {a: {True, False} - cases.get(a, set()) for a in _alerts()}
    assert {a: m for a, m in missing.items() if m} == {}, "True: firing case, False: silent case"
    assert set(cases) <= set(_alerts()), f"tests of no alert: {set(cases) - set(_alerts())}"
