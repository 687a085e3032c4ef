#!/usr/bin/env python3
"""Free knots at scale by windows (issue 10): a block-coordinate first phase, measured.

The refinement of the k = 0 optimum with free knots (``free_knots`` 2,
N = 7) against a windowed first phase: the waypoint sequence cut into
windows of ``--gaps`` waypoint gaps; each window's free-knot problem solved
by IPOPT (scalar expressions, one build per window shape) with the state
(position, velocity, acceleration) at its two end waypoints fixed to the
current trajectory's and the objective the global one restricted to the
window (time, plus the jerk weight times each joint's peak |jerk|, where
the peak of the trajectory outside the window is a lower bound of the
window's epigraph: exact block-coordinate descent on the global
objective); windows one after the other (Gauss-Seidel), then the same with
the cuts shifted by half a window. The stitched trajectory (C2, through
every waypoint: the spline is re-solved from the stitched knots) is then
handed to the global model: the shipped two stages, or one stage with a
barrier kept small. docs/solver.md ("Free knots by windows") has the
results: the windows do not win, and this script is the measurement.

Columns: wall time [s] of the whole refinement after the k = 0 plan (the
solvers built beforehand), IPOPT iterations, objective, status; the
windowed rows also the objective after the windows; "optimum, primal" is
one stage started from the shipped path's optimum itself (its primal
point, no multipliers): the least any primal start can cost. The anytime
rows: the k = 0 plan, then the refinement (shipped: ``tjd.plan`` with the
budget; windows: as many windows as fit), objective within the budget.

    python tools/study_windows.py                 # M = 50, 100, 200, seeds 0 and 1
    python tools/study_windows.py --quick         # smoke run: M = 8 and 12, seed 0
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _common, when loaded by path
from _common import table
from _planner_cases import random_task

import tjd
from tjd.core.free_knots import refine_with_free_knots, subdivide
from tjd.core.knots import KnotKind, KnotLayout, knot_layout
from tjd.core.problem import Problem
from tjd.core.solvers.ipopt_model import ipopt_nlp, ipopt_options
from tjd.core.solvers.model import build_model, row_bounds
from tjd.core.solvers.simultaneous import _built, _inputs, _point, solve_simultaneous
from tjd.core.solvers.structure import Backend, StructureKey, structure_key
from tjd.core.solvers.watch import IterationWatch, silent_stdout
from tjd.core.spline import KnotStates
from tjd.core.task import Task
from tjd.core.trajectory import Trajectory
from tjd.core.verify import verify_trajectory

__all__ = ["main"]

FREE_KNOTS = 2
#: The windows' limits are this much (relative) inside the task's: IPOPT meets its
#: rows to its tolerance only, and a stitched window 1e-8 over a limit is not feasible.
WINDOW_MARGIN = 1e-6
WINDOW_TOL = 1e-6  # IPOPT's tolerance in a window
WINDOW_SPACING = 1e-2  # the knot-spacing weight in a window (the first stage's)
#: The one-stage global solve from a near-optimal primal point: bounds barely pushed
#: and the barrier capped (from the optimum itself 20 iterations at M = 50, seed 0,
#: against 58 with IPOPT's defaults and 26 with a monotone barrier from 1e-8).
SMALL_BARRIER = {"ipopt.bound_push": 1e-10, "ipopt.bound_frac": 1e-10, "ipopt.mu_max": 1e-6}
BUDGET_MS = 120_000.0  # to optimal: a budget no case runs out of


@dataclass(frozen=True)
class WindowKey(StructureKey):
    """A window's structure: the global layout's knots ``kinds`` from one waypoint to another."""

    kinds: tuple[KnotKind, ...] = field(default=())

    @property
    def layout(self) -> KnotLayout:
        index = [i for i, kind in enumerate(self.kinds) if kind is KnotKind.WAYPOINT]
        return KnotLayout(self.kinds, np.array(index, dtype=int))

    @property
    def n_knots(self) -> int:
        return len(self.kinds)


class WindowSolver(NamedTuple):
    key: WindowKey
    solver: ca.Function
    watch: IterationWatch  # stops a window at the deadline
    lbg: np.ndarray
    ubg: np.ndarray


@lru_cache(maxsize=64)
def window_solver(kinds: tuple[KnotKind, ...], n_joints: int) -> WindowSolver:
    """IPOPT on one window shape: the free-knot model with the window's end states as the
    boundary parameters, its jerk epigraph (the peak outside the window its lower bound)."""
    m = sum(kind is KnotKind.WAYPOINT for kind in kinds)
    key = WindowKey(m, n_joints, True, True, Backend.IPOPT, FREE_KNOTS, False, kinds)
    x, p, f, g, rows = build_model(
        key, continuous_peaks=True, scalar=True, regularise=True, regularisation=WINDOW_SPACING
    )
    watch = IterationWatch(f"window_{m}", x.shape[0], g.shape[0], p.shape[0])
    _, options = ipopt_options(watch, True)
    with silent_stdout():
        solver = ca.nlpsol(
            "window",
            "ipopt",
            {"x": x, "p": p, "f": f, "g": g},
            {**options, "ipopt.tol": WINDOW_TOL},
        )
    return WindowSolver(key, solver, watch, *row_bounds(*rows))


def _window_inputs(
    problem: Problem, states: KnotStates, span: tuple[int, int], built: WindowSolver
) -> dict[str, np.ndarray]:
    """The window solver's inputs for knots ``span`` = (first, last) of ``states``."""
    (ka, kb), layout, n = span, built.key.layout, problem.waypoints.shape[1]
    inside = np.zeros(states.jerk.shape[0], dtype=bool)
    inside[ka:kb] = True
    peak_in = np.abs(states.jerk[inside]).max(axis=0)
    peak_out = np.abs(states.jerk[~inside]).max(axis=0) if (~inside).any() else np.zeros(n)
    p_scale = np.maximum(np.abs(problem.waypoints).max(axis=0), 1.0)
    shrink = 1.0 - WINDOW_MARGIN
    lim = problem.limits
    v_lim, a_lim, j_lim = lim.velocity * shrink, lim.acceleration * shrink, lim.jerk * shrink
    j_ref = np.maximum(np.maximum(peak_in, peak_out), 1e-9)
    params = np.concatenate(
        [
            (states.position[layout.waypoint_knots + ka] / p_scale).T.ravel(),
            *(v_lim, a_lim, j_lim, p_scale, j_ref),
            *(states.velocity[ka], states.acceleration[ka]),
            *(states.velocity[kb], states.acceleration[kb]),
            [problem.weights.time, problem.weights.jerk],
        ]
    )
    free = layout.free_position_knots + ka
    h = states.intervals[ka:kb]
    parts = [  # (start, lower, upper): intervals, accelerations, positions, epigraphs, fractions
        (h, problem.min_intervals(states.intervals.size)[ka:kb], np.inf),
        ((states.acceleration[ka + 1 : kb] / a_lim).T.ravel(), -1.0, 1.0),
        ((states.position[free] / p_scale).T.ravel(), -np.inf, np.inf),
        (np.ones(n), peak_out / j_ref, j_lim / j_ref),
        ((states.jerk[ka:kb] / j_ref).T.ravel(), -1.0, 1.0),
    ]
    x0, lbx, ubx = (
        np.concatenate([np.broadcast_to(part[i], part[0].shape) for part in parts])
        for i in range(3)
    )
    return {"x0": np.clip(x0, lbx, ubx), "p": params, "lbx": lbx, "ubx": ubx}


def solve_window(
    problem: Problem,
    states: KnotStates,
    span: tuple[int, int],
    kinds: tuple[KnotKind, ...],
    deadline: float | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """The window ``span`` re-optimised (stopped at ``deadline``, a time.perf_counter()):
    (intervals, all knot positions, IPOPT iterations)."""
    ka, kb = span
    n = problem.waypoints.shape[1]
    built = window_solver(tuple(kinds[ka : kb + 1]), n)
    inputs = _window_inputs(problem, states, span, built)
    built.watch.reset(deadline, time.perf_counter)
    out = built.solver(**inputs, lbg=built.lbg, ubg=built.ubg)
    x = np.array(out["x"]).ravel()
    n_i, free = kb - ka, built.key.layout.free_position_knots + ka
    offset = n_i + (n_i - 1) * n
    p_scale = np.maximum(np.abs(problem.waypoints).max(axis=0), 1.0)
    h = states.intervals.copy()
    h[ka:kb] = x[:n_i]
    positions = states.position.copy()
    positions[free] = x[offset : offset + free.size * n].reshape(n, free.size).T * p_scale
    return h, positions, int(built.solver.stats()["iter_count"])


def window_spans(m: int, gaps: int, offset: int) -> list[tuple[int, int]]:
    """Windows of ``gaps`` waypoint gaps, the first cut after ``offset`` gaps (0: ``gaps``),
    as (first, last) knot indices of the free-knot layout."""
    index = knot_layout(m, FREE_KNOTS).waypoint_knots
    cuts = sorted({0, m - 1, *range(offset or gaps, m - 1, gaps)})
    return [(int(index[a]), int(index[b])) for a, b in itertools.pairwise(cuts)]


class Windowed(NamedTuple):
    states: KnotStates
    objective: float
    iterations: int
    windows: int  # windows solved


def windowed(
    problem: Problem,
    start: KnotStates,
    gaps: int,
    sweeps: int,
    deadline: float = np.inf,
) -> Windowed:
    """``sweeps`` sweeps of windows from ``start``, the cuts shifted by half a window every
    other sweep; a window's answer is kept when it is feasible and lowers the objective.
    Stops before a window whose mean time no longer fits before ``deadline`` (a
    time.perf_counter()), and a window at it."""
    m = problem.waypoints.shape[0]
    kinds = knot_layout(m, FREE_KNOTS).kinds
    best = problem.evaluate(start.intervals, start.position).objective
    states, iterations, solved, began = start, 0, 0, time.perf_counter()
    for sweep in range(sweeps):
        for span in window_spans(m, gaps, gaps // 2 if sweep % 2 else 0):
            now = time.perf_counter()
            if now >= deadline or (solved and now + (now - began) / solved > deadline):
                return Windowed(states, best, iterations, solved)
            cut = None if np.isinf(deadline) else deadline
            h, positions, its = solve_window(problem, states, span, kinds, cut)
            iterations, solved = iterations + its, solved + 1
            ev = problem.evaluate(h, positions)
            if ev.feasible and ev.objective < best:
                states, best = problem.states(h, knot_positions=positions), ev.objective
    return Windowed(states, best, iterations, solved)


@lru_cache(maxsize=8)
def small_barrier_solver(key: StructureKey) -> ca.Function:
    x, p, f, g, _ = ipopt_nlp(key)
    watch = IterationWatch("small_barrier", x.shape[0], g.shape[0], p.shape[0])
    _, options = ipopt_options(watch, True)
    options.pop("iteration_callback")
    with silent_stdout():
        return ca.nlpsol(
            "one_stage", "ipopt", {"x": x, "p": p, "f": f, "g": g}, options | SMALL_BARRIER
        )


class Outcome(NamedTuple):
    seconds: float
    iterations: int
    objective: float
    status: str
    windows_objective: float = float("nan")


def _verified(problem: Problem, task: Task, h: np.ndarray, positions: np.ndarray) -> float:
    """The objective of (h, positions) after the planner's own verification (raises if not)."""
    ks = problem.states(h, knot_positions=positions)
    verify_trajectory(Trajectory(ks.knot_times, ks.position, ks.acceleration), task)
    return problem.evaluate(h, positions).objective


def _global(problem: Problem, states: KnotStates, two_stages: bool) -> tuple[Any, int, str]:
    """The global model from ``states``: (h, positions), iterations, status."""
    if two_stages:
        res = solve_simultaneous(problem, states.intervals, start=states, free_knots=FREE_KNOTS)
        point = (res.best_feasible, res.best_knot_positions)
        if point[0] is None:
            point = (
                problem.scale_to_feasible(res.intervals, False, res.knot_positions),
                res.knot_positions,
            )
        return point, res.iterations, "optimal" if res.converged else "not converged"
    key = structure_key(problem, FREE_KNOTS)
    solver = small_barrier_solver(key)
    out = solver(**_inputs(problem, _built(key), states))
    h, positions = _point(problem, key, np.array(out["x"]).ravel())
    stats = solver.stats()
    h = problem.scale_to_feasible(h, False, positions)
    return (
        (h, positions),
        int(stats["iter_count"]),
        "optimal" if stats["success"] else "not converged",
    )


def refined(
    problem: Problem, task: Task, base_h: np.ndarray, gaps: int, two_stages: bool
) -> Outcome:
    """Windows (two sweeps) from the subdivided k = 0 optimum, then the global model; the
    answer the best verified of the start, the windows' point and the global one."""
    t0 = time.perf_counter()
    start = subdivide(problem, problem.states(base_h), FREE_KNOTS)
    win = windowed(problem, start, gaps, 2)
    (h, positions), iterations, status = _global(problem, win.states, two_stages)
    best = min(win.objective, problem.evaluate(start.intervals, start.position).objective)
    ev = problem.evaluate(h, positions)
    objective = _verified(problem, task, h, positions) if ev.feasible else np.inf
    seconds = time.perf_counter() - t0
    return Outcome(
        seconds, win.iterations + iterations, min(objective, best), status, win.objective
    )


def shipped(problem: Problem, task: Task, base_h: np.ndarray) -> tuple[Outcome, KnotStates]:
    """The shipped refinement (tjd.core.free_knots), and its answer's knot states."""
    t0 = time.perf_counter()
    plan = refine_with_free_knots(problem, base_h, FREE_KNOTS)
    seconds = time.perf_counter() - t0
    objective = _verified(problem, task, plan.intervals, plan.knot_positions)
    status = "optimal" if plan.converged else "not converged"
    states = problem.states(plan.intervals, knot_positions=plan.knot_positions)
    return Outcome(seconds, plan.iterations, objective, status), states


def from_optimum(problem: Problem, task: Task, optimum: KnotStates) -> Outcome:
    """One stage with the small barrier from the optimum's primal point."""
    t0 = time.perf_counter()
    (h, positions), iterations, status = _global(problem, optimum, two_stages=False)
    seconds = time.perf_counter() - t0
    return Outcome(seconds, iterations, _verified(problem, task, h, positions), status)


def _warm_up(problem: Problem, gaps: int) -> None:
    """Every solver the measured runs use, built before any is timed."""
    key = structure_key(problem, FREE_KNOTS)
    _built(key)
    small_barrier_solver(key)
    m, n = problem.waypoints.shape
    kinds = knot_layout(m, FREE_KNOTS).kinds
    for offset in (0, gaps // 2):
        for ka, kb in window_spans(m, gaps, offset):
            window_solver(tuple(kinds[ka : kb + 1]), n)


def case_rows(m: int, seed: int, gaps: int, rounds: int) -> list[list[object]]:
    """One task's rows: the shipped path and the windowed ones, medians over ``rounds``
    (the order alternated), each with its last run's iterations and objective."""
    task0 = random_task(7, m, seed, BUDGET_MS)
    base_h = np.asarray(tjd.plan(task0).intervals)
    task = task0.with_changes(free_knots=FREE_KNOTS)
    problem = Problem(task)
    _warm_up(problem, gaps)
    k0 = problem.evaluate(*_subdivided(problem, base_h)).objective
    runs: dict[str, list[Outcome]] = {}
    names = ["shipped", "windows + two stages", "windows + one stage"]
    for r in range(rounds):
        # alternated; "optimum, primal" after the shipped run whose optimum it starts from
        for name in [*(names if r % 2 == 0 else names[::-1]), "optimum, primal"]:
            if name == "shipped":
                outcome, optimum = shipped(problem, task, base_h)
            elif name == "optimum, primal":
                outcome = from_optimum(problem, task, optimum)
            else:
                outcome = refined(problem, task, base_h, gaps, name.endswith("two stages"))
            runs.setdefault(name, []).append(outcome)
    reference = runs["shipped"][-1].objective
    rows = []
    for name, outcomes in runs.items():
        last = outcomes[-1]
        rows.append(
            [
                f"M={m} seed {seed}: {name}",
                f"{statistics.median(o.seconds for o in outcomes):.2f}",
                str(last.iterations),
                last.status,
                f"{last.objective:.6f}",
                f"{(last.objective - reference) / reference:+.1e}",
                "-" if np.isnan(last.windows_objective) else f"{last.windows_objective:.4f}",
                f"{k0:.4f}",
            ]
        )
    return rows


def _subdivided(problem: Problem, base_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    start = subdivide(problem, problem.states(base_h), FREE_KNOTS)
    return start.intervals, start.position


def anytime_rows(m: int, seed: int, gaps: int, budgets_ms: Sequence[float]) -> list[list[object]]:
    """Under each budget (the k = 0 plan included, solvers built): the shipped plan's
    objective and the windows' (as many as fit, the answer verified)."""
    rows = []
    for budget_ms in budgets_ms:
        task0 = random_task(7, m, seed, budget_ms)
        task = task0.with_changes(free_knots=FREE_KNOTS)
        t0 = time.perf_counter()
        sol = tjd.plan(task)
        ship_ms = (time.perf_counter() - t0) * 1e3
        t0 = time.perf_counter()
        base_h = np.asarray(tjd.plan(task0).intervals)
        problem = Problem(task)
        start = subdivide(problem, problem.states(base_h), FREE_KNOTS)
        # 20 ms kept for the answer's verification
        win = windowed(problem, start, gaps, 1000, deadline=t0 + budget_ms / 1e3 - 0.02)
        objective = _verified(problem, task, win.states.intervals, win.states.position)
        win_ms = (time.perf_counter() - t0) * 1e3
        rows.append(
            [
                f"M={m} seed {seed}, budget {budget_ms:g} ms",
                f"{ship_ms:.0f}",
                f"{sol.objective:.4f}",
                f"{win_ms:.0f}",
                f"{objective:.4f}",
                str(win.windows),
            ]
        )
    return rows


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gaps", type=int, default=8, help="waypoint gaps per window (default 8)")
    ap.add_argument("--rounds", type=int, default=2, help="timed rounds per case (default 2)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 100, 200], help="M values")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--quick", action="store_true", help="smoke run: M = 8 and 12, seed 0")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    sizes, seeds, gaps = ((8, 12), (0,), 4) if args.quick else (args.sizes, args.seeds, args.gaps)
    rounds = 1 if args.quick else args.rounds
    budgets = (100.0,) if args.quick else (1000.0, 3000.0)
    headers = ["case", "s (median)", "iterations", "status", "objective", "vs shipped"]
    rows, anytime = [], []
    for m in sizes:
        for seed in seeds:
            rows += case_rows(m, seed, gaps, rounds)
            anytime += anytime_rows(m, seed, gaps, budgets)
    print(f"## Free knots ({FREE_KNOTS} per gap) by windows of {gaps} gaps, N = 7\n")
    print(table([*headers, "after windows", "objective k=0"], rows))
    print("\n## Anytime (solvers built): objective within the budget\n")
    headers = ["case", "shipped ms", "shipped objective", "windows ms", "windows objective"]
    print(table([*headers, "windows solved"], anytime))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
