"""The daemon's state files cannot desensitise the monitor or crash its start (issue 15, 3).

Each bad file of the issue is written by hand; the store must move it aside as ``*.corrupt``
and start that profile from Coll_bias0, without raising. A good file still loads."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import pytest

from vcs_edge.daemon.store import MAX_FILE_BYTES, StateStore
from vcs_edge.detector import DEFAULT, Detector, DetectorState

HASH = "0123456789abcdef"
N = 6
LIMIT = 10.0


def store(tmp_path: Path) -> StateStore:
    return StateStore(tmp_path, HASH, N, coll_bias_max_a=LIMIT)


def good_doc() -> dict[str, Any]:
    state = Detector(N, DEFAULT).export_state()
    return {
        "format": 1,
        "version": "0.1.0",
        "config_hash": HASH,
        "n_joints": N,
        "profile": 0,
        "saved_at": 1.0,
        "state": state.as_dict(),
    }


def load_text(tmp_path: Path, text: str) -> Any:
    (tmp_path / "profile-0.json").write_text(text)
    return store(tmp_path).load(1)


def assert_rejected(tmp_path: Path, report: Any) -> None:
    assert 0 not in report.states  # the profile starts from Coll_bias0
    assert [p.name for p in report.corrupt] == ["profile-0.json.corrupt"]
    assert not (tmp_path / "profile-0.json").exists()


def test_a_good_file_loads(tmp_path: Path) -> None:
    report = load_text(tmp_path, json.dumps(good_doc()))
    assert report.corrupt == [] and report.errors == []
    assert report.states[0] == DetectorState.from_dict(good_doc()["state"])


def test_save_then_load_round_trips(tmp_path: Path) -> None:
    s = store(tmp_path)
    state = Detector(N, DEFAULT).export_state()
    assert s.save(0, state, 1.0)
    assert s.load(1).states[0] == state


def _joint0(doc: dict[str, Any]) -> dict[str, Any]:
    joint: dict[str, Any] = doc["state"]["joints"][0]
    return joint


@pytest.mark.parametrize(
    "field, value",
    [
        ("coll_bias", 1000.0),  # the issue's: a 30 A collision would give no stop
        ("coll_bias", 1e300),
        ("coll0", 11.0),
        ("target", LIMIT * 1.001),
        ("coll_ident", 50),
    ],
)
def test_a_bias_above_the_bound_is_rejected(tmp_path: Path, field: str, value: float) -> None:
    doc = good_doc()
    _joint0(doc)[field] = value
    assert_rejected(tmp_path, load_text(tmp_path, json.dumps(doc)))


def test_a_bias_at_the_bound_loads(tmp_path: Path) -> None:
    doc = good_doc()
    _joint0(doc)["coll_bias"] = LIMIT
    assert 0 in load_text(tmp_path, json.dumps(doc)).states


def test_the_change_test_block_is_bounded_too(tmp_path: Path) -> None:
    doc = good_doc()
    doc["state"]["change"] = [dict(j) for j in doc["state"]["joints"]]
    assert 0 in load_text(tmp_path, json.dumps(doc)).states
    doc["state"]["change"][5]["coll_bias"] = 200.0
    assert_rejected(tmp_path, load_text(tmp_path, json.dumps(doc)))


@pytest.mark.parametrize(
    "edit",
    [
        pytest.param(lambda d: _joint0(d).update(adapting="false"), id="adapting-string"),
        pytest.param(lambda d: _joint0(d).update(learned=1), id="learned-number"),
        pytest.param(lambda d: _joint0(d).update(coll_bias=True), id="bias-bool"),
        pytest.param(lambda d: _joint0(d).update(coll_bias="0.5"), id="bias-string"),
        pytest.param(lambda d: d["state"].update(bias_generation=2.0), id="generation-float"),
        pytest.param(lambda d: d["state"].update(bias_generation=2**31), id="generation-huge"),
        pytest.param(lambda d: d["state"].update(bias_generation=True), id="generation-bool"),
        pytest.param(lambda d: d["state"].update(learning_interrupted="no"), id="flag-string"),
        pytest.param(lambda d: d.update(format=True), id="format-bool"),
        pytest.param(lambda d: d.update(profile=False), id="profile-bool"),
        pytest.param(lambda d: d.update(n_joints=5), id="n-joints"),
        pytest.param(lambda d: d["state"].update(joints="all"), id="joints-string"),
        pytest.param(lambda d: d["state"]["joints"].pop(), id="joints-short"),
        pytest.param(
            lambda d: d["state"].update(change=[dict(j) for j in d["state"]["joints"][:5]]),
            id="change-short",
        ),
        pytest.param(lambda d: d.update(state=[]), id="state-list"),
    ],
)
def test_no_coercion(tmp_path: Path, edit: Any) -> None:
    doc = good_doc()
    edit(doc)
    assert_rejected(tmp_path, load_text(tmp_path, json.dumps(doc)))


def test_a_generation_beyond_float_range_does_not_crash_the_start(tmp_path: Path) -> None:
    text = json.dumps(good_doc()).replace('"bias_generation": 0', '"bias_generation": 1e400')
    assert "1e400" in text  # json reads it as inf: int(inf) raised OverflowError before
    assert_rejected(tmp_path, load_text(tmp_path, text))


def test_a_huge_integer_bias_does_not_crash_the_start(tmp_path: Path) -> None:
    doc = good_doc()
    _joint0(doc)["coll_bias"] = 10**400  # float() of it overflows
    assert_rejected(tmp_path, load_text(tmp_path, json.dumps(doc)))


def test_json_nested_100k_deep_does_not_crash_the_start(tmp_path: Path) -> None:
    assert_rejected(tmp_path, load_text(tmp_path, "[" * 100_000 + "]" * 100_000))


def test_a_file_larger_than_the_limit_is_not_read(tmp_path: Path) -> None:
    doc = good_doc()
    doc["padding"] = " " * MAX_FILE_BYTES
    assert_rejected(tmp_path, load_text(tmp_path, json.dumps(doc)))


@pytest.mark.parametrize("active", ["true", "1.0", '"1"', "-1", "8", "1e400", "[" * 50_000])
def test_a_bad_active_profile_falls_back_to_profile_0(tmp_path: Path, active: str) -> None:
    (tmp_path / "daemon.json").write_text('{"format": 1, "active_profile": ' + active + "}")
    report = store(tmp_path).load(8)
    assert report.active_profile == 0
    assert [p.name for p in report.corrupt] == ["daemon.json.corrupt"]


def test_an_active_profile_in_range_is_kept(tmp_path: Path) -> None:
    (tmp_path / "daemon.json").write_text('{"format": 1, "active_profile": 3}')
    assert store(tmp_path).load(8).active_profile == 3


def test_saving_a_bias_above_the_bound_says_the_next_start_rejects_it(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    doc = good_doc()
    _joint0(doc)["coll_bias"] = 12.5
    state = DetectorState.from_dict(doc["state"])
    s = store(tmp_path)
    with caplog.at_level(logging.ERROR, logger="vcs_edge.daemon.store"):
        assert s.save(0, state, 1.0)
    assert "joint 1 coll_bias = 12.5 A" in caplog.text and "reject" in caplog.text
    assert_rejected(tmp_path, s.load(1))
