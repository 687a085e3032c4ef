"""``tjd replay FILE|DIR...``: re-plan recorded tasks and compare (exit 0 / 1 / 2)."""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["HELP", "add_arguments", "main"]

HELP = (
    "re-plan recorded tasks and compare with the recorded solutions "
    "(0 ok, 1 regressed, 2 unreadable)"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``tjd replay``."""
    parser.add_argument(
        "paths",
        nargs="+",
        metavar="FILE|DIR",
        help="MCAP recordings, or directories of them (read in name order)",
    )
    parser.add_argument(
        "--rtol",
        type=float,
        default=1e-6,
        help="relative tolerance for objectives and intervals (default 1e-6)",
    )
    parser.add_argument(
        "--budget-scale",
        type=float,
        default=1.0,
        metavar="F",
        help="multiply every task's budget_ms by F (default 1); tasks recorded optimal "
        "get at least 10x: a converged run does not depend on its budget",
    )
    parser.add_argument(
        "--feasible-rtol",
        type=float,
        default=None,
        metavar="R",
        help="objective tolerance for tasks recorded 'feasible' (cut by their budget, "
        "so their result depends on the machine's speed); default: --rtol",
    )
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def main(args: argparse.Namespace) -> int:
    """Run the replay; exit 0 when nothing regressed, 1 when something did, 2 when no input was
    readable."""
    from ..replay.runner import replay_paths

    try:
        report = replay_paths(
            args.paths,
            rtol=args.rtol,
            budget_scale=args.budget_scale,
            feasible_rtol=args.feasible_rtol,
        )
    except ValueError as exc:
        print(f"tjd replay: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report.to_dict(), indent=2, allow_nan=True))
    elif any(f.readable for f in report.files):  # nothing readable: the errors below say it all
        print(report.format_table())
    for f in report.files:
        if not f.readable:
            print(f"tjd replay: cannot read {f.path}: {f.error}", file=sys.stderr)
    return report.exit_code


if __name__ == "__main__":  # pragma: no cover - convenience
    p = argparse.ArgumentParser(prog="tjd replay", description=HELP)
    add_arguments(p)
    sys.exit(main(p.parse_args()))
