"""``vcs-edge top``: the scrape of a real prometheus_client exposition, the rendered screen, the
one-line errors, and the live view in tmux against ``vcs-edge demo --metrics``.

The exposition is made by prometheus_client itself from the catalogue's names (what the exporter
serves), so the parser is tested against the real text format, not a hand-written imitation.
"""

from __future__ import annotations

import http.server
import json
import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from bench.common import free_port
from vcs_edge.cli import main
from vcs_edge.metrics import catalogue as cat
from vcs_edge.metrics.scrape import (
    JointReading,
    ScrapeError,
    fetch,
    normalize_url,
    parse,
    scrape,
    url_for_listen,
)

CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def _need(module: str) -> None:
    """Skip without an optional package on a developer's machine; in CI it must be there."""
    if CI:
        __import__(module)
    else:
        pytest.importorskip(module)


_need("rich")
_need("prometheus_client")

from prometheus_client import CollectorRegistry, Counter, Gauge, generate_latest  # noqa: E402
from prometheus_client.exposition import start_http_server  # noqa: E402
from rich.console import Console  # noqa: E402

from vcs_edge.metrics.view import EventLine, View, bar_style, render  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "vcs_edge" / "data"
DAEMON_STATES = ("STARTING", "IDLE", "MONITORING", "LEARNING", "MUTED", "COLLISION", "FAULT")
SENSITIVITY = ("IDLE", "INIT", "LEARNING", "ADAPT")
MOTION = ("STEADY", "MOVING", "REVERSING", "REVERSING_DM", "IMPULSE")


# --- an exposition made by prometheus_client ------------------------------------------------


def _registry(
    robot: str = "ns12",
    *,
    n_joints: int = 6,
    state: str = "MONITORING",
    ratios: dict[int, float] | None = None,
) -> CollectorRegistry:
    """The catalogue's series of one robot: joint j has |R| = 0.1·j A against S_coll = 1 A."""
    reg = CollectorRegistry()

    def gauge(m: cat.Metric) -> Gauge:
        return Gauge(m.name, m.help, ("robot", *m.labels), registry=reg)

    def counter(m: cat.Metric) -> Counter:
        return Counter(m.name, m.help, ("robot", *m.labels), registry=reg)

    def one_hot(g: Gauge, current: str, states: tuple[str, ...], *labels: str) -> None:
        for s in states:
            g.labels(robot, *labels, s).set(1 if s == current else 0)

    one_hot(gauge(cat.DAEMON_STATE), state, DAEMON_STATES)
    one_hot(gauge(cat.SENSITIVITY_STATE), "IDLE", SENSITIVITY)
    gauge(cat.ARMED).labels(robot).set(1)
    gauge(cat.PROFILE).labels(robot).set(2)
    gauge(cat.BIAS_GENERATION).labels(robot).set(3)
    counter(cat.COLLISIONS).labels(robot).inc(1 if state == "COLLISION" else 0)
    counter(cat.STOPS_SENT).labels(robot).inc(4)
    counter(cat.FAULTS).labels(robot, "bus").inc(1)
    info = Gauge(cat.BUILD.series, cat.BUILD.help, ("robot", *cat.BUILD.labels), registry=reg)
    info.labels(robot, "0.1.0", "compiled", "abc").set(1)
    per_joint = {
        m: gauge(m)
        for m in (
            cat.RESIDUE,
            cat.THRESHOLD,
            cat.RATIO,
            cat.PEAK_RATIO,
            cat.COLL_IDENT,
            cat.APPLIED_BIAS,
            cat.MODEL_ERROR,
        )
    }
    motion = gauge(cat.MOTION)
    ratios = ratios or {}
    for j in range(1, n_joints + 1):
        r = ratios.get(j, 0.1 * j)
        values = {
            cat.RESIDUE: r,
            cat.THRESHOLD: 1.0,
            cat.RATIO: r,
            cat.PEAK_RATIO: r + 0.05,
            cat.COLL_IDENT: 0.01 * j,
            cat.APPLIED_BIAS: 0.15,
            cat.MODEL_ERROR: 0.002 * j,
        }
        for m, v in values.items():
            per_joint[m].labels(robot, str(j)).set(v)
        one_hot(motion, "MOVING" if j % 2 else "STEADY", MOTION, str(j))
    return reg


def _text(reg: CollectorRegistry) -> str:
    return generate_latest(reg).decode()


@pytest.fixture
def loopback() -> Iterator[Callable[[Any], str]]:
    """Keep a started loopback HTTP server until the test ends (then shut it); its metrics URL."""
    servers: list[Any] = []

    def keep(server: Any) -> str:
        servers.append(server)
        return f"http://127.0.0.1:{server.server_port}/metrics"

    yield keep
    for server in servers:
        server.shutdown()
        server.server_close()


@pytest.fixture
def serve(loopback: Callable[[Any], str]) -> Callable[[CollectorRegistry], str]:
    """Serve a registry over HTTP on a loopback port, as the exporter does; gives its URL."""

    def start(reg: CollectorRegistry) -> str:
        server, _thread = start_http_server(0, addr="127.0.0.1", registry=reg)
        return loopback(server)

    return start


@pytest.fixture
def serve_body(loopback: Callable[[Any], str]) -> Callable[[int, bytes], str]:
    """An HTTP server that answers every GET with a fixed status and body (not an exporter)."""

    def start(status: int, body: bytes) -> str:
        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                self.send_response(status)
                self.send_header("Content-Type", "text/html")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args: Any) -> None:
                pass

        server = http.server.HTTPServer(("127.0.0.1", 0), Handler)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        return loopback(server)

    return start


# --- parsing ---------------------------------------------------------------------------------


def test_parse_reads_every_field_of_a_real_exposition() -> None:
    snap = parse(_text(_registry(state="COLLISION")), robot="ns12", taken_at=123.0)
    assert snap.robot == "ns12" and snap.taken_at == 123.0
    assert snap.daemon_state == "COLLISION"
    assert snap.armed is True
    assert snap.sensitivity == "IDLE"
    assert (snap.profile, snap.bias_generation) == (2, 3)
    assert (snap.collisions, snap.stops_sent) == (1.0, 4.0)  # counters: the _total series
    assert snap.version == "0.1.0"
    assert [j.joint for j in snap.joints] == [1, 2, 3, 4, 5, 6]
    j3 = snap.joints[2]
    assert j3.residue == pytest.approx(0.3) and j3.threshold == 1.0
    assert j3.ratio == pytest.approx(0.3) and j3.peak_ratio == pytest.approx(0.35)
    assert j3.coll_ident == pytest.approx(0.03) and j3.applied_bias == pytest.approx(0.15)
    assert j3.model_error == pytest.approx(0.006)
    assert j3.motion == "MOVING" and snap.joints[1].motion == "STEADY"


def test_parse_orders_joints_numerically() -> None:
    snap = parse(_text(_registry(n_joints=12)))
    assert [j.joint for j in snap.joints] == list(range(1, 13))  # not 1, 10, 11, 12, 2, ...


def test_parse_takes_the_only_robot_and_checks_a_named_one() -> None:
    assert parse(_text(_registry("cell7"))).robot == "cell7"
    with pytest.raises(ScrapeError, match="exports robot cell7, not ns12") as info:
        parse(_text(_registry("cell7")), robot="ns12")
    assert info.value.reachable  # something answered: a wrong port, not a restarting daemon


def test_parse_of_two_robots_needs_the_name() -> None:
    both = CollectorRegistry()  # one exposition of two robots, as a multi-robot exporter would
    both.register(_registry("a"))
    both.register(_registry("b", state="FAULT"))
    text = _text(both)
    with pytest.raises(ScrapeError, match=r"several robots \(a, b\)"):
        parse(text)
    assert parse(text, robot="b").daemon_state == "FAULT"
    assert parse(text, robot="a").daemon_state == "MONITORING"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("<html><body>It works!</body></html>\n", "not a Prometheus text exposition"),
        ("metric value not-a-number\n", "not a Prometheus text exposition"),
        ("", "exports no vcs_edge metrics"),
        ("# HELP up x\n# TYPE up gauge\nup 1\n", "exports no vcs_edge metrics"),
    ],
)
def test_parse_errors_are_one_line(text: str, message: str) -> None:
    with pytest.raises(ScrapeError, match=message) as info:
        parse(text)
    assert "\n" not in str(info.value)


def test_bar_fill_prefers_the_exported_ratio_and_falls_back_on_residue() -> None:
    assert JointReading(1, residue=0.5, threshold=1.0, ratio=0.7).fill == 0.7
    assert JointReading(1, residue=-0.5, threshold=2.0).fill == 0.25
    assert JointReading(1, residue=0.5, threshold=0.0).fill is None
    assert JointReading(1).fill is None


def test_urls() -> None:
    assert normalize_url("127.0.0.1:9731") == "http://127.0.0.1:9731/metrics"
    assert normalize_url("http://h:1/") == "http://h:1/metrics"
    assert normalize_url("http://h:1/other") == "http://h:1/other"
    with pytest.raises(ValueError):
        normalize_url("ftp://h:1/metrics")
    assert url_for_listen(("0.0.0.0", cat.DEFAULT_PORT)) == "http://127.0.0.1:9731/metrics"
    assert url_for_listen(("::", 9732)) == "http://[::1]:9732/metrics"


# --- fetching ---------------------------------------------------------------------------------


def test_scrape_of_a_served_registry(serve: Callable[[CollectorRegistry], str]) -> None:
    snap = scrape(serve(_registry()), robot="ns12")
    assert snap.daemon_state == "MONITORING" and len(snap.joints) == 6


def test_fetch_refused() -> None:
    with pytest.raises(ScrapeError, match=r"^connection refused$") as info:
        fetch(f"http://127.0.0.1:{free_port()}/metrics", timeout=1.0)
    assert not info.value.reachable


def test_fetch_timeout() -> None:
    with socket.socket() as listener:  # accepts (the kernel's backlog), never answers
        listener.bind(("127.0.0.1", 0))
        listener.listen(1)
        port = listener.getsockname()[1]
        t0 = time.monotonic()
        with pytest.raises(ScrapeError, match=r"^timed out after 0.3 s$"):
            fetch(f"http://127.0.0.1:{port}/metrics", timeout=0.3)
        assert time.monotonic() - t0 < 2.0


def test_fetch_http_error_and_a_web_page(serve_body: Callable[[int, bytes], str]) -> None:
    with pytest.raises(ScrapeError, match=r"^HTTP 404 Not Found$"):
        fetch(serve_body(404, b"nope"))
    with pytest.raises(ScrapeError, match="not a Prometheus text exposition"):
        scrape(serve_body(200, b"<html><body>router login</body></html>\n"))


# --- the screen -------------------------------------------------------------------------------


def _screen(view: View, *, live: bool = False, styles: bool = False) -> str:
    console = Console(
        record=True, width=160, force_terminal=styles, color_system="standard" if styles else None
    )
    console.print(render(view, live=live))
    return console.export_text(styles=styles)


def test_render_shows_header_joints_and_events() -> None:
    snap = parse(_text(_registry(state="COLLISION")), taken_at=time.time())
    events = [
        EventLine(1_700_000_000.0, "would-stop", (2,), "COLLISION", "a.npz"),
        EventLine(1_700_000_100.0, "collision", (2, 5), "COLLISION", "b.npz"),
    ]
    text = _screen(
        View(endpoint="http://x:1/metrics", snapshot=snap, events=events, events_dir="/ev")
    )
    assert "robot ns12" in text and "daemon COLLISION" in text and "armed yes" in text
    assert "sensitivity IDLE" in text and "profile 2" in text and "bias generation 3" in text
    assert "collisions 1" in text and "stops sent 4" in text
    assert "endpoint http://x:1/metrics" in text
    rows = {int(m[1]): m[0] for m in re.finditer(r"^│\s+(\d+)\s+.*$", text, re.MULTILINE)}
    assert sorted(rows) == [1, 2, 3, 4, 5, 6]
    # joint 3: ratio 0.30, |R| 0.300 A, S_coll 1.000 A, peak 0.35, MOVING, learned, applied, m̂err
    assert re.search(
        r"0\.30\s+0\.300\s+1\.000\s+0\.35\s+MOVING\s+0\.030\s+0\.150\s+0\.006", rows[3]
    )
    assert "STEADY" in rows[2]
    assert re.search(r"collision\s+2,5\s+COLLISION\s+b\.npz", text)
    assert "would-stop" in text
    assert "Ctrl-C quits" not in text  # --once: no live hints


def test_render_bar_is_red_above_0_8() -> None:
    assert bar_style(0.81) == "red" and bar_style(0.8) == "green" and bar_style(None) == "green"
    snap = parse(_text(_registry(ratios={1: 0.5, 2: 0.9, 3: 1.7})))
    text = _screen(View(endpoint="e", snapshot=snap), styles=True)
    rows = {int(m[1]): m[0] for m in re.finditer(r"^│\s+(\d+)\s+.*$", text, re.MULTILINE)}
    red, green = "\x1b[31m", "\x1b[32m"
    assert green in rows[1] and red not in rows[1]
    assert red in rows[2]
    assert red in rows[3] and "1.70" in rows[3]  # a trip: the bar is full, the number says more


def test_render_unreachable_keeps_the_events() -> None:
    events = [EventLine(None, "damaged", name="x.npz")]
    view = View(
        endpoint="http://127.0.0.1:9/metrics",
        error="connection refused",
        robot="ns12",
        last_ok=1_700_000_000.0,
        events=events,
        events_dir="/ev",
    )
    text = _screen(view, live=True)
    assert "endpoint unreachable: connection refused" in text
    assert "last good scrape" in text and "retrying" in text
    assert "robot ns12" in text and "daemon UNKNOWN" in text
    assert "damaged" in text and "Ctrl-C quits" in text
    wrong = View(endpoint="e", error="the endpoint exports robot a, not b", reachable=True)
    assert "endpoint unusable: the endpoint exports robot a, not b" in _screen(wrong)


# --- the command ------------------------------------------------------------------------------


def _write_events(directory: Path, n: int) -> None:
    import numpy as np

    directory.mkdir(parents=True, exist_ok=True)
    for i in range(1, n + 1):
        meta = {"kind": "collision" if i == n else "fault-input_loss", "wall_time": 1.7e9 + i}
        meta |= {"joints": [i % 6 + 1], "reason": "COLLISION" if i == n else "INPUT_LOSS"}
        np.savez(
            directory / f"20231114T2213{i:02d}.000Z-{i:04d}-{meta['kind']}.npz",
            meta=json.dumps(meta),
        )
    (directory / "20231114T221399.000Z-9999-collision.npz").write_bytes(b"not a zip")


def test_once_against_a_served_registry(
    serve: Callable[[CollectorRegistry], str],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("COLUMNS", raising=False)  # --once into a pipe: ONCE_WIDTH (xdist sets 80)
    _write_events(tmp_path / "events", 7)
    url = serve(_registry())
    code = main(["top", "--url", url, "--events-dir", str(tmp_path / "events"), "--once"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "daemon MONITORING" in out and url in out
    assert len(re.findall(r"^│\s+\d\s+━", out, re.MULTILINE)) >= 1
    # The last 5 files: 3 faults, the collision, and a damaged one (listed, not fatal).
    kinds = re.findall(r"^│\s+\S+ \S+\s+(\S+)\s+\S+\s+\S+\s+\S+\.npz", out, re.MULTILINE)
    assert kinds == ["fault-input_loss"] * 3 + ["collision"]
    assert re.search(r"^│\s+\?\s+damaged\s.*9999-collision\.npz", out, re.MULTILINE)


def test_once_with_the_config_metrics_section(
    serve: Callable[[CollectorRegistry], str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url = serve(_registry())
    port = int(url.split(":")[2].split("/")[0])
    yaml = _config(tmp_path, f'metrics: {{listen: "127.0.0.1:{port}"}}\n')
    _write_events(tmp_path / "events", 1)
    code = main(["top", "--config", str(yaml), "--once"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "robot ns12" in out and "daemon MONITORING" in out and "collision" in out


def _config(tmp_path: Path, extra: str) -> Path:
    shutil.copy(DATA / "vcs_edge.dbc", tmp_path / "vcs_edge.dbc")
    text = (DATA / "ns12.yaml").read_text()
    text = text.replace("\nevents:\n", f"\nevents:\n  dir: {tmp_path / 'events'}\n", 1)
    path = tmp_path / "robot.yaml"
    path.write_text(text + extra)
    return path


def test_config_without_metrics_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["top", "--config", str(_config(tmp_path, "")), "--once"])
    err = capsys.readouterr().err
    assert code == 2
    assert "metrics.listen is not set" in err and "--url" in err
    assert len(err.strip().splitlines()) == 1


def test_config_of_another_robot_is_refused(
    serve: Callable[[CollectorRegistry], str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url = serve(_registry("cell7"))
    code = main(["top", "--config", str(_config(tmp_path, "")), "--url", url, "--once"])
    err = capsys.readouterr().err
    assert code == 3
    assert (
        err.strip() == "vcs-edge top: error: endpoint unusable: the endpoint exports robot "
        "cell7, not ns12"
    )


def test_once_unreachable_exits_3_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["top", "--url", f"127.0.0.1:{free_port()}", "--once"])
    out, err = capsys.readouterr()
    assert code == 3
    assert err.strip() == "vcs-edge top: error: endpoint unreachable: connection refused"
    assert "Traceback" not in out + err
    assert "endpoint unreachable: connection refused" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        ([], "give --config ROBOT.yaml or --url URL"),
        (["--url", "ftp://x/metrics"], "--url: not an http URL"),
        (["--url", "h:1", "--interval", "0"], "--interval must be at least"),
    ],
)
def test_usage_errors(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["top", *argv]) == 2
    assert message in capsys.readouterr().err


def test_without_rich_it_says_install_the_extra(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for name in [m for m in sys.modules if m == "rich" or m.startswith("rich.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "rich", None)  # import rich -> ImportError
    monkeypatch.setitem(sys.modules, "rich.console", None)
    assert main(["top", "--url", "127.0.0.1:1", "--once"]) == 3
    err = capsys.readouterr().err
    assert "install vcs-edge[top]" in err and len(err.strip().splitlines()) == 1


def test_live_refreshes_survives_the_endpoint_going_and_exits_0_on_ctrl_c(
    serve: Callable[[CollectorRegistry], str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The loop in-process: the endpoint dies after two frames; the view keeps going; ^C is 0."""
    from vcs_edge.cli import top

    url = serve(_registry())
    views: list[View] = []
    real_read = top.Reader.read

    def read(self: top.Reader) -> View:
        if len(views) == 2:
            self.url = f"http://127.0.0.1:{free_port()}/metrics"  # the daemon went away
        if len(views) == 4:
            raise KeyboardInterrupt
        views.append(real_read(self))
        return views[-1]

    monkeypatch.setattr(top.Reader, "read", read)
    assert main(["top", "--url", url, "--interval", "0.05"]) == 0
    assert [v.error for v in views[:2]] == [None, None]
    assert views[2].error == "connection refused" and views[2].last_ok is not None


# --- the live view in tmux, against the demo ------------------------------------------------

JOINT_ROW = re.compile(r"^│\s+(\d+)\s{2}", re.MULTILINE)
HEADER_STATE = re.compile(r"daemon (\w+)")


def _tmux(sock: Path, *args: str) -> str:
    result = subprocess.run(
        ["tmux", "-S", str(sock), *args], capture_output=True, text=True, timeout=10
    )
    if result.returncode != 0:
        raise AssertionError(f"tmux {' '.join(args)}: {result.stderr.strip()}")
    return result.stdout


def test_top_in_tmux_against_the_demo() -> None:
    """The issue's test: the demo serves its metrics at real pace; top runs in a 160x50 tmux
    window; the screen is read with capture-pane until the collision has been shown."""
    if shutil.which("tmux") is None:
        if CI:
            pytest.fail("tmux is missing (CI must install it)")
        pytest.skip("tmux is not installed")
    _need("mujoco")
    port = free_port()
    with tempfile.TemporaryDirectory(prefix="vcs-top-") as tmp:  # short: a socket path
        sock, out = Path(tmp) / "tmux.sock", Path(tmp) / "demo"
        py = [sys.executable, "-m", "vcs_edge"]
        demo = [*py, "demo", "--metrics", f"127.0.0.1:{port}", "--pace", "1", "--hold", "30"]
        demo += ["--out-dir", str(out), "--no-plot"]
        # as the engineer runs it: the robot's YAML, its metrics.listen and events.dir (the
        # demo writes its events to OUT/events); robot.name is the demo's, ns12
        yaml_dir = Path(tmp) / "robot"
        yaml_dir.mkdir()
        robot = _config(yaml_dir, f'metrics:\n  listen: "127.0.0.1:{port}"\n')
        text = robot.read_text().replace(str(yaml_dir / "events"), str(out / "events"))
        robot.write_text(text)
        view = [*py, "top", "--config", str(robot), "--interval", "0.25"]
        try:
            _tmux(sock, "-f", os.devnull, "new-session", "-d", "-s", "vcs", "-x", "160",
                  "-y", "50", "-n", "demo", "sleep 600")  # fmt: skip
            _tmux(sock, "set-option", "-g", "remain-on-exit", "on")  # keep a failed pane to read
            # new windows of a session with no client attached start at default-size
            _tmux(sock, "set-option", "-g", "default-size", "160x50")
            # top's exit status goes to a file: tmux's own pane_dead_status is not always set
            # (tmux 3.3a). The shell catches the Ctrl-C (a handler, not an ignore, so that top
            # still gets it) and lives on to write the status.
            status = Path(tmp) / "top.status"
            shell = f"trap true INT; {shlex.join(view)}; echo $? > {shlex.quote(str(status))}"
            _tmux(sock, "respawn-pane", "-k", "-t", "vcs:demo", shlex.join(demo))
            _tmux(sock, "new-window", "-d", "-t", "vcs:", "-n", "top", shell)
            _watch(sock, status)
        finally:
            subprocess.run(["tmux", "-S", str(sock), "kill-server"], capture_output=True)


def _watch(sock: Path, status: Path) -> None:
    def capture(window: str) -> str:
        return _tmux(sock, "capture-pane", "-p", "-t", f"vcs:{window}")

    assert _tmux(sock, "display", "-p", "-t", "vcs:top", "#{window_width}x#{window_height}") \
        .strip() == "160x50"  # fmt: skip
    states: set[str] = set()
    tables: set[str] = set()
    full_rows = collision_shown = False
    screen = ""
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        screen = capture("top")
        header = HEADER_STATE.search(screen)
        if header and header[1] != "UNKNOWN":
            states.add(header[1])
        rows = JOINT_ROW.findall(screen)
        if sorted(map(int, rows)) == [1, 2, 3, 4, 5, 6]:
            full_rows = True
            tables.add("\n".join(m for m in screen.splitlines() if JOINT_ROW.match(m)))
        if "daemon COLLISION" in screen and re.search(r"\scollision\s+\d", screen):
            collision_shown = True
            if full_rows and len(tables) >= 3:
                break
        time.sleep(0.3)
    where = f"\n--- top:\n{screen}\n--- demo:\n{capture('demo')}"
    assert states, "the header never showed a daemon state" + where
    assert states & {"IDLE", "LEARNING", "MONITORING"}, f"states seen: {states}" + where
    assert full_rows, "never a row for each of the 6 joints" + where
    assert len(tables) >= 3, "the joint table did not refresh" + where
    assert collision_shown, "the collision (state and event) never appeared" + where
    # Ctrl-C ends the view cleanly: exit status 0.
    _tmux(sock, "send-keys", "-t", "vcs:top", "C-c")
    for _ in range(100):
        if status.exists() and status.read_text().strip():
            break
        time.sleep(0.1)
    code = status.read_text().strip() if status.exists() else "(no exit status)"
    assert code == "0", f"top after Ctrl-C: exit {code}\n--- its pane:\n{capture('top')}" + where
