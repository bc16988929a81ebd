"""The documented exit codes, cycle times and defaults are the program's (as
test_docs_detector.py does for the parameter table)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from vcs_edge.cli import main
from vcs_edge.cli.exits import ExitCode
from vcs_edge.config import ProtocolConfig, load_config
from vcs_edge.frames import load_database

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()


def test_readme_exit_code_table_is_the_program_s():
    rows = re.findall(r"^\| (\d+) \| (.+?) \|$", README, flags=re.M)
    assert [int(code) for code, _ in rows] == [int(c) for c in ExitCode]
    text = dict(rows)
    assert "internal error" in text["1"] and "bad usage or input" in text["2"]
    assert "environment" in text["3"] and "interrupted" in text["130"]


def test_no_command_uses_another_exit_code():
    """Every ``return`` of a number in the commands is one of the table's (or ExitCode)."""
    for path in sorted((ROOT / "vcs_edge" / "cli").glob("*.py")):
        for number in re.findall(r"\breturn (\d+)\b", path.read_text()):
            assert int(number) in {0}, f"{path.name}: return {number}: use ExitCode"
        assert "EXIT_" not in path.read_text(), f"{path.name}: a private exit code"


@pytest.mark.parametrize("dbc", [ROOT / "configs" / "vcs_edge.dbc",
                                 ROOT / "vcs_edge" / "data" / "vcs_edge.dbc"])
def test_status_and_counters_cycle_times(dbc):
    db = load_database(dbc)
    defaults = ProtocolConfig()
    status, counters = db.get_message_by_name("VCS_Status"), db.get_message_by_name(
        "VCS_StatusCounters")
    assert status.cycle_time == round(1000 / defaults.status_rate_hz)
    assert counters.cycle_time == round(1000 / defaults.counters_rate_hz)
    assert load_config(ROOT / "configs" / "ns12.yaml").protocol.status_rate_hz == 20
    protocol = (ROOT / "docs" / "protocol.md").read_text()
    assert f"| VCS_Status | 8 | {status.cycle_time} ms" in protocol
    assert f"status frame ({defaults.status_rate_hz:g} Hz)" in README


def test_configuration_md_sample_error_is_the_real_one(monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    doc = (ROOT / "docs" / "configuration.md").read_text()
    sample = next(line for line in doc.splitlines() if "detector.alpah" in line)
    text = (ROOT / "configs" / "ns12.yaml").read_text().replace("  alpha:", "  alpah:")
    bad = ROOT / "configs" / ".alpah-test.yaml"
    bad.write_text(text)
    try:
        assert main(["check-config", "configs/.alpah-test.yaml"]) == 2
    finally:
        bad.unlink()
    err = capsys.readouterr().err.strip()
    assert err == sample.replace("configs/ns12.yaml", "configs/.alpah-test.yaml")


def test_events_help_promises_the_reason_column(capsys):
    assert main(["events", "--help"]) == 0
    assert "reason" in capsys.readouterr().out  # the column: test_demo's events listing


def test_readme_calls_the_example_csv_simulated():
    assert "replays a recorded run" not in README
    assert "replays a simulated run" in README


def test_the_unit_points_at_no_missing_file():
    unit = (ROOT / "systemd" / "vcs-edge@.service").read_text()
    assert "Documentation=file:///usr/share/doc" not in unit
