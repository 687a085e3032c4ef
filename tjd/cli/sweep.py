"""``tjd sweep TASK``: the duration / jerk trade-off over weight ratios, as a table and a figure."""

from __future__ import annotations

import argparse
import sys

from ..core.sweep import DEFAULT_RATIOS, PAPER_RATIOS, Sweep, sweep
from ..core.task import Task
from ..core.taskfile import apply_overrides, read_task_file
from ..errors import InputError, TaskFileError
from ._shared import add_set_option, fail, task_error_text

__all__ = ["HELP", "add_arguments", "format_sweep", "main"]

HELP = "trade-off curve: duration against the sum of peak jerks over weight ratios (table and PNG)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "task", help="task file, JSON or YAML (its weights are replaced by each ratio)"
    )
    parser.add_argument(
        "--ratios",
        type=float,
        nargs="+",
        default=list(DEFAULT_RATIOS),
        metavar="R",
        help="weight ratios w_jerk / w_time "
        "(default: the paper's Table 3 ratios and a few between)",
    )
    parser.add_argument(
        "--free-knots",
        type=int,
        nargs="+",
        default=[0],
        metavar="K",
        help="free knots per waypoint gap, one curve each (default: 0)",
    )
    parser.add_argument("--out", help="also draw the curve to this PNG (needs the plot extra)")
    parser.add_argument(
        "--unit", default="u", help="the task's position unit for the axes (default: %(default)s)"
    )
    add_set_option(parser, "override a task field")


def format_sweep(result: Sweep, unit: str = "u") -> str:
    """One row per point; the paper's ratios and the suggested knee marked."""
    lines = [
        f"{'free knots':>10} {'w_jerk/w_time':>13} {'status':<9} {'duration [s]':>12} "
        f"{f'sum peak jerk [{unit}/s^3]':>26} {'objective':>10}  note"
    ]
    for i, p in enumerate(result.points):
        sol = p.solution
        note = ("paper Table 3" if p.ratio in PAPER_RATIOS else "") + (
            "  <- knee" if i == result.knee else ""
        )
        if not sol.ok:
            lines.append(
                f"{p.free_knots:>10} {p.ratio:>13g} {sol.status:<9} {'-':>12} {'-':>26} "
                f"{'-':>10}  {(sol.error or {}).get('message', '')}"
            )
            continue
        lines.append(
            f"{p.free_knots:>10} {p.ratio:>13g} {sol.status:<9} {p.duration:>12.4f} "
            f"{p.jerk_sum:>26.3f} {sol.objective:>10.4f}  {note.strip()}"
        )
    if result.knee is not None:
        knee = result.points[result.knee]
        lines.append(
            f"suggested knee: w_jerk/w_time = {knee.ratio:g} "
            f"({knee.duration:.3f} s, jerk sum {knee.jerk_sum:.2f}):"
            " past it, more time buys little less jerk"
        )
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    if any(r < 0 for r in args.ratios) or any(k < 0 for k in args.free_knots):
        print("tjd sweep: --ratios and --free-knots must be >= 0", file=sys.stderr)
        return 2
    try:
        task = Task.from_dict(apply_overrides(read_task_file(args.task), args.overrides))
        for k in args.free_knots:  # validate each curve's task once, up front
            Task.from_dict({**task.to_dict(), "free_knots": k})
    except (InputError, TaskFileError) as exc:
        return fail("sweep", task_error_text(exc))
    if args.out:
        from ..plotting import require_matplotlib

        require_matplotlib()  # fail before minutes of planning, not after
    result = sweep(task, args.ratios, args.free_knots)
    print(format_sweep(result, args.unit))
    if args.out:
        from ..plotting import plot_sweep

        print(f"figure: {plot_sweep(result, args.out, unit=args.unit)}")
    return 0 if all(p.solution.ok for p in result.points) else 1
