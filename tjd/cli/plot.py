"""``tjd plot``: figures of planned trajectories from a task file or a recording."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..core.planner import plan
from ..core.solution import Solution
from ..core.task import Task
from ..core.taskfile import apply_overrides, read_task_file
from ..errors import InputError, TjdError
from ._shared import add_set_option, fail, input_error_text

__all__ = ["HELP", "add_arguments", "main"]

HELP = (
    "draw positions, velocities, accelerations and jerks (PNG) "
    "from a task file or an MCAP recording"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", help="task file (JSON/YAML, planned first) or .mcap recording")
    parser.add_argument(
        "--task-id",
        action="append",
        default=[],
        help="task(s) to draw from a recording (repeatable; default: the last one)",
    )
    parser.add_argument("--out", default="tjd-plot.png", help="output PNG (default: %(default)s)")
    add_set_option(parser, "override a task field (task files only)")
    parser.add_argument(
        "--free-knots",
        type=int,
        nargs="+",
        metavar="K",
        help="task files: plan with each free-knot count, one column each (e.g. --free-knots 0 2)",
    )
    parser.add_argument(
        "--unit",
        default="u",
        help="the task's position unit for the axes, e.g. deg or rad (default: %(default)s)",
    )
    parser.add_argument("--width", type=int, default=1600, help="image width in px")
    parser.add_argument("--height", type=int, default=1000, help="image height in px")


def _from_recording(path: Path, task_ids: list[str]) -> list[tuple[Solution, Task]]:
    from ..recording import read_recording  # only needed for recordings
    from ..replay.runner import defaults_from_config_text

    rec = read_recording(path)
    # Tasks as received omit what the daemon's config filled in.
    defaults = defaults_from_config_text(rec.metadata.get("config"))
    tasks: dict[str, dict] = {}
    solutions: dict[str, dict] = {}
    order: list[str] = []
    for topic, _, _, message in rec.messages:
        if topic == "/tjd/task" and isinstance(message.get("id"), str):
            tasks[message["id"]] = message
        elif topic == "/tjd/solution" and message.get("status") in ("optimal", "feasible"):
            solutions[message["task_id"]] = message
            order.append(message["task_id"])
    wanted = task_ids or order[-1:]
    if not wanted:
        raise TjdError(f"{path}: no executable solution recorded")
    out = []
    for task_id in wanted:
        if task_id not in solutions or task_id not in tasks:
            raise TjdError(
                f"{path}: no recorded task and solution with id {task_id!r} "
                f"(have: {', '.join(sorted(solutions)) or 'none'})"
            )
        out.append(
            (Solution.from_dict(solutions[task_id]), Task.from_dict(tasks[task_id], defaults))
        )
    return out


def main(args: argparse.Namespace) -> int:
    from ..plotting import PlotUnavailable, plot_solution, require_matplotlib

    try:
        require_matplotlib()
    except PlotUnavailable as exc:
        print(f"tjd plot: {exc}", file=sys.stderr)
        return 2
    source = Path(args.source)
    out_dir = Path(args.out).resolve().parent
    if not out_dir.is_dir():  # before planning: say so at once, not after the work
        print(
            f"tjd plot: cannot write {args.out!r}: directory {str(out_dir)!r} does not exist",
            file=sys.stderr,
        )
        return 2
    if args.width < 100 or args.height < 100:
        print(
            "tjd plot: --width and --height must be at least 100 px, "
            f"got {args.width} x {args.height}",
            file=sys.stderr,
        )
        return 2
    try:
        if source.suffix.lower() == ".mcap":
            pairs = _from_recording(source, args.task_id)
        else:
            data = apply_overrides(read_task_file(source), args.overrides)
            tasks = [
                Task.from_dict({**data, "free_knots": k} if k is not None else data)
                for k in (args.free_knots or [None])
            ]
            pairs = [(plan(task), task) for task in tasks]
            for sol, task in pairs:
                if not sol.ok:
                    print(
                        f"tjd plot: task {task.id!r} is {sol.status}: {sol.error['message']}",
                        file=sys.stderr,
                    )
                    return 1
        out = plot_solution(
            pairs, args.out, width_px=args.width, height_px=args.height, unit=args.unit
        )
    except InputError as exc:
        return fail("plot", input_error_text(exc))
    except TjdError as exc:
        print(f"tjd plot: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the PNG could not be written (permissions, disk full)
        print(f"tjd plot: cannot write {args.out!r}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(out)
    return 0
