#!/usr/bin/env python3
"""Free knots: what they buy and what they cost, against the paper's model in one run.

For the paper task (configs/paper-3dof.yaml) at every Table 3 weight ratio,
and at minimum time (weights 1 / 0) for jerk limits 400 and 1000 deg/s^3,
it plans with ``free_knots`` 0 and K (default 2) side by side and prints
the objective and duration of each, whether free knots ever made the
objective worse (they must not: the family contains the paper's), and the
median planning time. Then seeded random N = 7 tasks (M = 50 and 200, one
run each: seconds per plan) with ``free_knots`` K, to the issue's targets,
and the same tasks under a budget (M = 50 1 s, M = 200 3 s; solvers built):
how much of the gain over k = 0 the budget buys. Every trajectory is
verified by the planner before it is returned.

    python tools/bench_free_knots.py            # the full run (a few minutes)
    python tools/bench_free_knots.py --quick    # smoke run: 2 ratios, 1 repeat, M = 8
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _common, when loaded by path
from _common import table
from _planner_cases import TABLE3_RATIOS, paper_task, random_task, time_plan, verdict

import tjd
from tjd.core.solution import Solution
from tjd.core.task import Task

__all__ = ["main"]

TARGET_PAPER_MS = 5.0  # paper task, free_knots 2, median over the ratios
TARGET_M200_MS = 1000.0  # N = 7, M = 200, free_knots 2
TARGET_DURATION_S = {400.0: 5.00, 1000.0: 4.85}  # minimum time, by jerk limit
#: Budgets [ms] no plan here runs out of on a slow machine: the targets are about time to
#: optimal (10 s is tjd.plan's cap; the random tasks' own defaults allow more).
PAPER_BUDGET_MS = 10_000.0
RANDOM_BUDGET_MS = 120_000.0


def with_knots(task: Task, free_knots: int) -> Task:
    return task.with_changes(free_knots=free_knots)


def min_time_task(jerk: float) -> Task:
    """The paper task at minimum time (weights 1 / 0) with jerk limit ``jerk`` [deg/s^3]."""
    task = paper_task(0.0, PAPER_BUDGET_MS)
    limits = dataclasses.replace(task.limits, jerk=np.full(task.limits.velocity.shape, jerk))
    return task.with_changes(limits=limits)


def _row(name: str, base: Solution, free: Solution, ms: float) -> list[object]:
    worse = free.objective > base.objective * (1 + 1e-9)
    return [
        name,
        f"{base.objective:.6f}",
        f"{free.objective:.6f}",
        f"{base.duration:.3f}",
        f"{free.duration:.3f}",
        free.status,
        "WORSE" if worse else "no",
        f"{ms:.1f}",
        str(free.iterations),
    ]


def paper_rows(
    ratios: Sequence[float], free_knots: int, repeats: int
) -> tuple[list[list[object]], list[float], dict[float, float], bool]:
    """Rows per case, the planning times [ms] of the Table 3 cases, the minimum-time
    durations [s] by jerk limit, and whether free knots were never worse."""
    cases = [(f"Table 3 K_J/K_T = {r:g}", paper_task(r, PAPER_BUDGET_MS), None) for r in ratios]
    cases += [(f"min time, jerk {j:g}", min_time_task(j), j) for j in TARGET_DURATION_S]
    rows, times, durations, never_worse = [], [], {}, True
    for name, task, jerk in cases:
        base = time_plan(with_knots(task, 0), "sqp", 1).solution
        timing = time_plan(with_knots(task, free_knots), "sqp", repeats)
        free = timing.solution
        rows.append(_row(name, base, free, timing.median_ms))
        never_worse &= free.objective <= base.objective * (1 + 1e-9)
        if jerk is None:
            times.append(timing.median_ms)
        else:
            durations[jerk] = free.duration
    return rows, times, durations, never_worse


def random_rows(sizes: Sequence[int], free_knots: int) -> tuple[list[list[object]], dict]:
    rows, ms_by_m = [], {}
    for m in sizes:
        task = random_task(7, m, 0, RANDOM_BUDGET_MS)
        base = time_plan(with_knots(task, 0), "sqp", 1, cap_s=0.0).solution
        timing = time_plan(with_knots(task, free_knots), "sqp", 1, cap_s=0.0)
        rows.append(_row(f"random N=7 M={m}", base, timing.solution, timing.median_ms))
        ms_by_m[m] = (timing.median_ms, timing.solution.status, base, timing.solution)
    return rows, ms_by_m


def anytime_rows(by_m: dict, free_knots: int, budgets_ms: dict[int, float]) -> list[list[object]]:
    """The random tasks of :func:`random_rows` again under ``budgets_ms`` (by M), their
    solvers built by then: what the budget buys between k = 0 and the optimum found."""
    rows = []
    for m, budget_ms in budgets_ms.items():
        _, _, base, best = by_m[m]
        task = with_knots(random_task(7, m, 0, budget_ms), free_knots)
        t0 = time.perf_counter()
        sol = tjd.plan(task)
        wall_ms = (time.perf_counter() - t0) * 1e3
        gained = (base.objective - sol.objective) / (base.objective - best.objective)
        rows.append(
            [
                f"random N=7 M={m}, budget {budget_ms:g} ms",
                f"{wall_ms:.0f}",
                sol.status,
                f"{base.objective:.4f}",
                f"{sol.objective:.4f}",
                f"{best.objective:.4f}",
                f"{gained * 100:.0f} %",
            ]
        )
    return rows


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--free-knots", type=int, default=2, help="free knots per gap (default 2)")
    ap.add_argument("--repeats", type=int, default=9, help="timed runs per paper case")
    ap.add_argument("--quick", action="store_true", help="smoke run")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    ratios = (0.02, 0.0) if args.quick else TABLE3_RATIOS
    repeats = 1 if args.quick else args.repeats
    sizes = (8,) if args.quick else (50, 200)
    k = args.free_knots
    headers = [
        "case",
        "objective k=0",
        f"objective k={k}",
        "duration k=0 [s]",
        f"duration k={k} [s]",
        f"status k={k}",
        "worse",
        f"plan ms k={k} (median)",
        f"iterations k={k} (with k=0's)",
    ]
    rows, paper_ms, durations, never_worse = paper_rows(ratios, k, repeats)
    more, by_m = random_rows(sizes, k)
    print(f"## Free knots: {k} per waypoint gap against the paper's model\n")
    print(table(headers, rows + more))
    paper_median = statistics.median(paper_ms)
    targets = [
        ["never worse than free_knots 0", "every case", "yes" if never_worse else "no"],
        ["paper task, median over Table 3", f"<= {TARGET_PAPER_MS:g} ms", f"{paper_median:.1f} ms"],
    ]
    verdicts = [never_worse, paper_median <= TARGET_PAPER_MS]
    for jerk, goal in TARGET_DURATION_S.items():
        targets.append(
            [f"minimum time at jerk {jerk:g}", f"<= {goal:.2f} s", f"{durations[jerk]:.3f} s"]
        )
        verdicts.append(durations[jerk] <= goal)
    budgets = {8: 100.0} if args.quick else {50: 1000.0, 200: 3000.0}
    print("\n## Anytime (warm): the same random tasks under a budget\n")
    headers = ["case", "wall ms", "status", "objective k=0", "objective", "optimum found"]
    print(table([*headers, "of the gain"], anytime_rows(by_m, k, budgets)))
    if 200 in by_m:
        ms, status, _, _ = by_m[200]
        targets.append(
            ["N=7 M=200 to optimal", f"<= {TARGET_M200_MS:g} ms", f"{ms:.0f} ms ({status})"]
        )
        verdicts.append(ms <= TARGET_M200_MS and status == "optimal")
    print("\n## Targets\n")
    print(
        table(
            ["target", "goal", "measured", "verdict"],
            [[*t, verdict(v)] for t, v in zip(targets, verdicts, strict=True)],
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
