"""The journal entry encoding (native protocol), the 'under the journal' choice, failure counting
and the recorder's hook. A real journald reads these entries in tests/integration/test_journal.py.
"""

from __future__ import annotations

import logging
import os
import struct
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vcs_edge.config import JournalMode
from vcs_edge.daemon.events import EventRecorder, IoWorker
from vcs_edge.daemon.journal import (
    MESSAGE_IDS,
    JournalEvents,
    encode,
    event_fields,
    under_journal,
    valid_field_name,
)


def decode(data: bytes) -> list[tuple[str, bytes]]:
    """The native protocol as journald parses it (systemd.io/JOURNAL_NATIVE_PROTOCOL)."""
    out = []
    i = 0
    while i < len(data):
        nl = data.index(b"\n", i)
        line = data[i:nl]
        if b"=" in line:
            name, _, value = line.partition(b"=")
            i = nl + 1
        else:
            name = line
            (size,) = struct.unpack("<Q", data[nl + 1 : nl + 9])
            value = data[nl + 9 : nl + 9 + size]
            assert data[nl + 9 + size : nl + 10 + size] == b"\n"
            i = nl + 10 + size
        out.append((name.decode(), value))
    return out


names = st.from_regex(r"\A[A-Z][A-Z0-9_]{0,63}\Z")


@given(st.lists(st.tuples(names, st.binary(max_size=200))))
def test_encode_round_trips(fields: list[tuple[str, bytes]]):
    assert decode(encode(fields)) == fields


@given(st.lists(st.tuples(names, st.text(max_size=50))))
def test_text_values_are_utf8(fields: list[tuple[str, str]]):
    assert decode(encode(fields)) == [(n, v.encode()) for n, v in fields]


def test_simple_and_binary_safe_forms():
    assert encode([("MESSAGE", "hi=there")]) == b"MESSAGE=hi=there\n"
    assert encode([("VCS_X", "a\nb")]) == b"VCS_X\n" + struct.pack("<Q", 3) + b"a\nb\n"


@pytest.mark.parametrize(
    "name",
    ["", "message", "_PID", "1ST", "VCS-X", "VCS X", "A=B", "É", "A" * 65, "VCS_\n"],
)
def test_invalid_field_names_are_refused(name: str):
    assert not valid_field_name(name)
    with pytest.raises(ValueError, match="invalid journal field name"):
        encode([(name, "x")])


def test_valid_field_names():
    assert all(valid_field_name(n) for n in ("MESSAGE", "A", "VCS_META_JSON", "X1_", "A" * 64))


def _stream(fd: int) -> str:
    st_ = os.fstat(fd)
    return f"{st_.st_dev}:{st_.st_ino}"


def test_under_journal_only_when_journal_stream_is_our_output():
    assert under_journal({"JOURNAL_STREAM": _stream(2)})
    assert under_journal({"JOURNAL_STREAM": _stream(1)})
    assert not under_journal({})
    assert not under_journal({"JOURNAL_STREAM": "0:0"})  # inherited from a parent, say
    assert not under_journal({"JOURNAL_STREAM": "junk"})


def test_the_switch_overrides_the_detection():
    stream = {"JOURNAL_STREAM": _stream(2)}
    assert JournalEvents.from_config("r", JournalMode.AUTO, stream).enabled
    assert not JournalEvents.from_config("r", JournalMode.OFF, stream).enabled
    assert JournalEvents.from_config("r", JournalMode.ON, {}).enabled
    assert not JournalEvents.from_config("r", JournalMode.AUTO, {}).enabled


def test_disabled_sends_nothing(tmp_path: Path):
    hook = JournalEvents("r", enabled=False, address=str(tmp_path / "none"))
    hook(tmp_path / "e.npz", {"kind": "collision"})
    assert (hook.sent, hook.failed) == (0, 0)


def test_a_failing_send_is_counted_and_logged_at_most_once_a_minute(tmp_path: Path, caplog):
    hook = JournalEvents("r", enabled=True, address=str(tmp_path / "no-journald"))
    with caplog.at_level(logging.WARNING, logger="vcs_edge.daemon.journal"):
        for _ in range(3):
            hook(tmp_path / "e.npz", {"kind": "collision"})  # never raises
    assert (hook.sent, hook.failed) == (0, 3)
    assert len(caplog.records) == 1 and "e.npz not sent" in caplog.text


def test_fields_of_a_fault_and_of_a_collision():
    fault = dict(
        event_fields(
            Path("/ev/f.npz"),
            {
                "kind": "fault-input",
                "reason": "FAULT_INPUT",
                "detail": "no input",
                "joints": None,
                "stop_sent": False,
                "profile": 1,
            },
            "ns12",
        )
    )
    assert fault["PRIORITY"] == "3" and fault["MESSAGE_ID"] == MESSAGE_IDS["fault"]
    assert fault["MESSAGE"] == "ns12: fault-input (FAULT_INPUT: no input): event file /ev/f.npz"
    assert "VCS_JOINTS" not in fault and fault["VCS_STOP_SENT"] == "false"
    coll = dict(
        event_fields(
            Path("/ev/c.npz"),
            {"kind": "muted-collision", "joints": [2, 3], "stop_sent": False, "wall_time": 1.5},
            "ns12",
        )
    )
    assert coll["PRIORITY"] == "4" and coll["MESSAGE_ID"] == MESSAGE_IDS["muted-collision"]
    assert coll["MESSAGE"] == "ns12: muted-collision on joints 2,3: event file /ev/c.npz"
    assert coll["VCS_JOINTS"] == "2,3" and coll["VCS_WALL_TIME"] == "1.5"


def _recorder(
    tmp_path: Path, hook: Any, *, threaded: bool = False, robot: str = "r"
) -> tuple[EventRecorder, IoWorker]:
    worker = IoWorker(threaded=threaded)
    rec = EventRecorder(
        tmp_path / "ev",
        n_joints=2,
        pre_s=0.1,
        post_s=0.0,
        max_mb=1,
        base_meta={"robot": robot},
        worker=worker,
        on_written=hook,
    )
    return rec, worker


def test_the_hook_gets_the_written_file_and_its_meta(tmp_path: Path):
    got: list[tuple[bool, dict[str, Any]]] = []
    rec, _ = _recorder(tmp_path, lambda p, m: got.append((p.exists(), m)))
    rec.trigger("collision", 1.0, 1.0, 1.0, {"joints": [1]})
    [(existed, meta)] = got
    assert existed and meta["kind"] == "collision" and meta["file"].endswith("-collision.npz")


def test_a_failing_hook_is_not_a_failed_write(tmp_path: Path, caplog):
    def hook(path: Path, meta: dict[str, Any]) -> None:
        raise RuntimeError("boom")

    rec, worker = _recorder(tmp_path, hook)
    # its own level: an earlier test (bench.fuzz) may have raised the level of "vcs_edge"
    with caplog.at_level(logging.ERROR, logger="vcs_edge.daemon.events"):
        rec.trigger("collision", 1.0, 1.0, 1.0, {})
    assert rec.written == 1 and worker.failures == 0 and "event hook failed" in caplog.text
