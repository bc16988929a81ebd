"""``vcs_edge.plot`` and ``vcs-edge plot``: the figure of an event file written by the daemon."""

from __future__ import annotations

import io
import struct
import sys
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import replace
from pathlib import Path

import can
import pytest

from vcs_edge.cli import main
from vcs_edge.config import load_config
from vcs_edge.daemon import Daemon, IoWorker
from vcs_edge.errors import InputError
from vcs_edge.eventfile import event_files

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def event_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A collision event from a real Daemon: steady currents, a learning, then a 5 A step."""
    tmp = tmp_path_factory.mktemp("plot")
    base = load_config(CONFIGS / "ns12.yaml")
    config = replace(
        base,
        state=replace(base.state, dir=tmp / "state"),
        events=replace(base.events, dir=tmp / "events", pre_s=1.5, post_s=0.2),
    )
    sent: list[can.Message] = []
    daemon = Daemon(config, sent.append, worker=IoWorker(threaded=False))
    daemon.start(0.0)
    codec = config.codec()
    daemon.pipeline.request_adapt()
    period = 0.001
    for k in range(3000):
        t = k * period
        wave = 0.4 * ((k // 250) % 2)  # a square wave: steady, moving, reversing phases
        measured = [1.0 + wave + 0.01 * ((k * 7 + j) % 5) for j in range(6)]
        if k >= 2500:
            measured[1] += 5.0
        for msg in codec.encode_cycle(
            measured, [1.0 + wave] * 6, counter=k, armed=True, cycle_start=k % 500 == 0, t=t
        ):
            daemon.handle_message(msg, t)
        daemon.poll(t)
    daemon.shutdown(3.0)
    (path,) = event_files(config.events.dir)
    return path


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG
    width, height = struct.unpack(">II", data[16:24])  # IHDR
    return width, height


def test_plot_event_writes_a_png_of_plausible_size(event_file: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from vcs_edge.plot import plot_event

    out = plot_event(event_file, tmp_path / "sub" / "event.png", marks={"contact": 2.5})
    assert out == tmp_path / "sub" / "event.png"
    width, height = _png_size(out)
    assert 1000 <= width <= 2000 and 700 <= height <= 1600  # 6 joint rows and the zoom column
    assert out.stat().st_size > 30_000


def test_plot_cli_default_out_and_joint_selection(event_file: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    copy = tmp_path / "ev.npz"
    copy.write_bytes(event_file.read_bytes())
    buffer = io.StringIO()
    with redirect_stdout(buffer):
        assert main(["plot", str(copy), "--joints", "2"]) == 0
    assert buffer.getvalue().strip() == str(tmp_path / "ev.png")
    _, one_height = _png_size(tmp_path / "ev.png")
    out = tmp_path / "all.png"
    with redirect_stdout(io.StringIO()):
        assert main(["plot", str(copy), "--out", str(out)]) == 0
    assert _png_size(out)[1] > one_height  # more joint rows, taller figure


def test_plot_rejects_bad_input(event_file: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from vcs_edge.plot import plot_event

    with pytest.raises(InputError, match="no such event file"):
        plot_event(tmp_path / "missing.npz", tmp_path / "x.png")
    junk = tmp_path / "junk.npz"
    junk.write_text("not an npz")
    with pytest.raises(InputError, match="not a vcs-edge event file"):
        plot_event(junk, tmp_path / "x.png")
    with pytest.raises(InputError, match="joint 7"):
        plot_event(event_file, tmp_path / "x.png", joints=[7])
    err = io.StringIO()
    with redirect_stderr(err):
        assert main(["plot", str(event_file), "--joints", "a,b"]) == 2
    assert "--joints" in err.getvalue()


def test_plot_without_matplotlib_says_which_extra(
    event_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    for name in list(sys.modules):
        if name == "matplotlib" or name.startswith("matplotlib."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    err = io.StringIO()
    with redirect_stderr(err):
        code = main(["plot", str(event_file), "--out", str(tmp_path / "x.png")])
    assert code == 3  # a missing extra is the environment (the README's exit-code table)
    assert "install the 'plot' extra" in err.getvalue()
    assert not (tmp_path / "x.png").exists()
