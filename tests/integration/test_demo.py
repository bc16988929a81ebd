"""``vcs-edge demo`` in-process: the simulator and the daemon in lock-step on the virtual bus.

The run learns over three free cycles, hits the box, and ends in a stop frame after the first
contact; its bytes are checked against docs/protocol.md by hand.
"""

from __future__ import annotations

import io
import json
from contextlib import redirect_stdout
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

from tests.crc8 import stop_crc_ok
from vcs_edge.cli import main
from vcs_edge.eventfile import read_meta

ROOT = Path(__file__).resolve().parents[2]


def _demo(argv: list[str]) -> tuple[int, list[dict]]:
    buffer = io.StringIO()
    with redirect_stdout(buffer):
        code = main(["demo", "--json", *argv])
    return code, [json.loads(line) for line in buffer.getvalue().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, list[dict], Path]:
    out = tmp_path_factory.mktemp("demo")
    code, lines = _demo(["--out-dir", str(out)])
    return code, lines, out


def test_demo_learns_then_stops_the_arm_after_first_contact(demo_run) -> None:
    code, lines, _ = demo_run
    assert code == 0
    kinds = [e["event"] for e in lines]
    assert kinds == ["learning", "set", "contact", "stop", "demo"]
    t = {e["event"]: e["t"] for e in lines[:-1]}
    assert t["learning"] < 1.0  # ADAPT_REQ went out before the first cycle
    assert 8.9 < t["set"] < t["contact"] < t["stop"]  # three 3-s cycles learned, then the box
    summary = lines[-1]
    assert summary["first_contact_t"] == t["contact"]
    assert summary["stop_frame_t"] == t["stop"]
    assert summary["detection_time_s"] == pytest.approx(t["stop"] - t["contact"], abs=1e-6)
    assert 0 < summary["detection_time_s"] < 0.1
    assert summary["joints"] and all(1 <= j <= 6 for j in summary["joints"])
    assert summary["warnings"] == [] and summary["interrupted"] is False


def test_demo_shows_what_learning_did_per_joint(demo_run) -> None:
    """Not the floor passed off as learned: per joint the learned Coll_ident, the applied bias
    and which of them (or the floor) decided."""
    _, lines, _ = demo_run
    joints = next(e for e in lines if e["event"] == "set")["joints"]
    assert [j["joint"] for j in joints] == [1, 2, 3, 4, 5, 6]
    for j in joints:
        assert j["learned"] is True
        assert j["applied"] == pytest.approx(max(j["coll_bias"], j["coll_ident"], j["floor"]))
        expected = "floor" if j["applied"] == j["floor"] else j["decided_by"]
        assert j["decided_by"] == expected
    assert any(j["coll_ident"] != j["applied"] for j in joints)  # the floor is not "learned"
    assert lines[-1]["learning"] and len(lines[-1]["learning"]) == 6


def test_demo_stop_frame_bytes_are_valid(demo_run) -> None:
    _, lines, _ = demo_run
    stop = next(e for e in lines if e["event"] == "stop")
    data = bytes.fromhex(stop["data"])
    assert stop["frame_id"] == 0x080 and len(data) == 5
    assert stop_crc_ok(data)  # data ID 0x5C01
    assert data[1] & 0x0F == stop["counter"] and data[1] >> 4 == 0  # first copy
    mask = data[2] | data[3] << 8
    assert [j + 1 for j in range(16) if mask >> j & 1] == stop["joints"] == lines[-1]["joints"]
    assert data[4] == 1 and stop["reason"] == "COLLISION"


def test_demo_writes_the_event_file_and_its_plot_into_the_out_dir(demo_run) -> None:
    _, lines, out = demo_run
    summary = lines[-1]
    event = Path(summary["event_file"])
    assert event.parent == out / "events" and event.is_file()
    meta = read_meta(event)
    assert meta["kind"] == "collision" and meta["joints"] == summary["joints"]
    assert meta["stop_sent"] is True
    plot = Path(summary["plot"])
    assert plot == out / "demo-event.png"
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and plot.stat().st_size > 50_000
    assert sorted(p.name for p in out.iterdir()) == ["demo-event.png", "events"]  # no state


def test_events_lists_the_demo_s_event_with_its_reason_and_learning(demo_run, capsys) -> None:
    _, _, out = demo_run
    capsys.readouterr()
    assert main(["events", "--dir", str(out / "events"), "--learning"]) == 0
    text = capsys.readouterr().out
    assert "collision" in text and "COLLISION" in text  # the reason column
    assert "decided by" in text and "floor coll_bias_floor_a" in text


def test_demo_without_a_stop_warns_and_strict_exits_2(tmp_path: Path) -> None:
    """An observe-mode config sends no stop frame: the demo completes (exit 0) with a warning in
    its summary; --strict makes that exit 2 (the README's exit-code table)."""
    config = tmp_path / "observe.yaml"
    text = (ROOT / "vcs_edge" / "data" / "ns12.yaml").read_text()
    config.write_text(
        text.replace("mode: protect", "mode: observe").replace(
            "dbc: vcs_edge.dbc", f"dbc: {ROOT / 'configs' / 'vcs_edge.dbc'}"
        )
    )
    code, lines = _demo(
        ["--config", str(config), "--rate", "250", "--no-plot", "--out-dir", str(tmp_path / "o"),
         "--strict"]
    )
    assert code == 2
    assert [w["kind"] for w in lines[-1]["warnings"]] == ["not_detected"]
    assert lines[-1]["event"] == "demo"
    assert lines[-1]["stop_frame_t"] is None and lines[-1]["detection_time_s"] is None
    assert lines[-1]["first_contact_t"] is not None
    assert "stop" not in [e["event"] for e in lines]


@pytest.mark.parametrize("name", ["ns12.yaml", "vcs_edge.dbc"])
def test_packaged_config_is_a_copy_of_configs(name: str) -> None:
    """vcs_edge/data/ ships the demo's config for installs without the repository."""
    packaged = ROOT / "vcs_edge" / "data" / name
    assert packaged.read_bytes() == (ROOT / "configs" / name).read_bytes(), (
        f"copy configs/{name} to vcs_edge/data/{name}"
    )
