"""Command-line entry point: ``main(argv) -> int``, one module per subcommand.

Each subcommand module exposes ``add_subparser(subparsers)``; it registers its arguments and sets
``func`` to a callable ``(args) -> int``. Exit codes: 0 success, 1 internal error, 2 usage or input
error (a :class:`~vcs_edge.errors.VcsEdgeError`). ``--debug`` re-raises instead of mapping.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from vcs_edge import __version__
from vcs_edge.errors import VcsEdgeError

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2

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
)


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vcs-edge",
        description="Virtual collision sensor for industrial robots (CAN edge daemon).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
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
    logging.basicConfig(
        level=getattr(logging, str(args.log_level).upper(), logging.WARNING),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except VcsEdgeError as exc:
        if args.debug:
            raise
        print(f"vcs-edge {args.subcommand}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    except Exception as exc:
        if args.debug:
            raise
        print(
            f"vcs-edge {args.subcommand}: internal error: {type(exc).__name__}: {exc} "
            "(run with --debug for a traceback)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


def console_main() -> None:
    sys.exit(main())
