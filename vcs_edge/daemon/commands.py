"""Commands from the bus: the validator the daemon checks them with, and the state machine's
input for each command code (docs/protocol.md, "Command")."""

from __future__ import annotations

import functools

from vcs_edge.command_auth import freshness_file, load_key
from vcs_edge.config import RobotConfig
from vcs_edge.daemon.events import IoWorker
from vcs_edge.daemon.states import Input
from vcs_edge.frames import CommandCode, CommandValidator, Protocol

COMMAND_INPUT = {
    CommandCode.ADAPT_REQ: Input.ADAPT_REQ,
    CommandCode.RESET: Input.RESET,
    CommandCode.MUTE: Input.MUTE,
    CommandCode.UNMUTE: Input.UNMUTE,
    CommandCode.PROFILE: Input.PROFILE,
}


def command_validator(
    config: RobotConfig, protocol: Protocol, worker: IoWorker, *, persist: bool
) -> tuple[CommandValidator, str | None]:
    """The command rule and why the kept freshness could not be read (None: it could). With
    ``protocol.command.auth_key_file`` commands are authenticated, their freshness kept in the
    state directory (in memory only without ``persist``)."""
    pc = config.protocol
    if pc.command_key_file is None:
        validator = CommandValidator(
            protocol, max_delta=pc.command_max_delta, n_profiles=pc.n_profiles
        )
        return validator, None
    key = load_key(pc.command_key_file, key="protocol.command.auth_key_file")
    fresh = freshness_file(config.state.dir)
    last, error = fresh.load() if persist else (0, None)
    validator = CommandValidator(
        protocol,
        max_delta=pc.command_max_delta,
        n_profiles=pc.n_profiles,
        auth=protocol.command_auth(key),
        freshness=last,
        # in the background (an fsync must not delay a stop); a crash before it lands can only
        # make that one command valid once more
        on_freshness=(lambda fv: worker.submit(functools.partial(fresh.save, fv)))
        if persist
        else None,
    )
    return validator, error
