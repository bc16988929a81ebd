"""What learning did, visible: ``vcs-edge state show`` and the per-joint rule of which value the
detector applies (learned Coll_bias, the guard's committed Coll_ident, or the floor)."""

from __future__ import annotations

import json
from pathlib import Path

from vcs_edge.cli import main
from vcs_edge.detector import DEFAULT, DetectorState, JointSensitivity
from vcs_edge.learning import BiasSource, joint_learning


def _state(*joints: tuple[float, float, bool]) -> DetectorState:
    return DetectorState(
        tuple(JointSensitivity(b, b, b, ident, 1.0, True, learned) for b, ident, learned in joints),
        1,
    )


def test_which_value_decides_per_joint():
    floor = DEFAULT.per_joint(1)[1][0]
    state = _state((floor + 0.2, 0.01, True), (0.01, floor + 0.1, True), (0.01, 0.02, True),
                   (1.0, 0.0, False))
    got = joint_learning(state, DEFAULT)
    assert [j.decided_by for j in got] == [
        BiasSource.LEARNED, BiasSource.GUARD, BiasSource.FLOOR, BiasSource.COLL_BIAS0
    ]
    assert [j.applied for j in got] == [floor + 0.2, floor + 0.1, floor, 1.0]
    # with a decision, its applied value is taken as is and only compared
    got = joint_learning(state, DEFAULT, applied=[floor + 0.2, floor + 0.1, floor, 1.0])
    assert got[2].decided_by is BiasSource.FLOOR and got[2].coll_bias == 0.01


def test_state_show_prints_learned_applied_and_the_decider(tmp_path: Path, capsys):
    path = tmp_path / "profile-0.json"
    state = _state((0.3, 0.05, True), (0.01, 0.02, True))
    path.write_text(json.dumps({"format": 1, "profile": 0, "state": state.as_dict()}))
    assert main(["state", "show", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["profile"] == 0 and doc["bias_generation"] == 1
    assert [j["decided_by"] for j in doc["joints"]] == ["learned", "floor"]
    assert doc["joints"][1]["coll_bias"] == 0.01 and doc["joints"][1]["applied"] == 0.15
    assert main(["state", "show", str(path)]) == 0
    out = capsys.readouterr().out
    assert "floor coll_bias_floor_a = 0.15 A" in out and "learned Coll_bias" in out


def test_state_show_bad_files_exit_2_with_one_line(tmp_path: Path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["state", "show", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"vcs-edge state: error: {bad}: not a JSON state file")
    assert len(err.splitlines()) == 1
    assert main(["state", "show", str(tmp_path / "none.json")]) == 2
