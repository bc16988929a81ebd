"""``vcs-edge command adapt|reset|mute|unmute|profile [--profile N] --config ROBOT.yaml``.

Sends the E2E-protected command frame on the robot's bus. The alive counter is the daemon's
``LastCmdCounter`` + 1, read from its status frame (``--counter`` overrides it); the result is
read back from the next status frames. With authenticated commands
(``protocol.command.auth_key_file``) the frame is signed with the freshness value after the
daemon's (its file in the state directory: run this where the daemon runs, as its user). Exit
codes (the README's table): 0 accepted, 2 bad config or arguments, or the daemon rejected or
refused the command (the line says why), 3 the bus cannot be opened or no status frame was
heard (is the daemon running?).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from vcs_edge.cli.exits import ExitCode


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "command",
        help="send a command (adapt, reset, mute, unmute, profile) to the daemon",
        description="Send a command frame to a running daemon and report its answer.",
    )
    parser.add_argument(
        "action",
        nargs="?",
        choices=("adapt", "reset", "mute", "unmute", "profile"),
        help="the command (profile needs --profile N)",
    )
    parser.add_argument("--profile", type=int, metavar="N", help="select learned-state profile N")
    parser.add_argument("--config", required=True, metavar="ROBOT.yaml", help="robot config")
    parser.add_argument("--channel", help="override bus.channel")
    parser.add_argument("--interface", help="override bus.interface")
    parser.add_argument("--counter", type=int, help="alive counter 0..15 (default: from status)")
    parser.add_argument("--timeout", type=float, default=1.0, help="seconds to wait (1.0)")
    parser.add_argument("--no-wait", action="store_true", help="send and do not wait")
    parser.set_defaults(func=_command)


def _command(args: argparse.Namespace) -> int:
    import can

    from vcs_edge.command_auth import freshness_file, load_key
    from vcs_edge.config import load_config, override_bus
    from vcs_edge.daemon.client import send_command
    from vcs_edge.daemon.loop import bus_open_error
    from vcs_edge.errors import BusFault, ConfigError
    from vcs_edge.frames import CommandCode, CommandResult
    from vcs_edge.frames.codec import can_filters_for
    from vcs_edge.frames.secoc import FRESHNESS_MODULUS

    action = args.action or ("profile" if args.profile is not None else None)
    if action is None:
        raise ConfigError("give a command: adapt, reset, mute, unmute or --profile N")
    if (action == "profile") != (args.profile is not None):
        raise ConfigError("--profile N goes with the profile command (and only with it)")
    if args.counter is not None and not 0 <= args.counter <= 15:
        raise ConfigError(f"--counter must be 0..15, got {args.counter}")
    config = override_bus(load_config(args.config), interface=args.interface, channel=args.channel)
    if args.profile is not None and not 0 <= args.profile < config.protocol.n_profiles:
        raise ConfigError(f"--profile must be 0..{config.protocol.n_profiles - 1}")
    bus_cfg = config.bus
    protocol = config.protocol_frames()
    auth, freshness = None, 0
    key_file = config.protocol.command_key_file
    if key_file is not None:
        if args.counter is not None:
            raise ConfigError(
                "--counter does not go with authenticated commands (the counter is the "
                "freshness value's low bits)"
            )
        auth = protocol.command_auth(load_key(key_file, key="protocol.command.auth_key_file"))
        last, error = freshness_file(config.state.dir).load(move_aside=False)
        if error is not None:
            raise ConfigError(f"command freshness: {error}")
        freshness = (last + 1) % FRESHNESS_MODULUS
    code = {
        "adapt": CommandCode.ADAPT_REQ,
        "reset": CommandCode.RESET,
        "mute": CommandCode.MUTE,
        "unmute": CommandCode.UNMUTE,
        "profile": CommandCode.PROFILE,
    }[action]
    filters = can_filters_for([(protocol.status.frame_id, protocol.status.is_extended)])
    try:
        bus = can.Bus(ignore_config=True, can_filters=filters, **bus_cfg.bus_kwargs())
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        raise BusFault(bus_open_error(bus_cfg.interface, bus_cfg.channel, exc)) from exc
    try:
        outcome = send_command(
            bus,
            protocol,
            code,
            args.profile or 0,
            counter=args.counter,
            timeout=args.timeout,
            wait=not args.no_wait,
            auth=auth,
            freshness=freshness,
        )
    finally:
        bus.shutdown()
    if args.no_wait:
        print(f"{code.name} sent with counter {outcome.counter}")
        return 0
    if outcome.result is None:
        raise BusFault(
            f"{code.name}: no status frame from the daemon on {bus_cfg.interface}:"
            f"{bus_cfg.channel} within {args.timeout} s (is vcs-edge run up?)"
        )
    state = outcome.status.state.name if outcome.status else "?"
    line = f"{code.name} (counter {outcome.counter}): {outcome.result.name}; daemon {state}"
    if outcome.result is CommandResult.ACCEPTED:
        print(line)
        return ExitCode.OK
    print(f"vcs-edge command: error: {line}", file=sys.stderr)
    return ExitCode.USAGE
