"""Commands from the bus (docs/protocol.md, "Commands"): validated (CRC, alive counter, with a
key their authentication), a MUTE refused once the mute budget is used up, then handed to the
state machine by the daemon; the sender reads the result in the next status frame."""

from __future__ import annotations

import functools
import logging
from collections import Counter

import can

from vcs_edge.command_auth import freshness_file, load_key
from vcs_edge.config import RobotConfig
from vcs_edge.daemon.events import IoWorker
from vcs_edge.daemon.mute import Mute
from vcs_edge.daemon.states import Action, Input, Transition
from vcs_edge.daemon.supervisor import RateLimitedLog
from vcs_edge.frames import (
    Command,
    CommandCode,
    CommandResult,
    CommandValidator,
    DaemonState,
    FrameRejected,
    Protocol,
)

log = logging.getLogger("vcs_edge.daemon")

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


class Commands:
    def __init__(
        self,
        config: RobotConfig,
        protocol: Protocol,
        worker: IoWorker,
        counts: Counter[str],
        ratelog: RateLimitedLog,
        mute: Mute,
        *,
        persist: bool,
    ) -> None:
        self.validator, self.freshness_error = command_validator(
            config, protocol, worker, persist=persist
        )
        self._counts = counts
        self._ratelog = ratelog
        self._mute = mute
        self._sup = config.supervision

    def start(self) -> None:
        """At the daemon's start: say whether commands are authenticated, and whether their
        kept freshness was unreadable (counted)."""
        if self.freshness_error is not None:
            self._counts["freshness_corrupt"] += 1
            log.error("command freshness: %s", self.freshness_error)
        if self.validator.auth is not None:
            log.info("commands authenticated; last freshness %d", self.validator.freshness)

    def accept(self, msg: can.Message, now: float, *, mute_starts: bool) -> Command | None:
        """The command in ``msg`` for the state machine, or None: rejected by the validator,
        or a MUTE that would start a mute (``mute_starts``) with no mute budget left."""
        try:
            command = self.validator.validate(msg)
        except FrameRejected as exc:
            self._counts["commands_rejected"] += 1
            self._ratelog.log(logging.WARNING, "command", now, "command rejected: %s", exc)
            return None
        if command.code is CommandCode.MUTE and mute_starts and not self._mute.allowed(now):
            self.validator.last_result = CommandResult.REFUSED
            self._counts["commands_refused"] += 1
            self._counts["mutes_over_budget"] += 1
            log.warning(
                "command MUTE refused: the mute budget (%g s in any %g s) is used up",
                self._sup.mute_budget_s,
                self._sup.mute_window_s,
            )
            return None
        return command

    def applied(self, command: Command, tr: Transition, state: DaemonState) -> None:
        """What the state machine made of ``command`` (``tr``, now in ``state``)."""
        if Action.REFUSE in tr.actions:
            self.validator.last_result = CommandResult.REFUSED
            self._counts["commands_refused"] += 1
            log.warning("command %s refused in state %s", command.code.name, state.name)
        else:
            self._counts["commands_accepted"] += 1
            log.info(
                "command %s(%d) accepted; state %s", command.code.name, command.argument, state.name
            )
