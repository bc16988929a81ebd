"""The Prometheus side: promtool accepts the scrape config and the rules, the rules pass their
unit tests, and every dashboard query is valid PromQL (checked offline, as recording rules)."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from vcs_edge.metrics.catalogue import DEFAULT_PORT
from vcs_edge.metrics.dashboard import PANELS

MONITORING = Path(__file__).resolve().parents[2] / "configs" / "monitoring"


def test_promtool_check_config(promtool):
    out = promtool("check", "config", "prometheus.yml").stdout
    assert "1 rule files found" in out, out


def test_promtool_check_rules(promtool):
    promtool("check", "rules", "vcs-edge-rules.yml")


def test_promtool_test_rules(promtool):
    promtool("test", "rules", "vcs-edge-rules.test.yml")


def test_dashboard_queries_parse(promtool, tmp_path: Path):
    """Each panel query, ``$robot`` as All, is a valid expression (``promtool check rules``
    parses it): a typo fails here, without a Prometheus server."""
    rules = [
        {"record": f"vcs_edge_dashboard:panel{i}_{j}", "expr": q.replace("$robot", ".*")}
        for i, spec in enumerate(PANELS)
        for j, q in enumerate(spec.queries)
    ]
    path = tmp_path / "dashboard-queries.yml"
    path.write_text(yaml.safe_dump({"groups": [{"name": "dashboard", "rules": rules}]}))
    promtool("check", "rules", path)


def test_scrape_config_is_the_documented_one():
    config = yaml.safe_load((MONITORING / "prometheus.yml").read_text())
    assert config["rule_files"] == ["vcs-edge-rules.yml"]
    (job,) = (j for j in config["scrape_configs"] if j["job_name"] == "vcs-edge")
    assert job["scrape_interval"] == "15s"
    assert job["file_sd_configs"] == [{"files": ["targets/*.json"], "refresh_interval": "1m"}]


def test_example_targets_one_port_per_robot():
    """Three robots on two PCs; each PC's ports count up from the default; every target names
    its robot, cell and line (the labels the alerts and the dashboard use)."""
    groups = json.loads((MONITORING / "targets" / "robots.json").read_text())
    targets = [(t, g["labels"]) for g in groups for t in g["targets"]]
    assert len(targets) == 3
    ports: dict[str, list[int]] = {}
    for target, labels in targets:
        host, port = target.rsplit(":", 1)
        ports.setdefault(host, []).append(int(port))
        assert {"robot", "cell", "line"} <= labels.keys(), target
    assert len(ports) == 2
    for host, used in ports.items():
        assert used == list(range(DEFAULT_PORT, DEFAULT_PORT + len(used))), host
    assert len({labels["robot"] for _, labels in targets}) == 3
