"""docs/protocol.md states the DBC's layouts and the encoder's bytes, not a stale copy."""

from __future__ import annotations

from pathlib import Path

import pytest
from cantools.database.can import Database, Message

from vcs_edge.frames import (
    Codec,
    Command,
    CommandCode,
    Protocol,
    StopFrame,
    StopReason,
    default_spec,
)

DOC = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text()


def _g(x: float | None) -> str:
    if x is None:
        return "-"
    return str(int(x)) if x == int(x) else f"{x:g}"  # 4294967295, not 4.29497e+09


def rows(message: Message) -> list[str]:
    out = [f"#### {message.name} — ID 0x{message.frame_id:03X}, DLC {message.length}"]
    for s in message.signals:
        kind = "signed" if s.is_signed else "unsigned"
        out.append(
            f"| {s.name} | {s.start} | {s.length} | {kind} | {_g(s.scale)} | "
            f"{_g(s.minimum)}..{_g(s.maximum)} | {s.unit or ''} |"
        )
    return out


def test_every_signal_of_the_default_dbc_is_documented(db: Database) -> None:
    missing = [row for m in db.messages for row in rows(m) if row not in DOC]
    assert missing == []


@pytest.mark.parametrize(
    ("command", "text"),
    [
        (Command(CommandCode.MUTE, 0, 1), "`0x0A0 [4] FC 01 03 00`"),
        (Command(CommandCode.PROFILE, 2, 2), "`0x0A0 [4] FF 02 05 02`"),
    ],
)
def test_documented_command_bytes(protocol: Protocol, command: Command, text: str) -> None:
    data = bytes(protocol.encode_command(command).data).hex(" ").upper()
    assert f"[4] {data}`" in text
    assert text in DOC


def test_documented_current_frames(db: Database) -> None:
    codec = Codec(db, default_spec(6))
    frames = codec.encode_cycle(
        [1.0, -1.0, 0.005, -0.005, 40.955, -40.955], [0.0] * 6, counter=5, cycle_start=True
    )
    for frame in frames:
        assert f"0x{frame.arbitration_id:03X}  {bytes(frame.data).hex(' ')}" in DOC


def test_documented_stop_example(protocol: Protocol) -> None:
    data = bytes(protocol.encode_stop(StopFrame(0b101, StopReason.COLLISION, 3)).data)
    assert f"frame      = 0x080 [5] {data.hex(' ').upper()}" in DOC
