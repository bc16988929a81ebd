"""HIL tests of the SocketCAN substrate that the vcs-edge daemon relies on.

They run against a real kernel SocketCAN interface (vcan0 in the tests/hil/run guest,
or VCS_EDGE_HIL_IFACE) with python-can and the can-utils, and pin down the kernel
behaviours the daemon is built on: kernel-side ID filters and timestamps, the
candump/canplayer log format round trip, what a link going down/up or vanishing looks
like through python-can, and socket-buffer overflow under a flood. docs/testing.md
records what was measured.
"""

from __future__ import annotations

import errno
import itertools
import os
import select
import signal
import socket
import struct
import subprocess
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import can
import pytest

if TYPE_CHECKING:
    from .conftest import CanIface, EchoRate, HilReport

pytestmark = pytest.mark.hil

#: IDs of the flood tests (conftest's echo-rate measurement uses 0x5F0)
FLOOD_ID = 0x5F0

Frame = tuple[int, bool, bool, bytes]  # (arbitration id, extended, remote, data)

#: struct can_frame as read from a CAN_RAW socket: can_id, len, pad, res0, len8_dlc, data
CAN_FRAME = struct.Struct("=IB3x8s")
CAN_EFF_FLAG, CAN_RTR_FLAG = 0x80000000, 0x40000000
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)


def run(*cmd: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=True)


def cansend(iface: str, frame: str) -> None:
    run("cansend", iface, frame)


def parse_frame(text: str) -> Frame:
    """can-utils frame notation ("123#DEADBEEF", "00000123#", "123#R") → Frame."""
    ident, _, payload = text.partition("#")
    extended = len(ident) == 8
    if payload.startswith("R"):
        return int(ident, 16), extended, True, b""
    return int(ident, 16), extended, False, bytes.fromhex(payload)


def format_frame(frame: Frame) -> str:
    """Frame → can-utils notation as candump -L/-l prints it."""
    ident, extended, remote, data = frame
    head = f"{ident:08X}" if extended else f"{ident:03X}"
    return f"{head}#R" if remote else f"{head}#{data.hex().upper()}"


def as_frame(msg: can.Message) -> Frame:
    return msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, bytes(msg.data)


def as_message(frame: Frame) -> can.Message:
    ident, extended, remote, data = frame
    return can.Message(
        arbitration_id=ident,
        is_extended_id=extended,
        is_remote_frame=remote,
        data=None if remote else data,
        dlc=0 if remote else len(data),
    )


def drain(bus: can.BusABC, idle: float = 0.5, limit: int = 1_000_000) -> list[can.Message]:
    """Receive until the bus has been idle for ``idle`` seconds."""
    out: list[can.Message] = []
    while len(out) < limit:
        msg = bus.recv(timeout=idle)
        if msg is None:
            break
        out.append(msg)
    return out


def counter(msg: can.Message) -> int:
    """The payload of ``cangen -D i`` frames: a little-endian frame counter."""
    return int.from_bytes(msg.data, "little")


# ------------------------------------------------------------------ 1. kernel filters

FILTERS: list[can.typechecking.CanFilter] = [
    {"can_id": 0x123, "can_mask": 0x7FF, "extended": False},  # exactly 11-bit 0x123
    {"can_id": 0x18DAF100, "can_mask": 0x1FFFFF00, "extended": True},  # 29-bit 0x18DAF1xx
]
#: (cansend argument, passes FILTERS?) — sent in this order
FILTER_CASES: list[tuple[str, bool]] = [
    ("123#DEADBEEF", True),
    ("124#01", False),
    ("00000123#CAFE", False),  # 29-bit ID 0x123: the 0x123 filter is 11-bit only
    ("18DAF110#0102030405060708", True),
    ("18DAF210#FF", False),
    ("7FF#", False),
    ("123#", True),  # zero-length data
    ("123#R", True),  # remote frame: CAN_RTR_FLAG is not in the filter mask
    ("18DAF1FF#AA", True),
    ("000005F1#", False),
]


def _filter_cases() -> tuple[list[str], list[Frame]]:
    sent = [text for text, _ in FILTER_CASES]
    passed = [parse_frame(text) for text, ok in FILTER_CASES if ok]
    return sent, passed


def test_kernel_filters_pass_only_matching_ids(can_iface: CanIface, open_bus) -> None:
    """The kernel applies python-can's can_filters: the socket queue of the bus holds
    only the matching frames (checked on the raw socket, below python-can)."""
    bus = open_bus(can_filters=FILTERS)
    sent, expected = _filter_cases()
    for text in sent:
        cansend(can_iface.name, text)

    got: list[Frame] = []
    sock: socket.socket = bus.socket  # the bus's own CAN_RAW socket
    while select.select([sock], [], [], 1.0)[0]:
        raw_id, length, data = CAN_FRAME.unpack(sock.recv(CAN_FRAME.size))
        extended = bool(raw_id & CAN_EFF_FLAG)
        ident = raw_id & (0x1FFFFFFF if extended else 0x7FF)
        remote = bool(raw_id & CAN_RTR_FLAG)
        got.append((ident, extended, remote, b"" if remote else data[:length]))
    assert got == expected


def test_python_can_receives_filtered_frames_with_monotonic_kernel_timestamps(
    can_iface: CanIface, open_bus
) -> None:
    bus = open_bus(can_filters=FILTERS)
    sent, expected = _filter_cases()
    t_before = time.time()
    for text in sent:
        cansend(can_iface.name, text)
    msgs = drain(bus, idle=1.0)
    t_after = time.time()

    assert [as_frame(m) for m in msgs] == expected
    stamps = [m.timestamp for m in msgs]
    # kernel receive timestamps (SO_TIMESTAMPNS, CLOCK_REALTIME), one per cansend process
    assert all(a < b for a, b in itertools.pairwise(stamps)), stamps
    assert t_before - 0.01 <= stamps[0] and stamps[-1] <= t_after + 0.01
    assert all(m.channel == can_iface.name for m in msgs)
    if can_iface.is_virtual:
        # Every frame on a vcan is "locally generated" (MSG_DONTROUTE), so python-can
        # reports is_rx=False even for frames another process sent: is_rx does not mean
        # "from another node" there.
        assert not any(m.is_rx for m in msgs)


# ------------------------------------------------------------------ 2. candump / canplayer


class LineReader(threading.Thread):
    """Collects a subprocess's stdout lines (so the pipe never fills up)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        super().__init__(daemon=True)
        self.proc, self.lines, self.cond = proc, [], threading.Condition()

    def run(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self.cond:
                self.lines.append(line.rstrip("\n"))
                self.cond.notify_all()

    def wait_for(self, pred, timeout: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: any(pred(x) for x in self.lines), timeout)


def candump_log_line(line: str) -> tuple[float, str, str]:
    """'(1700000000.123456) vcan0 123#DEAD' → (timestamp, interface, frame text)."""
    stamp, iface, frame = line.split()
    assert stamp.startswith("(") and stamp.endswith(")"), line
    return float(stamp[1:-1]), iface, frame


SYNC_2A, END_2A = 0x7AF, 0x7AE


def test_candump_log_format_captures_python_can_frames_exactly(
    can_iface: CanIface, open_bus
) -> None:
    """candump -L, a separate process, logs what python-can sends, byte for byte."""
    frames: list[Frame] = [
        (0x7A1, False, False, bytes.fromhex("DEADBEEF")),
        (0x7A2, False, False, b""),
        (0x1ABCDE01, True, False, b"\xa5"),
        (0x00000001, True, False, bytes(8)),  # 29-bit ID with leading zeros
        (0x7A3, False, True, b""),  # remote frame
        # all 256 byte values in 8-byte payloads
        *((0x7A8, False, False, bytes(range(i, i + 8))) for i in range(0, 256, 8)),
    ]
    tx = open_bus()
    dump = subprocess.Popen(
        ["candump", "-L", f"{can_iface.name},7A0:7F0,1ABCDE00:1FFFFF00,00000001:1FFFFFFF"],
        stdout=subprocess.PIPE,
        text=True,
    )
    reader = LineReader(dump)
    reader.start()
    try:
        # candump has no "ready" signal: send sync frames until it logs one
        deadline = time.monotonic() + 20
        while not reader.wait_for(lambda x: f" {SYNC_2A:03X}#" in x, 0.05):
            assert time.monotonic() < deadline, "candump never logged a sync frame"
            tx.send(can.Message(arbitration_id=SYNC_2A, is_extended_id=False, data=b""))
        for frame in frames:
            tx.send(as_message(frame))
        tx.send(can.Message(arbitration_id=END_2A, is_extended_id=False, data=b""))
        assert reader.wait_for(lambda x: f" {END_2A:03X}#" in x, 20), "end frame not logged"
    finally:
        dump.send_signal(signal.SIGINT)
        dump.wait(timeout=10)
        reader.join(timeout=10)

    parsed = [candump_log_line(x) for x in reader.lines]
    last_sync = max(i for i, (_, _, f) in enumerate(parsed) if f.startswith(f"{SYNC_2A:03X}#"))
    body = parsed[last_sync + 1 :]
    assert [f for _, _, f in body] == [format_frame(f) for f in frames] + [f"{END_2A:03X}#"]
    assert {i for _, i, _ in parsed} == {can_iface.name}
    stamps = [t for t, _, _ in parsed]
    assert stamps == sorted(stamps)
    assert [parse_frame(f) for _, _, f in body[:-1]] == frames


SYNC_2B = 0x7BF


def test_canplayer_replays_candump_log_in_order(
    can_iface: CanIface, open_bus, tmp_path: Path
) -> None:
    """Record with candump -l (a real log file), replay it with canplayer -I: python-can
    receives the frames in order with the recorded gaps; python-can's own reader
    parses the same file to the same frames."""
    tx = open_bus()
    dump = subprocess.Popen(
        ["candump", "-l", f"{can_iface.name},7B0:7F0"],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 20
        while not list(tmp_path.glob("candump-*.log")):  # created once the socket is bound
            assert time.monotonic() < deadline, "candump -l did not create its log"
            time.sleep(0.01)
        # candump -l writes its file buffered (size 0 until it exits), so readiness is
        # proven afterwards: the log must contain sync frames sent before the payload.
        for _ in range(3):
            tx.send(can.Message(arbitration_id=SYNC_2B, is_extended_id=False, data=b""))
            time.sleep(0.02)
        for i in range(20):
            tx.send(
                can.Message(
                    arbitration_id=0x7B1 + i % 8,
                    is_extended_id=False,
                    data=i.to_bytes(2, "big") * (1 + i % 4),
                )
            )
            time.sleep(0.005)
        time.sleep(0.2)
    finally:
        dump.send_signal(signal.SIGINT)
        dump.wait(timeout=10)
    (log,) = tmp_path.glob("candump-*.log")
    recorded = [candump_log_line(x) for x in log.read_text().splitlines()]
    frames = [parse_frame(f) for _, _, f in recorded]
    assert frames[0][0] == SYNC_2B, "capture started late"
    assert [f[0] for f in frames].count(SYNC_2B) == 3 and len(frames) == 23

    # python-can's reader of the candump -l format agrees with the file
    with can.CanutilsLogReader(log) as reader:
        read = list(reader)
    assert [as_frame(m) for m in read] == frames
    assert [m.timestamp for m in read] == pytest.approx([t for t, _, _ in recorded], abs=1e-6)

    rx = open_bus(can_filters=[{"can_id": 0x7B0, "can_mask": 0x7F0, "extended": False}])
    t0 = time.monotonic()
    run("canplayer", "-I", str(log))
    played = time.monotonic() - t0
    got = drain(rx, idle=1.0)
    assert [as_frame(m) for m in got] == frames
    span_log = recorded[-1][0] - recorded[0][0]
    span_rx = got[-1].timestamp - got[0].timestamp
    # canplayer keeps the recorded gaps (not -t): the replay takes about as long
    assert span_rx >= 0.7 * span_log, (span_rx, span_log)
    assert played >= 0.7 * span_log


# ------------------------------------------------------------------ 3. link down / up


def _probe(ident: int) -> can.Message:
    return can.Message(arbitration_id=ident, is_extended_id=False, data=b"\x01")


def _raises(call, code: int) -> can.CanOperationError:
    with pytest.raises(can.CanOperationError) as info:
        call()
    exc = info.value
    assert exc.error_code == code, (exc, errno.errorcode.get(exc.error_code or 0))
    assert isinstance(exc.__cause__, OSError) and exc.__cause__.errno == code
    return exc


LINK_ID = 0x7C1
LINK_FILTER = [{"can_id": LINK_ID, "can_mask": 0x7FF, "extended": False}]


def test_link_down_raises_enetdown_once_and_up_recovers_same_bus(link_admin, open_bus) -> None:
    rx, tx = open_bus(can_filters=LINK_FILTER), open_bus()
    tx.send(_probe(LINK_ID))
    assert rx.recv(5) is not None

    link_admin.set_link("down")
    # send: CanOperationError ENETDOWN ("Failed to transmit: Network is down"), every time
    _raises(lambda: tx.send(_probe(LINK_ID)), errno.ENETDOWN)
    _raises(lambda: tx.send(_probe(LINK_ID)), errno.ENETDOWN)
    # recv: the link-down notification is raised once ("Error receiving: Network is
    # down"), then recv just times out (returns None) while the link stays down
    _raises(lambda: rx.recv(2), errno.ENETDOWN)
    assert rx.recv(0.2) is None

    link_admin.set_link("up")
    # the same buses (sockets stay bound to the interface) work again, no reopen needed
    tx.send(_probe(LINK_ID))
    msg = rx.recv(5)
    assert msg is not None and msg.arbitration_id == LINK_ID
    assert rx.recv(0.2) is None


def test_link_bounce_leaves_one_stale_enetdown_per_socket(link_admin, open_bus) -> None:
    """down+up with no I/O in between: each open socket still has the pending
    ENETDOWN, and its next operation raises it even though the link is up again. A
    send that raises it did not transmit; the retry does. A bus opened after the
    bounce has no stale error."""
    rx, tx = open_bus(can_filters=LINK_FILTER), open_bus()
    link_admin.set_link("down")
    link_admin.set_link("up")

    _raises(lambda: rx.recv(2), errno.ENETDOWN)
    _raises(lambda: tx.send(_probe(LINK_ID)), errno.ENETDOWN)
    assert rx.recv(0.3) is None  # the failed send sent nothing
    tx.send(_probe(LINK_ID))  # the retry goes out
    assert rx.recv(5) is not None

    fresh = open_bus()
    fresh.send(_probe(LINK_ID))
    assert rx.recv(5) is not None


def test_interface_removal_kills_the_bus_until_reopened(link_admin, open_bus) -> None:
    """ip link del (a USB adapter unplugged): recv raises ENODEV once, send raises
    ENXIO; the socket stays unbound even when an interface of that name comes back,
    so the daemon must open a new bus. can.Bus on a missing interface raises a bare
    OSError(ENODEV), not a CanError."""
    iface = link_admin
    if not iface.is_virtual:
        pytest.skip("deletes and re-creates the interface: vcan only")
    rx, tx = open_bus(can_filters=LINK_FILTER), open_bus()
    run("ip", "link", "del", "dev", iface.name)
    try:
        _raises(lambda: rx.recv(2), errno.ENODEV)
        assert rx.recv(0.2) is None
        _raises(lambda: tx.send(_probe(LINK_ID)), errno.ENXIO)
        with pytest.raises(OSError) as info:
            can.Bus(interface="socketcan", channel=iface.name)
        assert info.value.errno == errno.ENODEV
        assert not isinstance(info.value, can.CanError)
    finally:
        run("ip", "link", "add", "dev", iface.name, "type", "vcan")
        run("ip", "link", "set", "dev", iface.name, "up")
    _raises(lambda: tx.send(_probe(LINK_ID)), errno.ENXIO)  # old socket: still unbound
    new_rx, new_tx = open_bus(can_filters=LINK_FILTER), open_bus()
    new_tx.send(_probe(LINK_ID))
    assert new_rx.recv(5) is not None
    assert rx.recv(0.3) is None


# ------------------------------------------------------------------ 4. flood


def cangen(iface: str, ident: int, frames: int, gap_ms: float = 0) -> list[str]:
    # -p 100: poll instead of failing on ENOBUFS (a real controller's full TX queue)
    return [
        "cangen",
        iface,
        "-g",
        f"{gap_ms:g}",
        "-n",
        str(frames),
        "-I",
        f"{ident:03X}",
        "-L",
        "8",
        "-D",
        "i",
        "-p",
        "100",
    ]


def _fill_unread(iface: str, bus: can.BusABC, ident: int, sent: int) -> list[int]:
    subprocess.run(cangen(iface, ident, sent), check=True, timeout=120)
    return [counter(m) for m in drain(bus, idle=0.5)]


def test_overflowing_socket_buffer_drops_newest_frames(
    can_iface: CanIface, open_bus, hil_report: HilReport
) -> None:
    """An unread socket keeps the oldest frames and drops the rest (tail drop), without
    any error to the reader: what is left is a gap-free prefix of the stream. A larger
    SO_RCVBUF (SO_RCVBUFFORCE: root) keeps proportionally more."""
    ident = FLOOD_ID + 1
    filters = [{"can_id": ident, "can_mask": 0x7FF, "extended": False}]
    sent = 5000
    bus = open_bus(can_filters=filters)
    rcvbuf = bus.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    seq = _fill_unread(can_iface.name, bus, ident, sent)
    assert 0 < len(seq) < sent
    assert seq == list(range(len(seq)))
    hil_report.add(
        "socket_capacity",
        len(seq),
        f"unread python-can socket (SO_RCVBUF {rcvbuf} B): kept the first "
        f"{len(seq)} of {sent} frames ({rcvbuf / len(seq):.0f} B per frame), "
        f"dropped the newest {sent - len(seq)}",
    )
    if not can_iface.admin:
        return
    big = open_bus(can_filters=filters)
    big.socket.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, 1 << 20)
    big_rcvbuf = big.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    bus.shutdown()
    big_seq = _fill_unread(can_iface.name, big, ident, sent)
    assert big_seq == list(range(len(big_seq)))
    assert len(big_seq) >= 0.8 * len(seq) * big_rcvbuf / rcvbuf
    hil_report.add(
        "socket_capacity_1mib",
        len(big_seq),
        f"with SO_RCVBUFFORCE 1 MiB (SO_RCVBUF {big_rcvbuf} B): kept {len(big_seq)}",
    )


def test_the_daemons_bus_gets_the_configured_receive_buffer(
    can_iface: CanIface, open_bus, tmp_path: Path, hil_report: HilReport
) -> None:
    """bus.receive_buffer_bytes: the daemon's own open_bus sizes its CAN_RAW socket, and the
    socket then holds as many more frames unread as the buffer is larger than the default."""
    from vcs_edge.config import load_config
    from vcs_edge.daemon.loop import open_bus as daemon_open_bus

    yaml = (Path(__file__).parent / "configs" / "hil-ns12.yaml").read_text()
    yaml = yaml.replace("  channel: vcan0\n", f"  channel: {can_iface.name}\n"
                        "  receive_buffer_bytes: 1048576\n", 1)
    dbc = Path(__file__).resolve().parents[2] / "configs" / "vcs_edge.dbc"
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.replace("../../../configs/vcs_edge.dbc", str(dbc)))
    config = load_config(path)
    assert config.bus.receive_buffer_bytes == 1 << 20
    ident = FLOOD_ID + 5
    filters = [{"can_id": ident, "can_mask": 0x7FF, "extended": False}]
    default = open_bus(can_filters=filters)
    default_rcvbuf = default.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    sized = daemon_open_bus(config, filters)
    try:
        granted = sized.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        if can_iface.admin:  # SO_RCVBUFFORCE: past net.core.rmem_max
            assert granted == 2 << 20
        else:
            assert granted > default_rcvbuf
        sent = 8000
        subprocess.run(cangen(can_iface.name, ident, sent), check=True, timeout=120)
        kept_default = [counter(m) for m in drain(default, idle=0.5)]
        kept = [counter(m) for m in drain(sized, idle=0.5)]
    finally:
        sized.shutdown()
    assert kept == list(range(len(kept))) and kept_default == list(range(len(kept_default)))
    assert len(kept) >= 0.8 * len(kept_default) * granted / default_rcvbuf
    hil_report.add(
        "daemon_receive_buffer",
        len(kept),
        f"the daemon's bus with receive_buffer_bytes 1 MiB (SO_RCVBUF {granted} B) kept "
        f"{len(kept)} of {sent} unread frames; the default ({default_rcvbuf} B) "
        f"{len(kept_default)}",
    )


SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)


def test_drop_counter_needs_a_raw_socket(can_iface: CanIface, open_bus) -> None:
    """SO_RXQ_OVFL: the kernel attaches the socket's cumulative drop count to the next
    frame queued after drops. A raw CAN_RAW socket reads it; python-can's recv has room
    for the timestamp only, so on a python-can bus the counter is silently cut off
    (recv still works): python-can cannot report drops."""
    ident = FLOOD_ID + 4
    sent = 2000
    raw = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    try:
        raw.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
        raw.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, struct.pack("=II", ident, 0x7FF))
        raw.bind((can_iface.name,))
        bus = open_bus(can_filters=[{"can_id": ident, "can_mask": 0x7FF, "extended": False}])
        bus.socket.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
        subprocess.run(cangen(can_iface.name, ident, sent), check=True, timeout=120)
        kept = 0
        while select.select([raw], [], [], 0.5)[0]:
            raw.recv(CAN_FRAME.size)
            kept += 1
        assert 0 < kept < sent
        assert len(drain(bus, idle=0.5)) == kept  # the python-can bus dropped as many
        cansend(can_iface.name, f"{ident:03X}#01")
        assert select.select([raw], [], [], 5)[0]
        _, ancillary, _, _ = raw.recvmsg(CAN_FRAME.size, socket.CMSG_SPACE(4))
        drops = [
            struct.unpack("=I", data)[0]
            for level, kind, data in ancillary
            if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL
        ]
        assert drops == [sent - kept]
        msg = bus.recv(5)  # python-can: the frame arrives, its drop count does not
        assert msg is not None and bytes(msg.data) == b"\x01"
    finally:
        raw.close()


def test_flood_python_can_receive_loop(
    can_iface: CanIface, open_bus, hil_report: HilReport
) -> None:
    """python-can's recv loop against cangen -g 0: no exception, frames in order,
    losses only as gaps; reports the receive rate."""
    bus = open_bus(can_filters=[{"can_id": FLOOD_ID + 2, "can_mask": 0x7FF, "extended": False}])
    sent = int(os.environ.get("VCS_EDGE_HIL_FLOOD_N", "20000"))
    gen = subprocess.Popen(cangen(can_iface.name, FLOOD_ID + 2, sent))
    seq: list[int] = []
    t_first = t_last = None
    try:
        while True:
            msg = bus.recv(timeout=1.0)
            if msg is None:
                if gen.poll() is not None:
                    break
                continue
            t_last = time.monotonic()
            t_first = t_first or t_last
            seq.append(counter(msg))
    finally:
        if gen.poll() is None:
            gen.kill()
        assert gen.wait(timeout=30) == 0
    assert 0 < len(seq) <= sent
    assert all(a < b for a, b in itertools.pairwise(seq)), "frames reordered or duplicated"
    assert seq[-1] < sent
    seconds = max(t_last - t_first, 1e-6)
    hil_report.add(
        "python_can_rx_rate",
        len(seq) / seconds,
        f"python-can recv loop under cangen -g 0: got {len(seq)} of {sent} "
        f"({100 * len(seq) / sent:.1f} %, {len(seq) / seconds:.0f} frames/s), "
        f"lost {sent - len(seq)} as gaps, order kept",
    )


def test_can_utils_echo_rate(can_echo_rate: EchoRate) -> None:
    rate = can_echo_rate
    assert 0 < rate.received <= rate.sent
    assert rate.echo_rate > 100, rate


def test_python_can_keeps_up_at_a_fraction_of_the_echo_rate(
    can_iface: CanIface, open_bus, can_echo_rate: EchoRate, hil_report: HilReport
) -> None:
    """At 1 % of the echo rate a plain python-can loop loses nothing: a load level that
    later (daemon) tests can rely on."""
    rate = max(0.01 * can_echo_rate.echo_rate, 20.0)
    frames = max(50, min(1000, int(rate * 1.5)))  # ~1.5 s of traffic
    bus = open_bus(can_filters=[{"can_id": FLOOD_ID + 3, "can_mask": 0x7FF, "extended": False}])
    gen = subprocess.Popen(cangen(can_iface.name, FLOOD_ID + 3, frames, gap_ms=1000 / rate))
    got = drain(bus, idle=2.0, limit=frames)
    assert gen.wait(timeout=60) == 0
    seq = [counter(m) for m in got]
    hil_report.add(
        "fraction_rx",
        len(seq) / frames,
        f"at 1 % of the echo rate ({rate:.0f} frames/s, {frames} frames): "
        f"python-can got {len(seq)}",
    )
    assert seq == list(range(frames))


@pytest.mark.skipif(
    os.environ.get("VCS_EDGE_HIL_GUEST") != "1", reason="checks the tests/hil/run guest only"
)
def test_guest_runs_the_host_venv_at_the_host_paths() -> None:
    import sys

    assert Path(__file__).resolve().is_relative_to(Path(os.environ["HIL_REPO"]))
    assert sys.executable == os.environ["HIL_PYTHON"]
    assert Path("/proc/sys/kernel/osrelease").read_text().strip() != ""
