"""The fast candump -L reader (vcs_edge.replay.candump) equals python-can's CanutilsLogReader."""

from __future__ import annotations

import io
import json
from collections.abc import Iterable
from pathlib import Path
from unittest import mock

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vcs_edge.cli import main
from vcs_edge.config import load_config
from vcs_edge.errors import InputError
from vcs_edge.replay import candump, canlog
from vcs_edge.replay.candump import CandumpLogReader

REPO = Path(__file__).resolve().parents[2]
ATTRS = (
    "timestamp",
    "arbitration_id",
    "is_extended_id",
    "is_remote_frame",
    "is_error_frame",
    "is_fd",
    "bitrate_switch",
    "error_state_indicator",
    "dlc",
    "data",
    "channel",
    "is_rx",
)
Snapshot = tuple[tuple[str, str, str], ...]
SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def snapshot(msg: can.Message) -> Snapshot:
    """Every attribute as (name, type, repr): exact (repr tells 1 from 1.0 and nan from nan)."""
    return tuple((a, type(getattr(msg, a)).__name__, repr(getattr(msg, a))) for a in ATTRS)


def read(reader: type[can.CanutilsLogReader], text: str) -> tuple[list[Snapshot], str | None]:
    """The messages up to the first error, and that error as 'Type: message'."""
    out: list[Snapshot] = []
    try:
        for msg in reader(io.StringIO(text)):
            out.append(snapshot(msg))
    except Exception as exc:  # the comparison is of whatever python-can raises
        return out, f"{type(exc).__name__}: {exc}"
    return out, None


_PYTHON_CAN_LINE = candump.parse_line_python_can


def read_fast(text: str, *, positional: bool = True) -> tuple[list[Snapshot], str | None, int]:
    """``read`` with the fast reader, and how many lines it handed to python-can."""
    handed_over: list[str] = []

    def counting(line: str) -> can.Message:
        handed_over.append(line)
        return _PYTHON_CAN_LINE(line)

    with (
        mock.patch.object(candump, "parse_line_python_can", counting),
        mock.patch.object(candump, "_POSITIONAL", positional),
    ):
        msgs, err = read(CandumpLogReader, text)
    return msgs, err, len(handed_over)


# ------------------------------------------------------------------ messages via CanutilsLogWriter


@st.composite
def messages(draw: st.DrawFn) -> can.Message:
    kind = draw(st.sampled_from(["data", "data", "data", "remote", "fd", "error", "long"]))
    ext = draw(st.booleans())
    channel = draw(
        st.one_of(
            st.none(),
            st.integers(0, 99),
            st.from_regex(r"[0-9]{1,3}", fullmatch=True),
            st.text("abcxyzCAN_-.:#()0123456789", min_size=1, max_size=8),
        )
    )
    common = {
        "timestamp": draw(st.floats(0.0, 2e9, allow_nan=False)),
        "arbitration_id": draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF)),
        "is_extended_id": ext,
        "channel": channel,
        "is_rx": draw(st.booleans()),
    }
    if kind == "error":
        return can.Message(is_error_frame=True, data=draw(st.binary(max_size=8)), **common)
    if kind == "remote":
        return can.Message(is_remote_frame=True, dlc=draw(st.integers(0, 8)), **common)
    if kind == "fd":
        return can.Message(
            is_fd=True,
            bitrate_switch=draw(st.booleans()),
            error_state_indicator=draw(st.booleans()),
            data=draw(st.binary(max_size=64)),
            **common,
        )
    size = 8 if kind == "data" else 16
    return can.Message(data=draw(st.binary(max_size=size)), **common)


def _classic(msg: can.Message) -> bool:
    return not (msg.is_error_frame or msg.is_remote_frame or msg.is_fd or len(msg.data) > 8)


@pytest.mark.parametrize("positional", [True, False])
@SETTINGS
@given(st.lists(messages(), max_size=12))
def test_logs_written_by_python_can_read_back_equal(positional: bool, msgs: list[can.Message]):
    buf = io.StringIO()
    writer = can.CanutilsLogWriter(buf)
    for m in msgs:
        writer.on_message_received(m)
    text = buf.getvalue()
    expected, error = read(can.CanutilsLogReader, text)
    assert error is None and len(expected) == len(msgs)
    got, got_error, handed_over = read_fast(text, positional=positional)
    assert (got, got_error) == (expected, error)
    # the fast path takes every classic data frame, python-can the rest
    assert handed_over == sum(not _classic(m) for m in msgs)


# ------------------------------------------------------------------ hand-written lines

HEX = "0123456789abcdefABCDEF"
timestamps = st.one_of(
    st.floats(0, 2e9, allow_nan=False).map(lambda t: f"({t:f})"),
    st.sampled_from(["(1.5)", "(0)", "(1e3)", "(nan)", "(inf)", "(1_0.5)", "[2.0]", "3.0", "()"]),
    st.sampled_from(["(abc)", "(1.2.3)", "x", "(١٢)"]),
)
channels = st.one_of(
    st.sampled_from(["vcan0", "can1", "0", "7", "12", "x#y", "²", "٣"]),
    st.text("abc019_", min_size=1, max_size=5),
)
ids = st.one_of(
    st.text(HEX, min_size=3, max_size=3),
    st.text(HEX, min_size=8, max_size=8),
    st.text(HEX, min_size=0, max_size=9),
    st.sampled_from(
        [
            "20000080",
            "20000001",
            "A0000123",
            "40000123",
            "1FFFFFFF",
            "FFF",
            "0x12",
            "+12",
            "-1",
            "1_0",
            "١٢٣",
            "g12",
            "7ff",
        ]
    ),
)
datas = st.one_of(
    st.text(HEX, max_size=8).map(lambda s: s + s),  # even length, hex
    st.text(HEX, max_size=17),
    st.sampled_from(
        [
            "R",
            "r",
            "R4",
            "R8",
            "r0",
            "R12",
            "Rx",
            "#0",
            "#1",
            "#3",
            "#F",
            "#",
            "##",
            "#1DEAD",
            "#2ABC",
            "+1",
            "-1",
            "0x",
            "1_2",
            "١٢",
            "DE AD",
            "#R",
        ]
    ),
    st.text(HEX + "Rr#+-_x", max_size=20),
)
suffixes = st.sampled_from(["", "", " R", " T", " r", " t", "\tR", "  R", " X", " RT", " R T"])
spaces = st.sampled_from([" ", " ", "  ", "\t"])
ends = st.sampled_from(["\n", "\n", "\r\n", "  \n", "\n\n", "\n \t\n"])


@st.composite
def lines(draw: st.DrawFn) -> str:
    if draw(st.integers(0, 9)) == 0:
        return draw(
            st.sampled_from(["\n", "   \n", "\t\n", "R\n", "#\n", "(1.0) vcan0\n", "x y z w v\n"])
        )
    sep = draw(st.sampled_from(["#", "#", "#", "##", ""]))
    frame = draw(ids) + sep + draw(datas)
    return (
        draw(st.sampled_from(["", "", " "]))
        + draw(timestamps)
        + draw(spaces)
        + draw(channels)
        + draw(spaces)
        + frame
        + draw(suffixes)
        + draw(ends)
    )


@pytest.mark.parametrize("positional", [True, False])
@SETTINGS
@given(st.lists(lines(), min_size=1, max_size=8))
def test_hand_written_lines_read_equal_or_fail_equal(positional: bool, text_lines: list[str]):
    text = "".join(text_lines)
    got, got_error, _ = read_fast(text, positional=positional)
    assert (got, got_error) == read(can.CanutilsLogReader, text)


COMMON = [
    "(1700000000.123456) vcan0 123#DEADBEEF\n",
    "(1700000000.123456) vcan0 123#DEADBEEF R\n",
    "(1700000000.123456) vcan0 123#DEADBEEF T\n",
    "(0.000050) can1 12345678#0102030405060708 T\n",
    "(1.0) 3 7FF#\n",
    "  (2.0) vcan0 001#00  \r\n",
]
UNCOMMON = [
    "(1.0) vcan0 123#R\n",
    "(1.0) vcan0 123#R4 T\n",
    "(1.0) vcan0 123##1DEADBEEF\n",
    "(1.0) vcan0 12345678##3\n",
    "(1.0) vcan0 20000080#0000000000000000\n",
    "(1.0) vcan0 20000001#00\n",  # CAN_ERR_FLAG without BUSERROR: python-can's data frame
    "(1.0) vcan0 123#DEADBEEF r\n",
    "(1.0) vcan0 123#ABC\n",  # odd length: python-can makes 2 bytes of it, dlc 1
    "(1.0) vcan0 123#0102030405060708090A\n",
]
MALFORMED = [
    "(1.0) vcan0\n",
    "(1.0) vcan0 123\n",
    "(abc) vcan0 123#00\n",
    "(1.0) vcan0 XYZ#00\n",
    "(1.0) vcan0 123#0G\n",
    "(1.0) vcan0 123#00 X\n",
    "(1.0) vcan0 123#00\tR\n",
    "(1.0) vcan0 R\n",
    "(1.0) ² 123#00\n",
    "(1.0) vcan0 123#00 R T\n",
]


@pytest.mark.parametrize("line", COMMON)
def test_common_lines_take_the_fast_path(line: str):
    got, error, handed_over = read_fast(line)
    assert error is None and handed_over == 0
    assert got == read(can.CanutilsLogReader, line)[0] and len(got) == 1


@pytest.mark.parametrize("line", UNCOMMON)
def test_other_lines_go_to_python_can(line: str):
    got, error, handed_over = read_fast(line)
    assert error is None and handed_over == 1
    assert got == read(can.CanutilsLogReader, line)[0] and len(got) == 1


@pytest.mark.parametrize("line", MALFORMED)
def test_malformed_lines_raise_what_python_can_raises(line: str):
    text = COMMON[0] + line + COMMON[1]
    got, error, _ = read_fast(text)
    expected, expected_error = read(can.CanutilsLogReader, text)
    assert expected_error is not None and expected_error.startswith("ValueError")
    assert (got, error) == (expected, expected_error)
    with pytest.raises(ValueError):
        list(CandumpLogReader(io.StringIO(text)))


def test_a_file_path_reads_like_python_can(tmp_path: Path):
    log = tmp_path / "mixed.log"
    log.write_bytes("".join(COMMON + UNCOMMON).encode())
    with can.CanutilsLogReader(log) as ref, CandumpLogReader(log) as fast:
        assert [snapshot(m) for m in fast] == [snapshot(m) for m in ref]
    assert fast.file.closed


# ------------------------------------------------------------------ end to end: vcs-edge replay


def _write_config(tmp: Path) -> Path:
    path = tmp / "robot.yaml"
    path.write_text(
        "robot: {name: t, joints: 6, mode: observe}\n"
        "bus: {interface: virtual, channel: candump-test}\n"
        f"dbc: {REPO / 'configs' / 'vcs_edge.dbc'}\n"
        "signals: {layout: default}\n"
        "detector: {learning_time_s: 1.0}\n"
    )
    return path


def _record(config_path: Path, log: Path) -> None:
    """2.5 s at 1 kHz, one collision on joint 4, plus lines only python-can's path reads."""
    codec = load_config(config_path).codec()
    with log.open("w") as f:
        writer = can.CanutilsLogWriter(f)
        for k in range(2500):
            meas = [0.5] * 6
            if 1500 <= k < 1700:
                meas[3] = 4.0
            t = 1_700_000_000.0 + k * 0.001
            for m in codec.encode_cycle(meas, [0.5] * 6, counter=k, armed=k >= 100, t=t):
                m.is_rx = k % 3 != 0  # " R" and " T" suffixes
                writer.on_message_received(m)
            if k % 97 == 0:
                f.write(f"\n({t:f}) vcan0 7F0#R\n({t:f}) vcan0 7F1##1DEAD\n")
                f.write(f"({t:f}) vcan0 20000080#0000000000000000\n")


def _replay(args: Iterable[str], capsys: pytest.CaptureFixture[str]) -> list[dict[str, object]]:
    assert main(list(args)) == 0
    return [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.strip()]


def test_vcs_edge_replay_gives_the_same_json_with_either_reader(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
):
    config = _write_config(tmp_path)
    log = tmp_path / "run.log"
    _record(config, log)
    args = ["replay", str(log), "--config", str(config), "--json"]
    monkeypatch.setattr(canlog, "FAST_CANDUMP", False)
    reference = _replay(args, capsys)
    monkeypatch.setattr(canlog, "FAST_CANDUMP", True)
    with mock.patch.object(canlog, "CandumpLogReader", wraps=CandumpLogReader) as fast:
        assert _replay(args, capsys) == reference
    assert fast.call_count == 1  # the fast reader was the one used
    summary = reference[-1]
    assert summary["event"] == "summary" and summary["collisions"] == 1
    assert summary["frames"] == 2500 * 4 + 2 * 26  # error frames do not reach the pipeline


def test_malformed_log_error_is_the_same_with_either_reader(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    config = load_config(_write_config(tmp_path))
    log = tmp_path / "bad.log"
    log.write_text("".join(COMMON[:3]) + "(1.0) vcan0 123#0G\n" + COMMON[0])
    errors = []
    for fast in (False, True):
        monkeypatch.setattr(canlog, "FAST_CANDUMP", fast)
        with pytest.raises(InputError, match="malformed CAN log after 3 frames") as exc:
            list(canlog.iter_can_log(log, config))
        errors.append(str(exc.value))
    assert errors[0] == errors[1]
