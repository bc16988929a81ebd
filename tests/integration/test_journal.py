"""Event entries in a real systemd-journald, read back with ``journalctl -o json``.

The fixture runs ``systemd-journald <namespace>`` (the binary behind systemd-journald@.service)
standalone in a private mount namespace (``unshare -m``; ``-Urm`` when not root): a tmpfs over
/run and bind mounts of temporary directories on /run/systemd, /run/log and /var/log/journal,
so the host's journal is never touched. journald creates its sockets itself (no socket
activation), in the bind-mounted directory, so the test reaches its native socket from outside
the namespace by the temporary path. A namespace journald exits after 30 s idle, so the fixture
is per test.

No journald binary or no mount namespace: the tests skip with the reason; with ``CI=true`` they
fail instead (CI must install the Debian ``systemd`` and ``util-linux`` packages).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.unit.test_journal_encoding import _recorder
from vcs_edge.daemon.journal import MESSAGE_IDS, JournalEvents, JournalSender
from vcs_edge.eventfile import event_files, read_meta
from vcs_edge.frames import DaemonState

from .test_daemon_bus import bus_off, warm

JOURNALD_PATHS = ("/lib/systemd/systemd-journald", "/usr/lib/systemd/systemd-journald")
# $1 run-systemd, $2 run-log, $3 var-log, $4 journald, $5 namespace
SETUP = (
    "set -e; mount -t tmpfs tmpfs /run; mkdir -p /run/systemd /run/log;"
    ' mount --bind "$1" /run/systemd; mount --bind "$2" /run/log;'
    ' if [ -d /var/log/journal ]; then mount --bind "$3" /var/log/journal; fi;'
    ' exec "$4" "$5"'
)


def _unavailable(reason: str) -> None:
    if os.environ.get("CI", "").lower() in ("true", "1"):
        pytest.fail(f"real journald needed in CI: {reason}", pytrace=False)
    pytest.skip(reason)


class Journald:
    def __init__(self, root: Path, binary: str) -> None:
        self.root = root
        self.binary = binary
        self.namespace = f"vcstest{uuid.uuid4().hex[:8]}"
        self.socket = str(root / "run-systemd" / f"journal.{self.namespace}" / "socket")
        self.proc: subprocess.Popen[bytes] | None = None
        for d in ("run-systemd", "run-log", "var-log"):
            (root / d).mkdir(parents=True, exist_ok=True)

    def start(self) -> None:
        if os.path.exists(self.socket):
            os.unlink(self.socket)  # left by a stopped journald
        unshare = ["unshare", "-m"] if os.geteuid() == 0 else ["unshare", "-Urm"]
        dirs = [str(self.root / d) for d in ("run-systemd", "run-log", "var-log")]
        args = [*dirs, self.binary, self.namespace]
        self.proc = proc = subprocess.Popen(
            [*unshare, "--propagation", "private", "sh", "-c", SETUP, "sh", *args],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            env={"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "SYSTEMD_LOG_LEVEL": "warning"},
        )
        deadline = time.monotonic() + 10
        while not os.path.exists(self.socket):
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                err = proc.communicate()[1].decode(errors="replace").strip()
                _unavailable(
                    f"standalone systemd-journald did not start ({proc.returncode}): {err}"
                )
            time.sleep(0.01)

    def stop(self) -> None:
        proc, self.proc = self.proc, None
        if proc is None:
            return
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()

    def entries(self, *matches: str) -> list[dict[str, Any]]:
        dirs = (self.root / "run-log", self.root / "var-log")
        files = [f"--file={p}" for d in dirs for p in sorted(d.rglob("*.journal"))]
        if not files:
            return []
        out = subprocess.run(
            ["journalctl", *files, "-o", "json", "--all", "--no-pager", *matches],
            capture_output=True,
            check=True,
            timeout=30,
        ).stdout
        return [json.loads(line) for line in out.splitlines() if line.strip()]

    def wait_for(self, *matches: str, n: int = 1, timeout: float = 10.0) -> list[dict[str, Any]]:
        deadline = time.monotonic() + timeout
        while True:
            got = self.entries(*matches)
            if len(got) >= n or time.monotonic() > deadline:
                assert len(got) == n, f"{len(got)} entries match {matches}, want {n}"
                return got
            time.sleep(0.02)


@pytest.fixture
def journald() -> Iterator[Journald]:
    binary = next((p for p in JOURNALD_PATHS if os.access(p, os.X_OK)), None)
    if binary is None:
        _unavailable("no systemd-journald binary (Debian package: systemd)")
    if shutil.which("journalctl") is None or shutil.which("unshare") is None:
        _unavailable("journalctl or unshare missing (Debian packages: systemd, util-linux)")
    assert binary is not None
    # Not tmp_path: a socket path must fit in 108 bytes (sun_path).
    root = tempfile.mkdtemp(prefix="vcs-journald-", dir="/tmp" if os.path.isdir("/tmp") else None)
    j = Journald(Path(root), binary)
    try:
        j.start()
        yield j
    finally:
        j.stop()
        shutil.rmtree(root, ignore_errors=True)


def test_collision_of_the_daemon_is_one_structured_entry(journald, make_rig):
    rig = make_rig()
    hook = JournalEvents("rig", enabled=True, address=journald.socket)
    rig.daemon.recorder.on_written = hook  # what Daemon wires (core.py)
    warm(rig)
    rig.collide(seconds=0.2)
    [path] = event_files(rig.config.events.dir)
    meta = read_meta(path)
    [e] = journald.wait_for("VCS_EVENT_KIND=collision")
    assert hook.sent == 1 and hook.failed == 0
    assert e["MESSAGE"] == f"rig: collision on joint 2, stop sent: event file {path.resolve()}"
    assert e["MESSAGE_ID"] == MESSAGE_IDS["collision"]
    assert e["PRIORITY"] == "4"
    assert e["SYSLOG_IDENTIFIER"] == "vcs-edge"
    assert e["_TRANSPORT"] == "journal" and e["_PID"] == str(os.getpid())
    assert e["_NAMESPACE"] == journald.namespace
    assert e["VCS_ROBOT"] == "rig"
    assert e["VCS_EVENT_FILE"] == str(path.resolve())
    assert e["VCS_JOINTS"] == "2"
    assert e["VCS_REASON"] == meta["reason"] == "COLLISION"
    assert e["VCS_STOP_SENT"] == "true"
    assert e["VCS_PROFILE"] == "0"
    assert e["VCS_BIAS_GENERATION"] == str(meta["bias_generation"])
    assert float(e["VCS_WALL_TIME"]) == meta["wall_time"]
    assert json.loads(e["VCS_META_JSON"]) == meta  # the whole meta, learning included


def test_fault_is_an_error_entry_with_its_reason(journald, make_rig):
    rig = make_rig()
    rig.daemon.recorder.on_written = JournalEvents("rig", enabled=True, address=journald.socket)
    warm(rig)
    bus_off(rig)
    assert rig.daemon.state is DaemonState.FAULT
    rig.daemon.recorder.flush()
    [e] = journald.wait_for("VCS_ROBOT=rig")
    assert e["VCS_EVENT_KIND"] == "fault-bus" and e["PRIORITY"] == "3"
    assert e["MESSAGE_ID"] == MESSAGE_IDS["fault"]
    assert e["VCS_REASON"] == "FAULT_BUS"
    assert e["MESSAGE"].startswith("rig: fault-bus (FAULT_BUS")
    assert "VCS_JOINTS" not in e  # a fault names no joints


def test_threaded_worker_sends_after_the_file_is_written(journald, tmp_path):
    seen: list[bool] = []
    hook = JournalEvents("r1", enabled=True, address=journald.socket)

    def on_written(path: Path, meta: dict[str, Any]) -> None:
        seen.append(path.exists())
        hook(path, meta)

    rec, worker = _recorder(tmp_path, on_written, threaded=True, robot="r1")
    for i in range(3):
        rec.trigger("would-stop", float(i), float(i), float(i), {"joints": [1, 2]})
    worker.close()
    entries = journald.wait_for("VCS_ROBOT=r1", n=3)
    assert seen == [True] * 3 and worker.failures == 0
    assert [e["VCS_SEQ"] for e in entries] == ["1", "2", "3"]
    assert {e["MESSAGE_ID"] for e in entries} == {MESSAGE_IDS["would-stop"]}
    assert entries[0]["VCS_JOINTS"] == "1,2"


def test_an_entry_too_big_for_a_datagram_goes_through_a_memfd(journald):
    sender = JournalSender(journald.socket)
    calls: list[int] = []
    send_memfd = sender._send_memfd

    def spy(sock: Any, data: bytes) -> None:
        calls.append(len(data))
        send_memfd(sock, data)

    sender._send_memfd = spy  # type: ignore[method-assign]
    big = "x" * (4 << 20)  # above any datagram size (net.core.wmem_max is 208 KiB by default)
    sender.send([("MESSAGE", "big"), ("VCS_TEST", "memfd"), ("VCS_BIG", big)])
    [e] = journald.wait_for("VCS_TEST=memfd")
    assert calls and e["VCS_BIG"] == big


def test_a_stopped_journald_is_counted_and_a_restarted_one_reconnected(journald, tmp_path):
    hook = JournalEvents("r", enabled=True, address=journald.socket)
    hook(tmp_path / "1.npz", {"kind": "collision"})
    journald.wait_for("VCS_EVENT_FILE=" + str(tmp_path / "1.npz"))
    journald.stop()
    hook(tmp_path / "2.npz", {"kind": "collision"})  # nobody listens: counted, not raised
    assert (hook.sent, hook.failed) == (1, 1)
    journald.start()  # a new socket at the same path: the stale connection is replaced
    hook(tmp_path / "3.npz", {"kind": "collision"})
    assert (hook.sent, hook.failed) == (2, 1)
    journald.wait_for("VCS_EVENT_FILE=" + str(tmp_path / "3.npz"))


def _value(v: Any) -> bytes:
    """journalctl's JSON: a string, or a list of bytes when not printable UTF-8."""
    return bytes(v) if isinstance(v, list) else v.encode()


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    values=st.lists(
        st.one_of(
            st.binary(max_size=300),
            st.text(alphabet="ab=\n\r\t é∑", min_size=1, max_size=50).map(str.encode),
        ),
        min_size=1,
        max_size=4,
    )
)
def test_values_round_trip_through_journald(journald, values: list[bytes]):
    tag = uuid.uuid4().hex
    fields: list[tuple[str, str | bytes]] = [("MESSAGE", "rt"), ("VCS_TAG", tag)]
    fields += [(f"VCS_V{i}", v) for i, v in enumerate(values)]
    JournalSender(journald.socket).send(fields)
    [e] = journald.wait_for(f"VCS_TAG={tag}")
    assert [_value(e[f"VCS_V{i}"]) for i in range(len(values))] == values


SHIPPING = Path(__file__).resolve().parents[2] / "configs" / "monitoring" / "shipping"


def _alloy_matches() -> list[str]:
    text = (SHIPPING / "vcs-edge-events.alloy").read_text()
    [matches] = re.findall(r'^\s*matches\s*=\s*"([^"]*)"', text, re.MULTILINE)
    return matches.split()


def _vector_matches() -> list[str]:
    config = yaml.safe_load((SHIPPING / "vcs-edge-events.vector.yaml").read_text())
    include = config["sources"]["vcs_edge_journal"]["include_matches"]
    return [f"{field}={value}" for field, values in include.items() for value in values]


def test_the_shippers_journal_matches_select_the_event_entries_only(journald, tmp_path):
    """The match strings of configs/monitoring/shipping, given to a real journal (sd-journal
    matches: one field's values OR-ed, fields AND-ed, as journalctl and Alloy apply them)."""
    for matches in (_alloy_matches(), _vector_matches()):
        ids = {m.partition("=")[2] for m in matches if m.startswith("MESSAGE_ID=")}
        assert ids == set(MESSAGE_IDS.values())
    hook = JournalEvents("ns12", enabled=True, address=journald.socket)
    hook(tmp_path / "c.npz", {"kind": "collision", "joints": [2]})
    hook(tmp_path / "f.npz", {"kind": "fault-input", "reason": "FAULT_INPUT"})
    sender = JournalSender(journald.socket)
    sender.send([("MESSAGE", "state MONITORING -> COLLISION"), ("SYSLOG_IDENTIFIER", "vcs-edge")])
    other = [("MESSAGE", "other"), ("SYSLOG_IDENTIFIER", "other")]
    sender.send([*other, ("MESSAGE_ID", MESSAGE_IDS["collision"])])
    journald.wait_for("SYSLOG_IDENTIFIER=other")  # the last one sent: all are in
    alloy = journald.entries(*_alloy_matches())
    assert [e["VCS_EVENT_KIND"] for e in alloy] == ["collision", "fault-input"]
    vector = [
        e for e in journald.entries(*_vector_matches()) if e["SYSLOG_IDENTIFIER"] == "vcs-edge"
    ]  # the filter transform's SYSLOG_IDENTIFIER test
    assert [e["VCS_EVENT_FILE"] for e in vector] == [str(tmp_path / n) for n in ("c.npz", "f.npz")]
