"""Robot YAML configs: the shipped ones load, every error names file, line and key path."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from vcs_edge.cli import main
from vcs_edge.config import Mode, Reaction, load_config
from vcs_edge.errors import ConfigError
from vcs_edge.pipeline import Pipeline

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

HEAD = f"""\
robot:
  joints: 6
bus:
  interface: virtual
  channel: x
dbc: {CONFIGS / "vcs_edge.dbc"}
"""


def write(tmp_path: Path, body: str, head: str = HEAD) -> Path:
    path = tmp_path / "robot.yaml"
    path.write_text(head + textwrap.dedent(body))
    return path


def error(tmp_path: Path, body: str, head: str = HEAD) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, body, head))
    return info.value


@pytest.mark.parametrize("name", ["ns12.yaml", "cia402_example.yaml"])
def test_shipped_configs_load(name):
    config = load_config(CONFIGS / name)
    assert config.n_joints == 6
    assert config.mode is Mode.PROTECT
    assert config.dbc_path.is_file()
    assert len(config.config_hash) == 16
    assert config.detector.alpha == pytest.approx(1.05)


def test_cia402_mapping_is_permille_of_rated_current():
    config = load_config(CONFIGS / "cia402_example.yaml")
    assert config.spec.measured[0].signal == "CurrentActual"
    assert config.spec.measured[0].scale == pytest.approx(12.5 / 1000)
    assert config.spec.feedforward[2].signal == "TorqueOffset"
    assert config.spec.feedforward[2].scale == pytest.approx(-8.0 / 1000)
    assert config.spec.cycle_counters == ()  # paired by time window


def test_minimal_config_takes_defaults(tmp_path):
    config = load_config(write(tmp_path, ""))
    assert config.protocol.stop_repeats == 3 and config.protocol.status_rate_hz == 20
    assert config.supervision.input_loss_reaction is Reaction.STOP
    assert config.events.pre_s == 2.0 and config.events.post_s == 0.5
    assert config.state.coll_bias_max_a == 10.0
    assert config.detector == load_config(write(tmp_path, "detector: {}\n")).detector


def test_pairing_max_jump_and_send_failures_fault(tmp_path):
    config = load_config(write(tmp_path, ""))
    assert config.pairing.max_jump == 1  # PairingConfig's default
    assert config.supervision.send_failures_fault == 3
    body = "pairing: {max_jump: 31}\nsupervision: {send_failures_fault: 5}\n"
    config = load_config(write(tmp_path, body))
    assert config.pairing.max_jump == 31  # M/2 − 1 for the 6-bit cycle counter
    assert config.supervision.send_failures_fault == 5
    assert Pipeline.from_config(config).pairer.config.max_jump == 31


def test_relative_paths_are_relative_to_the_yaml(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "r.dbc").write_bytes((CONFIGS / "vcs_edge.dbc").read_bytes())
    path = tmp_path / "sub" / "r.yaml"
    path.write_text(
        "robot: {joints: 2}\nbus: {interface: virtual, channel: x}\ndbc: r.dbc\nstate: {dir: st}\n"
    )
    config = load_config(path)
    assert config.dbc_path == (tmp_path / "sub" / "r.dbc").resolve()
    assert config.state.dir == (tmp_path / "sub" / "st").resolve()
    assert config.events.dir == config.state.dir / "events"


def test_state_dir_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("STATE_DIRECTORY", str(tmp_path / "sd"))
    assert load_config(write(tmp_path, "")).state.dir == tmp_path / "sd"
    config = load_config(write(tmp_path, "state: {dir: '${STATE_DIRECTORY}/x'}\n"))
    assert config.state.dir == tmp_path / "sd" / "x"
    monkeypatch.delenv("STATE_DIRECTORY")
    err = error(tmp_path, "state: {dir: '$STATE_DIRECTORY'}\n")
    assert (err.line, err.key) == (7, "state.dir") and "not set" in err.message


@pytest.mark.parametrize(
    ("body", "line", "key", "words"),
    [
        ("colour: red\n", 7, "colour", "unknown key"),
        ("detector:\n  alpha: 0.9\n", 8, "detector.alpha", "expected a number ≥ 1"),
        ("detector:\n  alpah: 1.1\n", 8, "detector.alpah", "did you mean 'alpha'"),
        ("detector:\n  learning_cycles: 2.5\n", 8, "detector.learning_cycles", "integer"),
        ("detector:\n  preset: paper\n", 8, "detector.preset", "expected one of"),
        ("protocol:\n  stop: {repeats: 40}\n", 8, "protocol.stop.repeats", "1..16"),
        ("protocol:\n  status:\n    rate: 20\n", 9, "protocol.status.rate", "did you mean"),
        ("supervision:\n  input_timeout_s: -1\n", 8, "supervision.input_timeout_s", "> 0"),
        (
            "supervision:\n  input_loss_reaction: halt\n",
            8,
            "supervision.input_loss_reaction",
            "stop, report",
        ),
        ("events:\n  max_mb: big\n", 8, "events.max_mb", "expected a number"),
        ("signals:\n  signs: [1, 1, 1]\n", 8, "signals.signs", "6 values"),
        ("pairing:\n  fault_after: 0\n", 8, "pairing.fault_after", "≥ 1"),
        ("pairing:\n  max_jump: 0\n", 8, "pairing.max_jump", "≥ 1"),
        ("pairing:\n  max_jump: 1.5\n", 8, "pairing.max_jump", "integer"),
        ("pairing:\n  max_jump: 32\n", 8, "pairing.max_jump", "at most 31"),
        ("pairing:\n  max_jmp: 2\n", 8, "pairing.max_jmp", "did you mean 'max_jump'"),
        (
            "supervision:\n  send_failures_fault: 0\n",
            8,
            "supervision.send_failures_fault",
            "≥ 1",
        ),
        (
            "protocol:\n  command: {message: VCS_Comand}\n",
            8,
            "protocol.command.message",
            "near matches: VCS_Command",
        ),
        ("state: [1]\n", 7, "state", "expected a mapping"),
        ("state:\n  coll_bias_max_a: 0\n", 8, "state.coll_bias_max_a", "> 0"),
        (
            "supervision:\n  mute_budget_s: 700\n",
            8,
            "supervision.mute_budget_s",
            "at most mute_window_s (600 s)",
        ),
        (
            "detector:\n  coll_bias0_a: 12\nstate:\n  coll_bias_max_a: 10\n",
            10,
            "state.coll_bias_max_a",
            "at least detector.coll_bias0_a",
        ),
    ],
)
def test_errors_name_line_and_key(tmp_path, body, line, key, words):
    err = error(tmp_path, body)
    assert (err.line, err.key) == (line, key), str(err)
    assert words in err.message
    assert str(err).startswith(f"{tmp_path / 'robot.yaml'}:{line}: {key}: ")


def test_robot_section_errors(tmp_path):
    head = HEAD.replace("  joints: 6\n", "  joints: 13\n")
    err = error(tmp_path, "", head)
    assert (err.line, err.key) == (2, "robot.joints") and "at most 12" in err.message
    err = error(tmp_path, "", HEAD.replace("  joints: 6\n", "  mode: watch\n  joints: 6\n"))
    assert (err.line, err.key) == (2, "robot.mode")
    err = error(tmp_path, "", HEAD.replace("robot:\n  joints: 6\n", ""))
    assert err.key == "robot" and "missing required key" in err.message


def test_dbc_errors(tmp_path):
    err = error(tmp_path, "", HEAD.replace(str(CONFIGS / "vcs_edge.dbc"), "missing.dbc"))
    assert (err.line, err.key) == (6, "dbc") and "DBC file not found" in err.message


def test_explicit_signal_names_are_checked_against_the_dbc(tmp_path):
    head = HEAD.replace("  joints: 6\n", "  joints: 2\n")
    body = """\
    signals:
      layout: explicit
      joints:
        - measured: {message: VCS_MeasCurrent1, signal: I_J1}
          feedforward: {message: VCS_FfCurrent1, signal: Iff_J1}
        - measured: {message: VCS_MeasCurrent1, signal: I_J22, scale: -1}
          feedforward: {message: VCS_FfCurrent1, signal: Iff_J2}
      cycle_counters:
        - {message: VCS_MeasCurrent1, signal: CycleCounter}
        - {message: VCS_FfCurrent1, signal: CycleCounter}
    """
    err = error(tmp_path, body, head)
    assert (err.line, err.key) == (12, "signals.joints[1].measured.signal"), str(err)
    assert "has no signal 'I_J22'" in err.message
    config = load_config(write(tmp_path, body.replace("I_J22", "I_J2"), head))
    assert config.spec.measured[1].scale == -1.0


def test_explicit_joint_count_must_match(tmp_path):
    body = """\
    signals:
      joints:
        - measured: {message: VCS_MeasCurrent1, signal: I_J1}
          feedforward: {message: VCS_FfCurrent1, signal: Iff_J1}
    """
    err = error(tmp_path, body)
    assert (err.line, err.key) == (9, "signals.joints") and "expected 6 joints" in err.message


def test_yaml_syntax_and_duplicate_keys(tmp_path):
    err = error(tmp_path, "detector: {alpha: [1\n")
    assert err.line == 8 and "not valid YAML" in err.message
    err = error(tmp_path, "events: {}\nevents: {}\n")
    assert (err.line, err.key) == (8, "events") and "duplicate" in err.message


def test_config_hash_follows_detector_and_mapping(tmp_path):
    a = load_config(write(tmp_path, "")).config_hash
    assert load_config(write(tmp_path, "events: {max_mb: 5}\n")).config_hash == a
    assert load_config(write(tmp_path, "detector: {alpha: 1.1}\n")).config_hash != a
    assert load_config(write(tmp_path, "signals: {signs: [1, -1, 1, 1, 1, 1]}\n")).config_hash != a


def test_check_config_cli(tmp_path, capsys):
    assert main(["check-config", str(CONFIGS / "ns12.yaml")]) == 0
    assert ": OK (6 joints" in capsys.readouterr().out
    bad = write(tmp_path, "detector:\n  alpha: 0.5\n")
    assert main(["check-config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:8: detector.alpha: expected a number ≥ 1, got 0.5" in err
    assert main(["check-config", "--show", str(CONFIGS / "cia402_example.yaml")]) == 0
    assert "detector.tau_a_s = 600.0" in capsys.readouterr().out


# ------------------------------------------------------------------ bounded loading (issue 15)


def test_a_config_past_the_size_limit_is_not_read(tmp_path):
    from vcs_edge.config import MAX_CONFIG_BYTES

    err = error(tmp_path, "# padding\n" * (MAX_CONFIG_BYTES // 10 + 1))
    assert "larger than 64 KiB" in err.message and err.path == str(tmp_path / "robot.yaml")


def test_nesting_beyond_the_limit_names_the_line(tmp_path):
    err = error(tmp_path, "colour: " + "[" * 40 + "]" * 40 + "\n")
    assert err.line == 7 and "nested deeper than 32 levels" in err.message


def test_nesting_too_deep_for_the_parser_is_a_config_error(tmp_path):
    err = error(tmp_path, "colour: " + "[" * 20_000 + "]" * 20_000 + "\n")
    assert "nested too deep" in err.message


def test_alias_expansion_is_bounded(tmp_path):
    """A "billion laughs" file: 9**8 copies of one list through nested aliases."""
    body = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 9)}]\n" for i in range(7)
    )
    err = error(tmp_path, body)
    assert "more than 100000 values" in err.message and err.line is not None


def test_a_few_aliases_are_fine(tmp_path):
    body = (
        "detector:\n  coll_bias_floor_a: &floor 0.15\n  coll_bias0_a: [1, 1, 1, *floor, *floor]\n"
    )
    head = HEAD.replace("joints: 6", "joints: 5")
    assert load_config(write(tmp_path, body, head)).detector.coll_bias0_a == (1, 1, 1, 0.15, 0.15)


@pytest.mark.parametrize(
    ("digits", "words"),
    [(400, "integer below 2**63"), (5000, "not a usable value: Exceeds the limit")],
)
def test_huge_integers_name_the_line_and_key(tmp_path, digits, words):
    err = error(tmp_path, "detector:\n  alpha: " + "9" * digits + "\n")
    assert (err.line, err.key) == (8, "detector.alpha") and words in err.message
    assert "set_int_max_str_digits" not in err.message


@pytest.mark.parametrize(
    "value",
    ["!!bool foo", '!!int ""', '!!float ""', "!!timestamp foo", "0x" + "f" * 4000],
)
def test_values_pyyaml_cannot_construct_name_the_line_and_key(tmp_path, value):
    err = error(tmp_path, f"detector:\n  alpha: {value}\n")
    assert (err.line, err.key) == (8, "detector.alpha"), str(err)
    assert "not a usable value" in err.message or "below 2**63" in err.message


@pytest.mark.parametrize("key", ["0x" + "f" * 4000, "12", "[1, 2]"])
def test_a_key_that_is_no_string_is_a_config_error(tmp_path, key):
    err = error(tmp_path, f"? {key}\n: 1\n")
    assert err.line == 7 and ("keys must be strings" in err.message or "2**63" in err.message)
    assert len(err.message) < 250


def test_check_config_exits_2_on_a_bounded_load_error(tmp_path, capsys):
    path = write(tmp_path, "colour: " + "[" * 20_000 + "]" * 20_000 + "\n")
    assert main(["check-config", str(path)]) == 2
    assert "nested too deep" in capsys.readouterr().err


SOCKETCAN_HEAD = HEAD.replace("interface: virtual", "interface: socketcan")


def test_receive_buffer_is_a_socketcan_setting(tmp_path):
    body = "  receive_buffer_bytes: 1048576\n"
    head = SOCKETCAN_HEAD.replace("  channel: x\n", "  channel: x\n" + body)
    config = load_config(write(tmp_path, "", head))
    assert config.bus.receive_buffer_bytes == 1048576
    assert load_config(write(tmp_path, "", SOCKETCAN_HEAD)).bus.receive_buffer_bytes is None
    err = error(tmp_path, "", HEAD.replace("  channel: x\n", "  channel: x\n" + body))
    assert err.key == "bus.receive_buffer_bytes" and err.line == 6
    assert "SO_RCVBUF" in str(err) and "'virtual'" in str(err)
    for bad in ("100", "true", "2.5", str(2**31)):
        err = error(tmp_path, "", head.replace("1048576", bad))
        assert err.key == "bus.receive_buffer_bytes" and "4096" in str(err), bad


def test_an_interface_override_drops_the_receive_buffer(tmp_path):
    from vcs_edge.config import override_bus

    head = SOCKETCAN_HEAD.replace("  channel: x\n", "  channel: x\n  receive_buffer_bytes: 65536\n")
    config = load_config(write(tmp_path, "", head))
    assert override_bus(config, interface="virtual").bus.receive_buffer_bytes is None
    assert override_bus(config, channel="vcan1").bus.receive_buffer_bytes == 65536
