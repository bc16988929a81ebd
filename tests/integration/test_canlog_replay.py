"""CAN-log replay runs the daemon's decode -> pair -> detect path on recorded frames."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from vcs_edge.config import load_config
from vcs_edge.errors import InputError
from vcs_edge.frames import Command, CommandCode
from vcs_edge.replay.canlog import iter_can_log, replay_can_log

from .conftest import write_config


def _record(
    path: Path, config, *, writer: type, collide_at: float = 1.5, step_at: float | None = None
) -> None:
    """2.5 s at 1 kHz; ``step_at``: the recording PC's clock steps back 10 s there."""
    codec = config.codec()
    protocol = config.protocol_frames()
    w = writer(str(path))
    t0 = 1_700_000_000.0
    for k in range(2500):
        t = t0 + k * 0.001
        if step_at is not None and k * 0.001 >= step_at:
            t -= 10.0
        meas = [0.5] * 6
        if collide_at <= k * 0.001 < collide_at + 0.2:
            meas[3] = 4.0
        armed = k >= 100  # 0.1 s unarmed first
        for m in codec.encode_cycle(meas, [0.5] * 6, counter=k, armed=armed, t=t):
            w.on_message_received(m)
        if k == 50:  # a command frame and a status frame in the log
            msg = protocol.encode_command(Command(CommandCode.MUTE, 0, 1))
            msg.timestamp = t
            w.on_message_received(msg)
    w.stop()


@pytest.mark.parametrize(
    ("suffix", "writer", "fmt"),
    [
        (".log", can.CanutilsLogWriter, None),
        (".asc", can.ASCWriter, None),
        (".csv", can.CSVWriter, "csv"),
    ],
)
def test_replay_finds_the_collision(tmp_path, suffix, writer, fmt):
    config = load_config(write_config(tmp_path))
    log = tmp_path / f"run{suffix}"
    _record(log, config, writer=writer)
    out: list[dict] = []
    summary_obj = replay_can_log(log, config, fmt=fmt, on_event=lambda e: out.append(e.as_json()))
    collisions = [e for e in out if e["event"] == "collision"]
    assert len(collisions) == 1 and collisions[0]["joints"] == [4]
    summary = summary_obj.as_json()
    assert summary["event"] == "summary"
    assert summary["samples"] == 2400 and summary["unarmed_samples"] == 100
    assert summary["collisions"] == 1 and summary["rejected_samples"] == 0
    assert len(collisions[0]["residue"]) == 6 and len(collisions[0]["threshold"]) == 6


def test_replay_matches_the_daemon_pipeline(tmp_path):
    config = load_config(write_config(tmp_path))
    log = tmp_path / "run.log"
    _record(log, config, writer=can.CanutilsLogWriter)
    steps = list(iter_can_log(log, config))
    assert sum(s.armed_edge for s in steps) == 1  # one arming, one detector restart
    assert steps[99].decision is None and steps[100].decision is not None


def test_replay_errors_name_the_file(tmp_path):
    config = load_config(write_config(tmp_path))
    with pytest.raises(InputError, match="unknown CAN log suffix"):
        replay_can_log(tmp_path / "x.txt", config)
    with pytest.raises(InputError, match="file not found"):
        replay_can_log(tmp_path / "x.log", config)


def test_a_log_whose_clock_stepped_back_replays_and_says_so(tmp_path):
    """An NTP step in the recording: the collision after it is found where a clean log has
    it, no sample is rejected, and the summary warns (the daemon's rules, without a receive
    clock)."""
    config = load_config(write_config(tmp_path))
    # python-can's CSV keeps the stamps as they were (its candump writer clamps a backward
    # stamp to the first one: a log of frozen stamps)
    clean, stepped = tmp_path / "clean.csv", tmp_path / "stepped.csv"
    _record(clean, config, writer=can.CSVWriter)
    _record(stepped, config, writer=can.CSVWriter, step_at=1.0)
    events: dict[str, list] = {"clean": [], "stepped": []}
    a = replay_can_log(clean, config, fmt="csv", on_event=events["clean"].append)
    b = replay_can_log(stepped, config, fmt="csv", on_event=events["stepped"].append)
    assert a.time_anomalies == 0 and a.warnings == ()
    assert b.time_anomalies == 1 and b.rejected_samples == 0
    assert [w.kind.value for w in b.warnings] == ["time_overruled"]
    assert "backward=1" in b.warnings[0].message
    (ea,), (eb,) = events["clean"], events["stepped"]
    assert eb.joints == ea.joints == (4,)
    assert eb.t == pytest.approx(ea.t - 10.0, abs=1e-6)  # the stamp as recorded
