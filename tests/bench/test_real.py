"""bench.real on small generated logs: score.py's rule, the constant baseline, the protocol
through the package's replay (equal to the ``vcs-edge replay`` CLI), the missing-data path."""

from __future__ import annotations

import json
import statistics
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench import real
from bench.baselines import constant
from bench.real import Labels, score
from vcs_edge.cli import main as cli_main
from vcs_edge.detector import DEFAULT, Detector
from vcs_edge.synthetic import make_run

# -- score.py's rule ------------------------------------------------------------------------------

LAB = Labels(onsets=(0.2, 2.0, 5.0), ends=(0.6, 2.5, 5.4))


def test_an_event_at_the_onset_is_caught_with_zero_delay() -> None:
    s = score([2.0], LAB)
    assert (s["caught"], s["scorable"], s["false_stops"], s["delays"]) == (1, 2, 0, [0.0])


def test_the_window_reaches_to_end_plus_0_1_s_inclusive() -> None:
    edge = 2.5 + 0.1  # score.py compares with end + 0.1 computed the same way
    assert score([edge], LAB)["caught"] == 1
    late = score([np.nextafter(edge, 10.0)], LAB)
    assert (late["caught"], late["false_stops"]) == (0, 1)


def test_an_event_just_before_the_onset_is_a_false_stop() -> None:
    s = score([np.nextafter(2.0, 0.0)], LAB)
    assert (s["caught"], s["false_stops"], s["missed_windows"]) == (0, 1, [1, 2])


def test_a_window_before_1_s_is_not_scored_and_its_event_is_no_false_stop() -> None:
    s = score([0.3], LAB)
    assert (s["caught"], s["scorable"], s["false_stops"]) == (0, 2, 0)
    assert score([0.3], LAB, ignore_before=0.0)["scorable"] == 3


def test_the_first_event_of_a_window_gives_its_delay_later_ones_are_not_false_stops() -> None:
    s = score([2.05, 2.3, 5.1], LAB)
    assert s["caught"] == 2 and s["false_stops"] == 0
    assert s["delays"] == [0.05, 0.1] and s["median_delay_s"] == 0.075


def test_overlapping_windows_the_first_matching_one_takes_the_event() -> None:
    lab = Labels(onsets=(2.0, 2.55), ends=(2.5, 3.0))
    s = score([2.58], lab)  # within window 0's end + 0.1 and window 1: window 0 takes it
    assert s["caught"] == 1 and s["missed_windows"] == [1]


def test_every_event_of_the_learning_run_is_a_false_stop() -> None:
    s = score([0.7, 3.0, 30.0], Labels())
    assert (s["caught"], s["scorable"], s["false_stops"], s["median_delay_s"]) == (0, 0, 3, None)


def test_folds_split_windows_by_onset_and_false_stops_by_time() -> None:
    lab = Labels(onsets=(10.0, 20.4, 30.0), ends=(10.5, 20.45, 30.5))
    folds = real.score_folds([10.1, 20.5, 25.0, 30.2], lab, split=20.5)
    # 20.5 lies within 20.45 + 0.1: it catches the window of fold A although it is in fold B
    assert (folds["A"]["caught"], folds["A"]["scorable"], folds["A"]["false_stops"]) == (2, 2, 0)
    assert (folds["B"]["caught"], folds["B"]["scorable"], folds["B"]["false_stops"]) == (1, 1, 1)
    assert folds["B"]["false_stop_times"] == [25.0]


# -- the constant baseline ------------------------------------------------------------------------


def test_constant_threshold_is_the_largest_filtered_residue_of_the_free_run() -> None:
    run = make_run(rate_hz=100.0, seed=4, duration_s=8.0, n_joints=3)
    thr = real.constant_threshold(run.t, run.measured, run.feedforward, DEFAULT)
    r = np.abs(Detector(3).run_batch(run.t, run.measured, run.feedforward).residue)
    np.testing.assert_array_equal(thr, r[run.t >= DEFAULT.warmup_s].max(axis=0))
    free = real.constant_run(run.t, run.measured, run.feedforward, thr, DEFAULT)
    assert free.events == []  # a trip is |R| > threshold: the free run never trips


def test_constant_events_follow_replays_rearm_rule() -> None:
    t = np.arange(0.0, 6.0, 0.01)
    model = np.zeros((len(t), 1))
    measured = model.copy()
    for t0 in (2.0, 2.3, 3.5):  # 2.3 is within 0.5 s of 2.0's trips: the same event
        measured[(t >= t0) & (t < t0 + 0.1)] = 2.0
    run = real.constant_run(t, measured, model, np.array([0.5]), DEFAULT)
    trips = t[np.abs(constant.filtered_residue(t, measured, model))[:, 0] > 0.5]
    assert 2.0 <= trips[0] < 2.1 and trips[-1] > 3.5 and np.any((trips > 2.3) & (trips < 2.5))
    assert [e.t for e in run.events] == [trips[0], trips[trips >= 3.5][0]]
    assert run.events[0].joints == (1,)


# -- the protocol equals `vcs-edge replay` + score.py ---------------------------------------------


def _write_log(path: Path, t: np.ndarray, measured: np.ndarray, model: np.ndarray,
               windows: list[tuple[float, float]]) -> None:
    n = measured.shape[1]
    inside = np.zeros(len(t), dtype=int)
    for on, end in windows:
        inside[(t >= on) & (t <= end)] = 1
    cols = [t[:, None], measured, model, inside[:, None]]
    header = ["t", *(f"i_{k + 1}" for k in range(n)), *(f"idm_{k + 1}" for k in range(n)),
              "collision"]
    np.savetxt(path, np.hstack(cols), delimiter=",", header=",".join(header), comments="",
               fmt="%.6g")
    path.with_name(path.name.removesuffix(".csv") + ".labels.json").write_text(json.dumps(
        {"onsets": [w[0] for w in windows], "ends": [w[1] for w in windows]}))


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A free log with a glitch after its learning, and a log with one labelled collision, a
    glitch outside any window and a window before 1 s (2 joints, 100 Hz)."""
    d = tmp_path_factory.mktemp("real")
    free = make_run(rate_hz=100.0, seed=11, duration_s=12.0, n_joints=2)
    i = free.measured.copy()
    i[(free.t >= 10.0) & (free.t < 10.1), 0] += 2.5
    _write_log(d / "free.csv", free.t, i, free.feedforward, [])
    coll = make_run(rate_hz=100.0, seed=12, duration_s=20.0, n_joints=2,
                    collisions=(("steady", 1, 2.0),))
    c = coll.collisions[0]
    i = coll.measured.copy()
    i[(coll.t >= 8.0) & (coll.t < 8.1), 0] += 2.5
    _write_log(d / "coll.csv", coll.t, i, coll.feedforward,
               [(0.2, 0.5), (c.t0, c.t0 + c.ramp_s + c.hold_s)])
    return d


def _score_py(lines: str, labels: dict[str, Any], ignore_before: float = 1.0) -> dict[str, Any]:
    """score.py of the data set, restated (it is not in the repository)."""
    onsets, ends = labels["onsets"], labels["ends"]
    times = [float(json.loads(ln)["t"]) for ln in lines.splitlines()
             if ln.strip() and json.loads(ln).get("event") == "collision"]
    first: dict[int, float] = {}
    false_stops = 0
    for t in times:
        hit = next((k for k, (on, end) in enumerate(zip(onsets, ends, strict=True))
                    if on <= t <= end + 0.1), None)
        if hit is None:
            false_stops += 1
        else:
            first.setdefault(hit, t - onsets[hit])
    scorable = [k for k, on in enumerate(onsets) if on >= ignore_before]
    delays = [first[k] for k in scorable if k in first]
    return {"caught": len(delays), "scorable": len(scorable), "false_stops": false_stops,
            "median_delay_s": round(statistics.median(delays), 4) if delays else None,
            "delays": [round(d, 4) for d in delays]}


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    capsys.readouterr()
    assert cli_main(["replay", *argv, "--json"]) == 0
    return capsys.readouterr().out


def test_adaptive_result_equals_the_replay_cli_and_score_py(
        logs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    state = str(tmp_path / "st.json")
    learn = _cli(capsys, str(logs / "free.csv"), "--adapt-at", "0.5", "--learning-time", "6",
                 "--state", state)
    c4 = _cli(capsys, str(logs / "coll.csv"), "--state", state)
    want_free = _score_py(learn, {"onsets": [], "ends": []})
    want = _score_py(c4, json.loads((logs / "coll.labels.json").read_text()))

    inputs = real._inputs(real.build_parser().parse_args(["--data", str(logs), "--free",
                          str(logs / "free.csv"), "--collision", str(logs / "coll.csv")]))
    assert inputs is not None
    got, runs = real.evaluate(inputs, DEFAULT, learning_time=6.0, methods=("adaptive",),
                              keep_trace=False)
    keys = ("caught", "scorable", "false_stops", "median_delay_s", "delays")
    assert {k: got["adaptive"]["free"][k] for k in keys} == want_free
    assert {k: got["adaptive"]["collision"][k] for k in keys} == want
    # the same events, not only the same score
    cli_times = [json.loads(ln)["t"] for ln in c4.splitlines() if '"collision"' in ln]
    assert runs["adaptive"]["collision"].times == cli_times
    # the log is not trivial: a catch, a false stop in each run, an unscored window
    assert want["caught"] == 1 and want["scorable"] == 1 and want["false_stops"] >= 1
    assert want_free["false_stops"] >= 1


def test_main_writes_json_table_and_figures(logs: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.json"
    figs = tmp_path / "figs"
    argv = ["--free", str(logs / "free.csv"), "--collision", str(logs / "coll.csv"),
            "--learning-time", "6", "--set", "coll_bias0_a=0.8", "--json", str(out),
            "--fig-dir", str(figs)]
    assert real.main(argv) == 0
    text = capsys.readouterr().out
    assert "| adaptive |" in text and "| constant |" in text and "| basic |" in text
    doc = json.loads(out.read_text())
    assert doc["params"]["coll_bias0_a"] == 0.8
    assert set(doc["methods"]) == {"basic", "adaptive", "constant"}
    assert (figs / "summary.png").exists() and (figs / "overview-adaptive.png").exists()
    n_events = sum(len(v) for m in doc["methods"].values() for v in m["events"].values())
    assert len(list(figs.glob("*.png"))) == n_events + 3 + 1
    events = [e for m in doc["methods"].values() for v in m["events"].values() for e in v]
    assert events and all(set(e) == {"t", "joints"} for e in events)  # no sample values


def test_quick_runs_adaptive_and_constant_only(logs: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "q.json"
    assert real.main(["--quick", "--free", str(logs / "free.csv"), "--collision",
                      str(logs / "coll.csv"), "--json", str(out),
                      "--fig-dir", str(tmp_path / "figs")]) == 0
    assert set(json.loads(out.read_text())["methods"]) == {"adaptive", "constant"}
    assert not (tmp_path / "figs").exists()


# -- no data: one line, exit 0 --------------------------------------------------------------------


@pytest.mark.parametrize("extra", [[], ["--quick"]])
def test_missing_data_prints_one_line_and_exits_0(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str]) -> None:
    assert real.main(["--data", str(tmp_path / "absent"), *extra]) == 0
    out = capsys.readouterr()
    lines = out.out.strip().splitlines()
    assert len(lines) == 1 and "no data" in lines[0] and out.err == ""


def test_a_bad_set_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert real.main(["--data", str(tmp_path), "--set", "no_such_key=1"]) == 2
    assert "no_such_key" in capsys.readouterr().err
