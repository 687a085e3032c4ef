#!/usr/bin/env python3
"""Multi-start study of the small-problem path (SQP + qpOASES): when do extra starts help?

For every seeded task of the study (Table 3 with and without the jerk limit,
and random tasks of N = 1..7 joints and M = 2..8 waypoints, N = 1 up to
M = 18, that the small backend plans: rest-to-rest and moving-start, with
and without jerk weight and limit), the first start of the planner and
``--extra`` seeded extra starts are solved one by one, as
:func:`tjd.core.planner._multi_start` does. Printed: how often the planner's
two extra starts improve on the first start, by joint count, and whether the
planner's rule (skip the extra starts after a first start that settled,
:func:`tjd.core.planner._settled`, on tasks where
:func:`tjd.core.planner.may_settle`) ever returns a worse objective than the
three starts.
The result is docs/solver.md's evidence for that rule.

    python tools/study_starts.py                  # seeds 0..9 (a few minutes)
    python tools/study_starts.py --seeds 0 40     # the documented study
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from collections.abc import Iterator, Sequence

import numpy as np
from _common import table  # also puts this checkout first on sys.path
from _planner_cases import TABLE3_RATIOS, paper_task

import tjd
from tjd.core.planner import SQP_EXTRA_STARTS, _settled, may_settle, takes_proximal_first_step
from tjd.core.problem import Problem
from tjd.core.solvers.reduced import SqpResult
from tjd.core.solvers.simultaneous import Backend, solve_simultaneous, structure_key
from tjd.core.task import Task, TaskDefaults

__all__ = ["main", "study_tasks"]

#: Relative objective difference counted as "better": issue 9's "the same optimum"
#: (smaller differences are the solvers' tolerances, not another local optimum).
RTOL = 1e-7


def _random_task(n: int, m: int, seed: int, jerk_limit: bool) -> Task:
    """A seeded task: uneven steps every third seed, random limits on odd seeds,
    a moving start every fifth, the jerk weight cycling through 0, 0.02, 0.2."""
    rng = np.random.default_rng([7, seed, n, m])
    start = rng.uniform(-30, 30, size=(1, n))
    steps = rng.uniform(-40, 40, size=(m - 1, n))
    if seed % 3 == 2:
        steps *= rng.uniform(0, 1, size=(m - 1, 1)) ** 2
    waypoints = np.vstack([start, start + np.cumsum(steps, axis=0)])
    if seed % 2 == 0:
        limits = {"velocity": [100.0] * n, "acceleration": [150.0] * n}
        jerk = [600.0] * n
    else:
        limits = {
            "velocity": rng.uniform(50, 200, n).round(1).tolist(),
            "acceleration": rng.uniform(50, 300, n).round(1).tolist(),
        }
        jerk = rng.uniform(200, 2000, n).round(1).tolist()
    if jerk_limit:
        limits["jerk"] = jerk
    spec = {
        "id": f"r{n}-{m}-{seed}-{'j' if jerk_limit else 'n'}",
        "joints": [f"j{i}" for i in range(n)],
        "waypoints": waypoints.round(4).tolist(),
        "limits": limits,
        "weights": {"time": 1.0, "jerk": [0.0, 0.02, 0.2][seed % 3 if n > 1 else (seed // 2) % 3]},
        "min_interval": 0.01,
        "budget_ms": 60_000,
    }
    if seed % 5 == 4:
        scale = rng.uniform(-0.5, 0.5, n)
        spec["start"] = {"velocity": (np.array(limits["velocity"]) * scale).round(3).tolist()}
    return Task.from_dict(spec, TaskDefaults(max_budget_ms=60_000))


def _property_task(n: int, m: int, seed: int) -> Task:
    """A task drawn like tests/core/test_planner.py's property tests (rest to rest)."""
    rng = np.random.default_rng([11, seed, n, m])
    limits = {
        "velocity": rng.uniform(10, 200, n).tolist(),
        "acceleration": rng.uniform(10, 300, n).tolist(),
    }
    if seed % 2 == 0:
        limits["jerk"] = rng.uniform(50, 2000, n).tolist()
    spec = {
        "id": f"p{n}-{m}-{seed}",
        "joints": [f"j{i}" for i in range(n)],
        "waypoints": rng.uniform(-150, 150, (m, n)).tolist(),
        "limits": limits,
        "weights": {"time": 1.0, "jerk": [0.0, 0.005, 0.02, 0.1, 0.5][seed % 5]},
        "min_interval": [0.01, 0.05][(seed // 2) % 2],
        "budget_ms": 60_000,
    }
    return Task.from_dict(spec, TaskDefaults(max_budget_ms=60_000))


def study_tasks(
    seeds: range, min_joints: int = 1, family: str = "study", max_joints: int = 7
) -> Iterator[Task]:
    """The study's tasks that the small backend plans (Table 3 first).

    ``family`` "study": Table 3 and :func:`_random_task`; "property":
    :func:`_property_task`, the property tests' distribution.
    """
    if family == "property":
        for n in range(min_joints, max_joints + 1):
            for m in range(2, 19 if n == 1 else 9):
                for seed in seeds:
                    task = _property_task(n, m, seed)
                    if structure_key(Problem(task)).backend is Backend.SQP_QPOASES:
                        yield task
        return
    if min_joints <= 3 <= max_joints:
        for jerk_limit in (True, False):
            for ratio in TABLE3_RATIOS:
                task = paper_task(ratio).with_changes(id=f"table3-{ratio}-{jerk_limit}")
                if not jerk_limit:
                    task = task.with_changes(
                        limits=tjd.Limits(task.limits.velocity, task.limits.acceleration)
                    )
                yield task
    for n in range(min_joints, max_joints + 1):
        for m in range(2, 19 if n == 1 else 9):
            for seed in seeds:
                for jerk_limit in (True, False):
                    task = _random_task(n, m, seed, jerk_limit)
                    if structure_key(Problem(task)).backend is Backend.SQP_QPOASES:
                        yield task


def _objective(problem: Problem, result: SqpResult, extra: Sequence[np.ndarray]) -> float:
    """The best feasible objective among a start's candidates (as tjd.plan picks them)."""
    points = list(extra)
    if result.best_feasible is not None:
        points.append(result.best_feasible)
    points.append(problem.polished(result.intervals))
    values = [ev.objective for ev in map(problem.evaluate, points) if ev.feasible]
    return min(values, default=np.inf)


def run_case(task: Task, extra: int) -> tuple[SqpResult, list[float]]:
    """The first start's result and every start's objective, as the planner runs them."""
    problem = Problem(task)
    start, first_fallback, _ = problem.first_start()
    fallback = [] if first_fallback is None else [first_fallback]
    rng = np.random.default_rng(0 if task.seed is None else task.seed)
    starts = [start] + [start * rng.uniform(0.5, 2.0, start.size) for _ in range(extra)]
    first, objectives = None, []
    proximal = takes_proximal_first_step(problem)  # the planner's first step
    for k, h0 in enumerate(starts):
        if k > 0 and problem.rests_at_ends:
            h0 = problem.scale_to_best(h0)
        result = solve_simultaneous(problem, h0, proximal_first_step=proximal)
        first = result if k == 0 else first
        objectives.append(_objective(problem, result, fallback if k == 0 else ()))
    assert first is not None
    return first, objectives


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs=2, default=(0, 10), metavar=("FROM", "TO"))
    parser.add_argument("--min-joints", type=int, default=1)
    parser.add_argument("--max-joints", type=int, default=7)
    parser.add_argument("--extra", type=int, default=10, help="extra starts per case (10)")
    parser.add_argument("--family", choices=("study", "property"), default="study")
    parser.add_argument("--json", default=None, help="also write every case to this file")
    args = parser.parse_args(argv)
    n_three = 1 + SQP_EXTRA_STARTS
    cases = collections.Counter()
    helped = collections.Counter()  # the planner's extra starts beat the first start
    more = collections.Counter()  # starts beyond the planner's beat its best
    skipped = collections.Counter()  # the rule skips the extra starts
    broken: list[list[object]] = []  # the rule skips them and they would have helped
    dump: list[dict] = []
    for task in study_tasks(range(*args.seeds), args.min_joints, args.family, args.max_joints):
        first, objectives = run_case(task, max(args.extra, SQP_EXTRA_STARTS))
        n = task.n_joints
        dump.append(
            {
                "id": task.id,
                "n": n,
                "m": task.n_waypoints,
                "jerk_weight": task.weights.jerk,
                "jerk_limit": task.limits.jerk is not None,
                "rest": task.rests_at_ends,
                "iterations": first.iterations,
                "message": first.message,
                "settled": _settled(first),
                "may_settle": may_settle(Problem(task)),
                "objectives": objectives,
            }
        )
        cases[n] += 1
        best3 = min(objectives[:n_three])
        gain = (objectives[0] - best3) / best3
        helped[n] += gain > RTOL
        more[n] += (best3 - min(objectives)) / min(objectives) > RTOL
        if may_settle(Problem(task)) and _settled(first):
            skipped[n] += 1
            if gain > RTOL:
                broken.append([task.id, first.iterations, f"{gain:+.2e}"])
    rows = [
        [n, cases[n], helped[n], more[n], skipped[n] if n > 1 else "- (never)"]
        for n in sorted(cases)
    ]
    print(f"# Multi-start study ({args.family}), seeds {args.seeds[0]}..{args.seeds[1] - 1}\n")
    headers = ["N", "cases", "2 extra starts better", f"{args.extra} better than 3"]
    headers.append("rule: 1 start")
    print(table(headers, rows))
    print(f"\ncases where the rule skips extra starts that would have helped: {len(broken)}")
    if broken:
        print(table(["task", "first-start iterations", "gain"], broken))
    if args.json:
        with open(args.json, "w") as out:
            json.dump(dump, out)
    return 1 if broken else 0


if __name__ == "__main__":
    sys.exit(main())
