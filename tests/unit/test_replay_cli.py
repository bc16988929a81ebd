"""`vcs-edge replay` on tabular CSV: the command-line contract, bad input, state files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vcs_edge.cli import main
from vcs_edge.synthetic import make_run

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "configs" / "example-left-right-eos.csv"


def write_csv(path: Path, header: list[str], rows: list[list[str]]) -> Path:
    path.write_text(",".join(header) + "\n" + "".join(",".join(r) + "\n" for r in rows))
    return path


@pytest.fixture(scope="module")
def collision_csv(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    """A 2-joint synthetic run at 250 Hz with one collision after the learning cycles (replayed
    with ``--adapt-at 0``: in basic mode only the change test runs, D16, and this contact at a
    reversal of a fast move is not a change beyond Coll_bias0 plus the model's own change)."""
    run = make_run(rate_hz=250.0, duration_s=22.0, n_joints=2, seed=7,
                   collisions=(("reversing", 0, 3.0),))
    path = tmp_path_factory.mktemp("replay") / "run.csv"
    header = ["t", "i_1", "i_2", "idm_1", "idm_2", "cycle_start"]
    rows = [
        [f"{t:.6f}", *(f"{v:.4f}" for v in i), *(f"{v:.4f}" for v in m), str(int(c))]
        for t, i, m, c in zip(run.t, run.measured, run.feedforward, run.cycle_start, strict=True)
    ]
    write_csv(path, header, rows)
    return path, run.collisions[0].t0


def json_lines(capsys: pytest.CaptureFixture[str]) -> list[dict[str, object]]:
    return [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]


def test_json_contract_reports_the_collision_after_its_onset(
    collision_csv: tuple[Path, float], capsys: pytest.CaptureFixture[str]
) -> None:
    path, t0 = collision_csv
    assert main(["replay", str(path), "--json", "--adapt-at", "0"]) == 0
    out = json_lines(capsys)
    events = [o for o in out if o["event"] == "collision"]
    summary = out[-1]
    assert summary["event"] == "summary"
    assert summary["samples"] == 22 * 250
    assert summary["collisions"] == len(events) == 1
    assert summary["rejected_samples"] == 0
    assert summary["duration_s"] == pytest.approx(22.0 - 1 / 250)
    event = events[0]
    assert t0 <= event["t"] < t0 + 0.3  # type: ignore[operator]
    assert event["joints"] and all(1 <= j <= 2 for j in event["joints"])  # type: ignore[union-attr]
    residue, threshold = event["residue"], event["threshold"]
    assert len(residue) == len(threshold) == 2  # type: ignore[arg-type]
    # Every joint named in `joints` is over its threshold in that sample (eq. 3).
    for j in event["joints"]:  # type: ignore[union-attr]
        assert abs(residue[j - 1]) > threshold[j - 1]  # type: ignore[index]


def test_adaptation_request_detects_sooner_than_basic(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The simulator's cardboard box (first contact 9.901 s) after three learning cycles."""
    main(["replay", str(EXAMPLE), "--json"])
    basic = [o for o in json_lines(capsys) if o["event"] == "collision"]
    main(["replay", str(EXAMPLE), "--json", "--adapt-at", "0"])
    adaptive = [o for o in json_lines(capsys) if o["event"] == "collision"]
    assert len(basic) == len(adaptive) == 1
    assert 9.901 <= adaptive[0]["t"] < basic[0]["t"]  # type: ignore[operator]


def test_human_summary(collision_csv: tuple[Path, float],
                       capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = collision_csv
    assert main(["replay", str(path), "--adapt-at", "0"]) == 0
    out = capsys.readouterr().out
    assert "collision at t =" in out
    assert "1 collision event(s)" in out


def test_shipped_example_replays_with_one_collision(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(EXAMPLE), "--json"]) == 0
    out = json_lines(capsys)
    assert out[-1]["collisions"] == 1


def test_rearm_merges_trips_into_events(
    collision_csv: tuple[Path, float], capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = collision_csv
    main(["replay", str(path), "--json", "--rearm", "0", "--adapt-at", "0"])
    every_trip = json_lines(capsys)[-1]["collisions"]
    assert isinstance(every_trip, int) and every_trip > 1  # a collision trips many samples


@pytest.mark.parametrize("cell", ["nan", "", "inf", "-inf", "NaN"])
def test_missing_cells_reject_the_sample_not_the_file(
    tmp_path: Path, cell: str, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = [[f"{k * 0.01:.2f}", "1.0", "1.0"] for k in range(50)]
    rows[10][1] = cell
    rows[20][2] = cell
    path = write_csv(tmp_path / "x.csv", ["t", "i_1", "idm_1"], rows)
    assert main(["replay", str(path), "--json"]) == 0
    summary = json_lines(capsys)[-1]
    counts = {k: summary[k] for k in ("event", "samples", "duration_s", "collisions",
                                      "rejected_samples", "warnings")}
    assert counts == {"event": "summary", "samples": 50, "duration_s": pytest.approx(0.49),
                      "collisions": 0, "rejected_samples": 2, "warnings": []}


def _error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_non_numeric_cell_names_file_row_and_column(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = [["0.00", "1", "1"], ["0.01", "1", "1"], ["0.02", "abc", "1"]]
    path = write_csv(tmp_path / "bad.csv", ["t", "i_1", "idm_1"], rows)
    msg = _error(capsys, ["replay", str(path)])
    assert str(path) in msg and "row 4" in msg and "'i_1'" in msg and "'abc'" in msg


def test_missing_column(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_csv(tmp_path / "x.csv", ["t", "i_1", "idm_1"], [["0", "1", "1"]])
    msg = _error(capsys, ["replay", str(path), "--measured", "cur_1"])
    assert str(path) in msg and "'cur_1' not found" in msg


def test_missing_time_column(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_csv(tmp_path / "x.csv", ["time", "i_1", "idm_1"], [["0", "1", "1"]])
    msg = _error(capsys, ["replay", str(path)])
    assert "time column 't' not found" in msg


def test_mismatched_counts(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_csv(tmp_path / "x.csv", ["t", "a", "b", "c"], [["0", "1", "1", "1"]])
    msg = _error(capsys, ["replay", str(path), "--measured", "a,b", "--feedforward", "c"])
    assert "2 measured columns but 1 feedforward columns" in msg


def test_mismatched_scale_count(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_csv(tmp_path / "x.csv", ["t", "i_1", "i_2", "idm_1", "idm_2"],
                     [["0", "1", "1", "1", "1"]])
    msg = _error(capsys, ["replay", str(path), "--measured-scale", "1,2,3"])
    assert "3 values for 2 joints" in msg


def test_time_not_increasing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = [["0.00", "1", "1"], ["0.01", "1", "1"], ["0.01", "1", "1"]]
    path = write_csv(tmp_path / "x.csv", ["t", "i_1", "idm_1"], rows)
    msg = _error(capsys, ["replay", str(path)])
    assert "row 4" in msg and "column 't'" in msg and "does not increase" in msg


def test_unknown_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    msg = _error(capsys, ["replay", str(tmp_path / "nope.csv")])
    assert "cannot open" in msg


def test_usage_error_exit_code(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay"]) == 2
    assert main(["replay", "x.csv", "--learning-time", "-1"]) == 2


def test_scales_turn_columns_into_amperes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The measured column is in mA with the opposite sign convention; the model is in A."""
    rows = []
    for k in range(3000):
        t = k * 0.001
        current_a = 1.0 + (2.0 if t >= 1.5 else 0.0)  # a 2 A contact step at 1.5 s
        rows.append([f"{t:.3f}", f"{-1000.0 * current_a:.1f}", "1.0"])
    path = write_csv(tmp_path / "mA.csv", ["t", "cur_mA", "ff_A"], rows)
    argv = ["replay", str(path), "--measured", "cur_mA", "--model", "ff_A", "--json"]
    main([*argv, "--measured-scale", "-0.001"])
    events = [o for o in json_lines(capsys) if o["event"] == "collision"]
    assert len(events) == 1
    assert events[0]["t"] >= 1.5  # type: ignore[operator]
    residue = events[0]["residue"][0]  # type: ignore[index]
    assert 0.0 < residue <= 2.0  # amperes, signed like the contact current
    main([*argv])  # no scale: the mA column is read as amperes
    unscaled = [o for o in json_lines(capsys) if o["event"] == "collision"]
    assert abs(unscaled[0]["residue"][0]) > 100.0  # type: ignore[index]


def test_state_file_round_trip(
    collision_csv: tuple[Path, float], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = collision_csv
    state = tmp_path / "state.json"
    assert main(["replay", str(path), "--adapt-at", "0", "--state", str(state), "--json"]) == 0
    capsys.readouterr()
    saved = json.loads(state.read_text())
    assert saved["bias_generation"] == 1
    assert all(j["learned"] for j in saved["joints"])
    learned = [j["coll_bias"] for j in saved["joints"]]
    assert all(math.isfinite(b) and b < 1.0 for b in learned)
    # A second replay starts from the learned sensitivity without a new request.
    assert main(["replay", str(path), "--state", str(state), "--json"]) == 0
    again = json.loads(state.read_text())
    assert again["bias_generation"] == 1
    assert np.allclose([j["coll0"] for j in again["joints"]],
                       [j["coll0"] for j in saved["joints"]])


def test_corrupt_state_file_is_an_input_error(
    collision_csv: tuple[Path, float], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = collision_csv
    state = tmp_path / "state.json"
    state.write_text("{not json")
    msg = _error(capsys, ["replay", str(path), "--state", str(state)])
    assert "not a valid state file" in msg


def test_unknown_yaml_key_names_file_line_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = (REPO / "configs" / "ns12.yaml").read_text()
    assert "\ndetector:\n" in config
    bad = config.replace("\ndetector:\n", "\ndetector:\n  bogus_gain: 3\n", 1)
    path = tmp_path / "robot.yaml"
    path.write_text(bad)
    (tmp_path / "vcs_edge.dbc").write_text((REPO / "configs" / "vcs_edge.dbc").read_text())
    line = bad.splitlines().index("  bogus_gain: 3") + 1
    msg = _error(capsys, ["replay", str(EXAMPLE), "--config", str(path)])
    assert f"{path}:{line}:" in msg and "detector.bogus_gain" in msg


@pytest.mark.parametrize(
    ("cell", "column", "words"),
    [("nan", 0, "the time is missing"), ("abc", 1, "'abc' is not a number"),
     ("0.05", 0, "does not increase")],
)
def test_the_rows_before_a_bad_one_are_replayed_and_the_error_names_its_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, cell: str, column: int, words: str
) -> None:
    """Chunks of 7 rows (numpy's fast path, and row by row where numpy refuses a chunk): the
    samples before the bad row reach the detector, then the error names the bad row's line."""
    from vcs_edge.detector import Detector
    from vcs_edge.errors import InputError
    from vcs_edge.replay import tabular

    monkeypatch.setattr(tabular, "CHUNK_ROWS", 7)
    rows = [[f"{k * 0.01:.2f}", "1.0", "1.0"] for k in range(40)]
    rows[17][column] = cell  # line 19: the header is line 1
    path = write_csv(tmp_path / "x.csv", ["t", "i_1", "idm_1"], rows)
    header, handle = tabular.open_table(str(path))
    layout = tabular.resolve(tabular.Columns(), header, str(path))
    seen: list[float] = []
    with pytest.raises(InputError) as info:
        tabular.replay_table(str(path), Detector(1), layout,
                             tabular.iter_chunks(str(path), layout, handle),
                             on_decision=lambda d: seen.append(d.t))
    assert words in str(info.value) and info.value.row == 19
    assert seen == [k * 0.01 for k in range(17)]
