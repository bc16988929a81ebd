"""`vcs-edge simulate`, the CSV format, the shipped models, and the lazy MuJoCo import."""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from vcs_edge.cli import simulate
from vcs_edge.errors import ConfigError
from vcs_edge.sim import SCENARIOS
from vcs_edge.sim.csvout import format_row, header
from vcs_edge.sim.dh import ARMS, MODELS_DIR, arm_xml, dh_forward
from vcs_edge.sim.simulation import SimSample


def _simulate(*argv: str) -> int:
    # the subcommand alone: vcs_edge.cli.main also loads the other subcommands
    parser = argparse.ArgumentParser(prog="vcs-edge")
    simulate.add_subparser(parser.add_subparsers())
    args = parser.parse_args(["simulate", *argv])
    return int(args.func(args))


SHORT = ("--rate", "250", "--duration", "1.2", "--set", "collision_cycle=0")


def test_simulate_writes_the_replay_csv_columns(tmp_path: Path) -> None:
    out = tmp_path / "run.csv"
    assert _simulate("--scenario", "paper-left-right-eos", "--out", str(out), *SHORT) == 0
    with out.open() as f:
        rows = list(csv.DictReader(f))
    expected = (
        ["t"]
        + [f"i_{j}" for j in range(1, 7)]
        + [f"idm_{j}" for j in range(1, 7)]
        + ["cycle_start", "contact", "contact_force"]
        + [f"q_{j}" for j in range(1, 7)]
        + [f"qd_{j}" for j in range(1, 7)]
    )
    assert list(rows[0]) == expected
    assert len(rows) == 300
    assert rows[0]["cycle_start"] == "1" and rows[1]["cycle_start"] == "0"
    contact = [r for r in rows if r["contact"] == "1"]
    assert contact and float(contact[0]["t"]) == pytest.approx(0.9, abs=0.004)
    assert all(float(r["contact_force"]) == 0.0 for r in rows if r["contact"] == "0")


def test_same_arguments_give_byte_identical_csv(tmp_path: Path) -> None:
    a, b, c = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    _simulate("--scenario", "paper-top-bottom-nr", "--out", str(a), "--seed", "7", *SHORT)
    _simulate("--scenario", "paper-top-bottom-nr", "--out", str(b), "--seed", "7", *SHORT)
    _simulate("--scenario", "paper-top-bottom-nr", "--out", str(c), "--seed", "8", *SHORT)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_flags_reach_the_simulation(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "free.csv"
    _simulate(
        "--scenario",
        "paper-left-right-eos",
        "--no-collision",
        "--summary",
        "--out",
        str(out),
        *SHORT,
    )
    summary = json.loads(capsys.readouterr().err.strip().splitlines()[-1])
    assert summary["first_contact_t"] is None and summary["peak_force"] == 0.0
    _simulate(
        "--scenario",
        "paper-left-right-eos",
        "--stop-at",
        "1.0",
        "--summary",
        "--out",
        str(out),
        *SHORT,
    )
    summary = json.loads(capsys.readouterr().err.strip().splitlines()[-1])
    assert summary["stop_t"] == pytest.approx(1.0)
    assert summary["detection_time"] == pytest.approx(1.0 - summary["first_contact_t"])
    _simulate(
        "--scenario",
        "paper-left-right-eos",
        "--force-ramp",
        "50",
        "--summary",
        "--out",
        str(out),
        *SHORT,
    )
    summary = json.loads(capsys.readouterr().err.strip().splitlines()[-1])
    assert summary["peak_force"] == pytest.approx(50.0 * (1.2 - 0.9), abs=1.0)


def test_list_scenarios_names_every_preset(capsys: pytest.CaptureFixture[str]) -> None:
    assert _simulate("--list-scenarios") == 0
    listing = capsys.readouterr().out
    for name in SCENARIOS:
        assert name in listing


def test_bad_input_raises_config_errors() -> None:
    with pytest.raises(ConfigError, match="unknown scenario"):
        _simulate("--scenario", "nope", "--duration", "0.1")
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        _simulate("--set", "collision_cycle")
    with pytest.raises(ConfigError, match="unknown override"):
        _simulate("--set", "warp=9")
    with pytest.raises(ConfigError, match="--duration"):
        _simulate("--duration", "-1")


def test_row_format_is_fixed_and_signs_of_zero_are_normalised() -> None:
    sample = SimSample(
        t=1.5,
        measured=(1.23456, -0.00001) + (0.0,) * 4,
        feedforward=(0.0,) * 6,
        cycle_start=True,
        contact=False,
        contact_force=0.0,
        q=(-0.0000001,) + (0.0,) * 5,
        qd=(2.0,) + (0.0,) * 5,
    )
    row = format_row(sample).split(",")
    assert len(row) == len(header(6))
    assert row[0] == "1.500000"
    assert row[1:3] == ["1.2346", "0.0000"]
    assert row[13:16] == ["1", "0", "0.00"]
    assert row[16] == "0.000000" and row[22] == "2.00000"


@pytest.mark.parametrize("name", sorted(ARMS))
def test_shipped_models_match_their_dh_tables(name: str) -> None:
    arm = ARMS[name]
    path = MODELS_DIR / f"{name}.xml"
    assert path.read_text(encoding="utf-8") == arm_xml(arm), "regenerate: python -m vcs_edge.sim.dh"
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(5)
    site = model.site("flange").id
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, 6)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        pose = dh_forward(arm, q)
        np.testing.assert_allclose(data.site_xpos[site], pose[:3, 3], atol=1e-12)
        np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3), pose[:3, :3], atol=1e-12)


def _python(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=Path(__file__).resolve().parents[2],
    )


def test_importing_the_cli_and_the_package_does_not_import_mujoco() -> None:
    done = _python(
        "import sys, vcs_edge.cli.simulate, vcs_edge.sim; print('mujoco' in sys.modules)"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"


def test_missing_mujoco_gives_the_install_hint() -> None:
    done = _python(
        "import sys; sys.modules['mujoco'] = None\n"
        "from vcs_edge.sim import Simulation, SimDependencyError\n"
        "try:\n"
        "    Simulation.from_scenario('paper-left-right-eos')\n"
        "except SimDependencyError as exc:\n"
        "    print(exc)\n"
    )
    assert done.returncode == 0, done.stderr
    assert "install the 'sim' extra" in done.stdout
