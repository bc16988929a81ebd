"""Command-line entry point: ``main(argv) -> int``, one module per subcommand.

Each subcommand module exposes ``add_subparser(subparsers)``; it registers its arguments and sets
``func`` to a callable ``(args) -> int``. Exit codes (:class:`~vcs_edge.cli.exits.ExitCode`, the
README's table): 0 success, 1 internal error (a bug), 2 usage or input error (a
:class:`~vcs_edge.errors.VcsEdgeError`, an unwritable output path, a closed output pipe), 3 an
environment problem (:class:`~vcs_edge.errors.BusFault`: no CAN support, the bus cannot be
opened, no daemon answers, a missing extra), 130 interrupted. ``--debug`` re-raises instead of
mapping.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from vcs_edge import __version__, _build
from vcs_edge.cli.exits import ExitCode
from vcs_edge.errors import BusFault, EnvironmentProblem, VcsEdgeError

# Subcommand modules, imported lazily so that e.g. `replay` never imports MuJoCo.
SUBCOMMANDS: tuple[str, ...] = (
    "run",
    "replay",
    "simulate",
    "check_config",
    "command",
    "events",
    "demo",
    "sim_bridge",
    "plot",
    "state",
    "top",
)


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vcs-edge",
        description="Virtual collision sensor for industrial robots (CAN edge daemon).",
    )
    parser.add_argument(
        "--version", action="version", version=f"%(prog)s {__version__} ({_build.describe()})"
    )
    parser.add_argument("--debug", action="store_true", help="re-raise errors with a traceback")
    parser.add_argument("--log-level", default="WARNING", help="stderr log level (default WARNING)")
    subparsers = parser.add_subparsers(title="subcommands", dest="subcommand", metavar="COMMAND")
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"vcs_edge.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"vcs_edge.cli.{name}":
                raise
            continue  # a subcommand not in this build must not break the others
        module.add_subparser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on usage errors, 0 on --help
        return int(exc.code or 0)
    return int(_dispatch(parser, args))


def _dispatch(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    logging.basicConfig(
        level=getattr(logging, str(args.log_level).upper(), logging.WARNING),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return ExitCode.USAGE
    name = f"vcs-edge {args.subcommand}"
    try:
        return int(args.func(args))
    except (BusFault, EnvironmentProblem) as exc:
        if args.debug:
            raise
        print(f"{name}: error: {exc}", file=sys.stderr)
        return ExitCode.ENVIRONMENT
    except VcsEdgeError as exc:
        if args.debug:
            raise
        print(f"{name}: error: {exc}", file=sys.stderr)
        from vcs_edge.sim._deps import SimDependencyError  # (no MuJoCo import)

        return ExitCode.ENVIRONMENT if isinstance(exc, SimDependencyError) else ExitCode.USAGE
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return ExitCode.INTERRUPTED
    except BrokenPipeError:
        # `vcs-edge replay ... --json | head -1`: the reader has gone. Point stdout at
        # /dev/null so that the interpreter's final flush does not fail a second time.
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        print(f"{name}: error: the output was closed before the end (broken pipe)",
              file=sys.stderr)
        return ExitCode.USAGE
    except OSError as exc:
        if args.debug or exc.filename is None:
            if args.debug:
                raise
            return _internal(name, exc)
        # A path given on the command line that cannot be read or written.
        print(f"{name}: error: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return ExitCode.USAGE
    except Exception as exc:
        if args.debug:
            raise
        return _internal(name, exc)


def _internal(name: str, exc: BaseException) -> int:
    print(
        f"{name}: internal error: {type(exc).__name__}: {exc} (run with --debug for a traceback)",
        file=sys.stderr,
    )
    return ExitCode.INTERNAL


def console_main() -> None:
    sys.exit(main())
