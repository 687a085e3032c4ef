#!/usr/bin/env python3
"""Position-limited tasks whose limits bind, beyond the small-problem size.

For each seeded task (random steps of +-40 deg, limits 0.3-3 deg outside the
waypoints' range, rest-to-rest and from a moving start) it prints, side by
side in one run: ``tjd.plan`` (solvers built first: the median of the
repeats) and the reduced formulation on SLSQP from the planner's own start
with its two seeded extra starts, as the planner ran these tasks before
IPOPT had the position rows (the relaxation without the limits, which both
paths run first, left out); the ratio, and the two objectives' relative
difference.
Then the median ratio. Infeasible tasks show the verdict and its time.

    python tools/bench_position_limits.py            # N = 3, 7; M = 10, 20, 50
    python tools/bench_position_limits.py --quick    # smoke run: N = 3, M = 10
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import median_ms, table
from _planner_cases import random_task

import tjd
from tjd.core.planner import _run_reduced, _Search
from tjd.core.problem import Problem
from tjd.core.task import BoundaryState, Task


def limited_task(n_joints: int, n_waypoints: int, seed: int, moving: bool) -> Task:
    """``_planner_cases.random_task`` with position limits 0.3-3 deg outside its waypoints'
    range (and, ``moving``, a start velocity of up to 40 deg/s per joint)."""
    task = random_task(n_joints, n_waypoints, seed, 120_000.0)
    rng = np.random.default_rng([seed, n_joints, n_waypoints, moving])
    margin = rng.uniform(0.3, 3.0, n_joints)
    low, high = task.waypoints.min(axis=0) - margin, task.waypoints.max(axis=0) + margin
    limits = replace(task.limits, position_min=low.round(3), position_max=high.round(3))
    name = f"n{n_joints}-m{n_waypoints}-s{seed}-{'moving' if moving else 'rest'}"
    task = task.with_changes(id=name, limits=limits)
    if moving:
        start = BoundaryState(rng.uniform(-40.0, 40.0, n_joints).round(3), np.zeros(n_joints))
        task = task.with_changes(start=start)
    return task


def reduced_path(task: Task) -> tuple[float, float | None]:
    """The reduced formulation on SLSQP from the planner's start, with its two seeded extra
    starts, as the planner ran these tasks before: ([ms], best feasible objective)."""
    problem = Problem(task)
    start = problem.first_start().intervals
    began = time.perf_counter()
    search = _Search(problem, [], began + task.budget_ms / 1000.0, time.perf_counter, task.seed)
    _run_reduced(search, start)
    elapsed_ms = 1000.0 * (time.perf_counter() - began)
    evaluated = [problem.evaluate(h) if ev is None else ev for h, ev in search.candidates]
    objectives = [ev.objective for ev in evaluated if ev.feasible]
    return elapsed_ms, min(objectives) if objectives else None


def case_row(task: Task, repeats: int) -> tuple[list[object], float | None]:
    ours_ms, sol = median_ms(lambda: tjd.plan(task), repeats)  # the warm-up builds
    if sol.status == "infeasible":
        return [task.id, "infeasible", f"{ours_ms:.1f}", "-", "-", "-"], None
    slsqp_ms, slsqp_objective = reduced_path(task)
    rel = "-" if slsqp_objective is None else f"{sol.objective / slsqp_objective - 1.0:+.1e}"
    ratio = slsqp_ms / ours_ms
    return [task.id, str(sol.status), f"{ours_ms:.1f}", f"{slsqp_ms:.0f}", f"{ratio:.0f}x", rel], (
        ratio
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: N = 3, M = 10 only")
    parser.add_argument("--repeats", type=int, default=3, help="timed plans per task (default 3)")
    args = parser.parse_args()
    sizes = [(3, 10)] if args.quick else [(3, 10), (3, 20), (7, 10), (7, 20), (7, 50)]
    rows, ratios = [], []
    for n_joints, n_waypoints in sizes:
        for seed in (0,) if args.quick else (0, 1):
            for moving in (False, True):
                row, ratio = case_row(
                    limited_task(n_joints, n_waypoints, seed, moving), args.repeats
                )
                rows.append(row)
                if ratio is not None:
                    ratios.append(ratio)
    headers = ["task", "status", "tjd.plan ms", "reduced (SLSQP) ms", "ratio", "objective vs SLSQP"]
    print(table(headers, rows))
    print(f"\nmedian ratio (reduced formulation / tjd.plan): {statistics.median(ratios):.0f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
