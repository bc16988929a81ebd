"""Events off the PC: one structured journal entry per event file, for the plant's log shipper.

When the IoWorker has written an event file, :class:`JournalEvents` (the recorder's
``on_written`` hook) sends one entry to systemd-journald with ``MESSAGE``, a fixed ``MESSAGE_ID``
per event class (:data:`MESSAGE_IDS`), ``PRIORITY`` (fault 3/err, collision kinds 4/warning),
``SYSLOG_IDENTIFIER=vcs-edge`` and ``VCS_*`` fields (robot, kind, absolute file path, joints,
reason, stop sent, profile, bias generation, wall time, the whole meta as ``VCS_META_JSON``). A
shipper (Alloy/Promtail ``loki.source.journal``, Vector ``journald``, Fluent Bit ``systemd``)
selects them by ``MESSAGE_ID`` and forwards them; configs/monitoring/shipping/ has examples.

When: only under the journal, i.e. ``$JOURNAL_STREAM`` names our stdout or stderr (systemd sets
it for a unit whose output goes to the journal; sd_journal_print(3) recommends this check).
``events.journal: on`` forces it on, ``off`` off (default ``auto``).
Elsewhere (a terminal, a test, a container without journald) nothing is sent.

Never in the way: sends run in the IoWorker thread (never on the stop path), time out after
``timeout_s``, and a failure is counted (``failed``) and logged at most once a minute, never
raised.

Why the native protocol and no library: the protocol is a documented, stable interface
(https://systemd.io/JOURNAL_NATIVE_PROTOCOL/): ``FIELD=value`` lines in one datagram to
``/run/systemd/journal/socket``, a binary-safe form for values with newlines, a sealed memfd for
entries too big for a datagram. It is ~60 lines here, like sd_notify in :mod:`.systemd`.
``systemd-python`` needs a compiler and libsystemd-dev on the edge PC (Debian's python3-systemd
serves only the system Python, not our venv); ``cysystemd``'s current wheels (2.0.5) need
glibc ≥ 2.34 (manylinux_2_34: not Debian 11 / Ubuntu 20.04 controller PCs, which get an older
release or a source build) and bundle their own libsystemd (~4 MB). Neither lets a test choose
the socket. The encoding here is tested against a real systemd-journald
(tests/integration/test_journal.py), not against our reading of the spec.
"""

from __future__ import annotations

import array
import errno
import fcntl
import json
import logging
import os
import re
import socket
import struct
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from vcs_edge.config import JournalMode
from vcs_edge.daemon.supervisor import RateLimitedLog

log = logging.getLogger(__name__)

JOURNAL_SOCKET = "/run/systemd/journal/socket"
SYSLOG_IDENTIFIER = "vcs-edge"

MESSAGE_IDS: dict[str, str] = {
    "collision": "99c3521f650e4c3fb278ce711d007281",
    "would-stop": "6c333198ae0b4e24b403be64147b6f32",
    "muted-collision": "b67322d73a4c47378225296a6eb16525",
    "fault": "03f34b7a99554e2abad95b22b22b081e",  # every fault-* kind
}
"""Fixed per event class (systemd catalog convention); never change a published one."""

PRIORITY_ERR = 3
PRIORITY_WARNING = 4

_FIELD_NAME = re.compile(r"[A-Z][A-Z0-9_]{0,63}\Z")
_SEALS = fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_GROW | fcntl.F_SEAL_WRITE | fcntl.F_SEAL_SEAL

Fields = Iterable[tuple[str, str | bytes]]


def valid_field_name(name: str) -> bool:
    """journald's rule for fields a client sends: 1-64 of ``A-Z 0-9 _``, not starting with a
    digit, nor with ``_`` (trusted fields, which journald sets itself and drops from clients)."""
    return _FIELD_NAME.match(name) is not None


def encode(fields: Fields) -> bytes:
    """One native-protocol entry. A value holding a newline takes the binary-safe form
    ``NAME\\n`` + little-endian u64 length + bytes + ``\\n``. Raises ValueError on a bad name."""
    out = bytearray()
    for name, value in fields:
        if not valid_field_name(name):
            raise ValueError(f"invalid journal field name {name!r}")
        data = value.encode() if isinstance(value, str) else bytes(value)
        key = name.encode()
        if b"\n" in data:
            out += key + b"\n" + struct.pack("<Q", len(data)) + data + b"\n"
        else:
            out += key + b"=" + data + b"\n"
    return bytes(out)


def under_journal(environ: Mapping[str, str] | None = None) -> bool:
    """Whether ``$JOURNAL_STREAM`` (``device:inode``) is our stderr or stdout."""
    value = (os.environ if environ is None else environ).get("JOURNAL_STREAM", "")
    try:
        dev, ino = (int(x) for x in value.split(":"))
    except ValueError:
        return False
    for fd in (2, 1):
        try:
            st = os.fstat(fd)
        except OSError:
            continue
        if (st.st_dev, st.st_ino) == (dev, ino):
            return True
    return False


class JournalSender:
    """A connected datagram socket to journald. ``send`` raises OSError; one retry on a fresh
    socket covers a journald restart; too big for a datagram goes through a sealed memfd."""

    def __init__(self, address: str = JOURNAL_SOCKET, *, timeout_s: float = 1.0) -> None:
        self.address = address
        self.timeout_s = timeout_s
        self._sock: socket.socket | None = None

    def send(self, fields: Fields) -> None:
        data = encode(fields)
        try:
            self._send(data)
        except (ConnectionRefusedError, FileNotFoundError, BrokenPipeError):
            self.close()  # journald restarted: the connected socket is stale
            self._send(data)

    def _send(self, data: bytes) -> None:
        if self._sock is None:
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            try:
                sock.settimeout(self.timeout_s)  # connected: poll sees journald's full queue
                sock.connect(self.address)
            except OSError:
                sock.close()
                raise
            self._sock = sock
        try:
            self._sock.send(data)
        except OSError as e:
            if e.errno not in (errno.EMSGSIZE, errno.ENOBUFS):
                raise
            self._send_memfd(self._sock, data)

    @staticmethod
    def _send_memfd(sock: socket.socket, data: bytes) -> None:
        fd = os.memfd_create("vcs-edge-journal", os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            fcntl.fcntl(fd, fcntl.F_ADD_SEALS, _SEALS)  # journald accepts sealed memfds only
            fds = array.array("i", [fd]).tobytes()
            sock.sendmsg([], [(socket.SOL_SOCKET, socket.SCM_RIGHTS, fds)])
        finally:
            os.close(fd)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return ",".join(_text(v) for v in value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def event_class(kind: str) -> str:
    return "fault" if kind.startswith("fault") else kind


def event_fields(path: Path, meta: Mapping[str, Any], robot: str) -> list[tuple[str, str]]:
    """The journal entry of one event file (fields whose meta value is absent are left out)."""
    kind = str(meta.get("kind", "event"))
    cls = event_class(kind)
    file = os.path.abspath(path)
    joints = meta.get("joints") or []
    what = kind
    if joints:
        what += f" on joint{'s' if len(joints) > 1 else ''} {_text(joints)}"
    why = ": ".join(str(x) for x in (meta.get("reason"), meta.get("detail")) if x)
    if cls == "fault" and why:
        what += f" ({why})"
    if meta.get("stop_sent"):
        what += ", stop sent"
    fields = [
        ("MESSAGE", f"{robot}: {what}: event file {file}"),
        ("PRIORITY", str(PRIORITY_ERR if cls == "fault" else PRIORITY_WARNING)),
        ("SYSLOG_IDENTIFIER", SYSLOG_IDENTIFIER),
    ]
    if cls in MESSAGE_IDS:
        fields.append(("MESSAGE_ID", MESSAGE_IDS[cls]))
    fields += [("VCS_ROBOT", robot), ("VCS_EVENT_KIND", kind), ("VCS_EVENT_FILE", file)]
    for name, key in (
        ("VCS_JOINTS", "joints"),
        ("VCS_REASON", "reason"),
        ("VCS_DETAIL", "detail"),
        ("VCS_STOP_SENT", "stop_sent"),
        ("VCS_PROFILE", "profile"),
        ("VCS_BIAS_GENERATION", "bias_generation"),
        ("VCS_WALL_TIME", "wall_time"),
        ("VCS_SEQ", "seq"),
    ):
        value = meta.get(key)
        if value is not None and value != "" and value != []:
            fields.append((name, _text(value)))
    fields.append(("VCS_META_JSON", json.dumps(meta, sort_keys=True, default=str)))
    return fields


class JournalEvents:
    """``EventRecorder(on_written=...)``: one journal entry per event file, if ``enabled``.
    Runs in the IoWorker thread; never raises (``sent``/``failed`` count the outcomes)."""

    def __init__(
        self,
        robot: str,
        *,
        enabled: bool,
        address: str = JOURNAL_SOCKET,
        timeout_s: float = 1.0,
        log_interval_s: float = 60.0,
    ) -> None:
        self.robot = robot
        self.enabled = enabled
        self.sender = JournalSender(address, timeout_s=timeout_s)
        self.sent = 0
        self.failed = 0
        self._ratelog = RateLimitedLog(log, log_interval_s)

    @classmethod
    def from_config(
        cls, robot: str, mode: JournalMode, environ: Mapping[str, str] | None = None
    ) -> JournalEvents:
        """``events.journal``: ``auto`` sends under the journal (:func:`under_journal`), ``on``
        always, ``off`` never."""
        env = os.environ if environ is None else environ
        enabled = under_journal(env) if mode is JournalMode.AUTO else mode is JournalMode.ON
        return cls(robot, enabled=enabled)

    def __call__(self, path: Path, meta: Mapping[str, Any]) -> None:
        if not self.enabled:
            return
        try:
            self.sender.send(event_fields(path, meta, self.robot))
        except Exception as e:
            self.failed += 1
            self._ratelog.log(
                logging.WARNING,
                "journal",
                time.monotonic(),
                "journal entry for event %s not sent (%d failures): %s",
                Path(path).name,
                self.failed,
                e,
            )
            return
        self.sent += 1

    def close(self) -> None:
        self.sender.close()
