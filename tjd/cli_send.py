"""``tjd send TASK_FILE``: send a task to a running daemon (plan only, or execute)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_arguments", "main", "HELP", "load_task_file", "format_solution"]

HELP = "send a task (JSON or YAML) to a running daemon; print its Solution"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task_file", metavar="TASK_FILE", help="task as JSON or YAML ('-' reads stdin)")
    parser.add_argument("--plan-only", action="store_true", help="query <prefix>/plan: plan, execute nothing")
    parser.add_argument("--connect", metavar="ENDPOINT", action="append", default=None,
                        help="Zenoh endpoint of the daemon or a router (default tcp/127.0.0.1:7447); repeatable")
    parser.add_argument("--prefix", default=None, help="key prefix (default tjd/<robot>)")
    parser.add_argument("--robot", default="arm", help="robot name, prefix tjd/<robot> (default arm)")
    parser.add_argument("--mode", choices=("client", "peer"), default="client", help="Zenoh session mode (default client)")
    parser.add_argument("--zenoh-config", metavar="FILE", default=None,
                        help="Zenoh JSON5 config for the client session (TLS, user/password)")
    parser.add_argument("--timeout", type=float, default=10.0, metavar="S", help="seconds to wait for the Solution (default 10)")
    parser.add_argument("--json", action="store_true", help="print the Solution message as JSON")


def load_task_file(path: str) -> Any:
    """Read a task from a JSON or YAML file (``-``: stdin). Raises ValueError with the reason."""
    import yaml

    try:
        text = sys.stdin.read() if path == "-" else Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"cannot read {path!r}: {exc.strerror or exc}") from exc
    try:
        return json.loads(text)
    except ValueError:
        pass
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"{path!r} is neither JSON nor YAML: {exc}") from exc
    # A task file may wrap the task: {task: {...}}.
    if isinstance(data, dict) and set(data) == {"task"} and isinstance(data["task"], dict):
        data = data["task"]
    return data


def format_solution(sol: dict[str, Any]) -> str:
    """A short human-readable summary of a Solution message."""
    lines = [f"task {sol.get('task_id')!r}: {sol.get('status')}"]
    err = sol.get("error")
    if err:
        lines.append(f"  error {err.get('code')} at {err.get('path') or '/'}: {err.get('message')}")
    if sol.get("duration") is not None:
        lines.append(f"  duration {sol['duration']:.4f} s, objective {sol.get('objective')}, method {sol.get('method')}, "
                     f"{sol.get('iterations')} iterations, {sol.get('solve_ms')} ms")
        if sol.get("intervals") is not None:
            lines.append("  intervals " + " ".join(f"{h:.4f}" for h in sol["intervals"]))
        peak = sol.get("peak") or {}
        for key in ("velocity", "acceleration", "jerk"):
            if peak.get(key) is not None:
                lines.append(f"  peak {key:<12} " + " ".join(f"{x:.4g}" for x in peak[key]))
    if sol.get("start_stamp_ns") is not None:
        lines.append(f"  starts at {sol['start_stamp_ns']} ns")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    """Exit 0 optimal/feasible, 1 infeasible or no answer, 2 rejected or unreadable file."""
    from .client import Client, ClientError

    try:
        task = load_task_file(args.task_file)
    except ValueError as exc:
        print(f"tjd send: {exc}", file=sys.stderr)
        return 2
    connect = args.connect or ["tcp/127.0.0.1:7447"]
    try:
        with Client(connect, robot=args.robot, prefix=args.prefix, mode=args.mode, config_file=args.zenoh_config) as client:
            if args.plan_only:
                sol = client.plan(task, timeout_s=args.timeout)
            else:
                sol = client.execute(task, timeout_s=args.timeout)
    except ClientError as exc:
        print(f"tjd send: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(sol, indent=None if args.json else 2) if args.json else format_solution(sol))
    status = sol.get("status")
    if status in ("optimal", "feasible"):
        return 0
    return 1 if status == "infeasible" else 2


if __name__ == "__main__":
    _p = argparse.ArgumentParser(prog="tjd send", description=HELP)
    add_arguments(_p)
    sys.exit(main(_p.parse_args()))
