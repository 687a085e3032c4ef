#!/usr/bin/env python3
"""Where a paper-task plan's time goes: ``tjd.plan`` timed by parts, in one process.

Each CasADi Function the SQP calls (``prepare``, the QP, ``finish``, the line
search's ``trial``) is timed per call through its zero-copy buffer, and the
planner's Python stages around the solver by wrapping them; the QPs also by
their place in the solve (the first one is a cold start in a fresh qpOASES).
Medians over ``--plans`` plans after a warm-up; instrumented, so the parts add
up to a little more than an uninstrumented plan (printed first).

    python tools/profile_paper.py                 # K_J/K_T = 0.02, 300 plans
    python tools/profile_paper.py --ratio 0.5
"""

from __future__ import annotations

import argparse
import collections
import statistics
import sys
import time
from collections.abc import Callable, Sequence

from _common import table  # also puts this checkout first on sys.path
from _planner_cases import paper_task

import tjd
from tjd.core import planner
from tjd.core.problem import Problem
from tjd.core.solvers import simultaneous, watch

__all__ = ["main"]

#: (module or class, attribute, label) of the Python stages timed around the solver.
_STAGES = (
    (Problem, "first_start", "closed-form start and its evaluation"),
    (simultaneous, "_inputs", "solver inputs"),
    (simultaneous, "_loop_result", "the solve's final evaluation"),
    (planner, "_verified_solution", "independent verification and the Solution"),
    (simultaneous, "solve_sqp_model", "the SQP loop (the Functions included)"),
)


def _timed(record: Callable[[float], None], fn: Callable) -> Callable:
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            record(time.perf_counter() - t0)

    return wrapper


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ratio", type=float, default=0.02, help="K_J/K_T (0.02)")
    parser.add_argument("--plans", type=int, default=300, help="timed plans (300)")
    args = parser.parse_args(argv)
    task = paper_task(args.ratio)
    for _ in range(50):
        tjd.plan(task)
    plain = []
    for _ in range(args.plans):
        t0 = time.perf_counter()
        tjd.plan(task)
        plain.append(time.perf_counter() - t0)

    per_plan: dict[str, list[float]] = collections.defaultdict(list)  # label -> per-plan sums
    calls: dict[str, list[float]] = collections.defaultdict(list)  # label -> every call
    current: dict[str, float] = collections.defaultdict(float)
    qp_order: list[float] = []

    def record(label: str) -> Callable[[float], None]:
        def add(seconds: float) -> None:
            current[label] += seconds
            calls[label].append(seconds)
            if label == "tjd_sqp_qp":
                qp_order.append(seconds)

        return add

    trigger = watch.Buffered.trigger

    def timed_trigger(self: watch.Buffered) -> int:
        t0 = time.perf_counter()
        try:
            return trigger(self)
        finally:
            record(self.function.name())(time.perf_counter() - t0)

    watch.Buffered.trigger = timed_trigger  # type: ignore[method-assign]
    for owner, name, label in _STAGES:
        setattr(owner, name, _timed(record(label), getattr(owner, name)))
    totals, qp_rows = [], []
    for _ in range(args.plans):
        current.clear()
        qp_order.clear()
        t0 = time.perf_counter()
        sol = tjd.plan(task)
        totals.append(time.perf_counter() - t0)
        for label, seconds in current.items():
            per_plan[label].append(seconds)
        qp_rows.append(list(qp_order))

    print(f"paper task, K_J/K_T = {args.ratio:g}: {sol.status}, {sol.iterations} iterations")
    print(f"plan median {statistics.median(plain) * 1e3:.3f} ms uninstrumented, "
          f"{statistics.median(totals) * 1e3:.3f} ms instrumented\n")  # fmt: skip
    rows = [
        [
            label,
            f"{len(calls[label]) / args.plans:.1f}",
            f"{statistics.median(calls[label]) * 1e6:.1f}",
            f"{statistics.median(per_plan[label]) * 1e3:.3f}",
        ]
        for label in sorted(per_plan, key=lambda k: -statistics.median(per_plan[k]))
    ]
    print(table(["part", "calls per plan", "median call us", "median per plan ms"], rows))
    if qp_rows and len({len(r) for r in qp_rows}) == 1 and qp_rows[0]:
        by_place = [statistics.median(col) * 1e6 for col in zip(*qp_rows, strict=True)]
        print("\nQPs by their place in the solve, median us: "
              + ", ".join(f"{us:.0f}" for us in by_place))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
