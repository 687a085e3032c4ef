"""What several ``tjd`` commands share (not a command itself): the ``--set`` option, how a
task file's problem is worded, and how a command says it failed."""

from __future__ import annotations

import argparse
import sys

from ..errors import InputError, TaskFileError

__all__ = ["add_set_option", "fail", "input_error_text", "task_error_text"]


def add_set_option(parser: argparse.ArgumentParser, help: str) -> None:
    """``--set KEY=VALUE`` (repeatable) into ``args.overrides``: a task field or a config key."""
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=help
    )


def input_error_text(exc: InputError) -> str:
    """``invalid task (code) at /path: message``; a file-level problem names no field."""
    where = f" at {exc.path}" if exc.path else ""
    return f"invalid task ({exc.code}){where}: {exc.message}"


def task_error_text(exc: InputError | TaskFileError) -> str:
    """What is wrong with a task file: an invalid task, or a file that cannot be read."""
    return input_error_text(exc) if isinstance(exc, InputError) else str(exc)


def fail(command: str, message: str, code: int = 2) -> int:
    """Say ``tjd <command>: <message>`` on stderr; ``code``, the command's exit code."""
    print(f"tjd {command}: {message}", file=sys.stderr)
    return code
