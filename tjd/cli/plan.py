"""``tjd plan TASK``: plan one task file and print the solution."""

from __future__ import annotations

import argparse
import json
import sys

from ..core.planner import plan_built
from ..core.solution import Solution
from ..core.task import METHODS, Task
from ..core.taskfile import apply_overrides, read_task_file
from ..errors import InputError, TaskFileError, VerificationError
from ._shared import add_set_option, fail, input_error_text, task_error_text

__all__ = ["HELP", "add_arguments", "format_solution", "input_error_text", "main"]

HELP = "plan a task file (JSON or YAML) and print the solution"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", help="task file, JSON or YAML (docs/contracts.md)")
    parser.add_argument("--json", action="store_true", help="print the Solution message as JSON")
    parser.add_argument(
        "--method", choices=METHODS, help="optimiser (default: the task's, else sqp)"
    )
    parser.add_argument("--budget-ms", type=float, metavar="MS", help="time budget in ms")
    add_set_option(parser, "override a task field, e.g. --set weights.jerk=0.3 (repeatable)")


def format_solution(sol: Solution, task: Task, *, weights_known: bool = True) -> str:
    """A readable table: intervals, duration, per-joint peaks against limits, cost.

    ``weights_known``: False when the weights came from someone else's defaults (a daemon's).
    """
    lines = [f"task {sol.task_id}: {sol.status}"]
    if not sol.ok:
        err = sol.error or {}
        where = f" at {err.get('path')}" if err.get("path") else ""
        lines.append(f"  {err.get('code')}{where}: {err.get('message')}")
        return "\n".join(lines)
    assert sol.intervals is not None and sol.peak is not None
    lines.append("  intervals [s]: " + ", ".join(f"{h:.4f}" for h in sol.intervals))
    weights = (
        f"w_time {task.weights.time:g}, w_jerk {task.weights.jerk:g}"
        if weights_known
        else "the daemon's weights"
    )
    lines.append(f"  duration: {sol.duration:.4f} s   objective: {sol.objective:.4f}   ({weights})")
    lines.append(
        f"  method: {sol.method}   iterations: {sol.iterations}   solve: {sol.solve_ms:.2f} ms"
    )
    lim = task.limits
    rows = [("velocity", lim.velocity), ("acceleration", lim.acceleration), ("jerk", lim.jerk)]
    width = max(6, *(len(j) for j in task.joints))
    lines.append(f"  {'joint':<{width}}  {'quantity':<12} {'peak':>12} {'limit':>12} {'margin':>8}")
    for j, name in enumerate(task.joints):
        for quantity, limit in rows:
            peak = sol.peak[quantity][j]
            if limit is None:
                lines.append(f"  {name:<{width}}  {quantity:<12} {peak:12.4f} {'-':>12} {'-':>8}")
            else:
                margin = 100.0 * (1.0 - peak / limit[j])
                lines.append(
                    f"  {name:<{width}}  {quantity:<12} {peak:12.4f} {limit[j]:12.4f} "
                    f"{margin:7.2f}%"
                )
        if lim.position_min is not None or lim.position_max is not None:
            lo, hi = sol.peak["position_min"][j], sol.peak["position_max"][j]
            bounds = (
                f"[{'-inf' if lim.position_min is None else f'{lim.position_min[j]:g}'}, "
                f"{'inf' if lim.position_max is None else f'{lim.position_max[j]:g}'}]"
            )
            lines.append(
                f"  {name:<{width}}  {'position':<12} [{lo:.3f}, {hi:.3f}] within {bounds}"
            )
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    try:
        data = apply_overrides(read_task_file(args.task), args.overrides)
        task = Task.from_dict(data)
        sol = plan_built(task, method=args.method, budget_ms=args.budget_ms)
    except (InputError, TaskFileError) as exc:
        return fail("plan", task_error_text(exc))
    except VerificationError as exc:
        print(
            f"tjd plan: internal error, the planner produced an unverified trajectory: {exc}",
            file=sys.stderr,
        )
        return 3
    if args.json:
        print(json.dumps(sol.to_dict()))
    else:
        print(format_solution(sol, task.with_changes(method=args.method or task.method)))
    return 0 if sol.ok else 1
