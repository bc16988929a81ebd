"""The daemon with authenticated commands on the virtual bus (issue 15, item 4): a forged
MUTE is refused, the PLC's signed commands work, the freshness survives a restart, and
check-config refuses what run would."""

from __future__ import annotations

import os

import pytest

from vcs_edge.command_auth import freshness_file
from vcs_edge.config import load_config
from vcs_edge.errors import ConfigError
from vcs_edge.frames import Command, CommandCode, CommandResult, DaemonState

from .conftest import Rig, write_config
from .test_daemon_bus import warm

KEY = bytes(range(100, 132))


def auth_config(tmp_path, *, message="VCS_CommandAuth", mode=0o600):
    key = tmp_path / "robot.key"
    key.write_text(KEY.hex())
    os.chmod(key, mode)
    path = write_config(tmp_path)
    text = path.read_text().replace(
        "protocol:\n",
        f"protocol:\n  command: {{message: {message}, auth_key_file: {key}}}\n",
    )
    path.write_text(text)
    return path


@pytest.fixture
def auth_rig(tmp_path):
    rig = Rig(load_config(auth_config(tmp_path)))
    yield rig
    rig.close()


def send(rig, code, fv, key=KEY):
    cmd = Command(code, 0, fv % 16)
    rig.command(rig.protocol.encode_command(cmd, rig.protocol.command_auth(key), fv))


def test_forged_commands_are_refused_and_signed_ones_accepted(auth_rig):
    rig = auth_rig
    warm(rig)
    # the attacker's MUTE: the right counter and CRC (public rules), no key
    send(rig, CommandCode.MUTE, 1, key=b"\x00" * 32)
    assert rig.daemon.state is DaemonState.MONITORING
    assert rig.daemon.commands.validator.last_result is CommandResult.BAD_MAC
    # a frame of the right layout without a MAC (Mac = 0)
    plain = rig.protocol.command.encode({"AliveCounter": 1, "Command": 3, "Argument": 0, "Mac": 0})
    rig.command(plain)
    assert rig.daemon.commands.validator.last_result is CommandResult.BAD_MAC
    send(rig, CommandCode.MUTE, 1)
    assert rig.daemon.state is DaemonState.MUTED
    statuses = rig.statuses(rig.received())
    assert statuses[-1].last_command_result is CommandResult.ACCEPTED


def test_the_freshness_survives_a_restart_so_a_recorded_command_stays_dead(auth_rig):
    rig = auth_rig
    warm(rig)
    recorded = rig.protocol.encode_command(
        Command(CommandCode.MUTE, 0, 1), rig.protocol.command_auth(KEY), 1
    )
    rig.command(recorded)
    assert rig.daemon.state is DaemonState.MUTED
    send(rig, CommandCode.UNMUTE, 2)
    rig.run(0.01)
    rig.restart_daemon()
    assert freshness_file(rig.config.state.dir).load() == (2, None)
    warm(rig)
    rig.command(recorded)  # replayed after the restart
    assert rig.daemon.state is DaemonState.MONITORING
    result = rig.daemon.commands.validator.last_result
    assert result in (CommandResult.COUNTER_JUMP, CommandResult.BAD_MAC)
    send(rig, CommandCode.MUTE, 3)
    assert rig.daemon.state is DaemonState.MUTED


def test_config_refuses_a_key_others_can_read_and_a_message_without_mac(tmp_path):
    with pytest.raises(ConfigError, match="can be read by others") as exc:
        load_config(auth_config(tmp_path, mode=0o640))
    assert exc.value.line and exc.value.key == "protocol.command.auth_key_file"
    with pytest.raises(ConfigError, match="no Mac signal") as exc:
        load_config(auth_config(tmp_path, message="VCS_Command"))
    assert exc.value.key == "protocol.command.message"
