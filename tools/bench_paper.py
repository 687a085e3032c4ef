#!/usr/bin/env python3
"""Against the paper: our sqp and ga on the paper's task for every row of Table 3.

For each K_J/K_T of Table 3 (0.5 ... 0.02 and 0) both methods plan the
paper's task (3 joints, Tables 1-2 limits, jerk limit 400 deg/s^3,
min_interval 0.05 s) with weights time 1, jerk = K_J/K_T. Printed per row:
objective (``w_time * duration + w_jerk * sum_j max|jerk_j|``), duration,
peak jerk per joint, whether the trajectory passes independent verification
(:func:`tjd.core.verify.verify_trajectory` and :func:`tjd.core.verify.dense_check`),
the median solve time, and beside them the paper's reported duration and
J1..J3 maxima ("Proposed method" columns of Table 3).

A second table evaluates the paper's own intervals, for the two ratios it
gives them (0.02 and 0.3), in our model and marks them INFEASIBLE where they
break a limit (docs/errata.md: at 0.02 joint 2 peaks at 96.6 deg/s^2 > 75).

    python tools/bench_paper.py               # plain text
    python tools/bench_paper.py --markdown    # markdown for the README
    python tools/bench_paper.py --quick       # smoke run: 3 ratios, 1 repeat
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _common, when loaded by path
from _common import median_ms, table
from _planner_cases import PAPER, paper_task

import tjd
from tjd.core.problem import Problem
from tjd.core.solution import Solution
from tjd.core.task import Task
from tjd.core.trajectory import Trajectory
from tjd.core.verify import LimitViolation, dense_check, limit_violations, verify_trajectory
from tjd.errors import VerificationError

__all__ = ["PAPER_INTERVALS", "TABLE3", "check", "evaluate_paper_intervals", "main"]

# Table 3, "Proposed method": K_J/K_T -> (duration [s], J1, J2, J3 max [deg/s^3]).
TABLE3: dict[float, tuple[float, float, float, float]] = {
    0.5: (11.483, 6.33, 5.56, 6.32),
    0.4: (10.284, 8.71, 7.85, 8.74),
    0.3: (9.777, 10.22, 8.82, 10.23),
    0.2: (8.665, 14.78, 12.75, 14.80),
    0.15: (8.389, 15.99, 14.63, 16.11),
    0.1: (7.433, 23.86, 18.21, 23.86),
    0.05: (6.884, 29.66, 23.15, 30.08),
    0.02: (6.087, 29.94, 31.77, 50.74),
    0.0: (4.896, 79.76, 58.89, 99.86),
}
# The intervals the paper reports (§6), in [s].
PAPER_INTERVALS: dict[float, tuple[float, ...]] = {
    0.02: (0.6017, 1.6992, 1.4349, 1.2623, 1.0895),
    0.3: (1.0301, 2.9256, 2.3687, 1.9771, 1.4761),
}
QUICK_RATIOS = (0.3, 0.02, 0.0)


def check(traj: Trajectory, task: Task) -> str:
    """``"yes"`` when ``traj`` passes exact and dense verification, else the first failure."""
    try:
        verify_trajectory(traj, task)
        dense_check(traj, task)
    except VerificationError as exc:
        return f"NO: {exc}"
    return "yes"


def limit_breaches(peaks: dict[str, list[float]], task: Task) -> list[str]:
    """Human-readable list of limits the peaks exceed (``joint quantity peak > limit``)."""
    return [
        f"{v.joint} {v.limit} {v.value:.1f} > {v.bound:g}"
        for v in sorted(limit_violations(peaks, task.limits, task.joints), key=_table_order)
    ]


def _table_order(v: LimitViolation) -> tuple[int, int]:
    # by quantity (velocity, acceleration, jerk), then joint: the order the tables print
    order = ("velocity", "acceleration", "jerk", "position_min", "position_max")
    return (order.index(v.limit), v.joint_index)


def evaluate_paper_intervals(ratio: float, h: Sequence[float]) -> dict[str, object]:
    """The paper's intervals ``h`` (shape (M+1,) in [s]) in our model: peaks, objective, verdict."""
    task = paper_task(ratio)
    problem = Problem(task)
    ks = problem.states(np.asarray(h, dtype=float))
    traj = Trajectory(ks.knot_times, ks.position, ks.acceleration)
    peaks = traj.peaks()
    breaches = limit_breaches(peaks, task)
    objective = task.weights.time * traj.duration + task.weights.jerk * float(np.sum(peaks["jerk"]))
    return {
        "duration": traj.duration,
        "objective": objective,
        "peaks": peaks,
        "breaches": breaches,
        "verified": check(traj, task),
    }


def solve(ratio: float, method: str, repeats: int) -> tuple[Solution, float]:
    """Plan the paper task at ``ratio`` with ``method``; return the Solution and the median wall
    time in [ms]."""
    task = paper_task(ratio)
    ms, sol = median_ms(lambda: tjd.plan(task, method=method), repeats)
    return sol, ms


TABLE3_HEADERS = [
    "K_J/K_T",
    "method",
    "objective",
    "duration s",
    "J1 max",
    "J2 max",
    "J3 max",
    "feasible",
    "solve ms",
    "paper duration s",
    "paper J1",
    "paper J2",
    "paper J3",
]
INTERVALS_HEADERS = [
    "K_J/K_T",
    "paper h s",
    "duration s",
    "objective",
    "J1 max",
    "J2 max",
    "J3 max",
    "j2 accel peak",
    "j2 vel peak",
    "verdict in our model",
    "paper duration s",
    "paper J1",
    "paper J2",
    "paper J3",
]


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--markdown", action="store_true", help="print markdown (headings, pipe tables)"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="smoke run: ratios 0.3, 0.02, 0 with one timed run each",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=None,
        help="timed runs per method and ratio (default 5; 1 with --quick)",
    )
    return parser.parse_args(argv)


def heading(text: str, markdown: bool) -> str:
    return f"### {text}\n" if markdown else f"{text}\n{'=' * len(text)}\n"


def table3_rows(ratios: Sequence[float], repeats: int) -> tuple[list[list[str]], bool, bool]:
    """Table 3's rows for ``ratios``, whether every trajectory verified, whether sqp's objective
    is never worse than ga's."""
    rows = []
    all_ok, sqp_not_worse = True, True
    for ratio in ratios:
        paper = TABLE3[ratio]
        results = {m: solve(ratio, m, repeats) for m in ("sqp", "ga")}
        for method, (sol, ms) in results.items():
            verdict = check(sol.trajectory(), paper_task(ratio)) if sol.ok else f"NO: {sol.status}"
            all_ok &= verdict == "yes"
            jerk = sol.peak["jerk"] if sol.peak else [float("nan")] * 3
            rows.append(
                [
                    f"{ratio:g}",
                    method,
                    f"{sol.objective:.4f}",
                    f"{sol.duration:.4f}",
                    *(f"{x:.2f}" for x in jerk),
                    verdict,
                    f"{ms:.1f}",
                    f"{paper[0]:.3f}",
                    *(f"{x:.2f}" for x in paper[1:]),
                ]
            )
        sqp_obj, ga_obj = results["sqp"][0].objective, results["ga"][0].objective
        sqp_not_worse &= sqp_obj <= ga_obj * (1.0 + 1e-9)
    return rows, all_ok, sqp_not_worse


def intervals_rows() -> list[list[str]]:
    """The paper's own intervals evaluated in our model, one row per ratio it gives them for."""
    rows = []
    for ratio, h in PAPER_INTERVALS.items():
        ev = evaluate_paper_intervals(ratio, h)
        pk = ev["peaks"]
        breaches = ev["breaches"]
        verdict = (
            "INFEASIBLE: " + "; ".join(breaches)
            if breaches
            else ("feasible" if ev["verified"] == "yes" else ev["verified"])
        )
        rows.append(
            [
                f"{ratio:g}",
                "[" + ", ".join(f"{x:.4f}" for x in h) + "]",
                f"{ev['duration']:.4f}",
                f"{ev['objective']:.4f}",
                *(f"{x:.2f}" for x in pk["jerk"]),
                f"{pk['acceleration'][1]:.2f}",
                f"{pk['velocity'][1]:.2f}",
                verdict,
                f"{TABLE3[ratio][0]:.3f}",
                *(f"{x:.2f}" for x in TABLE3[ratio][1:]),
            ]
        )
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    md = args.markdown
    repeats = args.repeats or (1 if args.quick else 5)
    ratios = QUICK_RATIOS if args.quick else tuple(TABLE3)
    lim = PAPER["limits"]
    title = "tjd against the paper (Table 3, proposed method)"
    print(heading(title + (" (--quick)" if args.quick else ""), md))
    print(
        f"Task: paper §5, waypoints {PAPER['waypoints']} deg; limits velocity {lim['velocity']} "
        f"deg/s, acceleration {lim['acceleration']} deg/s^2, jerk {lim['jerk']} deg/s^3; "
        f"min_interval {PAPER['min_interval']} s; weights time 1, jerk = K_J/K_T. Objective = "
        "duration + K_J/K_T * (J1 + J2 + J3). Feasible = passes tjd.core.verify (exact peaks) "
        "and dense_check (sampled). Solve time: median wall time of tjd.plan over "
        f"{repeats} run(s) after a warm-up.\n"
    )
    rows, all_ok, sqp_not_worse = table3_rows(ratios, repeats)
    print(table(TABLE3_HEADERS, rows, markdown=md))
    print(
        f"\nsqp objective <= ga objective on every row: {'yes' if sqp_not_worse else 'NO'}; "
        f"every trajectory verified feasible: {'yes' if all_ok else 'NO'}\n"
    )
    print(heading("The paper's own intervals evaluated in our model", md))
    print(table(INTERVALS_HEADERS, intervals_rows(), markdown=md))
    print(
        "\nThe paper's J1 and J3 at its own h are reproduced; its J2 is not (docs/errata.md), "
        "and at 0.02 its timing breaks joint 2's acceleration limit, so Table 3's totals are "
        "not targets."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
