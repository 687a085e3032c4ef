"""The ``tjd`` command: one sub-command per ``tjd.cli.<name>`` module."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from .. import __version__
from ..errors import TjdError

__all__ = ["COMMANDS", "main", "one_line"]

#: Sub-commands in the order ``tjd --help`` lists them.
COMMANDS = ("demo", "plan", "run", "send", "replay", "info", "plot", "sweep")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tjd",
        description="Streaming time-jerk optimal trajectory planner for robot arms (Zenoh + MCAP).",
    )
    parser.add_argument("--version", action="version", version=f"tjd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"tjd.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"tjd.cli.{name}":
                continue  # not built yet
            raise
        cmd = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_main=module.main)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_main", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args._main(args))
    except KeyboardInterrupt:
        return 130
    except (TjdError, OSError) as exc:
        # A mistake the command did not word itself (a file, a directory): one line, no traceback.
        print(f"tjd {args.command}: {one_line(exc)}", file=sys.stderr)
        return 2


def one_line(exc: BaseException) -> str:
    """``exc`` as one line for a user: ``No such file or directory: 'x.png'`` for OSErrors."""
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.strerror}: {exc.filename!r}" if exc.filename else exc.strerror
    return " ".join(str(exc).split())
