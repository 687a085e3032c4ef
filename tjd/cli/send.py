"""``tjd send TASK_FILE``: send a task to a running daemon (plan only, or execute)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from ..core.solution import Solution
from ..core.task import Task, TaskDefaults
from ..core.taskfile import read_task_file
from ..endpoints import DEFAULT_ENDPOINT, endpoint_problem
from ..errors import InputError, TaskFileError, TjdError
from ._shared import fail, task_error_text

__all__ = ["HELP", "add_arguments", "format_solution", "load_task_file", "main"]

HELP = "send a task (JSON or YAML) to a running daemon; print its Solution"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "task_file", metavar="TASK_FILE", help="task as JSON or YAML ('-' reads stdin)"
    )
    parser.add_argument(
        "--plan-only", action="store_true", help="query <prefix>/plan: plan, execute nothing"
    )
    parser.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        default=None,
        help=f"Zenoh endpoint of the daemon or a router (default {DEFAULT_ENDPOINT}); repeatable",
    )
    parser.add_argument("--prefix", default=None, help="key prefix (default tjd/<robot>)")
    parser.add_argument(
        "--robot", default="arm", help="robot name, prefix tjd/<robot> (default arm)"
    )
    parser.add_argument(
        "--mode",
        choices=("client", "peer"),
        default="client",
        help="Zenoh session mode (default client)",
    )
    parser.add_argument(
        "--zenoh-config",
        metavar="FILE",
        default=None,
        help="Zenoh JSON5 config for the client session (TLS, user/password)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="seconds to wait for the Solution (default 10)",
    )
    parser.add_argument("--json", action="store_true", help="print the Solution message as JSON")


def load_task_file(path: str) -> dict[str, Any]:
    """A task from a JSON or YAML file (``-``: stdin), unwrapping ``{task: {...}}``.

    Raises TaskFileError (unreadable) or InputError (unparsable, empty, not a mapping).
    """
    data = read_task_file(path)
    if set(data) == {"task"} and isinstance(data["task"], dict):
        data = data["task"]
    return data


# Reading the task here only lays out the answer (peaks against its limits):
# the daemon's caps decide, so ours must not refuse what it may accept.
_LOOSE = TaskDefaults(
    max_budget_ms=math.inf, max_joints=1 << 30, max_waypoints=1 << 30, max_payload_bytes=1 << 62
)


def _stamp_text(stamp_ns: int) -> str:
    when = datetime.fromtimestamp(stamp_ns / 1e9, tz=timezone.utc)
    return f"{when.isoformat(timespec='milliseconds')} (the exact stamp_ns: --json)"


def format_solution(sol: dict[str, Any], task: Any = None) -> str:
    """A Solution message laid out like ``tjd plan``: peaks against the task's limits."""
    from .plan import format_solution as plan_table

    try:
        text = plan_table(
            Solution.from_dict(sol),
            Task.from_dict(task, _LOOSE),
            weights_known=isinstance(task.get("weights"), dict) and len(task["weights"]) == 2,
        )
    except (
        TjdError,
        AttributeError,
        KeyError,
        TypeError,
        ValueError,
    ):  # no usable task: the message alone
        text = _plain(sol)
    if sol.get("start_stamp_ns") is not None:
        text += f"\n  starts at {_stamp_text(sol['start_stamp_ns'])}"
    return text


def _plain(sol: dict[str, Any]) -> str:
    lines = [f"task {sol.get('task_id')}: {sol.get('status')}"]
    err = sol.get("error")
    if err:
        where = f" at {err.get('path')}" if err.get("path") else ""
        lines.append(f"  {err.get('code')}{where}: {err.get('message')}")
    if sol.get("duration") is not None:
        lines.append(
            f"  duration: {sol['duration']:.4f} s   "
            f"objective: {sol.get('objective', float('nan')):.4f}"
        )
        lines.append(
            f"  method: {sol.get('method')}   iterations: {sol.get('iterations')}   "
            f"solve: {sol.get('solve_ms', float('nan')):.2f} ms"
        )
        if sol.get("intervals") is not None:
            lines.append("  intervals [s]: " + ", ".join(f"{h:.4f}" for h in sol["intervals"]))
    return "\n".join(lines)


def _connect_problem(endpoints: list[str]) -> str | None:
    for endpoint in endpoints:
        if problem := endpoint_problem(endpoint):
            return f"--connect {problem}"
    return None


def main(args: argparse.Namespace) -> int:
    """Exit 0 optimal/feasible, 1 infeasible or no answer, 2 rejected or a usage mistake."""
    from ..client import Client, ClientError, UnreachableError

    try:
        task = load_task_file(args.task_file)
    except (InputError, TaskFileError) as exc:
        return fail("send", task_error_text(exc))
    connect = args.connect or [DEFAULT_ENDPOINT]
    if problem := _connect_problem(connect):
        print(f"tjd send: {problem}", file=sys.stderr)
        return 2
    if args.zenoh_config and not Path(args.zenoh_config).is_file():
        print(f"tjd send: --zenoh-config {args.zenoh_config!r}: no such file", file=sys.stderr)
        return 2
    try:
        with Client(
            connect,
            robot=args.robot,
            prefix=args.prefix,
            mode=args.mode,
            config_file=args.zenoh_config,
        ) as client:
            if args.plan_only:
                sol = client.plan(task, timeout_s=args.timeout)
            else:
                sol = client.execute(task, timeout_s=args.timeout)
    except UnreachableError as exc:
        auth = ", or check the credentials in --zenoh-config" if args.zenoh_config else ""
        print(
            "tjd send: no daemon or Zenoh router accepted a connection at "
            f"{', '.join(exc.endpoints)}: start one with `tjd run` (it listens on "
            f"{DEFAULT_ENDPOINT} by default), or pass --connect ENDPOINT{auth}",
            file=sys.stderr,
        )
        return 1
    except ClientError as exc:
        print(f"tjd send: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(sol) if args.json else format_solution(sol, task))
    status = sol.get("status")
    if status in ("optimal", "feasible"):
        return 0
    return 1 if status == "infeasible" else 2


if __name__ == "__main__":
    _p = argparse.ArgumentParser(prog="tjd send", description=HELP)
    add_arguments(_p)
    sys.exit(main(_p.parse_args()))
