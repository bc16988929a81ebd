"""No silent wrong result: a replay whose output would mislead says so on stderr and in the JSON
summary (``warnings``), ``--strict`` makes it exit 2, Ctrl-C prints the partial summary marked
interrupted (exit 130); the summary shows what learning did and the peak |R|/S_coll per joint."""

from __future__ import annotations

import json
from pathlib import Path

import can
import pytest

from vcs_edge.cli import main
from vcs_edge.config import load_config
from vcs_edge.synthetic import make_run

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "configs"


@pytest.fixture(scope="module")
def run_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-joint synthetic run at 250 Hz, 22 s, with cycle-start markers."""
    run = make_run(rate_hz=250.0, duration_s=22.0, n_joints=2, seed=7)
    path = tmp_path_factory.mktemp("warn") / "run.csv"
    lines = ["t,i_1,i_2,idm_1,idm_2,cycle_start"]
    for t, i, m, c in zip(run.t, run.measured, run.feedforward, run.cycle_start, strict=True):
        lines.append(",".join([f"{t:.6f}", *(f"{v:.4f}" for v in (*i, *m)), str(int(c))]))
    path.write_text("\n".join(lines) + "\n")
    return path


def _replay(capsys, *argv: str) -> tuple[int, dict, str]:
    rc = main(["replay", *argv, "--json"])
    out = capsys.readouterr()
    summary = json.loads(out.out.splitlines()[-1])
    assert summary["event"] == "summary"
    return rc, summary, out.err


def _kinds(summary: dict) -> list[str]:
    return [w["kind"] for w in summary["warnings"]]


def test_a_clean_run_has_no_warning_and_shows_the_learning(run_csv, capsys):
    rc, summary, err = _replay(capsys, str(run_csv), "--adapt-at", "0", "--strict")
    assert rc == 0 and summary["warnings"] == [] and "warning" not in err
    learning = summary["learning"]
    assert learning["bias_generation"] == 1 and learning["finished_t"] is not None
    joints = learning["joints"]
    assert [j["joint"] for j in joints] == [1, 2]
    for j in joints:
        assert j["learned"] is True
        assert j["applied"] >= max(j["floor"], j["coll_bias"]) - 1e-12
        assert j["decided_by"] in ("learned", "guard", "floor")
    peaks = summary["peak_ratio"]
    assert [p["joint"] for p in peaks] == [1, 2]
    assert all(0 < p["peak_ratio"] < 1 for p in peaks)  # collision-free: never at S_coll


def test_misspelt_cycle_column_learning_never_ends_and_says_why(run_csv, tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    text = run_csv.read_text()
    bad.write_text(text.replace("cycle_start", "cycle_strat", 1))
    rc, summary, err = _replay(capsys, str(bad), "--adapt-at", "0")
    assert rc == 0
    assert _kinds(summary) == ["learning_unfinished"]
    assert "no cycle_start column" in summary["warnings"][0]["message"]
    assert "vcs-edge replay: warning: learning requested but never finished" in err
    rc, _, _ = _replay(capsys, str(bad), "--adapt-at", "0", "--strict")
    assert rc == 2


def test_too_short_a_file_for_the_learning(run_csv, tmp_path, capsys):
    short = tmp_path / "short.csv"
    short.write_text("\n".join(run_csv.read_text().splitlines()[: 250 * 5]) + "\n")
    rc, summary, _ = _replay(capsys, str(short), "--adapt-at", "0", "--strict")
    assert rc == 2 and _kinds(summary) == ["learning_unfinished"]
    assert "cycle-start markers" in summary["warnings"][0]["message"]


def test_adapt_at_past_the_end(run_csv, capsys):
    rc, summary, err = _replay(capsys, str(run_csv), "--adapt-at", "99")
    assert rc == 0 and _kinds(summary) == ["adapt_after_end"]
    assert "--adapt-at 99 s is past the end" in err


def test_most_samples_rejected(tmp_path, capsys):
    path = tmp_path / "nan.csv"
    rows = [f"{k * 0.01:.2f},{'nan' if k % 3 else '1.0'},1.0" for k in range(60)]
    path.write_text("t,i_1,idm_1\n" + "\n".join(rows) + "\n")
    rc, summary, _ = _replay(capsys, str(path), "--strict")
    assert rc == 2 and _kinds(summary) == ["most_rejected"]


def test_a_header_only_file_is_empty(tmp_path, capsys):
    path = tmp_path / "empty.csv"
    path.write_text("t,i_1,idm_1\n")
    rc, summary, _ = _replay(capsys, str(path), "--strict")
    assert rc == 2 and _kinds(summary) == ["empty"]


def _can_log(path: Path, config_path: Path, n: int = 300) -> Path:
    codec = load_config(config_path).codec()
    w = can.CanutilsLogWriter(str(path))
    for k in range(n):
        for m in codec.encode_cycle([0.5] * 6, [0.5] * 6, counter=k, t=1.0 + k * 0.001):
            w.on_message_received(m)
    w.stop()
    return path


def test_a_cia402_config_on_an_ns12_log_matches_no_frame(tmp_path, capsys):
    log = _can_log(tmp_path / "ns12.log", CONFIGS / "ns12.yaml")
    rc, summary, err = _replay(capsys, str(log), "--config", str(CONFIGS / "cia402_example.yaml"))
    assert rc == 0 and _kinds(summary) == ["no_frame_matched"]
    assert summary["samples"] == 0 and summary["frames"] == 1200
    assert "none of the 1200 frames made a sample" in err
    rc, _, _ = _replay(capsys, str(log), "--config", str(CONFIGS / "cia402_example.yaml"),
                       "--strict")
    assert rc == 2


def test_an_empty_can_log(tmp_path, capsys):
    log = tmp_path / "empty.log"
    log.write_text("")
    rc, summary, _ = _replay(capsys, str(log), "--config", str(CONFIGS / "ns12.yaml"), "--strict")
    assert rc == 2 and _kinds(summary) == ["empty"]


def test_ctrl_c_prints_the_partial_summary_marked_interrupted(run_csv, monkeypatch, capsys):
    from vcs_edge.detector import Detector

    original = Detector.step_values
    calls = {"n": 0}

    def step(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 1000:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Detector, "step_values", step)
    rc, summary, err = _replay(capsys, str(run_csv))
    assert rc == 130
    assert summary["interrupted"] is True and summary["samples"] == 999
    assert _kinds(summary) == ["interrupted"] and "interrupted" in err
    calls["n"] = 0
    assert main(["replay", str(run_csv)]) == 130  # human output too
    assert "(interrupted)" in capsys.readouterr().out
