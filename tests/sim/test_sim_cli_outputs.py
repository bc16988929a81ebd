"""``vcs-edge simulate`` outputs: the bridge's CAN frames as a log (``--format candump`` and the
other python-can formats), atomic files, Ctrl-C, no CSV flood on a terminal."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import can
import pytest

pytest.importorskip("mujoco")

from vcs_edge.cli import main
from vcs_edge.cli.demo import packaged_config
from vcs_edge.config import load_config
from vcs_edge.replay.canlog import iter_can_log


def test_candump_log_holds_the_frames_the_bridge_sends(tmp_path: Path, capsys):
    log = tmp_path / "run.log"
    assert main(["simulate", "--duration", "0.2", "--format", "candump", "--out", str(log),
                 "--summary"]) == 0
    summary = json.loads(capsys.readouterr().err.strip().splitlines()[-1])
    assert summary["format"] == "candump" and summary["samples"] == 200
    lines = log.read_text().splitlines()
    assert len(lines) == summary["rows_or_frames"] == 4 * 200  # 4 frames per cycle (ns12)
    assert lines[0].startswith("(0.000000) vcan0 100#")
    with packaged_config() as path:
        steps = list(iter_can_log(log, load_config(path)))
    assert len(steps) == 200 and all(s.sample.armed for s in steps)
    assert steps[0].sample.cycle_start  # the first cycle-start marker is on the first sample
    assert [s.sample.t for s in steps[:3]] == [0.0, 0.001, 0.002]


@pytest.mark.parametrize(("fmt", "suffix", "reader"), [
    ("asc", ".asc", can.ASCReader), ("blf", ".blf", can.BLFReader), ("trc", ".trc", can.TRCReader),
    ("can-csv", ".csv", can.CSVReader),
])
def test_other_python_can_formats(tmp_path: Path, fmt, suffix, reader):
    out = tmp_path / f"run{suffix}"
    assert main(["simulate", "--duration", "0.05", "--format", fmt, "--out", str(out)]) == 0
    assert sum(1 for _ in reader(str(out))) == 4 * 50


def test_ctrl_c_leaves_no_partial_file_and_prints_the_partial_summary(tmp_path, monkeypatch,
                                                                      capsys):
    from vcs_edge.sim.simulation import Simulation

    original = Simulation.step
    calls = {"n": 0}

    def step(self):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 100:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(Simulation, "step", step)
    out = tmp_path / "run.csv"
    out.write_text("old\n")
    assert main(["simulate", "--duration", "1", "--out", str(out), "--summary"]) == 130
    err = capsys.readouterr().err
    assert f"interrupted after 99 samples; {out} not written" in err
    assert json.loads(err.strip().splitlines()[-1])["interrupted"] is True
    assert out.read_text() == "old\n"  # the old file stays, no partial one under its name
    assert [p.name for p in tmp_path.iterdir()] == ["run.csv"]  # no temporary file left


def test_no_csv_flood_on_a_terminal(monkeypatch, capsys):
    monkeypatch.setattr(sys.stdout, "isatty", lambda: True)
    assert main(["simulate", "--duration", "0.01"]) == 2
    assert "give --out FILE" in capsys.readouterr().err
