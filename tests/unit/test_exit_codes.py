"""The README's exit-code table, command by command: ordinary user mistakes are 2 with one line,
the environment 3, never an internal error (1)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vcs_edge.cli import main

ROOT = Path(__file__).resolve().parents[2]
NS12 = str(ROOT / "configs" / "ns12.yaml")


def _one_line_error(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"vcs-edge {command}: error: "), err
    return err


def test_a_garbage_blf_is_bad_input(tmp_path, capsys):
    blf = tmp_path / "x.blf"
    blf.write_bytes(os.urandom(2000))
    assert main(["replay", str(blf), "--config", NS12]) == 2
    assert str(blf) in _one_line_error(capsys, "replay")


def test_plot_to_an_unknown_image_format(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    event = tmp_path / "e.npz"
    np.savez(event, a=np.zeros(3))
    assert main(["plot", str(event), "--out", str(tmp_path / "x.xyz")]) == 2
    assert "cannot draw a .xyz" in _one_line_error(capsys, "plot")


def test_plot_a_non_event_npz_gives_no_numpy_advice(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    event = tmp_path / "o.npz"
    np.savez(event, a=np.array([{"x": 1}], dtype=object))
    assert main(["plot", str(event), "--out", str(tmp_path / "x.png")]) == 2
    err = _one_line_error(capsys, "plot")
    assert "not a vcs-edge event file" in err and "allow_pickle" not in err


def test_command_without_a_daemon_is_the_environment(capsys):
    rc = main(["command", "adapt", "--config", NS12, "--interface", "virtual", "--channel",
               "vcs-edge-nobody-here", "--timeout", "0.05"])
    assert rc == 3
    assert "no status frame" in _one_line_error(capsys, "command")


def test_a_closed_pipe_exits_2_with_one_line():
    example = ROOT / "configs" / "example-left-right-eos.csv"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        f"set -o pipefail; {sys.executable} -m vcs_edge replay {example} --json --rearm 0 "
        "| head -c 1 >/dev/null",
        shell=True, capture_output=True, text=True, env=env, timeout=120, executable="/bin/bash",
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "vcs-edge replay: error: the output was closed before the end (broken pipe)"
    ]
