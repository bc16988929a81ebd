"""End to end: `vcs-edge simulate` then `vcs-edge replay --json` on the same file.

The collision scenario must be reported after the recorded first contact; the same scenario
without the box, same seed, must report none. Skips while vcs_edge.cli.replay does not exist.
"""

from __future__ import annotations

import csv
import io
import json
from contextlib import redirect_stdout
from pathlib import Path

import pytest

pytest.importorskip("vcs_edge.cli.replay")

from vcs_edge.cli import main


def _replay(path: Path) -> list[dict]:
    buffer = io.StringIO()
    with redirect_stdout(buffer):
        code = main(["replay", str(path), "--json"])
    assert code == 0
    return [json.loads(line) for line in buffer.getvalue().splitlines() if line.strip()]


def _first_contact(path: Path) -> float:
    with path.open() as f:
        return next(float(r["t"]) for r in csv.DictReader(f) if r["contact"] == "1")


def test_replay_reports_the_simulated_collision_after_first_contact(tmp_path: Path) -> None:
    hit = tmp_path / "run.csv"
    free = tmp_path / "free.csv"
    assert (
        main(["simulate", "--scenario", "paper-left-right-eos", "--seed", "1", "--out", str(hit)])
        == 0
    )
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "paper-left-right-eos",
                "--seed",
                "1",
                "--no-collision",
                "--out",
                str(free),
            ]
        )
        == 0
    )

    events = _replay(hit)
    collisions = [e for e in events if e.get("event") == "collision"]
    summary = [e for e in events if e.get("event") == "summary"]
    assert collisions and summary and summary[-1]["collisions"] >= 1
    contact = _first_contact(hit)
    assert contact <= collisions[0]["t"] <= contact + 0.5
    assert collisions[0]["joints"]

    events = _replay(free)
    assert not [e for e in events if e.get("event") == "collision"]
    assert [e for e in events if e.get("event") == "summary"][-1]["collisions"] == 0
